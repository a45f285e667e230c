"""The constrained-QP differential-IK backend (placo ``KinematicsSolver`` on Pinocchio).

One tick solves

    min_Δq  Σ_soft w_i ‖J_i Δq − e_i‖²
    s.t.    J_h Δq = e_h                          (hard tasks)
            q_min ≤ q + Δq ≤ q_max                (joint position limits)
            |Δq| ≤ v_max · dt                     (joint velocity limits, dt = tick)
            d_ij + J_ij Δq ≥ margin   ∀ d_ij < trigger   (self-collision)

and applies q ← q + Δq. There is no task gain: each solve tries to close the whole
error, and the velocity limits are what bound the step (so ``dt`` must be the tick).

Tasks are compiled once per name into placo tasks and then *updated* each tick
(targets, weights, priorities); nothing is rebuilt. A task that is absent from a tick's
task set is switched off (weight 0) rather than removed.

Failure policy (a control loop must never crash nor emit an unsafe command):
``ok`` → on a solver failure retry with every hard task and constraint made soft
(``soft_fallback``; position/velocity limits stay hard, and Δq = 0 satisfies them) →
if that fails too, ``hold`` the current configuration (Δq = 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from qp_bimanual.deps import require
from qp_bimanual.errors import ConfigError
from qp_bimanual.robot.loader import LoadedRobot
from qp_bimanual.tasks import (
    Constraint,
    EndEffectorPose,
    JointPositionLimits,
    JointVelocityLimits,
    Posture,
    Regularization,
    SelfCollisionAvoidance,
    Task,
    TaskSet,
)

# Weight given to hard tasks/constraints when the soft-only fallback problem is solved.
FALLBACK_SOFT_WEIGHT = 1e3  # [cost] / [task unit]²


@dataclass(frozen=True, slots=True)
class QPResult:
    """Outcome of one IK step: ``q`` (controlled joints, rad) and how it was obtained."""

    q: np.ndarray
    status: str  # "ok" | "soft_fallback" | "hold"
    error: str = ""


class _Compiled:
    """A placo task/constraint bound to a task name; updated in place every tick."""

    def __init__(self, handle: object, spec: Task | Constraint) -> None:
        self.handle = handle
        self.name = spec.name
        self.priority = ""  # unknown until the first configure()
        self.weights: tuple[float, ...] = ()
        self.active = True

    def update(self, spec: Task | Constraint) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def configure(self, priority: str, weights: tuple[float, ...]) -> None:
        """Call placo's ``configure`` only when priority or weights changed (it is not free)."""
        if priority != self.priority or weights != self.weights:
            self.handle.configure(self.name, priority, *weights)
            self.priority, self.weights = priority, weights

    def disable(self) -> None:
        self.configure("soft", tuple(0.0 for _ in self.weights) or (0.0,))
        self.active = False


class _CompiledPose(_Compiled):
    def update(self, spec: EndEffectorPose) -> None:
        self.handle.T_world_frame = spec.T_world_target
        self.configure(spec.priority, (spec.position_weight, spec.orientation_weight))


class _CompiledRegularization(_Compiled):
    def update(self, spec: Regularization) -> None:
        self.configure(spec.priority, (spec.weight,))


class _CompiledPosture(_Compiled):
    def __init__(self, handle: object, spec: Posture, joint_names: tuple[str, ...]) -> None:
        super().__init__(handle, spec)
        self.joint_names = joint_names
        self.q_target: np.ndarray | None = None

    def update(self, spec: Posture) -> None:
        if self.q_target is None or (self.q_target != spec.q_target).any():
            self.handle.set_joints(dict(zip(self.joint_names, map(float, spec.q_target))))
            self.q_target = np.array(spec.q_target, dtype=float)
        self.configure(spec.priority, (spec.weight,))


class _CompiledSelfCollision(_Compiled):
    def update(self, spec: SelfCollisionAvoidance) -> None:
        self.handle.self_collisions_margin = spec.margin
        self.handle.self_collisions_trigger = spec.trigger
        self.configure(spec.priority, (1.0,))


