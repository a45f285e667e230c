"""Hostile input through the real command line: every case of the fuzz corpus is a clear
error (exit 2, ``qp-bimanual: error:`` or argparse's ``error:`` naming the file or option
and the problem, no traceback) or a documented, bounded behaviour, within a time bound.

Each case builds its input in ``tmp_path`` at test time (no stored blobs). Cases that
could hang (FIFOs, huge time spans, absurd model clocks) run in a subprocess with a
timeout; the others call :func:`qp_bimanual.cli.main` in-process. The hypothesis tests
check the readers' contract on generated and mutated files: they load, or raise a
:class:`~qp_bimanual.errors.QPBimanualError`, never another exception.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import subprocess
import sys
import time
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.lib import format as npy_format

from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL, load_checkpoint
from qp_bimanual.cli import main
from qp_bimanual.errors import QPBimanualError
from qp_bimanual.input import REQUIRED_COLUMNS, read_trajectory
from qp_bimanual.robot.description import DESCRIPTIONS_DIR, load_description, parse_description

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

HEADER = ",".join(REQUIRED_COLUMNS)
POSES = "0.35,0.2,1.0,0,0,0,1,0.35,-0.2,1.0,0,0,0,1"
FULL_WIDTH_POSES = POSES.replace("0.35", "０.３３", 1)  # float() would take it
UNDERSCORE_POSES = POSES.replace("0.35", "0.3_2_7", 1)  # float() would take it too
QPB_RECORD = DESCRIPTIONS_DIR / "qpb-torso.toml"
IN_PROCESS_BOUND_S = 30.0  # [s] an in-process case that takes longer is a (near-)hang
SUBPROCESS_TIMEOUT_S = 60.0  # [s]


def csv_text(times: list[str], poses: str = POSES) -> str:
    return HEADER + "\n" + "".join(f"{t},{poses}\n" for t in times)


def small_csv(tmp: Path, name: str = "small.csv") -> Path:
    path = tmp / name
    path.write_text(csv_text([f"{0.01 * k:.2f}" for k in range(20)]))
    return path


def npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    npy_format.write_array(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def trajectory_arrays(n: int = 5) -> dict[str, np.ndarray]:
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return {
        "t": np.arange(n) * 0.01,
        "left_pos": np.tile([0.35, 0.2, 1.0], (n, 1)),
        "left_quat": quat,
        "right_pos": np.tile([0.35, -0.2, 1.0], (n, 1)),
        "right_quat": quat,
    }


def model_arrays() -> dict[str, np.ndarray]:
    with np.load(DEFAULT_MODEL, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


def write_model(path: Path, header: object | None = None, **arrays: np.ndarray) -> Path:
    """The shipped model with its header replaced by ``header`` (JSON-encoded unless a
    str) and some arrays replaced."""
    contents = model_arrays()
    if header is not None:
        text = header if isinstance(header, str) else json.dumps(header)
        contents["header"] = np.array(text)
    contents.update(arrays)
    np.savez(path, **contents)
    return path


def model_header() -> dict:
    return json.loads(str(model_arrays()["header"]))


def flip_bytes(path: Path, fraction: float, count: int = 8) -> Path:
    data = bytearray(path.read_bytes())
    start = int(len(data) * fraction)
    for k in range(start, min(start + count, len(data))):
        data[k] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


def record_data() -> dict:
    data = tomllib.loads(QPB_RECORD.read_text())
    data["urdf"] = str((QPB_RECORD.parent / data["urdf"]).resolve())
    return data


def toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else "inf")
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def write_record(path: Path, data: dict) -> Path:
    """``data`` as TOML: every top-level key as ``key = value`` (tables inline)."""
    path.write_text("".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in data.items()))
    return path


def record_with(path: Path, change: Callable[[dict], None]) -> Path:
    data = record_data()
    change(data)
    return write_record(path, data)


def replay_with_robot(record: Path, tmp: Path) -> list[str]:
    return ["replay", str(small_csv(tmp)), "--headless", "--robot", str(record)]


def evaluate_with_model(model: Path, tmp: Path) -> list[str]:
    # the model loads before any data is read: the cheapest command that loads one
    return ["evaluate-classifier", str(small_csv(tmp)), "--model", str(model), "--jobs", "1"]


@dataclass(frozen=True)
class Case:
    """One hostile input: ``build(tmp)`` writes it and returns the argv; stderr must
    contain every needle (the file or option name and the problem)."""

    name: str
    build: Callable[[Path], list[str]]
    needles: tuple[str, ...]
    code: int = 2
    hang_risk: bool = False  # run in a subprocess with a timeout


def _replay(text: str | bytes, name: str = "bad.csv") -> Callable[[Path], list[str]]:
    def build(tmp: Path) -> list[str]:
        path = tmp / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        return ["replay", str(path), "--headless"]

    return build


def _npz(build_file: Callable[[Path], None], name: str = "bad.npz") -> Callable[[Path], list]:
    def build(tmp: Path) -> list[str]:
        build_file(tmp / name)
        return ["replay", str(tmp / name), "--headless"]

    return build


def _compressed_then_flipped(fraction: float) -> Callable[[Path], None]:
    def build(path: Path) -> None:
        np.savez_compressed(path, **trajectory_arrays(400))
        flip_bytes(path, fraction)

    return build


def _truncated_npz(path: Path) -> None:
    np.savez_compressed(path, **trajectory_arrays(400))
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _huge_shape_npz(path: Path) -> None:
    """A zip whose t.npy header claims shape (10^15,) but holds 16 bytes."""
    buffer = io.BytesIO()
    header = {"descr": "<f8", "fortran_order": False, "shape": (10**15,)}
    npy_format.write_array_header_1_0(buffer, header)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("t.npy", buffer.getvalue() + b"\0" * 16)
        for name, array in trajectory_arrays().items():
            if name != "t":
                archive.writestr(f"{name}.npy", npy_bytes(array))


def _object_npz(path: Path) -> None:
    buffer = io.BytesIO()
    npy_format.write_array(buffer, np.array([1.0, None], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("t.npy", buffer.getvalue())


def _fifo(name: str) -> Callable[[Path], Path]:
    def build(tmp: Path) -> Path:
        path = tmp / name
        os.mkfifo(path)
        return path

    return build


def _model(make: Callable[[Path], Path]) -> Callable[[Path], list[str]]:
    return lambda tmp: evaluate_with_model(make(tmp / "model.npz"), tmp)


def _header_with(**changes: object) -> Callable[[Path], Path]:
    def make(path: Path) -> Path:
        return write_model(path, {**model_header(), **changes})

    return make


def _huge_hidden_model(path: Path) -> Path:
    """w_hh's npy header claims (4·10^6, 10^6): 32 TB, in a file of a few kB."""
    write_model(path)
    contents = model_arrays()
    buffer = io.BytesIO()
    npy_format.write_array_header_1_0(
        buffer, {"descr": "<f8", "fortran_order": False, "shape": (4 * 10**6, 10**6)}
    )
    with zipfile.ZipFile(path, "w") as archive:
        for name, array in contents.items():
            data = buffer.getvalue() + b"\0" * 64 if name == "w_hh" else npy_bytes(array)
            archive.writestr(f"{name}.npy", data)
    return path


