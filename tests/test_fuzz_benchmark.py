"""The 10⁶-tick fuzz benchmark's recovery judge (``benchmarks/fuzz_ticks.py``): its
clock counts only ticks with goals the robot can reach, and it can fail."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

DEADLINE = 50  # [ticks]


@pytest.fixture(scope="module")
def fuzz_ticks():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "fuzz_ticks.py"
    spec = importlib.util.spec_from_file_location("fuzz_ticks", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Reach:
    """The reference meets the goals from tick ``from_tick`` of the wait on (the tick
    is q[0]), and ends at ``edge`` of the tolerance before; chasing the wait's goals it
    comes within the tolerance after ``chase_ticks`` (default: at once), keeping the
    stand-off after ``standoff_ticks`` (default: the same)."""

    def __init__(
        self,
        from_tick: float,
        edge: float = 3.0,
        chase_ticks: int = 1,
        standoff_ticks: int | None = None,
    ) -> None:
        self.from_tick, self.edge, self.calls = from_tick, edge, 0
        self.chase_ticks = chase_ticks
        self.standoff_ticks = chase_ticks if standoff_ticks is None else standoff_ticks

    def residual(self, q: np.ndarray, goals: np.ndarray) -> float:
        self.calls += 1
        return 0.0 if q[0] >= self.from_tick else self.edge

    def chase(self, history: list, standoff: bool = False) -> int:
        return min(self.standoff_ticks if standoff else self.chase_ticks, len(history))


def _wait(
    fuzz_ticks, reach: _Reach, ticks: int, ended_by_burst: bool = False, share: float = 0.5
) -> str:
    judge = fuzz_ticks._RecoveryJudge(reach, DEADLINE, "teleport", {})
    for k in range(ticks):
        judge.count(np.array([float(k)]), np.eye(4)[None], np.zeros(1))
    return judge.verdict(ended_by_burst, share)


def test_a_wait_within_the_deadline_recovers_without_a_reach_query(fuzz_ticks) -> None:
    reach = _Reach(from_tick=np.inf)
    assert _wait(fuzz_ticks, reach, DEADLINE) == "recovered" and reach.calls == 0


def test_a_long_wait_for_reachable_goals_is_late(fuzz_ticks) -> None:
    """The negative control: reachable all along, 0.6 s waited: not recovered, also when
    the next burst cuts the wait short."""
    assert _wait(fuzz_ticks, _Reach(from_tick=0), 60) == "not_recovered"
    assert _wait(fuzz_ticks, _Reach(from_tick=0), 60, ended_by_burst=True) == "not_recovered"


def test_only_ticks_with_reachable_goals_count(fuzz_ticks) -> None:
    """Goals out of reach for the first 0.6 s, then 0.4 s more of waiting: on time;
    0.6 s more: late (each reach sample stands for its 5 ticks)."""
    assert _wait(fuzz_ticks, _Reach(from_tick=60), 100) == "recovered"
    assert _wait(fuzz_ticks, _Reach(from_tick=60), 125) == "not_recovered"
    # the next burst comes before the goals were reachable for 0.5 s of a long wait
    assert _wait(fuzz_ticks, _Reach(from_tick=60), 100, ended_by_burst=True) == "out_of_reach"
    assert _wait(fuzz_ticks, _Reach(from_tick=0), 20, ended_by_burst=True) == "interrupted"


def test_goals_the_reference_meets_only_at_the_edge_count_at_share_one(fuzz_ticks) -> None:
    """A reference ending at 0.8 of the tolerance: unreachable at the default share
    (half), reachable at share 1, where the same long wait is late."""
    assert fuzz_ticks.REACH_SHARE == 0.5
    assert _wait(fuzz_ticks, _Reach(from_tick=np.inf, edge=0.8), 60, True) == "out_of_reach"
    assert _wait(fuzz_ticks, _Reach(np.inf, edge=0.8), 60, True, share=1.0) == "not_recovered"


def test_the_reference_keeps_the_self_collision_margin(fuzz_ticks) -> None:
    """A goal behind the torso: the reference stops at the margin (exact clearance, on a
    monitor of its own) and calls the goal unreachable. The control: with placo's
    default, a soft constraint, the same reference drives the arm into the torso."""
    from qp_bimanual.robot import load_robot
    from qp_bimanual.safety import CLEARANCE_TOLERANCE, ClearanceMonitor

    robot = load_robot("qpb-torso")
    monitor, margin = ClearanceMonitor(robot), robot.description.self_collision.margin
    q = robot.q_ready.copy()
    robot.set_q(q)
    robot.wrapper.update_kinematics()
    goals = np.array([robot.wrapper.get_T_world_frame(robot.ee_frame(s)) for s in (0, 1)])
    goals[0, :3, 3] = [0.15, 0.0, 1.0]  # [m] inside the torso's margin
    hard, soft = fuzz_ticks._Reach(), fuzz_ticks._Reach("soft")
    q_hard, solved = hard.run(q, goals)
    assert solved
    assert monitor.clearance_at(q_hard) >= margin - CLEARANCE_TOLERANCE
    assert hard.residual(q, goals) > 2.0  # more than 20 mm short: not reachable
    q_soft, _ = soft.run(q, goals)
    assert monitor.clearance_at(q_soft) < 0.5 * margin


def test_a_late_wait_is_outrun_only_when_the_chasing_reference_is_late_too(fuzz_ticks) -> None:
    assert _wait(fuzz_ticks, _Reach(from_tick=0, chase_ticks=DEADLINE), 60) == "not_recovered"
    assert _wait(fuzz_ticks, _Reach(from_tick=0, chase_ticks=DEADLINE + 1), 60) == "outrun"
    # the chase is clocked like the controller: only ticks with reachable goals count
    late_chase = _Reach(from_tick=20, chase_ticks=DEADLINE + 10)
    assert _wait(fuzz_ticks, late_chase, 80) == "not_recovered"
    assert _wait(fuzz_ticks, _Reach(from_tick=20, chase_ticks=DEADLINE + 25), 80) == "outrun"


def test_a_late_wait_is_standoff_only_when_the_chase_needs_the_controllers_standoff(
    fuzz_ticks,
) -> None:
    """In time only for a reference that comes closer to self-collision than the
    controller may: ``standoff``; the negative control: the chase keeping the stand-off
    in time too leaves it ``not_recovered``, and a late plain chase stays ``outrun``."""
    in_time, late = DEADLINE, DEADLINE + 1
    assert _wait(fuzz_ticks, _Reach(0, chase_ticks=5, standoff_ticks=late), 60) == "standoff"
    assert _wait(fuzz_ticks, _Reach(0, chase_ticks=5, standoff_ticks=in_time), 60) == (
        "not_recovered"
    )
    assert _wait(fuzz_ticks, _Reach(0, chase_ticks=late, standoff_ticks=late), 60) == "outrun"


def test_the_chasing_reference_catches_a_slow_goal_and_not_a_fast_one(fuzz_ticks) -> None:
    """The right hand's goal 40 mm off, then moving along y at 0.05 m/s (caught
    within a few ticks) or at 5 m/s (faster than the arm's joints can go)."""
    from qp_bimanual.robot import load_robot

    robot = load_robot("qpb-torso")
    q = robot.q_ready.copy()
    robot.set_q(q)
    robot.wrapper.update_kinematics()
    T_ee = np.array([robot.wrapper.get_T_world_frame(robot.ee_frame(s)) for s in (0, 1)])
    reach, dt = fuzz_ticks._Reach(), 0.01
    waits = {}
    for speed in (0.05, 5.0):  # [m/s]
        history = []
        for k in range(60):
            goals = T_ee.copy()
            goals[0, 0, 3] += 0.04  # [m]
            goals[0, 1, 3] += speed * dt * k
            history.append((q, goals, np.zeros_like(q)))
        waits[speed] = reach.chase(history)
    assert waits[0.05] < 20
    assert waits[5.0] == 60


def test_the_standoff_chase_keeps_what_the_controller_keeps(fuzz_ticks) -> None:
    """Hands pushed through each other and held: the controller holds its arms at least
    the least stand-off beyond the margin (the stand-off is a property of its rows, not
    of the judge), and so does the chasing reference with ``standoff``; without it the
    reference closes to the margin (the control)."""
    from conftest import REST_HANDS, hand_frame

    from qp_bimanual.controller import ControllerConfig, SharedController
    from qp_bimanual.robot import load_robot
    from qp_bimanual.safety import ClearanceMonitor

    robot = load_robot("qpb-torso")
    controller, exact = SharedController(robot, ControllerConfig()), ClearanceMonitor(robot)
    margin, reach = controller.self_collision.margin, fuzz_ticks._Reach()
    assert 0.001 < reach.standoff < margin
    hands = REST_HANDS.copy()
    history = []
    for k in range(300):
        pushed = min(k / 100, 1.0) * 0.25  # [m] each hand toward and past the other
        hands[:, 1] = REST_HANDS[:, 1] - np.sign(REST_HANDS[:, 1]) * pushed
        command = controller.step(hand_frame(k * 0.01, hands))
        if k >= 200:  # at rest, pressed together
            history.append((command.q, np.array(command.T_world_goal), command.dq * 0.01))
    assert np.abs(command.dq).max() < 1e-3  # at rest
    held = exact.clearance_at(command.q)
    assert held >= margin + reach.standoff - 2e-4, held
    ends = {}
    for standoff in (False, True):
        reach.chase(history, standoff=standoff)
        ends[standoff] = exact.clearance_at(reach.robot.get_q())
    assert ends[True] >= margin + reach.standoff - 2e-4, ends
    assert ends[False] < margin + 0.5 * reach.standoff, ends
