"""Properties of the QP IK step and of the shared controller on the default robot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import REST_HANDS, hand_frame
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.geometry import axis_angle_to_matrix, pose_error
from qp_bimanual.hands import SIDES, HandFrame, Side
from qp_bimanual.tasks import EndEffectorPose, JointVelocityLimits, TaskSet


def test_goal_equal_to_current_pose_gives_zero_joint_motion(controller: SharedController) -> None:
    """Holding the hands still (goal = current end-effector pose) commands zero velocity."""
    for k in range(50):
        command = controller.step(hand_frame(k * 0.01, REST_HANDS))
        assert np.max(np.abs(command.dq)) < 1e-9
    assert np.allclose(command.q, controller.robot.q_ready, atol=1e-12)


def test_reachable_goal_converges(controller: SharedController) -> None:
    """A 6 cm / 15° hand displacement is tracked to < 0.5 mm and < 0.1° within 1.5 s."""
    controller.step(hand_frame(0.0, REST_HANDS))
    R = np.stack([axis_angle_to_matrix(np.array([0.0, 1.0, 1.0]), math.radians(15))] * 2)
    moved = REST_HANDS + np.array([[0.06, 0.0, 0.03], [0.04, -0.03, -0.02]])
    for k in range(1, 151):
        command = controller.step(hand_frame(k * 0.01, moved, R))
    for side in SIDES:
        dp, dr = pose_error(command.T_world_ee[side], command.T_world_goal[side])
        assert dp < 5e-4
        assert math.degrees(dr) < 0.1


def test_engage_latches_goal_at_current_end_effector(default_robot) -> None:
    """At engage the goal equals the current end-effector pose wherever the hands are."""
    controller = SharedController(default_robot, ControllerConfig())
    far_hands = REST_HANDS + np.array([0.3, -0.1, 0.4])  # the operator stands anywhere
    command = controller.step(hand_frame(0.0, far_hands))
    for side in SIDES:
        dp, dr = pose_error(command.T_world_goal[side], default_robot.T_world_ee(side))
        assert dp < 1e-12 and dr < 1e-7
    assert np.max(np.abs(command.dq)) < 1e-9


def test_clutch_and_reengage_do_not_jump(controller: SharedController) -> None:
    """Goals freeze while clutched and restart from the end effector on re-engage."""

    def moving(k: int) -> np.ndarray:
        return REST_HANDS + np.array([0.1 * math.sin(0.02 * k), 0.0, 0.05 * math.sin(0.03 * k)])

    for k in range(100):
        controller.step(hand_frame(k * 0.01, moving(k)))
    controller.disengage()
    frozen = controller.step(hand_frame(1.0, moving(100))).T_world_goal
    for k in range(101, 200):  # the operator keeps moving while clutched out
        command = controller.step(hand_frame(k * 0.01, moving(k) + 0.002 * (k - 100)))
        assert np.array_equal(command.T_world_goal, frozen)
    ee_before, dq_before = command.T_world_ee.copy(), command.dq
    controller.engage()
    command = controller.step(hand_frame(2.0, moving(200) + 0.2))
    for side in SIDES:
        dp, dr = pose_error(command.T_world_goal[side], ee_before[side])
        assert dp < 1e-12 and dr < 1e-7
    # No jump: only the very light posture pull re-balances (< 0.01 rad/s, v_max ≈ 2 rad/s).
    assert np.max(np.abs(command.dq - dq_before)) < 1e-2


def test_invalid_samples_hold_the_goal_and_are_counted(controller: SharedController) -> None:
    """A NaN pose or a zero quaternion holds that hand's goal; the tick is counted."""
    controller.step(hand_frame(0.0, REST_HANDS))
    moved = REST_HANDS + np.array([0.05, 0.0, 0.0])
    goal = controller.step(hand_frame(0.01, moved)).T_world_goal
    nan_pos = moved.copy()
    nan_pos[Side.LEFT, 1] = np.nan
    bad = [
        HandFrame.from_poses(0.02, nan_pos, np.array([[0, 0, 0, 1.0], [0, 0, 0, 1.0]])),
        HandFrame.from_poses(0.03, moved + 0.1, np.array([[0, 0, 0, 0.0], [0, 0, 0, 1.0]])),
    ]
    before = controller.stats.invalid_samples
    for frame in bad:
        command = controller.step(frame)
        assert np.array_equal(command.T_world_goal[Side.LEFT], goal[Side.LEFT])
        assert command.diagnostics.invalid_hands[Side.LEFT]
    assert controller.stats.invalid_samples == before + 2


