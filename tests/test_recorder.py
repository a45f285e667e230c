"""Run recorder: per-tick flushed CSV rows, sidecar, and reading recordings back."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from qp_bimanual import __version__
from qp_bimanual.command import TIMED_STAGES, Command, TickDiagnostics
from qp_bimanual.errors import ConfigError, TrajectoryFileError
from qp_bimanual.geometry import axis_angle_to_matrix, make_pose, matrix_to_quat
from qp_bimanual.hands import SIDES, HandFrame, Side
from qp_bimanual.input import (
    REQUIRED_COLUMNS,
    HandTrajectory,
    ReplaySource,
    read_trajectory,
    write_trajectory,
)
from qp_bimanual.recorder import RunRecorder, meta_path_for, read_recording, recording_columns

JOINTS = ("waist", "l_shoulder", "l_elbow", "r_shoulder", "r_elbow")
META = {"robot": "test_bot", "dt": 0.01, "config": {"mode": "qp", "weights": [1.0, 2.5]}}


def random_pose(rng: np.random.Generator) -> np.ndarray:
    R = axis_angle_to_matrix(rng.normal(size=3), float(rng.uniform(-3.0, 3.0)))
    return make_pose(R, rng.normal(size=3))


def make_command(
    tick: int,
    rng: np.random.Generator,
    valid: tuple[bool, bool] = (True, True),
    label: str | None = "null",
    reason: str = "",
) -> Command:
    """A hand-built Command with random (but reproducible) content."""
    t = 0.01 * tick + 1.0 / 3.0
    position = rng.normal(size=(2, 3))
    quaternion = rng.normal(size=(2, 4))
    frame = HandFrame.from_poses(t - 0.002, position, quaternion, label)
    if not all(valid):
        frame = HandFrame(frame.t, frame.position, frame.quaternion, np.array(valid), label, reason)
    n = len(JOINTS)
    diagnostics = TickDiagnostics(
        tick=tick,
        qp_status="ok" if tick % 2 else "soft_fallback",
        qp_error="" if tick % 2 else "infeasible, see log",
        limit_violations=tick % 3,
        velocity_violations=tick % 2,
        invalid_hands=~np.array(valid),
        invalid_reason=reason,
        rejected_jumps=np.array([tick % 2 == 0, False]),
        timing_us={stage: float(rng.uniform(1.0, 100.0)) for stage in TIMED_STAGES},
        position_error_m=rng.uniform(0.0, 0.01, size=2),
        orientation_error_rad=rng.uniform(0.0, 0.1, size=2),
        action="fixed_offset" if tick % 2 else "null",
        mode="fixed_offset" if tick % 2 else None,
    )
    return Command(
        t=t,
        joint_names=JOINTS,
        q=rng.uniform(-2.0, 2.0, size=n),
        dq=rng.uniform(-1.0, 1.0, size=n),
        T_world_goal=np.stack([random_pose(rng) for _ in SIDES]),
        T_world_ee=np.stack([random_pose(rng) for _ in SIDES]),
        engaged=np.array([True, tick % 2 == 1]),
        hand_frame=frame,
        diagnostics=diagnostics,
    )


def commands(n: int = 6, seed: int = 0) -> list[Command]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        if k == 2:
            out.append(make_command(k, rng, (False, True), None, 'left: non-finite, "x"\nnext'))
        elif k == 4:
            out.append(make_command(k, rng, (False, False), "self_handover", "stale: 0.2 s"))
        else:
            out.append(make_command(k, rng, label="fixed_offset" if k % 2 else None))
    return out


def test_columns_start_with_the_trajectory_columns() -> None:
    """The header begins with exactly the SPEC section 9 columns, then the extras."""
    cols = recording_columns(JOINTS)
    assert cols[: len(REQUIRED_COLUMNS) + 1] == (*REQUIRED_COLUMNS, "label")
    for name in ("tick", "valid_left", "engaged_right", "goal_left_qw", "ee_right_x"):
        assert name in cols
    assert [c for c in cols if c.startswith("q_")] == [f"q_{j}" for j in JOINTS]
    assert [c for c in cols if c.startswith("us_")] == [f"us_{s}" for s in TIMED_STAGES]
    assert len(set(cols)) == len(cols)


def test_sidecar_is_written_at_open(tmp_path: Path) -> None:
    """The .meta.json sidecar exists as soon as the recorder opens, with run information."""
    path = tmp_path / "run.csv"
    with RunRecorder(path, JOINTS, META) as rec:
        meta = json.loads(rec.meta_path.read_text())
        assert rec.meta_path == tmp_path / "run.csv.meta.json"
        assert meta["robot"] == "test_bot" and meta["dt"] == 0.01
        assert meta["config"] == META["config"]
        assert meta["joint_names"] == list(JOINTS)
        assert meta["package_version"] == __version__
        assert "start_timestamp" in meta and meta["columns"][0] == "t"
    closed = json.loads((tmp_path / "run.csv.meta.json").read_text())
    assert closed["n_ticks"] == 0 and "end_timestamp" in closed


def test_rows_are_flushed_every_tick(tmp_path: Path) -> None:
    """While the recorder is open, every written tick is already readable from disk."""
    path = tmp_path / "run.csv"
    cmds = commands(5)
    with RunRecorder(path, JOINTS, META) as rec:
        assert len(path.read_text().splitlines()) == 1  # header only
        for k, cmd in enumerate(cmds, start=1):
            rec.write(cmd)
            assert len(path.read_text().splitlines()) == 1 + k
            traj = read_trajectory(path)
            assert len(traj) == k and traj.t[-1] == cmd.t
        assert rec.rows_written == 5


def test_recording_is_a_valid_trajectory_file(tmp_path: Path) -> None:
    """read_trajectory accepts a recording: tick times, hand poses bit-exact, NaN if invalid."""
    path = tmp_path / "run.csv"
    cmds = commands()
    with RunRecorder(path, JOINTS, META) as rec:
        for cmd in cmds:
            rec.write(cmd)
    traj = read_trajectory(path)
    assert traj.t.tolist() == [c.t for c in cmds]
    for i, cmd in enumerate(cmds):
        hf = cmd.hand_frame
        assert traj.labels[i] == (hf.label or "null")
        assert traj.valid[i].tolist() == hf.valid.tolist()
        for side in SIDES:
            if hf.valid[side]:
                assert traj.position[i, side].tolist() == hf.position[side].tolist()
                assert traj.quaternion[i, side].tolist() == hf.quaternion[side].tolist()
            else:
                assert np.isnan(traj.position[i, side]).all()


def test_read_recording_returns_what_was_written(tmp_path: Path) -> None:
    """read_recording gives back joints, goals, ee poses and diagnostics bit-exactly."""
    path = tmp_path / "run.csv"
    cmds = commands()
    with RunRecorder(path, JOINTS, META) as rec:
        for cmd in cmds:
            rec.write(cmd)
    r = read_recording(path)
    assert len(r) == len(cmds) and r.joint_names == JOINTS
    assert r.meta["robot"] == "test_bot" and r.meta["n_ticks"] == len(cmds)
    assert np.array_equal(r.q, np.stack([c.q for c in cmds]))
    assert np.array_equal(r.dq, np.stack([c.dq for c in cmds]))
    assert r.tick.tolist() == list(range(len(cmds)))
    for i, c in enumerate(cmds):
        d = c.diagnostics
        for side in SIDES:
            goal, ee = c.T_world_goal[side], c.T_world_ee[side]
            assert r.goal_position[i, side].tolist() == goal[:3, 3].tolist()
            assert r.goal_quaternion[i, side].tolist() == matrix_to_quat(goal[:3, :3]).tolist()
            assert r.ee_position[i, side].tolist() == ee[:3, 3].tolist()
            assert r.ee_quaternion[i, side].tolist() == matrix_to_quat(ee[:3, :3]).tolist()
        assert r.valid[i].tolist() == c.hand_frame.valid.tolist()
        assert r.engaged[i].tolist() == c.engaged.tolist()
        assert r.qp_status[i] == d.qp_status and r.qp_error[i] == d.qp_error
        assert r.limit_violations[i] == d.limit_violations
        assert r.velocity_violations[i] == d.velocity_violations
        assert r.position_error_m[i].tolist() == d.position_error_m.tolist()
        assert r.orientation_error_rad[i].tolist() == d.orientation_error_rad.tolist()
        assert r.rejected_jumps[i].tolist() == d.rejected_jumps.tolist()
        assert r.invalid_reason[i] == d.invalid_reason.replace("\n", " ")
        assert r.action[i] == d.action and r.mode[i] == (d.mode or "")
        for stage in TIMED_STAGES:
            assert r.timing_us[stage][i] == d.timing_us[stage]
        assert r.labels[i] == (c.hand_frame.label or "null")


def test_older_recordings_without_new_columns_still_read(tmp_path: Path) -> None:
    """A recording of an earlier version (no action/mode columns, no us_classify)
    reads, with the action defaulting to null and the mode to mimicry."""
    path = tmp_path / "run.csv"
    with RunRecorder(path, JOINTS, META) as rec:
        for cmd in commands():
            rec.write(cmd)
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    drop = {header.index(c) for c in ("action", "mode", "us_classify")}
    old = tmp_path / "old.csv"
    rows = [",".join(c for k, c in enumerate(line.split(",")) if k not in drop) for line in lines]
    # rows with quoted commas (the invalid reason) would split wrongly: keep them out
    old.write_text("\n".join(r for r in rows if '"' not in r) + "\n")
    meta_path_for(old).write_text(meta_path_for(path).read_text())
    r = read_recording(old)
    assert set(r.action) == {"null"} and set(r.mode) == {""}
    assert "classify" not in r.timing_us and "qp" in r.timing_us


def test_replaying_a_recording_reproduces_its_hand_frames(tmp_path: Path) -> None:
    """Replaying a recording's hand part at the tick times gives back the recorded frames."""
    path = tmp_path / "run.csv"
    cmds = commands(8, seed=5)
    with RunRecorder(path, JOINTS, META) as rec:
        for cmd in cmds:
            rec.write(cmd)
    src = ReplaySource(read_recording(path).hands)
    for cmd in cmds:
        frame = src.frame_at(cmd.t)
        assert frame.t == cmd.t
        assert frame.valid.tolist() == cmd.hand_frame.valid.tolist()
        for side in SIDES:
            if cmd.hand_frame.valid[side]:
                assert np.array_equal(frame.position[side], cmd.hand_frame.position[side])
                assert np.array_equal(frame.quaternion[side], cmd.hand_frame.quaternion[side])


