"""Limits: constraints that hold in every assistance mode."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.jit import kernel
from qp_bimanual.tasks.base import Constraint


@dataclass(eq=False)
class JointPositionLimits(Constraint):
    """q_min ≤ q + Δq ≤ q_max for every controlled joint (limits from the robot)."""

    @staticmethod
    def violation(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
        """Per-joint amount [rad] by which ``q`` leaves its limits (0 inside)."""
        return np.maximum(q_min - q, 0.0) + np.maximum(q - q_max, 0.0)


@dataclass(eq=False)
class JointVelocityLimits(Constraint):
    """|Δq| ≤ v_max · dt per tick (v_max from the robot record, dt the tick [s])."""

    @staticmethod
    def violation(dq_step: np.ndarray, v_max: np.ndarray, dt: float) -> np.ndarray:
        """Per-joint amount [rad] by which a step exceeds v_max · dt (0 inside)."""
        return np.maximum(np.abs(dq_step) - v_max * dt, 0.0)


@dataclass(eq=False)
class JointAccelerationLimits(Constraint):
    """|Δq − Δq_prev| ≤ a_max · dt² per tick (a_max from the robot record), where Δq_prev
    is the previous tick's commanded step, plus the braking bound that keeps the joint
    position limits reachable at that deceleration.

    The admissible step of a tick is the box :class:`StepBounds` (position, velocity,
    acceleration and braking bounds together); backends enforce it as hard bounds and the
    controller's safety stage clamps to it.
    """

    @staticmethod
    def violation(
        dq_step: np.ndarray, dq_step_prev: np.ndarray, a_max: np.ndarray, dt: float
    ) -> np.ndarray:
        """Per-joint amount [rad] by which a step changes more than a_max · dt² (0 inside)."""
        return np.maximum(np.abs(dq_step - dq_step_prev) - a_max * dt * dt, 0.0)


def braking_step(distance: np.ndarray, a_step: np.ndarray) -> np.ndarray:
    """Largest step δ [rad] towards a limit ``distance`` d [rad] away from which the joint
    can still stop in time, decelerating by ``a_step`` = a_max·dt² [rad] per tick.

    Stepping δ, δ − a, δ − 2a, ... (down to 0) covers S = (m + 1)(δ − a m/2), m =
    ⌊δ/a⌋, and over real m that peaks at (δ + a/2)² / (2a). So S ≤ d whenever

        δ = max(0, √(2 a d) − a/2).

    The bound is recursively feasible: after a step s ≤ δ(d) the decelerated step s − a
    is within δ(d − s) and within d − s, so a run that keeps it never faces an empty box.
    """
    return np.maximum(np.sqrt(2.0 * a_step * np.maximum(distance, 0.0)) - 0.5 * a_step, 0.0)


def braking_target(
    T_world_ee: np.ndarray,
    T_world_goal: np.ndarray,
    T_world_goal_prev: np.ndarray | None,
    linear_step: float,
    angular_step: float,
) -> np.ndarray:
    """The pose target (4, 4) of one tick for an end effector at ``T_world_ee`` tracking
    ``T_world_goal`` (which was ``T_world_goal_prev`` a tick ago) when its joints are
    acceleration-limited.

    A deadbeat target (the goal itself: close the whole error this tick) makes an
    acceleration-limited arm overshoot and then chatter between its acceleration bounds.
    Instead the end effector follows the goal's own motion Δg and closes the rest r of
    the error no faster than it can still stop, along the :func:`braking_step` curve:

        p⁺ = p_ee + Δg_p + r_p · min(1, δ(|r_p|) / |r_p|),   r_p = p_goal − p_ee − Δg_p

    (δ(d) = √(2 a d) − a/2 as in :func:`braking_step`; r_p = p_goal,prev − p_ee), and
    likewise for the rotation: with ΔR_g = R_goal R_goal,prevᵀ and the rest R_r =
    R_goal (ΔR_g R_ee)ᵀ, R⁺ = exp(s log R_r) ΔR_g R_ee = R_goal exp(s log Y) R_prevᵀ R_ee,
    Y = R_eeᵀ R_goal,prev. ``linear_step`` = a·dt² [m] and
    ``angular_step`` = α·dt² [rad] the decelerations it assumes. Small errors (|r| ≤ a·dt²/2,
    where δ(|r|) = |r|) are closed at once, so a goal within reach is met exactly.
    """
    if T_world_goal_prev is None:
        T_world_goal_prev = T_world_goal  # no goal motion known: all of it is error
    return _braking_target(
        np.asarray(T_world_ee, dtype=float),
        np.asarray(T_world_goal, dtype=float),
        np.asarray(T_world_goal_prev, dtype=float),
        float(linear_step),
        float(angular_step),
    )


@kernel
def _braking_target(
    E: np.ndarray, G: np.ndarray, P: np.ndarray, linear_step: float, angular_step: float
) -> np.ndarray:
    """:func:`braking_target` (end effector E, goal G, previous goal P), compiled."""
    out = G.copy()
    # The rest of the error is the error to the previous goal: r_p = p_prev − p_ee, and
    # R_r = R_goal Y R_goalᵀ with Y = R_eeᵀ R_prev (same angle as Y).
    r0, r1, r2 = P[0, 3] - E[0, 3], P[1, 3] - E[1, 3], P[2, 3] - E[2, 3]
    distance = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    trace = 0.0
    for i in range(3):
        for j in range(3):
            trace += E[i, j] * P[i, j]
    cos_angle = max(-1.0, min(1.0, 0.5 * (trace - 1.0)))
    angle = math.acos(cos_angle)
    # δ(d) = d at d = a/2: below it the curve joins the deadbeat step (the goal itself)
    if distance > 0.5 * linear_step:
        share = (math.sqrt(2.0 * linear_step * distance) - 0.5 * linear_step) / distance
        out[0, 3] = E[0, 3] + (G[0, 3] - P[0, 3]) + share * r0
        out[1, 3] = E[1, 3] + (G[1, 3] - P[1, 3]) + share * r1
        out[2, 3] = E[2, 3] + (G[2, 3] - P[2, 3]) + share * r2
    if angle > 0.5 * angular_step:
        share = (math.sqrt(2.0 * angular_step * angle) - 0.5 * angular_step) / angle
        Y = np.zeros((3, 3))  # R_eeᵀ R_prev (loops: numba's @ wants contiguous blocks)
        for i in range(3):
            for j in range(3):
                for m in range(3):
                    Y[i, j] += E[m, i] * P[m, j]
        # unit axis u of Y (from its antisymmetric part; near π from its symmetric part)
        if angle < math.pi - 1e-6:
            s = 2.0 * math.sin(angle)
            ux, uy, uz = (Y[2, 1] - Y[1, 2]) / s, (Y[0, 2] - Y[2, 0]) / s, (Y[1, 0] - Y[0, 1]) / s
        else:
            i = 0
            if Y[1, 1] > Y[i, i]:
                i = 1
            if Y[2, 2] > Y[i, i]:
                i = 2
            u = np.zeros(3)
            u[i] = math.sqrt(max((Y[i, i] - cos_angle) / (1.0 - cos_angle), 0.0))
            for j in range(3):
                if j != i:
                    u[j] = (Y[i, j] + Y[j, i]) / (2.0 * u[i] * (1.0 - cos_angle))
            ux, uy, uz = u[0], u[1], u[2]
        # Rodrigues: the partial rotation exp(s log Y) = rotation of s·angle about u
        c, sn = math.cos(share * angle), math.sin(share * angle)
        t = 1.0 - c
        partial = np.array(
            [
                [c + ux * ux * t, ux * uy * t - uz * sn, ux * uz * t + uy * sn],
                [uy * ux * t + uz * sn, c + uy * uy * t, uy * uz * t - ux * sn],
                [uz * ux * t - uy * sn, uz * uy * t + ux * sn, c + uz * uz * t],
            ]
        )
        # R⁺ = R_goal · partial · R_prevᵀ · R_ee = R_goal · partial · Yᵀ
        M = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                for m in range(3):
                    M[i, j] += partial[i, m] * Y[j, m]
        for i in range(3):
            for j in range(3):
                out[i, j] = G[i, 0] * M[0, j] + G[i, 1] * M[1, j] + G[i, 2] * M[2, j]
    return out


# Slack [rad] below which lo > hi is rounding of a box collapsed to a point, not empty.
EMPTY_BOX_TOLERANCE = 1e-12


class StepBounds:
    """The admissible step box lo ≤ Δq ≤ hi [rad] of one tick from ``q``:

        lo = max(q_min − q, −v_max·dt, Δq_prev − a_max·dt², −δ(q − q_min))
        hi = min(q_max − q, +v_max·dt, Δq_prev + a_max·dt², +δ(q_max − q))

    with δ the :func:`braking_step`. Where a joint's box is empty (only after an outside
    change of limits or state, never in a run that stayed inside its bounds) position,
    velocity and braking win: that joint drops its acceleration bound.

    Built once per robot and tick; a call costs a dozen vector operations (the braking
    square root only when a joint is within its stopping distance of a limit).
    """

    def __init__(
        self,
        q_min: np.ndarray,
        q_max: np.ndarray,
        v_max: np.ndarray,
        a_max: np.ndarray,
        dt: float,
    ) -> None:
        self.q_min, self.q_max = np.asarray(q_min, float), np.asarray(q_max, float)
        self.v_step = np.asarray(v_max, float) * dt  # [rad] per tick
        self.a_step = np.asarray(a_max, float) * (dt * dt)  # [rad] per tick, per tick

    def stopping_distance(self, step: np.ndarray) -> np.ndarray:
        """Distance [rad] covered while braking from ``step`` [rad/tick] (inverse of δ)."""
        return (step + 0.5 * self.a_step) ** 2 / (2.0 * self.a_step)

    def __call__(self, q: np.ndarray, dq_step_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) for the step from ``q`` after the step ``dq_step_prev``."""
        return _step_box(q, dq_step_prev, self.q_min, self.q_max, self.v_step, self.a_step)


