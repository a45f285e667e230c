"""Simulated operators: people made of models, who produce labelled two-hand motion
(SPEC sections 2, 3, 9) for the demo, the classifier's training and held-out evaluation,
and the task scenarios. Every one is simulated; nothing here is a human-subject result.

Each part is a module with a small public API:

* the person model of family A: :mod:`.person` (population ranges, one person, the rest
  pose), :mod:`.primitives` (submovements, oscillations, segments), :mod:`.noise`
  (tremor and drift), :mod:`.grammar` (the task grammar that sequences actions);
* three independently written families of labelled motion: A
  (:mod:`.submovement_operator`, built from the parts above), B
  (:mod:`.via_point_operator`) and C (:mod:`.feedback_operator`, stochastic optimal
  feedback control), which share only the dataset writer;
* the scenarios' closed-loop task operator (:mod:`.closed_loop_operator`: family A's
  person stepped with the control loop, watching the robot) and the sympathetic movement
  of a holding hand (:mod:`.mirror_movement`);
* dataset I/O (:mod:`.dataset`: one SPEC §9 CSV per person and a JSON manifest).
"""

from qp_bimanual.operators.closed_loop_operator import ClosedLoopConfig, ClosedLoopOperator
from qp_bimanual.operators.feedback_operator import (
    FeedbackConfig,
    FeedbackOperator,
    generate_dataset_c,
)
from qp_bimanual.operators.person import GeneratorConfig, OperatorStyle, rest_pose
from qp_bimanual.operators.primitives import min_jerk
from qp_bimanual.operators.submovement_operator import (
    SimulatedOperator,
    SimulatedOperatorSource,
    generate_dataset,
)
from qp_bimanual.operators.via_point_operator import (
    ViaPointConfig,
    ViaPointOperator,
    generate_dataset_b,
)

__all__ = [
    "ClosedLoopConfig",
    "ClosedLoopOperator",
    "FeedbackConfig",
    "FeedbackOperator",
    "GeneratorConfig",
    "OperatorStyle",
    "SimulatedOperator",
    "SimulatedOperatorSource",
    "ViaPointConfig",
    "ViaPointOperator",
    "generate_dataset",
    "generate_dataset_b",
    "generate_dataset_c",
    "min_jerk",
    "rest_pose",
]
