"""Symbolic forward kinematics in CasADi, built from a robot's Pinocchio model.

``pinocchio.casadi`` is not in the pip ``pin`` wheels (NOTES.md), so the chain is built
here from the model itself: for every joint i (parents before children)

    oMi = oMi[parent(i)] · jointPlacement[i] · M_i(q_i)

where M_i is a rotation by q_i about the joint's axis (RX, RY, RZ, revolute-unaligned)
for a controlled joint, and the joint's transform at the model's current configuration
for every other joint (the floating base, joints outside the controlled set). A frame
is oMi[parentJoint] · placement. Only revolute joints can be controlled; anything else
raises :class:`~qp_bimanual.errors.ConfigError` naming the joint.

Transforms are pairs (R, p) of CasADi SX (3, 3) and (3, 1). The result is checked
against Pinocchio to 1e-9 on random configurations (tests, every bundled robot).

Collision geometry for the groove backend's self-collision term: boxes stay boxes
(:func:`box_of`; point-to-box distances are exact), everything else becomes a *capsule*
in its parent joint's frame (:func:`capsule_of`): a capsule is exact, a sphere is a
capsule of zero length, a cylinder its capsule, a box (when it must be one) the capsule
along its longest side through its corners, and a convex hull the capsule along its
principal axis that contains its vertices. All are conservative (they contain the
geometry).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qp_bimanual.deps import require
from qp_bimanual.errors import ConfigError
from qp_bimanual.robot.loader import LoadedRobot

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
         "JointModelRZ": (0.0, 0.0, 1.0)}  # fmt: skip


def _rotation(ca, axis: np.ndarray, angle):
    """Rodrigues' rotation (3, 3) SX about the unit ``axis`` by the SX ``angle``."""
    x, y, z = (float(v) for v in axis)
    c, s = ca.cos(angle), ca.sin(angle)
    t = 1 - c
    return ca.vertcat(
        ca.horzcat(t * x * x + c, t * x * y - s * z, t * x * z + s * y),
        ca.horzcat(t * x * y + s * z, t * y * y + c, t * y * z - s * x),
        ca.horzcat(t * x * z - s * y, t * y * z + s * x, t * z * z + c),
    )


@dataclass(frozen=True)
class Capsule:
    """A capsule in its parent joint's frame: the segment ``a``–``b`` [m] swept by a
    sphere of ``radius`` [m]."""

    joint: int
    a: np.ndarray
    b: np.ndarray
    radius: float


@dataclass(frozen=True)
class BoxShape:
    """A box in its parent joint's frame: centre ``centre`` [m], axes the columns of
    ``R``, half extents ``half`` [m]."""

    joint: int
    centre: np.ndarray
    R: np.ndarray
    half: np.ndarray


class SymbolicKinematics:
    """The robot's forward kinematics as CasADi expressions of the controlled joints.

    Args:
        robot: the loaded robot; non-controlled joints are frozen at its current
            configuration (the floating base stays where the model has it).

    Attributes:
        q: SX (n, 1), the controlled joint positions in ``robot.joint_names`` order.
    """

    def __init__(self, robot: LoadedRobot) -> None:
        ca = require("casadi", "the groove-loss backend")
        self._ca = ca
        pin = require("pinocchio", "the groove-loss backend")
        self.robot = robot
        model = robot.wrapper.model
        self.model = model
        self.q = ca.SX.sym("q", robot.n_joints)
        q_state = np.asarray(robot.wrapper.state.q, dtype=float).copy()
        data = model.createData()
        pin.forwardKinematics(model, data, q_state)
        controlled = {int(iq): k for k, iq in enumerate(robot.q_index)}
        self._oMi: list[tuple[object, object]] = [(ca.SX.eye(3), ca.SX.zeros(3, 1))]
        for i in range(1, model.njoints):
            joint = model.joints[i]
            parent = model.parents[i]
            if int(joint.idx_q) in controlled:
                axis = self._axis(joint, model.names[i])
                placement = model.jointPlacements[i]
                R_rel = ca.mtimes(
                    ca.DM(placement.rotation), _rotation(ca, axis, self.q[controlled[joint.idx_q]])
                )
                p_rel = ca.DM(placement.translation)
            else:  # frozen: its transform from the parent at the current configuration
                M = data.oMi[parent].inverse() * data.oMi[i]
                R_rel, p_rel = ca.DM(M.rotation), ca.DM(M.translation)
            R_p, p_p = self._oMi[parent]
            self._oMi.append((ca.mtimes(R_p, R_rel), p_p + ca.mtimes(R_p, p_rel)))

    @staticmethod
    def _axis(joint: object, name: str) -> np.ndarray:
        kind = joint.shortname()
        if kind in _AXES:
            return np.array(_AXES[kind])
        if kind == "JointModelRevoluteUnaligned":
            axis = np.asarray(joint.extract().axis, dtype=float)
            return axis / np.linalg.norm(axis)
        raise ConfigError(
            f"the groove backend's symbolic kinematics supports revolute joints only; "
            f"joint {name!r} is {kind}"
        )

    def frame_pose(self, frame: str) -> tuple[object, object]:
        """(R, p) of the named model frame in the world."""
        model = self.model
        if not model.existFrame(frame):
            raise ConfigError(f"frame {frame!r} is not in the model of {self.robot.name}")
        f = model.frames[model.getFrameId(frame)]
        R_j, p_j = self._oMi[f.parentJoint]
        ca = self._ca
        return ca.mtimes(R_j, ca.DM(f.placement.rotation)), p_j + ca.mtimes(
            R_j, ca.DM(f.placement.translation)
        )

    def function(self, frames: list[str]) -> object:
        """A CasADi Function q → [T_1, ..., T_k] (4x4 each) of the named frames."""
        ca = self._ca
        outs = []
        for frame in frames:
            R, p = self.frame_pose(frame)
            outs.append(ca.vertcat(ca.horzcat(R, p), ca.DM([[0.0, 0.0, 0.0, 1.0]])))
        return ca.Function("fk", [self.q], outs)

    def point_box_distance(self, point, box: BoxShape):
        """Distance (SX) from a world ``point`` to the box (0 inside): the point in box
        coordinates clamped into the box, u = Rᵀ(p − c), d = ‖u − clamp(u, −h, h)‖."""
        ca = self._ca
        R_j, p_j = self._oMi[box.joint]
        R = ca.mtimes(R_j, ca.DM(box.R))
        c = p_j + ca.mtimes(R_j, ca.DM(box.centre))
        u = ca.mtimes(R.T, point - c)
        h = ca.DM(box.half)
        outside = u - ca.fmin(ca.fmax(u, -h), h)
        return ca.sqrt(ca.sumsqr(outside) + 1e-12)

    def capsule_points(self, capsule: Capsule, n: int) -> list[object]:
        """World positions (SX (3, 1)) of ``n`` points evenly spaced on the capsule's
        segment (its centre when the segment is a point)."""
        R, p = self._oMi[capsule.joint]
        if n == 1 or np.allclose(capsule.a, capsule.b):
            return [p + self._ca.mtimes(R, self._ca.DM(0.5 * (capsule.a + capsule.b)))]
        return [
            p + self._ca.mtimes(R, self._ca.DM(capsule.a + s * (capsule.b - capsule.a)))
            for s in np.linspace(0.0, 1.0, n)
        ]


