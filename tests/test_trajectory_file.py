"""Hand-trajectory file format (SPEC section 9): parsing, errors, round trips."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.errors import TrajectoryFileError
from qp_bimanual.hands import SIDES, HandFrame, Side
from qp_bimanual.input import REQUIRED_COLUMNS, HandTrajectory, read_trajectory, write_trajectory

HEADER = ",".join(REQUIRED_COLUMNS)
LEFT = "0.35,0.2,1.0,0,0,0,1"
RIGHT = "0.35,-0.2,1.0,0,0,0,1"


def row(t: float | str, left: str = LEFT, right: str = RIGHT, *extra: str) -> str:
    return ",".join([str(t), left, right, *extra])


def write_text(tmp_path: Path, text: str, name: str = "traj.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def bits(a: np.ndarray) -> np.ndarray:
    """The float64 bit patterns of ``a`` (exact comparison, NaN == NaN)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def assert_same_trajectory(a: HandTrajectory, b: HandTrajectory) -> None:
    assert np.array_equal(bits(a.t), bits(b.t))
    assert np.array_equal(bits(a.position), bits(b.position))
    assert np.array_equal(bits(a.quaternion), bits(b.quaternion))
    assert np.array_equal(a.valid, b.valid)
    assert a.labels == b.labels


# --------------------------------------------------------------------------------------
# Well-formed files


def test_reads_valid_csv_with_labels(tmp_path: Path) -> None:
    """A valid labelled CSV yields the expected arrays, shapes and labels."""
    text = "\n".join(
        [HEADER + ",label", row(0.0, LEFT, RIGHT, "null"), row(0.5, LEFT, RIGHT, "self_handover")]
    )
    traj = read_trajectory(write_text(tmp_path, text + "\n"))
    assert len(traj) == 2
    assert traj.t.tolist() == [0.0, 0.5]
    assert traj.position.shape == (2, 2, 3) and traj.quaternion.shape == (2, 2, 4)
    assert traj.position[1, Side.RIGHT].tolist() == [0.35, -0.2, 1.0]
    assert traj.valid.all()
    assert traj.labels == ("null", "self_handover")
    assert traj.path == tmp_path / "traj.csv"


def test_frame_is_a_hand_frame(tmp_path: Path) -> None:
    """frame(i) returns sample i as a HandFrame with its time, poses and label."""
    text = "\n".join([HEADER + ",label", row(0.25, LEFT, RIGHT, "fixed_offset")])
    frame = read_trajectory(write_text(tmp_path, text)).frame(0)
    assert isinstance(frame, HandFrame)
    assert frame.t == 0.25 and frame.label == "fixed_offset" and frame.all_valid
    assert frame.position[Side.LEFT].tolist() == [0.35, 0.2, 1.0]
    assert frame.invalid_reason == ""


def test_label_column_is_optional(tmp_path: Path) -> None:
    """Without a label column labels is None; an empty label cell reads as None."""
    assert read_trajectory(write_text(tmp_path, f"{HEADER}\n{row(0)}\n")).labels is None
    text = f"{HEADER},label\n{row(0, LEFT, RIGHT, '')}\n{row(1, LEFT, RIGHT, 'null')}\n"
    assert read_trajectory(write_text(tmp_path, text)).labels == (None, "null")


def test_extra_columns_and_column_order_are_ignored(tmp_path: Path) -> None:
    """Extra columns are ignored and columns may appear in any order."""
    cols = list(REQUIRED_COLUMNS)
    reordered = ["extra", *reversed(cols), "note"]
    values = dict(zip(cols, row(1.5).split(","), strict=True))
    line = ",".join(["7", *(values[c] for c in reversed(cols)), "hello"])
    traj = read_trajectory(write_text(tmp_path, ",".join(reordered) + "\n" + line + "\n"))
    ref = read_trajectory(write_text(tmp_path, f"{HEADER}\n{row(1.5)}\n", "ref.csv"))
    assert_same_trajectory(
        traj, HandTrajectory(ref.t, ref.position, ref.quaternion, ref.valid, None, traj.path)
    )


def test_quaternions_are_normalised(tmp_path: Path) -> None:
    """A non-unit quaternion is normalised on read."""
    traj = read_trajectory(write_text(tmp_path, f"{HEADER}\n{row(0, '0,0,0,0,0,2,2')}\n"))
    assert np.allclose(traj.quaternion[0, Side.LEFT], [0, 0, 1 / math.sqrt(2), 1 / math.sqrt(2)])
    assert traj.valid[0].all()


