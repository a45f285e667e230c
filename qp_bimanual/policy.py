"""Assistance policy: from the current goals (and, later, the recognised action) to the
task set of one tick.

This module holds the default *mimicry* policy: each end effector tracks its goal
(position and orientation, equal weights), with light regularisation and a very light
posture pull, under hard joint position and velocity limits and (where the robot has
collision geometry and it is enabled) hard self-collision avoidance. The task objects
are created once and updated in place, so the backend sees the same names every tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES
from qp_bimanual.robot.loader import LoadedRobot
from qp_bimanual.tasks import (
    Constraint,
    EndEffectorPose,
    JointPositionLimits,
    JointVelocityLimits,
    Posture,
    Regularization,
    SelfCollisionAvoidance,
    TaskSet,
)


@dataclass(frozen=True)
class MimicryWeights:
    """Weights of the default task set.

    Attributes:
        position: end-effector position weight  # [cost] / [m]²
        orientation: end-effector orientation weight  # [cost] / [rad]²
        regularization: joint-step weight  # [cost] / [rad]²
        posture: pull toward the ready posture  # [cost] / [rad]²; keep ≤ 1e-4 × position
    """

    position: float = 1.0
    orientation: float = 1.0
    regularization: float = 1e-4
    posture: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("position", "orientation", "regularization", "posture"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"MimicryWeights.{name} must be >= 0, got {value!r}")


class MimicryPolicy:
    """The null-action task set: independent pose tracking of both arms."""

    def __init__(
        self,
        robot: LoadedRobot,
        weights: MimicryWeights,
        self_collision: SelfCollisionAvoidance | None,
    ) -> None:
        self.pose_tasks = {
            side: EndEffectorPose(
                name=f"{side.label}_ee_pose",
                side=side,
                T_world_target=robot.T_world_ee(side),
                position_weight=weights.position,
                orientation_weight=weights.orientation,
            )
            for side in SIDES
        }
        constraints: list[Constraint] = [
            JointPositionLimits("joint_position_limits"),
            JointVelocityLimits("joint_velocity_limits"),
        ]
        if self_collision is not None:
            constraints.append(self_collision)
        self._task_set = TaskSet(
            tasks=[
                *self.pose_tasks.values(),
                Regularization("regularization", weight=weights.regularization),
                Posture("ready_posture", q_target=robot.q_ready.copy(), weight=weights.posture),
            ],
            constraints=constraints,
        )

    def task_set(self, T_world_goal: np.ndarray) -> TaskSet:
        """The tick's task set with targets set to ``T_world_goal`` (2, 4, 4)."""
        for side, task in self.pose_tasks.items():
            task.T_world_target = T_world_goal[side]
        return self._task_set
