"""Does assistance chosen by the classifier help on a recording? (``qp-bimanual ablate``)

Each labelled recording is replayed three times through the same robot: ``unassisted``
(plain mimicry), ``assisted`` with the LSTM choosing the modes, and ``assisted`` with
the recording's ground-truth labels (oracle). Every assistance metric of
:mod:`qp_bimanual.assist_metrics` (median over the action's ground-truth ticks; lower is
better) is compared: the LSTM-assisted run *passes* a metric when

    m_lstm ≤ (1 + ``TOLERANCE``) · m_unassisted + ``FLOOR_MM``

i.e. it is never worse than no assistance by more than 5 % (the floor keeps
sub-millimetre differences, tracking noise, from deciding a verdict; it is in the output).
The oracle column shows what the modes deliver when recognition is perfect. Each run also
reports its false engagements (:class:`~qp_bimanual.assist_metrics.EngagementMetrics`).
"""

from __future__ import annotations

import dataclasses
import math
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
    ("seeking", "tracking_error_mm"),
)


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
    runs = {}
    for name, condition, classifier in RUNS:
        spec = base.replace(condition=condition, classifier=classifier)
        summary, _ = execute(spec, build_controller(spec), ReplaySource(trajectory))
        runs[name] = {
            "assist_metrics": summary.assist_metrics,
            "engagements": summary.engagements,
            "classification": summary.classification,
        }
    metrics = {}
    for family, key in METRICS:
        values = {name: _median(run["assist_metrics"], family, key) for name, run in runs.items()}
        if math.isnan(values["unassisted"]):
            continue
        limit = (1.0 + TOLERANCE) * values["unassisted"] + FLOOR_MM
        metrics[f"{family}.{key}"] = {**values, "limit": limit, "ok": values["lstm"] <= limit}
    return {
        "file": str(path),
        "metrics": metrics,
        "ok": all(m["ok"] for m in metrics.values()),
        "engagements": runs["lstm"]["engagements"],
        "classification": runs["lstm"]["classification"],
    }


def run_ablation(paths: Sequence[str], base: RunSpec | None = None) -> dict:
    """:func:`ablate_file` on every file; ``ok`` when every metric of every file passes."""
    from qp_bimanual.classifier.dataset import trajectory_files

    base = base if base is not None else RunSpec()
    files = [ablate_file(str(p), base) for p in trajectory_files(paths)]
    return {
        "tolerance": TOLERANCE,
        "floor_mm": FLOOR_MM,
        "run_spec": dataclasses.asdict(base),
        "files": files,
        "ok": all(f["ok"] for f in files),
    }


def _short(path: str) -> str:
    """The file's folder and name (files of several folders often share names)."""
    return "/".join(path.replace("\\", "/").split("/")[-2:])


def markdown(result: dict) -> str:
    """One row per file and metric: unassisted, LSTM-assisted, oracle medians [mm],
    verdict; then false engagements per file."""
    lines = [
        "| file | metric | unassisted | LSTM-assisted | oracle | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for f in result["files"]:
        name = _short(f["file"])
        for metric, m in f["metrics"].items():
            verdict = "ok" if m["ok"] else f"WORSE (limit {m['limit']:.2f})"
            lines.append(
                f"| {name} | {metric} | {m['unassisted']:.2f} | {m['lstm']:.2f} | "
                f"{m['oracle']:.2f} | {verdict} |"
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
