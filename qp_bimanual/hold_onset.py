"""Back-dating a hold to the working hand's movement onset.

A recogniser sees a hold only once the working hand has been moving for a while (the
shipped LSTM: about 1.4 s after the approach starts in the cup-to-cup pours of
docs/study). Until then the robot mimics, and the held hand follows whatever the
operator's static hand does meanwhile: with sympathetic ("mirror") movement, it is
pulled along with the working hand's approach (28 mm in the study's first pour). A hold
latched at recognition then holds the hand where it had drifted to.

The action began when the working hand started to move after a pause. So when a hold
engages, :class:`MotionHistory` looks back (at most ``lookback``) for the last moment the
working hand's goal ended a still period of at least ``still_time``, and the held end
effector's pose at that moment becomes the hold's pose: the hold applies from the onset
of the action, as it would had the recogniser seen the action at once. The hand is brought
back there along a smoothstep whose peak speeds are ``return_speed`` and
``return_angular_speed`` (the hold's weight dominates from its first tick, so a step in
its target would be a jerk, and the hand may be holding something), and only where its
motion since the onset looks sympathetic: from within ``max_return``, and only if the
held hand's goal has moved by at most ``max_gain`` times the working hand's
displacement. Sympathetic movement is a fraction of the voluntary one (the simulated
operators' mirror gains are 0.1–0.3); a held hand that moved as far as the working one,
or farther than ``max_return``, was moved on purpose (it was brought to where it holds),
and is held where it is.

When the working hand is still at activation, or no such pause is found, the hold
latches the current pose (the behaviour without this rule). Short pauses do not count:
with ``still_time`` 0.25 s the search found the pauses between the corrective
submovements of one reach (docs/study/README.md).

The rule is off by default (``AssistanceConfig.hold_onset = None``; ``--hold-onset``): it
cannot tell a late recognition from an on-time one, and on time (oracle labels on the
operator families) it undoes the held hand's own movement since the working hand's last
pause (docs/study/README.md, Study 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import pose_error
from qp_bimanual.hands import Side


@dataclass(frozen=True)
class HoldOnset:
    """Parameters of the onset search (validated on construction).

    Attributes:
        lookback: how far back the onset is searched [s].
        still_time: the shortest pause before a movement that marks an onset [s].
        still_speed: the working hand's goal is still below this speed [m/s] ...
        speed_window: ... measured as its displacement over this window [s] (a
            tracker's tremor and noise average out over it).
        max_return: the farthest the held end effector is brought back [m].
        max_gain: the largest ratio of the held hand's goal displacement since the onset
            to the working hand's that counts as sympathetic [-].
        return_speed: the return's peak speed [m/s] ...
        return_angular_speed: ... and peak angular speed [rad/s].
    """

    lookback: float = 4.0  # [s]
    still_time: float = 0.6  # [s]
    still_speed: float = 0.05  # [m/s]
    speed_window: float = 0.1  # [s]
    max_return: float = 0.08  # [m]
    max_gain: float = 0.5  # [-]
    return_speed: float = 0.1  # [m/s]
    return_angular_speed: float = 0.5  # [rad/s]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and value > 0):
                raise ConfigError(f"HoldOnset.{f.name} must be a number > 0, got {value!r}")
        if self.still_time + self.speed_window >= self.lookback:
            raise ConfigError(
                "HoldOnset.lookback must exceed still_time + speed_window (a pause must fit "
                f"in it), got lookback={self.lookback}, still_time={self.still_time}, "
                f"speed_window={self.speed_window}"
            )

    def return_time(self, T_from: np.ndarray, T_to: np.ndarray) -> float:
        """Duration [s] of the smoothstep from T_from to T_to whose peak speeds (1.5 times
        the mean) are ``return_speed`` and ``return_angular_speed``."""
        distance, angle = pose_error(T_from, T_to)
        return 1.5 * max(distance / self.return_speed, angle / self.return_angular_speed)


SAMPLE_PERIOD = 0.01  # [s] the history keeps one sample per 10 ms, whatever the tick


class MotionHistory:
    """The last ``lookback`` seconds of both goals' positions and end-effector poses,
    sampled every :data:`SAMPLE_PERIOD` (a ring buffer: recording costs a copy)."""

    def __init__(self, onset: HoldOnset) -> None:
        self.onset = onset
        n = math.ceil(onset.lookback / SAMPLE_PERIOD) + 2
        self._t = np.full(n, -math.inf)  # [s]
        self._p_goal = np.zeros((n, 2, 3))  # [m]
        self._T_ee = np.zeros((n, 2, 4, 4))
        self._head = 0  # the next slot to write
        self._count = 0
        self._t_last = -math.inf

    def record(self, t: float, T_world_goal: np.ndarray, T_world_ee: np.ndarray) -> None:
        """Keep this tick's goals and end-effector poses (every ``SAMPLE_PERIOD``)."""
        if t - self._t_last < SAMPLE_PERIOD - 1e-9:
            return
        i = self._head
        self._t[i] = self._t_last = t
        self._p_goal[i] = T_world_goal[:, :3, 3]
        self._T_ee[i] = T_world_ee
        self._head = (i + 1) % len(self._t)
        self._count = min(self._count + 1, len(self._t))

    def onset_index(self, working: Side, now: float) -> int | None:
        """Index (into the chronological arrays of :meth:`_ordered`) of the last sample
        that ends a still period of the ``working`` goal lasting ≥ ``still_time`` (shorter
        pauses, as between the submovements of one reach, are passed over); None when
        such a pause goes on now (the hand has not started) or none lies within
        ``lookback``."""
        t_all, p_goal, _ = self._ordered()
        keep = t_all >= now - self.onset.lookback  # a suffix: the arrays are chronological
        t, p = t_all[keep], p_goal[keep, working]
        if len(t) < 2:
            return None
        # speed over the window: displacement from the last sample at least a window older
        j = np.searchsorted(t, t - self.onset.speed_window, side="right") - 1
        valid = j >= 0
        j = np.maximum(j, 0)
        span = t - t[j]
        with np.errstate(invalid="ignore", divide="ignore"):
            speed = np.linalg.norm(p - p[j], axis=1) / span
        # an invalid (NaN) goal or a sample without a full window is not a still one
        still = valid & (span > 0) & (speed < self.onset.still_speed)
        # the still runs: first and last index of each
        change = np.diff(np.concatenate(([0], still.astype(np.int8), [0])))
        starts, ends = np.flatnonzero(change == 1), np.flatnonzero(change == -1) - 1
        first = len(t_all) - len(t)
        for start, end in zip(starts[::-1], ends[::-1], strict=True):  # newest first
            # the pause began a window before its first still sample
            if t[end] - t[start] + self.onset.speed_window >= self.onset.still_time:
                # a pause going on now: the hand is still, it has not started yet
                return None if end == len(t) - 1 else first + int(end)
        return None

    def pose_at_onset(
        self, held: Side, now: float, T_world_ee_now: np.ndarray
    ) -> np.ndarray | None:
        """The ``held`` end effector's pose (4x4) at the onset of the other hand's
        movement; None when there is none, when it lies farther than ``max_return`` from
        ``T_world_ee_now``, or when the held hand's goal has moved since then by more
        than ``max_gain`` times the working hand's."""
        k = self.onset_index(held.other, now)
        if k is None:
            return None
        _, p_goal, T_ee = self._ordered()
        moved = np.linalg.norm(p_goal[-1] - p_goal[k], axis=1)  # (2,) [m] goals since then
        T_onset = T_ee[k, held]
        distance = float(np.linalg.norm(T_onset[:3, 3] - T_world_ee_now[:3, 3]))
        # (comparisons written so that NaN gives None)
        sympathetic = moved[held] <= self.onset.max_gain * moved[held.other]
        return T_onset.copy() if distance <= self.onset.max_return and sympathetic else None

    def _ordered(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The kept samples, oldest first."""
        n, c = len(self._t), self._count
        order = (np.arange(self._head - c, self._head)) % n
        return self._t[order], self._p_goal[order], self._T_ee[order]
