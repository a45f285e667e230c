"""QP against groove loss, side by side (``qp-bimanual compare``).

Every backend runs the same scenarios with the same seeds (the same simulated person
and classifier; a scripted operator gives every backend the same input, a closed-loop
one reacts to what each backend's robot does) in one process, one after the other: the QP and each
groove solver × variant (:data:`BACKENDS`). Per backend, pooled over the runs:

* ``tick_us`` median and p99 of the whole controller tick, and ``ratio_to_qp`` (the
  same statistics over the QP's, measured in this run); ``ik_us`` and
  ``ik_ratio_to_qp`` for the backend's solve alone (the tick's ``qp`` stage: the rest
  of the tick, retargeting, classifier, policy and safety, is shared);
* tracking error (end effector against its goal, mm, median and max);
* the assistance metrics over the scenarios' ground-truth segments: fixed-offset
  relative deviation, held end-effector drift, handover distance mismatch (mm, max);
* joint-limit and velocity-limit violations of the *solver output* (before the safety
  stage, which enforces both for every backend);
* self-collision clearance, the smallest distance between checked pairs of the exact
  collision geometry over every tick (mm), computed afterwards from the commands;
* joint jerk (third difference of the commanded q over dt³, rad/s³, RMS and max);
* solver failures (holds) and iteration-capped solves;
* task successes (of the maximum) and the mean compound score.

Upstream RelaxedIK does not enforce joint velocity limits as hard constraints; the
``relaxedik`` variant reproduces that, the ``bounded`` one adds the hard per-tick bounds
(the fair comparison). The operators are simulated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qp_bimanual.backends.groove import SOLVERS, VARIANTS
from qp_bimanual.errors import ConfigError

# (backend, groove solver, groove variant); the QP first (the ratios' reference)
BACKENDS: tuple[tuple[str, str, str], ...] = (
    ("qp", "sqp", "bounded"),
    *(("groove", solver, variant) for solver in SOLVERS for variant in VARIANTS),
)


SPEED_TARGET = 20.0  # the QP tick this many times faster than the fastest groove one


def label_of(backend: str, solver: str, variant: str) -> str:
    return "qp" if backend == "qp" else f"groove-{solver}-{variant}"


def parse_backends(text: str) -> tuple[tuple[str, str, str], ...]:
    """Backends from a comma list of labels (``qp,groove-sqp-bounded``; ``all``: every
    one). The QP is always run, first: it is the ratios' reference."""
    known = {label_of(*b): b for b in BACKENDS}
    labels = [x.strip() for x in text.split(",") if x.strip()]
    if labels == ["all"]:
        return BACKENDS
    unknown = [x for x in labels if x not in known]
    if unknown or not labels:
        raise ConfigError(
            f"--backends: unknown {unknown or text!r}; known: all, {', '.join(known)}"
        )
    return (BACKENDS[0], *(known[x] for x in labels if x != "qp"))


@dataclass
class _Trace:
    """A sink recording what the comparison needs from every tick."""

    tick_us: list[float] = field(default_factory=list)
    ik_us: list[float] = field(default_factory=list)  # the backend's solve alone
    error_mm: list[float] = field(default_factory=list)  # the worse arm's
    q: list[np.ndarray] = field(default_factory=list)
    t: list[float] = field(default_factory=list)

    def write(self, command) -> None:
        d = command.diagnostics
        self.tick_us.append(d.timing_us["tick"])
        self.ik_us.append(d.timing_us["qp"])
        self.error_mm.append(1e3 * float(np.max(d.position_error_m)))
        self.q.append(command.q)
        self.t.append(command.t)


def _min_clearance(robot, qs: list[np.ndarray]) -> float:
    """Smallest distance [m] between checked pairs over the configurations ``qs``."""
    if not robot.description.self_collision.pairs:
        return math.nan
    best = math.inf
    for q in qs:
        robot.set_q(q)
        best = min(best, min(robot.min_pair_distances().values()))
    return best


def _jerk(qs: list[np.ndarray], dt: float) -> tuple[float, float]:
    """RMS and max |third difference of q| / dt³ [rad/s³] over joints and ticks."""
    if len(qs) < 4:
        return math.nan, math.nan
    j = np.diff(np.asarray(qs), n=3, axis=0) / dt**3
    return float(np.sqrt(np.mean(j**2))), float(np.abs(j).max())


def _segment_max(assist: dict | None, family: str, metric: str) -> float:
    entry = (assist or {}).get(family)
    return float(entry[metric]["max"]) if entry and entry.get("segments") else math.nan