def _numeric_header_model(path: Path) -> Path:
    contents = {**model_arrays(), "header": np.zeros(3)}
    np.savez(path, **contents)
    return path


def _dataset_with(name: str, text: str | None) -> Callable[[Path], list[str]]:
    """evaluate-classifier on a folder holding a small CSV and ``name`` (a FIFO if
    ``text`` is None)."""

    def build(tmp: Path) -> list[str]:
        folder = tmp / "data"
        folder.mkdir()
        small_csv(folder)
        if text is None:
            os.mkfifo(folder / name)
        else:
            (folder / name).write_text(text)
        return ["evaluate-classifier", str(folder), "--jobs", "1"]

    return build


def _robot(change: Callable[[dict], None]) -> Callable[[Path], list[str]]:
    return lambda tmp: replay_with_robot(record_with(tmp / "robot.toml", change), tmp)


def _robot_text(text: str | bytes) -> Callable[[Path], list[str]]:
    def build(tmp: Path) -> list[str]:
        path = tmp / "robot.toml"
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        return replay_with_robot(path, tmp)

    return build


def _set(*keys_value: object) -> Callable[[dict], None]:
    *keys, value = keys_value

    def change(data: dict) -> None:
        target = data
        for key in keys[:-1]:
            target = target.setdefault(key, {})
        target[keys[-1]] = value

    return change


def _demo(*options: str) -> Callable[[Path], list[str]]:
    return lambda tmp: ["demo", "--headless", *options]


def _replay_small(*options: str) -> Callable[[Path], list[str]]:
    def build(tmp: Path) -> list[str]:
        return ["replay", str(small_csv(tmp)), "--headless", *(o.format(tmp=tmp) for o in options)]

    return build


def _with_file(tmp: Path, name: str) -> Path:
    (tmp / name).write_text("a file\n")
    return tmp / name


def _gap_file(tmp: Path) -> str:
    # one sample per 59 s (under the gap bound) for 10^5 s: 10^7 + 1 ticks at 10 ms
    return csv_text([f"{59.0 * k:.1f}" for k in range(1695)] + ["100000.0"])


