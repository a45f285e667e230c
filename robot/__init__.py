"""Robot descriptions and loaders (installed as ``qp_bimanual.robot``).

Bundled robots: ``qpb-torso`` (our 15-DoF DRC-Hubo+-like torso, primitives only),
``baxter`` and ``talos`` (from example-robot-data, legs/head/grippers locked).
"""

from qp_bimanual.robot.description import (
    RobotDescription,
    SelfCollisionConfig,
    available_robots,
    load_description,
)
from qp_bimanual.robot.loader import LoadedRobot, load_robot

DEFAULT_ROBOT = "qpb-torso"

__all__ = [
    "DEFAULT_ROBOT",
    "LoadedRobot",
    "RobotDescription",
    "SelfCollisionConfig",
    "available_robots",
    "load_description",
    "load_robot",
]
