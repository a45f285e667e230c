"""The bimanual action vocabulary (SPEC section 2), in its fixed index order."""

from __future__ import annotations

ACTION_LABELS: tuple[str, ...] = (
    "fixed_offset",
    "right_hand_fixed",
    "left_hand_fixed",
    "self_handover",
    "right_hand_seeking",
    "left_hand_seeking",
    "null",
)
LABEL_INDEX: dict[str, int] = {label: i for i, label in enumerate(ACTION_LABELS)}
NULL_LABEL = "null"
