"""The reusable, backend-neutral task library (installed as ``qp_bimanual.tasks``).

Compose tasks into a :class:`TaskSet` for one tick; a backend (the placo QP in
:mod:`qp_bimanual.backends.qp`) compiles it into persistent solver tasks.
"""

from qp_bimanual.tasks.base import PRIORITIES, Constraint, Priority, Task
from qp_bimanual.tasks.end_effector_pose import EndEffectorPose
from qp_bimanual.tasks.limits import (
    JointPositionLimits,
    JointVelocityLimits,
    SelfCollisionAvoidance,
)
from qp_bimanual.tasks.regularization import Posture, Regularization
from qp_bimanual.tasks.task_set import TaskSet

__all__ = [
    "PRIORITIES",
    "Constraint",
    "EndEffectorPose",
    "JointPositionLimits",
    "JointVelocityLimits",
    "Posture",
    "Priority",
    "Regularization",
    "SelfCollisionAvoidance",
    "Task",
    "TaskSet",
]
