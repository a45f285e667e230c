"""Adversarial ticks through the shared controller, checked from outside.

    python benchmarks/fuzz_ticks.py --ticks 1000000 --jobs 2 [--json out.json]

Each job drives its own controller (default robot, shared control with the shipped
LSTM, every assistance mode on) with :class:`~qp_bimanual.input.adversarial.
AdversarialStream` (reachable motion broken by teleports, NaN and huge-value bursts,
frames that claim NaN is valid, frozen and noisy trackers, unreachable reaches, random
clutching and random action storms), and checks every emitted command independently
of the controller's own counters:

* finite q and dq; q within [q_min, q_max]; |Δq| ≤ v_max·dt; |Δq − Δq_prev| ≤ a_max·dt²
  (each with 1e-9 rad of slack);
* self-collision clearance ≥ margin − CLEARANCE_TOLERANCE, measured exactly over all
  pairs on a separate model every ``--clearance-every`` ticks (default every tick);
* exceptions out of ``step`` (counted; the loop goes on);
* recovery: after every burst, the first tick at which both arms are engaged, valid
  and within 10 mm / 5° of their goals, and whether it comes within 0.5 s of valid
  input. Ticks with an assistance mode engaged (the LSTM's choice: a hold keeps the
  hand off its mimicry goal by design) do not count towards the wait. A burst not
  recovered at 0.5 s is judged against what the robot can reach at all: IK iterated to
  convergence from the current configuration on a separate model (placo: joint limits
  and self-collision, no velocity or acceleration limits). If even that stays more than
  10 mm / 5° from the goals (clutching and absorbed tracker jumps move the mapping, so
  the stream's goals wander, out of reach at times), the burst is counted as
  ``out_of_reach`` rather than ``not_recovered``.

Exit status 1 when any violation, exception or non-finite command occurred.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

RECOVERY_TIME = 0.5  # [s]
RECOVERED_POSITION = 0.010  # [m]
RECOVERED_ANGLE = math.radians(5.0)  # [rad]
SLACK = 1e-9  # [rad]


class _Reach:
    """Whether pose goals are reachable at all: placo IK iterated to convergence from a
    configuration, on a model of its own (joint limits and placo's self-collision
    constraint; no velocity or acceleration limits)."""

    ITERATIONS = 80

    def __init__(self) -> None:
        import placo

        from qp_bimanual.hands import SIDES
        from qp_bimanual.robot import load_robot

        self.robot = robot = load_robot("qpb-torso")
        self.solver = solver = placo.KinematicsSolver(robot.wrapper)
        solver.mask_fbase(True)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(False)
        self.tasks = [solver.add_frame_task(robot.ee_frame(side), np.eye(4)) for side in SIDES]
        for task in self.tasks:
            task.configure("goal", "soft", 1.0, 0.1)
        collisions = solver.add_avoid_self_collisions_constraint()
        collisions.self_collisions_margin = robot.description.self_collision.margin
        collisions.self_collisions_trigger = robot.description.self_collision.trigger
        solver.add_regularization_task(1e-6)

    def reachable(self, q: np.ndarray, T_world_goal: np.ndarray) -> bool:
        from qp_bimanual.geometry import pose_errors

        robot = self.robot
        robot.set_q(q)
        for task, T in zip(self.tasks, T_world_goal):
            task.T_world_frame = T
        for _ in range(self.ITERATIONS):
            try:
                self.solver.solve(True)
            except RuntimeError:  # placo's hard collision rows infeasible from q
                return True  # unproven: the late recovery counts against the controller
            robot.wrapper.update_kinematics()
        T_ee = np.array([robot.wrapper.get_T_world_frame(robot.ee_frame(s)) for s in (0, 1)])
        position, angle = pose_errors(T_ee, T_world_goal)
        return bool(position.max() <= RECOVERED_POSITION and angle.max() <= RECOVERED_ANGLE)


def _errors(command) -> dict:
    """Tracking errors of a command, for the diagnosis lists: [mm], [deg], [rad/s]."""
    d = command.diagnostics
    return {
        "position_mm": [round(1e3 * e, 1) for e in d.position_error_m.tolist()],
        "angle_deg": [round(math.degrees(e), 1) for e in d.orientation_error_rad.tolist()],
        "max_speed_rad_s": round(float(np.abs(command.dq).max()), 2),
        "mode": d.mode,
    }


def fuzz(seed: int, ticks: int, clearance_every: int = 1) -> dict:
    """One job: ``ticks`` adversarial ticks with seed ``seed``; returns the counters."""
    from qp_bimanual.classifier import ActionClassifier
    from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL
    from qp_bimanual.controller import ControllerConfig, SharedController
    from qp_bimanual.input.adversarial import AdversarialStream
    from qp_bimanual.robot import load_robot
    from qp_bimanual.safety import CLEARANCE_TOLERANCE, ClearanceMonitor

    robot = load_robot("qpb-torso")
    controller = SharedController(robot, ControllerConfig(), ActionClassifier.load(DEFAULT_MODEL))
    checker = ClearanceMonitor(load_robot("qpb-torso"))
    margin = controller.self_collision.margin
    dt = controller.config.dt
    a_step, v_step = robot.a_max * dt * dt, robot.v_max * dt
    counts = {
        "ticks": 0,
        "position_violations": 0,
        "velocity_violations": 0,
        "acceleration_violations": 0,
        "clearance_violations": 0,
        "clearance_checks": 0,
        "non_finite_commands": 0,
        "exceptions": 0,
        "bursts": 0,
        "recovered": 0,
        "not_recovered": 0,
        "out_of_reach": 0,
    }
    reach = _Reach()
    bursts: dict[str, int] = {}
    failed_recoveries: dict[str, int] = {}
    recovery_ticks: list[int] = []
    min_clearance = math.inf
    violations: list[dict] = []  # the first clearance violations, for diagnosis
    late: list[dict] = []  # the first late recoveries, for diagnosis
    late_detail: dict = {}
    q_prev, step_prev = controller.q.copy(), np.zeros(robot.n_joints)
    waiting: tuple[str, int] | None = None  # burst kind, ticks since it ended
    deadline = int(round(RECOVERY_TIME / dt))  # [ticks]
    out_of_reach: bool | None = None  # the waited-on goals out of reach at the deadline
    last_burst = None
    t0 = time.perf_counter()
    for k, tick in enumerate(AdversarialStream(seed, dt).ticks(ticks)):
        if tick.clutch is not None:
            kind, sides = tick.clutch
            (controller.engage if kind == "engage" else controller.disengage)(sides)
        try:
            command = controller.step(tick.frame, tick.t, tick.action)
        except Exception as exc:  # noqa: BLE001 - counting them is the point
            counts["exceptions"] += 1
            if counts["exceptions"] <= 3:
                print(f"seed {seed} tick {k}: {type(exc).__name__}: {exc}", file=sys.stderr)
            continue
        counts["ticks"] += 1
        q = command.q
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(command.dq))):
            counts["non_finite_commands"] += 1
            continue
        step = q - q_prev
        counts["position_violations"] += int(
            np.count_nonzero((q < robot.q_lower - SLACK) | (q > robot.q_upper + SLACK))
        )
        counts["velocity_violations"] += int(np.count_nonzero(np.abs(step) > v_step + SLACK))
        counts["acceleration_violations"] += int(
            np.count_nonzero(np.abs(step - step_prev) > a_step + SLACK)
        )
        q_prev, step_prev = q, step
        if k % clearance_every == 0:
            clearance = checker.clearance_at(q)
            counts["clearance_checks"] += 1
            min_clearance = min(min_clearance, clearance)
            if clearance < margin - CLEARANCE_TOLERANCE:
                counts["clearance_violations"] += 1
                if len(violations) < 20:
                    d = command.diagnostics
                    violations.append(
                        {
                            "tick": k,
                            "clearance_mm": 1e3 * clearance,
                            "burst": tick.burst,
                            "qp_status": d.qp_status,
                            "mode": d.mode,
                            "max_speed_rad_s": float(np.abs(command.dq).max()),
                        }
                    )
        # recovery after each burst
        if tick.burst is not None:
            last_burst = tick.burst
            waiting = None
        if tick.burst_end:
            counts["bursts"] += 1
            bursts[last_burst] = bursts.get(last_burst, 0) + 1
            waiting = (last_burst, 0)
            out_of_reach = None
            late_detail = {"burst_end_tick": k, "error_at_end": _errors(command)}
        if waiting is not None:
            kind, waited = waiting
            d = command.diagnostics
            tracking = (
                bool(command.engaged.all())
                and not d.invalid_hands.any()
                and float(d.position_error_m.max()) <= RECOVERED_POSITION
                and float(d.orientation_error_rad.max()) <= RECOVERED_ANGLE
            )
            if not tracking and waited > deadline and out_of_reach is None:
                out_of_reach = not reach.reachable(q, command.T_world_goal)
                late_detail["error_at_deadline"] = _errors(command)
            if tracking:
                overdue = waited > deadline
                verdict = "not_recovered" if overdue else "recovered"
                if overdue and out_of_reach is True:
                    verdict = "out_of_reach"
                counts[verdict] += 1
                recovery_ticks.append(waited)
                if verdict == "not_recovered":
                    failed_recoveries[kind] = failed_recoveries.get(kind, 0) + 1
                    if len(late) < 20:
                        late.append(dict(late_detail, burst=kind, recovered_tick=k))
                waiting = None
            elif d.mode is None and not d.invalid_hands.any():
                waiting = (kind, waited + 1)
    wall = time.perf_counter() - t0
    if waiting is not None:  # the run ended while waiting: judge what there was
        overdue = waiting[1] > deadline
        counts[
            "recovered" if not overdue else "out_of_reach" if out_of_reach else "not_recovered"
        ] += 1
    stats = controller.stats
    return {
        "seed": seed,
        **counts,
        "min_clearance_mm": 1e3 * min_clearance,
        "bursts_by_kind": bursts,
        "failed_recoveries_by_kind": failed_recoveries,
        "recovery_ticks": recovery_ticks,
        "first_clearance_violations": violations,
        "first_late_recoveries": late,
        "controller": {
            "qp_failures": stats.qp_failures,
            "holds": stats.holds,
            "non_finite_outputs": stats.non_finite_outputs,
            "clearance_fallbacks": stats.clearance_fallbacks,
            "rejected_jumps": stats.rejected_jumps,
            "relatches": stats.relatches,
            "invalid_samples": stats.invalid_samples,
            "lstm_rows_refused": controller.classifier.non_finite_rows,
        },
        "wall_s": wall,
    }


def _merge(results: list[dict]) -> dict:
    total: dict = {"jobs": len(results), "seeds": [r["seed"] for r in results]}
    for key, value in results[0].items():
        if key in ("seed", "recovery_ticks"):
            continue
        if key in ("first_clearance_violations", "first_late_recoveries"):
            total[key] = [dict(v, seed=r["seed"]) for r in results for v in r[key]]
            continue
        if isinstance(value, dict):
            merged: dict = {}
            for r in results:
                for k, v in r[key].items():
                    merged[k] = merged.get(k, 0) + v
            total[key] = merged
        elif key == "min_clearance_mm":
            total[key] = min(r[key] for r in results)
        elif key == "wall_s":
            total[key] = max(r[key] for r in results)
        else:
            total[key] = sum(r[key] for r in results)
    waits = np.concatenate([np.asarray(r["recovery_ticks"], dtype=float) for r in results])
    dt = 0.01
    total["recovery_s"] = (
        {
            "median": float(np.median(waits) * dt),
            "p99": float(np.percentile(waits, 99) * dt),
            "max": float(waits.max() * dt),
        }
        if len(waits)
        else None
    )
    return total


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=1_000_000, help="total ticks")
    parser.add_argument("--jobs", type=int, default=2, help="processes")
    parser.add_argument("--seed", type=int, default=0, help="first seed (one per job)")
    parser.add_argument("--clearance-every", type=int, default=1, metavar="N")
    parser.add_argument("--json", metavar="PATH", help="also write the summary as JSON")
    args = parser.parse_args(argv)
    per_job = -(-args.ticks // args.jobs)
    seeds = [args.seed + j for j in range(args.jobs)]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(
            pool.map(fuzz, seeds, [per_job] * args.jobs, [args.clearance_every] * args.jobs)
        )
    summary = _merge(results)
    text = json.dumps(summary, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    bad = sum(
        summary[key]
        for key in (
            "position_violations",
            "velocity_violations",
            "acceleration_violations",
            "clearance_violations",
            "non_finite_commands",
            "exceptions",
        )
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
