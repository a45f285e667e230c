"""The robot layer: bundled records, the qpb-torso URDF, record validation and locking."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from qp_bimanual.errors import RobotDescriptionError
from qp_bimanual.hands import SIDES
from qp_bimanual.robot import LoadedRobot, available_robots, load_robot
from qp_bimanual.robot.collision_pairs import (
    build_parser,
    candidate_pairs,
    joint_separation,
    link_bodies,
    options,
    recorded_command,
)
from qp_bimanual.robot.description import DESCRIPTIONS_DIR
from qp_bimanual.robot.loader import lock_joints, urdf_joint_table

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROBOT_DIR = DESCRIPTIONS_DIR.parent
QPB_URDF = ROBOT_DIR / "qpb_torso" / "qpb_torso.urdf"
GENERATOR = ROBOT_DIR / "qpb_torso" / "build_urdf.py"

EXPECTED_DOFS = {"qpb-torso": 15, "baxter": 14, "talos": 15}
BUNDLED = tuple(EXPECTED_DOFS)


@pytest.fixture(scope="module", params=BUNDLED)
def robot(request: pytest.FixtureRequest) -> LoadedRobot:
    return load_robot(request.param)


@pytest.fixture(scope="module")
def qpb() -> LoadedRobot:
    return load_robot("qpb-torso")


# ---------------------------------------------------------------- bundled records
def test_bundled_robots_are_listed() -> None:
    """qpb-torso, baxter and talos are bundled records."""
    assert set(BUNDLED) <= set(available_robots())


def test_robot_loads_with_end_effector_frames(robot: LoadedRobot) -> None:
    """Each bundled robot loads and both of its end-effector frames exist in the model."""
    frames = set(robot.wrapper.frame_names())
    for side in SIDES:
        assert robot.ee_frame(side) in frames
        T = robot.T_world_ee(side)
        assert np.all(np.isfinite(T))


def test_controlled_dof_count(robot: LoadedRobot) -> None:
    """Each robot controls the expected number of DoFs, 7 per arm, and nothing else moves."""
    assert robot.n_joints == EXPECTED_DOFS[robot.name]
    for side in SIDES:
        assert len(robot.arm_slices[side]) == 7
    # Locked joints are gone from the model: only the floating base and controlled joints.
    assert robot.wrapper.model.nq == 7 + robot.n_joints


def test_ready_posture_inside_limits(robot: LoadedRobot) -> None:
    """The ready posture is strictly inside the joint limits (>= 0.05 rad margin)."""
    margin = np.minimum(robot.q_ready - robot.q_lower, robot.q_upper - robot.q_ready)
    assert np.all(margin >= 0.05), dict(zip(robot.joint_names, margin.round(3), strict=True))


def test_ready_posture_collision_free(robot: LoadedRobot) -> None:
    """At the ready posture every listed pair is farther apart than the margin."""
    robot.set_q(robot.q_ready)
    distances = robot.min_pair_distances()
    assert len(distances) == len(robot.description.self_collision.pairs)
    margin = robot.description.self_collision.margin
    close = {p: d for p, d in distances.items() if d <= margin}
    assert not close


def test_ready_hands_in_front_and_apart(robot: LoadedRobot) -> None:
    """At the ready posture both hands are in front of the robot, mirrored, 0.2-0.45 m apart."""
    robot.set_q(robot.q_ready)
    p = {side: robot.T_world_ee(side)[:3, 3] for side in SIDES}
    left, right = p[SIDES[0]], p[SIDES[1]]
    assert left[0] > 0.3 and right[0] > 0.3
    assert 0.2 <= left[1] - right[1] <= 0.45
    assert left[1] == pytest.approx(-right[1], abs=1e-6)  # symmetric postures
    assert left[2] == pytest.approx(right[2], abs=1e-6)


def test_velocity_limits_finite_positive(robot: LoadedRobot) -> None:
    """Velocity limits of every controlled joint are finite, positive and below 10 rad/s."""
    assert robot.v_max.shape == (robot.n_joints,)
    assert np.all(np.isfinite(robot.v_max))
    assert np.all(robot.v_max > 0)
    assert np.all(robot.v_max < 10)


def test_pairs_exclude_adjacent_and_same_body(robot: LoadedRobot) -> None:
    """No listed pair is within one body or between bodies one joint apart (adjacent)."""
    bodies = link_bodies(robot)
    for a, b in robot.description.self_collision.pairs:
        assert bodies[a] != bodies[b], (a, b)
        assert joint_separation(robot, bodies[a], bodies[b]) > 1, (a, b)


def test_pairs_not_in_contact_at_ready(robot: LoadedRobot) -> None:
    """No listed pair is closer than the trigger distance at the ready posture."""
    robot.set_q(robot.q_ready)
    trigger = robot.description.self_collision.trigger
    close = {p: d for p, d in robot.min_pair_distances().items() if d < trigger}
    assert not close


def test_pairs_are_the_recorded_tool_output(robot: LoadedRobot) -> None:
    """The pair list is exactly what the collision_pairs command recorded above it computes."""
    text = robot.description.source.read_text()
    argv = recorded_command(text)
    assert argv is not None, "the record does not say how its pairs were generated"
    args = build_parser().parse_args(argv)
    assert args.robot == robot.name
    pairs = candidate_pairs(robot, **options(args))
    assert pairs == [tuple(p) for p in robot.description.self_collision.pairs]


def test_pairs_have_no_duplicates(robot: LoadedRobot) -> None:
    """The pair list has no duplicate (in either order)."""
    pairs = robot.description.self_collision.pairs
    assert len({frozenset(p) for p in pairs}) == len(pairs)


# ---------------------------------------------------------------- qpb-torso specifics
def _generator():
    if not GENERATOR.is_file():
        pytest.skip("build_urdf.py is not installed (non-editable install)")
    spec = importlib.util.spec_from_file_location("qpb_build_urdf", GENERATOR)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_shipped_urdf_equals_generator_output() -> None:
    """The shipped qpb_torso.urdf is exactly what build_urdf.py generates."""
    assert QPB_URDF.read_text() == _generator().urdf_text()


def test_qpb_record_velocity_limits_match_urdf(qpb: LoadedRobot) -> None:
    """qpb-torso's record velocity limits equal the URDF <limit velocity> values."""
    urdf = _generator()
    table = {j.name: j.limit for j in urdf.build().joints if j.limit is not None}
    assert set(table) == set(qpb.joint_names)
    for name, v in zip(qpb.joint_names, qpb.v_max, strict=True):
        assert v == pytest.approx(table[name][2])


