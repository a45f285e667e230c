"""Objects of a scenario's world (robot world frame, m) and the helpers its kinematic
rules share. Objects do not collide with the robot: the rules decide what happens."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qp_bimanual.hands import Side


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