def run_compare(
    robot: str = "qpb-torso",
    scenarios: tuple[str, ...] = ("trash_bin", "open_bottle"),
    seeds: int = 1,
    classifier: str = "lstm",
    backends: tuple[tuple[str, str, str], ...] = BACKENDS,
    plots: str | Path | None = None,
) -> dict:
    """Run every backend on every scenario × seed; see the module docstring. Returns
    ``{"backends": {label: {...}}, "meta": {...}}``."""
    from qp_bimanual.robot import load_robot
    from qp_bimanual.runs import RunSpec, build_controller, run_scenario
    from qp_bimanual.scenarios import scenario_class

    if seeds < 1:
        raise ConfigError(f"compare needs at least one seed, got {seeds}")
    for name in scenarios:
        scenario_class(name)  # a clear error before anything runs
    if backends[0][0] != "qp":
        raise ConfigError("compare needs the QP first: it is the ratios' reference")
    checker = load_robot(robot)  # a separate model for the clearance queries
    out: dict[str, dict] = {}
    traces: dict[str, list[_Trace]] = {}
    for backend, solver, variant in backends:
        label = label_of(backend, solver, variant)
        runs, backend_traces = [], []
        holds = capped = solves = 0
        for name in scenarios:
            for seed in range(seeds):
                spec = RunSpec(robot=robot, seed=seed, classifier=classifier, backend=backend,
                               groove_solver=solver, groove_variant=variant)  # fmt: skip
                controller = build_controller(spec)
                trace = _Trace()
                summary, report = run_scenario(spec, name, controller=controller, sinks=(trace,))
                stats = getattr(controller.backend, "stats", None)  # the groove backend's
                if stats is not None:
                    holds, capped = holds + stats.holds, capped + stats.capped
                else:
                    holds += summary.qp_failures
                solves += summary.ticks
                jerk_rms, jerk_max = _jerk(trace.q, controller.config.dt)
                runs.append({
                    "scenario": name, "seed": seed, "success": report["success"],
                    "s_max": report["s_max"], "score": report["score"],
                    "tick_us": summary.tick_us,
                    "limit_violations": summary.limit_violations,
                    "velocity_violations": summary.velocity_violations,
                    "qp_failures": summary.qp_failures,
                    "clearance_min_mm": 1e3 * _min_clearance(checker, trace.q),
                    "jerk_rms": jerk_rms, "jerk_max": jerk_max,
                    "fixed_offset_deviation_mm": _segment_max(
                        summary.assist_metrics, "fixed_offset", "relative_position_deviation_mm"),
                    "hold_drift_mm": _segment_max(
                        summary.assist_metrics, "hand_fixed", "held_ee_drift_mm"),
                    "handover_mismatch_mm": _segment_max(
                        summary.assist_metrics, "self_handover", "distance_mismatch_mm"),
                })  # fmt: skip
                backend_traces.append(trace)
        ticks = np.concatenate([tr.tick_us for tr in backend_traces])
        ik = np.concatenate([tr.ik_us for tr in backend_traces])
        errors = np.concatenate([tr.error_mm for tr in backend_traces])
        out[label] = {
            "tick_us": {"median": float(np.median(ticks)), "p99": float(np.percentile(ticks, 99))},
            "ik_us": {"median": float(np.median(ik)), "p99": float(np.percentile(ik, 99))},
            "tracking_error_mm": {"median": float(np.median(errors)), "max": float(errors.max())},
            "fixed_offset_deviation_mm": _nanmax(r["fixed_offset_deviation_mm"] for r in runs),
            "hold_drift_mm": _nanmax(r["hold_drift_mm"] for r in runs),
            "handover_mismatch_mm": _nanmax(r["handover_mismatch_mm"] for r in runs),
            "limit_violations": sum(r["limit_violations"] for r in runs),
            "velocity_violations": sum(r["velocity_violations"] for r in runs),
            "clearance_min_mm": _nanmin(r["clearance_min_mm"] for r in runs),
            "jerk_rms": float(np.nanmean([r["jerk_rms"] for r in runs])),
            "jerk_max": _nanmax(r["jerk_max"] for r in runs),
            "solver_failures": holds,
            "capped_solves": capped,
            "solves": solves,
            "success": sum(r["success"] for r in runs),
            "s_max": sum(r["s_max"] for r in runs),
            "score_mean": float(np.mean([r["score"] for r in runs])),
            "runs": runs,
        }
        traces[label] = backend_traces
    qp, qp_ik = out["qp"]["tick_us"], out["qp"]["ik_us"]
    for entry in out.values():
        entry["ratio_to_qp"] = {k: entry["tick_us"][k] / qp[k] for k in ("median", "p99")}
        entry["ik_ratio_to_qp"] = {k: entry["ik_us"][k] / qp_ik[k] for k in ("median", "p99")}
    meta = {"robot": robot, "scenarios": list(scenarios), "seeds": seeds,
            "classifier": classifier, "simulated_operator": True}  # fmt: skip
    result = {"backends": out, "meta": meta}
    if plots is not None:
        meta["plots"] = _plots(traces, Path(plots))
    return result