def test_qpb_arms_are_mirror_images(qpb: LoadedRobot) -> None:
    """Equal joint values on both qpb-torso arms give mirror-image palm poses (y → -y)."""
    rng = np.random.default_rng(3)
    left, right = (qpb.arm_slices[s] for s in SIDES)
    M = np.diag([1.0, -1.0, 1.0])
    for _ in range(5):
        q = qpb.q_ready.copy()
        q[0] = 0.0  # the waist yaw would break the symmetry
        q[left] = rng.uniform(qpb.q_lower[left], qpb.q_upper[left])
        q[right] = q[left]
        qpb.set_q(q)
        TL, TR = (qpb.T_world_ee(s) for s in SIDES)
        np.testing.assert_allclose(TR[:3, 3], M @ TL[:3, 3], atol=1e-9)
        # Mirrored frame, made right-handed again by flipping its y axis.
        np.testing.assert_allclose(TR[:3, :3], M @ TL[:3, :3] @ M, atol=1e-9)
    qpb.set_q(qpb.q_ready)


def test_qpb_proportions(qpb: LoadedRobot) -> None:
    """qpb-torso: shoulders 0.40-0.45 m apart at 1.2-1.4 m, arm 0.30 + 0.28 m, elbow one-way."""
    q = np.zeros(qpb.n_joints)
    qpb.set_q(q)
    w = qpb.wrapper
    sl, sr = (
        np.array(w.get_T_world_frame(f"{s}_shoulder_pitch_link"))[:3, 3] for s in ("left", "right")
    )
    assert 0.40 <= sl[1] - sr[1] <= 0.45
    assert 1.2 <= sl[2] <= 1.4
    elbow = np.array(w.get_T_world_frame("left_forearm"))[:3, 3]
    wrist = np.array(w.get_T_world_frame("left_hand"))[:3, 3]
    assert np.linalg.norm(elbow - sl) == pytest.approx(0.30)
    assert np.linalg.norm(wrist - elbow) == pytest.approx(0.28)
    for side in ("left", "right"):
        i = qpb.joint_names.index(f"{side}_elbow")
        assert qpb.q_lower[i] < -2.0 and qpb.q_upper[i] == 0.0
    qpb.set_q(qpb.q_ready)


