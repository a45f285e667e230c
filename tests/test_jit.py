"""The compiled-kernel decorator: a kernel's disk cache goes stale with its callees."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

# (import line, decorator) of qp_bimanual's kernels and of plain numba
DECORATORS = {
    "kernel": ("from qp_bimanual.jit import kernel", "@kernel"),
    "numba": ("import numba", "@numba.njit(cache=True)"),
}


def _twice_in_a_fresh_process(root: Path) -> float:
    """caller.twice(1.0) in a new process (so it loads whatever the disk cache holds)."""
    env = {**os.environ, "PYTHONPATH": f"{root}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    env.pop("QP_BIMANUAL_NO_JIT", None)
    out = subprocess.run(
        [sys.executable, "-c", "import caller; print(caller.twice(1.0))"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    return float(out.stdout.strip())


def _write_callee(root: Path, increment: float, header: str, decorator: str) -> None:
    path = root / "callee.py"
    path.write_text(f"{header}\n\n\n{decorator}\ndef step(x):\n    return x + {increment}\n")
    stamp = path.stat().st_mtime + 10.0 * increment  # a later mtime, as an edit gives
    os.utime(path, (stamp, stamp))


def test_an_edited_callee_in_another_file_invalidates_its_callers_cache(tmp_path) -> None:
    """A kernel that calls a kernel of another module is recompiled when that module
    changes. Negative control: numba's own ``njit(cache=True)`` composition keeps
    running the old callee from its caller's cache (what the stamp guards against)."""
    results = {}
    for name, (header, decorator) in DECORATORS.items():
        root = tmp_path / name
        root.mkdir()
        caller = f"{header}\nfrom callee import step\n\n\n{decorator}\ndef twice(x):\n"
        (root / "caller.py").write_text(caller + "    return step(step(x))\n")
        _write_callee(root, 1.0, header, decorator)
        first = _twice_in_a_fresh_process(root)
        _write_callee(root, 2.0, header, decorator)
        results[name] = (first, _twice_in_a_fresh_process(root))
    assert results["kernel"] == (3.0, 5.0)
    assert results["numba"] == (3.0, 3.0), "numba now tracks callees: the stamp may go"
