"""Run a hand source through the controller at a fixed tick, with optional viewer and
recorder, and summarise the run."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np

from qp_bimanual.actions import NULL_LABEL
from qp_bimanual.assist_metrics import AssistMetrics, EngagementMetrics
from qp_bimanual.command import TIMED_STAGES, Command
from qp_bimanual.controller import LoopStats, SharedController
from qp_bimanual.errors import ConfigError
from qp_bimanual.guards import json_text, tick_count
from qp_bimanual.hands import SIDES, HandSource


class CommandSink(Protocol):
    """Anything that consumes commands (viewer, recorder, a real robot driver)."""

    def write(self, command: Command) -> None: ...


@dataclass
class RunSummary:
    """What a run did; ``to_json()`` is the ``--json`` output of ``replay``."""

    robot: str
    ticks: int
    duration_s: float
    invalid_samples: int
    rejected_jumps: int
    tracking_error_mm: dict[str, dict[str, float]]
    tracking_error_deg: dict[str, dict[str, float]]
    limit_violations: int
    velocity_violations: int
    acceleration_violations: int
    # peaks of the command: max over joints and ticks of |q̈| [rad/s²] and |q⃛| [rad/s³]
    peak_acceleration: float
    peak_jerk: float
    # smallest self-collision clearance emitted [mm] (None without avoidance), ticks
    # emitted below margin − tolerance, ticks a braking step replaced the command
    min_clearance_mm: float | None
    clearance_violations: int
    clearance_fallbacks: int
    qp_failures: int
    soft_fallbacks: int
    holds: int
    tick_us: dict[str, float]
    stage_us: dict[str, dict[str, float]]
    self_collision: bool
    mode_ticks: dict[str, int] = field(default_factory=dict)  # engaged mode -> ticks
    arbitration_failures: int = 0
    # the action each tick used against the input's labels, over ticks with a label:
    # {"frame_accuracy", "ticks"}; None for unlabelled input
    classification: dict[str, float] | None = None
    # per-action metrics over the input's ground-truth segments
    # (qp_bimanual.assist_metrics); None for unlabelled input
    assist_metrics: dict[str, dict] | None = None
    # false engagements of the assistance modes and their cost
    # (qp_bimanual.assist_metrics.EngagementMetrics); None for unlabelled input
    engagements: dict | None = None
    condition: str | None = None  # study condition (qp_bimanual.conditions), if set
    assist: str | None = None  # enabled assistance modes, if set
    classifier: str | None = None  # "lstm", "oracle" or None (no action recognition)
    backend: str = "qp"  # the IK backend: qp or groove-<solver>-<variant>

    def to_json(self) -> str:
        """Strictly valid JSON: NaN (e.g. no tracking error on all-invalid input) is null."""
        return json_text(asdict(self))

    def human(self) -> str:
        lines = [
            f"robot {self.robot}: {self.ticks} ticks ({self.duration_s:.2f} s of input), "
            f"self-collision {'on' if self.self_collision else 'off'}, IK backend {self.backend}",
            f"invalid samples {self.invalid_samples}, tracker jumps absorbed {self.rejected_jumps}",
        ]
        for side in SIDES:
            mm, deg = self.tracking_error_mm[side.label], self.tracking_error_deg[side.label]
            lines.append(
                f"{side.label:>5} tracking error: median {mm['median']:.2f} mm / "
                f"{deg['median']:.2f} deg, max {mm['max']:.2f} mm / {deg['max']:.2f} deg"
            )
        lines.append(
            f"limit violations {self.limit_violations}, velocity violations "
            f"{self.velocity_violations}, acceleration violations "
            f"{self.acceleration_violations}, QP failures {self.qp_failures} "
            f"(soft fallback {self.soft_fallbacks}, hold {self.holds})"
        )
        lines.append(
            f"command peaks: acceleration {self.peak_acceleration:.1f} rad/s^2, jerk "
            f"{self.peak_jerk:.0f} rad/s^3"
            + (
                f"; clearance min {self.min_clearance_mm:.1f} mm, below margin "
                f"{self.clearance_violations}, braking fallbacks {self.clearance_fallbacks}"
                if self.min_clearance_mm is not None
                else ""
            )
        )
        if self.condition is not None:
            lines.append(
                f"condition {self.condition}, assistance {self.assist}, "
                f"actions from {self.classifier or 'nothing (null)'}"
            )
        if self.classification is not None:
            lines.append(
                f"action recognition: {100 * self.classification['frame_accuracy']:.1f} % of "
                f"{self.classification['ticks']} labelled ticks agree with the labels"
            )
        if self.engagements is not None and self.engagements["engagements"]:
            e = self.engagements
            lines.append(
                f"mode engagements {e['engagements']}, false {e['false_engagements']} "
                f"({e['false_engagements_per_min']:.2f}/min)"
            )
        if self.mode_ticks:
            modes = ", ".join(f"{mode} {n}" for mode, n in self.mode_ticks.items())
            lines.append(
                f"assistance (ticks engaged): {modes}; "
                f"handover arbitration failures {self.arbitration_failures}"
            )
        lines.append(
            f"tick: median {self.tick_us['median']:.1f} us, p99 {self.tick_us['p99']:.1f} us"
        )
        return "\n".join(lines)


def _median_max(values: list[float], scale: float) -> dict[str, float]:
    if not values:
        return {"median": math.nan, "max": math.nan}
    arr = np.asarray(values) * scale
    return {"median": float(np.median(arr)), "max": float(np.max(arr))}


def _median_p99(values: list[float]) -> dict[str, float]:
    if not values:
        return {"median": math.nan, "p99": math.nan}
    arr = np.asarray(values)
    return {"median": float(np.median(arr)), "p99": float(np.percentile(arr, 99))}


def run_session(
    source: HandSource,
    controller: SharedController,
    *,
    sinks: tuple[CommandSink, ...] = (),
    realtime: bool = False,
    duration: float | None = None,
    progress: bool = False,
    oracle_actions: bool = False,
) -> RunSummary:
    """Tick the controller over ``source`` from its start to its end (or ``duration`` s).

    Ticks are at t₀ + k·dt; each tick takes the newest sample of the source (zero-order
    hold). ``realtime`` paces ticks to the wall clock (for a live viewer); otherwise the
    loop runs as fast as it can. A source with a ``finished`` property (a closed-loop
    operator whose task is done) ends the run at the first tick it is true. Tracking
    errors are taken over ticks where the arm is engaged and its sample valid.
    ``oracle_actions``: the assistance mode follows the
    input's ground-truth labels (``frame.label``; unlabelled samples are ``null``);
    otherwise the controller's classifier recognises the action (``null`` without one).
    """
    dt = controller.config.dt
    t0 = source.start_time
    t_end = source.end_time if duration is None else min(source.end_time, t0 + duration)
    if not math.isfinite(t_end):
        raise ConfigError("run_session needs a finite duration for an endless source")
    # at most MAX_TICKS (qp_bimanual.guards): a 1e308 s input is refused, not overflowed
    n_ticks = tick_count(t_end - t0, dt, ConfigError)
    stats_before = LoopStats(**asdict(controller.stats))
    # command peaks, updated per tick (a run may be millions of ticks long)
    dq_prev, ddq_prev = controller.dq_step / dt, None
    peak_acceleration = peak_jerk = 0.0
    clearance = math.inf
    pos_err: dict[str, list[float]] = {s.label: [] for s in SIDES}
    ori_err: dict[str, list[float]] = {s.label: [] for s in SIDES}
    stage: dict[str, list[float]] = {k: [] for k in TIMED_STAGES}
    mode_ticks: dict[str, int] = {}
    labelled_ticks = agreeing_ticks = 0
    assist = AssistMetrics(controller.retargeter.scale, controller.hand_slack)
    engagements = EngagementMetrics(controller.policy.mode_of, dt)
    iterator = range(n_ticks)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, unit="tick", leave=False)
    wall0 = time.perf_counter()
    ticks = 0
    for k in iterator:
        t = t0 + k * dt
        if realtime:
            delay = wall0 + (t - t0) - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        frame = source.frame_at(t)
        action = (frame.label or NULL_LABEL) if oracle_actions else None
        command = controller.step(frame, t, action)
        d = command.diagnostics
        if frame.label is not None:
            labelled_ticks += 1
            agreeing_ticks += d.action == frame.label
        assist.add(
            frame.label, command.T_world_ee, command.T_world_hand, frame.position, frame.all_valid
        )
        engagements.add(frame.label, d.mode, command.T_world_ee, command.T_world_hand)
        for s in SIDES:
            if command.engaged[s] and frame.valid[s]:
                pos_err[s.label].append(float(d.position_error_m[s]))
                ori_err[s.label].append(float(d.orientation_error_rad[s]))
        for key, value in d.timing_us.items():
            stage[key].append(value)
        ddq = (command.dq - dq_prev) / dt
        peak_acceleration = max(peak_acceleration, float(np.abs(ddq).max()))
        if ddq_prev is not None:
            peak_jerk = max(peak_jerk, float(np.abs(ddq - ddq_prev).max()) / dt)
        dq_prev, ddq_prev = command.dq, ddq
        clearance = min(clearance, d.clearance_m)
        if d.mode is not None:
            mode_ticks[d.mode] = mode_ticks.get(d.mode, 0) + 1
        for sink in sinks:
            sink.write(command)
        ticks += 1
        if getattr(source, "finished", False):
            break
    n_ticks = ticks
    after = controller.stats
    return RunSummary(
        robot=controller.robot.name,
        ticks=n_ticks,
        duration_s=(n_ticks - 1) * dt,
        invalid_samples=after.invalid_samples - stats_before.invalid_samples,
        rejected_jumps=after.rejected_jumps - stats_before.rejected_jumps,
        tracking_error_mm={k: _median_max(v, 1e3) for k, v in pos_err.items()},
        tracking_error_deg={k: _median_max(v, 180.0 / math.pi) for k, v in ori_err.items()},
        limit_violations=after.limit_violations - stats_before.limit_violations,
        velocity_violations=after.velocity_violations - stats_before.velocity_violations,
        acceleration_violations=after.acceleration_violations
        - stats_before.acceleration_violations,
        peak_acceleration=peak_acceleration,
        peak_jerk=peak_jerk,
        min_clearance_mm=1e3 * clearance if controller.clearance is not None else None,
        clearance_violations=after.clearance_violations - stats_before.clearance_violations,
        clearance_fallbacks=after.clearance_fallbacks - stats_before.clearance_fallbacks,
        qp_failures=after.qp_failures - stats_before.qp_failures,
        soft_fallbacks=after.soft_fallbacks - stats_before.soft_fallbacks,
        holds=after.holds - stats_before.holds,
        tick_us=_median_p99(stage["tick"]),
        stage_us={k: _median_p99(v) for k, v in stage.items()},
        self_collision=controller.self_collision is not None,
        mode_ticks=mode_ticks,
        arbitration_failures=after.arbitration_failures - stats_before.arbitration_failures,
        classification=(
            {"frame_accuracy": agreeing_ticks / labelled_ticks, "ticks": labelled_ticks}
            if labelled_ticks
            else None
        ),
        assist_metrics=assist.result(),
        engagements=engagements.result(),
        backend=controller.config.backend_label,
    )