def test_recorder_rejects_inconsistent_ticks(tmp_path: Path) -> None:
    """Non-increasing times, other joints, unknown labels and closed writes raise ConfigError."""
    rng = np.random.default_rng(2)
    path = tmp_path / "run.csv"
    first = make_command(3, rng)
    with RunRecorder(path, JOINTS, META) as rec:
        rec.write(first)
        with pytest.raises(ConfigError, match="not after the previous"):
            rec.write(make_command(3, rng))
        other = make_command(4, rng)
        with pytest.raises(ConfigError, match="differ from the recorder"):
            rec.write(Command(**{**_fields(other), "joint_names": ("a",) * len(JOINTS)}))
        with pytest.raises(ConfigError, match="label 'wave'"):
            rec.write(make_command(5, rng, label="wave"))
        assert rec.rows_written == 1
    with pytest.raises(ConfigError, match="not open"):
        rec.write(make_command(9, rng))
    assert len(read_trajectory(path)) == 1


def _fields(cmd: Command) -> dict:
    return {name: getattr(cmd, name) for name in Command.__dataclass_fields__}


@pytest.mark.parametrize(
    ("joints", "meta", "phrase"),
    [
        ((), {}, "at least one joint"),
        (("a", "a"), {}, "duplicate joint"),
        (JOINTS, {"joint_names": ["x"]}, "written by RunRecorder"),
    ],
)
def test_recorder_rejects_bad_configuration(
    tmp_path: Path, joints: tuple[str, ...], meta: dict, phrase: str
) -> None:
    """Empty or duplicate joint names and reserved meta keys raise ConfigError."""
    with pytest.raises(ConfigError, match=phrase):
        RunRecorder(tmp_path / "x.csv", joints, meta)