def test_tracker_jump_is_absorbed(controller: SharedController) -> None:
    """A 0.5 m tracker jump in one sample does not move the goal; later motion is followed."""
    controller.step(hand_frame(0.0, REST_HANDS))
    goal = controller.step(hand_frame(0.01, REST_HANDS)).T_world_goal
    jumped = REST_HANDS + np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    command = controller.step(hand_frame(0.02, jumped))
    assert command.diagnostics.rejected_jumps[Side.LEFT]
    assert np.allclose(command.T_world_goal, goal, atol=1e-12)
    command = controller.step(hand_frame(0.03, jumped + np.array([0.01, 0.0, 0.0])))
    assert command.T_world_goal[Side.LEFT][0, 3] == pytest.approx(goal[Side.LEFT][0, 3] + 0.01)
    assert controller.stats.rejected_jumps == 1


goal_step = st.tuples(
    st.sampled_from(["smooth", "jump", "unreachable", "nan", "rotate"]),
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
)


@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(st.lists(goal_step, min_size=5, max_size=40))
def test_limits_are_never_violated(default_robot, steps) -> None:
    """Random, jumping, unreachable and invalid goal sequences never violate any limit."""
    controller = SharedController(default_robot, ControllerConfig())
    robot = default_robot
    q_prev = controller.q.copy()
    hands = REST_HANDS.copy()
    R = np.tile(np.eye(3), (2, 1, 1))
    t = 0.0
    for kind, a, b, c in steps:
        offset = np.array([a, b, c])
        if kind == "smooth":
            hands = hands + 0.01 * offset
        elif kind == "jump":
            hands = hands + 0.3 * offset
        elif kind == "unreachable":
            hands = REST_HANDS + 2.0 * offset + np.array([2.0, 0.0, 0.0])
        elif kind == "rotate":
            R = np.stack([axis_angle_to_matrix(offset + 1e-3, 3.0 * a)] * 2)
        position = hands.copy()
        if kind == "nan":
            position[0, 0] = np.nan
        for _ in range(5):
            t += 0.01
            command = controller.step(hand_frame(t, position, R))
            assert np.all(command.q >= robot.q_lower) and np.all(command.q <= robot.q_upper)
            assert np.all(np.abs(command.q - q_prev) <= robot.v_max * controller.config.dt + 1e-12)
            q_prev = command.q
    assert controller.stats.limit_violations == 0
    assert controller.stats.velocity_violations == 0


def test_infeasible_hard_task_falls_back_to_soft(default_robot) -> None:
    """A hard task the velocity limits cannot meet triggers the soft fallback, safely."""
    from qp_bimanual.backends.qp import PlacoQPBackend

    controller = SharedController(default_robot, ControllerConfig())
    backend: PlacoQPBackend = controller.backend
    target = default_robot.T_world_ee(Side.LEFT).copy()
    target[:3, 3] += np.array([0.3, 0.0, 0.0])  # 30 cm in one tick: impossible
    task_set = TaskSet(
        tasks=[
            EndEffectorPose("hard_left", side=Side.LEFT, T_world_target=target, priority="hard")
        ],
        constraints=[JointVelocityLimits("joint_velocity_limits")],
    )
    q0 = default_robot.get_q()
    result = backend.solve(task_set)
    assert result.status == "soft_fallback"
    assert result.error  # the full problem's failure is reported
    assert np.all(np.abs(result.q - q0) <= default_robot.v_max * backend.dt + 1e-9)


class _FailingSolver:
    """Stands in for a placo solver whose every solve fails (solver bug, bad model)."""

    def __init__(self, real) -> None:
        self._real = real

    def solve(self, apply: bool):
        raise RuntimeError("QP is infeasible (simulated)")

    def __getattr__(self, name):
        return getattr(self._real, name)


