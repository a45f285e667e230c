"""Robot description records: everything qp-bimanual needs to know about a robot.

A record is data (a TOML file in ``robot/descriptions/``), validated twice: once on its
own when parsed (types, shapes, units) and once against the URDF when the robot is
loaded (:mod:`qp_bimanual.robot.loader`), so that a record naming an unknown frame,
joint or link fails at load with the list of valid names.

Fields (units in brackets):

* ``name``: the robot's command-line name (``--robot NAME``).
* ``urdf``: path of the URDF, relative to the record file, or
  ``example-robot-data:<path below its robots/ folder>``.
* ``end_effectors.left|right``: the palm / tool frame of each arm.
* ``joint_groups.waist|left_arm|right_arm``: the controlled joints, in chain order.
  Every actuated joint of the URDF must be either in a group or locked.
* ``locked_joints``: joint → value [rad or m]; locked joints become fixed in the model.
* ``ready_posture``: joint → value [rad]; unnamed controlled joints are 0.
* ``velocity_limits``: joint → |q̇| max [rad/s]; ``default_velocity_limit`` [rad/s] for the
  rest (URDFs often carry none, infinite or 1e4).
* ``self_collision``: ``enabled`` (default for this robot), ``margin`` [m] (the
  distance kept between bodies), ``trigger`` [m] (distance below which a pair becomes a
  constraint), ``cylinders_as_capsules`` (URDF has no capsule; cylinders are turned into
  capsules of the same radius and length, which are cheaper and rounder),
  ``meshes_as_convex_hulls`` (collision meshes are replaced by their convex hulls:
  distance queries drop from milliseconds to microseconds, conservatively), and ``pairs``
  (link-name pairs to check: adjacent links excluded, no pair in contact at the ready
  posture).
* ``tracking_to_world.rpy``: the fixed rotation R from the operator tracking frame
  (x forward, y left, z up) to the robot world, as URDF roll-pitch-yaw [rad].
* ``motion_scale``: default retargeting scale s [-] (robot metres per operator metre).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qp_bimanual.errors import RobotDescriptionError
from qp_bimanual.geometry import rpy_to_matrix
from qp_bimanual.hands import SIDES, Side

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DESCRIPTIONS_DIR = Path(__file__).resolve().parent / "descriptions"
EXAMPLE_ROBOT_DATA_PREFIX = "example-robot-data:"
JOINT_GROUPS: tuple[str, ...] = ("waist", "left_arm", "right_arm")


@dataclass(frozen=True)
class SelfCollisionConfig:
    """Self-collision avoidance settings of one robot (see module docstring)."""

    enabled: bool = False
    margin: float = 0.01  # [m]
    trigger: float = 0.05  # [m]
    cylinders_as_capsules: bool = True
    meshes_as_convex_hulls: bool = True
    pairs: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if not (0.0 <= self.margin < self.trigger):
            raise RobotDescriptionError(
                f"self_collision: need 0 <= margin < trigger, got margin={self.margin} m, "
                f"trigger={self.trigger} m"
            )
        for pair in self.pairs:
            if len(pair) != 2 or pair[0] == pair[1]:
                raise RobotDescriptionError(
                    f"self_collision.pairs: {pair!r} is not a pair of two different links"
                )


@dataclass(frozen=True)
class RobotDescription:
    """One robot record (validated on construction; see the module docstring)."""

    name: str
    urdf_path: Path
    end_effector_frames: dict[Side, str]
    joint_groups: dict[str, tuple[str, ...]]
    locked_joints: dict[str, float] = field(default_factory=dict)
    ready_posture: dict[str, float] = field(default_factory=dict)
    velocity_limits: dict[str, float] = field(default_factory=dict)
    default_velocity_limit: float = 1.5  # [rad/s]
    self_collision: SelfCollisionConfig = field(default_factory=SelfCollisionConfig)
    R_world_tracking: np.ndarray = field(default_factory=lambda: np.eye(3))
    motion_scale: float = 1.0  # [-]
    ros_package_path: Path | None = None
    source: Path | None = None

    def __post_init__(self) -> None:
        if set(self.end_effector_frames) != set(SIDES):
            raise RobotDescriptionError(f"{self.name}: end_effectors must name left and right")
        missing = [g for g in JOINT_GROUPS if g not in self.joint_groups]
        if missing:
            raise RobotDescriptionError(
                f"{self.name}: joint_groups is missing {missing} (expected {list(JOINT_GROUPS)})"
            )
        seen: set[str] = set()
        for group, joints in self.joint_groups.items():
            for j in joints:
                if j in seen:
                    raise RobotDescriptionError(f"{self.name}: joint {j!r} is in two groups")
                seen.add(j)
            if group != "waist" and not joints:
                raise RobotDescriptionError(f"{self.name}: joint group {group!r} is empty")
        both = seen & set(self.locked_joints)
        if both:
            raise RobotDescriptionError(
                f"{self.name}: joints both controlled and locked: {sorted(both)}"
            )
        for j, v in self.velocity_limits.items():
            if not (math.isfinite(v) and v > 0):
                raise RobotDescriptionError(
                    f"{self.name}: velocity limit of {j!r} must be > 0 rad/s, got {v}"
                )
        if not (math.isfinite(self.default_velocity_limit) and self.default_velocity_limit > 0):
            raise RobotDescriptionError(f"{self.name}: default_velocity_limit must be > 0 rad/s")
        R = np.asarray(self.R_world_tracking, dtype=float)
        if (
            R.shape != (3, 3)
            or not np.allclose(R @ R.T, np.eye(3), atol=1e-9)
            or np.linalg.det(R) < 0
        ):
            raise RobotDescriptionError(f"{self.name}: tracking_to_world is not a rotation")
        if not (self.motion_scale > 0 and math.isfinite(self.motion_scale)):
            raise RobotDescriptionError(f"{self.name}: motion_scale must be > 0")

    @property
    def controlled_joints(self) -> tuple[str, ...]:
        """Controlled joints in the order waist, left arm, right arm."""
        return tuple(j for g in JOINT_GROUPS for j in self.joint_groups[g])

    def arm_joints(self, side: Side) -> tuple[str, ...]:
        return self.joint_groups[f"{side.label}_arm"]


def _example_robot_data_share() -> Path:
    """The ``share/`` folder of example-robot-data (holds ``example-robot-data/robots``)."""
    import example_robot_data

    robots = Path(example_robot_data.getModelPath("baxter_description/urdf/baxter.urdf"))
    return robots.resolve().parent.parent


def _resolve_urdf(spec: str, record_path: Path) -> tuple[Path, Path | None]:
    if spec.startswith(EXAMPLE_ROBOT_DATA_PREFIX):
        share = _example_robot_data_share()
        return share / "example-robot-data" / "robots" / spec[
            len(EXAMPLE_ROBOT_DATA_PREFIX) :
        ], share
    return (record_path.parent / spec).resolve(), None


def _require(table: dict[str, Any], key: str, where: str) -> Any:
    if key not in table:
        raise RobotDescriptionError(f"{where}: missing required field {key!r}")
    return table[key]


def _float_map(table: dict[str, Any], where: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in table.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise RobotDescriptionError(f"{where}.{k}: expected a number, got {v!r}")
        out[k] = float(v)
    return out


def parse_description(data: dict[str, Any], record_path: Path) -> RobotDescription:
    """Build a :class:`RobotDescription` from a parsed TOML table."""
    where = str(record_path)
    known = {
        "name", "urdf", "end_effectors", "joint_groups", "locked_joints", "ready_posture",
        "velocity_limits", "default_velocity_limit", "self_collision", "tracking_to_world",
        "motion_scale",
    }  # fmt: skip
    unknown = set(data) - known
    if unknown:
        raise RobotDescriptionError(
            f"{where}: unknown fields {sorted(unknown)}; known: {sorted(known)}"
        )
    urdf_path, share = _resolve_urdf(str(_require(data, "urdf", where)), record_path)
    if not urdf_path.is_file():
        raise RobotDescriptionError(f"{where}: URDF {urdf_path} does not exist")
    ee = _require(data, "end_effectors", where)
    groups = _require(data, "joint_groups", where)
    sc = dict(data.get("self_collision", {}))
    sc_known = {
        "enabled", "margin", "trigger", "cylinders_as_capsules", "meshes_as_convex_hulls", "pairs",
    }  # fmt: skip
    if set(sc) - sc_known:
        raise RobotDescriptionError(
            f"{where}: unknown self_collision fields {sorted(set(sc) - sc_known)}"
        )
    sc["pairs"] = tuple(tuple(p) for p in sc.get("pairs", ()))
    rpy = data.get("tracking_to_world", {}).get("rpy", [0.0, 0.0, 0.0])
    return RobotDescription(
        name=str(_require(data, "name", where)),
        urdf_path=urdf_path,
        end_effector_frames={
            side: str(_require(ee, side.label, f"{where}: end_effectors")) for side in SIDES
        },
        joint_groups={g: tuple(groups.get(g, ())) for g in JOINT_GROUPS},
        locked_joints=_float_map(data.get("locked_joints", {}), f"{where}: locked_joints"),
        ready_posture=_float_map(data.get("ready_posture", {}), f"{where}: ready_posture"),
        velocity_limits=_float_map(data.get("velocity_limits", {}), f"{where}: velocity_limits"),
        default_velocity_limit=float(data.get("default_velocity_limit", 1.5)),
        self_collision=SelfCollisionConfig(**sc),
        R_world_tracking=rpy_to_matrix(*map(float, rpy)),
        motion_scale=float(data.get("motion_scale", 1.0)),
        ros_package_path=share,
        source=record_path,
    )


def available_robots() -> tuple[str, ...]:
    """Names of the bundled robot records."""
    return tuple(sorted(p.stem for p in DESCRIPTIONS_DIR.glob("*.toml")))


def load_description(name_or_path: str | Path) -> RobotDescription:
    """Load a bundled record by robot name, or any record file by path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = DESCRIPTIONS_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise RobotDescriptionError(
                f"unknown robot {name_or_path!r}; bundled robots: {', '.join(available_robots())} "
                "(or pass the path of a .toml record)"
            )
    if not path.is_file():
        raise RobotDescriptionError(f"robot record {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise RobotDescriptionError(f"{path}: not valid TOML: {exc}") from exc
    return parse_description(data, path)