CASES: list[Case] = [
    # --- trajectory CSV: times and run length
    Case("csv_last_time_1e308", _replay(csv_text(["0", "0.01", "1e308"])),
         ("bad.csv", "row 4", "1e+308", "maximum |t|")),
    Case("csv_last_sample_at_1e5_s", _replay(csv_text(["0", "0.01", "0.02", "1e5"])),
         ("bad.csv", "row 5", "maximum gap of 60 s", "split the file"), hang_risk=True),
    Case("csv_span_over_max_ticks",
         lambda tmp: _replay(_gap_file(tmp))(tmp),
         ("bad.csv", "more than the maximum 10000000", "--dt"), hang_risk=True),
    Case("csv_nan_time", _replay(csv_text(["0", "nan"])), ("bad.csv", "row 3", "not finite")),
    Case("csv_time_backwards", _replay(csv_text(["0", "0.02", "0.01"])),
         ("bad.csv", "row 4", "strictly increasing")),
    Case("csv_huge_negative_start", _replay(csv_text(["-1e300", "0"])),
         ("bad.csv", "row 2", "maximum |t|")),
    # --- trajectory CSV: strict numbers
    Case("csv_fullwidth_digits", _replay(csv_text(["0", "0.01"], FULL_WIDTH_POSES)),
         ("bad.csv", "row 2", "０.３３", "decimal")),
    Case("csv_underscore_digits", _replay(csv_text(["0", "0.01"], UNDERSCORE_POSES)),
         ("bad.csv", "row 2", "0.3_2_7", "left_x")),
    Case("csv_underscore_time", _replay(csv_text(["0", "1_0"])), ("bad.csv", "row 3", "'t'")),
    Case("csv_hex_number", _replay(csv_text(["0", "0x10"])), ("bad.csv", "row 3", "0x10")),
    Case("csv_empty_cell", _replay(csv_text(["0", ""])), ("bad.csv", "row 3", "empty value")),
    # --- trajectory CSV: structure and encoding
    Case("csv_empty_file", _replay(""), ("bad.csv", "file is empty")),
    Case("csv_header_only", _replay(HEADER + "\n"), ("bad.csv", "no data rows")),
    Case("csv_ragged_row", _replay(HEADER + "\n0,1,2\n"), ("bad.csv", "row 2", "fields")),
    Case("csv_not_utf8", _replay(HEADER.encode() + b"\n\xff\xfe\x00,1\n"),
         ("bad.csv", "not a UTF-8")),
    Case("csv_nul_byte", _replay(csv_text(["0", "0.01"]).replace("0.35", "0\x00.35", 1)),
         ("bad.csv", "row 2", "non-numeric")),
    Case("csv_giant_field", _replay(HEADER + "\n" + "1" * 200_000 + "\n"),
         ("bad.csv", "malformed CSV")),
    Case("csv_missing_columns", _replay("t,left_x\n0,1\n"), ("bad.csv", "missing required")),
    Case("csv_binary_garbage", _replay(bytes(range(256)) * 4), ("bad.csv",)),
    # --- special and missing input files
    Case("csv_fifo", lambda tmp: ["replay", str(_fifo("pipe.csv")(tmp)), "--headless"],
         ("pipe.csv", "FIFO"), hang_risk=True),
    Case("csv_device_link",
         lambda tmp: (os.symlink("/dev/zero", tmp / "zero.csv"),
                      ["replay", str(tmp / "zero.csv"), "--headless"])[1],
         ("zero.csv", "device"), hang_risk=True),
    Case("csv_is_a_folder", lambda tmp: ((tmp / "d.csv").mkdir(),
                                         ["replay", str(tmp / "d.csv"), "--headless"])[1],
         ("d.csv", "folder")),
    Case("csv_missing", lambda tmp: ["replay", str(tmp / "none.csv"), "--headless"],
         ("none.csv", "not found")),
    Case("trajectory_wrong_suffix", _replay("x", name="traj.txt"), ("traj.txt", "unsupported")),
    # --- trajectory NPZ
    Case("npz_flipped_bytes_early", _npz(_compressed_then_flipped(0.1)),
         ("bad.npz", "not a readable .npz")),
    Case("npz_flipped_bytes_middle", _npz(_compressed_then_flipped(0.5)),
         ("bad.npz", "not a readable .npz")),
    Case("npz_flipped_directory", _npz(_compressed_then_flipped(0.97)), ("bad.npz",)),
    Case("npz_truncated", _npz(_truncated_npz), ("bad.npz", "not a readable .npz")),
    Case("npz_header_claims_1e15_samples", _npz(_huge_shape_npz),
         ("bad.npz", "1000000000000000", "holds only")),
    Case("npz_object_array", _npz(_object_npz), ("bad.npz", "pickled")),
    Case("npz_random_bytes", _npz(lambda p: p.write_bytes(b"PK\x03\x04" + bytes(500))),
         ("bad.npz", "not a readable .npz")),
    Case("npz_complex_dtype",
         _npz(lambda p: np.savez(p, **{**trajectory_arrays(), "t": np.arange(5) * 1j})),
         ("bad.npz", "non-numeric dtype")),
    Case("npz_fifo", lambda tmp: ["replay", str(_fifo("pipe.npz")(tmp)), "--headless"],
         ("pipe.npz", "FIFO"), hang_risk=True),
    # --- classifier model files
    Case("model_flipped_bytes",
         _model(lambda p: flip_bytes(write_model(p), 0.5, 64)), ("model.npz",)),
    Case("model_window_1e13", _model(_header_with(window=1e13)),
         ("model.npz", "window must be an integer")),
    Case("model_window_huge_int", _model(_header_with(window=10**13)),
         ("model.npz", "window must be an integer in [1, 10000]")),
    Case("model_rate_1e9", _model(_header_with(rate_hz=1e9)),
         ("model.npz", "rate_hz must be in [1, 10000] Hz"), hang_risk=True),
    Case("model_rate_1e-300", _model(_header_with(rate_hz=1e-300)),
         ("model.npz", "rate_hz must be in"), hang_risk=True),
    Case("model_rate_nan", _model(_header_with(rate_hz=float("nan"))), ("model.npz", "rate_hz")),
    Case("model_header_list", _model(lambda p: write_model(p, [])),
         ("model.npz", "JSON object")),
    Case("model_header_number", _model(lambda p: write_model(p, 5)),
         ("model.npz", "JSON object")),
    Case("model_header_deep_nesting", _model(lambda p: write_model(p, "[" * 100_000)),
         ("model.npz", "corrupt header")),
    Case("model_header_not_text", _model(_numeric_header_model),
         ("model.npz", "JSON text expected")),
    Case("model_hidden_claims_32_tb", _model(_huge_hidden_model),
         ("model.npz", "w_hh", "holds only")),
    Case("model_two_layers", _model(_header_with(layers=2)), ("model.npz", "layers")),
    Case("model_labels_not_a_list", _model(_header_with(labels=5)), ("model.npz",)),
    Case("model_features_not_a_table", _model(_header_with(features=[])), ("model.npz",)),
    Case("dataset_manifest_not_an_object", _dataset_with("manifest.json", "[]"),
         ("manifest.json", "unreadable manifest")),
    Case("dataset_fifo_in_folder", _dataset_with("pipe.csv", None),
         ("pipe.csv", "FIFO"), hang_risk=True),
    Case("model_missing", lambda tmp: evaluate_with_model(tmp / "none.npz", tmp),
         ("none.npz", "no such model file")),
    Case("model_fifo", lambda tmp: evaluate_with_model(_fifo("pipe.npz")(tmp), tmp),
         ("pipe.npz", "FIFO"), hang_risk=True),
    # --- robot records
    Case("robot_rpy_strings", _robot(_set("tracking_to_world", "rpy", ["a", "b", "c"])),
         ("robot.toml", "tracking_to_world.rpy[0]", "expected a number")),
    Case("robot_rpy_two_values", _robot(_set("tracking_to_world", "rpy", [0.0, 1.0])),
         ("robot.toml", "tracking_to_world.rpy", "three angles")),
    Case("robot_self_collision_5", _robot(_set("self_collision", 5)),
         ("robot.toml", "self_collision", "expected a table")),
    Case("robot_tracking_to_world_5", _robot(_set("tracking_to_world", 5)),
         ("robot.toml", "tracking_to_world", "expected a table")),
    Case("robot_frame_not_a_string", _robot(_set("end_effectors", "left", 5)),
         ("robot.toml", "end_effectors.left", "string")),
    Case("robot_same_frame_both_arms", _robot(_set("end_effectors", "left", "right_palm")),
         ("right_palm", "own frame")),
    Case("robot_group_not_a_list", _robot(_set("joint_groups", "left_arm", "left_elbow")),
         ("robot.toml", "joint_groups.left_arm", "array of strings")),
    Case("robot_group_numbers", _robot(_set("joint_groups", "waist", [1, 2])),
         ("robot.toml", "joint_groups.waist[0]", "string")),
    Case("robot_unknown_group", _robot(_set("joint_groups", "head", ["neck"])),
         ("robot.toml", "unknown groups", "head")),
    Case("robot_pairs_not_pairs", _robot(_set("self_collision", "pairs", [["pelvis"]])),
         ("robot.toml", "self_collision.pairs[0]", "pair")),
    Case("robot_pairs_numbers", _robot(_set("self_collision", "pairs", [[1, 2]])),
         ("robot.toml", "pairs[0][0]", "string")),
    Case("robot_enabled_number", _robot(_set("self_collision", "enabled", 1)),
         ("robot.toml", "self_collision.enabled", "true or false")),
    Case("robot_margin_boolean", _robot(_set("self_collision", "margin", True)),
         ("robot.toml", "self_collision.margin", "expected a number")),
    Case("robot_scale_boolean", _robot(_set("motion_scale", True)),
         ("robot.toml", "motion_scale", "expected a number, got a boolean")),
    Case("robot_velocity_limit_string", _robot(_set("default_velocity_limit", "fast")),
         ("robot.toml", "default_velocity_limit", "expected a number")),
    Case("robot_acceleration_limit_boolean", _robot(_set("default_acceleration_limit", False)),
         ("robot.toml", "default_acceleration_limit", "expected a number")),
    Case("robot_acceleration_limits_not_a_table", _robot(_set("acceleration_limits", 3)),
         ("robot.toml", "acceleration_limits", "table")),
    Case("robot_velocity_limit_nan", _robot(_set("velocity_limits", "left_elbow", math.nan)),
         ("robot.toml", "velocity_limits.left_elbow", "finite")),
    Case("robot_locked_joints_list", _robot(_set("locked_joints", [1.0])),
         ("robot.toml", "locked_joints", "table")),
    Case("robot_name_number", _robot(_set("name", 5)), ("robot.toml", "name", "string")),
    Case("robot_urdf_nul", _robot(_set("urdf", "a\x00b")), ("robot.toml", "urdf")),
    Case("robot_not_utf8", _robot_text(b'name = "\xff\xfe"\n'), ("robot.toml", "UTF-8")),
    Case("robot_invalid_toml", _robot_text("name = [unclosed\n"),
         ("robot.toml", "not valid TOML")),
    Case("robot_fifo", lambda tmp: replay_with_robot(_fifo("pipe.toml")(tmp), tmp),
         ("pipe.toml", "FIFO"), hang_risk=True),
    # --- command-line numbers
    Case("demo_duration_1e308", _demo("--duration", "1e308"), ("--duration", "(0, 86400]")),
    Case("demo_duration_nan", _demo("--duration", "nan"), ("--duration", "'nan'")),
    Case("demo_duration_inf", _demo("--duration", "inf"), ("--duration",)),
    Case("demo_duration_underscore", _demo("--duration", "1_0"), ("--duration", "'1_0'")),
    Case("demo_ticks_over_max", _demo("--duration", "86400", "--dt", "0.0001"),
         ("--duration", "more than the maximum 10000000"), hang_risk=True),
    Case("demo_dt_zero", _demo("--dt", "0"), ("--dt", "[0.0001, 0.1] s")),
    Case("demo_seed_negative", _demo("--seed", "-1"), ("--seed", "[0, 4294967295]")),
    Case("demo_seed_float", _demo("--seed", "1e3"), ("--seed", "'1e3'")),
    Case("demo_seed_arabic_digits", _demo("--seed", "١٢"), ("--seed",)),
    Case("demo_scale_fullwidth", _demo("--scale", "０.５"), ("--scale",)),
    Case("demo_switch_margin_inf", _demo("--switch-margin", "inf"), ("--switch-margin",)),
    Case("demo_confidence_gate_fullwidth", _demo("--confidence-gate", "０.６,0.5,0.8"),
         ("--confidence-gate", "three numbers")),
    Case("replay_max_sample_age_nan", _replay_small("--max-sample-age", "nan"),
         ("--max-sample-age",)),
    Case("study_seeds_huge", lambda tmp: ["study", "trash_bin", "--seeds", "1000000000"],
         ("--seeds", "[1, 10000]")),
    Case("compare_seeds_zero", lambda tmp: ["compare", "--seeds", "0"], ("--seeds",)),
    Case("bench_ticks_1e12", lambda tmp: ["bench", "--ticks", "1e12"], ("--ticks",)),
    Case("generate_rate_1e9",
         lambda tmp: ["generate-data", "--operators", "1", "--rate", "1e9", "--out", str(tmp)],
         ("--rate", "Hz")),
    Case("generate_minutes_1e308",
         lambda tmp: ["generate-data", "--operators", "1", "--minutes", "1e308", "--out",
                      str(tmp)], ("--minutes",)),
    Case("train_epochs_negative",
         lambda tmp: ["train", "--data", str(tmp), "--out", str(tmp / "m.npz"), "--epochs", "-5"],
         ("--epochs",)),
    Case("train_class_weight_unknown_label",
         lambda tmp: ["train", "--data", str(tmp), "--out", str(tmp / "m.npz"),
                      "--class-weight", "seeking=2"], ("--class-weight", "right_hand_seeking")),
    Case("train_class_weight_zero",
         lambda tmp: ["train", "--data", str(tmp), "--out", str(tmp / "m.npz"),
                      "--class-weight", "null=0"], ("--class-weight", "(0, 100]")),
    Case("train_class_weight_nan",
         lambda tmp: ["train", "--data", str(tmp), "--out", str(tmp / "m.npz"),
                      "--class-weight", "null=nan"], ("--class-weight",)),
    Case("train_class_weight_with_mse",
         lambda tmp: ["train", "--data", str(tmp), "--out", str(tmp / "m.npz"),
                      "--class-weight", "null=2"], ("class_weights", "use loss 'ce'")),
    Case("train_smoothing_negative",
         lambda tmp: ["train", "--data", str(tmp), "--out", str(tmp / "m.npz"),
                      "--smoothing", "-0.1"], ("--smoothing", "[0, ")),
    Case("train_smoothing_nan",
         lambda tmp: ["train", "--data", str(tmp), "--out", str(tmp / "m.npz"),
                      "--smoothing", "nan"], ("--smoothing",)),
    Case("train_smoothing_drowns_the_loss",
         lambda tmp: ["train", "--data", str(tmp), "--out", str(tmp / "m.npz"),
                      "--smoothing", "50"], ("smoothing", "[0, 10]")),
    # --- output paths, checked before the run
    Case("json_under_a_file",
         lambda tmp: _replay_small("--json", str(_with_file(tmp, "f.txt") / "out.json"))(tmp),
         ("--json", "f.txt", "not a folder")),
    Case("json_is_a_folder", lambda tmp: _replay_small("--json", str(tmp))(tmp),
         ("--json", "is a folder")),
    Case("log_is_a_folder", lambda tmp: _replay_small("--log", str(tmp))(tmp),
         ("--log", "is a folder")),
    Case("log_under_a_file",
         lambda tmp: _replay_small("--log", str(_with_file(tmp, "f.txt") / "a" / "run.csv"))(tmp),
         ("--log", "f.txt", "not a folder")),
    Case("record_under_a_file",
         lambda tmp: _replay_small("--record", str(_with_file(tmp, "f.txt") / "r.html"))(tmp),
         ("--record", "not a folder")),
    Case("log_and_json_same_file",
         lambda tmp: _replay_small("--log", str(tmp / "x"), "--json", str(tmp / "x"))(tmp),
         ("--json and --log name the same file",)),
    Case("log_overwrites_the_input",
         lambda tmp: ["replay", str(small_csv(tmp)), "--headless", "--log",
                      str(tmp / "small.csv")], ("--log", "is the input file")),
    Case("train_out_is_a_folder",
         lambda tmp: ["train", "--data", str(tmp), "--out", str(tmp)], ("--out", "is a folder")),
    Case("generate_out_is_a_file",
         lambda tmp: ["generate-data", "--operators", "1", "--out",
                      str(_with_file(tmp, "f.txt"))], ("--out", "not a folder")),
    Case("evaluate_plots_under_a_file",
         lambda tmp: [*evaluate_with_model(DEFAULT_MODEL, tmp), "--plots",
                      str(_with_file(tmp, "f.txt") / "plots")], ("--plots", "not a folder")),
]  # fmt: skip


