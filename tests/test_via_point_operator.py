"""Family-B simulated operators (qp_bimanual.operators.via_point_operator)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from qp_bimanual.actions import ACTION_LABELS, NULL_LABEL
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.input.trajectory_file import HandTrajectory, read_trajectory
from qp_bimanual.operators.via_point_operator import (
    HAND_FIXED,
    HAND_SEEKING,
    MIN_JERK_PEAK,
    MinJerkPath,
    ViaPointConfig,
    ViaPointOperator,
    ViaPointStyle,
    class_counts,
    draw_style,
    generate_dataset_b,
)

MINUTES_3 = 180.0  # s


def _segments(traj: HandTrajectory, label: str) -> list[slice]:
    """Maximal runs of samples carrying ``label``."""
    hit = np.array([lb == label for lb in traj.labels], dtype=int)
    edges = np.flatnonzero(np.diff(np.r_[0, hit, 0]))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2]) if b - a >= 5]


@pytest.fixture(scope="module")
def default_run() -> tuple[ViaPointOperator, HandTrajectory]:
    op = ViaPointOperator.from_seed(3)
    return op, op.generate(MINUTES_3, 100.0)


@pytest.fixture(scope="module")
def still_run() -> tuple[ViaPointOperator, HandTrajectory]:
    style = ViaPointStyle(tremor_rms_m=0.0, drift_rms_m=0.0, rotation_tremor_rad=0.0)
    style = dataclasses.replace(style, rotation_drift_rad=0.0)
    op = ViaPointOperator(style, seed=11)
    return op, op.generate(MINUTES_3, 100.0)


def test_same_seed_same_recording_other_seed_differs() -> None:
    """generate is deterministic in (style, seed, arguments); another seed differs."""
    a = ViaPointOperator.from_seed(5).generate(20.0, 100.0, 0.1, 0.05)
    b = ViaPointOperator.from_seed(5).generate(20.0, 100.0, 0.1, 0.05)
    c = ViaPointOperator.from_seed(6).generate(20.0, 100.0, 0.1, 0.05)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.position, b.position)
    assert np.array_equal(a.quaternion, b.quaternion) and a.labels == b.labels
    assert a.position.shape != c.position.shape or not np.allclose(a.position, c.position)


def test_every_label_present_and_roughly_balanced(default_run) -> None:
    """A 3-minute run uses only ACTION_LABELS, has every label ≥ 3 % and null 25–37 %."""
    _, traj = default_run
    assert set(traj.labels) <= set(ACTION_LABELS)
    counts = class_counts(traj.labels)
    shares = {k: v / len(traj) for k, v in counts.items()}
    assert min(shares.values()) >= 0.03, shares
    assert 0.25 <= shares[NULL_LABEL] <= 0.37, shares


def test_positions_continuous_and_quaternions_sign_continuous(default_run) -> None:
    """At 100 Hz no hand jumps more than 3 cm (3 m/s) and quaternions never flip sign."""
    _, traj = default_run
    steps = np.linalg.norm(np.diff(traj.position, axis=0), axis=2)
    assert steps.max() < 0.03
    dots = np.einsum("nsk,nsk->ns", traj.quaternion[1:], traj.quaternion[:-1])
    assert dots.min() > 0.9
    assert np.allclose(np.linalg.norm(traj.quaternion, axis=2), 1.0)


def test_via_point_path_rests_at_ends_and_passes_via_points_moving() -> None:
    """A via-point min-jerk path: zero speed at its ends, through every via point with
    non-zero velocity, and a one-segment path peaks at 1.875·D/T."""
    times = [0.0, 0.4, 1.0]
    points = np.array([[0.0, 0.0, 0.0], [0.1, 0.05, 0.0], [0.3, 0.0, 0.1]])
    path = MinJerkPath(times, points)
    assert np.allclose(path.velocity([0.0, 1.0]), 0.0, atol=1e-12)
    assert np.allclose(path.position(times), points, atol=1e-12)
    assert np.linalg.norm(path.velocity(0.4)) > 0.1
    single = MinJerkPath([0.0, 0.8], np.array([[0.0], [0.4]]))
    peak = np.abs(single.velocity(np.linspace(0.0, 0.8, 801))).max()
    assert peak == pytest.approx(MIN_JERK_PEAK * 0.4 / 0.8, rel=1e-6)
    imposed = MinJerkPath(times, points, {1: np.array([0.2, 0.0, 0.0])})
    assert np.allclose(imposed.velocity(0.4), [[0.2, 0.0, 0.0]], atol=1e-9)


def test_hand_fixed_still_hand_moves_only_by_its_noise(default_run) -> None:
    """In <h>_hand_fixed the named hand stays within its noise + 2 mm while the other
    hand moves ≥ 1 cm."""
    op, traj = default_run
    s = op.style
    bound = 4.0 * s.tremor_rms_m + 3.0 * s.drift_rms_m + 0.002
    seen = 0
    for side in SIDES:
        for seg in _segments(traj, HAND_FIXED[side]):
            still = traj.position[seg, side]
            worker = traj.position[seg, side.other]
            assert np.linalg.norm(still - np.median(still, axis=0), axis=1).max() < bound
            assert np.linalg.norm(np.diff(worker, axis=0), axis=1).sum() > 0.01
            seen += 1
    assert seen >= 4


def test_fixed_offset_keeps_the_hand_distance(default_run) -> None:
    """fixed_offset keeps the hand distance within noise + 3 mm while the hands move > 10 cm."""
    op, traj = default_run
    bound = 6.0 * op.style.tremor_rms_m + 4.0 * op.style.drift_rms_m + 0.003
    segments = _segments(traj, "fixed_offset")
    assert len(segments) >= 3
    for seg in segments:
        d = np.linalg.norm(traj.position[seg, 0] - traj.position[seg, 1], axis=1)
        assert np.abs(d - np.median(d)).max() < bound
        travel = np.linalg.norm(traj.position[seg][-1] - traj.position[seg][0], axis=1)
        path = np.linalg.norm(np.diff(traj.position[seg], axis=0), axis=2).sum(axis=0)
        assert max(travel.max(), path.min()) > 0.10


def test_zero_tremor_operator_holds_exactly_still(still_run) -> None:
    """With zero tremor and drift the holding / waiting hand is bit-for-bit still."""
    _, traj = still_run
    checked = 0
    for side in SIDES:
        for seg in _segments(traj, HAND_FIXED[side]):
            assert np.ptp(traj.position[seg, side], axis=0).max() == 0.0
            assert np.ptp(traj.quaternion[seg, side], axis=0).max() == 0.0
            checked += 1
        for seg in _segments(traj, HAND_SEEKING[side]):
            assert np.ptp(traj.position[seg, side.other], axis=0).max() == 0.0
            checked += 1
    assert checked >= 10


def test_seeking_is_fast_and_the_other_hand_still(default_run) -> None:
    """Seeking reaches peak at 0.3–2 m/s over 0.1–0.7 m while the other hand stays within
    its noise."""
    op, traj = default_run
    s = op.style
    bound = 4.0 * s.tremor_rms_m + 3.0 * s.drift_rms_m + 0.002
    for side in SIDES:
        for seg in _segments(traj, HAND_SEEKING[side]):
            p = traj.position[seg, side]
            speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(traj.t[seg])
            assert 0.3 < speed.max() < 2.0
            assert 0.1 < np.linalg.norm(p[-1] - p[0]) < 0.7
            other = traj.position[seg, side.other]
            assert np.linalg.norm(other - np.median(other, axis=0), axis=1).max() < bound


@pytest.mark.parametrize("rate", [50.0, 250.0])
def test_rates_jitter_and_drops(rate: float) -> None:
    """50 and 250 Hz with jitter and drops give strictly increasing t and valid samples."""
    op = ViaPointOperator.from_seed(8)
    traj = op.generate(30.0, rate, jitter=0.3, drop_probability=0.2)
    assert np.all(np.diff(traj.t) > 0.0)
    assert 0.7 * 30.0 * rate < len(traj) < 0.9 * 30.0 * rate
    assert traj.valid.all() and set(traj.labels) <= set(ACTION_LABELS)
    steps = np.linalg.norm(np.diff(traj.position, axis=0), axis=2) / np.diff(traj.t)[:, None]
    assert steps.max() < 4.0  # m/s


def test_motion_and_noise_are_functions_of_time() -> None:
    """Sampling the same instants alone or inside a bigger, shuffled batch gives the same
    poses and labels."""
    op = ViaPointOperator.from_seed(2)
    t = np.array([0.5, 3.25, 7.0, 11.1])
    p1, q1, l1 = op.sample(t)
    big = np.concatenate([np.linspace(0.0, 12.0, 500), t[::-1]])
    p2, q2, l2 = op.sample(big)
    assert np.allclose(p1, p2[-1:-5:-1], atol=1e-12)
    assert np.allclose(np.abs(np.einsum("nsk,nsk->ns", q1, q2[-1:-5:-1])), 1.0)
    assert l1 == l2[-1:-5:-1]


def test_left_handed_operator_seeks_mostly_with_the_left_hand() -> None:
    """A left-handed operator's seeking is mostly (> 55 %) done by the left hand."""
    style = dataclasses.replace(ViaPointStyle(), dominant=Side.LEFT)
    traj = ViaPointOperator(style, seed=4).generate(MINUTES_3, 50.0)
    counts = class_counts(traj.labels)
    left, right = counts["left_hand_seeking"], counts["right_hand_seeking"]
    assert left / (left + right) > 0.55


