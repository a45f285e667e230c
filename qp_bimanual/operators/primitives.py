"""Motion primitives of family A (vectorised over the sample times of one segment).

Motion model. A segment moves each hand by a sum of *submovements* (Flash & Hogan style):
a displacement ``dp`` (m) and a world-frame rotation vector ``dr`` (rad), each following a
beta-shaped velocity profile ``v(s) ∝ s^(a-1) (1-s)^(b-1)`` on the normalised time
``s ∈ [0, 1]``. ``a = b = 3`` is exactly the quintic minimum-jerk profile; ``a = 3 - k``,
``b = 3 + k`` skews the peak earlier (``k > 0``, longer deceleration) or later (``k < 0``).
Rhythmic work adds an oscillation with a smooth amplitude envelope. The hand orientation is
``R(t) = exp([Σ dr_k s_k(t)]×) R_start``. Every segment starts exactly where the previous
one ended, with zero velocity, so positions and orientations are continuous (C¹).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.special import betainc

from qp_bimanual.hands import SIDES, Side


def beta_peak(a: float, b: float) -> float:
    """Peak of the Beta(a, b) density = peak speed / mean speed of a profiled move."""
    m = (a - 1.0) / (a + b - 2.0)
    log_b = math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)
    return math.exp((a - 1.0) * math.log(m) + (b - 1.0) * math.log(1.0 - m) - log_b)


def min_jerk(s: np.ndarray | float) -> np.ndarray:
    """Quintic min-jerk profile 10s³ − 15s⁴ + 6s⁵ on s ∈ [0, 1] (clamped): zero velocity
    and acceleration at both ends, peak rate 1.875 at s = 0.5."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass(frozen=True)
class Submovement:
    """A submovement: ``dp`` (m) and world rotation vector ``dr`` (rad) over
    ``[start, start + duration]`` (s, segment time) with a Beta(a, b) velocity profile."""

    start: float
    duration: float
    dp: np.ndarray
    dr: np.ndarray
    a: float = 3.0
    b: float = 3.0

    @property
    def end(self) -> float:
        return self.start + self.duration

    def progress(self, tau: np.ndarray) -> np.ndarray:
        s = np.clip((tau - self.start) / self.duration, 0.0, 1.0)
        return betainc(self.a, self.b, s)


@dataclass(frozen=True)
class Oscillation:
    """Rhythmic work: ``E(τ) (c cos φ + s sin φ)`` for position (m) and rotation vector
    (rad), with a min-jerk amplitude envelope ``E`` (zero at both ends) and a slowly
    frequency-modulated phase ``φ`` (rad)."""

    duration: float
    ramp: float
    freq: float  # Hz
    fm_depth: float
    fm_freq: float  # Hz
    fm_phase: float
    pos_c: np.ndarray
    pos_s: np.ndarray
    rot_c: np.ndarray
    rot_s: np.ndarray

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env = min_jerk(tau / self.ramp) * min_jerk((self.duration - tau) / self.ramp)
        w = 2.0 * math.pi * self.fm_freq
        fm = (self.fm_depth / w) * (math.cos(self.fm_phase) - np.cos(w * tau + self.fm_phase))
        phi = 2.0 * math.pi * self.freq * (tau + fm)
        c = (env * np.cos(phi))[:, None]
        s = (env * np.sin(phi))[:, None]
        return c * self.pos_c + s * self.pos_s, c * self.rot_c + s * self.rot_s


@dataclass(frozen=True)
class HandPlan:
    """What one hand does in a segment: submovements plus an optional oscillation."""

    moves: tuple[Submovement, ...] = ()
    oscillation: Oscillation | None = None

    @property
    def end(self) -> float:
        return max((m.end for m in self.moves), default=0.0)

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dp, dr = sum_submovements(self.moves, tau)
        if self.oscillation is not None:
            op, orot = self.oscillation.evaluate(tau)
            dp += op
            dr += orot
        return dp, dr


STILL = HandPlan()


def sum_submovements(
    moves: tuple[Submovement, ...], tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (T, 3) [m] and rotation vector (T, 3) [rad] of summed submovements."""
    dp = np.zeros((tau.shape[0], 3))
    dr = np.zeros((tau.shape[0], 3))
    for m in moves:
        s = m.progress(tau)[:, None]
        dp += s * m.dp
        dr += s * m.dr
    return dp, dr


@dataclass(frozen=True)
class HandsMotion:
    """Independent plans for the two hands, indexed by Side."""

    plans: tuple[HandPlan, HandPlan]

    def evaluate(self, tau: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dp = np.zeros((tau.shape[0], 2, 3))
        dr = np.zeros((tau.shape[0], 2, 3))
        for side in SIDES:
            dp[:, side], dr[:, side] = self.plans[side].evaluate(tau)
        return dp, dr


@dataclass(frozen=True)
class RigidMotion:
    """Both hands attached to one object: its centre moves by the submovements' ``dp``
    and it turns about its centre by their ``dr``; the hands follow rigidly."""

    moves: tuple[Submovement, ...]

    def evaluate(self, tau: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        centre = p0.mean(axis=0)
        dc, rv = sum_submovements(self.moves, tau)
        turn = Rotation.from_rotvec(rv)
        dp = np.zeros((tau.shape[0], 2, 3))
        for side in SIDES:
            arm = p0[side] - centre
            dp[:, side] = dc + turn.apply(arm) - arm
        return dp, np.repeat(rv[:, None, :], 2, axis=1)


Motion = HandsMotion | RigidMotion


@dataclass(frozen=True)
class Segment:
    kind: str
    label: str
    start: float
    duration: float
    active: Side | None
    p0: np.ndarray  # (2, 3) m
    q0: np.ndarray  # (2, 4) x, y, z, w
    motion: Motion

    def positions(self, tau: np.ndarray) -> np.ndarray:
        dp, _ = self.motion.evaluate(tau, self.p0)
        return self.p0 + dp

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal positions (m, (n, 2, 3)) and quaternions ((n, 2, 4)) at segment times."""
        dp, dr = self.motion.evaluate(tau, self.p0)
        quat = np.empty((tau.shape[0], 2, 4))
        for side in SIDES:
            rot = Rotation.from_rotvec(dr[:, side]) * Rotation.from_quat(self.q0[side])
            quat[:, side] = rot.as_quat()
        return self.p0 + dp, quat


@dataclass(frozen=True)
class SegmentInfo:
    """One planned building block: ``kind`` (e.g. ``"seek"``, ``"work_stir"``,
    ``"handover"``, ``"carry"``, ``"idle"``), its ``label`` (every sample with
    ``start <= t < end`` carries it), times in s, and ``active``: the named hand of a
    one-hand label (held hand for ``*_hand_fixed``, seeking hand, giving hand of a
    handover, the moving hand of a one-hand transition), else ``None``."""

    kind: str
    label: str
    start: float
    end: float
    active: Side | None


__all__ = [
    "STILL",
    "HandPlan",
    "HandsMotion",
    "Motion",
    "Oscillation",
    "RigidMotion",
    "Segment",
    "SegmentInfo",
    "Submovement",
    "beta_peak",
    "min_jerk",
    "sum_submovements",
]
