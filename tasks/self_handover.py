"""Self-handover (SPEC 6.3): decelerate both hands and make them meet when the
operator's hands meet.

(a) Both end effectors get an :class:`EndEffectorVelocity` term whose weight ramps
linearly from ``velocity_weight_start`` to ``velocity_weight_end`` over ``ramp_time``
after activation. The paper ramps RelaxedIK's end-effector velocity weight w_e 1 → 2
over 1 s against a position weight of 50; the task library states weights in units of
the pose task's position weight, so the same ratios are 0.02 → 0.04. (Taken literally as
1 → 2 against a position weight of 1, the term made the robot's hands lag the
operator's by tens of millimetres at the moment they touch: the median hand-distance
mismatch at the handover grew from 46 to 54 mm on family-B operators, and 24 → 24 mm on
family A, where the mode without it gives 46 and 17 mm.)

(b) Goal arbitration: the relative goals g are replaced by

    p[G] = (1 − √λ) A* + √λ g,   λ = clip((d_t − d_touch) / (d_max − d_touch), 0, 1)

with A* the solution of the arbitration NLP (:mod:`.handover_arbitration`), d_t the
operator's hand distance in robot units (tracker distance × motion scale), d_touch the
operator's calibrated hand distance when the hands touch (λ = 0 there, as the paper
defines it) and d_max the distance beyond which the relative mapping is kept as is.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.tasks.handover_arbitration import (
    ArbitrationConfig,
    ArbitrationResult,
    HandoverArbitration,
    blend_goals,
)

PAPER_POSITION_WEIGHT = 50.0  # RelaxedIK's end-effector position weight, the paper's w_e unit


@dataclass(frozen=True)
class SelfHandoverSettings:
    """Parameters of the self-handover mode (validated on construction).

    Attributes:
        velocity_weight_start / velocity_weight_end: EE-velocity weight at activation
            and after ``ramp_time``, in units of the pose task's position weight
            (paper: 1 → 2 against 50)  # [cost] / [m]²
        ramp_time: duration of the linear ramp [s]
        touch_distance: d_touch, operator hand distance when the palms touch [m]
            (~8 cm for trackers on the backs of the hands; calibrate per operator)
        max_distance: d_max [m] (> touch_distance)
        exponent: falloff exponent of λ (SPEC eq. 20: 0.5)
        arbitration: the NLP's weights and solver settings
    """

    velocity_weight_start: float = 1.0 / PAPER_POSITION_WEIGHT
    velocity_weight_end: float = 2.0 / PAPER_POSITION_WEIGHT
    ramp_time: float = 1.0  # [s]
    touch_distance: float = 0.08  # [m]
    max_distance: float = 0.35  # [m]
    exponent: float = 0.5
    arbitration: ArbitrationConfig = field(default_factory=ArbitrationConfig)

    def __post_init__(self) -> None:
        for name in ("velocity_weight_start", "velocity_weight_end", "ramp_time", "exponent"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"SelfHandoverSettings.{name} must be >= 0, got {value!r}")
        if not 0.0 <= self.touch_distance < self.max_distance:
            raise ConfigError(
                "SelfHandoverSettings: need 0 <= touch_distance < max_distance, got "
                f"{self.touch_distance} m and {self.max_distance} m"
            )

    def velocity_weight(self, time_active: float) -> float:
        """w_e(τ) = w_start + (w_end − w_start) · clip(τ / ramp_time, 0, 1)."""
        if self.ramp_time <= 0.0:
            return self.velocity_weight_end
        ramp = min(max(time_active / self.ramp_time, 0.0), 1.0)
        return (
            self.velocity_weight_start
            + (self.velocity_weight_end - self.velocity_weight_start) * ramp
        )


class SelfHandoverGoals:
    """Stateful goal arbitration of one self-handover episode after another.

    ``activate`` starts an episode (the NLP's warm start and A_prev become the current
    goals, so the first output equals them); ``goals`` returns this tick's arbitrated
    goal positions. A failed NLP solve falls back to the relative goals (counted in
    ``arbitration.failures``).
    """

    def __init__(self, settings: SelfHandoverSettings) -> None:
        self.settings = settings
        self.arbitration = HandoverArbitration(settings.arbitration)
        self.last_solve_us = 0.0  # [µs] duration of the last NLP solve

    def activate(self, g: np.ndarray) -> None:
        self.arbitration.reset(np.array(g, dtype=float))

    def goals(self, g: np.ndarray, d_t: float) -> tuple[np.ndarray, ArbitrationResult]:
        """(2, 3) arbitrated goal positions [m] and the NLP result, for relative goals
        ``g`` (2, 3) [m] and operator hand distance ``d_t`` [m, robot units]."""
        t0 = time.perf_counter()
        result = self.arbitration.solve(g, d_t)
        self.last_solve_us = (time.perf_counter() - t0) * 1e6
        s = self.settings
        p = blend_goals(result.A, g, d_t, s.touch_distance, s.max_distance, s.exponent)
        return p, result
