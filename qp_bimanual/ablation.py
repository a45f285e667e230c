"""Does assistance chosen by the classifier help on a recording? (``qp-bimanual ablate``)

Each labelled recording is replayed three times through the same robot: ``unassisted``
(plain mimicry), ``assisted`` with the LSTM choosing the modes, and ``assisted`` with
the recording's ground-truth labels (oracle). Every assistance metric of
:mod:`qp_bimanual.assist_metrics` (median over the action's ground-truth ticks; lower is
better) is compared: the LSTM-assisted run *passes* a metric when

    m_lstm ≤ (1 + ``TOLERANCE``) · m_unassisted + ``FLOOR_MM``

i.e. it is never worse than no assistance by more than 5 % (the floor keeps
sub-millimetre differences, tracking noise, from deciding a verdict; it is in the output).
The oracle column shows what the modes deliver when recognition is perfect; the *alone*
column replays the file once more per action it contains, with oracle labels and only
that action's mode enabled, so that a mode is judged on its own metric without the
others' side effects (a hold still releasing when a seek begins). The self-handover
mismatch is compared twice from the same runs: as the metric counts it (the robot's
hands met once they touch) and raw (including the distance the robot's hands cannot
close where the operator's come closer than they can). Each run also reports
its false engagements (:class:`~qp_bimanual.assist_metrics.EngagementMetrics`).

:func:`populations` groups the files by folder (one folder per operator population) and
takes, per metric, the median over the population's files of each column: a mode *helps*
a population when its alone median is below the unassisted one by more than ``FLOOR_MM``,
*ties* within it, and *does not help* when it is above it by more.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from collections.abc import Sequence

from qp_bimanual.errors import ConfigError
from qp_bimanual.runs import RunSpec

TOLERANCE = 0.05  # relative: LSTM-assisted may be this much worse than unassisted
FLOOR_MM = 0.5  # [mm] differences below this never fail a metric
RUNS: tuple[tuple[str, str, str], ...] = (
    ("unassisted", "unassisted", "lstm"),
    ("lstm", "assisted", "lstm"),
    ("oracle", "assisted", "oracle"),
)
METRICS: tuple[tuple[str, str], ...] = (
    ("fixed_offset", "relative_position_deviation_mm"),
    ("hand_fixed", "held_ee_drift_mm"),
    ("self_handover", "distance_mismatch_mm"),
    ("self_handover", "distance_mismatch_raw_mm"),
    ("seeking", "tracking_error_mm"),
)
MODE_OF_METRIC = {  # the --assist mode whose own metric each family is
    "fixed_offset": "fixed_offset",
    "hand_fixed": "hold_still",
    "self_handover": "self_handover",
    "seeking": "seeking",
}
COLUMNS = ("unassisted", "lstm", "oracle", "alone")


def _median(assist: dict | None, family: str, key: str) -> float:
    if not assist or family not in assist:
        return math.nan
    return float(assist[family][key]["median"])


def ablate_file(path: str, base: RunSpec | None = None) -> dict:
    """The three replays of one labelled file (``base``: the settings they share, such as
    the robot, the model, the confidence gate; default :class:`RunSpec`'s) and the
    per-metric verdicts."""
    from qp_bimanual.input.sources import ReplaySource
    from qp_bimanual.input.trajectory_file import read_trajectory
    from qp_bimanual.runs import build_controller, execute

    base = base if base is not None else RunSpec()
    trajectory = read_trajectory(path)
    if trajectory.labels is None:
        raise ConfigError(f"{path}: ablate needs a labelled recording (a 'label' column)")

    def replay(spec: RunSpec) -> dict:
        summary, _ = execute(spec, build_controller(spec), ReplaySource(trajectory))
        return {
            "assist_metrics": summary.assist_metrics,
            "engagements": summary.engagements,
            "classification": summary.classification,
        }

    runs = {
        name: replay(base.replace(condition=condition, classifier=classifier))
        for name, condition, classifier in RUNS
    }
    metrics = {}
    alone_runs: dict[str, dict] = {}  # per family: its metrics share one replay
    for family, key in METRICS:
        values = {name: _median(run["assist_metrics"], family, key) for name, run in runs.items()}
        if math.isnan(values["unassisted"]):
            continue
        if family not in alone_runs:
            alone = base.replace(
                condition="assisted", classifier="oracle", assist=MODE_OF_METRIC[family]
            )
            alone_runs[family] = replay(alone)
        values["alone"] = _median(alone_runs[family]["assist_metrics"], family, key)
        limit = (1.0 + TOLERANCE) * values["unassisted"] + FLOOR_MM
        metrics[f"{family}.{key}"] = {**values, "limit": limit, "ok": values["lstm"] <= limit}
    return {
        "file": str(path),
        "metrics": metrics,
        "ok": all(m["ok"] for m in metrics.values()),
        "engagements": runs["lstm"]["engagements"],
        "classification": runs["lstm"]["classification"],
    }


def run_ablation(paths: Sequence[str], base: RunSpec | None = None, jobs: int = 1) -> dict:
    """:func:`ablate_file` on every file (in ``jobs`` worker processes); ``ok`` when every
    metric of every file passes."""
    from qp_bimanual.classifier.dataset import trajectory_files
    from qp_bimanual.executors import Executor

    base = base if base is not None else RunSpec()
    names = [str(p) for p in trajectory_files(paths)]
    files = Executor("local", jobs).map(ablate_file, names, [base] * len(names))
    return {
        "tolerance": TOLERANCE,
        "floor_mm": FLOOR_MM,
        "run_spec": dataclasses.asdict(base),
        "files": files,
        "populations": populations(files),
        "ok": all(f["ok"] for f in files),
    }


def populations(files: Sequence[dict]) -> dict[str, dict[str, dict]]:
    """Per folder (population) and metric: the median over its files of each column,
    the number of files and the ``verdict`` of the mode alone (oracle labels) against
    unassisted: ``helps`` (lower by more than ``FLOOR_MM``; also the boolean ``helps``),
    ``tie`` (within it) or ``DOES NOT HELP``."""
    grouped: dict[str, dict[str, dict[str, list[float]]]] = {}
    for f in files:
        folder = _short(f["file"]).rpartition("/")[0] or "."
        for metric, m in f["metrics"].items():
            columns = grouped.setdefault(folder, {}).setdefault(metric, {c: [] for c in COLUMNS})
            for c in COLUMNS:
                if math.isfinite(m.get(c, math.nan)):
                    columns[c].append(m[c])
    out: dict[str, dict[str, dict]] = {}
    for folder, metrics in grouped.items():
        for metric, columns in metrics.items():
            med = {c: statistics.median(v) if v else math.nan for c, v in columns.items()}
            change = med["alone"] - med["unassisted"]
            verdict = "helps" if change < 0 else "DOES NOT HELP"
            if abs(change) <= FLOOR_MM:
                verdict = "tie"
            out.setdefault(folder, {})[metric] = {
                **med,
                "files": len(columns["unassisted"]),
                "helps": verdict == "helps",
                "verdict": verdict,
            }
    return out


def _short(path: str) -> str:
    """The file's folder and name (files of several folders often share names)."""
    return "/".join(path.replace("\\", "/").split("/")[-2:])


def markdown(result: dict) -> str:
    """One row per file and metric: unassisted, LSTM-assisted, oracle medians [mm],
    verdict; then false engagements per file."""
    lines = [
        "| file | metric | unassisted | LSTM-assisted | oracle | mode alone (oracle) | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for f in result["files"]:
        name = _short(f["file"])
        for metric, m in f["metrics"].items():
            verdict = "ok" if m["ok"] else f"WORSE (limit {m['limit']:.2f})"
            lines.append(
                f"| {name} | {metric} | {m['unassisted']:.2f} | {m['lstm']:.2f} | "
                f"{m['oracle']:.2f} | {m.get('alone', math.nan):.2f} | {verdict} |"
            )
    lines += ["", "| population | metric | files | unassisted | LSTM-assisted | oracle | "
              "mode alone (oracle) | the mode alone |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for folder, metrics in result.get("populations", {}).items():
        for metric, m in metrics.items():
            lines.append(
                f"| {folder} | {metric} | {m['files']} | {m['unassisted']:.2f} | "
                f"{m['lstm']:.2f} | {m['oracle']:.2f} | {m['alone']:.2f} | "
                f"{m['verdict']} |"
            )
    lines += ["", "| file | engagements | false | false / min | hand error when false [mm] |",
              "|---|---|---|---|---|"]  # fmt: skip
    for f in result["files"]:
        e = f["engagements"] or {}
        false_engaged = (e.get("hand_error_mm") or {}).get("false_engaged") or {}
        err = false_engaged.get("median", math.nan)
        lines.append(
            f"| {_short(f['file'])} | {e.get('engagements', 0)} | "
            f"{e.get('false_engagements', 0)} | {e.get('false_engagements_per_min', 0.0):.2f} | "
            f"{err:.2f} |"
        )
    return "\n".join(lines)
