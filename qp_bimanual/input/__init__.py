"""Hand input: hand-trajectory files (SPEC section 9), their replay as a hand source,
and an adversarial stream for robustness tests. The simulated operators that produce
such input are :mod:`qp_bimanual.operators`."""

from qp_bimanual.input.sources import ReplaySource
from qp_bimanual.input.trajectory_file import (
    HAND_COLUMNS,
    LABEL_COLUMN,
    NPZ_ARRAYS,
    POSE_FIELDS,
    REQUIRED_COLUMNS,
    TIME_COLUMN,
    HandTrajectory,
    pose_columns,
    read_trajectory,
    write_trajectory,
)

__all__ = [
    "HAND_COLUMNS",
    "LABEL_COLUMN",
    "NPZ_ARRAYS",
    "POSE_FIELDS",
    "REQUIRED_COLUMNS",
    "TIME_COLUMN",
    "HandTrajectory",
    "ReplaySource",
    "pose_columns",
    "read_trajectory",
    "write_trajectory",
]
