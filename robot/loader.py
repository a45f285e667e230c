"""Turn a :class:`RobotDescription` into a kinematic model (placo ``RobotWrapper``).

Loading does three things beyond parsing the URDF:

1. locked joints are rewritten as ``fixed`` joints (their value folded into the joint
   origin), so the model, the QP and the forward kinematics only carry controlled DoFs;
2. every name in the record is checked against the URDF (frames, joints, links), and an
   unknown name fails with the list of valid ones;
3. velocity limits are set explicitly (URDFs often carry none or absurd ones), and the
   self-collision pair list of the record replaces "all pairs" (placo's default).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qp_bimanual.errors import RobotDescriptionError
from qp_bimanual.geometry import axis_angle_to_matrix, matrix_to_rpy, rpy_to_matrix
from qp_bimanual.guards import check_input_file, parse_float
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.robot.description import RobotDescription, SelfCollisionConfig, load_description

ACTUATED_TYPES = ("revolute", "continuous", "prismatic")
# Floating-base joint that placo always adds: 7 entries in q, 6 in v.
_FBASE_NQ, _FBASE_NV = 7, 6


def _floats(text: str | None, n: int = 3) -> np.ndarray:
    """``n`` numbers of a URDF attribute (``"0 0 1"``; absent: zeros), strictly parsed."""
    if text is None:
        return np.zeros(n)
    try:
        values = np.array([parse_float(x) for x in text.split()])
    except ValueError:
        values = np.zeros(0)
    if values.shape != (n,):
        raise RobotDescriptionError(
            f"URDF attribute {text!r}: expected {n} numbers in decimal notation"
        )
    return values


def lock_joints(urdf_text: str, locked: dict[str, float], urdf_name: str = "URDF") -> str:
    """Return URDF text with each joint of ``locked`` made ``fixed`` at its value.

    A revolute joint at angle θ about axis a becomes a fixed joint whose origin rotation
    is R_origin · Rot(a, θ); a prismatic one at d gets p_origin + R_origin · a · d.
    Mimic tags on locked joints are dropped (their leader no longer moves them).
    """
    root = ET.fromstring(urdf_text)
    joints = {j.get("name"): j for j in root.findall("joint")}
    unknown = sorted(set(locked) - set(joints))
    if unknown:
        raise RobotDescriptionError(
            f"locked_joints names unknown joints {unknown}; joints of {urdf_name}: {sorted(joints)}"
        )
    for name, value in locked.items():
        joint = joints[name]
        jtype = joint.get("type")
        if jtype not in ACTUATED_TYPES:
            continue  # already fixed (or floating/planar, which we do not lock)
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        xyz = _floats(origin.get("xyz"))
        R = rpy_to_matrix(*_floats(origin.get("rpy")))
        axis_el = joint.find("axis")
        axis = _floats(axis_el.get("xyz")) if axis_el is not None else np.array([1.0, 0.0, 0.0])
        if jtype == "prismatic":
            xyz = xyz + R @ (axis / np.linalg.norm(axis)) * value
        else:
            R = R @ axis_angle_to_matrix(axis, value)
        origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
        origin.set("rpy", " ".join(repr(float(v)) for v in matrix_to_rpy(R)))
        joint.set("type", "fixed")
        for tag in ("axis", "limit", "mimic", "dynamics", "safety_controller", "calibration"):
            for el in joint.findall(tag):
                joint.remove(el)
    # Joints that mimic a locked joint must be locked too, or they would follow nothing
    # (fixed joints with a stray mimic tag, as in TALOS's grippers, do not move anyway).
    for joint in root.findall("joint"):
        mimic = joint.find("mimic")
        if (
            mimic is not None
            and joint.get("type") in ACTUATED_TYPES
            and mimic.get("joint") in locked
            and joint.get("name") not in locked
        ):
            raise RobotDescriptionError(
                f"joint {joint.get('name')!r} mimics locked joint {mimic.get('joint')!r}: "
                "lock it too"
            )
    return ET.tostring(root, encoding="unicode")


def urdf_joint_table(urdf_text: str) -> dict[str, dict]:
    """name → {type, parent, child} for every joint of a URDF."""
    root = ET.fromstring(urdf_text)
    out = {}
    for j in root.findall("joint"):
        parent, child = j.find("parent"), j.find("child")
        out[j.get("name")] = {
            "type": j.get("type"),
            "parent": parent.get("link") if parent is not None else None,
            "child": child.get("link") if child is not None else None,
        }
    return out


@dataclass
class LoadedRobot:
    """A robot ready for a backend: model, names, limits and index maps.

    Arrays over controlled joints follow ``joint_names`` (waist, left arm, right arm).
    ``q_index[i]`` / ``v_index[i]`` locate joint i in placo's ``state.q`` / velocity
    vector (after the 7/6 floating-base entries).
    """

    description: RobotDescription
    wrapper: object  # placo.RobotWrapper
    urdf_text: str
    joint_names: tuple[str, ...]
    q_index: np.ndarray
    v_index: np.ndarray
    q_lower: np.ndarray  # [rad]
    q_upper: np.ndarray  # [rad]
    v_max: np.ndarray  # [rad/s]
    a_max: np.ndarray  # [rad/s²]
    q_ready: np.ndarray  # [rad]
    arm_slices: dict[Side, np.ndarray]

    @property
    def name(self) -> str:
        return self.description.name

    @property
    def q_cols(self) -> slice | np.ndarray:
        """``q_index`` as a slice when contiguous (cheaper than fancy indexing)."""
        return _as_slice(self.q_index)

    @property
    def v_cols(self) -> slice | np.ndarray:
        """``v_index`` as a slice when contiguous (cheaper than fancy indexing)."""
        return _as_slice(self.v_index)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def ee_frame(self, side: Side) -> str:
        return self.description.end_effector_frames[side]

    def set_q(self, q: np.ndarray) -> None:
        """Write controlled joint positions into the model and update its kinematics."""
        state_q = self.wrapper.state.q
        state_q[self.q_index] = q
        self.wrapper.state.q = state_q
        self.wrapper.update_kinematics()

    def get_q(self) -> np.ndarray:
        return np.asarray(self.wrapper.state.q)[self.q_index].copy()

    def T_world_ee(self, side: Side) -> np.ndarray:
        """Current pose (4x4) of the ``side`` end effector in the robot world."""
        return np.array(self.wrapper.get_T_world_frame(self.ee_frame(side)))

    def collision_links(self) -> set[str]:
        """Links (frames) that carry at least one collision geometry."""
        model = self.wrapper.model
        return {
            model.frames[g.parentFrame].name for g in self.wrapper.collision_model.geometryObjects
        }

    def min_pair_distances(self) -> dict[tuple[str, str], float]:
        """Signed distance (m) per checked pair of links at the current posture."""
        model = self.wrapper.model
        cm = self.wrapper.collision_model
        out: dict[tuple[str, str], float] = {}
        for d in self.wrapper.distances():
            a = model.frames[cm.geometryObjects[d.objA].parentFrame].name
            b = model.frames[cm.geometryObjects[d.objB].parentFrame].name
            key = (a, b)
            out[key] = min(out.get(key, math.inf), float(d.min_distance))
        return out


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return index


@contextlib.contextmanager
def _native_output_captured() -> Iterator[list[str]]:
    """Capture what C++ code prints on file descriptors 1 and 2 (Python's own streams are
    flushed first). Yields a list that holds the captured text once the block exits."""
    captured: list[str] = []
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as sink:
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield captured
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            captured.append(sink.read().decode(errors="replace"))


def _simplify_collision_geometry(wrapper: object, config: SelfCollisionConfig) -> None:
    """Cylinders → capsules and meshes → convex hulls, as the record asks (in place).

    Both are conservative (a capsule contains its cylinder, a hull its mesh) and turn
    distance queries into cheap analytic or GJK calls: TALOS' 37 pairs go from ~14 ms on
    raw meshes to ~75 µs on hulls (measured on this project's 2-core machine).
    """
    import coal

    for obj in wrapper.collision_model.geometryObjects:
        geometry = obj.geometry
        if config.cylinders_as_capsules and isinstance(geometry, coal.Cylinder):
            obj.geometry = coal.Capsule(geometry.radius, 2.0 * geometry.halfLength)
        elif config.meshes_as_convex_hulls and isinstance(geometry, coal.BVHModelBase):
            geometry.buildConvexHull(True, "Qt")
            obj.geometry = geometry.convex


def _check_frames(description: RobotDescription, frame_names: list[str]) -> None:
    for side in SIDES:
        frame = description.end_effector_frames[side]
        if frame not in frame_names:
            raise RobotDescriptionError(
                f"{description.name}: end-effector frame {frame!r} ({side.label}) is not in "
                f"{description.urdf_path.name}; frames: {sorted(set(frame_names))}"
            )


def _install_pairs(
    wrapper: object, pairs: tuple[tuple[str, str], ...], links: set[str], name: str
) -> None:
    bad = sorted({link for pair in pairs for link in pair} - links)
    if bad:
        raise RobotDescriptionError(
            f"{name}: self_collision.pairs names links without collision geometry or unknown: "
            f"{bad}; links with collision geometry: {sorted(links)}"
        )
    # placo reads pair lists from a JSON file of [link_a, link_b] entries.
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump([list(p) for p in pairs], f)
        tmp = f.name
    try:
        wrapper.load_collision_pairs(tmp)
    finally:
        os.unlink(tmp)


def load_robot(name_or_description: str | Path | RobotDescription) -> LoadedRobot:
    """Load a robot by bundled name, record path or description; validate everything."""
    import placo  # heavy; imported here so that parsing records stays cheap

    description = (
        name_or_description
        if isinstance(name_or_description, RobotDescription)
        else load_description(name_or_description)
    )
    if description.ros_package_path is not None:
        # example-robot-data URDFs use package:// mesh paths.
        paths = os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)
        if str(description.ros_package_path) not in paths:
            os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join(
                [str(description.ros_package_path), *filter(None, paths)]
            )
    urdf = check_input_file(
        description.urdf_path,
        lambda problem: RobotDescriptionError(f"{description.name}: URDF {problem}"),
        f"URDF file ({description.urdf_path})",
    )
    try:
        raw = urdf.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotDescriptionError(
            f"{description.name}: URDF {urdf} cannot be read as UTF-8 text ({exc})"
        ) from None
    try:
        table = urdf_joint_table(raw)
    except ET.ParseError as exc:
        raise RobotDescriptionError(f"{description.urdf_path}: not valid XML: {exc}") from exc
    actuated = {n for n, j in table.items() if j["type"] in ACTUATED_TYPES}
    controlled = description.controlled_joints
    unknown = sorted(set(controlled) - actuated)
    if unknown:
        raise RobotDescriptionError(
            f"{description.name}: joint_groups name joints that are not actuated joints of "
            f"{description.urdf_path.name}: {unknown}; actuated joints: {sorted(actuated)}"
        )
    loose = sorted(actuated - set(controlled) - set(description.locked_joints))
    if loose:
        raise RobotDescriptionError(
            f"{description.name}: actuated joints neither controlled nor locked: {loose}; "
            "add them to joint_groups or locked_joints"
        )
    for mapping, what in (
        (description.ready_posture, "ready_posture"),
        (description.velocity_limits, "velocity_limits"),
        (description.acceleration_limits, "acceleration_limits"),
    ):
        bad = sorted(set(mapping) - set(controlled))
        if bad:
            raise RobotDescriptionError(
                f"{description.name}: {what} names joints that are not controlled: {bad}; "
                f"controlled joints: {list(controlled)}"
            )
    urdf_text = lock_joints(raw, description.locked_joints, description.urdf_path.name)
    # placo checks *all* geometry pairs at load and prints each contact (adjacent links
    # of mesh robots always touch); the record's pair list replaces them below.
    failure: Exception | None = None
    with _native_output_captured() as native_output:
        try:
            wrapper = placo.RobotWrapper(str(description.urdf_path), 0, urdf_text)
        except Exception as exc:  # placo raises RuntimeError on bad URDFs
            failure = exc
    if failure is not None:
        raise RobotDescriptionError(
            f"{description.name}: placo could not load {description.urdf_path}: {failure}\n"
            f"{native_output[0][-2000:]}"
        ) from failure
    _check_frames(description, list(wrapper.frame_names()))

    _simplify_collision_geometry(wrapper, description.self_collision)

    model = wrapper.model
    q_index = np.array([model.idx_qs[model.getJointId(j)] for j in controlled])
    v_index = np.array([model.idx_vs[model.getJointId(j)] for j in controlled])
    q_lower = np.array(model.lowerPositionLimit)[q_index]
    q_upper = np.array(model.upperPositionLimit)[q_index]
    for j, lo, hi in zip(controlled, q_lower, q_upper):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise RobotDescriptionError(
                f"{description.name}: joint {j!r} has no finite position limits [{lo}, {hi}]"
            )
    v_max = np.array(
        [description.velocity_limits.get(j, description.default_velocity_limit) for j in controlled]
    )
    for j, v in zip(controlled, v_max):
        wrapper.set_velocity_limit(j, float(v))
    a_max = np.array(
        [
            description.acceleration_limits.get(j, description.default_acceleration_limit)
            for j in controlled
        ]
    )
    q_ready = np.array([description.ready_posture.get(j, 0.0) for j in controlled])
    outside = [
        f"{j}={q:.3f} not in [{lo:.3f}, {hi:.3f}]"
        for j, q, lo, hi in zip(controlled, q_ready, q_lower, q_upper)
        if not lo <= q <= hi
    ]
    if outside:
        raise RobotDescriptionError(
            f"{description.name}: ready posture outside joint limits: {outside}"
        )

    offsets = {g: 0 for g in ("waist", "left_arm", "right_arm")}
    start = 0
    for g in offsets:
        offsets[g] = start
        start += len(description.joint_groups[g])
    arm_slices = {
        side: np.arange(
            offsets[f"{side.label}_arm"],
            offsets[f"{side.label}_arm"] + len(description.arm_joints(side)),
        )
        for side in SIDES
    }
    robot = LoadedRobot(
        description=description,
        wrapper=wrapper,
        urdf_text=urdf_text,
        joint_names=controlled,
        q_index=q_index,
        v_index=v_index,
        q_lower=q_lower,
        q_upper=q_upper,
        v_max=v_max,
        a_max=a_max,
        q_ready=q_ready,
        arm_slices=arm_slices,
    )
    _install_pairs(
        wrapper, description.self_collision.pairs, robot.collision_links(), description.name
    )
    robot.set_q(q_ready)
    return robot
