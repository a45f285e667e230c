"""Benchmark of the control tick: median and p99 per stage, per robot configuration.

All configurations run in one process on the same simulated-operator motion, taking
turns in blocks of 500 ticks, so their ratios are measured side by side. Stages: ``retarget``,
``policy`` (assistance policy, including the self-handover NLP), ``arbitration`` (the
NLP alone, on the ticks it runs), ``qp`` (placo solve, which includes the self-collision
distance queries when on), ``safety`` (verification, clamping, forward kinematics) and
``tick`` (the whole ``SharedController.step``). ``self_collision`` is the exact
all-pair distance query alone (a :class:`~qp_bimanual.safety.ClearanceMonitor` of its
own measuring the emitted command: one pinocchio ``computeDistances`` and the read-back),
timed outside the tick; the tick makes that query once (the safety stage's check, whose
distances the next tick's collision rows reuse).

Every robot runs plain mimicry (action ``null``) and full shared control (action
``lstm``: the online classifier recognises the action every tick, ``classify`` stage,
and the assistance policy follows it); the default robot also runs with each
assistance mode engaged for the whole run (a constant action label).
"""

from __future__ import annotations

import gc
import os
import platform
import time

import numpy as np

from qp_bimanual.actions import NULL_LABEL
from qp_bimanual.command import TIMED_STAGES

LSTM_ACTION = "lstm"  # configuration whose action the online classifier recognises
WARMUP_TICKS = 100
BLOCK_TICKS = 500  # configurations take turns in blocks of this many ticks (the first tick
# of a block runs with cold caches: keep that well under 1 % of the ticks, or it is the p99)


# (action, fixed-offset priority) benchmarked on the default robot: one per assistance
# mode (the left-hand variants are the same code with the sides swapped), and the hard
# fixed-offset variant beside the default soft one.
MODE_ACTIONS: tuple[tuple[str, str | None], ...] = (
    ("fixed_offset", None),
    ("fixed_offset", "hard"),
    ("right_hand_fixed", None),
    ("self_handover", None),
    ("right_hand_seeking", None),
)


def _configurations(robots: list[str] | None) -> list[tuple[str, bool, str, str | None]]:
    """(robot, self-collision, action, fixed-offset priority override) to benchmark."""
    from qp_bimanual.robot import DEFAULT_ROBOT, available_robots, load_description

    names = robots or [DEFAULT_ROBOT, *[r for r in available_robots() if r != DEFAULT_ROBOT]]
    configs: list[tuple[str, bool, str, str | None]] = []
    for name in names:
        description = load_description(name)
        if description.self_collision.pairs:
            configs.append((name, True, NULL_LABEL, None))
            configs.append((name, True, LSTM_ACTION, None))
            if name == DEFAULT_ROBOT:
                configs += [(name, True, action, prio) for action, prio in MODE_ACTIONS]
        configs.append((name, False, NULL_LABEL, None))
    return configs


