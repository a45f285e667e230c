"""What every scenario is: a simulated operator performing a task in front of the robot,
a world of objects with kinematic success rules, and the paper's measures.

The operator is a :class:`~qp_bimanual.operators.closed_loop_operator.ClosedLoopOperator`
stepped with the control loop: it sees the robot and the objects through a visuomotor
delay (the scenario reports them after its rules ran, :meth:`Scenario.observation`),
aims through its own *mis-calibrated* belief of the mapping and corrects from what it
sees, waits for a grasp to hold and retries a failed one. The scenario builds its world
in :meth:`Scenario.setup` and the task in :meth:`Scenario.program`. It is a command sink:
each tick it applies its rules to the reached end-effector poses and gripper commands,
so every success and its time come from the robot's and objects' states in the run.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.operators import GeneratorConfig, OperatorStyle
from qp_bimanual.operators.closed_loop_operator import (
    ClosedLoopConfig,
    ClosedLoopOperator,
    ClosedLoopPerson,
    Program,
)
from qp_bimanual.scenarios.world import Box, GripperEdges

# A standing person's reach [m, tracking frame]: the task decides where the hands go, so
# the operator's workspace guard is their reach, not the generator's default box (which
# keeps its *random* tasks in a comfortable region in front of the chest).
OPERATOR_REACH = ((0.05, -0.85, 0.6), (0.9, 0.85, 1.7))


@dataclass
class ScenarioOutcome:
    """Sub-task successes ``s`` of ``s_max``, the completion time [s] (``t_max`` when
    not completed) and task-specific metrics."""

    successes: int
    s_max: int
    time_s: float
    t_max: float
    metrics: dict[str, float] = field(default_factory=dict)

    @property
    def score(self) -> float:
        """SPEC §7 compound score s/s_max + ((t_max − t)/t_max)·(s/s_max), in [0, 2]."""
        ratio = self.successes / self.s_max
        return ratio + max(0.0, (self.t_max - self.time_s) / self.t_max) * ratio


class Scenario(ABC):
    """A task. Subclasses set the class constants (``target_mode``: the assistance
    family a Study 2 task targets), build ``objects`` and the task's state in
    :meth:`setup`, the operator's task in :meth:`program`, apply their rules in
    :meth:`rules` and report in :meth:`outcome`.

    Args:
        T_world_ee0: (2, 4, 4) the robot's end effectors at the start (ready pose).
        R_world_tracking: (3, 3) tracking → robot world rotation of the mapping.
        motion_scale: s of the mapping.
        seed: draws the operator (person model and closed-loop person); same seed,
            same run.
        arms: the arms the operator controls (``(Side.RIGHT,)`` in the single-arm
            condition). A task with a one-handed strategy uses it when the left arm is
            not controlled; the others ignore it.
        mirror_coupling: wherever the operator keeps one hand still while the other
            works, the still hand makes this fraction of the working hand's motion too,
            mirrored (default 0: a still hand).
    """

    name: ClassVar[str]
    s_max: ClassVar[int]
    t_max: ClassVar[float]  # [s]
    # the assistance family a Study 2 task targets (None: a Study 1 task)
    target_mode: ClassVar[str | None] = None

    def __init__(
        self,
        T_world_ee0: np.ndarray,
        R_world_tracking: np.ndarray,
        motion_scale: float,
        seed: int,
        arms: tuple[Side, ...] = SIDES,
        mirror_coupling: float = 0.0,
    ) -> None:
        self.seed = seed
        self.arms = tuple(arms)
        self.T_world_ee0 = np.array(T_world_ee0, dtype=float)
        self.R = np.asarray(R_world_tracking, dtype=float)
        self.scale = float(motion_scale)
        config = GeneratorConfig(workspace_min=OPERATOR_REACH[0], workspace_max=OPERATOR_REACH[1])
        style = OperatorStyle.sample(np.random.default_rng([seed, 77]), config)
        person = ClosedLoopPerson.sample(np.random.default_rng([seed, 78]), ClosedLoopConfig())
        self.operator = ClosedLoopOperator(
            style, person, seed, self.T_world_ee0, self.R, self.scale, self.t_max,
            config, mirror_coupling,
        )  # fmt: skip
        self.H0 = self.operator.start_position
        self.objects: list[Box] = []
        self._grippers = GripperEdges()
        self.setup()
        self._check_reach()
        self.operator.start(self.program())

    def to_operator(self, p_world: np.ndarray, side: Side) -> np.ndarray:
        """Where ``side``'s hand must be (tracking frame, m) for its goal to be at
        ``p_world`` through the controller's mapping: H₀ + Rᵀ (p − EE₀) / s."""
        return self.H0[side] + self.R.T @ (np.asarray(p_world) - self.T_world_ee0[side, :3, 3]) / (
            self.scale
        )

    def reach_points(self) -> list[tuple[str, Side, np.ndarray]]:
        """The task's key points (step name, the hand, robot-world
        position [m]) the operator's hands must be able to reach."""
        return []

    def _check_reach(self) -> None:
        """Refuse a layout whose key points map outside the operator's reach (through the
        controller's mapping, before the run)."""
        lo, hi = (np.asarray(b) for b in OPERATOR_REACH)
        for what, side, p_world in self.reach_points():
            hand = self.to_operator(p_world, side)
            if np.any(hand < lo) or np.any(hand > hi):
                raise ConfigError(
                    f"scenario {self.name}: task step {what!r} needs the {side.label} hand at "
                    f"{np.round(hand, 3).tolist()} m, outside the operator's reach "
                    f"{list(OPERATOR_REACH)} (the task is laid out for the default robot's "
                    "workspace; this robot's mapping puts it out of reach)"
                )

    def source(self) -> ClosedLoopOperator:
        """The operator as the run's hand source."""
        return self.operator

    @abstractmethod
    def setup(self) -> None:
        """Build ``self.objects`` and the task's state."""

    @abstractmethod
    def program(self) -> Program:
        """The operator's task, a generator of steps
        (:mod:`qp_bimanual.operators.closed_loop_operator`)."""

    def observation(self) -> dict[str, object]:
        """What the operator sees of the objects this tick (a snapshot: the operator
        keeps it for its visuomotor delay)."""
        return {}

    def write(self, command: Command) -> None:
        """One tick: the grippers that closed or opened (:meth:`gripper_closed`,
        :meth:`gripper_opened`), the rules, then what the operator sees."""
        closing, opening = self._grippers.update(command.grip)
        for side in closing:
            self.gripper_closed(side, command)
        for side in opening:
            self.gripper_opened(side, command)
        self.rules(command)
        self.operator.observe(command.t, command.T_world_ee, self.observation())

    def gripper_closed(self, side: Side, command: Command) -> None:
        """``side``'s gripper closed this tick (:class:`~.world.GripperEdges`): the
        moment a grasp is decided. Default: nothing to grasp (the trash bin's palms)."""
        return None

    def gripper_opened(self, side: Side, command: Command) -> None:
        """``side``'s gripper opened this tick: what it held is let go. Default: nothing."""
        return None

    @abstractmethod
    def rules(self, command: Command) -> None:
        """Apply the rules to this tick's reached end-effector poses (after the gripper
        events)."""

    @abstractmethod
    def outcome(self) -> ScenarioOutcome:
        """The measures of the run so far."""


__all__ = ["OPERATOR_REACH", "Scenario", "ScenarioOutcome"]