@pytest.mark.parametrize(
    ("left", "right", "valid", "reason"),
    [
        ("nan,0.2,1,0,0,0,1", RIGHT, [False, True], "left: non-finite value"),
        (LEFT, "0.3,-0.2,1,0,0,0,inf", [True, False], "right: non-finite value"),
        ("0.3,0.2,1,0,0,0,0", RIGHT, [False, True], "left: zero quaternion"),
        ("-inf,0,0,0,0,0,1", "0,0,NaN,0,0,0,1", [False, False], "right: non-finite value"),
        (LEFT, "0,0,0,Infinity,0,0,1", [True, False], "right: non-finite value"),
    ],
)
def test_bad_samples_are_kept_and_marked_invalid_per_hand(
    tmp_path: Path, left: str, right: str, valid: list[bool], reason: str
) -> None:
    """NaN/Inf values and zero quaternions invalidate only that hand; the row is kept."""
    text = "\n".join([HEADER, row(0.0), row(0.1, left, right), row(0.2)])
    traj = read_trajectory(write_text(tmp_path, text))
    assert len(traj) == 3
    assert traj.valid[1].tolist() == valid
    assert traj.valid[0].all() and traj.valid[2].all()
    frame = traj.frame(1)
    assert frame.valid.tolist() == valid and reason in frame.invalid_reason
    expected = HandFrame.from_poses(0.1, traj.position[1], traj.quaternion[1])
    assert expected.valid.tolist() == valid


# --------------------------------------------------------------------------------------
# Malformed CSV files: file name, row (= line number) and problem in the message


MALFORMED_CSV = [
    pytest.param(
        ",".join(c for c in REQUIRED_COLUMNS if c not in ("left_qw", "right_x"))
        + "\n0,1,2,3,4,5,6,7,8,9,10,11,12\n",
        1,
        "missing required column(s): left_qw, right_x",
        id="missing-columns",
    ),
    pytest.param(f"{HEADER},left_x\n{row(0)},1\n", 1, "duplicate column 'left_x'", id="duplicate"),
    pytest.param(
        f"{HEADER}\n{row(0)}\n{row(1, LEFT, '0.3,abc,1,0,0,0,1')}\n",
        3,
        "non-numeric value 'abc' in column 'right_y'",
        id="non-numeric",
    ),
    pytest.param(
        f"{HEADER}\n{row(0, '0.3,,1,0,0,0,1')}\n", 2, "empty value in column 'left_y'", id="empty"
    ),
    pytest.param(
        f"{HEADER}\n{row(0)}\n{row(1)}\n{row(2)[:-2]}\n",
        4,
        "row has 14 fields but the header has 15",
        id="too-few-fields",
    ),
    pytest.param(
        f"{HEADER}\n{row(0)},9\n", 2, "row has 16 fields but the header has 15", id="too-many"
    ),
    pytest.param(
        f"{HEADER}\n{row(0.5)}\n{row(0.5)}\n",
        3,
        "time 0.5 s is not after the previous sample's 0.5 s",
        id="repeated-time",
    ),
    pytest.param(
        f"{HEADER}\n{row(0)}\n{row(2.0)}\n{row(1.0)}\n",
        4,
        "time 1.0 s is not after the previous sample's 2.0 s",
        id="decreasing-time",
    ),
    pytest.param(f"{HEADER}\n{row('nan')}\n", 2, "time t is not finite (nan)", id="nan-time"),
    pytest.param(
        f"{HEADER}\n{row(0)}\n{row('inf')}\n", 3, "time t is not finite (inf)", id="inf-time"
    ),
    pytest.param(
        f"{HEADER},label\n{row(0, LEFT, RIGHT, 'null')}\n{row(1, LEFT, RIGHT, 'grab')}\n",
        3,
        "unknown label 'grab' (valid labels: " + ", ".join(ACTION_LABELS) + ")",
        id="unknown-label",
    ),
    pytest.param(
        f"{HEADER}\n{row(0)}\n\n\n{row(1, 'x,0,0,0,0,0,1')}\n",
        5,
        "non-numeric value 'x' in column 'left_x'",
        id="row-is-line-number-after-blank-lines",
    ),
    pytest.param(
        f"extra,{HEADER}\n" + '"a\nb",' + row(0) + "\n" + "c," + row(0) + "\n",
        4,
        "time 0.0 s is not after",
        id="row-is-line-number-with-multiline-field",
    ),
]


