"""The task library: definitions, latching, Jacobians, and how the QP backend realises them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qp_bimanual.backends.qp import bounded_min_norm_step, relative_pose_jacobian
from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import axis_angle_to_matrix, pose_inverse
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.policy import AssistanceConfig
from qp_bimanual.tasks import (
    FixedOffset,
    HoldStill,
    SeekingPriority,
    SelfHandoverSettings,
    proxy_frame,
    relative_pose_error,
)
from tests.conftest import REST_HANDS, hand_frame


def _assert_rotation(R: np.ndarray) -> None:
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_proxy_frame_follows_spec_axes() -> None:
    """c is the midpoint, ŷ points right→left, x̂ = ŷ × z, ẑ = x̂ × ŷ (SPEC 6.1)."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        p_r, p_l = rng.normal(size=3), rng.normal(size=3)
        T = proxy_frame(p_r, p_l)
        _assert_rotation(T[:3, :3])
        y = (p_l - p_r) / np.linalg.norm(p_l - p_r)
        x = np.cross(y, [0, 0, 1])
        assert np.allclose(T[:3, 3], 0.5 * (p_r + p_l))
        assert np.allclose(T[:3, 1], y)
        assert np.allclose(T[:3, 0], x / np.linalg.norm(x))
        assert np.allclose(T[:3, 2], np.cross(T[:3, 0], T[:3, 1]))


def test_proxy_frame_degenerate_axis_keeps_previous_x() -> None:
    """With ŷ ∥ z the previous x̂ (made orthogonal to ŷ) is kept; coincident goals keep
    the previous rotation; neither produces NaN."""
    R_prev = proxy_frame(np.array([0.0, -0.1, 1.0]), np.array([0.02, 0.1, 1.05]))[:3, :3]
    vertical = proxy_frame(np.array([0.3, 0.0, 1.0]), np.array([0.3, 0.0, 1.3]), R_prev)
    R = vertical[:3, :3]
    _assert_rotation(R)
    assert np.allclose(R[:, 1], [0, 0, 1])
    x_expected = R_prev[:, 0] - (R_prev[:, 0] @ R[:, 1]) * R[:, 1]
    assert np.allclose(R[:, 0], x_expected / np.linalg.norm(x_expected))
    same = proxy_frame(np.ones(3), np.ones(3), R_prev)
    assert np.allclose(same[:3, :3], R_prev)
    assert np.all(np.isfinite(proxy_frame(np.zeros(3), np.array([0, 0, 1e-3]))))


def test_fixed_offset_latch_starts_with_zero_error(default_robot) -> None:
    """At activation the relative error is zero and the proxy targets are the EE poses."""
    T_ee = np.stack([default_robot.T_world_ee(s) for s in SIDES])
    T_goal = T_ee.copy()
    T_goal[:, :3, 3] += np.array([[0.01, 0.0, -0.02], [0.0, 0.01, 0.01]])  # goals ≠ EEs
    task = FixedOffset("fixed_offset")
    task.latch(T_goal, T_ee)
    assert np.allclose(task.relative_error(T_ee), 0.0, atol=1e-12)
    assert np.allclose(task.targets(), T_ee, atol=1e-12)
    assert task.distance == pytest.approx(np.linalg.norm(T_ee[0, :3, 3] - T_ee[1, :3, 3]))


def test_fixed_offset_targets_move_rigidly_with_the_proxy(default_robot) -> None:
    """Targets F_t·T_F_ee keep the latched relative pose whatever F_t does."""
    T_ee = np.stack([default_robot.T_world_ee(s) for s in SIDES])
    task = FixedOffset("fixed_offset")
    task.latch(T_ee, T_ee)
    rng = np.random.default_rng(1)
    for _ in range(20):
        T_goal = T_ee.copy()
        T_goal[:, :3, 3] += rng.normal(0, 0.05, (2, 3))
        task.track(T_goal)
        targets = task.targets()
        assert np.allclose(
            relative_pose_error(targets[1], targets[0], task.T_right_left), 0, atol=1e-12
        )


