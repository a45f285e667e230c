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
* ``acceleration_limits``: joint → |q̈| max [rad/s²]; ``default_acceleration_limit``
  [rad/s²] for the rest (URDFs carry none; the default 25 rad/s² is the order of a fast
  collaborative arm's rated joint accelerations, e.g. 7.5–20 rad/s² on a Franka arm:
  set your robot's own values).
* ``self_collision``: ``enabled`` (default for this robot), ``margin`` [m] (the
  distance kept between bodies), ``trigger`` [m] (pairs closer than this are measured
  exactly every tick; a pair gets a braking constraint whenever it could need one, at
  speed also farther out), ``cylinders_as_capsules`` (URDF has no capsule; cylinders are turned into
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
import os
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from qp_bimanual.errors import RobotDescriptionError
from qp_bimanual.geometry import rpy_to_matrix
from qp_bimanual.guards import check_input_file
from qp_bimanual.hands import SIDES, Side

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DESCRIPTIONS_DIR = Path(__file__).resolve().parent / "descriptions"
EXAMPLE_ROBOT_DATA_PREFIX = "example-robot-data:"
JOINT_GROUPS: tuple[str, ...] = ("waist", "left_arm", "right_arm")
DEFAULT_ACCELERATION_LIMIT = 25.0  # [rad/s²]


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
    acceleration_limits: dict[str, float] = field(default_factory=dict)
    default_acceleration_limit: float = DEFAULT_ACCELERATION_LIMIT  # [rad/s²]
    self_collision: SelfCollisionConfig = field(default_factory=SelfCollisionConfig)
    R_world_tracking: np.ndarray = field(default_factory=lambda: np.eye(3))
    motion_scale: float = 1.0  # [-]
    ros_package_path: Path | None = None
    source: Path | None = None

    def __post_init__(self) -> None:
        if set(self.end_effector_frames) != set(SIDES):
            raise RobotDescriptionError(f"{self.name}: end_effectors must name left and right")
        if len(set(self.end_effector_frames.values())) != len(SIDES):
            raise RobotDescriptionError(
                f"{self.source or self.name}: both end effectors are on frame "
                f"{self.end_effector_frames[SIDES[0]]!r}; each arm needs its own frame"
            )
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
        for j, a in self.acceleration_limits.items():
            if not (math.isfinite(a) and a > 0):
                raise RobotDescriptionError(
                    f"{self.name}: acceleration limit of {j!r} must be > 0 rad/s², got {a}"
                )
        if not (
            math.isfinite(self.default_acceleration_limit) and self.default_acceleration_limit > 0
        ):
            raise RobotDescriptionError(
                f"{self.name}: default_acceleration_limit must be > 0 rad/s²"
            )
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


def _float_map(table: Any, where: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in _table(table, where).items():
        out[k] = _number(v, f"{where}.{k}")
    return out


# Type checks of record values: TOML gives str, int, float, bool, list, dict (and dates);
# each check names the record and the key, so a wrong type is a RobotDescriptionError
# instead of a TypeError/AttributeError from deep inside the loader.


def _type_name(value: object) -> str:
    names = {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
             list: "an array", dict: "a table"}  # fmt: skip
    return names.get(type(value), type(value).__name__)


def _wrong(where: str, expected: str, value: object) -> RobotDescriptionError:
    return RobotDescriptionError(
        f"{where}: expected {expected}, got {_type_name(value)} ({value!r}); fix the record"
    )


def _table(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _wrong(where, "a table", value)
    return value


def _number(value: Any, where: str) -> float:
    """A finite number (booleans are not numbers here)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _wrong(where, "a number", value)
    try:
        number = float(value)
    except OverflowError:  # an integer beyond float range
        number = math.inf
    if not math.isfinite(number):
        raise RobotDescriptionError(f"{where}: expected a finite number, got {value!r}")
    return number


def _boolean(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise _wrong(where, "true or false", value)
    return value


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value or "\x00" in value:
        raise _wrong(where, "a non-empty string (without NUL characters)", value)
    return value


def _strings(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list):
        raise _wrong(where, "an array of strings", value)
    return tuple(_string(v, f"{where}[{i}]") for i, v in enumerate(value))


def _self_collision(value: Any, where: str) -> dict[str, Any]:
    """The ``self_collision`` table, type-checked (SelfCollisionConfig checks ranges)."""
    sc = dict(_table(value, where))
    unknown = set(sc) - {f.name for f in fields(SelfCollisionConfig)}
    if unknown:
        raise RobotDescriptionError(f"{where}: unknown self_collision fields {sorted(unknown)}")
    for key in ("enabled", "cylinders_as_capsules", "meshes_as_convex_hulls"):
        if key in sc:
            sc[key] = _boolean(sc[key], f"{where}.{key}")
    for key in ("margin", "trigger"):
        if key in sc:
            sc[key] = _number(sc[key], f"{where}.{key}")
    pairs = sc.get("pairs", [])
    if not isinstance(pairs, list):
        raise _wrong(f"{where}.pairs", "an array of [link, link] pairs", pairs)
    for i, pair in enumerate(pairs):
        if not (isinstance(pair, list) and len(pair) == 2):
            raise _wrong(f"{where}.pairs[{i}]", "a pair of two link names", pair)
    sc["pairs"] = tuple(_strings(p, f"{where}.pairs[{i}]") for i, p in enumerate(pairs))
    return sc


def _rpy(value: Any, where: str) -> tuple[float, float, float]:
    if not (isinstance(value, list) and len(value) == 3):
        raise _wrong(where, "an array of three angles [roll, pitch, yaw] in rad", value)
    roll, pitch, yaw = (_number(v, f"{where}[{i}]") for i, v in enumerate(value))
    return roll, pitch, yaw


def parse_description(data: dict[str, Any], record_path: Path) -> RobotDescription:
    """Build a :class:`RobotDescription` from a parsed TOML table."""
    where = str(record_path)
    known = {
        "name", "urdf", "end_effectors", "joint_groups", "locked_joints", "ready_posture",
        "velocity_limits", "default_velocity_limit", "acceleration_limits",
        "default_acceleration_limit", "self_collision", "tracking_to_world", "motion_scale",
    }  # fmt: skip
    unknown = set(data) - known
    if unknown:
        raise RobotDescriptionError(
            f"{where}: unknown fields {sorted(unknown)}; known: {sorted(known)}"
        )
    urdf_spec = _string(_require(data, "urdf", where), f"{where}: urdf")
    urdf_path, share = _resolve_urdf(urdf_spec, record_path)
    if not urdf_path.is_file():
        raise RobotDescriptionError(f"{where}: URDF {urdf_path} does not exist")
    ee = _table(_require(data, "end_effectors", where), f"{where}: end_effectors")
    groups = _table(_require(data, "joint_groups", where), f"{where}: joint_groups")
    unknown_groups = sorted(set(groups) - set(JOINT_GROUPS))
    if unknown_groups:
        raise RobotDescriptionError(
            f"{where}: joint_groups has unknown groups {unknown_groups}; known: "
            f"{list(JOINT_GROUPS)}"
        )
    sc = _self_collision(data.get("self_collision", {}), f"{where}: self_collision")
    tracking = _table(data.get("tracking_to_world", {}), f"{where}: tracking_to_world")
    if set(tracking) - {"rpy"}:
        raise RobotDescriptionError(
            f"{where}: unknown tracking_to_world fields {sorted(set(tracking) - {'rpy'})}"
        )
    rpy = _rpy(tracking.get("rpy", [0.0, 0.0, 0.0]), f"{where}: tracking_to_world.rpy")
    frames = {
        side: _string(_require(ee, side.label, f"{where}: end_effectors"),
                      f"{where}: end_effectors.{side.label}")
        for side in SIDES
    }  # fmt: skip
    return RobotDescription(
        name=_string(_require(data, "name", where), f"{where}: name"),
        urdf_path=urdf_path,
        end_effector_frames=frames,
        joint_groups={
            g: _strings(groups.get(g, []), f"{where}: joint_groups.{g}") for g in JOINT_GROUPS
        },
        locked_joints=_float_map(data.get("locked_joints", {}), f"{where}: locked_joints"),
        ready_posture=_float_map(data.get("ready_posture", {}), f"{where}: ready_posture"),
        velocity_limits=_float_map(data.get("velocity_limits", {}), f"{where}: velocity_limits"),
        default_velocity_limit=_number(
            data.get("default_velocity_limit", 1.5), f"{where}: default_velocity_limit"
        ),
        acceleration_limits=_float_map(
            data.get("acceleration_limits", {}), f"{where}: acceleration_limits"
        ),
        default_acceleration_limit=_number(
            data.get("default_acceleration_limit", DEFAULT_ACCELERATION_LIMIT),
            f"{where}: default_acceleration_limit",
        ),
        self_collision=SelfCollisionConfig(**sc),
        R_world_tracking=rpy_to_matrix(*rpy),
        motion_scale=_number(data.get("motion_scale", 1.0), f"{where}: motion_scale"),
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
    if not os.path.lexists(path):
        raise RobotDescriptionError(f"robot record {path} does not exist")
    check_input_file(path, lambda problem: RobotDescriptionError(f"{path}: {problem}"), "record")
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise RobotDescriptionError(
            f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start}); "
            "save the record as UTF-8"
        ) from None
    except OSError as exc:
        raise RobotDescriptionError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise RobotDescriptionError(f"{path}: not valid TOML: {exc}") from exc
    return parse_description(data, path)
