"""The constrained-QP differential-IK backend (placo ``KinematicsSolver`` on Pinocchio).

One tick solves

    min_Δq  Σ_soft w_i ‖J_i Δq − e_i‖²
    s.t.    J_h Δq = e_h                          (hard tasks)
            q_min ≤ q + Δq ≤ q_max                (joint position limits)
            |Δq| ≤ v_max · dt                     (joint velocity limits, dt = tick)
            lo ≤ Δq ≤ hi                          (the tick's step box, when given:
                                                   acceleration and braking bounds)
            −J_d,ij Δq ≤ β_ij    (self-collision: pairs that could need braking
                                  approach no faster than they can stop at the margin;
                                  :class:`~qp_bimanual.tasks.SelfCollisionAvoidance`)

and applies q ← q + Δq. There is no task gain: each solve tries to close the whole
error, and the velocity limits are what bound the step (so ``dt`` must be the tick).
With the controller's ``tracking_deceleration``, pose targets are moved towards their
goals along a braking curve (:func:`~qp_bimanual.tasks.braking_target`) instead of
jumping to them, so that acceleration-limited joints neither overshoot nor chatter.

A hard task holds only to first order: the step leaves a second-order residual
(~1e-5 m for a 2 mm/tick carry). For the hard relative pose of :class:`FixedOffset` the
step is followed by a Gauss–Newton projection, Δq_c = argmin ‖Δq_c‖ s.t. J_rel Δq_c =
−e_rel within the remaining position and velocity bounds, which brings the residual to
~1e-8 m or less (tested to 1e-6 m under random goal sequences).

Tasks are compiled once per name into placo tasks and then *updated* each tick
(targets, weights, priorities); nothing is rebuilt per tick. A soft task at zero weight
(a mode that is off, or a task absent from the tick's set) is taken out of the solver,
which would still compute it, and re-created the next time it is switched on (not the
posture, whose weight fades off and on as the arms lag their goals).

Failure policy (a control loop must never crash nor emit an unsafe command):
``ok`` → on a solver failure retry with every hard task and constraint made soft
(``soft_fallback``; the joint bounds stay hard, and a box is never empty) → if that
fails too, ``hold`` the current configuration (Δq = 0; the controller's safety stage
turns it into the deceleration the box allows).

The step box goes to placo as its joint position limits, written in place into the
model's limit vectors before each solve (q + lo, q + hi: placo reads them at every
solve), which costs two vector writes and no extra constraint rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from qp_bimanual.deps import require
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.jit import kernel
from qp_bimanual.robot.loader import LoadedRobot
from qp_bimanual.safety import ClearanceMonitor, distance_rows
from qp_bimanual.tasks import (
    Constraint,
    EndEffectorPose,
    EndEffectorVelocity,
    FixedOffset,
    HoldStill,
    JointPositionLimits,
    JointVelocityLimits,
    Posture,
    Regularization,
    SelfCollisionAvoidance,
    Task,
    TaskSet,
    braking_target,
    relative_pose_error,
)
from qp_bimanual.tasks.base import blend_weight
from qp_bimanual.tasks.limits import braking_row_bounds

# Weight given to hard tasks/constraints when the soft-only fallback problem is solved.
FALLBACK_SOFT_WEIGHT = 1e3  # [cost] / [task unit]²
# Hard relative pose: a Gauss–Newton step when the residual exceeds the tolerance. One
# step takes the second-order residual of a QP step (≤ ~2e-4 m in the violent bench
# motion) to roughly its square; a second one runs only if joint bounds held the first
# one back.
PROJECTION_TOLERANCE = 1e-7  # [m] / [rad], 10x below what the hard variant promises
PROJECTION_ITERATIONS = 2


@dataclass(frozen=True, slots=True)
class QPResult:
    """Outcome of one IK step: ``q`` (controlled joints, rad) and how it was obtained."""

    q: np.ndarray
    status: str  # "ok" | "soft_fallback" | "hold"
    error: str = ""


class _Compiled:
    """A placo task bound to a task name; updated in place every tick.

    A soft task whose weights are all zero is *removed* from the solver (placo still
    computes a zero-weight task: ~1.5 µs each per solve) and re-created from ``make``
    when it is switched on again. Constraints are never removed (``remove`` None):
    placo crashes when a removed constraint is added back.
    """

    def __init__(
        self,
        name: str,
        make: Callable[[], object],
        remove: Callable[[object], None] | None,
    ) -> None:
        self.name = name
        self._make, self._remove = make, remove
        self.handle: object | None = make()
        self.priority = ""  # unknown until the first configure()
        self.weights: tuple[float, ...] = ()
        self.active = True

    def update(self, spec: Task | Constraint) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def configure(self, priority: str, weights: tuple[float, ...]) -> None:
        """Push priority and weights to placo, only when they changed (it is not free);
        remove or re-create the task as it switches off or on."""
        if priority == self.priority and weights == self.weights:
            return
        if self._remove is not None and priority == "soft" and not any(weights):
            if self.handle is not None:
                self._remove(self.handle)
                self.handle = None
        else:
            if self.handle is None:
                self.handle = self._make()
            self.handle.configure(self.name, priority, *weights)
        self.priority, self.weights = priority, weights

    def disable(self) -> None:
        self.configure("soft", tuple(0.0 for _ in self.weights) or (0.0,))
        self.active = False

    def leaves(self) -> tuple[_Compiled, ...]:
        """The placo tasks behind this compiled task (composites have several)."""
        return (self,)


class _TargetShaper:
    """Braking-curve pose targets (:func:`~qp_bimanual.tasks.braking_target`) for one end
    effector frame, remembering the goal of the previous tick."""

    def __init__(
        self,
        frame_pose: Callable[[str], np.ndarray],
        frame: str,
        steps: tuple[float, float] | None,
    ) -> None:
        self.frame_pose, self.frame, self.steps = frame_pose, frame, steps
        self.goal_prev: np.ndarray | None = None

    def __call__(self, T_world_goal: np.ndarray) -> np.ndarray:
        if self.steps is None:
            return T_world_goal
        target = braking_target(
            self.frame_pose(self.frame), T_world_goal, self.goal_prev, *self.steps
        )
        self.goal_prev = np.array(T_world_goal, dtype=float)
        return target


class _CompiledPose(_Compiled):
    def __init__(
        self,
        name: str,
        make: Callable[[], object],
        remove: Callable[[object], None],
        shaper: _TargetShaper,
    ) -> None:
        super().__init__(name, make, remove)
        self.shaper = shaper

    def update(self, spec: EndEffectorPose) -> None:
        self.configure(spec.priority, (spec.position_weight, spec.orientation_weight))
        if self.handle is not None:
            self.handle.T_world_frame = self.shaper(spec.T_world_target)
        else:
            self.shaper.goal_prev = None


class _CompiledRegularization(_Compiled):
    def update(self, spec: Regularization) -> None:
        self.configure(spec.priority, (spec.weight,))


class _CompiledPosture(_Compiled):
    def __init__(
        self,
        name: str,
        make: Callable[[], object],
        remove: Callable[[object], None] | None,
        joint_names: tuple[str, ...],
    ) -> None:
        super().__init__(name, make, remove)
        self.joint_names = joint_names
        self.q_target: bytes | None = None  # the target pushed to placo

    def update(self, spec: Posture) -> None:
        had_handle = self.handle
        self.configure(spec.priority, (spec.weight,))
        if self.handle is None:
            return
        # bytes compare: a fifth of the cost of an array compare, on every tick
        if (
            self.handle is not had_handle
            or self.q_target is None
            or self.q_target != np.asarray(spec.q_target, dtype=float).tobytes()
        ):
            self.handle.set_joints(dict(zip(self.joint_names, map(float, spec.q_target))))
            self.q_target = np.asarray(spec.q_target, dtype=float).tobytes()


class _CompiledVelocity(_Compiled):
    """‖Δp_ee‖²: a position task whose target is the end effector's current position."""

    def __init__(
        self,
        name: str,
        make: Callable[[], object],
        remove: Callable[[object], None],
        frame: str,
        frame_pose: Callable[[str], np.ndarray],
    ) -> None:
        super().__init__(name, make, remove)
        self.frame, self.frame_pose = frame, frame_pose

    def update(self, spec: EndEffectorVelocity) -> None:
        self.configure(spec.priority, (spec.weight,))
        if self.handle is not None:
            self.handle.target_world = self.frame_pose(self.frame)[:3, 3]


