"""Run recordings: one CSV row per control tick, plus a JSON sidecar.

The first columns are exactly the SPEC section 9 hand-trajectory columns (``t`` = tick
time, the tick's hand poses, ``nan`` for an invalid hand, ``label`` = the frame's label or
``null``, ``left_grip`` / ``right_grip`` = the tick's gripper commands), so a recording is
itself a valid hand-trajectory file that replays to the same gripper commands. Then, in
this order:
``tick``; ``valid_<side>``, ``engaged_<side>`` (0/1); goal poses ``goal_<side>_<field>``
and reached poses ``ee_<side>_<field>`` (robot world, m and quaternion x, y, z, w);
``q_<joint>`` (rad) and ``dq_<joint>`` (rad/s); diagnostics ``qp_status``, ``qp_error``,
``limit_violations``, ``velocity_violations``, ``pos_err_<side>_m``,
``ori_err_<side>_rad``, ``rejected_jump_<side>`` (0/1), ``invalid_reason``; ``action``
(the action the tick used) and ``mode`` (the engaged assistance mode, ``""`` for
mimicry); ``us_<stage>`` (µs) per :data:`TIMED_STAGES`. Reading tolerates recordings of
earlier versions without ``action``, ``mode``, the grip or some ``us_<stage>`` columns.

Floats are written with ``repr`` (bit-exact round trip). Each row is flushed to the OS
as soon as it is written (one ``write`` system call per tick), so a process killed at any
moment (even SIGKILL) loses at most the tick being written; ``fsync=True`` also survives a
power loss. A last row cut short (no line end) is dropped by :func:`read_recording` with a
warning naming the row. ``<path>.meta.json`` (strict JSON: ``null`` for NaN) is written at
open and rewritten atomically at close (also on SIGTERM or Ctrl-C, which unwind through
the command line's ``finally``) with the tick count ``n_ticks``, the last tick time
``end_t`` [s] and the wall-clock ``end_timestamp``.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from qp_bimanual import __version__
from qp_bimanual.actions import ACTION_LABELS, NULL_LABEL
from qp_bimanual.command import TIMED_STAGES, Command
from qp_bimanual.errors import ConfigError, TrajectoryFileError
from qp_bimanual.geometry import matrix_to_quat
from qp_bimanual.guards import check_input_file, json_text
from qp_bimanual.hands import SIDES
from qp_bimanual.input.trajectory_file import (
    GRIP_COLUMNS,
    LABEL_COLUMN,
    REQUIRED_COLUMNS,
    HandTrajectory,
    complete_lines,
    pose_columns,
    read_trajectory,
)

_NAN7 = [math.nan] * 7
_VALID_LABELS = frozenset(ACTION_LABELS)
_RESERVED_META = ("joint_names", "columns", "package_version", "start_timestamp")
_TEXT_COLUMNS = ("label", "qp_status", "qp_error", "invalid_reason", "action", "mode")
_OPTIONAL_TEXT = {"action": NULL_LABEL, "mode": ""}  # absent in older recordings: default


def meta_path_for(path: str | os.PathLike[str]) -> Path:
    """The sidecar of recording ``path``: ``<path>.meta.json``."""
    return Path(f"{os.fspath(path)}.meta.json")


def recording_columns(joint_names: Sequence[str]) -> tuple[str, ...]:
    """The header of a recording of ``joint_names`` (see the module docstring)."""
    cols: list[str] = [*REQUIRED_COLUMNS, LABEL_COLUMN, *GRIP_COLUMNS, "tick"]
    cols += [f"valid_{side.label}" for side in SIDES]
    cols += [f"engaged_{side.label}" for side in SIDES]
    cols += [*pose_columns("goal_"), *pose_columns("ee_")]
    cols += [f"q_{j}" for j in joint_names] + [f"dq_{j}" for j in joint_names]
    cols += ["qp_status", "qp_error", "limit_violations", "velocity_violations"]
    cols += [f"pos_err_{side.label}_m" for side in SIDES]
    cols += [f"ori_err_{side.label}_rad" for side in SIDES]
    cols += [f"rejected_jump_{side.label}" for side in SIDES]
    cols += ["invalid_reason", "action", "mode"]
    cols += [f"us_{stage}" for stage in TIMED_STAGES]
    return tuple(cols)


def _json_default(obj: Any) -> Any:
    """JSON fallback for the sidecar: arrays/scalars, paths, dataclasses, else str."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    return str(obj)


def _one_line(text: str) -> str:
    """Newlines replaced by spaces, so one tick is one line of the file."""
    return text.replace("\r\n", " ").replace("\n", " ").replace("\r", " ")


