"""An adversarial hand stream for robustness testing (``benchmarks/fuzz_ticks.py``, the
controller fuzz tests): smooth reachable motion broken by fault bursts.

Between bursts the hands move smoothly (sums of random sinusoids of 0.1–0.6 Hz, ≤
``reach`` from the rest pose: up to ~0.45 m/s and ~1.7 m/s², a brisk human hand). Each
burst is one of :data:`BURST_KINDS`:

* ``teleport``: a hand jumps 0.2–1 m and stays there (a tracker re-acquiring elsewhere);
* ``nan``: NaN poses, in frames built by :meth:`HandFrame.from_poses` (marked invalid);
* ``claimed_nan`` / ``huge``: NaN or 1e16–1e308 positions in frames that *claim* to be
  valid (a buggy driver: built directly, not through ``from_poses``);
* ``zero_quaternion``: a zero quaternion;
* ``frozen``: the same old frame again and again (a stuck tracker thread);
* ``noise``: 1–5 cm of white noise on both hands;
* ``far``: the hands reach 0.6–1.2 m out (unreachable goals), then the operator clutches
  out, returns and clutches in (as a person would);
* ``clutch``: random clutch out / in of random arms;
* ``actions``: a random action label every tick (a classifier gone mad).

Each tick yields ``(t, frame, action, clutch)`` with ``clutch`` ``None`` or
``("engage" | "disengage", sides)``. ``burst_end`` marks the first tick after a burst, for
recovery measurements. Seeded: the same seed gives the same stream.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.hands import SIDES, HandFrame, Side

BURST_KINDS: tuple[str, ...] = (
    "teleport",
    "nan",
    "claimed_nan",
    "huge",
    "zero_quaternion",
    "frozen",
    "noise",
    "far",
    "clutch",
    "actions",
)

REST_POSITION = np.array([[0.35, 0.15, 0.0], [0.35, -0.15, 0.0]])  # [m] tracking frame
REST_QUATERNION = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class AdversarialTick:
    """One tick of the stream."""

    t: float  # [s]
    frame: HandFrame
    action: str | None  # None: the controller's own decision
    clutch: tuple[str, tuple[Side, ...]] | None
    burst: str | None  # the burst in progress (None: nominal motion)
    burst_end: bool  # the first nominal tick after a burst


class AdversarialStream:
    """The stream (see the module docstring).

    Args:
        seed: random seed.
        dt: tick [s].
        reach: amplitude of the nominal motion [m].
        nominal: (min, max) nominal stretch between bursts [s].
        burst: (min, max) burst length [s].
    """

    def __init__(
        self,
        seed: int,
        dt: float = 0.01,
        reach: float = 0.12,
        nominal: tuple[float, float] = (0.8, 2.0),
        burst: tuple[float, float] = (0.05, 1.0),
    ) -> None:
        self.rng = np.random.default_rng(seed)
        self.dt, self.reach = dt, reach
        self.nominal, self.burst = nominal, burst
        # nominal motion: per hand and axis, three sinusoids (0.1–0.6 Hz)
        self._freq = self.rng.uniform(0.1, 0.6, (2, 3, 3))
        self._phase = self.rng.uniform(0, 2 * math.pi, (2, 3, 3))
        self._amp = self.rng.uniform(0.2, 1.0, (2, 3, 3)) * reach / 3.0

    def _nominal(self, t: float) -> np.ndarray:
        wave = self._amp * np.sin(2 * math.pi * self._freq * t + self._phase)
        return REST_POSITION + wave.sum(axis=2)

    def ticks(self, n: int) -> Iterator[AdversarialTick]:
        """``n`` ticks."""
        rng, dt = self.rng, self.dt
        k = 0
        offset = np.zeros((2, 3))  # teleports accumulate
        burst_end = False
        while k < n:
            for _ in range(int(rng.uniform(*self.nominal) / dt)):
                if k >= n:
                    return
                t = k * dt
                frame = HandFrame.from_poses(t, self._nominal(t) + offset, REST_QUATERNION)
                yield AdversarialTick(t, frame, None, None, None, burst_end)
                burst_end = False
                k += 1
            kind = BURST_KINDS[int(rng.integers(len(BURST_KINDS)))]
            length = max(1, int(rng.uniform(*self.burst) / dt))
            for tick in self._burst(kind, k, length, offset):
                if k >= n:
                    return
                yield tick
                k += 1
            burst_end = True

    def _burst(
        self, kind: str, k0: int, length: int, offset: np.ndarray
    ) -> Iterator[AdversarialTick]:
        rng, dt = self.rng, self.dt
        side = SIDES[int(rng.integers(2))]
        if kind == "teleport":
            jump = rng.normal(size=3)
            offset[side] += rng.uniform(0.2, 1.0) * jump / np.linalg.norm(jump)
        frozen = None
        huge = 10.0 ** rng.uniform(16, 308)
        far = rng.normal(size=(2, 3))
        far *= rng.uniform(0.6, 1.2) / np.linalg.norm(far, axis=1, keepdims=True)
        for i in range(length):
            t = (k0 + i) * dt
            position = self._nominal(t) + offset
            quaternion = REST_QUATERNION.copy()
            action, clutch = None, None
            if kind == "nan":
                position[side] = np.nan
            elif kind == "zero_quaternion":
                quaternion[side] = 0.0
            elif kind == "noise":
                position = position + rng.normal(0, rng.uniform(0.01, 0.05), (2, 3))
            elif kind == "far":
                position = position + min(1.0, 3 * i / length) * far
                if i == length - 1:  # clutch out; the operator comes back and clutches in
                    clutch = ("disengage", SIDES)
            elif kind == "clutch" and rng.random() < 0.1:
                clutch = (("engage", "disengage")[int(rng.integers(2))], (side,))
            elif kind == "actions":
                action = ACTION_LABELS[int(rng.integers(len(ACTION_LABELS)))]
            if kind in ("claimed_nan", "huge"):
                position[side] = np.nan if kind == "claimed_nan" else huge * rng.choice([-1, 1])
                frame = HandFrame(t, position, quaternion, np.ones(2, dtype=bool))
            elif kind == "frozen":
                if frozen is None:
                    frozen = HandFrame.from_poses(t, position, quaternion)
                frame = frozen
            else:
                frame = HandFrame.from_poses(t, position, quaternion)
            yield AdversarialTick(t, frame, action, clutch, kind, False)
        if kind in ("far", "clutch"):
            # back to nominal: the next tick re-engages both arms
            t = (k0 + length) * dt
            frame = HandFrame.from_poses(t, self._nominal(t) + offset, REST_QUATERNION)
            yield AdversarialTick(t, frame, None, ("engage", SIDES), kind, False)
