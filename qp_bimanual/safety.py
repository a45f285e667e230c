"""Exact self-collision clearance every tick: the safety stage's check of every emitted
command, and the distances, witness points and distance Jacobians of the QP's
braking-curve collision rows (``backends/qp.py``).

The QP keeps the checked pairs apart only to first order (its rows are linear in Δq),
and its soft fallback and the hard fixed-offset projection may not keep them at all, so
the controller checks the configuration it is about to emit, and every tick of braking
from it to rest (:meth:`ClearanceMonitor.braking_path_clear`). One pinocchio call
(``computeDistances``: forward kinematics, geometry placements and every pair's exact
coal distance, in C++) costs ~20 µs for the default robot's 27 pairs and names the
closest pair, so the reported minimum is always exact.

The distances are read back from coal's results (~0.4 µs a pair) into
:attr:`ClearanceMonitor.distances`; the collision rows take witness points and distance
Jacobians for the few pairs they need. Per pair and controlled joint the monitor also
holds a Lipschitz bound c_ab,j ≥ |∂d_ab/∂q_j|, so that the rows can tell which pairs
could come close this tick:

    |d_ab(q + Δq) − d_ab(q)| ≤ Σ_j c_ab,j |Δq_j|

where j runs over the joints that move one body of the pair and not the other (joints
upstream of both move the pair rigidly), and c_ab,j bounds the distance from joint j's
axis to any point of the moved body: the summed lengths of the joint placements from j
down to the body's joint, plus the body geometry's bounding radius around that joint.
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.deps import require
from qp_bimanual.jit import kernel
from qp_bimanual.robot.loader import LoadedRobot
from qp_bimanual.tasks.limits import EMPTY_BOX_TOLERANCE

# The QP meets its linearised rows with a buffer for the linearisation error; below
# margin − tolerance a command is a clearance violation and the controller falls back.
CLEARANCE_TOLERANCE = 1e-3  # [m]
# Below this distance the witness points nearly coincide and their difference no longer
# gives the normal: coal's own normal is used.
CONTACT_DISTANCE = 1e-6  # [m]


class ClearanceMonitor:
    """Exact minimum distance of the robot's checked self-collision pairs, and the
    per-pair distances and Jacobians the collision rows need.

    Args:
        robot: the loaded robot (its placo model and collision model with the record's
            pairs installed).
    """

    def __init__(self, robot: LoadedRobot) -> None:
        self.pin = pin = require("pinocchio", "the self-collision clearance check")
        self.robot = robot
        model = robot.wrapper.model
        self._model = model
        self._collision = collision = robot.wrapper.collision_model
        self._data = pin.Data(model)
        self._geometry_data = pin.GeometryData(collision)
        # the braking-path check's own data, so that it leaves the last update's
        # kinematics and distance results (the next tick's collision rows) untouched
        self._path_data = pin.Data(model)
        self._path_geometry_data = pin.GeometryData(collision)
        self._path_results = list(self._path_geometry_data.distanceResults)
        self._q_min, self._q_max = robot.q_lower, robot.q_upper
        # each pair's coal DistanceResult, refilled in place by every computeDistances
        # (a held element reads in ~0.2 µs; indexing the vector again costs ~0.6 µs)
        self._results = list(self._geometry_data.distanceResults)
        self._pairs = [(p.first, p.second) for p in collision.collisionPairs]
        geometries = collision.geometryObjects
        self._pair_joints = [
            (int(geometries[a].parentJoint), int(geometries[b].parentJoint)) for a, b in self._pairs
        ]
        self._v_cols, self._q_cols = robot.v_cols, robot.q_cols
        # S_i: which controlled joints move body i (its joint's support), per pair side
        support = np.zeros((model.njoints, model.nv))
        for joint in range(1, model.njoints):
            for ancestor in model.supports[joint]:
                if ancestor > 0:
                    start, width = model.joints[ancestor].idx_v, model.joints[ancestor].nv
                    support[joint, start : start + width] = 1.0
        support = support[:, self._v_cols]
        self._support_a = np.ascontiguousarray(support[[a for a, _ in self._pair_joints]])
        self._support_b = np.ascontiguousarray(support[[b for _, b in self._pair_joints]])
        # the floating base stays where the loader put it (placo masks it)
        self._q_full_template = np.array(robot.wrapper.state.q, dtype=float)
        self.coefficients = self._lipschitz(robot)  # (P, n) [m/rad] c_ab,j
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
        """Forget the last configuration (the next update measures again)."""
        self.distances = np.full(len(self._pairs), math.inf)  # [m] exact, at self._q
        self.minimum = math.inf  # [m] exact, at self._q
        self._q: np.ndarray | None = None
        self._q_key = b""
        self._results_key = b""  # the q the geometry data's distance results are at
        self._q_full = self._q_full_template.copy()
        self._jacobians_at: np.ndarray | None = None

    def _compute_all(self, q: np.ndarray) -> int:
        """Every pair's exact distance at controlled joints ``q`` into the monitor's
        geometry data (one C++ call); returns the index of the closest pair."""
        q_full = self._q_full_template.copy()
        q_full[self._q_cols] = q
        closest = self.pin.computeDistances(
            self._model, self._data, self._collision, self._geometry_data, q_full
        )
        self._q_full, self._results_key = q_full, q.tobytes()
        self._jacobians_at = None
        return int(closest)

    def _results_at_q(self) -> list:
        """The distance results at the last update's q (recomputed if another query
        overwrote them)."""
        if self._results_key != self._q_key:
            self._compute_all(self._q)
        return self._results

    def update(self, q: np.ndarray) -> float:
        """Measure every pair at ``q`` (into :attr:`distances`) and return the exact
        minimum clearance [m] (``inf`` with no pairs). Calling it again at the same
        ``q`` costs nothing."""
        if not self._pairs:
            return math.inf
        key = q.tobytes()  # the same q again (backend after controller): ~0.3 µs to tell
        if key == self._q_key:
            return self.minimum
        closest = self._compute_all(q)
        self._q, self._q_key = q.copy(), key
        self.distances = np.array([r.min_distance for r in self._results])
        self.minimum = float(self.distances[closest])
        return self.minimum

    def measured(self, q: np.ndarray) -> bool:
        """Whether the last update was at ``q``."""
        return self._q is not None and q.tobytes() == self._q_key

    def frame_poses(self, frame_ids: tuple[int, ...]) -> np.ndarray:
        """(k, 4, 4) world poses of the model's frames ``frame_ids`` at the last
        update's configuration, from the forward kinematics its distances already ran
        (~1 µs a frame)."""
        self._results_at_q()
        pin, model, data = self.pin, self._model, self._data
        out = np.empty((len(frame_ids), 4, 4))
        for i, frame in enumerate(frame_ids):
            out[i] = pin.updateFramePlacement(model, data, frame).homogeneous
        return out

    def clearance_at(self, q: np.ndarray) -> float:
        """Exact minimum clearance [m] over all pairs at ``q`` (the last update's
        :attr:`distances` untouched)."""
        if not self._pairs:
            return math.inf
        closest = self._compute_all(q)
        return float(self._results[closest].min_distance)

    def distances_at(self, q: np.ndarray) -> np.ndarray:
        """Every pair's exact distance [m] at ``q`` (the last update's untouched)."""
        self._compute_all(q)
        return np.array([r.min_distance for r in self._results])

    def braking_path_clear(
        self, step: np.ndarray, a_step: np.ndarray, floor: float, coordinated: bool = False
    ) -> bool:
        """Whether the robot, braking from the last update's configuration after the
        step ``step`` [rad], is at least ``floor`` [m] clear of self-collision at every
        tick until it is at rest: every joint braking at its limit (:func:`braking_path`),
        or with ``coordinated`` all joints together along the step
        (:func:`coordinated_braking_path`; ``False`` where that path would leave the
        joints' step box).

        The path's ticks q_1 … q_K come from that function (``a_step`` = a_max·dt²
        [rad]). Each pair is certified at each tick from the configuration q_e at
        which it was last measured exactly (first the update's own) by its Lipschitz
        bound,

            d_ab(q_k) ≥ d_ab(q_e) − Σ_j c_ab,j |q_k,j − q_e,j|,

        and a pair whose bound falls below ``floor`` is measured exactly at that tick
        (geometry placements ~2 µs, then ~1.6 µs a pair, on the check's own data),
        which becomes its q_e. So the answer is exact: ``True`` iff every tick of the
        path is at least ``floor`` clear. Far from contact or at rest nothing is
        measured.
        """
        if not self._pairs or self._q is None:
            return True
        pin, model, collision = self.pin, self._model, self._collision
        data, geometry_data = self._path_data, self._path_geometry_data
        q = self._q
        if coordinated:
            path, admissible = coordinated_braking_path(q, step, a_step, self._q_min, self._q_max)
            if not admissible:
                return False
            travel = np.abs(path[-1] - q) if len(path) else np.zeros(len(q))
            if certified_by_travel(self.distances, self.coefficients, travel, floor):
                return True
        else:
            if certified_to_rest(self.distances, self.coefficients, step, a_step, floor):
                return True  # the common case, far from contact: no path needed
            path = braking_path(q, step, a_step, self._q_min, self._q_max)
        distances = self.distances.copy()
        measured_at = np.full(len(distances), -1)  # each pair's q_e: −1 q, else a tick
        q_full = self._q_full_template.copy()
        k = 0
        while True:
            k, failing = first_uncertified(
                distances, measured_at, q, self.coefficients, path, k, floor,
                q_full, self.robot.q_index,
            )  # fmt: skip
            if k == len(path):
                return True
            pin.updateGeometryPlacements(model, data, collision, geometry_data, q_full)
            for pair in failing.tolist():
                distance = pin.computeDistance(collision, geometry_data, pair).min_distance
                if distance < floor:
                    return False
                distances[pair], measured_at[pair] = distance, k
            k += 1

    def witnesses(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the distance rows of ``pairs`` (k,) need at the last update's
        configuration: pinocchio's world-frame joint Jacobians (6, nv) over the whole
        model, the witness points p₁ on body a and p₂ on body b (k, 2, 3) and coal's
        normals (k, 3) for pairs in contact (below :data:`CONTACT_DISTANCE`; zero
        elsewhere, where the points give the normal)."""
        results = self._results_at_q()
        if self._jacobians_at is None:
            self.pin.computeJointJacobians(self._model, self._data, self._q_full)
            self._jacobians_at = self._q_full
        points: list[np.ndarray] = []  # ~1 µs an accessor
        for r in map(results.__getitem__, pairs.tolist()):
            points += (r.getNearestPoint1(), r.getNearestPoint2())
        normals = np.zeros((len(pairs), 3))
        if self.minimum < CONTACT_DISTANCE:  # some pair in contact (rare)
            for i, pair in enumerate(pairs.tolist()):
                if self.distances[pair] < CONTACT_DISTANCE:
                    normals[i] = results[pair].normal
        witness = np.concatenate(points).reshape(len(pairs), 2, 3) if points else _NO_POINTS
        return self._data.J, witness, normals

    def distance_jacobians(
        self, pairs: np.ndarray, step: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """∂d/∂q (len(pairs), n) over the controlled joints at the last update's
        configuration, and (with a joint ``step`` [rad]) how far each pair's witness
        points move relative to each other over that step [m], to first order (see
        :func:`distance_rows`)."""
        pairs = np.asarray(pairs, dtype=np.int64)
        J_world, points, normals = self.witnesses(pairs)
        grad, sliding = distance_rows(
            J_world[:, self._v_cols],
            points,
            self.distances[pairs],
            normals,
            pairs,
            self._support_a,
            self._support_b,
            _NO_STEP if step is None else np.asarray(step, dtype=float),
        )
        return grad, None if step is None else sliding

    def pairs_between(self, frame_a: int, frame_b: int) -> np.ndarray:
        """Indices of the checked pairs between the bodies that carry model frames
        ``frame_a`` and ``frame_b`` (for the two end effectors: between the hands)."""
        model, geometries = self._model, self._collision.geometryObjects
        bodies = {int(model.frames[f].parentJoint) for f in (frame_a, frame_b)}
        return np.array(
            [
                i
                for i, (a, b) in enumerate(self._pairs)
                if {int(geometries[a].parentJoint), int(geometries[b].parentJoint)} == bodies
            ],
            dtype=np.int64,
        )

    @property
    def supports(self) -> tuple[np.ndarray, np.ndarray]:
        """S_a, S_b (P, n) 0/1: which controlled joints move each pair's first and
        second body."""
        return self._support_a, self._support_b


_NO_STEP = np.zeros(0)
_NO_POINTS = np.zeros((0, 2, 3))


@kernel
def braking_path(
    q: np.ndarray, step: np.ndarray, a_step: np.ndarray, q_min: np.ndarray, q_max: np.ndarray
) -> np.ndarray:
    """The configurations (K, n) of the ticks after ``q`` while every joint, whose last
    step was ``step`` [rad], brakes at its limit ``a_step`` = a_max·dt² [rad]:

        Δq_{k+1} = sign(Δq_k) · max(|Δq_k| − a_step, 0),   q_{k+1} = q_k + Δq_{k+1},

    until every joint is at rest (K = max_j ⌈|Δq_j| / a_step_j⌉). Inside
    :class:`~qp_bimanual.tasks.StepBounds`' box this is the step nearest zero, the
    controller's braking step, so the path after one braking step is this path less its
    first tick.
    """
    n = len(q)
    ticks = 0
    for j in range(n):
        if a_step[j] > 0.0:
            ticks = max(ticks, int(math.ceil(abs(step[j]) / a_step[j] - 1e-9)))
    ticks = min(ticks, 100_000)  # a_max ≥ 1e-3 rad/s² at 100 Hz: never reached
    path = np.empty((ticks, n))
    q_k, step_k = q.copy(), step.copy()
    for k in range(ticks):
        for j in range(n):
            speed = abs(step_k[j]) - a_step[j]
            step_k[j] = math.copysign(speed, step_k[j]) if speed > 0.0 else 0.0
            q_k[j] = min(max(q_k[j] + step_k[j], q_min[j]), q_max[j])
            path[k, j] = q_k[j]
    return path


@kernel
def coordinated_braking_path(
    q: np.ndarray, step: np.ndarray, a_step: np.ndarray, q_min: np.ndarray, q_max: np.ndarray
) -> tuple[np.ndarray, bool]:
    """The configurations (K, n) of the ticks after ``q`` while all joints, whose last
    step was ``step`` [rad], brake together along it, and whether that path is one the
    controller may follow (``admissible``):

        Δq_k = Δq · max(1 − k/T, 0),   T = max_j |Δq_j| / a_step_j,   k = 1 … ⌈T⌉ − 1,

    ``a_step`` = a_max·dt² [rad]. Each joint decelerates by |Δq_j|/T ≤ a_step_j a tick,
    so the path keeps the acceleration and velocity bounds, and it is a straight line in
    joint space: the continuation of the step that the QP's linearised collision rows
    judged, where braking each joint at its own limit (:func:`braking_path`) bends away
    from it as the slower joints stop first. The path after one tick of it is this path
    less its first tick (T becomes T − 1). It is admissible when every tick stays within
    [q_min, q_max] and steps toward a limit no farther than the step box's braking bound
    δ(room) = √(2·a_step·room) − a_step/2 allows (:class:`~qp_bimanual.tasks.StepBounds`),
    so that each of its steps lies in the box of its tick: the joints far from their
    limits brake more gently than they could, which near a limit they may not."""
    n = len(q)
    span = braking_span(step, a_step)  # T [ticks]
    ticks = max(int(math.ceil(min(span, 100_000.0) - 1e-9)) - 1, 0)
    path = np.empty((ticks, n))
    q_k = q.copy()
    admissible = True
    for k in range(1, ticks + 1):
        share = 1.0 - k / span
        for j in range(n):
            s = step[j] * share
            a = a_step[j]
            room = q_max[j] - q_k[j] if s > 0.0 else q_k[j] - q_min[j]
            brake = max(math.sqrt(2.0 * a * max(room, 0.0)) - 0.5 * a, 0.0)
            if abs(s) > min(room, brake) + EMPTY_BOX_TOLERANCE:
                admissible = False
            q_k[j] += s
            path[k - 1, j] = q_k[j]
    return path, admissible


@kernel
def coordinated_braking_step(step: np.ndarray, a_step: np.ndarray) -> np.ndarray:
    """The first step of :func:`coordinated_braking_path` after ``step`` [rad]:
    Δq · max(1 − 1/T, 0), T = max_j |Δq_j| / a_step_j (zero from rest)."""
    span = braking_span(step, a_step)
    share = max(1.0 - 1.0 / span, 0.0) if span > 0.0 else 0.0
    return step * share


@kernel
def braking_span(step: np.ndarray, a_step: np.ndarray) -> float:
    """T = max_j |Δq_j| / a_step_j [ticks]: how long braking all joints together after
    ``step`` [rad] takes at the decelerations ``a_step`` [rad]."""
    span = 0.0
    for j in range(len(step)):
        if a_step[j] > 0.0:
            span = max(span, abs(step[j]) / a_step[j])
    return span


@kernel
def certified_to_rest(
    distances: np.ndarray,
    lipschitz: np.ndarray,
    step: np.ndarray,
    a_step: np.ndarray,
    floor: float,
) -> bool:
    """Whether the Lipschitz bounds alone certify the whole :func:`braking_path` from a
    configuration with pair ``distances`` [m]: braking, joint j moves monotonically by
    at most D_j = Σ_k max(|Δq_j| − k·a_step_j, 0), so every tick is at least
    min_ab (d_ab − Σ_j c_ab,j D_j) clear."""
    n = lipschitz.shape[1]
    travel = np.empty(n)
    for j in range(n):
        speed, total = abs(step[j]), 0.0
        while speed > 0.0 and a_step[j] > 0.0:
            speed -= a_step[j]
            total += max(speed, 0.0)
        travel[j] = total
    return certified_by_travel(distances, lipschitz, travel, floor)


@kernel
def certified_by_travel(
    distances: np.ndarray, lipschitz: np.ndarray, travel: np.ndarray, floor: float
) -> bool:
    """Whether every pair stays at least ``floor`` [m] clear while each joint j moves by
    at most D_j = ``travel[j]`` [rad] from the configuration of ``distances`` [m]:
    min_ab (d_ab − Σ_j c_ab,j D_j) ≥ floor."""
    n_pairs, n = lipschitz.shape
    for p in range(n_pairs):
        bound = distances[p]
        for j in range(n):
            bound -= lipschitz[p, j] * travel[j]
        if bound < floor:
            return False
    return True


@kernel
def first_uncertified(
    distances: np.ndarray,
    measured_at: np.ndarray,
    q: np.ndarray,
    lipschitz: np.ndarray,
    path: np.ndarray,
    start: int,
    floor: float,
    q_full: np.ndarray,
    q_index: np.ndarray,
) -> tuple[int, np.ndarray]:
    """The first tick k ≥ ``start`` of ``path`` (K, n) at which some pair's Lipschitz
    bound d_ab − Σ_j c_ab,j |path_k,j − q_e,j| falls below ``floor`` [m], and the
    pairs whose bounds do there (K and none if no tick fails); that tick's
    configuration is written into the model's ``q_full`` (controlled joint j at
    ``q_index[j]``). Pair ab's ``distances`` entry was measured at q_e = ``q`` where
    ``measured_at`` is −1, else at that tick of ``path``."""
    n_pairs, n = lipschitz.shape
    failing = np.empty(n_pairs, dtype=np.int64)
    for k in range(start, len(path)):
        count = 0
        for p in range(n_pairs):
            origin = q if measured_at[p] < 0 else path[measured_at[p]]
            bound = distances[p]
            for j in range(n):
                c = lipschitz[p, j]
                if c != 0.0:
                    bound -= c * abs(path[k, j] - origin[j])
            if bound < floor:
                failing[count] = p
                count += 1
        if count:
            for j in range(n):
                q_full[q_index[j]] = path[k, j]
            return k, failing[:count]
    return len(path), failing[:0]


@kernel
def distance_rows(
    J: np.ndarray,
    points: np.ndarray,
    distances: np.ndarray,
    normals: np.ndarray,
    pairs: np.ndarray,
    support_a: np.ndarray,
    support_b: np.ndarray,
    step: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance Jacobians (k, n) of ``pairs`` and their witness points' relative motion
    (k,) [m] over ``step`` (n,) [rad] (zeros when ``step`` is empty).

    With witness points p₁ on body a, p₂ on body b (``points`` (k, 2, 3)) and unit
    normal n from p₁ to p₂ (``normals`` (k, 3) where ``distances`` is below
    :data:`CONTACT_DISTANCE`, else (p₂ − p₁)/|p₂ − p₁|), ḋ = nᵀ(v_p₂ − v_p₁). In
    pinocchio's world-frame joint Jacobians ``J`` (6, n) (a body's spatial velocity
    [v; ω] taken at the world origin), a point p of body i moves with v_p = v_i + ω_i × p, so
    nᵀ v_p = [n; p × n]ᵀ J S_i q̇, S_i (``support_a``/``support_b`` (P, n), 0/1) the
    joints that move body i.
    """
    k, n = len(pairs), J.shape[1]
    grad = np.zeros((k, n))
    sliding = np.zeros(k)
    with_step = len(step) == n
    for i in range(k):
        if distances[i] < CONTACT_DISTANCE:
            nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        else:
            nx = points[i, 1, 0] - points[i, 0, 0]
            ny = points[i, 1, 1] - points[i, 0, 1]
            nz = points[i, 1, 2] - points[i, 0, 2]
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
            nx, ny, nz = nx / norm, ny / norm, nz / norm
        rx = ry = rz = 0.0  # v_p₂ − v_p₁
        for side in range(2):
            if side == 0:
                sign, S = -1.0, support_a[pairs[i]]
            else:
                sign, S = 1.0, support_b[pairs[i]]
            px, py, pz = points[i, side, 0], points[i, side, 1], points[i, side, 2]
            mx, my, mz = py * nz - pz * ny, pz * nx - px * nz, px * ny - py * nx  # p × n
            vx = vy = vz = wx = wy = wz = 0.0  # the body's [v; ω] over the step
            for j in range(n):
                if S[j] == 0.0:
                    continue
                grad[i, j] += sign * (
                    nx * J[0, j] + ny * J[1, j] + nz * J[2, j]
                    + mx * J[3, j] + my * J[4, j] + mz * J[5, j]
                )  # fmt: skip
                if with_step:
                    s = step[j]
                    vx += J[0, j] * s
                    vy += J[1, j] * s
                    vz += J[2, j] * s
                    wx += J[3, j] * s
                    wy += J[4, j] * s
                    wz += J[5, j] * s
            rx += sign * (vx + wy * pz - wz * py)
            ry += sign * (vy + wz * px - wx * pz)
            rz += sign * (vz + wx * py - wy * px)
        sliding[i] = math.sqrt(rx * rx + ry * ry + rz * rz)
    return grad, sliding