def _run_case(case: Case, tmp_path: Path, capsys) -> tuple[int, str]:
    argv = case.build(tmp_path)
    start = time.monotonic()
    if case.hang_risk:
        out = subprocess.run(
            [sys.executable, "-m", "qp_bimanual", *argv],
            capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S,
        )  # fmt: skip
        return out.returncode, out.stderr
    code = main(argv)
    assert time.monotonic() - start < IN_PROCESS_BOUND_S, f"{case.name} took too long"
    return code, capsys.readouterr().err


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_hostile_input_is_a_clear_error(case: Case, tmp_path: Path, capsys) -> None:
    """Exit 2, one error line naming the file or option and the problem, no traceback."""
    code, err = _run_case(case, tmp_path, capsys)
    assert code == case.code, err
    assert "Traceback" not in err, err
    assert "error:" in err, err
    for needle in case.needles:
        assert needle in err, f"{needle!r} not in {err!r}"


def test_case_names_are_unique() -> None:
    assert len({c.name for c in CASES}) == len(CASES)


# ------------------------------------------------------------------------------------
# Documented, bounded behaviours


@pytest.mark.parametrize(
    "command",
    [None, "demo", "run", "study", "compare", "ablate", "replay", "bench", "modes",
     "generate-data", "train", "evaluate-classifier", "robots"],
)  # fmt: skip
def test_every_help_page_renders(command: str | None, capsys) -> None:
    """``--help`` of every command prints its usage and exits 0 (a '%' in a help text
    once made the top-level help a traceback)."""
    assert main([*([command] if command else []), "--help"]) == 0
    assert "usage: qp-bimanual" in capsys.readouterr().out


