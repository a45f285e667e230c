"""Hand input: trajectory files (SPEC section 9), file replay, three independently
designed families of simulated operators (labelled, human-like motion for the demo,
training and evaluation): family A (:mod:`.simulated_operator`), family B
(:mod:`.via_point_operator`) and family C (:mod:`.feedback_operator`, stochastic optimal
feedback control), and the scenarios' closed-loop operator
(:mod:`.closed_loop_operator`, family A's person model stepped with the control loop)."""

from qp_bimanual.input.feedback_operator import (
    FeedbackConfig,
    FeedbackOperator,
    generate_dataset_c,
)
from qp_bimanual.input.simulated_operator import (
    GeneratorConfig,
    OperatorStyle,
    SimulatedOperator,
    SimulatedOperatorSource,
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
from qp_bimanual.input.via_point_operator import (
    ViaPointConfig,
    ViaPointOperator,
    generate_dataset_b,
)

__all__ = [
    "FeedbackConfig",
    "FeedbackOperator",
    "generate_dataset_c",
    "GeneratorConfig",
    "OperatorStyle",
    "SimulatedOperator",
    "SimulatedOperatorSource",
    "generate_dataset",
    "HAND_COLUMNS",
    "LABEL_COLUMN",
    "NPZ_ARRAYS",
    "POSE_FIELDS",
    "REQUIRED_COLUMNS",
    "TIME_COLUMN",
    "HandTrajectory",
    "ReplaySource",
    "ViaPointConfig",
    "ViaPointOperator",
    "generate_dataset_b",
    "min_jerk",
    "pose_columns",
    "read_trajectory",
    "write_trajectory",
]
