"""What one control tick produces: the joint command, the goals and diagnostics."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qp_bimanual.hands import HandFrame

# Stages timed every tick (µs). "tick" is the whole SharedController.step call.
# "arbitration" (the self-handover NLP, part of "policy") is 0 on ticks it does not run.
TIMED_STAGES: tuple[str, ...] = (
    "retarget",
    "classify",
    "policy",
    "arbitration",
    "qp",
    "safety",
    "tick",
)


@dataclass(frozen=True, slots=True)
class TickDiagnostics:
    """Per-tick health of the loop.

    Attributes:
        tick: tick index (0-based).
        qp_status: ``"ok"``; ``"soft_fallback"`` (the full problem failed, the soft-only
            problem was used); or ``"hold"`` (both failed, the last command is held).
        qp_error: message of the solver failure this tick (``""`` if none).
        limit_violations: joints whose solver output left [q_min, q_max] (before the
            safety clamp; must be 0).
        velocity_violations: joints whose solver output exceeded v_max·dt (before the
            safety clamp; must be 0).
        acceleration_violations: joints whose solver output changed the step by more
            than a_max·dt² (before the safety clamp; must be 0).
        clearance_m: the emitted command's minimum self-collision clearance [m] (exact
            below the trigger distance, a certified lower bound above it; ``inf`` with
            self-collision avoidance off).
        invalid_hands: (2,) per side, True when this tick's sample was unusable.
        invalid_reason: why (``""`` if valid).
        rejected_jumps: (2,) per side, True when a tracker jump was absorbed this tick.
        timing_us: stage → duration (µs), keys :data:`TIMED_STAGES`.
        position_error_m / orientation_error_rad: (2,) end effector vs goal, after the
            step.
        action: the action label this tick used (given, or recognised by the classifier).
        confidence: the classifier's calibrated probability of ``action`` (1 when given).
        mode: the engaged assistance mode key (``None``: mimicry).
        mode_blend: mode key -> blend factor α (modes with α > 0).
        arbitration_ok: self-handover NLP success this tick (``None``: it did not run).
    """

    tick: int
    qp_status: str
    qp_error: str
    limit_violations: int
    velocity_violations: int
    invalid_hands: np.ndarray
    invalid_reason: str
    rejected_jumps: np.ndarray
    timing_us: dict[str, float]
    position_error_m: np.ndarray
    orientation_error_rad: np.ndarray
    acceleration_violations: int = 0
    clearance_m: float = math.inf
    action: str = "null"
    confidence: float = 1.0
    mode: str | None = None
    mode_blend: dict[str, float] | None = None
    arbitration_ok: bool | None = None


@dataclass(frozen=True, slots=True)
class Command:
    """The output of one tick.

    Attributes:
        t: tick time (s).
        joint_names: controlled joints (waist, left arm, right arm order).
        q: commanded joint positions (rad), within limits.
        dq: commanded joint velocities (rad/s), (q − q_prev)/dt: |dq| ≤ v_max and
            |dq − dq_prev| ≤ a_max·dt.
        T_world_goal: (2, 4, 4) end-effector goals in the robot world, row ``Side`` (as
            tracked: after the self-handover arbitration when it is engaged).
        T_world_ee: (2, 4, 4) end-effector poses reached by ``q``.
        engaged: (2,) which arms follow their hand (clutch state).
        hand_frame: the input sample this tick used.
        diagnostics: see :class:`TickDiagnostics`.
        T_world_hand: (2, 4, 4) the operator's hands mapped into the robot world (NaN
            for an invalid hand), for display.
        T_world_proxy: (4, 4) the fixed-offset object proxy frame while that mode is
            blended in, else None (for display).
        grip: (2,) gripper commands, 0 (open) to 1 (closed): the operator's trigger
            passed through for each controlled arm whose sample is valid; held where the
            sample is invalid or its trigger unknown; open for an arm not controlled.
    """

    t: float
    joint_names: tuple[str, ...]
    q: np.ndarray
    dq: np.ndarray
    T_world_goal: np.ndarray
    T_world_ee: np.ndarray
    engaged: np.ndarray
    hand_frame: HandFrame
    diagnostics: TickDiagnostics
    T_world_hand: np.ndarray | None = None
    T_world_proxy: np.ndarray | None = None
    grip: np.ndarray | None = None