class _CompiledFixedOffset(_Compiled):
    """Relative frame task (right → left EE) plus one proxy-tracking frame task per EE.

    The relative part has the spec's priority while fully engaged (``blend`` 1) and is
    soft with blended weights during a switching ramp (a hard equality cannot fade).
    """

    def __init__(
        self,
        name: str,
        relative: _Compiled,
        proxies: tuple[_Compiled, ...],
        shapers: tuple[_TargetShaper, ...],
    ) -> None:
        self.name, self.handle = name, None
        self.priority, self.weights, self.active = "", (), True
        self.relative, self.proxies, self.shapers = relative, proxies, shapers
        self._off = False  # pushed as off (blend 0): nothing to do while it stays off

    def leaves(self) -> tuple[_Compiled, ...]:
        return (self.relative, *self.proxies)

    @property
    def enforced_hard(self) -> bool:
        return self.relative.active and self.relative.priority in ("hard", "scaled")

    def update(self, spec: FixedOffset) -> None:
        a, engaging = spec.blend, not spec.releasing
        if a <= 0.0 and self._off:
            return
        self._off = a <= 0.0
        for leaf in self.leaves():
            leaf.active = True
        if a >= 1.0 and engaging and spec.priority in ("hard", "scaled"):
            self.relative.configure(spec.priority, (1.0, 1.0))
        else:
            self.relative.configure(
                "soft",
                (
                    blend_weight(spec.relative_position_weight, a, engaging),
                    blend_weight(spec.relative_orientation_weight, a, engaging),
                ),
            )
        if self.relative.handle is not None:
            self.relative.handle.T_a_b = spec.T_right_left
        weights = (a * spec.proxy_position_weight, a * spec.proxy_orientation_weight)
        for proxy in self.proxies:
            proxy.configure("soft", weights)
        if a > 0.0:
            for proxy, shape, T_world_target in zip(self.proxies, self.shapers, spec.targets()):
                proxy.handle.T_world_frame = shape(T_world_target)
        else:
            for shape in self.shapers:
                shape.goal_prev = None

    def disable(self) -> None:
        for leaf in self.leaves():
            leaf.disable()
        self.active = False
        self._off = False


