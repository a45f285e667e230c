"""The reusable, backend-neutral task library (installed as ``qp_bimanual.tasks``).

Compose tasks into a :class:`TaskSet` for one tick; a backend (the placo QP in
:mod:`qp_bimanual.backends.qp`) compiles it into persistent solver tasks.

* tracking: :class:`EndEffectorPose` (mimicry, per arm);
* assistance (SPEC 6): :class:`FixedOffset`, :class:`HoldStill`,
  :class:`EndEffectorVelocity` (self-handover deceleration), :class:`SeekingPriority`
  (a weighting rule), :class:`SelfHandoverSettings` / :class:`SelfHandoverGoals`
  (goal arbitration, CasADi);
* smoothness: :class:`Regularization`, :class:`Posture`;
* constraints: :class:`JointPositionLimits`, :class:`JointVelocityLimits`,
  :class:`JointAccelerationLimits` (with :class:`StepBounds`, the admissible step box of
  a tick), :class:`SelfCollisionAvoidance`.
"""

from qp_bimanual.tasks.base import PRIORITIES, Constraint, Priority, Task
from qp_bimanual.tasks.end_effector_pose import EndEffectorPose
from qp_bimanual.tasks.end_effector_velocity import EndEffectorVelocity
from qp_bimanual.tasks.fixed_offset import FixedOffset, proxy_frame, relative_pose_error
from qp_bimanual.tasks.hold_still import HoldStill
from qp_bimanual.tasks.limits import (
    JointAccelerationLimits,
    JointPositionLimits,
    JointVelocityLimits,
    SelfCollisionAvoidance,
    StepBounds,
    braking_step,
    braking_target,
)
from qp_bimanual.tasks.regularization import Posture, Regularization
from qp_bimanual.tasks.seeking_priority import SeekingPriority
from qp_bimanual.tasks.self_handover import SelfHandoverGoals, SelfHandoverSettings
from qp_bimanual.tasks.task_set import TaskSet

__all__ = [
    "PRIORITIES",
    "Constraint",
    "EndEffectorPose",
    "EndEffectorVelocity",
    "FixedOffset",
    "HoldStill",
    "JointAccelerationLimits",
    "JointPositionLimits",
    "JointVelocityLimits",
    "Posture",
    "Priority",
    "Regularization",
    "SeekingPriority",
    "SelfCollisionAvoidance",
    "SelfHandoverGoals",
    "SelfHandoverSettings",
    "StepBounds",
    "Task",
    "TaskSet",
    "braking_step",
    "braking_target",
    "proxy_frame",
    "relative_pose_error",
]
