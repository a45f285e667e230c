"""The paper's studies on a scenario (SPEC §7): every cell × classifier × seed as one
``qp-bimanual run``, aggregated into the table the paper reports.

* A Study 2 task (``target_mode`` set) has four cells: all assistance off, only the
  target mode on, all but the target on, all on.
* Study 1 (``breakfast``) has three: ``single-arm``, ``unassisted``, ``assisted``.

Each run is exactly the ``run`` command's (one :class:`~qp_bimanual.runs.RunSpec`, the
same code path, headless) with the cell's settings and the seed. A cell in which no mode
can engage (all off, single-arm, unassisted) is run once per seed, with the LSTM, and its
oracle column is that run (``run_shared_with``: the robot does the same whatever
recognises the actions; its oracle ``classification`` is left empty). The runs go to an
:class:`~qp_bimanual.executors.Executor` (this process, local worker processes or a Ray
cluster; the result is the same on each). The operators are simulated: the table is a
simulated study, never a human-subject result.
"""

from __future__ import annotations

import math
import os
import statistics
from dataclasses import dataclass

from qp_bimanual.errors import ConfigError
from qp_bimanual.executors import Executor
from qp_bimanual.runs import RunSpec, run_scenario


@dataclass(frozen=True)
class Cell:
    """One condition of a study: its row name and the run settings that make it."""

    name: str
    changes: tuple[tuple[str, str], ...]  # (RunSpec field, value)

    def spec(self, base: RunSpec) -> RunSpec:
        """``base`` in this cell."""
        return base.replace(**dict(self.changes))


def study_cells(scenario: str) -> tuple[Cell, ...]:
    """The cells of ``scenario``'s study (Study 2 variations or Study 1 conditions)."""
    from qp_bimanual.scenarios import scenario_class

    target = scenario_class(scenario).target_mode
    if target is None:
        return tuple(Cell(c, (("condition", c),)) for c in ("single-arm", "unassisted", "assisted"))
    return (
        Cell("all off", (("assist", "none"),)),
        Cell(f"only {target}", (("assist", target),)),
        Cell(f"all but {target}", (("assist", f"all,-{target}"),)),
        Cell("all on", (("assist", "all"),)),
    )


def run_one(spec: RunSpec, scenario: str) -> dict:
    """One headless run of ``scenario`` (exactly what ``qp-bimanual run`` does); its JSON
    report."""
    return run_scenario(spec, scenario)[1]


def run_study(
    scenario: str,
    seeds: list[int],
    classifiers: tuple[str, ...] = ("lstm", "oracle"),
    executor: Executor | None = None,
    base: RunSpec | None = None,
) -> dict:
    """Every cell × classifier × seed of ``scenario``'s study. ``base``: the settings
    every run shares (robot, model, mirror coupling, ...; default :class:`RunSpec`'s);
    each cell then sets its condition or modes, the classifier and the seed.
    ``executor``: where the runs go (default: one after another in this process).

    Returns ``{"scenario", "seeds", "cells": [{"cell", "classifier", "runs": [...],
    "summary": {...}}]}`` with each run's report trimmed to its measures."""
    if not seeds:
        raise ConfigError("a study needs at least one seed")
    base = base if base is not None else RunSpec()
    cells = study_cells(scenario)
    plan = [(cell, clf) for cell in cells for clf in classifiers]
    specs = {
        (cell.name, clf, seed): cell.spec(base).replace(classifier=clf, seed=seed)
        for cell, clf in plan
        for seed in seeds
    }
    # Where no mode can engage, the action source changes nothing the robot does: the
    # oracle's run is the LSTM's run (tested), so it is run once.
    shared = {
        key: (key[0], "lstm", key[2])
        for key, spec in specs.items()
        if key[1] == "oracle" and "lstm" in classifiers and not _modes_possible(spec)
    }
    todo = [key for key in specs if key not in shared]
    executor = executor if executor is not None else Executor()
    reports = dict(
        zip(todo, executor.map(run_one, [specs[k] for k in todo], [scenario] * len(todo)))
    )
    for key, source in shared.items():
        reports[key] = {**reports[source], "classification": {}, "run_shared_with": "lstm"}
    out = []
    for cell, clf in plan:
        runs = [_trim(reports[cell.name, clf, seed]) for seed in seeds]
        out.append({"cell": cell.name, "classifier": clf, "runs": runs, "summary": summarise(runs)})
    return {"scenario": scenario, "seeds": list(seeds), "simulated_operator": True, "cells": out}


def _modes_possible(spec: RunSpec) -> bool:
    """Whether an assistance mode can engage in a run of ``spec``."""
    return spec.condition == "assisted" and spec.assist != "none"


def _trim(report: dict) -> dict:
    keys = ("seed", "success", "s_max", "time_s", "t_max", "score", "metrics", "classification",
            "limit_violations", "velocity_violations", "qp_failures")  # fmt: skip
    trimmed = {k: report[k] for k in keys}
    trimmed["tick_us"] = report["timing"]["tick_us"]
    if "run_shared_with" in report:
        trimmed["run_shared_with"] = report["run_shared_with"]
    return trimmed