def _nanmax(values) -> float:
    values = [v for v in values if not math.isnan(v)]
    return max(values) if values else math.nan


def _nanmin(values) -> float:
    values = [v for v in values if not math.isnan(v)]
    return min(values) if values else math.nan


def _plots(traces: dict[str, list[_Trace]], out: Path) -> list[str]:
    """Latency distributions and the first run's tracking error over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    bins = np.logspace(1.5, 5.0, 80)

    def latency(ax) -> None:
        for label, runs in traces.items():
            ticks = np.concatenate([tr.tick_us for tr in runs])
            weights = np.full(len(ticks), 1.0 / len(ticks))
            ax.hist(ticks, bins=bins, histtype="step", label=label, weights=weights)
        ax.set_xscale("log")

    def error(ax) -> None:
        for label, runs in traces.items():
            ax.plot(runs[0].t, runs[0].error_mm, label=label, linewidth=0.8)

    figures = (
        ("latency.png", latency, "controller tick [µs]", "fraction of ticks",
         "tick latency per IK backend (same input)"),
        ("tracking_error.png", error, "time [s]", "tracking error, worse arm [mm]",
         "end-effector tracking error over the first run"),
    )  # fmt: skip
    written = []
    for name, draw, xlabel, ylabel, title in figures:
        fig, ax = plt.subplots(figsize=(8, 4.5))
        draw(ax)
        ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)
        written.append(str(out / name))
    return written


def format_table(result: dict) -> str:
    """The comparison as a markdown table, and the speed target's verdict."""
    meta = result["meta"]
    head = (
        "| backend | tick µs median / p99 | × QP | IK solve µs median / p99 | × QP | "
        "tracking error mm median / max | fixed-offset dev. mm | hold drift mm | handover "
        "mismatch mm | limit / velocity violations | min clearance mm | jerk RMS rad/s³ | "
        "failures / capped of solves | success | score |"
    )
    lines = [head, "|---" * 15 + "|"]
    for label, e in result["backends"].items():
        lines.append(
            f"| {label} | {e['tick_us']['median']:.0f} / {e['tick_us']['p99']:.0f} | "
            f"{e['ratio_to_qp']['median']:.1f} / {e['ratio_to_qp']['p99']:.1f} | "
            f"{e['ik_us']['median']:.0f} / {e['ik_us']['p99']:.0f} | "
            f"{e['ik_ratio_to_qp']['median']:.1f} / {e['ik_ratio_to_qp']['p99']:.1f} | "
            f"{e['tracking_error_mm']['median']:.2f} / {e['tracking_error_mm']['max']:.1f} | "
            f"{e['fixed_offset_deviation_mm']:.2f} | {e['hold_drift_mm']:.2f} | "
            f"{e['handover_mismatch_mm']:.1f} | {e['limit_violations']} / "
            f"{e['velocity_violations']} | {e['clearance_min_mm']:.1f} | {e['jerk_rms']:.0f} | "
            f"{e['solver_failures']} / {e['capped_solves']} of {e['solves']} | "
            f"{e['success']}/{e['s_max']} | {e['score_mean']:.3f} |"
        )
    groove = {k: e for k, e in result["backends"].items() if k != "qp"}
    lines.append("")
    if groove:
        fastest = min(groove, key=lambda k: groove[k]["tick_us"]["median"])
        ratio = groove[fastest]["ratio_to_qp"]["median"]
        verdict = "met" if ratio >= SPEED_TARGET else "missed"
        lines.append(
            f"QP tick {ratio:.1f}x faster (median) than the fastest groove backend, "
            f"{fastest} (target >= {SPEED_TARGET:g}x: {verdict}); IK solve alone "
            f"{groove[fastest]['ik_ratio_to_qp']['median']:.1f}x."
        )
    lines.append(
        f"robot {meta['robot']}, scenarios {', '.join(meta['scenarios'])}, {meta['seeds']} "
        f"seed(s), classifier {meta['classifier']}, simulated operator; all backends in one "
        "run. relaxedik: velocity limits soft only, as upstream RelaxedIK; bounded: hard "
        "per-tick bounds. Violations are the solver output's, before the safety stage."
    )
    return "\n".join(lines)


__all__ = ["BACKENDS", "format_table", "label_of", "parse_backends", "run_compare"]
