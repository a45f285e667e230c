"""The control tick of two versions of the project, side by side in one run.

Usage::

    git worktree add /tmp/before <commit>
    python benchmarks/bench_before_after.py --before /tmp/before [--after .]
        [--ticks N] [--robots NAME ...] [--actions null lstm ...] [--json PATH]

Each version runs in a process of its own (its source tree first on ``PYTHONPATH``),
building the configurations of ``qp-bimanual bench`` (``qp_bimanual.bench``) from its
own code. The two processes take turns on each configuration's blocks of
``BLOCK_TICKS`` ticks (the first to go alternating) while the other waits on a pipe,
so both versions see the same slow and fast phases of a shared machine. Whole runs
taking turns do not: on the 2-core VM here five such pairs gave per-run tick ratios
from 0.57 to 1.62 for one configuration. Side by side, configurations whose code did
not change between the two versions gave 0.79–1.12 per run and 0.95–1.02 as the median
of three runs: compare medians over several runs. Prints each configuration's tick
median and p99 in both versions and their ratios (after / before); ``--json`` keeps
every stage.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

MAX_TICKS = 1_000_000  # per configuration: about an hour of both versions' ticks
BLOCK_TICKS = 500  # as qp_bimanual.bench: the first tick of a block runs with cold caches
# (the versions take turns on each configuration's block: a turn lasts ~0.1 s)

WORKER = r"""
import gc, importlib.util, inspect, json, sys
from pathlib import Path

tree = Path(sys.argv[2])


class TreeFinder:
    # qp_bimanual.tasks and qp_bimanual.robot live in the tree's tasks/ and robot/
    # (pyproject's package-dir): without this the installed checkout's would be imported
    @staticmethod
    def find_spec(name, path=None, target=None):
        folder = {"qp_bimanual.tasks": "tasks", "qp_bimanual.robot": "robot"}.get(name)
        if folder is None or not (tree / folder / "__init__.py").is_file():
            return None
        return importlib.util.spec_from_file_location(
            name, tree / folder / "__init__.py", submodule_search_locations=[str(tree / folder)]
        )


sys.meta_path.insert(0, TreeFinder)
from qp_bimanual import bench

ticks, robots, actions = json.loads(sys.argv[1])
try:  # a bad robot name or record: one line, not a traceback
    configs = [c for c in bench._configurations(robots) if not actions or c[2] in actions]
    takes_model = "model" in inspect.signature(bench._Bench.__init__).parameters
    total = ticks + bench.WARMUP_TICKS
    benches = [
        bench._Bench(*c, total, 0, *((None,) if takes_model else ())) for c in configs
    ]
except Exception as exc:
    print(f"{tree}: {type(exc).__name__}: {exc}", file=sys.stderr)
    sys.exit(2)
gc.collect()
print("ready", flush=True)
for line in sys.stdin:
    if line.startswith("run"):
        _, i, n = line.split()
        benches[int(i)].run(int(n))
        print("ok", flush=True)
    elif line.startswith("count"):
        print(len(benches), flush=True)
    elif line.startswith("modules"):
        names = [n for n in sys.modules if n.split(".")[0] in ("qp_bimanual", "tasks", "robot")]
        files = [getattr(sys.modules[n], "__file__", None) for n in names]
        print(json.dumps(sorted(f for f in files if f)), flush=True)
    else:
        print(json.dumps([b.result() for b in benches]), flush=True)
        break
"""


def _start(
    source: Path, ticks: int, robots: list[str] | None, actions: list[str]
) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(source.resolve())}
    return subprocess.Popen(
        [sys.executable, "-c", WORKER, json.dumps([ticks, robots, actions]), str(source.resolve())],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd="/",
    )  # fmt: skip


def _ticks(text: str) -> int:
    """argparse ``type=``: timed ticks per configuration, 1 … MAX_TICKS."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not 1 <= value <= MAX_TICKS:
        raise argparse.ArgumentTypeError(f"expected 1 to {MAX_TICKS} ticks, got {value}")
    return value


