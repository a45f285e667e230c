"""Benchmark of the control tick: median and p99 per stage, per robot configuration.

All configurations run in one process, one after the other, on the same scripted
two-hand motion, so their ratios are measured side by side. Stages: ``retarget``,
``policy``, ``qp`` (placo solve, which includes the self-collision distance queries
when on), ``safety`` (verification, clamping, forward kinematics) and ``tick`` (the
whole ``SharedController.step``). ``self_collision`` is the pair-distance query alone
(``RobotWrapper.distances()`` on the same configuration), timed outside the tick, to
show what collision avoidance costs inside ``qp``.
"""

from __future__ import annotations

import gc
import os
import platform
import time

import numpy as np

from qp_bimanual.command import TIMED_STAGES

WARMUP_TICKS = 100


def _configurations(robots: list[str] | None) -> list[tuple[str, bool]]:
    from qp_bimanual.robot import DEFAULT_ROBOT, available_robots, load_description

    names = robots or [DEFAULT_ROBOT, *[r for r in available_robots() if r != DEFAULT_ROBOT]]
    configs: list[tuple[str, bool]] = []
    for name in names:
        description = load_description(name)
        if description.self_collision.pairs:
            configs.append((name, True))
        configs.append((name, False))
    return configs


def bench_configuration(robot_name: str, self_collision: bool, ticks: int, seed: int) -> dict:
    """Run ``ticks`` ticks of the scripted demo motion and time every stage."""
    from qp_bimanual.controller import ControllerConfig, SharedController
    from qp_bimanual.input.sources import ScriptedBimanualSource
    from qp_bimanual.robot import load_robot

    robot = load_robot(robot_name)
    controller = SharedController(robot, ControllerConfig(self_collision=self_collision))
    dt = controller.config.dt
    source = ScriptedBimanualSource(duration=(ticks + WARMUP_TICKS) * dt, seed=seed)
    stages: dict[str, list[float]] = {k: [] for k in (*TIMED_STAGES, "self_collision")}
    distances = robot.wrapper.distances
    clock = time.perf_counter
    gc.collect()
    for k in range(ticks + WARMUP_TICKS):
        t = k * dt
        command = controller.step(source.frame_at(t), t)
        if self_collision:
            t0 = clock()
            distances()
            t_sc = (clock() - t0) * 1e6
        if k < WARMUP_TICKS:
            continue
        for key, value in command.diagnostics.timing_us.items():
            stages[key].append(value)
        if self_collision:
            stages["self_collision"].append(t_sc)
    stats = controller.stats
    return {
        "robot": robot_name,
        "dof": robot.n_joints,
        "self_collision": self_collision,
        "pairs": len(robot.description.self_collision.pairs) if self_collision else 0,
        "ticks": ticks,
        "stages_us": {
            key: {"median": float(np.median(v)), "p99": float(np.percentile(v, 99))}
            for key, v in stages.items()
            if v
        },
        "qp_failures": stats.qp_failures,
        "limit_violations": stats.limit_violations,
        "velocity_violations": stats.velocity_violations,
    }


def run_benchmarks(ticks: int = 3000, robots: list[str] | None = None, seed: int = 0) -> dict:
    """Benchmark every configuration; returns a JSON-ready dict."""
    results = [bench_configuration(name, sc, ticks, seed) for name, sc in _configurations(robots)]
    return {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
        f"{platform.python_implementation()} {platform.python_version()}",
        "ticks_per_configuration": ticks,
        "results": results,
    }


def format_table(results: dict) -> str:
    """Markdown table: one row per configuration, median / p99 per stage (µs)."""
    stages = (*TIMED_STAGES[:-1], "self_collision", "tick")
    header = (
        "| robot | DoF | self-collision (pairs) | " + " | ".join(f"{s} µs" for s in stages) + " |"
    )
    rule = "|" + "---|" * (3 + len(stages))
    rows = [header, rule]
    for r in results["results"]:
        cells = []
        for s in stages:
            v = r["stages_us"].get(s)
            cells.append(f"{v['median']:.1f} / {v['p99']:.1f}" if v else "–")
        sc = f"on ({r['pairs']})" if r["self_collision"] else "off"
        rows.append(f"| {r['robot']} | {r['dof']} | {sc} | " + " | ".join(cells) + " |")
    rows.append("")
    rows.append(
        f"median / p99 over {results['ticks_per_configuration']} ticks each; {results['machine']}"
    )
    return "\n".join(rows)