def summarise(runs: list[dict]) -> dict:
    """Score mean and sample sd, successes of the maximum, mean completion time of the
    completed runs, mean frame accuracy of the classifier, and the summed health
    counters."""
    scores = [r["score"] for r in runs]
    completed = [r["time_s"] for r in runs if r["success"] == r["s_max"]]
    accuracy = [r["classification"].get("frame_accuracy") for r in runs]
    accuracy = [a for a in accuracy if a is not None and math.isfinite(a)]
    return {
        "score_mean": statistics.fmean(scores),
        "score_sd": statistics.stdev(scores) if len(scores) > 1 else 0.0,
        "successes": sum(r["success"] for r in runs),
        "successes_max": sum(r["s_max"] for r in runs),
        "successes_mean": statistics.fmean(r["success"] for r in runs),
        "successes_sd": statistics.stdev([r["success"] for r in runs]) if len(runs) > 1 else 0.0,
        "completed": len(completed),
        "time_completed_mean_s": statistics.fmean(completed) if completed else math.nan,
        "frame_accuracy_mean": statistics.fmean(accuracy) if accuracy else math.nan,
        "limit_violations": sum(r["limit_violations"] for r in runs),
        "velocity_violations": sum(r["velocity_violations"] for r in runs),
        "qp_failures": sum(r["qp_failures"] for r in runs),
    }


def differences(study: dict) -> dict[str, dict[str, dict[str, int]]]:
    """How often a cell's outcome differs from the first cell's (all off, or
    single-arm) for the same operator (seed) and classifier: ``{classifier: {cell:
    {"successes", "score", "operators"}}}``, the operators whose success count differs
    and those whose score differs by at least 0.01."""
    out: dict[str, dict[str, dict[str, int]]] = {}
    first: dict[str, dict[int, dict]] = {}
    for c in study["cells"]:
        by_seed = {r["seed"]: r for r in c["runs"]}
        base = first.setdefault(c["classifier"], by_seed)
        if base is by_seed:
            continue
        common = [seed for seed in by_seed if seed in base]
        out.setdefault(c["classifier"], {})[c["cell"]] = {
            "successes": sum(by_seed[k]["success"] != base[k]["success"] for k in common),
            "score": sum(abs(by_seed[k]["score"] - base[k]["score"]) >= 0.01 for k in common),
            "operators": len(common),
        }
    return out


def differences_markdown(study: dict) -> list[str]:
    """:func:`differences` as markdown lines (one per classifier)."""
    first = study["cells"][0]["cell"]
    lines = []
    for clf, cells in differences(study).items():
        parts = [
            f"{cell} {d['successes']}/{d['operators']} (score {d['score']})"
            for cell, d in cells.items()
        ]
        lines.append(
            f"operators whose successes differ from {first!r} ({clf}): " + ", ".join(parts)
        )
    return lines


def plot(study: dict, path: str | os.PathLike[str], title: str | None = None) -> None:
    """The paper's figure for a study: per cell, a bar of the mean compound score ± its
    standard error over the operators, one bar per classifier (matplotlib, PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    classifiers = list(dict.fromkeys(c["classifier"] for c in study["cells"]))
    cells = list(dict.fromkeys(c["cell"] for c in study["cells"]))
    by = {(c["cell"], c["classifier"]): [r["score"] for r in c["runs"]] for c in study["cells"]}
    width = 0.8 / len(classifiers)
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(cells), 3.2))
    for j, clf in enumerate(classifiers):
        means = [statistics.fmean(by[cell, clf]) for cell in cells]
        errors = [
            statistics.stdev(by[cell, clf]) / math.sqrt(len(by[cell, clf]))
            if len(by[cell, clf]) > 1
            else 0.0
            for cell in cells
        ]
        x = [i + (j - (len(classifiers) - 1) / 2) * width for i in range(len(cells))]
        ax.bar(x, means, width, yerr=errors, capsize=3, label=clf)
    ax.set_xticks(range(len(cells)), cells)
    ax.set_ylim(0.0, 2.0)
    ax.set_ylabel("compound score (mean ± s.e.)")
    n = len(study["seeds"])
    ax.set_title(title or f"{study['scenario']}: {n} simulated operators")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(study: dict) -> str:
    """The study as a markdown table: one row per cell, one column per classifier."""
    classifiers = list(dict.fromkeys(c["classifier"] for c in study["cells"]))
    rows: dict[str, dict[str, dict]] = {}
    for c in study["cells"]:
        rows.setdefault(c["cell"], {})[c["classifier"]] = c["summary"]
    n = len(study["seeds"])
    head = f"| {study['scenario']} ({n} seeds) | " + " | ".join(classifiers) + " |"
    lines = [head, "|---" * (len(classifiers) + 1) + "|"]
    for cell, by_clf in rows.items():
        parts = []
        for clf in classifiers:
            s = by_clf[clf]
            text = (
                f"score {s['score_mean']:.3f} ± {s['score_sd']:.3f}, "
                f"s {s['successes_mean']:.1f} ± {s['successes_sd']:.1f} "
                f"({s['successes']}/{s['successes_max']})"
            )
            if clf != "oracle" and math.isfinite(s["frame_accuracy_mean"]):
                text += f", recognised {100 * s['frame_accuracy_mean']:.0f} %"
            parts.append(text)
        lines.append(f"| {cell} | " + " | ".join(parts) + " |")
    lines += ["", *differences_markdown(study)]
    health = [c["summary"] for c in study["cells"]]
    lines.append("")
    lines.append(
        f"limit violations {sum(h['limit_violations'] for h in health)}, velocity violations "
        f"{sum(h['velocity_violations'] for h in health)}, QP failures "
        f"{sum(h['qp_failures'] for h in health)} over {n * len(study['cells'])} runs"
    )
    return "\n".join(lines)


__all__ = [
    "Cell",
    "differences",
    "differences_markdown",
    "markdown",
    "plot",
    "run_one",
    "run_study",
    "study_cells",
    "summarise",
]
