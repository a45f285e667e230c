"""Exact self-collision clearance at a handful of distance queries per tick: the safety
stage's check of every emitted command, and the distances, witness points and distance
Jacobians of the QP's braking-curve collision rows (``backends/qp.py``).

The QP keeps the checked pairs apart only to first order (its rows are linear in Δq),
and its soft fallback and the hard fixed-offset projection may not keep them at all, so
the controller checks the configuration it is about to emit. Computing all pair
distances costs ~1.4–2.8 µs a pair (27 pairs on the default robot), so the check has a
certified broad phase:

    d_ab(q + Δq) ≥ d_ab(q) − Σ_j c_ab,j |Δq_j|

where j runs over the joints that move one body of the pair and not the other (joints
upstream of both move the pair rigidly), and c_ab,j bounds the distance from joint j's
axis to any point of the moved body: the summed lengths of the joint placements from j
down to the body's joint, plus the body geometry's bounding radius around that joint.
A pair's lower bound is carried from tick to tick; only pairs whose bound drops below
``exact_below`` (the self-collision trigger) are measured exactly (pinocchio / coal),
which resets their bound. The reported clearance is therefore exact whenever it is below
``exact_below``, and a certified lower bound otherwise.
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.deps import require
from qp_bimanual.robot.loader import LoadedRobot

# The QP meets its linearised rows with a buffer for the linearisation error; below
# margin − tolerance a command is a clearance violation and the controller falls back.
CLEARANCE_TOLERANCE = 1e-3  # [m]


class ClearanceMonitor:
    """Exact minimum distance of the robot's checked self-collision pairs.

    Args:
        robot: the loaded robot (its placo model and collision model with the record's
            pairs installed).
        exact_below: pairs whose certified lower bound falls below this distance [m]
            are measured exactly.
    """

    def __init__(self, robot: LoadedRobot, exact_below: float) -> None:
        self.pin = pin = require("pinocchio", "the self-collision clearance check")
        self.robot = robot
        self.exact_below = float(exact_below)
        model = robot.wrapper.model
        self._model = model
        self._collision = collision = robot.wrapper.collision_model
        self._data = pin.Data(model)
        self._geometry_data = pin.GeometryData(collision)
        self._pairs = [(p.first, p.second) for p in collision.collisionPairs]
        geometries = collision.geometryObjects
        self._pair_joints = [
            (int(geometries[a].parentJoint), int(geometries[b].parentJoint)) for a, b in self._pairs
        ]
        self._v_cols, self._q_cols = robot.v_cols, robot.q_cols
        # the floating base stays where the loader put it (placo masks it)
        self._q_full_template = np.array(robot.wrapper.state.q, dtype=float)
        self.coefficients = self._lipschitz(robot)  # (P, n) [m/rad]
        self.lower_bound = np.full(len(self._pairs), -math.inf)  # [m] unknown at start
        self.exact_queries = 0
        self._q_full = self._q_full_template.copy()
        self.reset()

    @property
    def n_pairs(self) -> int:
        return len(self._pairs)

    def _lipschitz(self, robot: LoadedRobot) -> np.ndarray:
        """c_ab,j [m/rad] (or [m/m] for a prismatic joint) per pair and controlled joint."""
        model, geometries = self._model, self._collision.geometryObjects
        column = {int(model.getJointId(name)): i for i, name in enumerate(robot.joint_names)}

        def chain(joint: int) -> list[int]:
            """Joint ids from ``joint`` up to the root, ``joint`` first."""
            out = []
            while joint > 0:
                out.append(joint)
                joint = int(model.parents[joint])
            return out

        def radii(geometry_index: int) -> dict[int, float]:
            """Joint id → bound on the distance from that joint's axis to the body."""
            obj = geometries[geometry_index]
            shape = obj.geometry
            shape.computeLocalAABB()
            centre = obj.placement.act(np.asarray(shape.aabb_center, dtype=float))
            reach = float(np.linalg.norm(centre)) + float(shape.aabb_radius)
            out: dict[int, float] = {}
            joint = int(obj.parentJoint)
            for j in chain(joint):
                prismatic = "JointModelP" in model.joints[j].shortname()
                out[j] = 1.0 if prismatic else reach
                reach += float(np.linalg.norm(model.jointPlacements[j].translation))
            return out

        C = np.zeros((len(self._pairs), robot.n_joints))
        for k, (a, b) in enumerate(self._pairs):
            ra, rb = radii(a), radii(b)
            for moved, fixed in ((ra, rb), (rb, ra)):
                for j, r in moved.items():
                    if j not in fixed and j in column:
                        C[k, column[j]] = r
        return C

    def reset(self) -> None:
        """Forget every bound (the next update measures all pairs)."""
        self.lower_bound[:] = -math.inf
        self._q: np.ndarray | None = None
        self._q_key = b""
        self._exact = np.zeros(len(self._pairs), dtype=bool)  # bound exact at self._q
        self._witness: dict[int, object] = {}  # pair → its last coal DistanceResult
        self._jacobians_at: np.ndarray | None = None
        self._fk_key = b""  # the q the monitor's kinematics data is at

    def _kinematics_at(self, q: np.ndarray) -> None:
        """Forward kinematics and geometry placements of the monitor's own data at ``q``
        (skipped when they are there already)."""
        key = q.tobytes()
        if key == self._fk_key:
            return
        pin = self.pin
        q_full = self._q_full_template.copy()
        q_full[self._q_cols] = q
        pin.forwardKinematics(self._model, self._data, q_full)
        pin.updateGeometryPlacements(self._model, self._data, self._collision, self._geometry_data)
        self._q_full, self._fk_key = q_full, key
        self._jacobians_at = None

    def _measure(self, q: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        """Exact distances [m] of ``pairs`` (indices) at controlled joints ``q``; keeps
        each pair's witness points and normal for :meth:`distance_jacobians`."""
        pin = self.pin
        self.exact_queries += len(pairs)
        self._kinematics_at(q)
        out = np.empty(len(pairs))
        compute, collision, data = pin.computeDistance, self._collision, self._geometry_data
        for i, k in enumerate(pairs.tolist()):
            result = compute(collision, data, k)
            out[i] = result.min_distance
            self._witness[k] = result  # witness points read only if a row needs them
        return out

    def update(self, q: np.ndarray) -> float:
        """Move the bounds to ``q`` (from the configuration of the last update, over the
        step between them) and return the minimum clearance [m] at ``q``: exact when below
        ``exact_below``, a certified lower bound otherwise (``inf`` with no pairs). Calling
        it again at the same ``q`` costs nothing."""
        if not self._pairs:
            return math.inf
        bound = self.lower_bound
        key = q.tobytes()  # the same q again (backend after controller): ~0.3 µs to tell
        if self._q is None:
            bound[:] = self._measure(q, np.arange(len(self._pairs)))
            self._exact[:] = True
        elif key != self._q_key:
            bound -= self.coefficients @ np.abs(q - self._q)
            stale = np.flatnonzero(bound < self.exact_below)
            self._exact[:] = False
            if len(stale):
                bound[stale] = self._measure(q, stale)
                self._exact[stale] = True
        self._q, self._q_key = q.copy(), key
        return float(bound.min())

    def clearance_at(self, q: np.ndarray) -> float:
        """Exact minimum clearance [m] over all pairs at ``q`` (bounds untouched)."""
        if not self._pairs:
            return math.inf
        saved = dict(self._witness)
        out = float(self._measure(q, np.arange(len(self._pairs))).min())
        self._witness = saved  # the witnesses stay those of the last update's q
        return out

    def adopt(self, q: np.ndarray) -> float:
        """Measure every pair at ``q`` and make those the bounds (after a fallback
        replaced the checked command); returns the minimum clearance [m]."""
        self._q = None
        return self.update(q)

    def make_exact(self, pairs: np.ndarray) -> np.ndarray:
        """Measure those of ``pairs`` whose bound at the last update's configuration is
        not exact yet; returns their exact distances [m]."""
        stale = pairs[~self._exact[pairs]]
        if len(stale):
            self.lower_bound[stale] = self._measure(self._q, stale)
            self._exact[stale] = True
        return self.lower_bound[pairs]

    def distance_jacobians(
        self, pairs: np.ndarray, step: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """∂d/∂q (len(pairs), n) over the controlled joints at the last update's
        configuration, for pairs measured there, and (with a joint ``step`` [rad]) how
        far each pair's witness points move relative to each other over that step [m],
        to first order.

        With witness points p₁, p₂ and unit normal n from p₁ to p₂, ḋ = nᵀ(J_p₂ − J_p₁) q̇,
        where a point p of the body of joint i moves with J_p = J_v,i − [p − o_i]× J_ω,i
        (world-aligned): each pair's row is Σ_sides ±[n; (p − o) × n]ᵀ J_i. Built on
        plain floats and one matrix product: NumPy costs a µs or more per call on
        3-vectors, and this runs every tick a pair is near.
        """
        pin = self.pin
        self._kinematics_at(self._q)
        if self._jacobians_at is None:
            pin.computeJointJacobians(self._model, self._data, self._q_full)
            self._jacobians_at = self._q_full
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        model, data, cols = self._model, self._data, self._v_cols
        pair_list = pairs.tolist()
        joints = sorted({j for p in pair_list for j in self._pair_joints[p]})
        column = {joint: 6 * i for i, joint in enumerate(joints)}
        blocks, origins, twists = [], {}, {}
        for joint in joints:
            J = pin.getJointJacobian(model, data, joint, frame)[:, cols]
            blocks.append(J)
            origins[joint] = data.oMi[joint].translation.tolist()
            if step is not None:
                twists[joint] = (J @ step).tolist()
        rows = []
        sliding = [] if step is not None else None
        for p in pair_list:
            joint_a, joint_b = self._pair_joints[p]
            result = self._witness[p]
            n = result.normal.tolist()  # unit, from the point on a to the point on b
            row = [0.0] * (6 * len(joints))
            motion = [0.0, 0.0, 0.0]
            for joint, point, sign in (
                (joint_b, result.getNearestPoint2().tolist(), 1.0),
                (joint_a, result.getNearestPoint1().tolist(), -1.0),
            ):
                o = origins[joint]
                r0, r1, r2 = point[0] - o[0], point[1] - o[1], point[2] - o[2]
                c = column[joint]
                row[c] += sign * n[0]
                row[c + 1] += sign * n[1]
                row[c + 2] += sign * n[2]
                row[c + 3] += sign * (r1 * n[2] - r2 * n[1])
                row[c + 4] += sign * (r2 * n[0] - r0 * n[2])
                row[c + 5] += sign * (r0 * n[1] - r1 * n[0])
                if step is not None:  # v_p = v_o + ω × r
                    v0, v1, v2, w0, w1, w2 = twists[joint]
                    motion[0] += sign * (v0 + w1 * r2 - w2 * r1)
                    motion[1] += sign * (v1 + w2 * r0 - w0 * r2)
                    motion[2] += sign * (v2 + w0 * r1 - w1 * r0)
            rows.append(row)
            if sliding is not None:
                sliding.append(math.sqrt(motion[0] ** 2 + motion[1] ** 2 + motion[2] ** 2))
        grad = np.array(rows) @ np.vstack(blocks)
        return grad, None if sliding is None else np.array(sliding)
