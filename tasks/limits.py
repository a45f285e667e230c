"""Limits: constraints that hold in every assistance mode."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.tasks.base import Constraint


@dataclass(eq=False)
class JointPositionLimits(Constraint):
    """q_min ≤ q + Δq ≤ q_max for every controlled joint (limits from the robot)."""

    @staticmethod
    def violation(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
        """Per-joint amount [rad] by which ``q`` leaves its limits (0 inside)."""
        return np.maximum(q_min - q, 0.0) + np.maximum(q - q_max, 0.0)


@dataclass(eq=False)
class JointVelocityLimits(Constraint):
    """|Δq| ≤ v_max · dt per tick (v_max from the robot record, dt the tick [s])."""

    @staticmethod
    def violation(dq_step: np.ndarray, v_max: np.ndarray, dt: float) -> np.ndarray:
        """Per-joint amount [rad] by which a step exceeds v_max · dt (0 inside)."""
        return np.maximum(np.abs(dq_step) - v_max * dt, 0.0)


@dataclass(eq=False)
class SelfCollisionAvoidance(Constraint):
    """Keep every checked pair of bodies at least ``margin`` apart.

    Linearised: d_ij + J_ij Δq ≥ margin, added for pairs closer than ``trigger``.

    Attributes:
        margin: minimum distance kept [m].
        trigger: pairs closer than this become constraints [m] (> margin).
    """

    margin: float = 0.01
    trigger: float = 0.05

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.margin < self.trigger:
            raise ConfigError(
                f"{self.name}: need 0 <= margin < trigger, got {self.margin} m, {self.trigger} m"
            )
