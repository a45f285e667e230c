"""Hand input types: which hand, and one synchronous sample of both hands.

Left and right are *data*: arrays are indexed by :class:`Side` (``LEFT = 0``,
``RIGHT = 1``) so that per-hand code is written once and looped over ``SIDES``.
Poses are in the operator's tracking frame (x forward, y left, z up), positions in
metres and quaternions ``(x, y, z, w)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol, runtime_checkable

import numpy as np

from qp_bimanual.errors import ConfigError


class Side(IntEnum):
    """A hand / arm. The integer value indexes every per-side array."""

    LEFT = 0
    RIGHT = 1

    @property
    def label(self) -> str:
        """``"left"`` or ``"right"`` (column prefixes, record keys)."""
        return self.name.lower()

    @property
    def other(self) -> Side:
        return Side(1 - int(self))


SIDES: tuple[Side, Side] = (Side.LEFT, Side.RIGHT)

# No tracker reports a hand this far from its origin [m]; a larger value is corrupt data
# (and would cost the retargeting mapping its precision), so the sample is invalid.
WORKSPACE_BOUND = 10.0  # [m]


def clean_grip(grip: object) -> np.ndarray | None:
    """(2,) gripper commands clipped to [0, 1], non-finite entries NaN (``None`` stays
    ``None``: no trigger)."""
    if grip is None:
        return None
    try:
        g = np.array(grip, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise ConfigError(
            f"grip must be two gripper commands (left, right) in [0, 1], got {grip!r}"
        ) from None
    finite = np.isfinite(g)
    g[finite] = np.clip(g[finite], 0.0, 1.0)
    g[~finite] = np.nan
    return g


@dataclass(frozen=True, slots=True)
class HandFrame:
    """Both hands at one instant.

    Attributes:
        t: sample time (s).
        position: (2, 3) hand positions (m), row ``Side``.
        quaternion: (2, 4) unit quaternions (x, y, z, w), row ``Side``.
        valid: (2,) per-hand validity; an invalid hand is ignored by the controller,
            which holds that hand's last goal.
        label: ground-truth action label when the source knows it, else ``None``.
        invalid_reason: why a hand is invalid (``""`` when both are valid).
        grip: (2,) the operator's gripper command per hand, 0 (open) to 1 (closed), as
            a hand-held trigger gives it (SPEC §9), or ``None``: the source has no
            trigger (grippers open). A NaN entry is an unknown command: the controller
            keeps that gripper where it was.
    """

    t: float
    position: np.ndarray
    quaternion: np.ndarray
    valid: np.ndarray
    label: str | None = None
    invalid_reason: str = ""
    grip: np.ndarray | None = None

    @staticmethod
    def from_poses(
        t: float,
        position: np.ndarray,
        quaternion: np.ndarray,
        label: str | None = None,
        grip: np.ndarray | None = None,
    ) -> HandFrame:
        """Build a frame, normalising quaternions and marking bad hands invalid.

        A hand is invalid when any of its values is NaN/Inf, a position coordinate is
        beyond :data:`WORKSPACE_BOUND`, or its quaternion has (near-)zero norm; its
        arrays are kept as given so nothing is lost. ``grip`` (2,) is clipped to [0, 1]
        (a trigger cannot close a gripper further than closed); a non-finite entry stays
        NaN (unknown).
        """
        position = np.array(position, dtype=float).reshape(2, 3)
        quaternion = np.array(quaternion, dtype=float).reshape(2, 4)
        valid = np.ones(2, dtype=bool)
        reasons: list[str] = []
        for side in SIDES:
            p, q = position[side], quaternion[side]
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
                valid[side] = False
                reasons.append(f"{side.label}: non-finite value")
                continue
            if np.abs(p).max() > WORKSPACE_BOUND:
                valid[side] = False
                reasons.append(f"{side.label}: position beyond {WORKSPACE_BOUND:g} m")
                continue
            n = math.sqrt(float(q @ q))
            if n < 1e-9:
                valid[side] = False
                reasons.append(f"{side.label}: zero quaternion")
                continue
            quaternion[side] = q / n
        if not math.isfinite(t):
            valid[:] = False
            reasons.append("non-finite time")
        return HandFrame(
            t, position, quaternion, valid, label, "; ".join(reasons), clean_grip(grip)
        )

    @property
    def all_valid(self) -> bool:
        return bool(self.valid[0] and self.valid[1])

    def invalidated(self, reason: str) -> HandFrame:
        """A copy with both hands marked invalid (e.g. stale tracker data)."""
        return HandFrame(
            self.t,
            self.position,
            self.quaternion,
            np.zeros(2, dtype=bool),
            self.label,
            reason,
            self.grip,
        )


@runtime_checkable
class HandSource(Protocol):
    """Anything that yields hand frames for the control loop.

    ``frame_at(t)`` returns the newest sample available at time ``t`` (s); the loop
    calls it once per tick with increasing ``t``. ``start_time``/``end_time`` bound the
    source (``end_time`` is ``math.inf`` for a live stream). Live trackers implement the
    same protocol; staleness is judged from ``t - frame.t``.
    """

    @property
    def start_time(self) -> float: ...

    @property
    def end_time(self) -> float: ...

    def frame_at(self, t: float) -> HandFrame: ...