def _fail(message: str) -> None:
    print(f"bench_before_after: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _expect(name: str, worker: subprocess.Popen, word: str) -> None:
    line = worker.stdout.readline().strip()
    if line != word:
        _fail(f"the {name} version's worker stopped (its error is printed above)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", type=Path, required=True, help="source tree of the old version")
    parser.add_argument("--after", type=Path, default=Path(__file__).resolve().parents[1])
    parser.add_argument("--ticks", type=_ticks, default=4000, help="timed ticks per configuration")
    parser.add_argument("--robots", nargs="*", default=["qpb-torso"])
    parser.add_argument("--actions", nargs="*", default=[], help="only these actions")
    parser.add_argument("--json", type=Path, help="write both versions' results here")
    args = parser.parse_args(argv)
    for name, path in (("--before", args.before), ("--after", args.after)):
        if not (path / "qp_bimanual" / "bench.py").is_file():
            parser.error(
                f"{name} {path}: not a source tree of this project (no qp_bimanual/bench.py)"
            )
    if args.json is not None:  # checked before the run, not after it
        if args.json.is_dir():
            parser.error(f"--json {args.json}: is a folder")
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            parser.error(f"--json {args.json}: {exc.strerror} ({exc.filename})")
    workers = {
        name: _start(path, args.ticks, args.robots, args.actions)
        for name, path in (("before", args.before), ("after", args.after))
    }
    counts = set()
    modules = {}
    for name, worker in workers.items():
        _expect(name, worker, "ready")
        worker.stdin.write("modules\n")
        worker.stdin.flush()
        modules[name] = json.loads(worker.stdout.readline())
        tree = (args.before if name == "before" else args.after).resolve()
        strays = [f for f in modules[name] if not Path(f).resolve().is_relative_to(tree)]
        if strays:
            _fail(f"the {name} version imported code from outside {tree}: {strays[:3]}")
        worker.stdin.write("count\n")
        worker.stdin.flush()
        counts.add(worker.stdout.readline().strip())
    if len(counts) != 1:
        _fail(f"the two versions build different configurations ({sorted(counts)})")
    n_configs = int(counts.pop())
    if not n_configs:
        _fail(f"no configuration runs --actions {' '.join(args.actions)} (see qp_bimanual.bench)")
    total = args.ticks + 100  # bench.WARMUP_TICKS in both versions
    order = ["before", "after"]
    for start in range(0, total, BLOCK_TICKS):
        for config in range(n_configs):
            for name in order:
                workers[name].stdin.write(f"run {config} {min(BLOCK_TICKS, total - start)}\n")
                workers[name].stdin.flush()
                _expect(name, workers[name], "ok")
            order.reverse()
    results = {}
    for name, worker in workers.items():
        worker.stdin.write("result\n")
        worker.stdin.flush()
        results[name] = json.loads(worker.stdout.readline())
        worker.wait()
    rows = []
    print("| configuration | before: tick median / p99 µs | after | ratio median | ratio p99 |")
    print("|---|---|---|---|---|")
    for old, new in zip(results["before"], results["after"], strict=True):
        name = f"{new['robot']} `{new['action']}`" + (
            "" if new["self_collision"] else ", no self-collision"
        )
        b, a = old["stages_us"]["tick"], new["stages_us"]["tick"]
        ratio = (a["median"] / b["median"], a["p99"] / b["p99"])
        rows.append({"configuration": name, "ratio_median": ratio[0], "ratio_p99": ratio[1]})
        print(
            f"| {name} | {b['median']:.1f} / {b['p99']:.1f} | {a['median']:.1f} / {a['p99']:.1f} "
            f"| {ratio[0]:.2f} | {ratio[1]:.2f} |"
        )
    if args.json:
        report = {"ratios": rows, **results, "modules": modules}
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