def test_qpb_self_collision_enabled_with_capsules(qpb: LoadedRobot) -> None:
    """qpb-torso enables self-collision, loads cylinders as capsules and has <= 40 pairs."""
    import coal

    sc = qpb.description.self_collision
    assert sc.enabled and sc.cylinders_as_capsules
    assert 0 < len(sc.pairs) <= 40
    kinds = {type(g.geometry) for g in qpb.wrapper.collision_model.geometryObjects}
    assert coal.Cylinder not in kinds and coal.Capsule in kinds


def test_qpb_ready_far_from_singularities(qpb: LoadedRobot) -> None:
    """qpb-torso's ready posture is far from the elbow, shoulder and wrist singularities."""
    q = dict(zip(qpb.joint_names, qpb.q_ready, strict=True))
    for side in ("left", "right"):
        assert q[f"{side}_elbow"] < -1.0
        assert abs(abs(q[f"{side}_shoulder_roll"]) - math.pi / 2) > 1.0
        assert abs(abs(q[f"{side}_wrist_pitch"]) - math.pi / 2) > 1.0
    qpb.set_q(qpb.q_ready)
    for side in SIDES:
        J = np.array(qpb.wrapper.frame_jacobian(qpb.ee_frame(side), "local"))
        Ja = J[:, 6 + qpb.arm_slices[side]]  # the arm's own columns
        assert np.linalg.svd(Ja, compute_uv=False)[-1] > 0.05


# ---------------------------------------------------------------- record validation
def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def _write_record(path: Path, data: dict) -> Path:
    """Minimal TOML writer (top-level scalars, then one level of tables)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f'"{kk}" = {_toml_value(vv)}' for kk, vv in v.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def _qpb_record() -> dict:
    data = tomllib.loads((DESCRIPTIONS_DIR / "qpb-torso.toml").read_text())
    data["urdf"] = str(QPB_URDF)  # absolute: the record lives in tmp_path
    return data


def _fails_with(tmp_path: Path, data: dict, *needles: str) -> str:
    record = _write_record(tmp_path / "robot.toml", data)
    with pytest.raises(RobotDescriptionError) as info:
        load_robot(record)
    message = str(info.value)
    for needle in needles:
        assert needle in message, message
    return message


def test_temporary_record_loads(tmp_path: Path) -> None:
    """A copy of the qpb-torso record written to tmp_path (absolute URDF path) loads."""
    robot = load_robot(_write_record(tmp_path / "robot.toml", _qpb_record()))
    assert robot.n_joints == 15


def test_unknown_end_effector_frame_lists_frames(tmp_path: Path) -> None:
    """An unknown end-effector frame fails with RobotDescriptionError listing valid frames."""
    data = _qpb_record()
    data["end_effectors"]["left"] = "left_plam"
    _fails_with(tmp_path, data, "left_plam", "left_palm", "right_palm")


def test_unknown_group_joint_lists_joints(tmp_path: Path) -> None:
    """An unknown joint in a joint group fails, listing the actuated joints."""
    data = _qpb_record()
    data["joint_groups"]["left_arm"][3] = "left_elbow_pitch"
    _fails_with(tmp_path, data, "left_elbow_pitch", "left_elbow'", "waist_yaw")


def test_unknown_locked_joint_lists_joints(tmp_path: Path) -> None:
    """An unknown locked joint fails, listing the URDF's joints."""
    data = _qpb_record()
    data["locked_joints"] = {"neck_yaw": 0.0}
    _fails_with(tmp_path, data, "neck_yaw", "waist_yaw", "left_palm_fixed")


