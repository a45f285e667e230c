"""Kinematic building blocks: index maps, Jacobians, task errors, self-collision avoidance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import REST_HANDS, hand_frame

from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.geometry import (
    axis_angle_to_matrix,
    make_pose,
    mapped_pose,
    matrix_to_quat,
    pose_errors,
    pose_from_floats,
    quat_to_matrix,
    rotation_log,
)
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.tasks import EndEffectorPose


def test_end_effector_jacobian_matches_finite_differences(default_robot) -> None:
    """placo's world-aligned palm Jacobian (through our index maps) matches FK differences."""
    robot = default_robot
    rng = np.random.default_rng(0)
    q0 = np.clip(
        robot.q_ready + rng.uniform(-0.3, 0.3, robot.n_joints), robot.q_lower, robot.q_upper
    )
    eps = 1e-6
    for side in SIDES:
        robot.set_q(q0)
        J = np.asarray(robot.wrapper.frame_jacobian(robot.ee_frame(side), "local_world_aligned"))[
            :, robot.v_index
        ]
        T0 = robot.T_world_ee(side)
        J_fd = np.zeros((6, robot.n_joints))
        for i in range(robot.n_joints):
            q = q0.copy()
            q[i] += eps
            robot.set_q(q)
            T = robot.T_world_ee(side)
            J_fd[:3, i] = (T[:3, 3] - T0[:3, 3]) / eps
            J_fd[3:, i] = rotation_log(T[:3, :3] @ T0[:3, :3].T) / eps
        assert np.allclose(J, J_fd, atol=1e-5)
    robot.set_q(robot.q_ready)


def test_pose_task_error_vanishes_at_target_and_matches_displacement() -> None:
    """EndEffectorPose.error is zero at its target and equals a pure displacement."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        R = axis_angle_to_matrix(rng.normal(size=3), rng.uniform(0, math.pi))
        T = make_pose(R, rng.normal(size=3))
        task = EndEffectorPose("t", side=Side.LEFT, T_world_target=T)
        assert np.allclose(task.error(T), 0.0, atol=1e-12)
        dp, w = rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.1
        T_ee = make_pose(axis_angle_to_matrix(w, -np.linalg.norm(w)) @ R, T[:3, 3] - dp)
        e = task.error(T_ee)
        assert np.allclose(e[:3], dp, atol=1e-12)
        assert np.allclose(e[3:], w, atol=1e-9)


def test_quaternion_matrix_round_trip() -> None:
    """quat → matrix → quat is the identity (up to sign) and pose_from_floats agrees."""
    rng = np.random.default_rng(2)
    for _ in range(100):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        back = matrix_to_quat(quat_to_matrix(q))
        assert np.allclose(back, q if q[3] >= 0 else -q, atol=1e-12)
        p = rng.normal(size=3)
        T = pose_from_floats(list(p), list(q), 2.0)
        assert np.allclose(T[:3, :3], quat_to_matrix(q), atol=1e-15)
        # the retargeter's compiled map A · T · B, and the tracking errors against it
        qa = rng.normal(size=4)
        A, B = pose_from_floats(list(rng.normal(size=3)), list(qa / np.linalg.norm(qa))), np.eye(4)
        B[:3, :3] = quat_to_matrix(q).T
        mapped = np.empty((4, 4))
        mapped_pose(A, p, q, 2.0, B, mapped)
        np.testing.assert_allclose(mapped, A @ T @ B, atol=1e-14)
        position, angle = pose_errors(np.array([mapped, A]), np.array([A @ T, A]))
        assert position == pytest.approx([0.0, 0.0], abs=1e-14)
        assert angle[0] == pytest.approx(2.0 * math.acos(min(1.0, abs(q[3]))), abs=1e-7)
        assert angle[1] == pytest.approx(0.0, abs=1e-7)


def test_hands_driven_through_each_other_never_collide(default_robot) -> None:
    """Operator hands that cross through each other leave every pair >= margin apart."""
    controller = SharedController(default_robot, ControllerConfig(self_collision=True))
    margin = controller.self_collision.margin
    closest = math.inf
    for k in range(300):
        s = min(1.0, k / 150.0)  # left hand goes 0.5 m right, right hand 0.5 m left
        hands = REST_HANDS + np.array([[0.0, -0.5 * s, 0.0], [0.0, 0.5 * s, 0.0]])
        controller.step(hand_frame(k * 0.01, hands))
        closest = min(closest, min(default_robot.min_pair_distances().values()))
    assert closest >= margin - 1e-3  # linearised constraint: sub-mm slack
    assert controller.stats.qp_failures == 0


def test_without_avoidance_the_same_motion_collides(default_robot) -> None:
    """Control for the test above: with avoidance off the palms do come into contact."""
    controller = SharedController(default_robot, ControllerConfig(self_collision=False))
    closest = math.inf
    for k in range(300):
        s = min(1.0, k / 150.0)
        hands = REST_HANDS + np.array([[0.0, -0.5 * s, 0.0], [0.0, 0.5 * s, 0.0]])
        controller.step(hand_frame(k * 0.01, hands))
        closest = min(closest, min(default_robot.min_pair_distances().values()))
    assert closest < 0.0