def test_failed_qp_holds_the_last_command(default_robot) -> None:
    """When every QP fails the loop goes on, holds the last command and counts it."""
    controller = SharedController(default_robot, ControllerConfig())
    q_last = controller.step(hand_frame(0.0, REST_HANDS)).q
    controller.backend.solver = _FailingSolver(controller.backend.solver)
    for k in range(1, 4):
        command = controller.step(hand_frame(k * 0.01, REST_HANDS + 0.05))
        assert command.diagnostics.qp_status == "hold"
        assert "infeasible" in command.diagnostics.qp_error
        assert np.array_equal(command.q, q_last)
        assert np.all(command.dq == 0.0)
    assert controller.stats.holds == 3 and controller.stats.qp_failures == 3


def test_controller_is_deterministic(default_robot) -> None:
    """The same input sequence gives bit-identical commands."""
    runs = []
    for _ in range(2):
        controller = SharedController(default_robot, ControllerConfig())
        qs = []
        for k in range(120):
            hands = REST_HANDS + np.array(
                [0.1 * math.sin(0.05 * k), 0.05 * math.cos(0.03 * k), 0.0]
            )
            qs.append(controller.step(hand_frame(k * 0.01, hands)).q)
        runs.append(np.array(qs))
    assert np.array_equal(runs[0], runs[1])


def test_tasks_are_compiled_once_and_updated_in_place(default_robot) -> None:
    """Ticking never adds placo tasks: the same task objects are updated every tick."""
    controller = SharedController(default_robot, ControllerConfig())
    controller.step(hand_frame(0.0, REST_HANDS))
    solver = controller.backend.solver
    handles = {name: c.handle for name, c in controller.backend._compiled.items()}
    count = solver.tasks_count()
    for k in range(1, 100):
        hands = REST_HANDS + np.array([0.002 * k, 0.0, 0.001 * k])
        controller.step(hand_frame(k * 0.01, hands))
    assert solver.tasks_count() == count
    assert {n: c.handle for n, c in controller.backend._compiled.items()} == handles


def test_a_task_absent_from_the_task_set_is_switched_off(default_robot) -> None:
    """Dropping a task from the set disables it (weight 0); bringing it back re-enables it."""
    controller = SharedController(default_robot, ControllerConfig())
    backend = controller.backend
    T_ee = controller.T_world_ee
    full = controller.policy.step("null", T_ee, T_ee, 0.0, 0.01).task_set
    backend.solve(full)
    right = controller.policy.pose_tasks[Side.RIGHT]
    partial = TaskSet(tasks=[t for t in full.tasks if t is not right], constraints=full.constraints)
    backend.solve(partial)
    compiled = backend._compiled[right.name]
    assert not compiled.active and compiled.weights == (0.0, 0.0)
    backend.solve(full)
    assert compiled.active and compiled.weights == (right.position_weight, right.orientation_weight)


class _OvershootingSolver:
    """Stands in for a buggy solver: jumps every joint by 0.5 rad and past its upper limit."""

    def __init__(self, real, robot) -> None:
        self._real, self._robot = real, robot

    def solve(self, apply: bool):
        q = self._robot.wrapper.state.q.copy()
        q[self._robot.q_index] += 0.5
        q[self._robot.q_index[0]] = self._robot.q_upper[0] + 0.1
        self._robot.wrapper.state.q = q

    def __getattr__(self, name):
        return getattr(self._real, name)


def test_unsafe_solver_output_is_counted_and_never_emitted(default_robot) -> None:
    """A solver step beyond v_max·dt or past a limit is counted, and clamped before output."""
    controller = SharedController(default_robot, ControllerConfig())
    robot = default_robot
    q_prev = controller.step(hand_frame(0.0, REST_HANDS)).q
    controller.backend.solver = _OvershootingSolver(controller.backend.solver, robot)
    command = controller.step(hand_frame(0.01, REST_HANDS))
    assert command.diagnostics.velocity_violations == robot.n_joints
    assert command.diagnostics.limit_violations >= 1
    assert np.all(np.abs(command.q - q_prev) <= robot.v_max * 0.01 + 1e-12)
    assert np.all(command.q <= robot.q_upper) and np.all(command.q >= robot.q_lower)
    assert np.allclose(robot.get_q(), command.q)  # the model holds what was emitted
    assert controller.stats.velocity_violations == robot.n_joints


