"""Back-dating a recognised hold to the onset of the working hand's movement.

A recogniser sees a hold only once the working hand has been moving for a while (the
shipped LSTM: 1.2–1.4 s after the approach starts in the cup-to-cup pours of
docs/study). Until then the robot mimics, and the held hand follows whatever the
operator's static hand does meanwhile: with sympathetic ("mirror") movement, it is
pulled along with the working hand's approach (28 mm in the study's first pour). A hold
latched at recognition then holds the hand where it had drifted to.

The action began when the working hand started to move after a pause. So when a hold is
recognised, :class:`MotionHistory` walks back (at most ``lookback``) through the ends of
the working hand's pauses (its goal still for at least ``still_time``), newest first,
while the held hand's motion looks sympathetic: between one pause end and the next newer
one (or now) its goal moved by at most ``max_gain`` times the working hand's, and its end
effector was within ``max_return`` of where it is now. Sympathetic movement is a
fraction of the voluntary one (the simulated operators' mirror gains are 0.1–0.3); a held
hand that moved as far as the working one, or farther than ``max_return``, was moved on
purpose (it was brought to where it holds). The walk stops before the first pause end
that fails, or at the end of a rest (a pause of at least ``rest_time``: the movement
began there); the pause end it stops at is the onset, and the held end effector's pose
then becomes the hold's pose, as had the recogniser seen the action at once. Walking,
rather than taking the newest pause, passes over the short pauses between the moves of
one approach and those cut short by the working hand's own sympathetic movement while
the held hand was put in place (docs/study/README.md, Study 1). The hand is brought back
along a smoothstep whose peak speeds are ``return_speed`` and ``return_angular_speed``
(the hold's weight dominates from its first tick, so a step in its target would be a
jerk, and the hand may be holding something). Without an onset (the working hand still
throughout, or the held hand not sympathetic since the newest pause) the hold latches
the current pose.

Only a *recognised* hold is back-dated: a given action (oracle labels, a scripted
``action=``) is on time. ``given_actions=True`` back-dates those too (the tests use it to
make a late hold at a known time).

The rule is off by default (``AssistanceConfig.hold_onset = None``; ``--hold-onset``):
replaying the operator populations with the LSTM it makes the hold's own metric worse.
It returns the held hand to where it was before the working hand's approach, which
labels mark ``null`` (so the drift counted from the label's start grows), and a hold
recognised by mistake adds the return to the gap its hand must close when it is
released (docs/study/README.md, Study 1).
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
        still_time: the shortest pause of the working hand whose end may be the onset [s].
        rest_time: a pause at least this long is a rest: the walk stops at its end [s].
        still_speed: the working hand's goal is still below this speed [m/s] ...
        speed_window: ... measured as its displacement over this window [s] (a
            tracker's tremor and noise average out over it).
        max_return: the farthest the held end effector is brought back [m].
        max_gain: the largest ratio of the held hand's goal displacement since the onset
            to the working hand's that counts as sympathetic [-].
        return_speed: the return's peak speed [m/s] ...
        return_angular_speed: ... and peak angular speed [rad/s].
        given_actions: back-date given actions' holds too (default: only recognised
            ones; given actions are on time).
    """

    lookback: float = 4.0  # [s]
    still_time: float = 0.3  # [s]
    rest_time: float = 0.6  # [s]
    still_speed: float = 0.05  # [m/s]
    speed_window: float = 0.1  # [s]
    max_return: float = 0.08  # [m]
    max_gain: float = 0.5  # [-]
    return_speed: float = 0.1  # [m/s]
    return_angular_speed: float = 0.5  # [rad/s]
    given_actions: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.given_actions, bool):
            raise ConfigError(
                f"HoldOnset.given_actions must be True or False, got {self.given_actions!r}"
            )
        for f in fields(self):
            if f.name == "given_actions":
                continue
            value = getattr(self, f.name)
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and value > 0):
                raise ConfigError(f"HoldOnset.{f.name} must be a number > 0, got {value!r}")
        if self.rest_time < self.still_time:
            raise ConfigError(
                "HoldOnset.rest_time must be at least still_time (a rest is a pause), got "
                f"rest_time={self.rest_time}, still_time={self.still_time}"
            )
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

    def pause_ends(self, working: Side, now: float) -> list[tuple[int, float]]:
        """(index, duration [s]) of each still period of the ``working`` goal lasting
        ≥ ``still_time`` within ``lookback``, newest first; the index (into the
        chronological arrays of :meth:`_ordered`) is its last sample. A pause going on now
        is not one (it has not ended)."""
        t_all, p_goal, _ = self._ordered()
        keep = t_all >= now - self.onset.lookback  # a suffix: the arrays are chronological
        t, p = t_all[keep], p_goal[keep, working]
        if len(t) < 2:
            return []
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
        # a pause began a window before its first still sample
        duration = t[ends] - t[starts] + self.onset.speed_window
        long = duration >= self.onset.still_time
        return [
            (first + int(e), float(d))
            for e, d in zip(ends[long][::-1], duration[long][::-1], strict=True)
            if e != len(t) - 1
        ]

    def onset_index(self, held: Side, now: float, T_world_ee_now: np.ndarray) -> int | None:
        """Index of the onset of the action the ``held`` hand holds for: walking back
        through the ends of the other hand's pauses (:meth:`pause_ends`), the oldest one
        reached before the held hand's motion stops looking sympathetic: between each
        pause end and the next newer one (or now) the held hand's goal moved by at most
        ``max_gain`` times the working hand's, and its end effector was within
        ``max_return`` of ``T_world_ee_now``. None when even the newest one fails or
        there is none."""
        _, p_goal, T_ee = self._ordered()
        onset, newer = None, len(p_goal) - 1
        for k, duration in self.pause_ends(held.other, now):
            moved = np.linalg.norm(p_goal[newer] - p_goal[k], axis=1)  # (2,) [m] goals
            distance = float(np.linalg.norm(T_ee[k, held, :3, 3] - T_world_ee_now[:3, 3]))
            # (written so that NaN fails)
            sympathetic = moved[held] <= self.onset.max_gain * moved[held.other]
            if not (distance <= self.onset.max_return and sympathetic):
                break
            onset = newer = k
            if duration >= self.onset.rest_time:
                break  # the hand rested before this movement: it began here
        return onset

    def pose_at_onset(
        self, held: Side, now: float, T_world_ee_now: np.ndarray
    ) -> np.ndarray | None:
        """The ``held`` end effector's pose (4x4) at :meth:`onset_index` (None: none)."""
        k = self.onset_index(held, now, T_world_ee_now)
        return None if k is None else self._ordered()[2][k, held].copy()

    def _ordered(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The kept samples, oldest first."""
        n, c = len(self._t), self._count
        order = (np.arange(self._head - c, self._head)) % n
        return self._t[order], self._p_goal[order], self._T_ee[order]
