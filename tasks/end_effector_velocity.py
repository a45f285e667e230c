"""End-effector velocity damping (paper eq. 14, χ_e = ‖d/dt FK(θ)‖)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qp_bimanual.hands import Side
from qp_bimanual.tasks.base import Task, check_weight


@dataclass(eq=False)
class EndEffectorVelocity(Task):
    """Discourage end-effector motion: cost = w ‖Δp_ee‖², Δp_ee the end effector's
    translation over this tick (its Cartesian velocity times dt).

    Against a pose task of position weight w_p, a tick closes w_p / (w_p + w) of the
    position error instead of all of it: the end effector decelerates. ``weight`` is in
    the units of :class:`EndEffectorPose`'s ``position_weight``, so that every backend
    scales both alike. Used by the self-handover mode (SPEC 6.3a: the paper's 1 → 2
    against its position weight of 50).

    Attributes:
        side: which arm.
        weight: w  # [cost] / [m]², in pose-position-weight units
    """

    side: Side = Side.LEFT
    weight: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_weight(self.weight, "weight", self.name)

    @staticmethod
    def error(p_before: np.ndarray, p_after: np.ndarray) -> np.ndarray:
        """(3,) the step −Δp_ee [m] (its target is no motion)."""
        return np.asarray(p_before, dtype=float) - np.asarray(p_after, dtype=float)