def test_recording_sidecar_fifo_is_refused(tmp_path: Path) -> None:
    """A FIFO where a recording's sidecar should be is refused before it is opened."""
    from qp_bimanual.errors import TrajectoryFileError
    from qp_bimanual.recorder import meta_path_for, read_recording

    log = tmp_path / "run.csv"
    assert main(["replay", str(small_csv(tmp_path)), "--headless", "--log", str(log)]) == 0
    meta_path_for(log).unlink()
    os.mkfifo(meta_path_for(log))
    with pytest.raises(TrajectoryFileError, match="meta.json: is a FIFO"):
        read_recording(log)


def _strict_json(text: str) -> object:
    def refuse(constant: str) -> None:
        raise AssertionError(f"bare {constant} in JSON output")

    return json.loads(text, parse_constant=refuse)


def test_all_invalid_input_gives_strict_json_on_stdout(tmp_path: Path, capsys) -> None:
    """A file where every hand sample is invalid runs (all holds) and its summary is
    strictly valid JSON: null where there is no tracking error, never bare NaN."""
    nan_poses = ",".join(["nan"] * 14)
    path = tmp_path / "invalid.csv"
    path.write_text(csv_text([f"{0.01 * k:.2f}" for k in range(10)], nan_poses))
    assert main(["replay", str(path), "--headless", "--json", "-"]) == 0
    summary = _strict_json(capsys.readouterr().out)
    assert summary["invalid_samples"] > 0
    assert summary["tracking_error_mm"]["left"]["median"] is None