def test_population_covers_the_invariance_ranges() -> None:
    """Drawn styles span tempo ×0.5–×2, tremor from exactly 0 to ~4 mm, both bands and
    about 30 % left-handers."""
    config = ViaPointConfig()
    rng = np.random.default_rng(0)
    styles = [draw_style(config, rng) for _ in range(400)]
    tempo = np.array([s.tempo for s in styles])
    tremor = np.array([s.tremor_rms_m for s in styles])
    assert tempo.min() < 0.6 and tempo.max() > 1.7 and (tempo >= 0.5).all() and (tempo <= 2).all()
    assert (tremor == 0.0).sum() > 20 and tremor.max() > 0.0035
    assert any(s.essential_tremor and 4 <= s.tremor_hz <= 8 for s in styles)
    assert all(8 <= s.tremor_hz <= 12 for s in styles if not s.essential_tremor)
    left = sum(s.dominant is Side.LEFT for s in styles) / len(styles)
    assert 0.22 < left < 0.38


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"tremor_rms_m": (0.004, 0.001)}, "tremor_rms_m"),
        ({"separation_m": (0.01, 0.6)}, "separation_m"),
        ({"left_handed_share": 1.5}, "left_handed_share"),
        ({"tempo": (0.5,)}, "tempo"),
        ({"null_share": "a lot"}, "null_share"),
        ({"reaction_time_s": (float("nan"), 0.3)}, "reaction_time_s"),
    ],
)
def test_bad_config_names_the_field(kwargs: dict, name: str) -> None:
    """An invalid ViaPointConfig value raises ConfigError naming the field."""
    with pytest.raises(ConfigError, match=name):
        ViaPointConfig(**kwargs)


