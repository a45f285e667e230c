"""End-effector pose tracking: the default mimicry task (one per arm)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qp_bimanual.geometry import rotation_log
from qp_bimanual.hands import Side
from qp_bimanual.tasks.base import Task, check_weight


@dataclass(eq=False)
class EndEffectorPose(Task):
    """Drive the ``side`` end effector to ``T_world_target``.

    Error (6,): e = [p_target − p_ee ; log(R_eeᵀ R_target) expressed in world], units
    [m] and [rad]. Cost (soft) = w_p ‖e_p‖² + w_o ‖e_o‖².

    Attributes:
        side: which arm.
        T_world_target: 4x4 goal pose in the robot world.
        position_weight: w_p  # [cost] / [m]²
        orientation_weight: w_o  # [cost] / [rad]²
    """

    side: Side = Side.LEFT
    T_world_target: np.ndarray = field(default_factory=lambda: np.eye(4))
    position_weight: float = 1.0
    orientation_weight: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_weight(self.position_weight, "position_weight", self.name)
        check_weight(self.orientation_weight, "orientation_weight", self.name)

    def error(self, T_world_ee: np.ndarray) -> np.ndarray:
        """e(q) as defined above, for the current end-effector pose ``T_world_ee``."""
        R_ee = T_world_ee[:3, :3]
        e_p = self.T_world_target[:3, 3] - T_world_ee[:3, 3]
        e_o = R_ee @ rotation_log(R_ee.T @ self.T_world_target[:3, :3])
        return np.concatenate([e_p, e_o])