def test_json_into_a_missing_folder_creates_it(tmp_path: Path, capsys) -> None:
    """``--json`` into a folder that does not exist yet: the folder is created (as for
    ``--log``), the summary written there."""
    out = tmp_path / "new" / "deeper" / "summary.json"
    assert main(["replay", str(small_csv(tmp_path)), "--headless", "--json", str(out)]) == 0
    assert _strict_json(out.read_text())["ticks"] == 20
    assert "ticks" in capsys.readouterr().out  # the human summary


def test_json_stdout_holds_only_json_with_a_viewer(tmp_path: Path) -> None:
    """``--record`` starts meshcat, which prints its URL: with ``--json -`` that goes to
    stderr and stdout is exactly one JSON document (a real process)."""
    html = tmp_path / "replay.html"
    out = subprocess.run(
        [sys.executable, "-m", "qp_bimanual", "replay", str(small_csv(tmp_path)),
         "--headless", "--record", str(html), "--json", "-"],
        capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert _strict_json(out.stdout)["ticks"] == 20
    assert "meshcat" in out.stderr or "http" in out.stderr
    assert html.is_file()


def test_recording_sidecar_is_strict_json(tmp_path: Path) -> None:
    """The recorder's sidecar of an all-invalid run is strict JSON with the tick count."""
    from qp_bimanual.recorder import meta_path_for, read_recording

    path = tmp_path / "invalid.csv"
    path.write_text(csv_text(["0", "0.01", "0.02"], ",".join(["nan"] * 14)))
    log = tmp_path / "run.csv"
    assert main(["replay", str(path), "--headless", "--log", str(log)]) == 0
    meta = _strict_json(meta_path_for(log).read_text())
    assert meta["n_ticks"] == 3 and meta["end_t"] == pytest.approx(0.02)
    assert len(read_recording(log)) == 3


# ------------------------------------------------------------------------------------
# Generated and mutated inputs: load, or raise the project's error; nothing else

FUZZ = settings(
    max_examples=120,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
_CELL = st.one_of(
    st.sampled_from(["0", "1", "-0.5", "1e308", "-1e308", "nan", "inf", "", " ", "1_0",
                     "０", "0x1", "1e", "null", '"', "1,2", "\x00", "é", "1e-320", "3.5e2"]),
    st.text(max_size=6),
)  # fmt: skip


def _expect_clean(read: Callable[[], object]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with contextlib.suppress(QPBimanualError):
            read()


@FUZZ
@given(
    rows=st.lists(st.lists(_CELL, min_size=0, max_size=17), max_size=6),
    header=st.sampled_from([HEADER, HEADER + ",label", "t", ""]),
    torn=st.booleans(),
)
def test_generated_csv_loads_or_raises_the_project_error(
    tmp_path: Path, rows: list[list[str]], header: str, torn: bool
) -> None:
    text = header + "\n" + "\n".join(",".join(r) for r in rows) + ("" if torn else "\n")
    path = tmp_path / "gen.csv"
    path.write_text(text, encoding="utf-8")
    _expect_clean(lambda: read_trajectory(path))
    _expect_clean(lambda: read_trajectory(path, allow_torn_tail=True))


@pytest.fixture(scope="module")
def recording_text(tmp_path_factory) -> tuple[str, str]:
    """A real recording (CSV text and sidecar text) of a short replay."""
    from qp_bimanual.recorder import meta_path_for

    tmp = tmp_path_factory.mktemp("recording")
    log = tmp / "run.csv"
    assert main(["replay", str(small_csv(tmp)), "--headless", "--log", str(log)]) == 0
    return log.read_text(), meta_path_for(log).read_text()


@FUZZ
@given(
    cut=st.integers(0, 10**6),
    edits=st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(",\n\"x_.-e9 ")), max_size=3),
    sidecar=st.one_of(st.none(), st.sampled_from(["", "[]", "5", "{", '{"joint_names": 5}',
                                                  '{"joint_names": [1, 2]}', "NaN"])),
)  # fmt: skip
def test_mutated_recordings_read_or_raise_the_project_error(
    tmp_path: Path, recording_text: tuple[str, str], cut: int, edits: list, sidecar: str | None
) -> None:
    """Cut anywhere (a torn tail), edited, or with a hostile sidecar: a recording reads
    back (intact rows, a warning for a torn tail) or raises TrajectoryFileError."""
    from qp_bimanual.recorder import meta_path_for, read_recording

    text, meta = recording_text
    chars = list(text[: cut % (len(text) + 1)])
    for position, char in edits:
        if chars:
            chars[position % len(chars)] = char
    log = tmp_path / "run.csv"
    log.write_text("".join(chars))
    meta_path_for(log).write_text(meta if sidecar is None else sidecar)
    _expect_clean(lambda: read_recording(log))


@FUZZ
@given(
    edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=8),
    cut=st.one_of(st.none(), st.integers(0, 10**6)),
    compressed=st.booleans(),
)
def test_mutated_npz_loads_or_raises_the_project_error(
    tmp_path: Path, edits: list[tuple[int, int]], cut: int | None, compressed: bool
) -> None:
    path = tmp_path / "gen.npz"
    (np.savez_compressed if compressed else np.savez)(path, **trajectory_arrays(50))
    data = bytearray(path.read_bytes())
    for position, value in edits:
        data[position % len(data)] = value
    if cut is not None:
        data = data[: cut % (len(data) + 1)]
    path.write_bytes(bytes(data))
    _expect_clean(lambda: read_trajectory(path))


