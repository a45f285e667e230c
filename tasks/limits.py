"""Limits: constraints that hold in every assistance mode."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import axis_angle_to_matrix, rotation_log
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
    # The rest of the error is the error to the previous goal: r_p = p_prev − p_ee and
    # R_r = R_goal Y R_goalᵀ with Y = R_eeᵀ R_prev (same angle as Y). Plain floats: this
    # runs for every pose task every tick, and NumPy on 3-vectors costs µs per call.
    E, P = T_world_ee.tolist(), T_world_goal_prev.tolist()
    r = [P[0][3] - E[0][3], P[1][3] - E[1][3], P[2][3] - E[2][3]]
    distance = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    trace = sum(E[i][j] * P[i][j] for i in range(3) for j in range(3))
    angle = math.acos(max(-1.0, min(1.0, 0.5 * (trace - 1.0))))
    # δ(d) = d at d = a/2: below it the curve joins the deadbeat step (the goal itself)
    if distance <= 0.5 * linear_step and angle <= 0.5 * angular_step:
        return T_world_goal
    out = np.array(T_world_goal, dtype=float)
    if distance > 0.5 * linear_step:
        share = (math.sqrt(2.0 * linear_step * distance) - 0.5 * linear_step) / distance
        for i in range(3):
            out[i, 3] = E[i][3] + (out[i, 3] - P[i][3]) + share * r[i]
    if angle > 0.5 * angular_step:
        share = (math.sqrt(2.0 * angular_step * angle) - 0.5 * angular_step) / angle
        R_ee, R_prev = T_world_ee[:3, :3], T_world_goal_prev[:3, :3]
        partial = axis_angle_to_matrix(rotation_log(R_ee.T @ R_prev) / angle, share * angle)
        out[:3, :3] = T_world_goal[:3, :3] @ partial @ R_prev.T @ R_ee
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
        # Rows [towards q_min; towards q_max] so that both sides take one vector op each.
        self._sign = np.array([[1.0], [-1.0]])
        self._limits = np.stack([-self.q_min, self.q_max])
        self._a = np.stack([self.a_step, self.a_step])
        self._v = np.stack([self.v_step, self.v_step])
        # Beyond this distance from a limit the braking bound is looser than v_max·dt.
        self._braking_free = np.stack([self.stopping_distance(self.v_step)] * 2)

    def stopping_distance(self, step: np.ndarray) -> np.ndarray:
        """Distance [rad] covered while braking from ``step`` [rad/tick] (inverse of δ)."""
        return (step + 0.5 * self.a_step) ** 2 / (2.0 * self.a_step)

    def __call__(self, q: np.ndarray, dq_step_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) for the step from ``q`` after the step ``dq_step_prev``."""
        room = self._limits + self._sign * q  # [q − q_min; q_max − q]
        # the largest step allowed towards each limit (negated for the lower side)
        reach = np.minimum(room, self._v)
        reach = np.minimum(reach, self._a - self._sign * dq_step_prev)
        if (room < self._braking_free).any():
            reach = np.minimum(reach, braking_step(room, self._a))
        lo, hi = -reach[0], reach[1]
        # The braking bound is tight by design (δ(d − δ(d)) = δ(d) − a·dt²), so a box can
        # collapse to a point; rounding must not read that as empty.
        empty = lo > hi + EMPTY_BOX_TOLERANCE
        if empty.any():
            # position, velocity and braking stay; the acceleration bound yields
            safe = np.minimum(np.minimum(room, self._v), braking_step(room, self._a))
            lo = np.where(empty, -safe[0], lo)
            hi = np.where(empty, safe[1], hi)
        hi = np.maximum(hi, lo)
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
        trigger: pairs closer than this are measured exactly every tick [m] (> margin;
            the clearance check is exact below it).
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
        reach: np.ndarray,
        a_max: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Which pairs (k,) at ``distance`` [m] need a row this tick: those that could
        come within their braking distance of the buffered margin.

        With per-joint bounds |∂d/∂q_j| ≤ L_j (``lipschitz`` (k, n) [m/rad]) and steps
        |Δq_j| ≤ ``reach`` (n,) [rad], a pair approaches by at most m = Σ L_j reach_j this
        tick, and (weighted Cauchy–Schwarz) its stopping distance at the curve's
        deceleration is at most S = Σ_j L_j reach_j² / (2 ``braking_share`` a_max,j dt²).
        A pair farther than margin + buffer(m) + m + S cannot make its row bind before
        the next tick looks again.
        """
        motion = lipschitz @ reach
        stopping = lipschitz @ (reach * reach / (2.0 * self.braking_share * a_max * dt * dt))
        buffer = LINEARISATION_BUFFER + LINEARISATION_SHARE * motion
        return distance < self.margin + buffer + motion + stopping

    def approach_bounds(
        self,
        distance: np.ndarray,
        J_distance: np.ndarray,
        a_max: np.ndarray,
        step_lower: np.ndarray,
        step_upper: np.ndarray,
        dt: float,
        motion: np.ndarray | None = None,
    ) -> np.ndarray:
        """The right-hand sides [m] of the rows of pairs at ``distance`` (k,) with
        distance Jacobians ``J_distance`` (k, n), joint accelerations ``a_max`` (n,)
        [rad/s²], the tick's step box, and ``motion`` (k,) [m] a bound on how far the
        pair's bodies can move relative to each other this tick (see the class)."""
        a_step = self.braking_share * (np.abs(J_distance) @ a_max) * (dt * dt)
        buffer = LINEARISATION_BUFFER
        if motion is not None:
            buffer = buffer + LINEARISATION_SHARE * motion
        x = distance - self.margin - buffer
        allowed = np.where(x >= 0.0, braking_step(x, a_step), PENETRATION_RECOVERY * x)
        # least approach −max J Δq over the box: per joint, the better end of it
        least = -np.maximum(J_distance * step_lower, J_distance * step_upper).sum(axis=1)
        return np.maximum(allowed, least + 1e-9)


# Inside the margin a pair must separate by this fraction of its penetration per tick.
PENETRATION_RECOVERY = 0.2  # [-]
# The rows aim outside the margin by b = LINEARISATION_BUFFER + LINEARISATION_SHARE · m,
# m how far the pair's witness points can move relative to each other this tick: where
# a witness point slides over a box edge the distance departs from its linearisation
# d + J_d Δq to first order in the sliding motion (up to 4 mm in one tick at 3 rad/s on
# the default robot's torso box, found by benchmarks/fuzz_ticks.py).
LINEARISATION_BUFFER = 0.0015  # [m]
LINEARISATION_SHARE = 0.5  # [-]
