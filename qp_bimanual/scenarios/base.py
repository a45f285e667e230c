"""What every scenario is: a simulated operator performing a task in front of the robot,
a world of objects with kinematic success rules, and the paper's measures.

The scenario is a command sink: each tick it applies its rules to the reached
end-effector poses and gripper commands. Its operator is one of two kinds:

* **closed loop** (``closed_loop = True``): a
  :class:`~qp_bimanual.input.closed_loop_operator.ClosedLoopOperator` stepped with the
  control loop. It sees the robot and the objects through a visuomotor delay (the
  scenario reports them after its rules ran, :meth:`Scenario.observation`), aims through
  its own *mis-calibrated* belief of the mapping and corrects from what it sees, waits
  for a grasp to hold and retries a failed one. The scenario builds its world in
  :meth:`Scenario.setup` and the task in :meth:`Scenario.program`; every success and its
  time come from the rules firing on the robot's and objects' states.
* **scripted** (the rest): :meth:`Scenario.script` plans the operator's whole motion
  before the run, mapping each robot-world target into the tracking frame through the
  exact inverse of the mapping latched at the first sample, p_goal = EE₀ + s·R·(H − H₀),
  with the aiming errors and corrections of :class:`~qp_bimanual.input.TaskOperator`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.input import GeneratorConfig, OperatorStyle, ReplaySource, TaskOperator
from qp_bimanual.input.closed_loop_operator import (
    ClosedLoopConfig,
    ClosedLoopOperator,
    ClosedLoopPerson,
    Program,
)
from qp_bimanual.input.simulated_operator import SegmentInfo
from qp_bimanual.scenarios.world import Box

AIM_ERROR = 0.01  # [m] RMS miss of a reach before the visual correction (per hand)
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
    family a Study 2 task targets; ``closed_loop``: which operator), build ``objects``
    and the task (closed loop: :meth:`setup` and :meth:`program`; scripted:
    :meth:`script`), apply their rules in :meth:`rules` and report in :meth:`outcome`.

    Args:
        T_world_ee0: (2, 4, 4) the robot's end effectors at the start (ready pose).
        R_world_tracking: (3, 3) tracking → robot world rotation of the mapping.
        motion_scale: s of the mapping.
        seed: draws the operator (style and motion); same seed, same run.
        arms: the arms the operator controls (``(Side.RIGHT,)`` in the single-arm
            condition). A task with a one-handed strategy uses it when the left arm is
            not controlled; the others ignore it.
        mirror_coupling: wherever the operator keeps one hand still while the other
            works, the still hand makes this fraction of the working hand's motion too,
            mirrored (:class:`~qp_bimanual.input.TaskOperator`; default 0: a still hand).
    """

    name: ClassVar[str]
    s_max: ClassVar[int]
    t_max: ClassVar[float]  # [s]
    # the assistance family a Study 2 task targets (None: a Study 1 task)
    target_mode: ClassVar[str | None] = None
    closed_loop: ClassVar[bool] = False

    def __init__(
        self,
        T_world_ee0: np.ndarray,
        R_world_tracking: np.ndarray,
        motion_scale: float,
        seed: int,
        rate_hz: float = 100.0,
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
        self.objects: list[Box] = []
        if self.closed_loop:
            person = ClosedLoopPerson.sample(np.random.default_rng([seed, 78]), ClosedLoopConfig())
            self.operator = ClosedLoopOperator(
                style, person, seed, self.T_world_ee0, self.R, self.scale, self.t_max,
                config, mirror_coupling,
            )  # fmt: skip
            self.H0 = self.operator.start_position
            self.setup()
            self._check_reach()
            self.operator.start(self.program())
            return
        self.operator = TaskOperator(
            style, seed, config, aim_error=AIM_ERROR, mirror_coupling=mirror_coupling
        )
        self.H0 = self.operator.start_position
        try:
            self.script()
        except ConfigError as exc:
            raise ConfigError(
                f"scenario {self.name}: {exc} (the task is laid out for the default robot's "
                "workspace; this robot's mapping puts a target outside the operator's reach)"
            ) from None
        if self.operator.duration > self.t_max:
            raise ConfigError(
                f"scenario {self.name}: the operator's script lasts "
                f"{self.operator.duration:.1f} s, more than t_max = {self.t_max:g} s"
            )
        self.trajectory = self.operator.generate(rate_hz)

    def to_operator(self, p_world: np.ndarray, side: Side) -> np.ndarray:
        """Where ``side``'s hand must be (tracking frame, m) for its goal to be at
        ``p_world``: H₀ + Rᵀ (p − EE₀) / s."""
        return self.H0[side] + self.R.T @ (np.asarray(p_world) - self.T_world_ee0[side, :3, 3]) / (
            self.scale
        )

    def hands_to(self, targets_world: dict[Side, np.ndarray], **move) -> None:
        """Operator move whose mapped goals land on ``targets_world``."""
        targets = {side: self.to_operator(p, side) for side, p in targets_world.items()}
        self.operator.move(targets, **move)

    def hands_meet(self, p_world: np.ndarray, contact: float, **move) -> SegmentInfo:
        """Operator move bringing the hands together, ``contact`` [m] apart along the
        tracking y, about the midpoint of where each hand would be for its goal to be
        at ``p_world``. The operator feels their own hands meet, so this is planned in
        the tracking frame: where the robot's hands end up depends on the operator-vs-
        robot size mismatch of the relative mapping."""
        centre = 0.5 * (
            self.to_operator(p_world, Side.RIGHT) + self.to_operator(p_world, Side.LEFT)
        )
        half = np.array([0.0, 0.5 * contact, 0.0])
        return self.operator.move({Side.RIGHT: centre - half, Side.LEFT: centre + half}, **move)

    def reach_points(self) -> list[tuple[str, Side, np.ndarray]]:
        """Closed-loop scenarios: the task's key points (step name, the hand, robot-world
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

    def source(self) -> ClosedLoopOperator | ReplaySource:
        """The operator as the run's hand source."""
        if self.closed_loop:
            return self.operator
        return ReplaySource(self.trajectory, max_sample_age=math.inf)

    def script(self) -> None:
        """Scripted scenarios: build ``self.objects`` and the operator's moves."""
        raise NotImplementedError(f"scenario {self.name} has no script")

    def setup(self) -> None:
        """Closed-loop scenarios: build ``self.objects`` and the task's state."""
        raise NotImplementedError(f"scenario {self.name} has no setup")

    def program(self) -> Program:
        """Closed-loop scenarios: the operator's task, a generator of steps
        (:mod:`qp_bimanual.input.closed_loop_operator`)."""
        raise NotImplementedError(f"scenario {self.name} has no program")

    def observation(self) -> dict[str, object]:
        """What the operator sees of the objects this tick (a snapshot: the operator
        keeps it for its visuomotor delay)."""
        return {}

    def write(self, command: Command) -> None:
        """One tick: the rules, then (closed loop) what the operator sees."""
        self.rules(command)
        if self.closed_loop:
            self.operator.observe(command.t, command.T_world_ee, self.observation())

    @abstractmethod
    def rules(self, command: Command) -> None:
        """Apply the rules to this tick's reached end-effector poses and gripper
        commands."""

    @abstractmethod
    def outcome(self) -> ScenarioOutcome:
        """The measures of the run so far."""


__all__ = ["AIM_ERROR", "OPERATOR_REACH", "Scenario", "ScenarioOutcome"]
