"""File replay: a :class:`qp_bimanual.hands.HandSource` over a recorded trajectory (the
simulated operator, :mod:`qp_bimanual.operators.submovement_operator`, builds on it).

Poses are in the operator's tracking frame (x forward, y left, z up; metres;
quaternions x, y, z, w).
"""

from __future__ import annotations

import bisect
import math
import os

from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import HandFrame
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
