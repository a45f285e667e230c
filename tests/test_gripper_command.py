"""The operator's gripper command (SPEC §9 ``left_grip`` / ``right_grip``): read and
written by the trajectory files, passed through by the controller (held over dropouts
and unknown values, open on an arm that is not controlled) and recorded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import REST_HANDS, hand_frame

from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.errors import TrajectoryFileError
from qp_bimanual.hands import HandFrame
from qp_bimanual.input import REQUIRED_COLUMNS, HandTrajectory, read_trajectory, write_trajectory

HEADER = ",".join(REQUIRED_COLUMNS)
POSES = "0.35,0.2,1.0,0,0,0,1,0.35,-0.2,1.0,0,0,0,1"


def _trajectory(n: int = 5, grip: np.ndarray | None = None) -> HandTrajectory:
    t = 0.01 * np.arange(n)
    position = np.broadcast_to(REST_HANDS, (n, 2, 3))
    quaternion = np.broadcast_to([0.0, 0.0, 0.0, 1.0], (n, 2, 4))
    return HandTrajectory.from_arrays(t, position, quaternion, grip=grip)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_grip_round_trips_and_absent_means_open(tmp_path: Path, suffix: str) -> None:
    grip = np.array([[0.0, 1.0], [0.25, 0.5], [1.0, 0.0], [0.5, 0.75], [0.125, 0.0]])
    path = tmp_path / f"g{suffix}"
    write_trajectory(path, _trajectory(grip=grip))
    back = read_trajectory(path)
    np.testing.assert_array_equal(back.grip, grip)
    np.testing.assert_array_equal(back.frame(1).grip, grip[1])
    write_trajectory(path, _trajectory())
    plain = read_trajectory(path)
    assert plain.grip is None and plain.frame(0).grip is None


def test_a_file_with_one_grip_column_reads_the_other_hand_as_open(tmp_path: Path) -> None:
    path = tmp_path / "one.csv"
    path.write_text(f"{HEADER},right_grip\n0.0,{POSES},0.5\n0.1,{POSES},1\n")
    grip = read_trajectory(path).grip
    np.testing.assert_array_equal(grip, [[0.0, 0.5], [0.0, 1.0]])


@pytest.mark.parametrize(
    ("cell", "problem"),
    [
        ("1.5", "right_grip 1.5 is not a gripper command in [0, 1]"),
        ("-0.1", "right_grip -0.1 is not a gripper command in [0, 1]"),
        ("nan", "right_grip nan is not a gripper command in [0, 1]"),
        ("closed", "non-numeric value 'closed' in column 'right_grip'"),
        ("", "empty value in column 'right_grip'"),
    ],
)
def test_a_bad_grip_value_is_an_error_naming_column_row_and_range(
    tmp_path: Path, cell: str, problem: str
) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(f"{HEADER},left_grip,right_grip\n0.0,{POSES},0,0\n0.1,{POSES},0,{cell}\n")
    with pytest.raises(TrajectoryFileError, match="row 3") as info:
        read_trajectory(path)
    assert problem in str(info.value)


def test_npz_grip_of_the_wrong_shape_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.npz"
    write_trajectory(path, _trajectory(grip=np.zeros((5, 2))))
    arrays = dict(np.load(path))
    arrays["left_grip"] = np.zeros(4)
    np.savez(path, **arrays)
    with pytest.raises(TrajectoryFileError, match=r"'left_grip' has shape \(4,\)"):
        read_trajectory(path)


def _frame(t: float, grip, valid: bool = True) -> HandFrame:
    frame = hand_frame(t, REST_HANDS)
    frame = HandFrame.from_poses(t, frame.position, frame.quaternion, grip=grip)
    return frame if valid else frame.invalidated("test dropout")


def test_the_controller_passes_the_trigger_through_and_holds_it_over_dropouts(
    default_robot,
) -> None:
    controller = SharedController(default_robot)
    assert np.array_equal(controller.step(_frame(0.0, None)).grip, [0.0, 0.0])
    assert np.array_equal(controller.step(_frame(0.01, [0.3, 1.0])).grip, [0.3, 1.0])
    # a lost hand or an unknown value keeps the gripper as it was: no dropped object
    assert np.array_equal(controller.step(_frame(0.02, [0.0, 0.0], valid=False)).grip, [0.3, 1.0])
    assert np.array_equal(controller.step(_frame(0.03, [np.nan, 0.0])).grip, [0.3, 0.0])
    # a trigger cannot close a gripper beyond closed
    assert np.array_equal(controller.step(_frame(0.04, [7.0, -2.0])).grip, [1.0, 0.0])
    controller.reset()
    assert np.array_equal(controller.step(_frame(0.05, None)).grip, [0.0, 0.0])


def test_an_arm_that_is_not_controlled_keeps_its_gripper_open(default_robot) -> None:
    controller = SharedController(default_robot, ControllerConfig(arms=("right",)))
    assert np.array_equal(controller.step(_frame(0.0, [1.0, 1.0])).grip, [0.0, 1.0])


def test_a_recording_keeps_the_gripper_commands(default_robot, tmp_path: Path) -> None:
    from qp_bimanual.recorder import RunRecorder, read_recording

    controller = SharedController(default_robot)
    path = tmp_path / "run.csv"
    grips = [[0.0, 0.0], [0.5, 1.0], [1.0, 1.0]]
    with RunRecorder(path, controller.robot.joint_names) as recorder:
        for k, g in enumerate(grips):
            recorder.write(controller.step(_frame(0.01 * k, g)))
    recording = read_recording(path)
    np.testing.assert_array_equal(recording.grip, grips)
    np.testing.assert_array_equal(read_trajectory(path).grip, grips)


def test_a_grip_that_is_not_two_numbers_is_a_clear_error() -> None:
    from qp_bimanual.errors import ConfigError

    frame = hand_frame(0.0, REST_HANDS)
    for bad in ([0.5], [0.1, 0.2, 0.3], ["open", "closed"]):
        with pytest.raises(ConfigError, match="grip must be two gripper commands"):
            HandFrame.from_poses(0.0, frame.position, frame.quaternion, grip=bad)