class _Bench:
    """One configuration: its own robot model, controller and copy of the motion."""

    def __init__(
        self,
        robot_name: str,
        self_collision: bool,
        action: str,
        fixed_offset_priority: str | None,
        total_ticks: int,
        seed: int,
        model: str | None,
    ) -> None:
        from qp_bimanual.classifier import ActionClassifier
        from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL
        from qp_bimanual.controller import ControllerConfig, SharedController
        from qp_bimanual.operators import SimulatedOperatorSource
        from qp_bimanual.policy import AssistanceConfig
        from qp_bimanual.robot import load_robot
        from qp_bimanual.safety import ClearanceMonitor

        self.robot = load_robot(robot_name)
        self.self_collision = self_collision
        self._distances = ClearanceMonitor(load_robot(robot_name))
        self.action = action
        assistance = AssistanceConfig()
        if fixed_offset_priority is not None:
            assistance = AssistanceConfig(fixed_offset_priority=fixed_offset_priority)
        self.variant = "" if fixed_offset_priority is None else f" ({fixed_offset_priority})"
        shared = action == LSTM_ACTION
        self.controller = SharedController(
            self.robot,
            ControllerConfig(self_collision=self_collision, assistance=assistance),
            ActionClassifier.load(model or DEFAULT_MODEL) if shared else None,
        )
        self._step_action = None if shared else action  # None: the classifier decides
        dt = self.controller.config.dt
        source = SimulatedOperatorSource(duration=total_ticks * dt, seed=seed)
        # Frames are generated up front: the source is not part of the tick.
        self.frames = [(k * dt, source.frame_at(k * dt)) for k in range(total_ticks)]
        self.k = 0
        self.stages: dict[str, list[float]] = {key: [] for key in (*TIMED_STAGES, "self_collision")}

    def run(self, n: int) -> None:
        clock = time.perf_counter
        for _ in range(n):
            t, frame = self.frames[self.k]
            command = self.controller.step(frame, t, self._step_action)
            if self.self_collision:
                t0 = clock()
                self._distances.update(command.q)
                t_sc = (clock() - t0) * 1e6
            if self.k >= WARMUP_TICKS:
                for key, value in command.diagnostics.timing_us.items():
                    if key == "arbitration" and command.diagnostics.arbitration_ok is None:
                        continue  # the NLP did not run this tick
                    if key == "classify" and self._step_action is not None:
                        continue  # the action was given
                    self.stages[key].append(value)
                if self.self_collision:
                    self.stages["self_collision"].append(t_sc)
            self.k += 1

    def result(self) -> dict:
        stats = self.controller.stats
        return {
            "robot": self.robot.name,
            "action": self.action + self.variant,
            "dof": self.robot.n_joints,
            "self_collision": self.self_collision,
            "pairs": len(self.robot.description.self_collision.pairs) if self.self_collision else 0,
            "ticks": len(self.stages["tick"]),
            "stages_us": {
                key: {"median": float(np.median(v)), "p99": float(np.percentile(v, 99))}
                for key, v in self.stages.items()
                if v
            },
            "qp_failures": stats.qp_failures,
            "limit_violations": stats.limit_violations,
            "velocity_violations": stats.velocity_violations,
            "arbitration_failures": stats.arbitration_failures,
        }


def run_benchmarks(
    ticks: int = 3000, robots: list[str] | None = None, seed: int = 0, model: str | None = None
) -> dict:
    """Benchmark every configuration (``model``: the action classifier's file or packaged
    name, default the shipped model); returns a JSON-ready dict.

    The configurations are interleaved in blocks of ``BLOCK_TICKS`` ticks, round robin,
    so that the slow and fast phases of a shared machine fall on all of them alike and
    their ratios stay meaningful.
    """
    total = ticks + WARMUP_TICKS
    benches = [
        _Bench(name, sc, action, prio, total, seed, model)
        for name, sc, action, prio in _configurations(robots)
    ]
    gc.collect()
    for start in range(0, total, BLOCK_TICKS):
        for bench in benches:
            bench.run(min(BLOCK_TICKS, total - start))
    return {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
        f"{platform.python_implementation()} {platform.python_version()}",
        "ticks_per_configuration": ticks,
        "model": str(model or "the shipped model"),
        "results": [bench.result() for bench in benches],
    }


def format_table(results: dict) -> str:
    """Markdown table: one row per configuration, median / p99 per stage (µs)."""
    stages = (*TIMED_STAGES[:-1], "self_collision", "tick")
    header = (
        "| robot | DoF | self-collision (pairs) | action | "
        + " | ".join(f"{s} µs" for s in stages)
        + " |"
    )
    rule = "|" + "---|" * (4 + len(stages))
    rows = [header, rule]
    for r in results["results"]:
        cells = []
        for s in stages:
            v = r["stages_us"].get(s)
            cells.append(f"{v['median']:.1f} / {v['p99']:.1f}" if v else "–")
        sc = f"on ({r['pairs']})" if r["self_collision"] else "off"
        rows.append(
            f"| {r['robot']} | {r['dof']} | {sc} | {r['action']} | " + " | ".join(cells) + " |"
        )
    rows.append("")
    rows.append(
        f"median / p99 over {results['ticks_per_configuration']} ticks each; {results['machine']}"
    )
    return "\n".join(rows)