def test_read_recording_rejects_a_plain_trajectory(tmp_path: Path) -> None:
    """A hand-trajectory file that is not a recording is refused, naming missing columns."""
    path = tmp_path / "plain.csv"
    path.write_text(",".join(REQUIRED_COLUMNS) + "\n0," + ",".join(["0"] * 13) + ",1\n")
    with pytest.raises(TrajectoryFileError, match="plain.csv, row 1: not a recording"):
        read_recording(path)


def test_side_order_is_left_then_right() -> None:
    """Per-side recording columns follow SIDES order (left before right)."""
    cols = recording_columns(JOINTS)
    assert cols.index("goal_left_x") < cols.index("goal_right_x")
    assert Side.LEFT < Side.RIGHT


# ---------------------------------------------------------------- torn rows and kills


def _recorded(tmp_path: Path, n: int = 6) -> tuple[Path, list[Command]]:
    path = tmp_path / "run.csv"
    cmds = commands(n)
    with RunRecorder(path, JOINTS, META) as rec:
        for cmd in cmds:
            rec.write(cmd)
    return path, cmds


@pytest.mark.parametrize("keep", [0.3, 0.97, 0.999])
def test_torn_last_row_is_dropped_with_a_warning(tmp_path: Path, keep: float) -> None:
    """A last row cut anywhere (process killed mid-write: no line end) is dropped with a
    warning naming the file and row; every intact row reads back."""
    path, cmds = _recorded(tmp_path)
    text = path.read_text()
    last = text.rstrip("\n").rfind("\n") + 1
    path.write_text(text[: last + int((len(text) - 1 - last) * keep)])
    with pytest.warns(UserWarning, match=rf"run.csv, row {len(cmds) + 1}: torn last row"):
        r = read_recording(path)
    assert len(r) == len(cmds) - 1
    assert np.array_equal(r.q, np.stack([c.q for c in cmds[:-1]]))
    assert r.tick.tolist() == list(range(len(cmds) - 1))