class _CompiledSelfCollision(_Compiled):
    """:class:`SelfCollisionAvoidance` as joint-space half-spaces A q⁺ ≤ b (placo's
    ``JointSpaceHalfSpacesConstraint`` on the configuration after the step, nq columns),
    one row per pair closer than the trigger, rebuilt every solve from the clearance
    monitor's exact distances and distance Jacobians (see the class's braking curve).
    placo's own self-collision constraint (d + J Δq ≥ margin) stops a pair dead at the
    margin, which no acceleration-limited arm can do.
    """

    def __init__(self, name: str, backend: PlacoQPBackend) -> None:
        self.backend = backend
        nq = backend.robot.wrapper.model.nq
        self._idle = (np.zeros((1, nq)), np.ones(1))  # 0 ≤ 1: no pair near
        super().__init__(
            name,
            lambda: backend.solver.add_joint_space_half_spaces_constraint(*self._idle),
            None,
        )
        self.spec: SelfCollisionAvoidance | None = None
        self.rows = 0
        self._all_pairs: np.ndarray | None = None

    def update(self, spec: SelfCollisionAvoidance) -> None:
        self.spec = spec
        self.configure(spec.priority, (1.0,))

    def refresh(self, q: np.ndarray, step_lower: np.ndarray, step_upper: np.ndarray) -> None:
        """Rows for the solve from controlled joints ``q`` within the step box."""
        backend, spec, robot = self.backend, self.spec, self.backend.robot
        monitor = backend.clearance_monitor()
        monitor.update(q)
        lipschitz, a_max, dt = monitor.coefficients, robot.a_max, backend.dt
        if self._all_pairs is None:
            self._all_pairs = np.arange(monitor.n_pairs, dtype=np.int64)
        # pairs that could need braking (a fast arm must start braking far out)
        pairs = spec.may_bind(
            monitor.distances, lipschitz, step_lower, step_upper, a_max, dt, self._all_pairs
        )
        self.rows = len(pairs)
        if not len(pairs):
            self.handle.A, self.handle.b = self._idle
            return
        J_world, points, normals = monitor.witnesses(pairs)
        self.handle.A, self.handle.b = _collision_half_spaces(
            J_world, robot.v_index, points, normals, monitor.distances, pairs,
            *monitor.supports, lipschitz, a_max, step_lower, step_upper, dt,
            spec.margin, spec.braking_share, q, robot.q_index, self._idle[0].shape[1],
        )  # fmt: skip