@pytest.mark.parametrize(("text", "row_number", "phrase"), MALFORMED_CSV)
def test_malformed_csv_is_rejected_with_file_row_and_problem(
    tmp_path: Path, text: str, row_number: int, phrase: str
) -> None:
    """Each kind of malformed CSV raises TrajectoryFileError naming file, line and problem."""
    path = write_text(tmp_path, text, "bad_input.csv")
    with pytest.raises(TrajectoryFileError) as info:
        read_trajectory(path)
    message = str(info.value)
    assert "bad_input.csv" in message
    assert f"row {row_number}:" in message
    assert phrase in message
    assert info.value.row == row_number


@pytest.mark.parametrize(
    ("name", "text", "phrase"),
    [
        ("absent.csv", None, "file not found"),
        ("empty.csv", "", "file is empty"),
        ("header_only.csv", HEADER + "\n", "no data rows"),
        ("blank_rows.csv", HEADER + "\n\n\n", "no data rows"),
        ("data.txt", HEADER + "\n" + row(0), "unsupported file type '.txt'"),
        ("binary.csv", b"\xff\xfe\x00garbage", "not a UTF-8 text file"),
    ],
)
def test_file_level_problems_are_rejected(
    tmp_path: Path, name: str, text: str | bytes | None, phrase: str
) -> None:
    """Missing, empty, header-only, binary and wrongly-typed files raise with the file name."""
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    elif text is not None:
        path.write_text(text)
    with pytest.raises(TrajectoryFileError) as info:
        read_trajectory(path)
    assert name in str(info.value) and phrase in str(info.value)


# --------------------------------------------------------------------------------------
# NPZ


def npz_arrays(n: int = 3) -> dict[str, np.ndarray]:
    t = np.arange(n) * 0.1
    arrays: dict[str, np.ndarray] = {"t": t}
    for side in SIDES:
        y = 0.2 if side == Side.LEFT else -0.2
        arrays[f"{side.label}_pos"] = np.tile([0.35, y, 1.0], (n, 1))
        arrays[f"{side.label}_quat"] = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    arrays["label"] = np.array(["null"] * n)
    return arrays


def _without(d: dict[str, np.ndarray], key: str) -> dict[str, np.ndarray]:
    return {k: v for k, v in d.items() if k != key}


MALFORMED_NPZ = [
    pytest.param(
        _without(npz_arrays(), "left_quat"), None, "missing array(s): left_quat", id="missing"
    ),
    pytest.param(
        {**npz_arrays(), "right_pos": np.zeros((3, 2))},
        None,
        "array 'right_pos' has shape (3, 2), expected (N, 3)",
        id="shape",
    ),
    pytest.param(
        {**npz_arrays(), "t": np.zeros((3, 1))}, None, "array 't' has shape (3, 1)", id="t-shape"
    ),
    pytest.param(
        {**npz_arrays(), "left_pos": np.zeros((2, 3))},
        None,
        "array 'left_pos' has 2 rows but 't' has 3",
        id="length",
    ),
    pytest.param(
        {**npz_arrays(), "label": np.array(["null", "null"])},
        None,
        "array 'label' has shape (2,), expected (3,)",
        id="label-length",
    ),
    pytest.param(
        {**npz_arrays(), "t": np.array(["a", "b", "c"])},
        None,
        "array 't' has non-numeric dtype",
        id="dtype",
    ),
    pytest.param(
        {**npz_arrays(), "t": np.array([0.0, 0.2, 0.1])},
        3,
        "time 0.1 s is not after the previous sample's 0.2 s",
        id="time",
    ),
    pytest.param(
        {**npz_arrays(), "t": np.array([0.0, np.nan, 0.1])}, 2, "time t is not finite", id="nan-t"
    ),
    pytest.param(
        {**npz_arrays(), "label": np.array(["null", "wave", "null"])},
        2,
        "unknown label 'wave'",
        id="label",
    ),
    pytest.param({**npz_arrays(0)}, None, "no samples", id="empty"),
]


@pytest.mark.parametrize(("arrays", "row_number", "phrase"), MALFORMED_NPZ)
def test_malformed_npz_is_rejected_with_file_and_problem(
    tmp_path: Path, arrays: dict[str, np.ndarray], row_number: int | None, phrase: str
) -> None:
    """Each kind of malformed NPZ raises TrajectoryFileError naming file, sample and problem."""
    path = tmp_path / "bad_arrays.npz"
    np.savez(path, **arrays)
    with pytest.raises(TrajectoryFileError) as info:
        read_trajectory(path)
    assert "bad_arrays.npz" in str(info.value) and phrase in str(info.value)
    assert info.value.row == row_number


