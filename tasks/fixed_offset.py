"""Fixed offset (SPEC 6.1): both end effectors hold one rigid object.

The object is represented by a proxy frame F_t built each tick from the two goal
positions (right ``r``, left ``l``):

    c_t = ½ (p[G_r] + p[G_l]),   ŷ = n(p[G_l] − p[G_r]),   x̂ = n(ŷ × [0, 0, 1]ᵀ),   ẑ = x̂ × ŷ

At activation time f the task latches, from the *current end-effector poses* EE_f,

    T_F_ee = F_f⁻¹ · EE_f  (per side)     and     T_r_l = EE_f,r⁻¹ · EE_f,l,

so that it starts with zero error. Then every tick it asks for

* the relative pose EE_r⁻¹ EE_l = T_r_l (SPEC χf2 and the relative part of χf3; the
  ``priority`` of this part is ``hard`` or ``soft``), and
* each end effector at F_t · T_F_ee (tracking of the proxy frame: χf1 and χf3).

When the end effectors sit on their goals at activation (the mimicry default tracks
them to ~0.01 mm), F_f⁻¹ EE_f places them at (0, ∓½ d_f, 0) in F, which is SPEC χf1
exactly; latching the actual poses keeps the zero-error start when they do not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qp_bimanual.geometry import cross3, pose_inverse, rotation_log
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.tasks.base import Task, check_weight

# ŷ closer than this to ±z (|ŷ × z| below sin 0.57°) is degenerate: keep the previous x̂.
DEGENERATE_SIN = 1e-2
# Goals closer than this have no direction at all: keep the previous frame.
MIN_GOAL_DISTANCE = 1e-6  # [m]


def proxy_frame(
    p_right: np.ndarray, p_left: np.ndarray, R_prev: np.ndarray | None = None
) -> np.ndarray:
    """T_world_F (4x4) of the object proxy from the two goal positions [m].

    Degenerate cases: if ŷ is (nearly) parallel to z, x̂ is the previous frame's x̂
    made orthogonal to ŷ (world x if there is no previous frame); if the goals coincide,
    the previous rotation is kept (identity if none). Plain floats: this runs every tick.
    """
    r, left = p_right.tolist(), p_left.tolist()
    c = [0.5 * (r[i] + left[i]) for i in range(3)]
    d = [left[i] - r[i] for i in range(3)]
    norm = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if norm < MIN_GOAL_DISTANCE:
        T = np.eye(4)
        T[:3, 3] = c
        if R_prev is not None:
            T[:3, :3] = R_prev
        return T
    y = [v / norm for v in d]
    x = [y[1], -y[0], 0.0]  # ŷ × [0, 0, 1]
    x_norm = math.hypot(x[0], x[1])
    if x_norm < DEGENERATE_SIN:
        x_ref = [1.0, 0.0, 0.0] if R_prev is None else R_prev[:, 0].tolist()
        dot = x_ref[0] * y[0] + x_ref[1] * y[1] + x_ref[2] * y[2]
        x = [x_ref[i] - dot * y[i] for i in range(3)]
        x_norm = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        if x_norm < DEGENERATE_SIN:  # the previous x̂ lies along ŷ too: any normal will do
            x = cross3(y, [0.0, 1.0, 0.0] if abs(y[1]) < 0.9 else [0.0, 0.0, 1.0])
            x_norm = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    x = [v / x_norm for v in x]
    z = cross3(x, y)
    return np.array(
        [
            [x[0], y[0], z[0], c[0]],
            [x[1], y[1], z[1], c[1]],
            [x[2], y[2], z[2], c[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def relative_pose_error(
    T_world_a: np.ndarray, T_world_b: np.ndarray, T_a_b: np.ndarray
) -> np.ndarray:
    """Error (6,) of the relative pose of b w.r.t. a against ``T_a_b``, in world axes:

        e_p = p_b − p_a − R_a t_ab          [m]
        e_o = log(R_b (R_a R_ab)ᵀ)           [rad]

    Zero iff T_world_a⁻¹ T_world_b = T_a_b.
    """
    R_a = T_world_a[:3, :3]
    e_p = T_world_b[:3, 3] - T_world_a[:3, 3] - R_a @ T_a_b[:3, 3]
    e_o = rotation_log(T_world_b[:3, :3] @ (R_a @ T_a_b[:3, :3]).T)
    return np.concatenate([e_p, e_o])


@dataclass(eq=False)
class FixedOffset(Task):
    """Keep the end effectors' relative pose fixed while they follow the object proxy.

    ``priority`` applies to the relative-pose part (``hard``: an equality of the QP;
    ``soft``/``scaled``: weighted with ``relative_*_weight``). The proxy tracking is
    always soft.

    Attributes:
        relative_position_weight: [cost] / [m]² (soft/scaled only; SPEC χf2: 1000)
        relative_orientation_weight: [cost] / [rad]² (soft/scaled only)
        proxy_position_weight: [cost] / [m]², per end effector
        proxy_orientation_weight: [cost] / [rad]², per end effector
        blend: switching blend α ∈ [0, 1]: the proxy weights are scaled by α, the
            relative weights follow :func:`~qp_bimanual.tasks.base.blend_weight`; a
            hard relative part is enforced at α = 1 while engaged and is soft while
            ramping (an equality cannot fade).
        releasing: True while the mode is being switched off.
    Latched state (set by :meth:`latch`): ``T_right_left``, ``T_proxy_ee`` (2, 4, 4),
    ``distance`` d_f [m]; per tick (set by :meth:`track`): ``T_world_proxy``.
    """

    priority: str = "soft"
    relative_position_weight: float = 1000.0
    relative_orientation_weight: float = 1000.0
    proxy_position_weight: float = 1.0
    proxy_orientation_weight: float = 1.0
    blend: float = 1.0
    releasing: bool = False
    T_right_left: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_proxy_ee: np.ndarray = field(default_factory=lambda: np.tile(np.eye(4), (2, 1, 1)))
    T_world_proxy: np.ndarray = field(default_factory=lambda: np.eye(4))
    distance: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in (
            "relative_position_weight",
            "relative_orientation_weight",
            "proxy_position_weight",
            "proxy_orientation_weight",
            "blend",
        ):
            check_weight(getattr(self, name), name, self.name)

    def latch(self, T_world_goal: np.ndarray, T_world_ee: np.ndarray) -> None:
        """Capture F_f (from the goals) and the end effectors' offsets (activation)."""
        self.T_world_proxy = proxy_frame(
            T_world_goal[Side.RIGHT, :3, 3], T_world_goal[Side.LEFT, :3, 3]
        )
        T_proxy_world = pose_inverse(self.T_world_proxy)
        self.T_proxy_ee = np.stack([T_proxy_world @ T_world_ee[side] for side in SIDES])
        self.T_right_left = pose_inverse(T_world_ee[Side.RIGHT]) @ T_world_ee[Side.LEFT]
        self.distance = float(np.linalg.norm(self.T_right_left[:3, 3]))

    def track(self, T_world_goal: np.ndarray) -> None:
        """Update F_t from this tick's goals (degenerate ŷ ∥ z keeps the previous x̂)."""
        self.T_world_proxy = proxy_frame(
            T_world_goal[Side.RIGHT, :3, 3],
            T_world_goal[Side.LEFT, :3, 3],
            self.T_world_proxy[:3, :3],
        )

    def targets(self) -> np.ndarray:
        """(2, 4, 4) end-effector targets F_t · T_F_ee, row ``Side``."""
        return self.T_world_proxy @ self.T_proxy_ee

    def relative_error(self, T_world_ee: np.ndarray) -> np.ndarray:
        """(6,) error of EE_r⁻¹ EE_l against the latched T_r_l (see
        :func:`relative_pose_error`)."""
        return relative_pose_error(T_world_ee[Side.RIGHT], T_world_ee[Side.LEFT], self.T_right_left)