def _pose_cells(T: np.ndarray) -> list[float]:
    """Position (m) and quaternion (x, y, z, w) of a 4x4 pose; NaN if not finite."""
    if not np.all(np.isfinite(T)):
        return _NAN7
    return T[:3, 3].tolist() + matrix_to_quat(T[:3, :3]).tolist()


def _count_rows(path: Path) -> int:
    """Complete data rows of a recording (lines after the header; rows never hold a
    line break, see ``_one_line``)."""
    lines = 0
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            lines += chunk.count(b"\n")
    return max(lines - 1, 0)


def _write_json_atomic(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(json_text(data, default=_json_default) + "\n")
    os.replace(tmp, path)


class RunRecorder:
    """Writes each tick's :class:`Command` as one flushed CSV row.

    Use as a context manager (``with RunRecorder(path, names, meta) as rec:
    rec.write(cmd)``) or call :meth:`open` / :meth:`close`. ``meta`` is free-form
    run information (recommended keys: ``robot``, ``dt`` in s, ``config``) copied into
    the sidecar together with the joint names, columns, package version and start time.
    ``fsync`` also forces each row to disk (survives power loss; slower).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        joint_names: Sequence[str],
        meta: Mapping[str, Any] | None = None,
        *,
        fsync: bool = False,
    ) -> None:
        self.path = Path(path)
        self.joint_names = tuple(str(j) for j in joint_names)
        if not self.joint_names:
            raise ConfigError("RunRecorder needs at least one joint name")
        if len(set(self.joint_names)) != len(self.joint_names):
            raise ConfigError(f"duplicate joint names in {self.joint_names}")
        meta = dict(meta or {})
        clash = [k for k in _RESERVED_META if k in meta]
        if clash:
            raise ConfigError(f"meta keys {clash} are written by RunRecorder itself")
        self.meta = meta
        self.columns = recording_columns(self.joint_names)
        self.fsync = bool(fsync)
        self.meta_path = meta_path_for(self.path)
        self.rows_written = 0
        self._file: Any = None
        self._writer: Any = None
        self._last_t = -math.inf
        self._sidecar: dict[str, Any] = {}
        # tick time of a write in progress: a signal (SIGTERM -> SystemExit) can stop a
        # write between the row reaching the file and the count; close() recounts then
        self._writing_t: float | None = None

    # -- lifecycle -----------------------------------------------------------------

    def open(self) -> RunRecorder:
        """Create the CSV (header) and the sidecar; returns ``self``."""
        if self._file is not None:
            raise ConfigError(f"recorder for {self.path} is already open")
        now = _dt.datetime.now(_dt.timezone.utc)
        self._sidecar = {
            **self.meta,
            "joint_names": list(self.joint_names),
            "columns": list(self.columns),
            "package_version": __version__,
            "start_timestamp": now.isoformat(),
        }
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _write_json_atomic(self.meta_path, self._sidecar)
        self._file = open(self.path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(self.columns)
        self._flush()
        return self

    def close(self) -> None:
        """Close the CSV and record the row count and end time in the sidecar."""
        if self._file is None:
            return
        try:
            self._file.close()
        finally:
            self._file = None
            self._writer = None
            self._record_end()

    def _record_end(self) -> None:
        if self._writing_t is not None:  # stopped mid-write: count what reached the file
            rows = _count_rows(self.path)
            if rows > self.rows_written:
                self.rows_written, self._last_t = rows, self._writing_t
            self._writing_t = None
        self._sidecar["n_ticks"] = self.rows_written
        self._sidecar["end_t"] = self._last_t if self.rows_written else None
        self._sidecar["end_timestamp"] = _dt.datetime.now(_dt.timezone.utc).isoformat()
        _write_json_atomic(self.meta_path, self._sidecar)

    def __enter__(self) -> RunRecorder:
        return self.open() if self._file is None else self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._file is not None

    # -- rows ------------------------------------------------------------------------

    def row_cells(self, command: Command) -> list[str]:
        """The CSV cells of ``command`` (validated; does not write)."""
        if tuple(command.joint_names) != self.joint_names:
            raise ConfigError(
                f"command joints {tuple(command.joint_names)} differ from the recorder's "
                f"{self.joint_names}"
            )
        n = len(self.joint_names)
        q, dq = np.asarray(command.q, dtype=float), np.asarray(command.dq, dtype=float)
        if q.shape != (n,) or dq.shape != (n,):
            raise ConfigError(f"command q/dq have shapes {q.shape}/{dq.shape}, expected ({n},)")
        t = float(command.t)
        if not math.isfinite(t) or t <= self._last_t:
            raise ConfigError(
                f"tick time {t!r} s is not finite or not after the previous {self._last_t!r} s "
                "(a recording must be a valid hand-trajectory file)"
            )
        hf = command.hand_frame
        label = NULL_LABEL if hf.label is None else hf.label
        if label not in _VALID_LABELS:
            raise ConfigError(f"label {label!r} is not one of {', '.join(ACTION_LABELS)}")
        d = command.diagnostics
        floats: list[float] = [t]
        for side in SIDES:
            if hf.valid[side]:
                floats += hf.position[side].tolist() + hf.quaternion[side].tolist()
            else:
                floats += _NAN7
        cells = [repr(v) for v in floats]
        cells.append(label)
        grip = np.zeros(2) if command.grip is None else command.grip
        cells += [repr(float(g)) for g in grip]
        cells.append(str(int(d.tick)))
        cells += [str(int(bool(hf.valid[side]))) for side in SIDES]
        cells += [str(int(bool(command.engaged[side]))) for side in SIDES]
        poses: list[float] = []
        for T in (command.T_world_goal, command.T_world_ee):
            for side in SIDES:
                poses += _pose_cells(np.asarray(T[side], dtype=float))
        poses += q.tolist() + dq.tolist()
        cells += [repr(v) for v in poses]
        cells += [d.qp_status, _one_line(d.qp_error)]
        cells += [str(int(d.limit_violations)), str(int(d.velocity_violations))]
        errs = np.asarray(d.position_error_m, dtype=float).tolist()
        errs += np.asarray(d.orientation_error_rad, dtype=float).tolist()
        cells += [repr(v) for v in errs]
        cells += [str(int(bool(d.rejected_jumps[side]))) for side in SIDES]
        cells.append(_one_line(d.invalid_reason))
        cells += [d.action, d.mode or ""]
        cells += [repr(float(d.timing_us.get(stage, math.nan))) for stage in TIMED_STAGES]
        return cells

    def write(self, command: Command) -> None:
        """Append ``command`` as one row and flush it to the OS (and disk if ``fsync``)."""
        if self._writer is None:
            raise ConfigError(f"recorder for {self.path} is not open (use it in a with block)")
        cells = self.row_cells(command)
        self._writing_t = float(command.t)
        self._writer.writerow(cells)
        self._flush()
        self._last_t = self._writing_t
        self.rows_written += 1
        self._writing_t = None

    def _flush(self) -> None:
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())


# --------------------------------------------------------------------------------------
# Reading


@dataclass(frozen=True)
class Recording:
    """A recording read back as arrays (N ticks, n joints, row ``Side`` on axis 1).

    ``hands`` is the hand trajectory part (what :func:`read_trajectory` sees);
    positions in m, quaternions (x, y, z, w), angles in rad, timings in µs.
    """

    path: Path
    meta: dict[str, Any]
    joint_names: tuple[str, ...]
    t: np.ndarray  # (N,) s
    tick: np.ndarray  # (N,) int
    hands: HandTrajectory
    labels: tuple[str, ...]
    grip: np.ndarray  # (N, 2) gripper commands, 0 open .. 1 closed
    valid: np.ndarray  # (N, 2) bool
    engaged: np.ndarray  # (N, 2) bool
    goal_position: np.ndarray  # (N, 2, 3)
    goal_quaternion: np.ndarray  # (N, 2, 4)
    ee_position: np.ndarray  # (N, 2, 3)
    ee_quaternion: np.ndarray  # (N, 2, 4)
    q: np.ndarray  # (N, n) rad
    dq: np.ndarray  # (N, n) rad/s
    qp_status: tuple[str, ...]
    qp_error: tuple[str, ...]
    limit_violations: np.ndarray  # (N,) int
    velocity_violations: np.ndarray  # (N,) int
    position_error_m: np.ndarray  # (N, 2)
    orientation_error_rad: np.ndarray  # (N, 2)
    rejected_jumps: np.ndarray  # (N, 2) bool
    invalid_reason: tuple[str, ...]
    action: tuple[str, ...]  # the action each tick used
    mode: tuple[str, ...]  # the engaged assistance mode ("" for mimicry)
    timing_us: dict[str, np.ndarray]  # stage -> (N,)

    def __len__(self) -> int:
        return int(self.t.shape[0])


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a :class:`RunRecorder` CSV and its sidecar (``{}`` if the sidecar is missing).

    Joint names come from the sidecar, else from the ``q_*`` columns. Raises
    :class:`TrajectoryFileError` for a malformed file or a missing column. A torn last
    row (no line end: the recorder was killed mid-row) is dropped with a ``UserWarning``
    naming the file and row; a malformed row anywhere else is an error naming the row.
    """
    p = Path(path)
    # validates the SPEC section 9 part (and that the file exists and is a regular file)
    hands = read_trajectory(p, allow_torn_tail=True)
    meta_file = meta_path_for(p)
    meta: dict[str, Any] = {}
    if os.path.lexists(meta_file):
        check_input_file(meta_file, lambda problem: TrajectoryFileError(meta_file, problem))
        try:
            meta = json.loads(meta_file.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
            raise TrajectoryFileError(meta_file, f"unreadable sidecar ({exc})") from None
        if not isinstance(meta, dict):
            raise TrajectoryFileError(meta_file, "unreadable sidecar (not a JSON object)")
    with open(p, newline="", encoding="utf-8-sig") as f:
        reader = csv.reader(complete_lines(f, []))
        header = [h.strip() for h in next(reader)]
        cols = {name: i for i, name in enumerate(header)}
        text_present = [c for c in _TEXT_COLUMNS if c in cols]
        text_rows = [[row[cols[c]] for c in text_present] for row in reader if row]
    if "joint_names" in meta:
        names = meta["joint_names"]
        if not (isinstance(names, list) and all(isinstance(j, str) for j in names)):
            raise TrajectoryFileError(
                meta_file, "unreadable sidecar: 'joint_names' is not a list of strings"
            )
        joints = tuple(names)
    else:
        joints = tuple(h[2:] for h in header if h.startswith("q_"))
    stages = [h[3:] for h in header if h.startswith("us_")]
    expected = [
        c
        for c in recording_columns(joints)
        if not c.startswith("us_") and c not in _OPTIONAL_TEXT and c not in GRIP_COLUMNS
    ]
    missing = [c for c in expected if c not in cols]
    if missing:
        raise TrajectoryFileError(p, f"not a recording: missing column(s) {', '.join(missing)}", 1)
    text = {c: tuple(r[k] for r in text_rows) for k, c in enumerate(text_present)}
    for c, default in _OPTIONAL_TEXT.items():
        text.setdefault(c, (default,) * len(text_rows))
    wanted = dict.fromkeys([*expected, *(f"us_{s}" for s in stages)])
    numeric = [c for c in wanted if c not in _TEXT_COLUMNS]
    try:  # the file's structure is already validated: parse the numbers in C
        data = np.loadtxt(
            p,
            delimiter=",",
            skiprows=1,
            usecols=[cols[c] for c in numeric],
            quotechar='"',
            comments=None,
            ndmin=2,
            encoding="utf-8-sig",
            max_rows=len(hands),  # not the torn last row, if any
        )
    except ValueError as exc:
        raise TrajectoryFileError(p, f"not a recording: bad value ({exc})") from None
    at = {c: k for k, c in enumerate(numeric)}
    n = len(hands)
    if data.shape[0] != n or len(text_rows) != n:
        raise TrajectoryFileError(p, "not a recording: rows span several lines")

    def floats(names: Sequence[str]) -> np.ndarray:
        return data[:, [at[c] for c in names]].reshape(n, len(names))

    def sided(fmt: str) -> list[str]:
        return [fmt.format(side=side.label) for side in SIDES]

    goal = floats(pose_columns("goal_")).reshape(n, 2, 7)
    ee = floats(pose_columns("ee_")).reshape(n, 2, 7)
    recording = Recording(
        path=p,
        meta=meta,
        joint_names=joints,
        t=hands.t,
        tick=floats(["tick"])[:, 0].astype(np.int64),
        hands=hands,
        labels=tuple(NULL_LABEL if lab is None else lab for lab in hands.labels or ()),
        grip=np.zeros((n, 2)) if hands.grip is None else hands.grip,
        valid=floats(sided("valid_{side}")) != 0.0,
        engaged=floats(sided("engaged_{side}")) != 0.0,
        goal_position=goal[:, :, :3].copy(),
        goal_quaternion=goal[:, :, 3:].copy(),
        ee_position=ee[:, :, :3].copy(),
        ee_quaternion=ee[:, :, 3:].copy(),
        q=floats([f"q_{j}" for j in joints]),
        dq=floats([f"dq_{j}" for j in joints]),
        qp_status=text["qp_status"],
        qp_error=text["qp_error"],
        limit_violations=floats(["limit_violations"])[:, 0].astype(np.int64),
        velocity_violations=floats(["velocity_violations"])[:, 0].astype(np.int64),
        position_error_m=floats(sided("pos_err_{side}_m")),
        orientation_error_rad=floats(sided("ori_err_{side}_rad")),
        rejected_jumps=floats(sided("rejected_jump_{side}")) != 0.0,
        invalid_reason=text["invalid_reason"],
        action=text["action"],
        mode=text["mode"],
        timing_us={s: floats([f"us_{s}"])[:, 0] for s in stages},
    )
    return recording