def test_unknown_collision_link_lists_links(tmp_path: Path) -> None:
    """A pair naming an unknown (or geometry-less) link fails, listing collision links."""
    data = _qpb_record()
    data["self_collision"]["pairs"] = [["left_hand", "right_hand"], ["left_palm", "torso"]]
    _fails_with(tmp_path, data, "left_palm", "left_forearm", "torso")


def test_loose_actuated_joint_fails(tmp_path: Path) -> None:
    """An actuated joint neither controlled nor locked fails, naming it."""
    data = _qpb_record()
    data["joint_groups"]["waist"] = []
    data["ready_posture"].pop("waist_yaw")
    data["velocity_limits"].pop("waist_yaw")
    _fails_with(tmp_path, data, "waist_yaw", "neither controlled nor locked")


def test_bad_velocity_limit_fails(tmp_path: Path) -> None:
    """A zero velocity limit in a record fails."""
    data = _qpb_record()
    data["velocity_limits"]["left_elbow"] = 0.0
    _fails_with(tmp_path, data, "left_elbow")


# ---------------------------------------------------------------- joint locking
@pytest.mark.parametrize(
    ("joint", "value"),
    [
        ("waist_yaw", 0.4),
        ("right_shoulder_roll", 0.7),
        ("left_elbow", -1.2),
        ("right_wrist_yaw", -2.0),
    ],
)
def test_lock_joint_preserves_forward_kinematics(
    tmp_path: Path, qpb: LoadedRobot, joint: str, value: float
) -> None:
    """A joint locked at v gives the same palm poses as the unlocked model at q_joint = v."""
    data = _qpb_record()
    for group, joints in data["joint_groups"].items():
        data["joint_groups"][group] = [j for j in joints if j != joint]
    data["locked_joints"] = {joint: value}
    for table in ("ready_posture", "velocity_limits"):
        data[table].pop(joint, None)
    locked = load_robot(_write_record(tmp_path / "locked.toml", data))
    assert joint not in locked.joint_names
    assert locked.n_joints == qpb.n_joints - 1

    rng = np.random.default_rng(7)
    for _ in range(3):
        q = rng.uniform(qpb.q_lower, qpb.q_upper)
        q[qpb.joint_names.index(joint)] = value
        qpb.set_q(q)
        locked.set_q(np.array([q[qpb.joint_names.index(j)] for j in locked.joint_names]))
        for side in SIDES:
            np.testing.assert_allclose(locked.T_world_ee(side), qpb.T_world_ee(side), atol=1e-9)
    qpb.set_q(qpb.q_ready)


def test_lock_joints_prismatic_and_unaligned_axes() -> None:
    """lock_joints folds revolute (any axis, rotated origin) and prismatic values exactly."""
    import pinocchio as pin

    urdf = """<robot name="t">
      <link name="a"/><link name="b"/><link name="c"/><link name="d"/>
      <joint name="slide" type="prismatic"><parent link="a"/><child link="b"/>
        <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.5 1.1"/><axis xyz="0 2 1"/>
        <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
      <joint name="turn" type="revolute"><parent link="b"/><child link="c"/>
        <origin xyz="0.2 0 0.1" rpy="-0.7 0.2 0.4"/><axis xyz="1 -1 0.5"/>
        <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
      <joint name="tip" type="fixed"><parent link="c"/><child link="d"/>
        <origin xyz="0.05 0.1 -0.3" rpy="0 0 0"/></joint>
    </robot>"""
    full = pin.buildModelFromXML(urdf)
    values = {"slide": 0.37, "turn": -1.3}
    q = np.array([values[full.names[i]] for i in range(1, full.njoints)])
    data = full.createData()
    pin.framesForwardKinematics(full, data, q)
    expected = data.oMf[full.getFrameId("d")]

    locked_text = lock_joints(urdf, values)
    assert {j["type"] for j in urdf_joint_table(locked_text).values()} == {"fixed"}
    locked = pin.buildModelFromXML(locked_text)
    assert locked.nq == 0
    data = locked.createData()
    pin.framesForwardKinematics(locked, data, np.zeros(0))
    got = data.oMf[locked.getFrameId("d")]
    np.testing.assert_allclose(got.homogeneous, expected.homogeneous, atol=1e-9)
