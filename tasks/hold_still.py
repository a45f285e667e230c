"""Hold still (SPEC 6.2): the end effector of the operator's static hand stays put."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qp_bimanual.tasks.end_effector_pose import EndEffectorPose


@dataclass(eq=False)
class HoldStill(EndEffectorPose):
    """Hold the ``side`` end effector at the pose it had at activation.

    A pose task whose target is latched (:meth:`latch`) instead of following the goal.
    Its weights dominate that hand's tracking task, so the held end effector moves by
    about (w_track / (w_track + w_hold)) of the operator's drift (2 % for the defaults).
    Holding in Cartesian space, not joint space, is what keeps the hand still when the
    arms share a torso (a joint hold drifted 276 mm on TALOS; NOTES.md).

    The paper raises an end-effector *velocity* weight from 1 to 5 instead (supplement
    5.7.2); a velocity penalty only slows the drift down, a latched pose removes it.

    Attributes (beyond :class:`EndEffectorPose`):
        position_weight: default 50  # [cost] / [m]²
        orientation_weight: default 50  # [cost] / [rad]²
    """

    position_weight: float = 50.0
    orientation_weight: float = 50.0

    def latch(self, T_world_ee: np.ndarray) -> None:
        """Hold at ``T_world_ee`` (4x4), the end effector's pose at activation."""
        self.T_world_target = np.array(T_world_ee, dtype=float)