@kernel
def _collision_half_spaces(
    J_world: np.ndarray,
    v_index: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    distances: np.ndarray,
    pairs: np.ndarray,
    support_a: np.ndarray,
    support_b: np.ndarray,
    lipschitz: np.ndarray,
    a_max: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    dt: float,
    margin: float,
    share: float,
    q: np.ndarray,
    q_index: np.ndarray,
    nq: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The collision rows A q⁺ ≤ b of ``pairs`` in one compiled call: their distance
    Jacobians and witness-point motion over the box's centre step
    (:func:`~qp_bimanual.safety.distance_rows`), the braking-curve bounds
    (:func:`~qp_bimanual.tasks.limits.braking_row_bounds`), as half-spaces
    (:func:`_half_spaces`). ``J_world`` (6, nv) over the model's velocity entries
    (controlled joint j at ``v_index[j]``); ``distances`` and ``lipschitz`` of all
    pairs."""
    n, k = len(v_index), len(pairs)
    J = np.empty((6, n))
    for r in range(6):
        for j in range(n):
            J[r, j] = J_world[r, v_index[j]]
    centre = np.empty(n)
    for j in range(n):
        centre[j] = 0.5 * (lo[j] + hi[j])
    d, L = np.empty(k), np.empty((k, n))
    for i in range(k):
        d[i] = distances[pairs[i]]
        for j in range(n):
            L[i, j] = lipschitz[pairs[i], j]
    grad, sliding = distance_rows(J, points, d, normals, pairs, support_a, support_b, centre)
    bound = braking_row_bounds(d, grad, a_max, lo, hi, dt, sliding, L, margin, share)
    return _half_spaces(grad, bound, q, q_index, nq)


@kernel
def _half_spaces(
    J: np.ndarray, bound: np.ndarray, q: np.ndarray, q_index: np.ndarray, nq: int
) -> tuple[np.ndarray, np.ndarray]:
    """The rows −J_d (q⁺ − q) ≤ bound as A q⁺ ≤ b over placo's nq configuration
    entries (controlled joint j at ``q_index[j]``)."""
    k, n = J.shape
    A = np.zeros((k, nq))
    b = bound.copy()
    for i in range(k):
        for j in range(n):
            A[i, q_index[j]] = -J[i, j]
            b[i] -= J[i, j] * q[j]
    return A, b


class PlacoQPBackend:
    """Compile :class:`TaskSet` s into a persistent placo problem and step it.

    Args:
        robot: the loaded robot (its placo wrapper's ``state.q`` is the current q).
        dt: tick [s]; placo scales the velocity limits by it.
    """

    def __init__(
        self,
        robot: LoadedRobot,
        dt: float,
        clearance: ClearanceMonitor | None = None,
        tracking_deceleration: tuple[float, float] | None = None,
    ) -> None:
        placo = require("placo", "the QP IK backend")
        self.tracking_deceleration = tracking_deceleration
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
        self._v_cols, self._q_cols = robot.v_cols, robot.q_cols
        model = robot.wrapper.model
        self._model_lower, self._model_upper = model.lowerPositionLimit, model.upperPositionLimit
        self._step_box: tuple[np.ndarray, np.ndarray] | None = None
        self._clearance = clearance
        self._structure: tuple[int, ...] = ()
        self._bound: list[tuple[_Compiled, Task | Constraint]] = []
        self._compiled: dict[str, _Compiled] = {}
        # frame → world pose at the solve's start configuration (forward kinematics once
        # a solve per frame: several tasks read the same end effector)
        self._frame_poses: dict[str, np.ndarray] = {}
        self._ee_frames = tuple(robot.ee_frame(side) for side in SIDES)
        self._factories: dict[type, Callable[[Task | Constraint], _Compiled]] = {
            EndEffectorPose: self._make_pose,
            HoldStill: self._make_pose,
            EndEffectorVelocity: self._make_velocity,
            FixedOffset: self._make_fixed_offset,
            Regularization: self._make_regularization,
            Posture: self._make_posture,
            SelfCollisionAvoidance: self._make_self_collision,
        }

    # -- compilation -------------------------------------------------------------------
    def _make_pose(self, spec: EndEffectorPose) -> _Compiled:
        return _CompiledPose(
            spec.name,
            self._frame_task_maker(spec.side),
            self.solver.remove_task,
            self._shaper(spec.side),
        )

    def _shaper(self, side: Side) -> _TargetShaper:
        steps = None
        if self.tracking_deceleration is not None:
            linear, angular = self.tracking_deceleration
            steps = (linear * self.dt**2, angular * self.dt**2)
        return _TargetShaper(self._frame_pose, self.robot.ee_frame(side), steps)

    def _make_velocity(self, spec: EndEffectorVelocity) -> _Compiled:
        frame = self.robot.ee_frame(spec.side)
        return _CompiledVelocity(
            spec.name,
            lambda: self.solver.add_position_task(frame, np.zeros(3)),
            self.solver.remove_task,
            frame,
            self._frame_pose,
        )

    def _make_fixed_offset(self, spec: FixedOffset) -> _Compiled:
        right, left = self.robot.ee_frame(Side.RIGHT), self.robot.ee_frame(Side.LEFT)
        relative = _Compiled(
            f"{spec.name}_relative",
            lambda: self.solver.add_relative_frame_task(right, left, np.eye(4)),
            self._remove_relative_frame_task,
        )
        proxies = tuple(
            _Compiled(
                f"{spec.name}_{side.label}_proxy",
                self._frame_task_maker(side),
                self.solver.remove_task,
            )
            for side in SIDES
        )
        return _CompiledFixedOffset(
            spec.name, relative, proxies, tuple(self._shaper(side) for side in SIDES)
        )

    def _frame_task_maker(self, side: Side) -> Callable[[], object]:
        frame = self.robot.ee_frame(side)
        return lambda: self.solver.add_frame_task(frame, np.eye(4))

    def _remove_relative_frame_task(self, handle: object) -> None:
        # placo's remove_task takes a Task or a FrameTask, not a RelativeFrameTask
        self.solver.remove_task(handle.position())
        self.solver.remove_task(handle.orientation())

    def _make_regularization(self, spec: Regularization) -> _Compiled:
        return _CompiledRegularization(
            spec.name,
            lambda: self.solver.add_regularization_task(spec.weight),
            self.solver.remove_task,
        )

    def _make_posture(self, spec: Posture) -> _Compiled:
        if len(spec.q_target) != self.robot.n_joints:
            raise ConfigError(
                f"{spec.name}: q_target has {len(spec.q_target)} entries, the robot has "
                f"{self.robot.n_joints} controlled joints"
            )
        # never taken out at zero weight: the pull fades off and on whenever an arm lags
        # its goal (MimicryWeights.posture_fade), and re-creating it costs more than the
        # ~1.5 µs placo spends on it at zero weight
        return _CompiledPosture(
            spec.name, self.solver.add_joints_task, None, self.robot.joint_names
        )

    def _make_self_collision(self, spec: SelfCollisionAvoidance) -> _Compiled:
        return _CompiledSelfCollision(spec.name, self)

    def clearance_monitor(self) -> ClearanceMonitor:
        """The clearance monitor the self-collision rows read (the controller's, shared
        with its safety check, or one of the backend's own)."""
        if self._clearance is None:
            self._clearance = ClearanceMonitor(self.robot)
        return self._clearance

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

    def reset(self) -> None:
        """Nothing to forget: a QP step depends only on the current configuration."""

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

    def solve(
        self,
        task_set: TaskSet,
        step_lower: np.ndarray | None = None,
        step_upper: np.ndarray | None = None,
        T_world_ee: np.ndarray | None = None,
    ) -> QPResult:
        """One IK step from the model's current configuration (kinematics up to date).

        ``step_lower``/``step_upper`` [rad]: the tick's admissible step box
        (:class:`~qp_bimanual.tasks.StepBounds`), enforced as hard bounds; without them
        the joint limits are the robot's and the velocity limits v_max·dt.
        ``T_world_ee`` (2, 4, 4): the end effectors' poses at that configuration, if
        the caller has them (saves their forward kinematics). Returns the new
        controlled joint positions; the model's ``state.q`` is left at the result
        (``hold``: unchanged).
        """
        self._frame_poses = {} if T_world_ee is None else dict(zip(self._ee_frames, T_world_ee))
        self._sync(task_set)
        q_start_full = self.robot.wrapper.state.q.copy()  # the binding returns a view
        q_start = q_start_full[self._q_cols]
        self._set_step_box(q_start, step_lower, step_upper)
        for compiled, _ in self._bound:
            if isinstance(compiled, _CompiledSelfCollision) and compiled.active:
                if self._step_box is None:
                    robot = self.robot
                    step = robot.v_max * self.dt
                    box = (
                        np.maximum(robot.q_lower - q_start, -step),
                        np.minimum(robot.q_upper - q_start, step),
                    )
                else:
                    box = self._step_box
                compiled.refresh(q_start, *box)
        q, error = self._try_solve(q_start_full)
        if q is not None:
            for compiled in self._compiled.values():
                if isinstance(compiled, _CompiledFixedOffset) and compiled.enforced_hard:
                    q = self._project_relative(compiled, q_start_full)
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

    def _frame_pose(self, frame: str) -> np.ndarray:
        """(4, 4) world pose of ``frame`` at the solve's start configuration."""
        T = self._frame_poses.get(frame)
        if T is None:
            T = self._frame_poses[frame] = self.robot.wrapper.get_T_world_frame(frame)
        return T

    def _set_step_box(
        self, q: np.ndarray, step_lower: np.ndarray | None, step_upper: np.ndarray | None
    ) -> None:
        robot = self.robot
        if step_lower is None or step_upper is None:
            if self._step_box is None:
                return
            self._model_lower[self._q_cols] = robot.q_lower
            self._model_upper[self._q_cols] = robot.q_upper
            self._step_box = None
            return
        self._model_lower[self._q_cols] = q + step_lower
        self._model_upper[self._q_cols] = q + step_upper
        self._step_box = (step_lower, step_upper)

    def _project_relative(
        self, compiled: _CompiledFixedOffset, q_start_full: np.ndarray
    ) -> np.ndarray:
        """Gauss–Newton projection of the solver output onto the hard relative pose
        T_r_l (see the module docstring); returns the controlled q, written into the
        model (kinematics not updated, as after a placo solve)."""
        robot, wrapper = self.robot, self.robot.wrapper
        right, left = robot.ee_frame(Side.RIGHT), robot.ee_frame(Side.LEFT)
        T_right_left = compiled.relative.handle.T_a_b
        q_start = q_start_full[robot.q_index]
        if self._step_box is None:
            step = robot.v_max * self.dt
            lower = np.maximum(robot.q_lower, q_start - step)
            upper = np.minimum(robot.q_upper, q_start + step)
        else:
            lower, upper = q_start + self._step_box[0], q_start + self._step_box[1]
        q_full = wrapper.state.q.copy()
        get = wrapper.get_T_world_frame
        for _ in range(PROJECTION_ITERATIONS):
            wrapper.update_kinematics()
            e = relative_pose_error(get(right), get(left), T_right_left)
            if np.abs(e).max() < PROJECTION_TOLERANCE:
                break
            J = relative_pose_jacobian(wrapper, right, left, T_right_left, self._v_cols)
            q = q_full[robot.q_index]
            # bounds that always admit Δq = 0 (the solver output sits on some of them)
            dq_min = np.minimum(lower - q, 0.0)
            dq_max = np.maximum(upper - q, 0.0)
            dq, clamped = bounded_min_norm_step(J, -e, dq_min, dq_max)
            q_full[robot.q_index] = q + dq
            wrapper.state.q = q_full
            if not clamped:  # a full Newton step leaves ~|e|²: no need to look again
                break
        return q_full[robot.q_index]

    def _soften(self) -> list[tuple[_Compiled, str, tuple[float, ...]]]:
        saved = []
        for compiled in self._compiled.values():
            for leaf in compiled.leaves():
                if leaf.active and leaf.priority in ("hard", "scaled"):
                    saved.append((leaf, leaf.priority, leaf.weights))
                    n = max(len(leaf.weights), 1)
                    leaf.configure("soft", (FALLBACK_SOFT_WEIGHT,) * n)
        return saved

    @staticmethod
    def _restore(saved: list[tuple[_Compiled, str, tuple[float, ...]]]) -> None:
        for compiled, priority, weights in saved:
            compiled.configure(priority, weights)

    def dump_status(self) -> None:
        """Print placo's per-task error table (debugging aid)."""
        self.solver.dump_status()


def relative_pose_jacobian(
    wrapper: object,
    frame_a: str,
    frame_b: str,
    T_a_b: np.ndarray,
    v_cols: slice | np.ndarray,
) -> np.ndarray:
    """Jacobian J (6, n) of the error e of :func:`relative_pose_error` w.r.t. the
    controlled joints (velocity columns ``v_cols``), from the frames' world-aligned
    Jacobians J = [J_v; J_ω]:

        ∂e_p/∂q = J_v,b − J_v,a + [R_a t_ab]× J_ω,a,     ∂e_o/∂q ≈ J_ω,b − J_ω,a

    (the orientation row is exact at e_o = 0, which is where it is used). Needs the
    model's kinematics up to date.
    """
    T_a = wrapper.get_T_world_frame(frame_a)
    J_a = wrapper.frame_jacobian(frame_a, "local_world_aligned")[:, v_cols]
    J_b = wrapper.frame_jacobian(frame_b, "local_world_aligned")[:, v_cols]
    r = (T_a[:3, :3] @ T_a_b[:3, 3]).tolist()
    J = J_b - J_a
    w = J_a[3:]
    J[0] += r[1] * w[2] - r[2] * w[1]  # rows of [r]× J_ω,a
    J[1] += r[2] * w[0] - r[0] * w[2]
    J[2] += r[0] * w[1] - r[1] * w[0]
    return J


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A x = b for a small symmetric positive-definite A (LAPACK dposv; np.linalg.solve
    costs several µs of Python overhead), least squares if A is singular."""
    from scipy.linalg.lapack import dposv

    _, x, info = dposv(A, b)
    if info != 0:
        return np.linalg.lstsq(A, b, rcond=None)[0]
    return x


def bounded_min_norm_step(
    J: np.ndarray, r: np.ndarray, lower: np.ndarray, upper: np.ndarray, damping: float = 1e-12
) -> tuple[np.ndarray, bool]:
    """Smallest Δq with J Δq = r and lower ≤ Δq ≤ upper (active set on the bounds), and
    whether any bound was active.

    Joints whose least-norm step would leave their bounds are clamped and the rest of
    ``r`` is taken by the free joints; ``damping`` regularises J Jᵀ. If the bounds make
    ``r`` unreachable the result is the clamped best effort.
    """
    m = len(r)
    A = J @ J.T
    A.flat[:: m + 1] += damping
    dq = J.T @ _solve_spd(A, r)
    out = (dq < lower) | (dq > upper)
    if not out.any():  # the common case: nothing near a bound
        return dq, False
    free = np.ones(J.shape[1], dtype=bool)
    for _ in range(J.shape[1]):
        dq[out] = np.minimum(np.maximum(dq[out], lower[out]), upper[out])
        free &= ~out
        if not free.any():
            break
        Jf = J[:, free]
        A = Jf @ Jf.T
        A.flat[:: m + 1] += damping
        dq[free] = Jf.T @ _solve_spd(A, r - J[:, ~free] @ dq[~free])
        out = free & ((dq < lower) | (dq > upper))
        if not out.any():
            break
    return np.minimum(np.maximum(dq, lower), upper), True