def test_relative_pose_jacobian_matches_finite_differences(default_robot) -> None:
    """∂e_rel/∂q (analytic, from frame Jacobians) equals central finite differences."""
    robot = default_robot
    right, left = robot.ee_frame(Side.RIGHT), robot.ee_frame(Side.LEFT)
    rng = np.random.default_rng(2)
    q0 = robot.q_ready + rng.uniform(-0.3, 0.3, robot.n_joints)
    robot.set_q(q0)
    T_r, T_l = robot.T_world_ee(Side.RIGHT), robot.T_world_ee(Side.LEFT)
    T_a_b = pose_inverse(T_r) @ T_l  # evaluate at e = 0, where the orientation rows are exact
    J = relative_pose_jacobian(robot.wrapper, right, left, T_a_b, robot.v_index)
    h = 1e-6
    J_fd = np.empty_like(J)
    for i in range(robot.n_joints):
        errors = []
        for sign in (1.0, -1.0):
            q = q0.copy()
            q[i] += sign * h
            robot.set_q(q)
            errors.append(
                relative_pose_error(
                    robot.T_world_ee(Side.RIGHT), robot.T_world_ee(Side.LEFT), T_a_b
                )
            )
        J_fd[:, i] = (errors[0] - errors[1]) / (2 * h)
    robot.set_q(robot.q_ready)
    assert np.abs(J - J_fd).max() < 1e-6


def test_bounded_min_norm_step_meets_target_within_bounds() -> None:
    """Without active bounds it is the least-norm solution; with them, bounds hold and
    the free joints take the rest of the target."""
    rng = np.random.default_rng(3)
    J, r = rng.normal(size=(6, 15)), rng.normal(size=6) * 1e-3
    wide = np.full(15, 1.0)
    dq, clamped = bounded_min_norm_step(J, r, -wide, wide)
    assert not clamped
    assert np.allclose(J @ dq, r, atol=1e-12)
    assert np.allclose(dq, np.linalg.pinv(J) @ r, atol=1e-12)
    tight = np.abs(dq) * 0.5
    tight[6:] = 1.0  # joints 0-5 clamped at half their free step
    dq2, clamped = bounded_min_norm_step(J, r, -tight, tight)
    assert clamped
    assert np.all(np.abs(dq2) <= tight + 1e-15)
    assert np.allclose(J @ dq2, r, atol=1e-10)


@settings(
    max_examples=15,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    steps=st.lists(st.tuples(*[st.floats(-0.03, 0.03) for _ in range(6)]), min_size=5, max_size=40),
    spin=st.floats(-0.2, 0.2),
)
def test_hard_fixed_offset_preserves_relative_transform(default_robot, steps, spin) -> None:
    """Hard fixed offset: under random, independently moving goals the EEs' relative
    transform stays at its latched value to 1e-6 m / 1e-6 rad, with limits satisfied."""
    config = ControllerConfig(
        assistance=AssistanceConfig(fixed_offset_priority="hard", switch_time=0.0)
    )
    controller = SharedController(default_robot, config)
    robot = default_robot
    hands = REST_HANDS.copy()
    first = controller.step(hand_frame(0.0, hands), action="fixed_offset")
    T_rel0 = pose_inverse(first.T_world_ee[Side.RIGHT]) @ first.T_world_ee[Side.LEFT]
    q_prev = first.q
    for k, step in enumerate(steps, start=1):
        hands = hands + np.array(step).reshape(2, 3)
        R = np.stack(
            [axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), spin * k * s) for s in (1, -1)]
        )
        cmd = controller.step(hand_frame(0.01 * k, hands, R), action="fixed_offset")
        e = relative_pose_error(cmd.T_world_ee[Side.RIGHT], cmd.T_world_ee[Side.LEFT], T_rel0)
        assert np.abs(e[:3]).max() < 1e-6 and np.abs(e[3:]).max() < 1e-6
        assert cmd.diagnostics.qp_status == "ok"
        assert np.all(cmd.q >= robot.q_lower) and np.all(cmd.q <= robot.q_upper)
        assert np.all(np.abs(cmd.q - q_prev) <= robot.v_max * 0.01 + 1e-12)
        assert cmd.diagnostics.limit_violations == cmd.diagnostics.velocity_violations == 0
        q_prev = cmd.q


