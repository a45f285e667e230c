"""A task set: everything one IK step must satisfy and optimise."""

from __future__ import annotations

from dataclasses import dataclass, field

from qp_bimanual.errors import ConfigError
from qp_bimanual.tasks.base import Constraint, Task


@dataclass
class TaskSet:
    """Tasks (costs or equalities) plus constraints for one tick.

    Names must be unique: a backend keys its compiled tasks by name and updates them in
    place from one tick to the next.
    """

    tasks: list[Task] = field(default_factory=list)
    constraints: list[Constraint] = field(default_factory=list)

    def __post_init__(self) -> None:
        names = [t.name for t in self.tasks] + [c.name for c in self.constraints]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"TaskSet: duplicate task names {dup}")