class PlacoQPBackend:
    """Compile :class:`TaskSet` s into a persistent placo problem and step it.

    Args:
        robot: the loaded robot (its placo wrapper's ``state.q`` is the current q).
        dt: tick [s]; placo scales the velocity limits by it.
    """

    def __init__(self, robot: LoadedRobot, dt: float) -> None:
        placo = require("placo", "the QP IK backend")
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"PlacoQPBackend: dt must be > 0 s, got {dt}")
        self.robot = robot
        self.dt = dt
        self.solver = placo.KinematicsSolver(robot.wrapper)
        self.solver.mask_fbase(True)
        self.solver.dt = dt
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        self._limits_enabled = (True, True)
        self._structure: tuple[int, ...] = ()
        self._bound: list[tuple[_Compiled, Task | Constraint]] = []
        self._compiled: dict[str, _Compiled] = {}
        self._factories: dict[type, Callable[[Task | Constraint], _Compiled]] = {
            EndEffectorPose: self._make_pose,
            Regularization: self._make_regularization,
            Posture: self._make_posture,
            SelfCollisionAvoidance: self._make_self_collision,
        }

    # -- compilation -------------------------------------------------------------------
    def _make_pose(self, spec: EndEffectorPose) -> _Compiled:
        handle = self.solver.add_frame_task(self.robot.ee_frame(spec.side), spec.T_world_target)
        return _CompiledPose(handle, spec)

    def _make_regularization(self, spec: Regularization) -> _Compiled:
        return _CompiledRegularization(self.solver.add_regularization_task(spec.weight), spec)

    def _make_posture(self, spec: Posture) -> _Compiled:
        if len(spec.q_target) != self.robot.n_joints:
            raise ConfigError(
                f"{spec.name}: q_target has {len(spec.q_target)} entries, the robot has "
                f"{self.robot.n_joints} controlled joints"
            )
        return _CompiledPosture(self.solver.add_joints_task(), spec, self.robot.joint_names)

    def _make_self_collision(self, spec: SelfCollisionAvoidance) -> _Compiled:
        return _CompiledSelfCollision(self.solver.add_avoid_self_collisions_constraint(), spec)

    def _compile(self, spec: Task | Constraint) -> _Compiled:
        factory = self._factories.get(type(spec))
        if factory is None:
            raise ConfigError(
                f"the QP backend cannot compile {type(spec).__name__} ({spec.name!r}); "
                f"supported: {sorted(t.__name__ for t in self._factories)}"
            )
        return factory(spec)

    def _sync(self, task_set: TaskSet) -> None:
        """Create tasks seen for the first time, update all, switch off absent ones.

        Fast path: when the tick's task set holds the same task objects as the last one
        (the common case: a policy mutates its tasks in place), only targets and weights
        are pushed to placo.
        """
        structure = (id(task_set), *map(id, task_set.tasks), *map(id, task_set.constraints))
        if structure == self._structure:
            for compiled, spec in self._bound:
                compiled.update(spec)
            return
        kinds = {type(c) for c in task_set.constraints}
        limits = (JointPositionLimits in kinds, JointVelocityLimits in kinds)
        if limits != self._limits_enabled:  # placo switches: no task object behind them
            self.solver.enable_joint_limits(limits[0])
            self.solver.enable_velocity_limits(limits[1])
            self._limits_enabled = limits
        compilable = [
            spec
            for spec in (*task_set.tasks, *task_set.constraints)
            if not isinstance(spec, (JointPositionLimits, JointVelocityLimits))
        ]
        bound: list[tuple[_Compiled, Task | Constraint]] = []
        for spec in compilable:
            compiled = self._compiled.get(spec.name)
            if compiled is None:
                compiled = self._compiled[spec.name] = self._compile(spec)
            compiled.active = True
            compiled.update(spec)
            bound.append((compiled, spec))
        present = {spec.name for spec in compilable}
        for name, compiled in self._compiled.items():
            if name not in present and compiled.active:
                compiled.disable()
        self._structure, self._bound = structure, bound

    # -- solving -----------------------------------------------------------------------
    def _try_solve(self, q_start_full: np.ndarray) -> tuple[np.ndarray | None, str]:
        wrapper = self.robot.wrapper
        try:
            self.solver.solve(True)
        except Exception as exc:  # placo raises RuntimeError/QPError on infeasibility
            wrapper.state.q = q_start_full
            return None, f"{type(exc).__name__}: {exc}"
        q = wrapper.state.q[self.robot.q_index]  # fancy indexing: a copy
        if not math.isfinite(float(q.sum())):
            wrapper.state.q = q_start_full
            return None, "solver returned non-finite joint positions"
        return q, ""

    def solve(self, task_set: TaskSet) -> QPResult:
        """One IK step from the model's current configuration (kinematics up to date).

        Returns the new controlled joint positions; the model's ``state.q`` is left at
        the result (``hold``: unchanged).
        """
        self._sync(task_set)
        q_start_full = self.robot.wrapper.state.q.copy()  # the binding returns a view
        q, error = self._try_solve(q_start_full)
        if q is not None:
            return QPResult(q, "ok")
        softened = self._soften()
        try:
            q, error2 = self._try_solve(q_start_full)
        finally:
            self._restore(softened)
        if q is not None:
            return QPResult(q, "soft_fallback", error)
        return QPResult(
            q_start_full[self.robot.q_index].copy(), "hold", f"{error}; fallback: {error2}"
        )

    def _soften(self) -> list[tuple[_Compiled, str, tuple[float, ...]]]:
        saved = []
        for compiled in self._compiled.values():
            if compiled.active and compiled.priority in ("hard", "scaled"):
                saved.append((compiled, compiled.priority, compiled.weights))
                n = max(len(compiled.weights), 1)
                compiled.configure("soft", (FALLBACK_SOFT_WEIGHT,) * n)
        return saved

    @staticmethod
    def _restore(saved: list[tuple[_Compiled, str, tuple[float, ...]]]) -> None:
        for compiled, priority, weights in saved:
            compiled.configure(priority, weights)

    def dump_status(self) -> None:
        """Print placo's per-task error table (debugging aid)."""
        self.solver.dump_status()
