"""Hand-trajectory files (SPEC section 9): CSV with a header row, or the equivalent NPZ.

CSV columns (extra columns are ignored; ``label``, ``left_grip`` and ``right_grip`` are
optional)::

    t,left_x,left_y,left_z,left_qx,left_qy,left_qz,left_qw,right_x,...,right_qw[,label]
    [,left_grip,right_grip]

``t`` in seconds, strictly increasing, finite, |t| <= ``MAX_ABS_TIME_S`` (1e10 s) and
with no gap longer than ``MAX_SAMPLE_GAP_S`` (60 s) between consecutive samples
(:mod:`qp_bimanual.guards`); positions in metres and quaternions (x, y, z, w) in the
operator's tracking frame; ``<side>_grip`` the operator's gripper command, 0 (open) to
1 (closed), finite (a file with one of the two reads the other hand as open, a file with
neither as both open). Numbers are ASCII decimal or scientific notation (no
underscores, no full-width digits). A NaN/Inf value (``nan``, ``inf``) or a zero
quaternion does not reject the file: that hand's sample is kept and marked invalid
(:meth:`HandFrame.from_poses` rules). Only regular files are read (a FIFO, device or
socket is refused before it is opened).

Error rows: for a CSV, ``row`` in :class:`TrajectoryFileError` is the line number in the
file (the header is row 1, the first sample row 2); for an NPZ it is the 1-based sample
number. Floats are written with ``repr`` (shortest round-trip form), so write→read is
bit-exact for finite values.
"""

from __future__ import annotations

import csv
import os
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.errors import TrajectoryFileError
from qp_bimanual.guards import (
    MAX_ABS_TIME_S,
    MAX_SAMPLE_GAP_S,
    check_input_file,
    float_lenient_text,
    load_npz,
    parse_float,
)
from qp_bimanual.hands import SIDES, HandFrame

POSE_FIELDS: tuple[str, ...] = ("x", "y", "z", "qx", "qy", "qz", "qw")
"""Per-hand column suffixes: position (m) then quaternion (x, y, z, w)."""
TIME_COLUMN = "t"
LABEL_COLUMN = "label"
GRIP_COLUMNS: tuple[str, ...] = tuple(f"{side.label}_grip" for side in SIDES)
"""Optional gripper-command columns (CSV) and arrays (NPZ), 0 open to 1 closed."""

_ZERO_QUAT_NORM = 1e-9  # same threshold as HandFrame.from_poses
_UNIT_TOL = 1e-12  # a norm this close to 1 is kept as stored (idempotent normalisation)
_LABELS = {label: label for label in ACTION_LABELS}


def pose_columns(prefix: str = "") -> tuple[str, ...]:
    """``{prefix}{side}_{field}`` for every side and :data:`POSE_FIELDS` (14 names)."""
    return tuple(f"{prefix}{side.label}_{f}" for side in SIDES for f in POSE_FIELDS)


HAND_COLUMNS: tuple[str, ...] = pose_columns()
REQUIRED_COLUMNS: tuple[str, ...] = (TIME_COLUMN, *HAND_COLUMNS)
"""The SPEC section 9 columns every file must have (``label`` is optional)."""
NPZ_ARRAYS: tuple[str, ...] = (
    TIME_COLUMN,
    *(f"{side.label}_{kind}" for side in SIDES for kind in ("pos", "quat")),
)
"""Required NPZ arrays: ``t`` (N,), ``<side>_pos`` (N, 3), ``<side>_quat`` (N, 4)."""


