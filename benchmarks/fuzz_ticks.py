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
  input with goals the robot can reach (:class:`_RecoveryJudge`). The clock counts a
  tick only when the hands are valid, no assistance mode is engaged or still fading
  out (the LSTM's choice: a hold keeps the hand off its mimicry goal by design, and a
  released mode's weight ramps down over its switching time) and the goals are
  reachable by continuous motion: differential IK from that tick's configuration on a
  separate model (placo: the controller's position and orientation weights, joint
  limits, velocity limits at the tick, self-collision as a hard constraint at the
  robot's margin; no acceleration limits; 50 iterations, 0.5 s of motion at full
  speed) gets within half the tolerance of them (5 mm / 2.5°, ``REACH_SHARE``; the
  verdicts with the whole tolerance are reported too, as ``verdicts_reach_share_1``).
  A solve placo refuses (``reference_infeasible``) counts the tick as reachable.
  Clutching and absorbed tracker jumps move the mapping, so the stream's goals wander,
  out of the workspace at times or behind a local minimum of the tracking error at
  the joint limits; a robot cannot track there, and no controller can be late for it.
  Reachability is only computed for waits that pass 0.5 s (every 5th tick of the
  wait, each sample standing for its 5 ticks). Reachable goals can still move away
  faster than an arm can follow: a late wait is checked again against the same
  reference fed the wait's goals tick by tick, with the robot's acceleration limits
  too (:meth:`_Reach.chase`). Verdicts:
  ``recovered``; ``not_recovered`` (more than 0.5 s of reachable goals, including
  waits cut short by the next burst, where the chasing reference was in time);
  ``outrun`` (late, and so was the chasing reference, an arm with the same velocity
  and acceleration limits: greedy differential IK, no planner, so this says the
  controller was not the slower of the two, not that no arm could); ``standoff``
  (late, the chasing reference in time, but not once it keeps the stand-off from
  self-collision the controller's rows keep at rest, ``_pair_standoffs``, the least of
  the pairs near contact: the goals were in time only for an arm that comes closer to
  the margin than the controller's collision rows let it); ``out_of_reach``
  (the next burst came before the goals had been reachable for 0.5 s of a longer
  wait); ``interrupted`` (the next burst came first, under 0.5 s counted). Of the
  recovered, ``recovered_after_unreachable`` counts those on time only because
  unreachable ticks were not counted.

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
# Goals count as reachable when the reference ends within this share of the tolerance
# (5 mm / 2.5°): a goal the reference meets only at the edge of the tolerance lies at the
# edge of the workspace or of the self-collision margin, where the controller's own
# stand-off (a few mm beyond the margin) decides. Verdicts at share 1 are reported too.
REACH_SHARE = 0.5  # [-]
SLACK = 1e-9  # [rad]


def _pair_standoffs(robot) -> np.ndarray:
    """(P,) [m] The distance beyond the margin at which the controller's collision rows
    hold each pair of the robot at rest: their linearisation buffer b + s·Σ_j c_ab,j
    a_max,j dt² (:func:`~qp_bimanual.tasks.limits.braking_row_bounds`: the step box at
    rest is ±a_max·dt²); from 2.1 mm (an upper arm and the torso) to 5.6 mm (hand to
    hand) on the default robot."""
    from qp_bimanual.controller import ControllerConfig
    from qp_bimanual.safety import ClearanceMonitor
    from qp_bimanual.tasks.limits import LINEARISATION_BUFFER, LINEARISATION_SHARE

    a_step = robot.a_max * ControllerConfig().dt ** 2
    motion = ClearanceMonitor(robot).coefficients @ a_step  # (P,) [m]
    return LINEARISATION_BUFFER + LINEARISATION_SHARE * motion


class _Reach:
    """Whether pose goals are reachable by continuous motion from a configuration: placo
    differential IK on a model of its own (the controller's task weights, joint limits,
    velocity limits at the controller's tick and placo's self-collision constraint, hard,
    at the robot's margin; no acceleration limits), iterated for the recovery time
    (0.5 s) of motion at full speed.

    Steps as large as a tick's keep the reference local, like the controller: a goal
    behind a local minimum of the tracking error under the joint limits (IK with
    unbounded Newton steps can jump out of it; a robot moving continuously cannot) is
    not one a controller can be late for."""

    ITERATIONS = 50  # [ticks] of steps of at most v_max·dt: RECOVERY_TIME

    def __init__(self, collision_priority: str = "hard") -> None:
        import placo

        from qp_bimanual.controller import ControllerConfig
        from qp_bimanual.hands import SIDES
        from qp_bimanual.robot import load_robot
        from qp_bimanual.safety import ClearanceMonitor

        self.robot = robot = load_robot("qpb-torso")
        self.solver = solver = placo.KinematicsSolver(robot.wrapper)
        solver.mask_fbase(True)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(True)
        solver.dt = ControllerConfig().dt
        self.tasks = [solver.add_frame_task(robot.ee_frame(side), np.eye(4)) for side in SIDES]
        # the controller's own trade-off of position against orientation: at the edge of
        # the workspace a goal is reachable only as that objective's optimum reaches it
        weights = ControllerConfig().weights
        for task in self.tasks:
            task.configure("goal", "soft", weights.position, weights.orientation)
        collisions = solver.add_avoid_self_collisions_constraint()
        # placo makes this constraint soft unless told otherwise: soft, the reference
        # passed through the margin (to 1 mm of clearance) and called goals behind it
        # reachable. "soft" stays selectable for the test that shows it.
        collisions.configure("self_collisions", collision_priority, 1.0)
        self.margin = robot.description.self_collision.margin  # [m]
        collisions.self_collisions_margin = self.margin
        collisions.self_collisions_trigger = robot.description.self_collision.trigger
        self.collisions = collisions
        solver.add_regularization_task(1e-6)
        self.infeasible = 0  # solves placo refused (hard rows infeasible from q)
        self.pair_standoffs = _pair_standoffs(robot)  # (P,) [m]
        self.standoff = float(self.pair_standoffs.min())  # [m] the least
        self.trigger = robot.description.self_collision.trigger  # [m]
        self.monitor = ClearanceMonitor(robot)  # the pairs' distances along a chase

    def run(self, q: np.ndarray, T_world_goal: np.ndarray) -> tuple[np.ndarray, bool]:
        """(configuration the reference ends at, whether every solve succeeded), from
        ``q`` toward the goals (2, 4, 4)."""
        robot = self.robot
        robot.set_q(q)
        for task, T in zip(self.tasks, T_world_goal):
            task.T_world_frame = T
        for _ in range(self.ITERATIONS):
            try:
                self.solver.solve(True)
            except RuntimeError:  # placo's hard collision rows infeasible from q
                self.infeasible += 1
                return robot.get_q(), False
            robot.wrapper.update_kinematics()
        return robot.get_q(), True

    def residual(self, q: np.ndarray, T_world_goal: np.ndarray) -> float:
        """How far the reference ends from the goals, as a share of the recovery
        tolerance: max(position / 10 mm, angle / 5°) over both arms (0: exactly)."""
        _, solved = self.run(q, T_world_goal)
        if not solved:
            return 0.0  # unproven: the wait counts against the controller
        return self._residual_now(T_world_goal)

    def chase(
        self, history: list[tuple[np.ndarray, np.ndarray, np.ndarray]], standoff: bool = False
    ) -> int:
        """[ticks] the reference needs to come within the recovery tolerance of goals
        that move as they did in a wait's ``history`` [(q, goals, last step)]: from its
        first configuration and step, one solve a tick toward that tick's goals, as an
        arm with the robot's velocity and acceleration limits (each solve's step within
        a_max·dt² of the last, through the model's position bounds as the controller's
        backend does). It does not brake for the joint limits or the margin: where the
        acceleration bound leaves no step that keeps the margin it stops dead (the solve
        again without that bound), which no real arm can. With ``standoff`` it keeps,
        each tick, the least at-rest stand-off of the pairs then closer than the trigger
        distance (:func:`_pair_standoffs`; placo takes one margin for all pairs, so the
        least: never more than the controller keeps of any of them) beyond the margin.
        ``len(history)`` if it never gets there, 0 if placo refuses a solve (unproven:
        the wait counts against the controller)."""
        robot = self.robot
        model = robot.wrapper.model
        lower, upper = model.lowerPositionLimit, model.upperPositionLimit
        a_step = robot.a_max * self.solver.dt**2
        q, step = history[0][0].copy(), history[0][2].copy()
        robot.set_q(q)
        try:
            for k, (_, goals, _) in enumerate(history[1:], start=1):
                for task, T in zip(self.tasks, goals):
                    task.T_world_frame = T
                self.collisions.self_collisions_margin = self.margin + (
                    self.standoff_at(q) if standoff else 0.0
                )
                lower[robot.q_cols] = np.clip(q + step - a_step, robot.q_lower, robot.q_upper)
                upper[robot.q_cols] = np.clip(q + step + a_step, robot.q_lower, robot.q_upper)
                try:
                    self.solver.solve(True)
                except RuntimeError:  # it cannot brake at the margin: let it stop dead
                    lower[robot.q_cols], upper[robot.q_cols] = robot.q_lower, robot.q_upper
                    try:
                        self.solver.solve(True)
                    except RuntimeError:
                        self.infeasible += 1
                        return 0
                robot.wrapper.update_kinematics()
                q_next = robot.get_q()
                q, step = q_next, q_next - q
                if self._residual_now(goals) <= 1.0:
                    return k
            return len(history)
        finally:
            lower[robot.q_cols], upper[robot.q_cols] = robot.q_lower, robot.q_upper
            self.collisions.self_collisions_margin = self.margin

    def standoff_at(self, q: np.ndarray) -> float:
        """[m] The least at-rest stand-off of the pairs closer than the trigger distance
        at ``q`` (the least of all pairs when none is)."""
        near = self.monitor.distances_at(q) < self.trigger
        return float(self.pair_standoffs[near].min()) if near.any() else self.standoff

    def _residual_now(self, T_world_goal: np.ndarray) -> float:
        """:meth:`residual` of the reference model's present configuration."""
        from qp_bimanual.geometry import pose_errors

        wrapper, robot = self.robot.wrapper, self.robot
        T_ee = np.array([wrapper.get_T_world_frame(robot.ee_frame(s)) for s in (0, 1)])
        position, angle = pose_errors(T_ee, T_world_goal)
        return max(position.max() / RECOVERED_POSITION, angle.max() / RECOVERED_ANGLE)


class _RecoveryJudge:
    """The recovery clock of one wait after a burst (see the module docstring), for
    each reach share: a counted tick's goals are reachable if the reference ends within
    that share of the tolerance."""

    STRIDE = 5  # [ticks] reachability sampled every STRIDE ticks of a long wait

    def __init__(self, reach: _Reach, deadline: int, kind: str, detail: dict) -> None:
        self.reach, self.deadline, self.kind, self.detail = reach, deadline, kind, detail
        # (q, goals, last step) of the counted ticks
        self.history: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.residuals: list[float] = []  # the reference's, per STRIDE samples
        self.chased: int | None = None  # [ticks] the reference's chase, once asked
        self.chased_standoff: int | None = None  # [ticks] the same keeping the stand-off

    def count(self, q: np.ndarray, T_world_goal: np.ndarray, step: np.ndarray) -> None:
        """One counted tick (hands valid, no mode engaged or fading, not yet
        tracking): the command's q, the goals and the step that reached q [rad]."""
        self.history.append((q, T_world_goal, step))
        if len(self.history) > self.deadline:
            # a long wait: sample reachability over the history up to now
            while len(self.residuals) * self.STRIDE < len(self.history):
                q_k, goals, _ = self.history[len(self.residuals) * self.STRIDE]
                self.residuals.append(self.reach.residual(q_k, goals))

    def waited(self, share: float, ticks: int | None = None) -> int:
        """[ticks] counted with reachable goals among the wait's first ``ticks`` (all of
        them by default; every tick, for a wait within the deadline)."""
        n = len(self.history) if ticks is None else min(ticks, len(self.history))
        if len(self.history) <= self.deadline:
            return n
        return sum(
            max(0, min(self.STRIDE, n - i * self.STRIDE))
            for i, residual in enumerate(self.residuals)
            if residual <= share
        )

    def verdict(self, ended_by_burst: bool, share: float) -> str:
        """The wait's verdict, as it ends by tracking or (``ended_by_burst``) not."""
        if self.waited(share) > self.deadline:
            if self.chased is None:
                self.chased = self.reach.chase(self.history)
            if self.waited(share, self.chased) > self.deadline:
                return "outrun"  # the goals outran the reference arm (same limits) too
            if self.chased_standoff is None:
                self.chased_standoff = self.reach.chase(self.history, standoff=True)
            # in time only by coming closer to self-collision than the controller may
            late = self.waited(share, self.chased_standoff) > self.deadline
            return "standoff" if late else "not_recovered"
        if not ended_by_burst:
            return "recovered"
        return "out_of_reach" if len(self.history) > self.deadline else "interrupted"


def _errors(command) -> dict:
    """Tracking errors of a command, for the diagnosis lists: [mm], [deg], [rad/s]."""
    d = command.diagnostics
    return {
        "position_mm": [round(1e3 * e, 1) for e in d.position_error_m.tolist()],
        "angle_deg": [round(math.degrees(e), 1) for e in d.orientation_error_rad.tolist()],
        "max_speed_rad_s": round(float(np.abs(command.dq).max()), 2),
        "clearance_mm": round(1e3 * d.clearance_m, 1),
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
        "outrun": 0,
        "standoff": 0,
        "out_of_reach": 0,
        "interrupted": 0,
        "recovered_after_unreachable": 0,
    }
    reach = _Reach()
    bursts: dict[str, int] = {}
    failed_recoveries: dict[str, int] = {}
    recovery_ticks: list[int] = []
    min_clearance = math.inf
    violations: list[dict] = []  # the first clearance violations, for diagnosis
    late: list[dict] = []  # the first late recoveries, for diagnosis
    q_prev, step_prev = controller.q.copy(), np.zeros(robot.n_joints)
    deadline = int(round(RECOVERY_TIME / dt))  # [ticks]
    judge: _RecoveryJudge | None = None  # the wait after the last burst, if any
    last_burst = None
    unreachable_ticks = 0
    verdicts = ("recovered", "not_recovered", "outrun", "standoff", "out_of_reach", "interrupted")
    strict = dict.fromkeys(verdicts, 0)

    def judged(judge: _RecoveryJudge, ended_by_burst: bool, k: int) -> None:
        nonlocal unreachable_ticks
        verdict = judge.verdict(ended_by_burst, REACH_SHARE)
        counts[verdict] += 1
        verdict_share_1 = judge.verdict(ended_by_burst, 1.0)
        strict[verdict_share_1] += 1
        waited = judge.waited(REACH_SHARE)
        unreachable_ticks += len(judge.history) - waited
        if verdict in ("recovered", "not_recovered"):
            recovery_ticks.append(waited)
        if verdict == "recovered" and len(judge.history) > deadline:
            counts["recovered_after_unreachable"] += 1  # on time only counting reachable
        if verdict == "not_recovered":
            failed_recoveries[judge.kind] = failed_recoveries.get(judge.kind, 0) + 1
        late_kinds = ("not_recovered", "outrun", "standoff")
        if (verdict in late_kinds or verdict_share_1 in late_kinds) and len(late) < 40:
            late.append(
                dict(
                    judge.detail,
                    burst=judge.kind,
                    judged_tick=k,
                    verdict=verdict,
                    verdict_reach_share_1=verdict_share_1,
                    reference_wait_ticks=judge.chased,  # [ticks] the chasing reference's
                    standoff_reference_wait_ticks=judge.chased_standoff,
                )
            )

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
            if judge is not None:  # the next burst came first
                judged(judge, True, k)
                judge = None
        if tick.burst_end:
            counts["bursts"] += 1
            bursts[last_burst] = bursts.get(last_burst, 0) + 1
            judge = _RecoveryJudge(
                reach, deadline, last_burst, {"burst_end_tick": k, "error_at_end": _errors(command)}
            )
        if judge is not None:
            d = command.diagnostics
            valid = not d.invalid_hands.any()
            tracking = (
                bool(command.engaged.all())
                and valid
                and float(d.position_error_m.max()) <= RECOVERED_POSITION
                and float(d.orientation_error_rad.max()) <= RECOVERED_ANGLE
            )
            if tracking:
                judged(judge, False, k)
                judge = None
            elif d.mode is None and not d.mode_blend and valid:  # no mode, none fading
                judge.count(q, np.array(command.T_world_goal), step)
                if len(judge.history) == deadline + 1:
                    judge.detail["error_at_deadline"] = _errors(command)
    wall = time.perf_counter() - t0
    if judge is not None:  # the run ended while waiting: judge what there was
        judged(judge, True, k)
    stats = controller.stats
    return {
        "seed": seed,
        **counts,
        "min_clearance_mm": 1e3 * min_clearance,
        "bursts_by_kind": bursts,
        "failed_recoveries_by_kind": failed_recoveries,
        "recovery_ticks": recovery_ticks,
        "unreachable_s": unreachable_ticks * dt,
        "reference_infeasible": reach.infeasible,
        "verdicts_reach_share_1": strict,
        "first_clearance_violations": violations,
        "first_late_recoveries": late,
        "controller": {
            "qp_failures": stats.qp_failures,
            "holds": stats.holds,
            "non_finite_outputs": stats.non_finite_outputs,
            "clearance_fallbacks": stats.clearance_fallbacks,
            "coordinated_brakes": stats.coordinated_brakes,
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
