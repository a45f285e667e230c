"""Per-action assistance metrics of a run over the input's ground-truth segments.

Any labelled recording becomes an ablation: replay it assisted and ``--condition
unassisted`` and compare. Each ground-truth segment (a maximal run of ticks with one
label) is scored by what its action's mode is for, from the robot's end-effector poses:

* ``fixed_offset``: deviation of the end effectors' relative pose EE_r⁻¹·EE_l from its
  value at the segment's first tick: position [mm] and rotation angle [deg];
* ``hand_fixed``: drift of the held end effector (right for ``right_hand_fixed``) from
  its position at the segment's first tick [mm];
* ``self_handover``: at the operator's closest approach in the segment, how far the
  robot's hands are from meeting when the operator's do [mm]:

      |d_robot − max(d_operator, d_contact)|,   d_contact = d_robot − s

  with d_robot the end-effector distance, d_operator the operator's hand distance in
  robot units (× the motion scale) and s the hands' *slack*, how much closer they may
  come before they reach the self-collision margin. Where the operator's hands come
  closer than the robot's can (a person's touch is 0–6 cm between the trackers; two
  robot hands stop at their geometry plus the margin), the robot meets them by
  touching: the metric is then its remaining slack, not the unreachable rest.
  ``distance_mismatch_raw_mm`` is |d_robot − d_operator| (what
  the metric is without a collision model, s = ∞);
* ``seeking``: distance of the seeking end effector from its mapped hand [mm].

Each metric is summarised as ``{"median", "max"}`` over its ticks (over segments for
``self_handover``), with the number of ``segments``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from qp_bimanual.geometry import pose_inverse
from qp_bimanual.hands import Side

_HELD = {"right_hand_fixed": Side.RIGHT, "left_hand_fixed": Side.LEFT}
_SEEKING = {"right_hand_seeking": Side.RIGHT, "left_hand_seeking": Side.LEFT}


def _summary(values: list[float]) -> dict[str, float]:
    if not values:
        return {"median": math.nan, "max": math.nan}
    return {"median": float(np.median(values)), "max": float(np.max(values))}


class AssistMetrics:
    """Accumulates the metrics tick by tick (:meth:`add`); :meth:`result` summarises.

    Args:
        motion_scale: the retargeting's motion scale [-].
        hand_slack: returns the hands' slack s [m] at the tick just added (e.g.
            :meth:`~qp_bimanual.controller.SharedController.hand_slack`); called only at
            an operator's closer approach in a self-handover. None: s = ∞.
    """

    def __init__(self, motion_scale: float, hand_slack: Callable[[], float] | None = None) -> None:
        self.scale = motion_scale
        self._hand_slack = hand_slack
        self._label: str | None = None
        self._start: np.ndarray | None = None  # segment reference (relative pose or point)
        # at the closest approach so far: operator, robot and contact distance [m]
        self._closest: tuple[float, float, float] | None = None
        self._segments = {"fixed_offset": 0, "hand_fixed": 0, "self_handover": 0, "seeking": 0}
        self._values: dict[str, list[float]] = {
            "relative_position_deviation_mm": [],
            "relative_orientation_deviation_deg": [],
            "held_ee_drift_mm": [],
            "distance_mismatch_mm": [],
            "distance_mismatch_raw_mm": [],
            "tracking_error_mm": [],
        }

    def add(
        self,
        label: str | None,
        T_world_ee: np.ndarray,
        T_world_hand: np.ndarray | None,
        hand_position: np.ndarray,
        hands_valid: bool,
    ) -> None:
        """One tick: its ground-truth ``label``, the reached end-effector poses (2, 4, 4),
        the mapped hands (2, 4, 4; NaN where invalid) and the operator's raw hand
        positions (2, 3) [m, tracking frame]."""
        if label != self._label:
            self._close_segment()
            self._label = label
            self._open_segment(label, T_world_ee)
        v = self._values
        if label == "fixed_offset":
            T_rel = pose_inverse(T_world_ee[Side.RIGHT]) @ T_world_ee[Side.LEFT]
            T_0 = self._start
            v["relative_position_deviation_mm"].append(
                1e3 * float(np.linalg.norm(T_rel[:3, 3] - T_0[:3, 3]))
            )
            cos = 0.5 * (float(np.trace(T_0[:3, :3].T @ T_rel[:3, :3])) - 1.0)
            v["relative_orientation_deviation_deg"].append(
                math.degrees(math.acos(max(-1.0, min(1.0, cos))))
            )
        elif label in _HELD:
            p = T_world_ee[_HELD[label], :3, 3]
            v["held_ee_drift_mm"].append(1e3 * float(np.linalg.norm(p - self._start)))
        elif label == "self_handover" and hands_valid:
            operator = self.scale * float(np.linalg.norm(hand_position[0] - hand_position[1]))
            if self._closest is None or operator < self._closest[0]:
                robot = float(np.linalg.norm(T_world_ee[0, :3, 3] - T_world_ee[1, :3, 3]))
                slack = self._hand_slack() if self._hand_slack is not None else math.inf
                self._closest = (operator, robot, robot - slack)
        elif label in _SEEKING and T_world_hand is not None:
            side = _SEEKING[label]
            target = T_world_hand[side, :3, 3]
            if np.all(np.isfinite(target)):
                error = np.linalg.norm(T_world_ee[side, :3, 3] - target)
                v["tracking_error_mm"].append(1e3 * float(error))

    def _open_segment(self, label: str | None, T_world_ee: np.ndarray) -> None:
        if label == "fixed_offset":
            self._segments["fixed_offset"] += 1
            self._start = pose_inverse(T_world_ee[Side.RIGHT]) @ T_world_ee[Side.LEFT]
        elif label in _HELD:
            self._segments["hand_fixed"] += 1
            self._start = T_world_ee[_HELD[label], :3, 3].copy()
        elif label == "self_handover":
            self._segments["self_handover"] += 1
            self._closest = None
        elif label in _SEEKING:
            self._segments["seeking"] += 1

    def _close_segment(self) -> None:
        if self._label == "self_handover" and self._closest is not None:
            operator, robot, contact = self._closest
            self._values["distance_mismatch_mm"].append(1e3 * abs(robot - max(operator, contact)))
            self._values["distance_mismatch_raw_mm"].append(1e3 * abs(robot - operator))
            self._closest = None

    def result(self) -> dict[str, dict] | None:
        """JSON-ready metrics of the modes whose actions occurred (None: none did)."""
        self._close_segment()
        self._label = None
        v, n = self._values, self._segments
        out: dict[str, dict] = {}
        if n["fixed_offset"]:
            out["fixed_offset"] = {
                "segments": n["fixed_offset"],
                "relative_position_deviation_mm": _summary(v["relative_position_deviation_mm"]),
                "relative_orientation_deviation_deg": _summary(
                    v["relative_orientation_deviation_deg"]
                ),
            }
        if n["hand_fixed"]:
            out["hand_fixed"] = {
                "segments": n["hand_fixed"],
                "held_ee_drift_mm": _summary(v["held_ee_drift_mm"]),
            }
        if n["self_handover"]:
            out["self_handover"] = {
                "segments": n["self_handover"],
                "distance_mismatch_mm": _summary(v["distance_mismatch_mm"]),
                "distance_mismatch_raw_mm": _summary(v["distance_mismatch_raw_mm"]),
            }
        if n["seeking"]:
            out["seeking"] = {
                "segments": n["seeking"],
                "tracking_error_mm": _summary(v["tracking_error_mm"]),
            }
        return out or None


class EngagementMetrics:
    """False engagements of a labelled run and what they cost.

    An *engagement* is a tick whose engaged mode differs from the previous tick's and is
    not mimicry. It is *false* when the mode that the ground-truth label would engage
    (``mode_of(label)``, under the same enable flags) is a different one. The cost of a
    false engagement is measured where it acts, by the hand error ‖p_ee − p_hand‖ [mm]
    (the end effector against the operator's mapped hand, the larger of the two sides)
    on falsely engaged ticks, beside the same error on ticks of correct mimicry (truth
    and decision both without a mode)."""

    def __init__(self, mode_of: Callable[[str], str | None], dt: float) -> None:
        self._mode_of = mode_of
        self._dt = dt
        self._previous: str | None = None
        self.engagements = self.false_engagements = self.labelled_ticks = 0
        self._false_error: list[float] = []
        self._mimicry_error: list[float] = []

    def add(
        self, label: str | None, mode: str | None, T_world_ee: np.ndarray, T_world_hand
    ) -> None:
        """One tick: its ground-truth label, the engaged mode key, the end-effector and
        mapped-hand poses (2, 4, 4) [m] (``T_world_hand`` None: hands not mapped)."""
        previous, self._previous = self._previous, mode
        if label is None:
            return
        self.labelled_ticks += 1
        truth = self._mode_of(label)
        if mode is not None and mode != previous:
            self.engagements += 1
            self.false_engagements += mode != truth
        if T_world_hand is None or (mode is not None and mode == truth):
            return
        error = 1e3 * float(
            np.max(np.linalg.norm(T_world_ee[:, :3, 3] - T_world_hand[:, :3, 3], axis=1))
        )
        if mode is not None:
            self._false_error.append(error)
        elif truth is None:
            self._mimicry_error.append(error)

    def result(self) -> dict | None:
        """``None`` for an unlabelled run."""
        if not self.labelled_ticks:
            return None
        minutes = self.labelled_ticks * self._dt / 60.0
        return {
            "engagements": self.engagements,
            "false_engagements": self.false_engagements,
            "false_engagements_per_min": self.false_engagements / minutes,
            "false_engaged_ticks": len(self._false_error),
            "hand_error_mm": {  # None where no tick of the kind occurred (JSON has no NaN)
                "false_engaged": _summary(self._false_error) if self._false_error else None,
                "correct_mimicry": (_summary(self._mimicry_error) if self._mimicry_error else None),
            },
        }