@dataclass(frozen=True)
class HandTrajectory:
    """A sampled two-hand trajectory.

    Attributes:
        t: (N,) sample times (s), finite and strictly increasing.
        position: (N, 2, 3) hand positions (m), index ``[i, Side]``.
        quaternion: (N, 2, 4) quaternions (x, y, z, w), unit norm where ``valid``;
            invalid hands keep the values as read.
        valid: (N, 2) per-hand validity.
        labels: per-sample action label (``None`` where unlabelled), or ``None`` when
            the source has no label column.
        path: the file it was read from (``None`` if built in memory).
        grip: (N, 2) gripper commands in [0, 1] (0 open), or ``None`` when the source
            has no grip columns (grippers open).
    """

    t: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    valid: np.ndarray
    labels: tuple[str | None, ...] | None = None
    path: Path | None = None
    grip: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        shapes = {
            "t": (self.t.shape, (n,)),
            "position": (self.position.shape, (n, 2, 3)),
            "quaternion": (self.quaternion.shape, (n, 2, 4)),
            "valid": (self.valid.shape, (n, 2)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise ValueError(f"HandTrajectory.{name} has shape {got}, expected {want}")
        if self.labels is not None and len(self.labels) != n:
            raise ValueError(f"HandTrajectory.labels has {len(self.labels)} entries, expected {n}")
        if self.grip is not None and self.grip.shape != (n, 2):
            raise ValueError(f"HandTrajectory.grip has shape {self.grip.shape}, expected {(n, 2)}")

    @staticmethod
    def from_arrays(
        t: np.ndarray,
        position: np.ndarray,
        quaternion: np.ndarray,
        labels: Sequence[str | None] | None = None,
        path: str | os.PathLike[str] | None = None,
        grip: np.ndarray | None = None,
    ) -> HandTrajectory:
        """Validate raw arrays (as a file would be) and build a trajectory.

        Raises :class:`TrajectoryFileError` (row = 1-based sample number) for
        non-finite or non-increasing times, unknown labels and gripper commands that
        are not finite numbers in [0, 1].
        """
        where = Path(path) if path is not None else "<arrays>"
        t = np.array(t, dtype=float).reshape(-1)
        n = t.shape[0]
        position = np.array(position, dtype=float).reshape(n, 2, 3)
        quaternion = np.array(quaternion, dtype=float).reshape(n, 2, 4)
        _check_times(where, t, np.arange(1, n + 1))
        if labels is not None:
            labels = tuple(labels)
            if len(labels) != n:
                raise TrajectoryFileError(where, f"{len(labels)} labels for {n} samples")
            for i, label in enumerate(labels):
                if label is not None and label not in _LABELS:
                    raise TrajectoryFileError(where, _unknown_label(label), i + 1)
        if grip is not None:
            grip = np.array(grip, dtype=float).reshape(n, 2)
            for side in SIDES:
                _check_grip(where, GRIP_COLUMNS[side], grip[:, side], np.arange(1, n + 1))
        quaternion, valid = _normalise(position, quaternion)
        return HandTrajectory(t, position, quaternion, valid, labels, _as_path(path), grip)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` (s)."""
        return float(self.t[-1] - self.t[0])

    def frame(self, i: int) -> HandFrame:
        """Sample ``i`` as a :class:`HandFrame` (arrays copied, reasons as from_poses)."""
        valid = self.valid[i].copy()
        reasons: list[str] = []
        for side in SIDES:
            if valid[side]:
                continue
            finite = (
                np.isfinite(self.position[i, side]).all()
                and np.isfinite(self.quaternion[i, side]).all()
            )
            reasons.append(f"{side.label}: {'zero quaternion' if finite else 'non-finite value'}")
        label = None if self.labels is None else self.labels[i]
        return HandFrame(
            float(self.t[i]),
            self.position[i].copy(),
            self.quaternion[i].copy(),
            valid,
            label,
            "; ".join(reasons),
            None if self.grip is None else self.grip[i].copy(),
        )


def read_trajectory(
    path: str | os.PathLike[str], *, allow_torn_tail: bool = False
) -> HandTrajectory:
    """Read a ``.csv`` or ``.npz`` hand-trajectory file (SPEC section 9).

    Raises :class:`TrajectoryFileError` naming the file, the row (CSV: line number,
    header = 1; NPZ: 1-based sample number) and the problem. ``allow_torn_tail`` (CSV):
    a last line without a line end (its writer was killed mid-row) is dropped with a
    warning naming the file and row instead of being parsed (it may be cut anywhere,
    even inside a number).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise TrajectoryFileError(p, f"unsupported file type {p.suffix!r} (expected .csv or .npz)")
    check_input_file(p, lambda problem: TrajectoryFileError(p, problem), "trajectory file")
    return _read_csv(p, allow_torn_tail) if suffix == ".csv" else _read_npz(p)


def write_trajectory(path: str | os.PathLike[str], traj: HandTrajectory) -> None:
    """Write ``traj`` as ``.csv`` (repr floats, ``label`` column iff labels, grip columns
    iff gripper commands) or ``.npz``.

    Unlabelled samples of a labelled trajectory are written as an empty label.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    labels = None if traj.labels is None else ["" if s is None else s for s in traj.labels]
    if suffix == ".npz":
        arrays: dict[str, np.ndarray] = {TIME_COLUMN: np.asarray(traj.t, dtype=float)}
        for side in SIDES:
            arrays[f"{side.label}_pos"] = np.asarray(traj.position[:, side], dtype=float)
            arrays[f"{side.label}_quat"] = np.asarray(traj.quaternion[:, side], dtype=float)
        if labels is not None:
            arrays[LABEL_COLUMN] = np.array(labels, dtype=str)
        if traj.grip is not None:
            for side in SIDES:
                arrays[GRIP_COLUMNS[side]] = np.asarray(traj.grip[:, side], dtype=float)
        with open(p, "wb") as f:
            np.savez(f, **arrays)
        return
    if suffix != ".csv":
        raise TrajectoryFileError(p, f"unsupported file type {p.suffix!r} (expected .csv or .npz)")
    n = len(traj)
    values = np.concatenate(
        [
            np.asarray(traj.t, dtype=float).reshape(n, 1),
            np.concatenate([traj.position, traj.quaternion], axis=2).reshape(n, 14),
        ],
        axis=1,
    ).tolist()
    header = list(REQUIRED_COLUMNS) + ([LABEL_COLUMN] if labels is not None else [])
    grip = None if traj.grip is None else np.asarray(traj.grip, dtype=float).tolist()
    if grip is not None:
        header += GRIP_COLUMNS
    with open(p, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(header)
        for i, row in enumerate(values):
            cells = [repr(v) for v in row]
            if labels is not None:
                cells.append(labels[i])
            if grip is not None:
                cells += [repr(v) for v in grip[i]]
            writer.writerow(cells)


# --------------------------------------------------------------------------------------
# Internals


def _as_path(path: str | os.PathLike[str] | None) -> Path | None:
    return None if path is None else Path(path)


def _unknown_label(label: str) -> str:
    return f"unknown label {label!r} (valid labels: {', '.join(ACTION_LABELS)})"


def _normalise(position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-hand validity and unit quaternions, vectorised over (N, 2).

    A hand is invalid if any value is non-finite or ‖q‖ < 1e-9. Valid quaternions with
    |‖q‖ − 1| > 1e-12 are divided by ‖q‖ (others kept bit-for-bit, so re-reading a
    written file changes nothing). The norm is computed scaled, so it cannot overflow.
    """
    finite = np.isfinite(position).all(axis=-1) & np.isfinite(quaternion).all(axis=-1)
    quaternion = quaternion.copy()
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        scale = np.abs(quaternion).max(axis=-1)
        safe = np.where(finite & (scale > 0.0), scale, 1.0)
        norm = scale * np.sqrt(np.sum((quaternion / safe[..., None]) ** 2, axis=-1))
    valid = finite & (norm >= _ZERO_QUAT_NORM)
    rescale = valid & (np.abs(norm - 1.0) > _UNIT_TOL)
    quaternion[rescale] /= norm[rescale][:, None]
    return quaternion, valid


def _check_times(path: object, t: np.ndarray, rows: np.ndarray) -> None:
    """Raise for the first non-finite or non-increasing time; ``rows[i]`` names sample i."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        i = int(bad[0])
        raise TrajectoryFileError(path, f"time t is not finite ({float(t[i])!r})", int(rows[i]))
    huge = np.flatnonzero(np.abs(t) > MAX_ABS_TIME_S)
    if huge.size:
        i = int(huge[0])
        raise TrajectoryFileError(
            path,
            f"time {float(t[i])!r} s is beyond the maximum |t| of {MAX_ABS_TIME_S:g} s "
            "(shift the time stamps to start near 0)",
            int(rows[i]),
        )
    gaps = np.diff(t)
    back = np.flatnonzero(gaps <= 0.0)
    if back.size:
        i = int(back[0]) + 1
        raise TrajectoryFileError(
            path,
            f"time {float(t[i])!r} s is not after the previous sample's {float(t[i - 1])!r} s "
            "(t must be strictly increasing)",
            int(rows[i]),
        )
    long_gaps = np.flatnonzero(gaps > MAX_SAMPLE_GAP_S)
    if long_gaps.size:
        i = int(long_gaps[0]) + 1
        raise TrajectoryFileError(
            path,
            f"time {float(t[i])!r} s is {float(gaps[i - 1]):g} s after the previous sample, "
            f"more than the maximum gap of {MAX_SAMPLE_GAP_S:g} s (a tracker outage that long "
            "is a new session: split the file there)",
            int(rows[i]),
        )


def _check_grip(path: object, name: str, grip: np.ndarray, rows: np.ndarray) -> None:
    """Raise for the first gripper command that is not a finite number in [0, 1]."""
    bad = np.flatnonzero(~(np.isfinite(grip) & (grip >= 0.0) & (grip <= 1.0)))
    if bad.size:
        i = int(bad[0])
        raise TrajectoryFileError(
            path,
            f"{name} {float(grip[i])!r} is not a gripper command in [0, 1] (0 open, 1 closed)",
            int(rows[i]),
        )


def _bad_value(
    path: Path, line: int, row: list[str], header: list[str], idx: list[int]
) -> NoReturn:
    """Raise for the first cell of ``row`` (at columns ``idx``) that is not a number in
    ASCII decimal or scientific notation (or nan/inf)."""
    for j in idx:
        cell = row[j]
        try:
            parse_float(cell, allow_non_finite=True)
        except ValueError:
            expected = "ASCII decimal or scientific notation, e.g. 0.327 or 3.27e-1, or nan"
            raise TrajectoryFileError(
                path, _cell_problem(cell, header[j], expected), line
            ) from None
    raise AssertionError("unreachable: no bad cell found")  # pragma: no cover


def complete_lines(lines: Iterable[str], torn: list[str]) -> Iterator[str]:
    """The lines of ``lines`` up to one without a line end (a torn last line), which is
    appended to ``torn`` instead of being yielded."""
    for text in lines:
        if not text.endswith("\n"):
            torn.append(text)
            return
        yield text


def _read_csv(path: Path, allow_torn_tail: bool = False) -> HandTrajectory:
    values: list[list[float]] = []
    lines: list[int] = []
    labels: list[str | None] = []
    grips: list[list[float]] = []
    torn: list[str] = []
    reader = None
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(complete_lines(f, torn) if allow_torn_tail else f)
            header = next(reader, None)
            if header is None:
                raise TrajectoryFileError(
                    path, f"file is empty (expected a header row: {','.join(REQUIRED_COLUMNS)})"
                )
            header = [h.strip() for h in header]
            seen: set[str] = set()
            for name in header:
                if name in seen and name in (*REQUIRED_COLUMNS, LABEL_COLUMN, *GRIP_COLUMNS):
                    raise TrajectoryFileError(path, f"duplicate column {name!r}", 1)
                seen.add(name)
            missing = [c for c in REQUIRED_COLUMNS if c not in seen]
            if missing:
                raise TrajectoryFileError(
                    path, f"missing required column(s): {', '.join(missing)}", 1
                )
            idx = [header.index(c) for c in REQUIRED_COLUMNS]
            label_idx = header.index(LABEL_COLUMN) if LABEL_COLUMN in seen else None
            grip_idx = [header.index(c) if c in seen else None for c in GRIP_COLUMNS]
            has_grip = any(j is not None for j in grip_idx)
            ncols = len(header)
            for row in reader:
                if not row:  # blank line
                    continue
                line = reader.line_num
                if len(row) != ncols:
                    raise TrajectoryFileError(
                        path, f"row has {len(row)} fields but the header has {ncols}", line
                    )
                cells = [row[j] for j in idx]
                try:
                    if float_lenient_text("".join(cells)):
                        raise ValueError("not strict ASCII decimal notation")
                    values.append([float(c) for c in cells])
                except ValueError:
                    _bad_value(path, line, row, header, idx)
                lines.append(line)
                if label_idx is not None:
                    cell = row[label_idx].strip()
                    label = _LABELS.get(cell)
                    if label is None and cell:
                        raise TrajectoryFileError(path, _unknown_label(cell), line)
                    labels.append(label)
                if has_grip:
                    grips.append([_grip_cell(path, line, row, j, name)
                                  for j, name in zip(grip_idx, GRIP_COLUMNS)])  # fmt: skip
    except UnicodeDecodeError as exc:
        raise TrajectoryFileError(path, f"not a UTF-8 text file ({exc.reason})") from None
    except csv.Error as exc:
        row = reader.line_num if reader is not None else None
        raise TrajectoryFileError(path, f"malformed CSV ({exc})", row) from None
    except OSError as exc:
        raise TrajectoryFileError(path, f"cannot be read ({exc.strerror or exc})") from None
    if torn:
        row = (reader.line_num if reader is not None else 0) + 1
        warnings.warn(
            f"{path}, row {row}: torn last row (no line end: the writer was stopped "
            f"mid-row) dropped; read the {len(values)} intact rows before it",
            stacklevel=3,
        )
    if not values:
        raise TrajectoryFileError(path, "no data rows after the header")
    data = np.array(values, dtype=float)
    n = data.shape[0]
    t = data[:, 0].copy()
    _check_times(path, t, np.asarray(lines))
    position = data[:, 1:].reshape(n, 2, 7)[:, :, :3].copy()
    quaternion = data[:, 1:].reshape(n, 2, 7)[:, :, 3:].copy()
    quaternion, valid = _normalise(position, quaternion)
    grip = None
    if grips:
        grip = np.array(grips, dtype=float)
        for side in SIDES:
            _check_grip(path, GRIP_COLUMNS[side], grip[:, side], np.asarray(lines))
    return HandTrajectory(
        t,
        position,
        quaternion,
        valid,
        tuple(labels) if label_idx is not None else None,
        path,
        grip,
    )


def _grip_cell(path: Path, line: int, row: list[str], j: int | None, name: str) -> float:
    """The gripper command in column ``j`` of ``row`` (0, open, when the file has no such
    column); a cell that is not a number is an error naming it."""
    if j is None:
        return 0.0
    cell = row[j]
    try:
        return parse_float(cell, allow_non_finite=True)
    except ValueError:
        expected = "a gripper command in [0, 1], 0 open, 1 closed"
        raise TrajectoryFileError(path, _cell_problem(cell, name, expected), line) from None


def _cell_problem(cell: str, column: str, expected: str) -> str:
    """What is wrong with a CSV cell that is not a number."""
    if not cell.strip():
        return f"empty value in column {column!r}"
    return f"non-numeric value {cell!r} in column {column!r} (expected {expected})"


def _read_npz(path: Path) -> HandTrajectory:
    # header-checked, pickle-free loading (qp_bimanual.guards.load_npz)
    arrays = load_npz(path, lambda problem: TrajectoryFileError(path, problem))
    missing = [name for name in NPZ_ARRAYS if name not in arrays]
    if missing:
        raise TrajectoryFileError(
            path,
            f"missing array(s): {', '.join(missing)} (an .npz needs {', '.join(NPZ_ARRAYS)})",
        )
    for name in NPZ_ARRAYS:
        a = arrays[name]
        # real numbers only (kind f/i/u: not bool, complex, timedelta64, structured)
        if a.dtype.kind not in "fiu" or a.dtype.fields is not None:
            raise TrajectoryFileError(path, f"array {name!r} has non-numeric dtype {a.dtype}")
    t = arrays[TIME_COLUMN]
    if t.ndim != 1:
        raise TrajectoryFileError(path, f"array 't' has shape {t.shape}, expected (N,)")
    n = t.shape[0]
    if n == 0:
        raise TrajectoryFileError(path, "no samples (array 't' is empty)")
    position = np.empty((n, 2, 3))
    quaternion = np.empty((n, 2, 4))
    for side in SIDES:
        for kind, out, width in (("pos", position, 3), ("quat", quaternion, 4)):
            name = f"{side.label}_{kind}"
            a = arrays[name]
            if a.ndim != 2 or a.shape[1] != width:
                raise TrajectoryFileError(
                    path, f"array {name!r} has shape {a.shape}, expected (N, {width})"
                )
            if a.shape[0] != n:
                raise TrajectoryFileError(
                    path, f"array {name!r} has {a.shape[0]} rows but 't' has {n}"
                )
            out[:, side] = a
    labels: tuple[str | None, ...] | None = None
    if LABEL_COLUMN in arrays:
        a = arrays[LABEL_COLUMN]
        if a.dtype.kind not in ("U", "S"):
            raise TrajectoryFileError(path, f"array 'label' must hold strings, not {a.dtype}")
        if a.shape != (n,):
            raise TrajectoryFileError(path, f"array 'label' has shape {a.shape}, expected ({n},)")
        try:
            decoded = a.astype(str).tolist()
        except UnicodeDecodeError:
            raise TrajectoryFileError(path, "array 'label' is not ASCII/UTF-8 text") from None
        out_labels: list[str | None] = []
        for i, cell in enumerate(decoded):
            cell = cell.strip()
            label = _LABELS.get(cell)
            if label is None and cell:
                raise TrajectoryFileError(path, _unknown_label(cell), i + 1)
            out_labels.append(label)
        labels = tuple(out_labels)
    grip = None
    if any(name in arrays for name in GRIP_COLUMNS):
        grip = np.zeros((n, 2))
        for side, name in zip(SIDES, GRIP_COLUMNS):
            if name not in arrays:
                continue
            a = arrays[name]
            if a.dtype.kind not in "fiu" or a.dtype.fields is not None:
                raise TrajectoryFileError(path, f"array {name!r} has non-numeric dtype {a.dtype}")
            if a.shape != (n,):
                raise TrajectoryFileError(
                    path, f"array {name!r} has shape {a.shape}, expected ({n},)"
                )
            grip[:, side] = a
            _check_grip(path, name, grip[:, side], np.arange(1, n + 1))
    t = np.array(t, dtype=float)
    _check_times(path, t, np.arange(1, n + 1))
    quaternion, valid = _normalise(position, quaternion)
    return HandTrajectory(t, position, quaternion, valid, labels, path, grip)
