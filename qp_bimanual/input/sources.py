"""Hand sources that are not live trackers: file replay and a scripted demo motion.

Both implement :class:`qp_bimanual.hands.HandSource`. Poses are in the operator's tracking
frame (x forward, y left, z up; metres; quaternions x, y, z, w).
"""

from __future__ import annotations

import bisect
import math
import os
from dataclasses import dataclass

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import axis_angle_to_matrix, matrix_to_quat
from qp_bimanual.hands import SIDES, HandFrame, Side
from qp_bimanual.input.trajectory_file import HandTrajectory, read_trajectory

_TIME_SLACK = 1e-9  # s: a sample stamped up to this far after t counts as available at t


def _positive(name: str, value: float, allow_inf: bool = False) -> float:
    """``float(value)`` if it is > 0 (and finite unless ``allow_inf``), else ConfigError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if not (v > 0.0 and (math.isfinite(v) or (allow_inf and v == math.inf))):
        kind = "positive number" if allow_inf else "positive finite number"
        raise ConfigError(f"{name} must be a {kind}, got {value!r}")
    return v


class ReplaySource:
    """Replays a :class:`HandTrajectory` with a zero-order hold.

    ``frame_at(t)`` returns the newest sample with ``t_i <= t + 1e-9``. Before the first
    sample it returns the first sample (the controller starts from it). If the returned
    sample is more than ``max_sample_age`` seconds older than ``t`` (a gap in the
    recording, or past its end) both hands are invalidated with reason
    ``"stale: newest sample is X s old"``. Lookups use a cursor that moves forward with
    ``t`` (O(1) amortised per tick); a backward ``t`` falls back to a full bisection.
    Frames are built once per sample and shared between calls: do not mutate them.
    """

    def __init__(self, trajectory: HandTrajectory, max_sample_age: float = 0.1) -> None:
        if not isinstance(trajectory, HandTrajectory):
            raise ConfigError(f"trajectory must be a HandTrajectory, got {type(trajectory)!r}")
        if len(trajectory) == 0:
            raise ConfigError("trajectory has no samples")
        self.trajectory = trajectory
        self.max_sample_age = _positive("max_sample_age", max_sample_age, allow_inf=True)
        self._times: list[float] = trajectory.t.tolist()
        self._frames: list[HandFrame | None] = [None] * len(self._times)
        self._cursor = 0
        self._last_t = -math.inf

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], max_sample_age: float = 0.1) -> ReplaySource:
        """Replay the trajectory file ``path`` (see :func:`read_trajectory`)."""
        return cls(read_trajectory(path), max_sample_age)

    @property
    def start_time(self) -> float:
        """Time of the first sample (s)."""
        return self._times[0]

    @property
    def end_time(self) -> float:
        """Time of the last sample (s)."""
        return self._times[-1]

    def index_at(self, t: float) -> int:
        """Index of the newest sample with ``t_i <= t + 1e-9`` (0 before the first)."""
        query = t + _TIME_SLACK
        lo = self._cursor if t >= self._last_t else 0
        i = bisect.bisect_right(self._times, query, lo) - 1
        self._cursor = max(i, 0)
        self._last_t = t
        return self._cursor

    def frame_at(self, t: float) -> HandFrame:
        """Zero-order-hold sample at ``t`` (s), invalidated if older than max_sample_age."""
        i = self.index_at(t)
        frame = self._frames[i]
        if frame is None:
            frame = self._frames[i] = self.trajectory.frame(i)
        age = t - frame.t
        if age > self.max_sample_age:
            return frame.invalidated(f"stale: newest sample is {age:.3f} s old")
        return frame


# --------------------------------------------------------------------------------------
# Scripted demo motion

_HOME = np.array([[0.35, 0.20, 1.00], [0.35, -0.20, 1.00]])  # m, row Side
_OUTWARD = np.array([1.0, -1.0])  # sign of "away from the midline" along y, per Side
# Palms facing each other: hand x along the fingers (= world x), hand z out of the back
# of the hand; left hand z = +y (palm faces right), right hand z = -y (palm faces left).
_PALM_ROLL = -math.pi / 2 * _OUTWARD  # rad about world x, per Side
_X_AXIS = np.array([1.0, 0.0, 0.0])
_R_HOME = np.stack([axis_angle_to_matrix(_X_AXIS, float(a)) for a in _PALM_ROLL])

_TREMOR_RMS = 0.5e-3  # m per axis
_TREMOR_SINES = 3  # per axis and hand
_TREMOR_BAND_HZ = (8.0, 12.0)

_CIRCLE_RADIUS = 0.10  # m
_CIRCLE_TURNS = 2
_CIRCLE_TILT = 0.2  # rad amplitude of the shared rotation about world x


def min_jerk(s: float) -> float:
    """Quintic min-jerk profile 10s³ − 15s⁴ + 6s⁵ on s ∈ [0, 1] (clamped).

    Zero velocity and acceleration at both ends; peak rate 1.875 at s = 0.5.
    """
    s = min(1.0, max(0.0, s))
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def _offsets(
    forward: float, outward: float, up: float, sides: tuple[Side, ...] = SIDES
) -> np.ndarray:
    """(2, 3) position offsets (m) from home: ``outward`` moves away from the midline."""
    out = np.zeros((2, 3))
    for side in sides:
        out[side] = (forward, outward * _OUTWARD[side], up)
    return out


@dataclass(frozen=True)
class _Segment:
    """One piece of the script: min-jerk from the previous offset to ``target``."""

    duration: float  # s
    target: np.ndarray  # (2, 3) offsets from home (m) at the segment's end
    label: str
    circles: bool = False  # in-phase circles + shared wrist rotation instead of a move


_ZERO = np.zeros((2, 3))
_SCRIPT: tuple[_Segment, ...] = (
    # (a) right hand reaches forward/out ~0.25 m and back; left hand still.
    _Segment(1.0, _offsets(0.22, 0.12, 0.04, (Side.RIGHT,)), "right_hand_seeking"),
    _Segment(0.5, _offsets(0.22, 0.12, 0.04, (Side.RIGHT,)), "right_hand_seeking"),
    _Segment(1.2, _ZERO, "null"),
    _Segment(0.6, _ZERO, "null"),
    # (b) hands come together to 0.08 m apart, pause, move apart again.
    _Segment(1.0, _offsets(0.05, -0.16, 0.0), "self_handover"),
    _Segment(0.4, _offsets(0.05, -0.16, 0.0), "self_handover"),
    _Segment(1.2, _ZERO, "self_handover"),
    _Segment(0.6, _ZERO, "null"),
    # (c) hands move wide apart (0.8 m) and back.
    _Segment(1.2, _offsets(0.0, 0.20, 0.0), "null"),
    _Segment(0.5, _offsets(0.0, 0.20, 0.0), "null"),
    _Segment(1.2, _ZERO, "null"),
    _Segment(0.6, _ZERO, "null"),
    # (d) both hands together: in-phase circles as one rigid body (fixed relative pose).
    _Segment(4.0, _ZERO, "fixed_offset", circles=True),
    _Segment(0.6, _ZERO, "null"),
)
_STARTS: list[float] = np.concatenate([[0.0], np.cumsum([s.duration for s in _SCRIPT])]).tolist()
SCRIPT_PERIOD: float = _STARTS[-1]
"""Length of one loop of the scripted motion (s); the script starts and ends at home."""


class ScriptedBimanualSource:
    """A deterministic demo operator: a looped script of bimanual motions.

    Hands start at x = 0.35 m, y = ±0.20 m, z = 1.00 m (in front of a standing operator's
    chest), palms facing each other, fingers forward. One loop (:data:`SCRIPT_PERIOD`
    s) plays: (a) the right hand reaches ~0.25 m forward/out and back
    (``right_hand_seeking``), (b) the hands come together to 0.08 m apart and back
    (``self_handover``), (c) the hands move 0.8 m apart and back, (d) both hands trace two
    in-phase 0.1 m circles in the frontal (y-z) plane while sharing a ±0.2 rad rotation
    about the forward axis, i.e. moving as one rigid body (``fixed_offset``); ``null``
    elsewhere. Each move is a quintic min-jerk interpolation (zero velocity and
    acceleration at every keyframe), so the loop is C² across its wrap. With ``noise``, a
    seeded tremor (per axis, three sines in 8-12 Hz, 0.5 mm RMS) is added to positions.

    The motion is a pure function of ``t`` (periodic; ``t`` outside ``[0, duration]`` is
    also defined). ``start_time`` = 0, ``end_time`` = ``duration``.
    """

    def __init__(self, duration: float = 20.0, seed: int = 0, noise: bool = True) -> None:
        self.duration = _positive("duration", duration)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        if not isinstance(noise, (bool, np.bool_)):
            raise ConfigError(f"noise must be True or False, got {noise!r}")
        self.seed = int(seed)
        self.noise = bool(noise)
        rng = np.random.default_rng(self.seed)
        shape = (2, 3, _TREMOR_SINES)
        self._freq_hz = rng.uniform(*_TREMOR_BAND_HZ, size=shape)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, size=shape)
        self._amp = _TREMOR_RMS * math.sqrt(2.0 / _TREMOR_SINES)  # m per sine

    @property
    def start_time(self) -> float:
        return 0.0

    @property
    def end_time(self) -> float:
        return self.duration

    def pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray, str]:
        """Positions (2, 3) m, rotation matrices (2, 3, 3) and the label at ``t`` (s)."""
        tau = math.fmod(t, SCRIPT_PERIOD)
        if tau < 0.0:
            tau += SCRIPT_PERIOD
        k = min(bisect.bisect_right(_STARTS, tau) - 1, len(_SCRIPT) - 1)
        seg = _SCRIPT[k]
        s = min_jerk((tau - _STARTS[k]) / seg.duration)
        rotation = _R_HOME.copy()
        if seg.circles:
            phi = 2.0 * math.pi * _CIRCLE_TURNS * s
            centre = _HOME.mean(axis=0)
            shift = _CIRCLE_RADIUS * np.array([0.0, math.sin(phi), 1.0 - math.cos(phi)])
            R = axis_angle_to_matrix(_X_AXIS, _CIRCLE_TILT * math.sin(phi))
            position = centre + shift + (_HOME - centre) @ R.T
            rotation = R @ _R_HOME
        else:
            start = _SCRIPT[k - 1].target if k > 0 else _SCRIPT[-1].target
            position = _HOME + start + (seg.target - start) * s
        if self.noise:
            arg = 2.0 * math.pi * self._freq_hz * t + self._phase
            position = position + self._amp * np.sin(arg).sum(axis=-1)
        return position, rotation, seg.label

    def frame_at(self, t: float) -> HandFrame:
        """The scripted sample at ``t`` (s); both hands valid for finite ``t``."""
        position, rotation, label = self.pose_at(t)
        quaternion = np.stack([matrix_to_quat(rotation[side]) for side in SIDES])
        return HandFrame.from_poses(t, position, quaternion, label)

    def to_trajectory(self, rate_hz: float = 120.0) -> HandTrajectory:
        """Sample ``[0, duration]`` at ``rate_hz`` (Hz) into a labelled trajectory."""
        rate = _positive("rate_hz", rate_hz)
        t = np.arange(int(math.floor(self.duration * rate + 1e-9)) + 1) / rate
        frames = [self.frame_at(float(ti)) for ti in t]
        return HandTrajectory.from_arrays(
            t,
            np.stack([f.position for f in frames]),
            np.stack([f.quaternion for f in frames]),
            [f.label for f in frames],
        )
