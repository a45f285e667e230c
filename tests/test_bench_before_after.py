"""``benchmarks/bench_before_after.py``: two versions' ticks side by side, each from its
own source tree in a process of its own."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_before_after.py"


def test_each_version_runs_its_own_tree_every_block_in_turn(tmp_path) -> None:
    """A copy of this checkout as "before": every module of the package it imports,
    the task library and the robot loader included (pyproject maps them from tasks/ and
    robot/, where the installed checkout's would be found), comes from the copy."""
    before = tmp_path / "before"
    for folder in ("qp_bimanual", "tasks", "robot"):
        shutil.copytree(ROOT / folder, before / folder)  # (mtimes kept: numba's cache hits)
    out = tmp_path / "ratios.json"
    run = subprocess.run(
        [sys.executable, str(SCRIPT), "--before", str(before), "--ticks", "150",
         "--actions", "null", "--json", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    result = json.loads(out.read_text())
    imported = result["modules"]["before"]
    for folder in ("qp_bimanual", "tasks", "robot"):
        assert any(Path(f).is_relative_to(before / folder) for f in imported), folder
    assert all(Path(f).is_relative_to(before) for f in imported)
    # mimicry with and without self-collision, both versions, every timed tick kept
    assert len(result["before"]) == len(result["after"]) == len(result["ratios"]) == 2
    for side in ("before", "after"):
        assert all(r["ticks"] == 150 and r["limit_violations"] == 0 for r in result[side])
    assert all(math.isfinite(r["ratio_median"]) and r["ratio_median"] > 0 for r in result["ratios"])
    assert "| qpb-torso `null` |" in run.stdout


def test_a_folder_that_is_not_a_source_tree_is_refused(tmp_path) -> None:
    run = subprocess.run(
        [sys.executable, str(SCRIPT), "--before", str(tmp_path)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert run.returncode == 2
    assert str(tmp_path) in run.stderr and "qp_bimanual/bench.py" in run.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--ticks", "0"], "--ticks"),
        (["--ticks", "1e9"], "--ticks"),
        (["--ticks", "10", "--actions", "juggling"], "no configuration runs --actions juggling"),
        (["--robots", "nosuch"], "unknown robot 'nosuch'"),
        (["--json", "{tmp}"], "is a folder"),
        (["--json", "{tmp}/f.txt/out.json"], "--json"),
    ],
)
def test_bad_settings_are_refused_before_the_run(tmp_path, args, message) -> None:
    """Exit 2 with the problem named, no traceback (also from a worker)."""
    (tmp_path / "f.txt").write_text("x")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    run = subprocess.run(
        [sys.executable, str(SCRIPT), "--before", str(ROOT), *args],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2, run.stderr
    assert message in run.stderr and "Traceback" not in run.stderr