def box_of(geometry_object: object) -> BoxShape | None:
    """The collision geometry as a box in its parent joint's frame (None: not a box)."""
    coal = require("coal", "the groove-loss backend")
    g = geometry_object.geometry
    if not isinstance(g, coal.Box):
        return None
    M = geometry_object.placement
    return BoxShape(
        int(geometry_object.parentJoint),
        np.asarray(M.translation, dtype=float),
        np.asarray(M.rotation, dtype=float),
        np.asarray(g.halfSide, dtype=float),
    )


def capsule_of(geometry_object: object) -> Capsule:
    """The conservative capsule of one collision geometry (see the module docstring), in
    its parent joint's frame."""
    coal = require("coal", "the groove-loss backend")
    g = geometry_object.geometry
    M = geometry_object.placement
    R, t = np.asarray(M.rotation), np.asarray(M.translation)
    if isinstance(g, coal.Capsule):
        half = np.array([0.0, 0.0, g.halfLength])
        a, b, radius = -half, half, g.radius
    elif isinstance(g, coal.Sphere):
        a = b = np.zeros(3)
        radius = g.radius
    elif isinstance(g, coal.Box):  # the segment spans the longest side; corners lie on it
        half = np.asarray(g.halfSide, dtype=float)
        k = int(np.argmax(half))
        radius = float(np.hypot(*np.delete(half, k)))
        axis = np.zeros(3)
        axis[k] = half[k]
        a, b = -axis, axis
    elif isinstance(g, coal.Cylinder):
        half = np.array([0.0, 0.0, g.halfLength])
        a, b, radius = -half, half, g.radius
    elif isinstance(g, coal.ConvexBase):
        points = np.asarray(g.points(), dtype=float).reshape(-1, 3)
        a, b, radius = _bounding_capsule(points)
    else:
        raise ConfigError(
            f"collision geometry {geometry_object.name!r} is a {type(g).__name__}; the groove "
            "backend approximates capsules, spheres, boxes, cylinders and convex hulls"
        )
    return Capsule(int(geometry_object.parentJoint), R @ a + t, R @ b + t, float(radius))


def _bounding_capsule(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule containing ``points`` (N, 3): the segment along their principal axis,
    radius the largest distance from that axis. A point at axial position s_i and
    radial distance r_i is inside when the segment [s0, s1] has s0 ≤ s_i + √(R² − r_i²)
    and s1 ≥ s_i − √(R² − r_i²): the shortest such segment."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    axis = vt[0]
    s = (points - centre) @ axis
    radial = np.linalg.norm((points - centre) - np.outer(s, axis), axis=1)
    radius = float(radial.max())
    reach = np.sqrt(np.maximum(radius**2 - radial**2, 0.0))
    start, end = float(np.min(s + reach)), float(np.max(s - reach))
    if start > end:  # round enough that one point does
        start = end = 0.5 * (start + end)
    return centre + start * axis, centre + end * axis, radius