def test_bad_generate_arguments_raise_config_error() -> None:
    """Non-positive durations / rates and out-of-range jitter / drop raise ConfigError."""
    op = ViaPointOperator.from_seed(1)
    for kwargs in (
        {"duration_s": 0.0},
        {"rate_hz": -5.0},
        {"jitter": 1.5},
        {"drop_probability": 1.0},
    ):
        args = {"duration_s": 1.0, "rate_hz": 100.0, **kwargs}
        with pytest.raises(ConfigError, match=next(iter(kwargs))):
            op.generate(**args)


def test_dataset_writer_is_deterministic_and_consistent(tmp_path) -> None:
    """generate_dataset_b writes readable labelled CSVs and a manifest matching them."""
    paths = generate_dataset_b(tmp_path / "a", operators=2, minutes=0.2, seed=9, rate_hz=50.0)
    again = generate_dataset_b(tmp_path / "b", operators=2, minutes=0.2, seed=9, rate_hz=50.0)
    assert [p.name for p in paths] == ["operator_000.csv", "operator_001.csv"]
    assert all(p.read_bytes() == q.read_bytes() for p, q in zip(paths, again))
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["family"] == "B" and manifest["generator"] == "via_point"
    for record, path in zip(manifest["operator_records"], paths):
        traj = read_trajectory(path)
        assert record["file"] == path.name and record["samples"] == len(traj)
        assert record["class_counts"] == class_counts(traj.labels)
    assert manifest["totals"]["samples"] == sum(r["samples"] for r in manifest["operator_records"])


def test_cli_family_b_writes_data_the_classifier_loader_reads(tmp_path) -> None:
    """`generate-data --family b` writes CSVs + manifest that load_sequences reads."""
    from qp_bimanual.classifier.dataset import load_sequences
    from qp_bimanual.cli import main

    out = tmp_path / "data"
    args = ["generate-data", "--family", "b", "--operators", "3", "--minutes", "0.3"]
    assert main([*args, "--seed", "2", "--out", str(out)]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["family"] == "B" and len(manifest["operator_records"]) == 3
    sequences = load_sequences([out], 100.0)
    operators = sorted(s.operator for s in sequences)  # the loader may prefix the folder
    assert [op.rsplit("/", 1)[-1] for op in operators] == ["operator_0", "operator_1", "operator_2"]
    assert all(len(s.sample_labels) > 0 for s in sequences)