def test_soft_fixed_offset_holds_relative_pose_closely(default_robot) -> None:
    """Soft fixed offset (weight 1000): the relative pose moves far less than the hands'
    independent 1 cm wobble."""
    config = ControllerConfig(
        assistance=AssistanceConfig(fixed_offset_priority="soft", switch_time=0.0)
    )
    controller = SharedController(default_robot, config)
    first = controller.step(hand_frame(0.0, REST_HANDS), action="fixed_offset")
    T_rel0 = pose_inverse(first.T_world_ee[Side.RIGHT]) @ first.T_world_ee[Side.LEFT]
    worst = 0.0
    for k in range(1, 150):
        t = 0.01 * k
        wobble = 0.01 * np.array(
            [[np.sin(6 * t), 0.0, np.cos(5 * t) - 1], [0.0, np.sin(7 * t), 0.0]]
        )
        hands = REST_HANDS + np.array([0.0, 0.0, 0.1 * t]) + wobble
        cmd = controller.step(hand_frame(0.01 * k, hands), action="fixed_offset")
        e = relative_pose_error(cmd.T_world_ee[Side.RIGHT], cmd.T_world_ee[Side.LEFT], T_rel0)
        worst = max(worst, float(np.linalg.norm(e[:3])))
    assert worst < 1e-4  # 0.1 mm, against 1 cm of independent wobble per hand


def test_hold_still_latches_the_current_pose(default_robot) -> None:
    """HoldStill's target is the pose given at activation, not the goal."""
    hold = HoldStill("left_hold_still", side=Side.LEFT)
    T = default_robot.T_world_ee(Side.LEFT)
    hold.latch(T)
    assert np.allclose(hold.error(T), 0.0)
    assert hold.position_weight > 1.0  # dominates a unit tracking weight


def test_seeking_priority_doubles_the_seeking_weight() -> None:
    """At full blend the other hand's weight is 1/ratio of the seeking hand's; at zero
    blend nothing changes."""
    rule = SeekingPriority(Side.RIGHT)
    assert rule.pose_weight_scale(Side.RIGHT) == 1.0
    assert rule.pose_weight_scale(Side.LEFT) == 0.5
    assert rule.pose_weight_scale(Side.LEFT, blend=0.0) == 1.0
    with pytest.raises(ConfigError, match="ratio"):
        SeekingPriority(Side.LEFT, ratio=0.5)


def test_self_handover_velocity_weight_ramps_linearly() -> None:
    """w_e goes 1 → 2 (the paper's, against its position weight of 50: 0.02 → 0.04 in
    pose position-weight units) linearly over 1 s and stays there (SPEC 6.3a)."""
    s = SelfHandoverSettings()
    assert s.velocity_weight(0.0) == pytest.approx(1.0 / 50.0)
    assert s.velocity_weight(0.5) == pytest.approx(1.5 / 50.0)
    assert s.velocity_weight(1.0) == s.velocity_weight(7.0) == pytest.approx(2.0 / 50.0)
    with pytest.raises(ConfigError, match="touch_distance"):
        SelfHandoverSettings(touch_distance=0.5, max_distance=0.3)


@pytest.mark.parametrize(
    "bad", [{"blend": -1.0}, {"proxy_position_weight": math.nan}, {"priority": "firm"}]
)
def test_task_parameters_are_validated(bad) -> None:
    """Negative / NaN weights and unknown priorities are rejected with the field named."""
    with pytest.raises(ConfigError):
        FixedOffset("fixed_offset", **bad)
