"""Hand input: trajectory files (SPEC section 9), file replay, and the simulated operator
(labelled, human-like motion for the demo, training and scenarios)."""

from qp_bimanual.input.simulated_operator import (
    GeneratorConfig,
    OperatorStyle,
    SimulatedOperator,
    SimulatedOperatorSource,
    TaskOperator,
    generate_dataset,
    min_jerk,
)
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
    "GeneratorConfig",
    "OperatorStyle",
    "SimulatedOperator",
    "SimulatedOperatorSource",
    "TaskOperator",
    "generate_dataset",
    "HAND_COLUMNS",
    "LABEL_COLUMN",
    "NPZ_ARRAYS",
    "POSE_FIELDS",
    "REQUIRED_COLUMNS",
    "TIME_COLUMN",
    "HandTrajectory",
    "ReplaySource",
    "min_jerk",
    "pose_columns",
    "read_trajectory",
    "write_trajectory",
]