def test_goal_noise_is_the_documented_negative_control(default_robot) -> None:
    """``goal_noise`` offsets each engaged arm's goal by Gaussian noise of that RMS (3-D),
    independently per tick, seeded; off it changes nothing; out of range it is refused
    naming the value."""
    from qp_bimanual.errors import ConfigError
    from qp_bimanual.robot import load_robot

    def goals(config: ControllerConfig, robot) -> np.ndarray:
        controller = SharedController(robot, config)
        out = []
        for k in range(400):  # still hands: the noise-free goal stays put
            out.append(controller.step(hand_frame(k * 0.01, REST_HANDS)).T_world_goal[:, :3, 3])
        return np.array(out)

    clean = goals(ControllerConfig(), default_robot)
    noisy = goals(ControllerConfig(goal_noise=0.02, goal_noise_seed=3), load_robot("qpb-torso"))
    again = goals(ControllerConfig(goal_noise=0.02, goal_noise_seed=3), load_robot("qpb-torso"))
    offset = noisy - clean
    rms = np.sqrt(np.mean(np.sum(offset**2, axis=2)))
    assert rms == pytest.approx(0.02, rel=0.1)
    # independent per tick: neighbouring ticks' offsets do not correlate
    x = offset[:, 0, 0]
    assert abs(np.corrcoef(x[1:], x[:-1])[0, 1]) < 0.15
    np.testing.assert_array_equal(noisy, again)
    np.testing.assert_allclose(clean, np.broadcast_to(clean[0], clean.shape), atol=1e-12)
    for bad in (-0.01, math.nan, 2.0):
        with pytest.raises(ConfigError, match="goal_noise"):
            ControllerConfig(goal_noise=bad)


def test_the_posture_pull_fades_out_as_an_arm_lags_its_goal(default_robot) -> None:
    """The posture weight is w · max(0, 1 − lag), lag = max over the arms of position
    error / 10 mm and angle / 5° (MimicryWeights.posture_fade): full on the goals, half
    at 5 mm or 2.5°, off from 10 mm; never faded with posture_fade None."""
    from qp_bimanual.errors import ConfigError
    from qp_bimanual.policy import MimicryWeights

    shipped = MimicryWeights().posture_fade

    def weight(offset_m: float, angle_rad: float, fade=shipped) -> float:
        controller = SharedController(
            default_robot, ControllerConfig(weights=MimicryWeights(posture_fade=fade))
        )
        T_ee = controller.T_world_ee
        goals = T_ee.copy()
        goals[Side.RIGHT, 0, 3] += offset_m
        goals[Side.RIGHT, :3, :3] = (
            axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), angle_rad) @ goals[Side.RIGHT, :3, :3]
        )
        controller.policy.step("null", goals, T_ee, 0.3, 0.01)
        return controller.policy.posture.weight

    w = MimicryWeights().posture
    assert weight(0.0, 0.0) == pytest.approx(w)
    assert weight(0.005, 0.0) == pytest.approx(0.5 * w)
    assert weight(0.0, math.radians(2.5)) == pytest.approx(0.5 * w)
    assert weight(0.003, math.radians(3.5)) == pytest.approx(0.3 * w)  # the larger lag
    assert weight(0.012, 0.0) == 0.0
    assert weight(0.05, 0.0, fade=None) == w
    with pytest.raises(ConfigError, match="posture_fade"):
        MimicryWeights(posture_fade=(0.01, -1.0))


def test_reset_to_a_moving_state_continues_within_the_acceleration_bound(default_robot) -> None:
    """reset(q, dq) starts from a moving robot: the first command's step differs from
    dq·dt by at most a_max·dt²; a dq beyond the velocity limits is refused."""
    from qp_bimanual.errors import ConfigError

    controller = SharedController(default_robot, ControllerConfig())
    dq = 0.5 * default_robot.v_max * np.sign(np.arange(default_robot.n_joints) % 3 - 1.0)
    controller.reset(default_robot.q_ready, dq)
    command = controller.step(hand_frame(0.0, REST_HANDS))
    dt = controller.config.dt
    assert np.all(np.abs(command.dq * dt - dq * dt) <= default_robot.a_max * dt * dt + 1e-12)
    assert np.abs(command.dq).max() > 0.25 * default_robot.v_max.min()  # still moving
    for bad in (2.0 * default_robot.v_max, np.full(default_robot.n_joints, np.nan), "fast"):
        with pytest.raises(ConfigError, match="velocity limits"):
            controller.reset(default_robot.q_ready, bad)
