"""One hand seeking (SPEC 6.4): favour the reaching hand's pose tracking."""

from __future__ import annotations

import math
from dataclasses import dataclass

from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import Side


@dataclass(frozen=True)
class SeekingPriority:
    """A weighting rule, not a new solver term: the *other* hand's pose-tracking
    weights are divided by ``ratio`` so that the seeking hand's weight is ``ratio``
    times the other's (paper: 2). With both hands' goals reachable nothing changes;
    where they compete (shared torso, joint limits) the seeking hand wins.

    ``blend`` in [0, 1] is the switching ramp: scale = 1 − blend · (1 − 1/ratio).
    """

    seeking_side: Side
    ratio: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ratio) and self.ratio >= 1.0):
            raise ConfigError(f"SeekingPriority.ratio must be >= 1, got {self.ratio!r}")

    def pose_weight_scale(self, side: Side, blend: float = 1.0) -> float:
        """Multiplier of ``side``'s pose-task weights (1 for the seeking hand)."""
        if side == self.seeking_side:
            return 1.0
        return 1.0 - blend * (1.0 - 1.0 / self.ratio)