@kernel
def _step_box(
    q: np.ndarray,
    dq_step_prev: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    v_step: np.ndarray,
    a_step: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`StepBounds.__call__`, compiled (see :mod:`qp_bimanual.jit`)."""
    n = len(q)
    lo, hi = np.empty(n), np.empty(n)
    for j in range(n):
        a, v = a_step[j], v_step[j]
        room_down, room_up = q[j] - q_min[j], q_max[j] - q[j]
        brake_down = max(math.sqrt(2.0 * a * max(room_down, 0.0)) - 0.5 * a, 0.0)
        brake_up = max(math.sqrt(2.0 * a * max(room_up, 0.0)) - 0.5 * a, 0.0)
        # the largest step allowed towards each limit
        safe_down = min(room_down, v, brake_down)
        safe_up = min(room_up, v, brake_up)
        down = min(safe_down, a - dq_step_prev[j])
        up = min(safe_up, a + dq_step_prev[j])
        # The braking bound is tight by design (δ(d − δ(d)) = δ(d) − a·dt²), so a box can
        # collapse to a point; rounding must not read that as empty. Where it is empty,
        # position, velocity and braking stay and the acceleration bound yields.
        if -down > up + EMPTY_BOX_TOLERANCE:
            down, up = safe_down, safe_up
        lo[j] = -down
        hi[j] = max(up, -down)
    return lo, hi


@dataclass(eq=False)
class SelfCollisionAvoidance(Constraint):
    """Keep every checked pair of bodies at least ``margin`` apart, approaching no faster
    than the pair can still stop at ``margin`` (a braking curve, so that the constraint
    stays feasible under joint acceleration limits).

    For each pair that could need braking this tick (:meth:`may_bind`: closer than the
    margin plus its worst-case approach and stopping distance, which at speed reaches
    beyond ``trigger``), with distance d, x = d − margin − b (b a buffer for the
    linearisation error, see :data:`LINEARISATION_BUFFER`) and
    ∂d/∂q = J_d, the step must satisfy

        −J_d Δq ≤ max(δ(x), m)   (x ≥ 0),     −J_d Δq ≤ max(κ x, m)   (x < 0),

    δ the :func:`braking_step` at the pair's deceleration a_d = ``braking_share`` ·
    Σ_j |J_d,j| a_max,j (what the joints can do along the pair's normal, of which the
    curve claims a share and leaves the rest to the tasks), κ =
    :data:`PENETRATION_RECOVERY` (inside the margin the pair must separate by that
    fraction per tick), and m the least approach the tick's joint box allows (so a row
    is never infeasible on its own: when the pair arrives too fast it brakes as hard as
    the joints can).

    Attributes:
        margin: minimum distance kept [m].
        trigger: the groove backend's penalty starts below this distance [m] (> margin;
            the QP's rows are chosen by :meth:`may_bind`, which at speed reaches beyond
            it).
        braking_share: the share of the joints' deceleration along a pair's normal
            that its braking curve assumes [-], in (0, 1].
    """

    margin: float = 0.01
    trigger: float = 0.05
    braking_share: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.margin < self.trigger:
            raise ConfigError(
                f"{self.name}: need 0 <= margin < trigger, got {self.margin} m, {self.trigger} m"
            )
        if not (math.isfinite(self.braking_share) and 0.0 < self.braking_share <= 1.0):
            raise ConfigError(
                f"{self.name}: braking_share must be in (0, 1], got {self.braking_share!r}"
            )

    def may_bind(
        self,
        distance: np.ndarray,
        lipschitz: np.ndarray,
        step_lower: np.ndarray,
        step_upper: np.ndarray,
        a_max: np.ndarray,
        dt: float,
        among: np.ndarray | None = None,
    ) -> np.ndarray:
        """Indices of the pairs (of all P, or of those listed in ``among``) that need a
        row this tick: those that could come within their braking distance of the
        buffered margin. ``distance`` (P,) [m] are the pairs' distances (or lower bounds
        on them), ``lipschitz`` (P, n) [m/rad] per-joint bounds |∂d/∂q_j| ≤ L_j.

        With steps |Δq_j| ≤ r_j = max(|lo_j|, |hi_j|) [rad] (the tick's box), a pair
        approaches by at most m = Σ L_j r_j this tick, and (weighted Cauchy–Schwarz) its
        stopping distance at the curve's deceleration is at most
        S = Σ_j L_j r_j² / (2 ``braking_share`` a_max,j dt²). A pair farther than
        margin + buffer(m) + m + S cannot make its row bind before the next tick looks
        again.
        """
        candidates = np.arange(len(distance)) if among is None else among
        return _may_bind(
            distance,
            lipschitz,
            step_lower,
            step_upper,
            a_max,
            dt,
            self.margin,
            self.braking_share,
            np.asarray(candidates, dtype=np.int64),
        )

    def approach_bounds(
        self,
        distance: np.ndarray,
        J_distance: np.ndarray,
        a_max: np.ndarray,
        step_lower: np.ndarray,
        step_upper: np.ndarray,
        dt: float,
        sliding: np.ndarray,
        lipschitz: np.ndarray,
    ) -> np.ndarray:
        """The right-hand sides [m] of the rows of pairs at ``distance`` (k,) with
        distance Jacobians ``J_distance`` (k, n), joint accelerations ``a_max`` (n,)
        [rad/s²] and the tick's step box. The buffer's motion m bounds how far each
        pair's bodies move relative to each other this tick: the witness points'
        ``sliding`` (k,) [m] at the box's centre plus what the box lets the joints change
        it, Σ_j L_j (hi_j − lo_j)/2 (``lipschitz`` (k, n) [m/rad])."""
        return braking_row_bounds(
            distance,
            J_distance,
            a_max,
            step_lower,
            step_upper,
            dt,
            sliding,
            lipschitz,
            self.margin,
            self.braking_share,
        )


@kernel
def _may_bind(
    d: np.ndarray,
    L: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    a_max: np.ndarray,
    dt: float,
    margin: float,
    share: float,
    candidates: np.ndarray,
) -> np.ndarray:
    """:meth:`SelfCollisionAvoidance.may_bind`, compiled (see :mod:`qp_bimanual.jit`)."""
    out = np.empty(len(candidates), dtype=np.int64)
    count = 0
    for k in candidates:
        motion = 0.0  # m = Σ L_j r_j
        stopping = 0.0  # S dt² = Σ L_j r_j² / (2 share a_max,j)
        for j in range(len(lo)):
            r = max(abs(lo[j]), abs(hi[j]))
            motion += L[k, j] * r
            stopping += L[k, j] * r * r / (2.0 * share * a_max[j])
        buffer = LINEARISATION_BUFFER + LINEARISATION_SHARE * motion
        if d[k] < margin + buffer + motion + stopping / (dt * dt):
            out[count] = k
            count += 1
    return out[:count]


@kernel
def braking_row_bounds(
    d: np.ndarray,
    J: np.ndarray,
    a_max: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    dt: float,
    sliding: np.ndarray,
    L: np.ndarray,
    margin: float,
    share: float,
) -> np.ndarray:
    """:meth:`SelfCollisionAvoidance.approach_bounds`, compiled (a kernel: a backend's
    own compiled row builder may call it)."""
    out = np.empty(len(d))
    for i in range(len(d)):
        deceleration = 0.0  # Σ_j |J_d,j| a_max,j [m/s²]
        least = 0.0  # −max J_d Δq over the box: per joint, the better end of it
        motion = sliding[i]  # + Σ_j L_j (hi_j − lo_j)/2
        for j in range(len(lo)):
            deceleration += abs(J[i, j]) * a_max[j]
            least -= max(J[i, j] * lo[j], J[i, j] * hi[j])
            motion += L[i, j] * 0.5 * (hi[j] - lo[j])
        a_step = share * deceleration * dt * dt
        x = d[i] - margin - (LINEARISATION_BUFFER + LINEARISATION_SHARE * motion)
        if x >= 0.0:
            allowed = max(math.sqrt(2.0 * a_step * x) - 0.5 * a_step, 0.0)
        else:
            allowed = PENETRATION_RECOVERY * x
        out[i] = max(allowed, least + 1e-9)
    return out


# Inside the margin a pair must separate by this fraction of its penetration per tick.
PENETRATION_RECOVERY = 0.2  # [-]
# The rows aim outside the margin by b = LINEARISATION_BUFFER + LINEARISATION_SHARE · m,
# m how far the pair's witness points can move relative to each other this tick (their
# sliding at the box's centre step plus Σ_j L_j (hi_j − lo_j)/2): the rows are linear in
# Δq, the distance is not, least of all where a witness point slides over a box edge.
# The share was 0.5 while the rows alone kept the clearance (benchmarks/fuzz_ticks.py,
# 400,000 ticks: without the m term 18 of the first 200,000 came below margin − 1 mm;
# with it 26 of 400,000). Since the safety stage checks every command's braking path
# exactly, the buffer only keeps that check's fallbacks rare, and it costs stand-off:
# at rest (m = Σ_j L_j a_max,j dt², 2.4–16 mm by pair) each pair is held b beyond the
# margin, which kept goals there out of reach. At 0.25, on 10⁶ fuzz ticks: braking
# fallbacks 370 → 724, QP soft fallbacks 605 → 143, late recoveries 1 → 0, closest
# 11.4 → 10.2 mm (docs/performance).
LINEARISATION_BUFFER = 0.0015  # [m]
LINEARISATION_SHARE = 0.25  # [-]