def test_corrupt_npz_is_rejected(tmp_path: Path) -> None:
    """A file with the .npz suffix that is not a zip archive raises TrajectoryFileError."""
    path = tmp_path / "corrupt.npz"
    path.write_bytes(b"not a zip")
    with pytest.raises(TrajectoryFileError, match="corrupt.npz.*not a readable .npz"):
        read_trajectory(path)


def test_object_label_array_is_rejected(tmp_path: Path) -> None:
    """An object-dtype label array (needs pickle) is refused, not unpickled."""
    path = tmp_path / "pickled.npz"
    np.savez(path, **{**npz_arrays(), "label": np.array(["null", None, "null"], dtype=object)})
    with pytest.raises(TrajectoryFileError, match=r"pickled.npz: holds an object \(pickled\)"):
        read_trajectory(path)


def test_csv_and_npz_are_equivalent(tmp_path: Path) -> None:
    """The same samples as CSV and as NPZ read to identical trajectories."""
    arrays = npz_arrays(4)
    arrays["left_pos"][2, 1] = np.nan
    arrays["right_quat"][3] = 0.0
    arrays["right_quat"][1] = [0.0, 0.0, 3.0, 4.0]
    arrays["label"] = np.array(["null", "self_handover", "fixed_offset", "null"])
    np.savez(tmp_path / "a.npz", **arrays)
    lines = [HEADER + ",label"]
    for i in range(4):
        cells = [repr(float(arrays["t"][i]))]
        for side in SIDES:
            for kind in ("pos", "quat"):
                cells += [repr(float(v)) for v in arrays[f"{side.label}_{kind}"][i]]
        lines.append(",".join([*cells, str(arrays["label"][i])]))
    write_text(tmp_path, "\n".join(lines) + "\n", "a.csv")
    from_npz, from_csv = read_trajectory(tmp_path / "a.npz"), read_trajectory(tmp_path / "a.csv")
    assert_same_trajectory(from_npz, from_csv)
    assert from_csv.valid.tolist() == [[True, True], [True, True], [False, True], [True, False]]
    assert from_csv.quaternion[1, Side.RIGHT].tolist() == [0.0, 0.0, 0.6, 0.8]


# --------------------------------------------------------------------------------------
# Round trips

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
special = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, 1e300])


@st.composite
def trajectories(draw: st.DrawFn) -> HandTrajectory:
    n = draw(st.integers(1, 12))
    t0 = draw(st.floats(-100.0, 100.0, allow_nan=False))
    steps = draw(st.lists(st.floats(1e-6, 10.0), min_size=n, max_size=n))
    t = t0 + np.cumsum(steps)
    if np.any(np.diff(t) <= 0):  # pragma: no cover - cumsum of >= 1e-6 steps is increasing
        t = t0 + np.arange(n)
    values = st.one_of(finite, finite, finite, special)
    position = np.array(draw(st.lists(values, min_size=n * 6, max_size=n * 6))).reshape(n, 2, 3)
    quaternion = np.array(draw(st.lists(values, min_size=n * 8, max_size=n * 8))).reshape(n, 2, 4)
    if draw(st.booleans()):
        quaternion[draw(st.integers(0, n - 1)), draw(st.integers(0, 1))] = 0.0
    labels = draw(
        st.none() | st.lists(st.sampled_from((*ACTION_LABELS, None)), min_size=n, max_size=n)
    )
    return HandTrajectory.from_arrays(t, position, quaternion, labels)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(traj=trajectories())
def test_write_read_round_trip_is_bit_exact(traj: HandTrajectory) -> None:
    """write_trajectory → read_trajectory reproduces every array bit-for-bit (CSV and NPZ)."""
    with tempfile.TemporaryDirectory() as d:
        for name in ("rt.csv", "rt.npz"):
            path = Path(d) / name
            write_trajectory(path, traj)
            back = read_trajectory(path)
            assert_same_trajectory(back, traj)
            write_trajectory(path, back)
            assert_same_trajectory(read_trajectory(path), traj)


def test_from_arrays_validates_like_a_file() -> None:
    """HandTrajectory.from_arrays rejects non-increasing times and unknown labels."""
    pos, quat = np.zeros((2, 2, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (2, 2, 1))
    with pytest.raises(TrajectoryFileError, match="row 2: time 0.0 s is not after"):
        HandTrajectory.from_arrays([0.0, 0.0], pos, quat)
    with pytest.raises(TrajectoryFileError, match="unknown label 'x'"):
        HandTrajectory.from_arrays([0.0, 1.0], pos, quat, ["null", "x"])
    with pytest.raises(ValueError, match="valid has shape"):
        HandTrajectory(np.zeros(2), pos, quat, np.ones((3, 2), dtype=bool))
