"""What every scenario is: a simulated operator performing a task in front of the robot,
a world of objects with kinematic success rules, and the paper's measures.

A scenario plans its operator's motion in the *robot* world (where the objects are) and
maps each target into the operator's tracking frame through the inverse of the relative
mimicry mapping latched at the first sample, p_goal = EE₀ + s·R·(H − H₀). So the operator
aims as someone watching the robot would (with the aiming errors and corrections of
:class:`~qp_bimanual.input.TaskOperator`). The robot's own response (velocity limits,
self-collision, the assistance modes) decides whether the task succeeds. The scenario is
a command sink: each tick it applies its rules to the reached end-effector poses.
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
    family a Study 2 task targets), build ``objects`` and the operator
    script in :meth:`script`, apply their rules in :meth:`write` and report in
    :meth:`outcome`.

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
        self.operator = TaskOperator(
            style, seed, config, aim_error=AIM_ERROR, mirror_coupling=mirror_coupling
        )
        self.H0 = self.operator.start_position
        self.objects: list[Box] = []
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

    def source(self) -> ReplaySource:
        """The operator's motion as a hand source."""
        return ReplaySource(self.trajectory, max_sample_age=math.inf)

    @abstractmethod
    def script(self) -> None:
        """Build ``self.objects`` and the operator's moves."""

    @abstractmethod
    def write(self, command: Command) -> None:
        """Apply the rules to this tick's reached end-effector poses."""

    @abstractmethod
    def outcome(self) -> ScenarioOutcome:
        """The measures of the run so far."""


__all__ = ["AIM_ERROR", "OPERATOR_REACH", "Scenario", "ScenarioOutcome"]
