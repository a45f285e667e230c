"""Motion retargeting: relative mimicry mapping with clutch and tracker-jump guard.

SPEC section 5. At *engage* each arm latches the operator hand pose H₀ and the robot
end-effector pose EE₀; then, with R the fixed rotation operator tracking frame → robot
world and s the motion scale,

    p[G_t] = p[EE₀] + s · R (p[H_t] − p[H₀])
    R[G_t] = (R · R[H_t] · R[H₀]ᵀ · Rᵀ) · R[EE₀]

*Disengage* (clutch) freezes the goal; re-engage latches again, with EE₀ the current
end-effector pose, so the goal starts exactly where the robot is: no jump.

Bad input never moves a goal: an invalid sample holds that arm's goal, and so does a
"valid" sample whose values are non-finite or beyond :data:`WORKSPACE_BOUND` (no tracker
reports a hand 10 m away; such values would only lose the mapping's precision). A
sample that implies an impossible hand speed (a tracker jump) is absorbed: the arm
re-latches H₀ at the new hand pose and EE₀ at the current goal, so the goal continues
smoothly from where it was and follows the hand's motion from there. After an invalid
stretch longer than ``relatch_after`` (tracking lost for longer than the source's stale
age) the arm re-latches as a clutch out and back in does (EE₀ at the end effector):
wherever the hand comes back, the goal starts where the robot is. The speed test of the
jump guard never spans more than ``relatch_after``, so a long dropout cannot widen it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import mapped_pose, pose_from_floats
from qp_bimanual.hands import SIDES, WORKSPACE_BOUND, HandFrame, Side


@dataclass(frozen=True)
class RetargetConfig:
    """Retargeting parameters.

    Attributes:
        motion_scale: s [-] robot metres per operator metre; ``None`` = the robot
            record's ``motion_scale``.
        max_hand_speed: above this apparent hand speed [m/s] a sample is a tracker jump
            (human hands peak around 2-3 m/s in fast reaches).
        max_hand_angular_speed: same for rotation [rad/s].
        min_jump_dt: the time base [s] used for the speed test when samples come
            faster than this (protects against tiny Δt between jittery timestamps).
        relatch_after: an arm whose hand was invalid for longer than this [s]
            re-latches at its next valid sample (as a clutch); also the longest time base
            of the speed test.
    """

    motion_scale: float | None = None
    max_hand_speed: float = 4.0  # [m/s]
    max_hand_angular_speed: float = 30.0  # [rad/s]
    min_jump_dt: float = 0.005  # [s]
    relatch_after: float = 0.1  # [s] = the replay sources' default stale age

    def __post_init__(self) -> None:
        for name in ("max_hand_speed", "max_hand_angular_speed", "min_jump_dt", "relatch_after"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"RetargetConfig.{name} must be > 0, got {value!r}")
        if self.motion_scale is not None and not (
            math.isfinite(self.motion_scale) and self.motion_scale > 0
        ):
            raise ConfigError(f"RetargetConfig.motion_scale must be > 0, got {self.motion_scale!r}")


@dataclass(frozen=True, slots=True)
class RetargetOutput:
    """Goals (2, 4, 4) in the robot world, plus per-side events of this update.

    ``T_world_hand`` is each operator hand mapped through its latched mapping (equal to
    the goal while engaged; it keeps moving while clutched out; NaN when the hand is
    invalid or was never latched) — what a viewer shows as "the operator's hands".
    """

    T_world_goal: np.ndarray
    T_world_hand: np.ndarray
    engaged: np.ndarray  # (2,) bool
    rejected_jump: np.ndarray  # (2,) bool
    relatched: np.ndarray  # (2,) bool: re-latched after an invalid stretch
    valid: np.ndarray  # (2,) bool: the sample's hands that were used
    refused: bool  # a hand the frame marked valid had values no tracker gives
    n_rejected: int = 0  # sides with a rejected jump (the arrays' counts, as ints)
    n_relatched: int = 0  # sides re-latched


class MimicryRetargeter:
    """Maps operator hand poses to end-effector goals (one instance for both arms).

    Implementation: at latch time the mapping is folded into two constant transforms,
    so that each tick costs two 4x4 products per hand,

        T_G = A · T_Hs · B,   T_Hs = [R_H, s·p_H; 0, 1],
        A = [R, p_EE₀ − s·R·p_H₀; 0, 1],   B = [R_H₀ᵀ Rᵀ R_EE₀, 0; 0, 1],

    which expands to exactly the SPEC §5 formulas above.

    Args:
        R_world_tracking: rotation operator tracking frame → robot world.
        motion_scale: s [-].
        config: thresholds (see :class:`RetargetConfig`).
    """

    def __init__(
        self, R_world_tracking: np.ndarray, motion_scale: float, config: RetargetConfig
    ) -> None:
        self.R = np.asarray(R_world_tracking, dtype=float)
        self.scale = float(motion_scale)
        self.config = config
        # Per-side flags as Python lists: indexed several times per tick, and list
        # indexing is ~10x cheaper than NumPy scalar indexing.
        self._engaged = [False, False]
        self._engage_requested = [False, False]
        self._ever_latched = [False, False]
        self._A = np.tile(np.eye(4), (2, 1, 1))
        self._B = np.tile(np.eye(4), (2, 1, 1))
        # Last accepted sample per side, as Python floats (cheap scalar maths per tick).
        self._last: list[tuple[float, list[float], list[float]] | None] = [None, None]
        self.T_world_goal = np.tile(np.eye(4), (2, 1, 1))

    def reset_goals(self, T_world_ee: np.ndarray) -> None:
        """Put every goal at the current end-effector pose and disengage."""
        self.T_world_goal = np.array(T_world_ee, dtype=float)
        self._engaged = [False, False]
        self._engage_requested = [False, False]
        self._ever_latched = [False, False]
        self._last = [None, None]

    @property
    def engaged(self) -> np.ndarray:
        """(2,) which arms currently follow their hand."""
        return np.array(self._engaged)

    def engage(self, sides: tuple[Side, ...] = SIDES) -> None:
        """Engage at the next valid sample of each side (no-op for engaged sides)."""
        for side in sides:
            if not self._engaged[side]:
                self._engage_requested[side] = True

    def disengage(self, sides: tuple[Side, ...] = SIDES) -> None:
        """Clutch out: the goals of ``sides`` freeze where they are."""
        for side in sides:
            self._engaged[side] = False
            self._engage_requested[side] = False

    def _latch(self, side: Side, T_hand_scaled: np.ndarray, T_ee0: np.ndarray) -> None:
        """Fold H₀ (given as T_Hs) and EE₀ into the constant factors A and B."""
        R = self.R
        A = self._A[side]
        A[:3, :3] = R
        A[:3, 3] = T_ee0[:3, 3] - R @ T_hand_scaled[:3, 3]
        self._B[side][:3, :3] = T_hand_scaled[:3, :3].T @ R.T @ T_ee0[:3, :3]
        self._ever_latched[side] = True

    def _is_jump(self, side: Side, t: float, p: list[float], q: list[float]) -> bool:
        last = self._last[side]
        if last is None:
            return False
        t_last, p_last, q_last = last
        dt = min(max(t - t_last, self.config.min_jump_dt), self.config.relatch_after)
        distance = math.dist(p, p_last)
        cos_half = abs(q[0] * q_last[0] + q[1] * q_last[1] + q[2] * q_last[2] + q[3] * q_last[3])
        angle = 2.0 * math.acos(min(1.0, cos_half))
        return (
            distance > self.config.max_hand_speed * dt
            or angle > self.config.max_hand_angular_speed * dt
        )

    def update(self, frame: HandFrame, T_world_ee: np.ndarray) -> RetargetOutput:
        """New goals from one hand sample.

        Args:
            frame: the hand sample (invalid hands hold their goal).
            T_world_ee: (2, 4, 4) current end-effector poses (used when latching).
        """
        rejected = [False, False]
        relatched = [False, False]
        refused = False
        T_world_hand = np.full((2, 4, 4), np.nan)
        valid = frame.valid.tolist()
        position = np.asarray(frame.position, dtype=float)
        quaternion = np.asarray(frame.quaternion, dtype=float)
        positions, quaternions = position.tolist(), quaternion.tolist()
        t = frame.t
        for side in SIDES:
            if not valid[side]:
                continue
            p, q = positions[side], quaternions[side]
            # a frame built directly may claim validity for values no tracker gives
            if not (
                all(abs(x) <= WORKSPACE_BOUND for x in p)
                and 0.5 < q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] < 2.0
                and math.isfinite(t)
            ):
                valid[side] = False
                refused = True
                continue
            last = self._last[side]
            if self._engage_requested[side]:
                self._latch(side, pose_from_floats(p, q, self.scale), T_world_ee[side])
                self._engage_requested[side] = False
                self._engaged[side] = True
            elif (
                self._engaged[side]
                and last is not None
                and not t - last[0] <= self.config.relatch_after
            ):
                # back after losing the hand: a clutch in, the goal starts at the robot
                self._latch(side, pose_from_floats(p, q, self.scale), T_world_ee[side])
                relatched[side] = True
            elif self._engaged[side] and self._is_jump(side, t, p, q):
                # Re-latch at the current goal: the goal continues, the jump is absorbed.
                self._latch(
                    side, pose_from_floats(p, q, self.scale), self.T_world_goal[side].copy()
                )
                rejected[side] = True
            if self._ever_latched[side]:
                mapped_pose(  # T_world_hand = A · T_Hs · B
                    self._A[side], position[side], quaternion[side], self.scale,
                    self._B[side], T_world_hand[side],
                )  # fmt: skip
                if self._engaged[side]:
                    self.T_world_goal[side] = T_world_hand[side]
            self._last[side] = (t, p, q)
        return RetargetOutput(
            self.T_world_goal.copy(),
            T_world_hand,
            np.array(self._engaged),
            np.array(rejected),
            np.array(relatched),
            np.array(valid),
            refused,
            rejected.count(True),
            relatched.count(True),
        )
