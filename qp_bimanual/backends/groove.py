"""The groove-loss (RelaxedIK-style) IK backend: the same task library, compiled into one
nonlinear objective over the joint angles (SPEC section 8),

    θ* = argmin_θ Σ_k w_k · groove_k(χ_k(θ))    s.t.  q_min ≤ θ ≤ q_max
                                                     [|θ − q_prev| ≤ v_max·dt: "bounded"]

    groove(x; t, d, c, f, g) = −exp(−(x − t)^d / (2c²)) + f · (x − t)^g

solved each tick from the previous solution (warm start). Terms χ_k and how each task
compiles (weights: the paper's and RelaxedIK's bimanual values, :class:`GrooveWeights`;
each term's loss shape: :class:`GrooveShapes`):

==========================  ===========================================================
task                        groove terms
==========================  ===========================================================
EndEffectorPose (per arm)   ‖p − p_goal‖ (50 · w_p) and the rotation distance
                            ‖R − R_goal‖_F / √2 ≈ angle (49 · w_o)
(always)                    joint velocity ‖θ − q₁‖ (4), acceleration ‖θ − 2q₁ + q₂‖
                            (0.5), jerk ‖θ − 3q₁ + 3q₂ − q₃‖ (0.2), with q₁, q₂, q₃ the
                            last configurations; end-effector velocity ‖p(θ) − p(q₁)‖
                            per arm (1)
HoldStill                   its arm's end-effector velocity weight 1 → 5 (paper), in
                            proportion to the task's weight over ``hold_reference``
EndEffectorVelocity         the end-effector velocity weight max(1, 50 · w) (w in pose
                            position-weight units; self-handover: 1 → 2 over 1 s)
FixedOffset                 χf1: each end effector at its proxy position (150 · α),
                            χf2: (‖p_l − p_r‖ − d_f) (1000 · α), χf3: each end
                            effector's orientation in the proxy frame (200 · α); a
                            ``hard`` priority compiles the same (every term is soft)
SeekingPriority             (already in the pose weights: 2:1)
Posture                     w ‖θ − q_ref‖² (plain quadratic, as in the QP)
Regularization              (the joint-velocity term plays its part)
SelfCollisionAvoidance      Σ v², v = max(0, trigger − d) / (trigger − margin) over the
                            pairs' primitive distances d (capsule points to capsules and
                            exact boxes, :mod:`.casadi_kinematics`), in a groove (1);
                            *soft*: RelaxedIK has no hard collision constraint
JointPositionLimits         bounds
JointVelocityLimits         bounds |θ − q₁| ≤ v_max·dt in the ``bounded`` variant; nothing
                            in ``relaxedik`` (upstream RelaxedIK: soft velocity only)
==========================  ===========================================================

Solvers (all warm-started, each with an iteration cap): CasADi ``sqpmethod`` with the
``qrqp`` QP solver and a Gauss–Newton Hessian (``sqp``, default), IPOPT (``ipopt``), and
SciPy SLSQP (``slsqp``, RelaxedIK's original) on CasADi-generated gradients. The exact
Hessian of a groove objective is indefinite wherever a residual is not small (the FK's
curvature times the residual, and the groove's well): plain exact-Hessian SQP then takes
steps that do not descend (measured: 708 of 3,000 plates ticks held in the
``relaxedik`` variant) and, regularised, needs 3× the time. A solve that fails, returns
non-finite values or ends worse than standing still (the objective above its value at
q₁) holds the configuration (status ``hold``), like the QP backend's last resort; a
solve stopped by its iteration cap is used (``capped``, counted in :attr:`stats`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from qp_bimanual.backends.casadi_kinematics import SymbolicKinematics, box_of, capsule_of
from qp_bimanual.backends.qp import QPResult
from qp_bimanual.deps import require
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.robot.loader import LoadedRobot
from qp_bimanual.tasks import (
    EndEffectorPose,
    EndEffectorVelocity,
    FixedOffset,
    HoldStill,
    JointPositionLimits,
    JointVelocityLimits,
    Posture,
    Regularization,
    SelfCollisionAvoidance,
    TaskSet,
)

SOLVERS: tuple[str, ...] = ("sqp", "ipopt", "slsqp")
VARIANTS: tuple[str, ...] = ("bounded", "relaxedik")
HESSIANS: tuple[str, ...] = ("gauss-newton", "exact")


@dataclass(frozen=True)
class Groove:
    """groove(x) = −exp(−(x − t)^d / (2c²)) + f·(x − t)^g (RelaxedIK's loss shape):
    a narrow well of width c at x = t plus a polynomial wall. ``d`` and ``g`` are
    positive even integers (the loss is then smooth and symmetric about t)."""

    t: float = 0.0
    d: int = 2
    c: float = 0.1
    f: float = 10.0
    g: int = 2

    def __post_init__(self) -> None:
        for name in ("d", "g"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value > 0 and value % 2 == 0):
                raise ConfigError(f"Groove.{name} must be a positive even integer, got {value!r}")
        if not (math.isfinite(self.c) and self.c > 0.0 and math.isfinite(self.f) and self.f >= 0.0):
            raise ConfigError(f"Groove: need c > 0 and f >= 0, got c={self.c!r}, f={self.f!r}")

    def __call__(self, x):
        """The loss of ``x`` (a float, a NumPy array or a CasADi expression)."""
        u = x - self.t
        exp = np.exp if isinstance(u, (float, int, np.ndarray)) else _casadi().exp
        return -exp(-(u**self.d) / (2.0 * self.c**2)) + self.f * u**self.g

    def of_square(self, x2):
        """The loss of x ≥ 0 given x² (t = 0 only): no square root, smooth at x = 0."""
        if self.t != 0.0:
            raise ConfigError("Groove.of_square needs t = 0")
        exp = np.exp if isinstance(x2, (float, int, np.ndarray)) else _casadi().exp
        return -exp(-(x2 ** (self.d // 2)) / (2.0 * self.c**2)) + self.f * x2 ** (self.g // 2)

    def slope_of_square(self, x2):
        """dG/d(x²) for t = 0 (x² ≥ 0): (d/2) s^(d/2−1) e^(−s^(d/2)/2c²) / 2c² +
        f (g/2) s^(g/2−1), s = x². Non-negative: the Gauss–Newton weight."""
        exp = np.exp if isinstance(x2, (float, int, np.ndarray)) else _casadi().exp
        c2, hd, hg = 2.0 * self.c**2, self.d // 2, self.g // 2
        return exp(-(x2**hd) / c2) * hd * x2 ** (hd - 1) / c2 + self.f * hg * x2 ** (hg - 1)

    def derivative(self, x):
        """d groove / dx = exp(−u^d / 2c²) · d u^(d−1) / 2c² + f g u^(g−1), u = x − t.
        (Upstream RelaxedIK writes the second part as 2 f u, right only for g = 2.)"""
        u = np.asarray(x, dtype=float) - self.t
        c2 = 2.0 * self.c**2
        return np.exp(-(u**self.d) / c2) * self.d * u ** (self.d - 1) / c2 + (
            self.f * self.g * u ** (self.g - 1)
        )


@dataclass(frozen=True)
class GrooveWeights:
    """Term weights (SPEC section 8: RelaxedIK's ``get_bimanual``; the modes' from the
    paper's supplement 5.7). Each is dimensionless: the groove of its χ is."""

    position: float = 50.0  # per arm, × the pose task's w_p
    orientation: float = 49.0  # per arm, × w_o
    joint_velocity: float = 4.0
    joint_acceleration: float = 0.5
    joint_jerk: float = 0.2
    ee_velocity: float = 1.0  # per arm, the base the hold and handover modes raise
    hold_velocity: float = 5.0  # a held arm's end-effector velocity weight
    hold_reference: float = 50.0  # the HoldStill weight that means "fully held"
    fixed_offset_position: float = 150.0  # χf1
    fixed_offset_distance: float = 1000.0  # χf2
    fixed_offset_orientation: float = 200.0  # χf3
    self_collision: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"GrooveWeights.{f.name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class GrooveShapes:
    """The loss shape (t, d, c, f, g) of each term. Defaults: SPEC section 8 and
    RelaxedIK's, t 0, d 2, c 0.1, f 10, g 2, for every term; χ is in metres for
    positions, radians (≈) for orientations, radians per tick for the joint terms and
    dimensionless for self-collision. The NLP takes each groove of a distance from its
    square, so every term must have t = 0."""

    position: Groove = field(default_factory=Groove)
    orientation: Groove = field(default_factory=Groove)
    joint_velocity: Groove = field(default_factory=Groove)
    joint_acceleration: Groove = field(default_factory=Groove)
    joint_jerk: Groove = field(default_factory=Groove)
    ee_velocity: Groove = field(default_factory=Groove)
    fixed_offset_position: Groove = field(default_factory=Groove)  # χf1
    fixed_offset_distance: Groove = field(default_factory=Groove)  # χf2
    fixed_offset_orientation: Groove = field(default_factory=Groove)  # χf3
    self_collision: Groove = field(default_factory=Groove)

    def __post_init__(self) -> None:
        for f in fields(self):
            shape = getattr(self, f.name)
            if not isinstance(shape, Groove) or shape.t != 0.0:
                raise ConfigError(
                    f"GrooveShapes.{f.name} must be a Groove with t = 0, got {shape!r}"
                )


@dataclass(frozen=True)
class GrooveConfig:
    """The groove backend's settings (validated on construction).

    Attributes:
        solver: ``sqp`` (CasADi sqpmethod + qrqp), ``ipopt`` or ``slsqp`` (SciPy).
        variant: ``bounded`` (hard per-tick velocity bounds, the fair comparison) or
            ``relaxedik`` (velocity limits only as the soft velocity term, as upstream).
        max_iterations: the solver's iteration cap per tick (RelaxedIK caps SLSQP too).
        weights: term weights.
        shapes: the loss shape of each term (:class:`GrooveShapes`).
        capsule_points: points sampled on each collision capsule's segment.
        hessian: the ``sqp`` solver's Hessian: ``gauss-newton`` (default; for each term
            w·G(‖r‖²), w·2G'(‖r‖²)·JᵀJ: positive semidefinite, so every QP step is a
            descent step, and about half the cost of the exact one) or ``exact``
            (CasADi's, regularised where indefinite). IPOPT always uses its exact
            Hessian with its own inertia correction.
    """

    solver: str = "sqp"
    variant: str = "bounded"
    max_iterations: int = 10
    weights: GrooveWeights = field(default_factory=GrooveWeights)
    shapes: GrooveShapes = field(default_factory=GrooveShapes)
    capsule_points: int = 3
    hessian: str = "gauss-newton"

    def __post_init__(self) -> None:
        for name, choices in (("solver", SOLVERS), ("variant", VARIANTS), ("hessian", HESSIANS)):
            if getattr(self, name) not in choices:
                raise ConfigError(
                    f"GrooveConfig.{name} must be one of {choices}, got {getattr(self, name)!r}"
                )
        for name in ("max_iterations", "capsule_points"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"GrooveConfig.{name} must be an integer >= 1, got {value!r}")

    @property
    def label(self) -> str:
        """``groove-<solver>-<variant>``, the comparison's name for it."""
        return f"groove-{self.solver}-{self.variant}"


def _casadi():
    return require("casadi", "the groove-loss backend")


class _Parameters:
    """Named blocks of the NLP's parameter vector (build symbols, pack values)."""

    def __init__(self, ca) -> None:
        self._ca, self._blocks, self._size = ca, {}, 0
        self.symbols: list[object] = []

    def add(self, name: str, n: int):
        sym = self._ca.SX.sym(name, n)
        self._blocks[name] = slice(self._size, self._size + n)
        self._size += n
        self.symbols.append(sym)
        return sym

    def vector(self):
        return self._ca.vertcat(*self.symbols)

    def empty(self) -> np.ndarray:
        return np.zeros(self._size)

    def set(self, values: np.ndarray, name: str, value) -> None:
        values[self._blocks[name]] = np.ravel(value)


@dataclass
class GrooveStats:
    """Per-backend solver counters: solves, iteration-capped solves, holds."""

    solves: int = 0
    capped: int = 0
    holds: int = 0


class GrooveBackend:
    """Compile :class:`TaskSet` s into the groove objective and solve it each tick.

    Args:
        robot: the loaded robot (its model's ``state.q`` is the current q; left at the
            result after a solve, kinematics not updated, as the QP backend does).
        dt: tick [s] (the ``bounded`` variant's per-tick velocity bounds).
        config: solver, variant, weights and loss shape.
        self_collision: the pairs' capsule term is built only when the robot record
            enables it; it is active when the task set holds a
            :class:`SelfCollisionAvoidance`.
    """

    def __init__(self, robot: LoadedRobot, dt: float, config: GrooveConfig | None = None) -> None:
        ca = _casadi()
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"GrooveBackend: dt must be > 0 s, got {dt}")
        self.robot, self.dt = robot, dt
        self.config = config = config or GrooveConfig()
        self.stats = GrooveStats()
        kin = SymbolicKinematics(robot)
        theta = kin.q
        n = robot.n_joints
        P = _Parameters(ca)
        q1, q2, q3 = P.add("q1", n), P.add("q2", n), P.add("q3", n)
        shapes = config.shapes

        # every term is w · G(‖r(θ)‖²): its weight symbol, its residual r and G (its
        # groove, or None: the identity, for the plain quadratic posture term)
        terms: list[tuple[object, object, Groove | None]] = []

        def add(weight: str, residual, shape: Groove | None) -> None:
            terms.append((P.add(weight, 1), residual, shape))

        add("w_joint_velocity", theta - q1, shapes.joint_velocity)
        add("w_joint_acceleration", theta - 2 * q1 + q2, shapes.joint_acceleration)
        add("w_joint_jerk", theta - 3 * q1 + 3 * q2 - q3, shapes.joint_jerk)
        ee = {side: kin.frame_pose(robot.ee_frame(side)) for side in SIDES}
        for side in SIDES:
            tag = side.label
            R, p = ee[side]
            p_goal, R_goal = P.add(f"{tag}_p_goal", 3), ca.reshape(P.add(f"{tag}_R_goal", 9), 3, 3)
            add(f"{tag}_w_position", p - p_goal, shapes.position)
            add(f"{tag}_w_orientation", ca.vec(R - R_goal) / math.sqrt(2.0), shapes.orientation)
            add(f"{tag}_w_ee_velocity", p - P.add(f"{tag}_p_prev", 3), shapes.ee_velocity)
            p_proxy = P.add(f"{tag}_p_proxy", 3)
            R_proxy = ca.reshape(P.add(f"{tag}_R_proxy", 9), 3, 3)
            add(f"{tag}_w_f1", p - p_proxy, shapes.fixed_offset_position)
            add(f"{tag}_w_f3", ca.vec(R - R_proxy) / math.sqrt(2.0),
                shapes.fixed_offset_orientation)  # fmt: skip
        gap = ee[Side.LEFT][1] - ee[Side.RIGHT][1]
        d_f = P.add("d_f", 1)
        add("w_f2", ca.sqrt(ca.sumsqr(gap) + 1e-12) - d_f, shapes.fixed_offset_distance)
        q_ref = P.add("q_ref", n)
        add("w_posture", theta - q_ref, None)
        self._collision_pairs = 0
        if robot.description.self_collision.pairs:
            add("w_collision", self._collision_residual(kin, P), shapes.self_collision)
        objective = 0
        gauss_newton = 0  # Σ w · 2 G'(s) JᵀJ, s = ‖r‖²: positive semidefinite
        for weight, r, shape in terms:
            s2 = ca.sumsqr(r)
            objective += weight * (shape.of_square(s2) if shape is not None else s2)
            slope = shape.slope_of_square(s2) if shape is not None else 1.0
            J = ca.jacobian(r, theta)
            gauss_newton += weight * 2.0 * slope * ca.mtimes(J.T, J)
        self._P, self._theta = P, theta
        p_vec = P.vector()
        self._objective = ca.Function("groove_objective", [theta, p_vec], [objective])
        self._solve = self._make_solver(ca, theta, p_vec, objective, gauss_newton)
        self._x_prev: np.ndarray | None = None
        self.reset()

    def _collision_residual(self, kin: SymbolicKinematics, P: _Parameters):
        """v over the checked pairs' sampled distances d, v = max(0, trigger − d) /
        (trigger − margin) (its squared norm is the collision χ): capsule point to
        capsule point (less both radii), capsule point to box (less the capsule's
        radius); for two boxes, the first one's capsule against the second box."""
        ca = _casadi()
        robot, n_points = self.robot, self.config.capsule_points
        model, cm = robot.wrapper.model, robot.wrapper.collision_model
        shapes: dict[str, list] = {}
        for obj in cm.geometryObjects:
            shapes.setdefault(model.frames[obj.parentFrame].name, []).append(
                (capsule_of(obj), box_of(obj))
            )
        margin, trigger = P.add("collision_margin", 1), P.add("collision_trigger", 1)
        distances = []
        for link_a, link_b in robot.description.self_collision.pairs:
            for cap_a, box_a in shapes.get(link_a, []):
                for cap_b, box_b in shapes.get(link_b, []):
                    if box_a is not None and box_b is None:  # the box second
                        cap_a, box_a, cap_b, box_b = cap_b, box_b, cap_a, box_a
                    points_a = kin.capsule_points(cap_a, n_points)
                    if box_b is not None:
                        distances += [kin.point_box_distance(pa, box_b) - cap_a.radius
                                      for pa in points_a]  # fmt: skip
                        continue
                    radii = cap_a.radius + cap_b.radius
                    for pb in kin.capsule_points(cap_b, n_points):
                        distances += [ca.sqrt(ca.sumsqr(pa - pb) + 1e-12) - radii
                                      for pa in points_a]  # fmt: skip
            self._collision_pairs += 1
        return ca.fmax(0, trigger - ca.vertcat(*distances)) / (trigger - margin)

    def _make_solver(self, ca, theta, p_vec, objective, gauss_newton):
        cfg = self.config
        n_x, n_p = theta.numel(), p_vec.numel()
        if cfg.solver == "slsqp":
            value_grad = ca.Function(
                "groove_fg", [theta, p_vec], [objective, ca.gradient(objective, theta)]
            )
            return _SLSQP(value_grad, cfg.max_iterations)
        nlp = {"x": theta, "p": p_vec, "f": objective}
        hessian = {}
        if cfg.hessian == "gauss-newton" and cfg.solver == "sqp":
            lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", 0)
            H = ca.densify(lam_f * gauss_newton)
            names = (["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
            inputs = [theta, p_vec, lam_f, lam_g]
            hessian["hess_lag"] = ca.Function("nlp_hess_l", inputs, [H], *names)
        if cfg.solver == "sqp":
            opts = {
                "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                  "error_on_fail": False},
                "max_iter": cfg.max_iterations,
                "print_time": False,
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "error_on_fail": False,
                **hessian,
            }  # fmt: skip
            if cfg.hessian == "exact":  # indefinite away from the goals: regularise it
                opts["convexify_strategy"] = "regularize"
            return _CasadiNLP(ca.nlpsol("groove_sqp", "sqpmethod", nlp, opts), n_x, n_p)
        opts = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "ipopt.max_iter": cfg.max_iterations,
            "ipopt.warm_start_init_point": "yes",
            "error_on_fail": False,
        }  # IPOPT: its exact Hessian, with its own inertia correction
        return _CasadiNLP(ca.nlpsol("groove_ipopt", "ipopt", nlp, opts), n_x, n_p)

    def reset(self) -> None:
        """Forget the motion history (the next solve starts from rest)."""
        self._history: list[np.ndarray] = []

    # -- compilation of one tick's task set ---------------------------------------------
    def _parameters(self, task_set: TaskSet, q1: np.ndarray) -> tuple[np.ndarray, bool]:
        """The parameter vector of this tick and whether velocity bounds apply."""
        P, w, robot = self._P, self.config.weights, self.robot
        history = self._history
        q2 = history[-2] if len(history) >= 2 else q1
        q3 = history[-3] if len(history) >= 3 else q2
        values = P.empty()
        for name, value in (("q1", q1), ("q2", q2), ("q3", q3), ("q_ref", robot.q_ready)):
            P.set(values, name, value)
        P.set(values, "w_joint_velocity", w.joint_velocity)
        P.set(values, "w_joint_acceleration", w.joint_acceleration)
        P.set(values, "w_joint_jerk", w.joint_jerk)
        # the end effectors at q1: the model's kinematics are up to date at a solve's start
        p_prev = [robot.T_world_ee(side)[:3, 3] for side in SIDES]
        ee_velocity = {side: w.ee_velocity for side in SIDES}
        bounded = False
        if self._collision_pairs:  # off (weight 0) unless the set asks; a valid scale
            P.set(values, "collision_margin", 0.0)
            P.set(values, "collision_trigger", 1.0)
        for side in SIDES:
            P.set(values, f"{side.label}_p_prev", p_prev[side])
            P.set(values, f"{side.label}_R_proxy", np.eye(3).ravel(order="F"))
            P.set(values, f"{side.label}_R_goal", np.eye(3).ravel(order="F"))
        for spec in (*task_set.tasks, *task_set.constraints):
            if isinstance(spec, HoldStill):  # before EndEffectorPose: it subclasses it
                share = (
                    min(spec.position_weight / w.hold_reference, 1.0) if w.hold_reference else 0.0
                )
                ee_velocity[spec.side] += share * (w.hold_velocity - w.ee_velocity)
            elif isinstance(spec, EndEffectorPose):
                tag = spec.side.label
                P.set(values, f"{tag}_p_goal", spec.T_world_target[:3, 3])
                P.set(values, f"{tag}_R_goal", spec.T_world_target[:3, :3].ravel(order="F"))
                P.set(values, f"{tag}_w_position", w.position * spec.position_weight)
                P.set(values, f"{tag}_w_orientation", w.orientation * spec.orientation_weight)
            elif isinstance(spec, EndEffectorVelocity):
                if spec.weight > 0.0:  # in pose position-weight units, as w_p is
                    weight = w.position * spec.weight
                    ee_velocity[spec.side] = max(ee_velocity[spec.side], weight)
            elif isinstance(spec, FixedOffset):
                a = spec.blend
                targets = spec.targets() if a > 0.0 else np.tile(np.eye(4), (2, 1, 1))
                for side in SIDES:
                    tag = side.label
                    P.set(values, f"{tag}_p_proxy", targets[side, :3, 3])
                    P.set(values, f"{tag}_R_proxy", targets[side, :3, :3].ravel(order="F"))
                    f1 = a * w.fixed_offset_position * spec.proxy_position_weight
                    f3 = a * w.fixed_offset_orientation * spec.proxy_orientation_weight
                    P.set(values, f"{tag}_w_f1", f1)
                    P.set(values, f"{tag}_w_f3", f3)
                P.set(values, "d_f", spec.distance)
                P.set(values, "w_f2", a * w.fixed_offset_distance)
            elif isinstance(spec, Posture):
                P.set(values, "q_ref", spec.q_target)
                P.set(values, "w_posture", spec.weight)
            elif isinstance(spec, SelfCollisionAvoidance):
                if self._collision_pairs:
                    P.set(values, "w_collision", w.self_collision)
                    P.set(values, "collision_margin", spec.margin)
                    P.set(values, "collision_trigger", spec.trigger)
            elif isinstance(spec, JointVelocityLimits):
                bounded = self.config.variant == "bounded"
            elif not isinstance(spec, (Regularization, JointPositionLimits)):
                raise ConfigError(
                    f"the groove backend cannot compile {type(spec).__name__} ({spec.name!r})"
                )
        for side in SIDES:
            P.set(values, f"{side.label}_w_ee_velocity", ee_velocity[side])
        return values, bounded

    # -- solving -------------------------------------------------------------------------
    def solve(
        self,
        task_set: TaskSet,
        step_lower: np.ndarray | None = None,
        step_upper: np.ndarray | None = None,
        T_world_ee: np.ndarray | None = None,
    ) -> QPResult:
        """One IK step from the model's current configuration (as the QP backend; the
        ``bounded`` variant takes the tick's step box as its bounds, the ``relaxedik``
        variant only the position limits, as the paper's formulation). ``T_world_ee``
        is accepted for the backends' common signature; the NLP computes its own
        kinematics."""
        robot = self.robot
        q1 = robot.get_q()
        if not self._history or not np.array_equal(self._history[-1], q1):
            self._history = [*self._history[-2:], q1]
        params, bounded = self._parameters(task_set, q1)
        lower, upper = robot.q_lower.copy(), robot.q_upper.copy()
        if bounded and step_lower is not None and step_upper is not None:
            lower, upper = q1 + step_lower, q1 + step_upper
        elif bounded:
            step = robot.v_max * self.dt
            lower = np.maximum(lower, q1 - step)
            upper = np.minimum(upper, q1 + step)
        if not bounded:
            lower, upper = np.minimum(lower, q1), np.maximum(upper, q1)
        # the feasible point closest to standing still (q1 itself unless a deceleration
        # is in progress): the reference of the objective test below
        q_still = np.minimum(np.maximum(q1, lower), upper)
        x0 = q_still if self._x_prev is None else np.minimum(np.maximum(self._x_prev, lower), upper)
        self.stats.solves += 1
        try:
            x, f, success = self._solve(x0, params, lower, upper)
        except Exception as exc:  # a solver crash must not stop the loop
            return self._hold(q1, f"{type(exc).__name__}: {exc}")
        if not (np.all(np.isfinite(x)) and math.isfinite(f)):
            return self._hold(q1, "solver returned non-finite values")
        x = np.minimum(np.maximum(x, lower), upper)  # bounds met to the solver's tolerance
        if f > float(self._objective(q_still, params)) + 1e-9 * max(1.0, abs(f)):
            return self._hold(q1, "solver ended above the objective of standing still")
        self.stats.capped += not success
        self._x_prev = x
        state = robot.wrapper.state.q
        state[robot.q_index] = x
        robot.wrapper.state.q = state
        return QPResult(x, "ok", "" if success else "iteration cap reached")

    def _hold(self, q1: np.ndarray, error: str) -> QPResult:
        self.stats.holds += 1
        self._x_prev = None
        return QPResult(q1.copy(), "hold", error)


class _CasadiNLP:
    """A CasADi nlpsol called through bound buffers (no per-call dict conversion): writes
    the warm start, parameters and bounds in place, reads x* and f(x*)."""

    def __init__(self, solver, n_x: int, n_p: int) -> None:
        self.solver = solver
        self._x0, self._p = np.zeros(n_x), np.zeros(n_p)
        self._lbx, self._ubx = np.zeros(n_x), np.zeros(n_x)
        self._x, self._f = np.zeros(n_x), np.zeros(1)
        self._buffer, self._evaluate = solver.buffer()
        for i, arr in enumerate((self._x0, self._p, self._lbx, self._ubx)):
            self._buffer.set_arg(i, memoryview(arr))
        self._buffer.set_res(0, memoryview(self._x))
        self._buffer.set_res(1, memoryview(self._f))

    def __call__(self, x0, params, lower, upper):
        self._x0[:], self._p[:], self._lbx[:], self._ubx[:] = x0, params, lower, upper
        self._evaluate()
        stats = self._buffer.stats()
        return self._x.copy(), float(self._f[0]), bool(stats["success"])


class _SLSQP:
    """SciPy SLSQP with a CasADi value-and-gradient function (RelaxedIK's original
    solver), capped at ``max_iterations``."""

    def __init__(self, value_grad, max_iterations: int) -> None:
        from scipy.optimize import minimize

        self._minimize, self._fg, self._max = minimize, value_grad, max_iterations

    def __call__(self, x0, params, lower, upper):
        fg = self._fg

        def fun(x):
            f, g = fg(x, params)
            return float(f), np.asarray(g, dtype=float).ravel()

        res = self._minimize(fun, x0, jac=True, method="SLSQP", bounds=list(zip(lower, upper)),
                             options={"maxiter": self._max, "ftol": 1e-10})  # fmt: skip
        x = np.asarray(res.x, dtype=float)
        return x, float(fg(x, params)[0]), bool(res.success)


__all__ = ["HESSIANS", "SOLVERS", "VARIANTS", "Groove", "GrooveBackend", "GrooveConfig",
           "GrooveShapes", "GrooveStats", "GrooveWeights"]  # fmt: skip