_TOML_VALUE = st.recursive(
    st.one_of(st.booleans(), st.integers(-(2**70), 2**70), st.floats(), st.text(max_size=8)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)
_RECORD_KEYS = [
    "name", "urdf", "end_effectors", "joint_groups", "locked_joints", "ready_posture",
    "velocity_limits", "default_velocity_limit", "acceleration_limits",
    "default_acceleration_limit", "self_collision", "tracking_to_world", "motion_scale",
]  # fmt: skip


@FUZZ
@given(
    changes=st.lists(
        st.tuples(
            st.sampled_from(_RECORD_KEYS),
            st.one_of(st.none(), st.sampled_from(["left", "right", "waist", "left_arm",
                                                  "rpy", "pairs", "margin", "enabled"])),
            _TOML_VALUE,
        ),
        min_size=1,
        max_size=3,
    )
)  # fmt: skip
def test_random_robot_record_tables_parse_or_raise_the_project_error(changes: list) -> None:
    data = record_data()
    for key, sub, value in changes:
        if sub is not None and isinstance(data.get(key), dict):
            data[key][sub] = value
        else:
            data[key] = value
    _expect_clean(lambda: parse_description(data, QPB_RECORD))


@FUZZ
@given(text=st.text(max_size=200))
def test_random_record_text_loads_or_raises_the_project_error(tmp_path: Path, text: str) -> None:
    path = tmp_path / "gen.toml"
    path.write_text(text, encoding="utf-8")
    _expect_clean(lambda: load_description(path))


_JSON_VALUE = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(10**20), 10**20), st.floats(),
              st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=10,
)  # fmt: skip
_HEADER_KEYS = ["format", "labels", "window", "rate_hz", "hidden_size", "features",
                "normalisation", "calibration", "train_config", "metrics", "layers"]  # fmt: skip


@pytest.fixture(scope="module")
def shipped_header() -> dict:
    return model_header()


@FUZZ
@given(
    replace=st.one_of(st.none(), _JSON_VALUE),
    changes=st.dictionaries(st.sampled_from(_HEADER_KEYS), _JSON_VALUE, max_size=3),
)
def test_random_model_headers_load_or_raise_the_project_error(
    tmp_path: Path, shipped_header: dict, replace: object, changes: dict
) -> None:
    header = {**shipped_header, **changes} if replace is None else replace
    path = write_model(tmp_path / "gen.npz", json.dumps(header))
    _expect_clean(lambda: load_checkpoint(path))
