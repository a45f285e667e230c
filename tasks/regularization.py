"""Regularisation: keep the IK step small and the posture sensible."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qp_bimanual.tasks.base import Task, check_weight


@dataclass(eq=False)
class Regularization(Task):
    """Minimise the joint step: cost = w ‖Δq‖².

    Light (w ≈ 1e-4 … 1e-3 of the pose weights): it picks the smallest step among the
    redundant solutions and keeps the QP well-conditioned near singularities.

    Attributes:
        weight: w  # [cost] / [rad]²
    """

    weight: float = 1e-4

    def __post_init__(self) -> None:
        super().__post_init__()
        check_weight(self.weight, "weight", self.name)

    def error(self, dq: np.ndarray) -> np.ndarray:
        return np.asarray(dq, dtype=float)


@dataclass(eq=False)
class Posture(Task):
    """Pull redundant DoFs toward a reference posture: cost = w ‖q_ref − q‖².

    Keep w ≤ 1e-4 of the pose weights: larger values cost millimetres of tracking
    (measured; see NOTES.md).

    Attributes:
        q_target: (n,) reference joint positions [rad], controlled-joint order.
        weight: w  # [cost] / [rad]²
    """

    q_target: np.ndarray = field(default_factory=lambda: np.zeros(0))
    weight: float = 1e-6

    def __post_init__(self) -> None:
        super().__post_init__()
        check_weight(self.weight, "weight", self.name)

    def error(self, q: np.ndarray) -> np.ndarray:
        return self.q_target - np.asarray(q, dtype=float)