def test_malformed_row_before_the_last_is_still_an_error(tmp_path: Path) -> None:
    """Only the last line may be torn: a short row in the middle is an error naming it."""
    path, _ = _recorded(tmp_path)
    lines = path.read_text().splitlines(keepends=True)
    lines[3] = lines[3][: len(lines[3]) // 2] + "\n"
    path.write_text("".join(lines))
    with pytest.raises(TrajectoryFileError, match="run.csv, row 4: row has"):
        read_recording(path)


# The driver counts controller ticks on an unbuffered side channel *before* the tick's
# row is written, so the count read after a kill is what the process had computed.
_KILL_DRIVER = """
import os, sys
from qp_bimanual.controller import SharedController
from qp_bimanual.cli import main
progress = os.open(sys.argv[1], os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
step, ticks = SharedController.step, [0]
def counted(self, *args, **kwargs):
    command = step(self, *args, **kwargs)
    ticks[0] += 1
    os.write(progress, b"%d\\n" % ticks[0])
    return command
SharedController.step = counted
sys.exit(main(sys.argv[2:]))
"""


def _start_logged_replay(tmp_path: Path) -> tuple[subprocess.Popen, Path, Path]:
    """A real ``replay --headless --log`` of 60 s of still hands (6001 ticks), running."""
    n = 6001
    traj = HandTrajectory.from_arrays(
        np.arange(n) * 0.01,
        np.tile([[0.35, 0.2, 1.0], [0.35, -0.2, 1.0]], (n, 1, 1)),
        np.tile([0.0, 0.0, 0.0, 1.0], (n, 2, 1)),
    )
    source, log, progress = tmp_path / "in.csv", tmp_path / "run.csv", tmp_path / "ticks"
    write_trajectory(source, traj)
    argv = ["replay", str(source), "--headless", "--log", str(log), "--classifier", "oracle"]
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILL_DRIVER, str(progress), *argv],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    return proc, log, progress


def _ticks_reported(progress: Path) -> int:
    lines = progress.read_text().split() if progress.exists() else []
    return int(lines[-1]) if lines else 0


def _wait_for_ticks(proc: subprocess.Popen, progress: Path, ticks: int) -> None:
    deadline = time.monotonic() + 120.0
    while _ticks_reported(progress) < ticks:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "the replay did not start ticking"
        time.sleep(0.02)


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_killed_run_leaves_a_recording_with_at_most_one_tick_lost(
    tmp_path: Path, sig: signal.Signals
) -> None:
    """A replay killed mid-run: the recording reads back (a torn last row at most, with
    a warning) and holds every tick the process had computed but at most one. SIGTERM
    unwinds cleanly: exit 143 and a sidecar with the tick count and end time."""
    proc, log, progress = _start_logged_replay(tmp_path)
    try:
        _wait_for_ticks(proc, progress, 200)
        proc.send_signal(sig)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    computed = _ticks_reported(progress)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a torn last row is allowed (and announced)
        recording = read_recording(log)
    assert computed - 1 <= len(recording) <= computed
    assert recording.tick.tolist() == list(range(len(recording)))
    meta = json.loads(meta_path_for(log).read_text())
    if sig == signal.SIGTERM:
        assert proc.returncode == 128 + signal.SIGTERM
        assert meta["n_ticks"] == len(recording) and "end_timestamp" in meta
    else:
        assert proc.returncode == -signal.SIGKILL
        assert "n_ticks" not in meta  # written at open only: the process never closed it
