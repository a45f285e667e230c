"""Objects of a scenario's world (robot world frame, m) and the helpers its kinematic
rules share. Objects do not collide with the robot: the rules decide what happens."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qp_bimanual.hands import SIDES, Side

GRIPPER_CLOSED = 0.8  # [-] a gripper command at or above this has the gripper closed
GRIPPER_OPEN = 0.2  # [-] ... at or below this, open again (hysteresis between)


class GripperEdges:
    """Where the grippers close and open: the per-side command (``Command.grip``, 0 open
    to 1 closed) crossing :data:`GRIPPER_CLOSED` upwards closes a gripper (the moment a
    grasp is decided), crossing :data:`GRIPPER_OPEN` downwards opens it."""

    def __init__(self) -> None:
        self.closed = np.zeros(2, dtype=bool)

    def update(self, grip: np.ndarray | None) -> tuple[list[Side], list[Side]]:
        """(sides that closed, sides that opened) at this tick's command."""
        g = np.zeros(2) if grip is None else np.asarray(grip, dtype=float)
        closing = [s for s in SIDES if not self.closed[s] and g[s] >= GRIPPER_CLOSED]
        opening = [s for s in SIDES if self.closed[s] and g[s] <= GRIPPER_OPEN]
        for s in closing:
            self.closed[s] = True
        for s in opening:
            self.closed[s] = False
        return closing, opening


@dataclass
class Box:
    """A box object: ``size`` (x, y, z) [m] in its own frame, pose ``T_world_box``
    (4, 4), drawn in ``color`` (0xRRGGBB) by the viewer."""

    name: str
    size: tuple[float, float, float]
    T_world_box: np.ndarray = field(default_factory=lambda: np.eye(4))
    color: int = 0x8A8A8A
    opacity: float = 1.0

    @property
    def centre(self) -> np.ndarray:
        """The box centre [m] (a view into the pose)."""
        return self.T_world_box[:3, 3]


def pose(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """(4, 4) pose at (x, y, z) [m] turned by ``yaw`` [rad] about world z."""
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = (x, y, z)
    return T


def grip_frame(T_world_ee: np.ndarray) -> np.ndarray:
    """(4, 4) frame between two end effectors: origin at their midpoint, y from the
    right to the left one, x = y × z (horizontal), z = x × y (the SPEC §6.1 proxy
    construction, applied to the reached poses)."""
    p_left, p_right = T_world_ee[Side.LEFT, :3, 3], T_world_ee[Side.RIGHT, :3, 3]
    y = p_left - p_right
    y /= np.linalg.norm(y)
    x = np.cross(y, [0.0, 0.0, 1.0])
    x /= max(np.linalg.norm(x), 1e-9)
    z = np.cross(x, y)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = 0.5 * (p_left + p_right)
    return T


def relative_position(T_world_ee: np.ndarray) -> np.ndarray:
    """(3,) the left end effector in the right one's frame [m]."""
    R_right, p_right = T_world_ee[Side.RIGHT, :3, :3], T_world_ee[Side.RIGHT, :3, 3]
    return R_right.T @ (T_world_ee[Side.LEFT, :3, 3] - p_right)


def top_centre(box: Box) -> np.ndarray:
    """(3,) the centre of the box's top face [m] (a container's mouth)."""
    return box.centre + box.T_world_box[:3, 2] * (0.5 * box.size[2])


def tilt_angle(T_world_obj: np.ndarray) -> float:
    """Angle [rad] between the object's z axis and world z (0 = upright)."""
    return math.acos(max(-1.0, min(1.0, float(T_world_obj[2, 2]))))


def grip_slip(relative: np.ndarray, at_grip: np.ndarray) -> float:
    """How far a two-palm grip has opened or sheared [m]: the change of the left end
    effector's position in the right one's frame, without its squeezing (inward) part."""
    axis = at_grip / np.linalg.norm(at_grip)
    change = relative - at_grip
    along = float(change @ axis)
    shear = change - along * axis
    return math.hypot(max(along, 0.0), float(np.linalg.norm(shear)))


class PalmGrip:
    """A box held between two palms by friction alone (no grippers), width along its
    own y axis.

    * :meth:`take`: both end effectors within ``contact_tol`` of the centres of the
      box's two y faces, no further apart than the width plus ``squeeze_tol`` (held only
      by friction, the palms must press onto it).
    * :meth:`carry`: the box follows the frame between the end effectors
      (:func:`grip_frame`) until the left one has moved more than ``slip_tol``, in the
      right one's frame, from where it was at the grip (:func:`grip_slip`): the palms
      opened or sheared. Squeezing tighter does not lose it.
    """

    def __init__(self, box: Box, contact_tol: float, squeeze_tol: float, slip_tol: float):
        self.box = box
        self.contact_tol, self.squeeze_tol, self.slip_tol = contact_tol, squeeze_tol, slip_tol
        self.T_grip_box = np.eye(4)
        self.relative_at_grip = np.zeros(3)
        self.max_slip = 0.0  # [m] over the carry

    def take(self, T_world_ee: np.ndarray) -> bool:
        """Whether the palms grip the box now (latches the grip if so)."""
        half_width = 0.5 * self.box.size[1] * self.box.T_world_box[:3, 1]
        faces = {Side.LEFT: self.box.centre + half_width, Side.RIGHT: self.box.centre - half_width}
        touching = all(
            np.linalg.norm(T_world_ee[s, :3, 3] - faces[s]) < self.contact_tol for s in SIDES
        )
        gap = float(np.linalg.norm(T_world_ee[Side.LEFT, :3, 3] - T_world_ee[Side.RIGHT, :3, 3]))
        if not (touching and gap <= self.box.size[1] + self.squeeze_tol):
            return False
        self.T_grip_box = np.linalg.inv(grip_frame(T_world_ee)) @ self.box.T_world_box
        self.relative_at_grip = relative_position(T_world_ee)
        return True

    def carry(self, T_world_ee: np.ndarray) -> bool:
        """Move the box with the palms; ``False`` (box left where it was) once the grip
        is lost."""
        slip = grip_slip(relative_position(T_world_ee), self.relative_at_grip)
        self.max_slip = max(self.max_slip, slip)
        if slip > self.slip_tol:
            return False
        self.box.T_world_box = grip_frame(T_world_ee) @ self.T_grip_box
        return True
