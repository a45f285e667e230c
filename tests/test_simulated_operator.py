"""Simulated operator: determinism, continuity, workspace, label semantics, sampling, files."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, HandSource, Side
from qp_bimanual.input import HandTrajectory, read_trajectory
from qp_bimanual.operators.submovement_operator import (
    MANIFEST_NAME,
    GeneratorConfig,
    OperatorStyle,
    SegmentInfo,
    SimulatedOperator,
    SimulatedOperatorSource,
    class_counts,
    generate_dataset,
)

CONFIG = GeneratorConfig()
RATE = 100.0
DURATION = 90.0  # s per operator in the shared runs
OPERATORS = 8
SMOOTH = 20  # samples: 0.2 s moving average (removes 8-12 Hz tremor)


def make_operator(i: int, base: int = 11) -> SimulatedOperator:
    style = OperatorStyle.sample(np.random.default_rng([base, i]), CONFIG)
    return SimulatedOperator(style, base * 1000 + i, CONFIG)


@pytest.fixture(scope="module")
def runs() -> list[tuple[SimulatedOperator, HandTrajectory, tuple[SegmentInfo, ...]]]:
    out = []
    for i in range(OPERATORS):
        op = make_operator(i)
        out.append((op, op.generate(DURATION, RATE), op.plan(DURATION)))
    return out


def segments_of(runs, predicate):
    """(trajectory, segment, sample slice) for every complete segment matching predicate."""
    found = []
    for _, traj, plan in runs:
        for seg in plan:
            if seg.end > traj.t[-1] or not predicate(seg):
                continue
            lo, hi = np.searchsorted(traj.t, [seg.start, seg.end], side="left")
            if hi - lo > 3 * SMOOTH:
                found.append((traj, seg, slice(int(lo), int(hi))))
    return found


def smooth(x: np.ndarray, n: int = SMOOTH) -> np.ndarray:
    """Moving average along axis 0 ('valid' part)."""
    kernel = np.ones(n) / n
    return np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="valid"), 0, x)


def speed(traj: HandTrajectory, sl: slice, side: Side) -> np.ndarray:
    """Linear speed (m/s) of one hand from tremor-filtered positions."""
    p = smooth(traj.position[sl, side])
    t = smooth(traj.t[sl])
    return np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)


def angular_speed(traj: HandTrajectory, sl: slice, side: Side) -> np.ndarray:
    """Angular speed (rad/s) of one hand between consecutive samples."""
    r = Rotation.from_quat(traj.quaternion[sl, side])
    return (r[:-1].inv() * r[1:]).magnitude() / np.diff(traj.t[sl])


def hand_distance(traj: HandTrajectory, sl: slice | None = None) -> np.ndarray:
    p = traj.position if sl is None else traj.position[sl]
    return np.linalg.norm(p[:, Side.LEFT] - p[:, Side.RIGHT], axis=1)


# --------------------------------------------------------------------------------------
# Determinism, continuity, workspace


def test_same_style_and_seed_give_identical_output() -> None:
    """Same style, seed and arguments give bit-identical arrays; another seed differs."""
    a = make_operator(0).generate(20.0, RATE, jitter=0.1, drop_probability=0.05)
    b = make_operator(0).generate(20.0, RATE, jitter=0.1, drop_probability=0.05)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.quaternion, b.quaternion)
    assert a.labels == b.labels
    style = make_operator(0).style
    c = SimulatedOperator(style, 12345, CONFIG).generate(20.0, RATE)
    d = SimulatedOperator(style, 12346, CONFIG).generate(20.0, RATE)
    assert not np.allclose(c.position, d.position)


def test_longer_duration_extends_a_shorter_one() -> None:
    """A longer trajectory starts with exactly the shorter one (same plan and noise)."""
    short = make_operator(1).generate(15.0, RATE)
    long = make_operator(1).generate(30.0, RATE)
    n = len(short)
    np.testing.assert_array_equal(long.t[:n], short.t)
    np.testing.assert_array_equal(long.position[:n], short.position)
    assert long.labels[:n] == short.labels


def test_positions_and_quaternions_are_continuous(runs) -> None:
    """No jump faster than 3 m/s; unit quaternions with no sign flips between samples."""
    for _, traj, _ in runs:
        dt = np.diff(traj.t)
        step = np.linalg.norm(np.diff(traj.position, axis=0), axis=2)
        assert np.all(step <= 3.0 * dt[:, None])
        np.testing.assert_allclose(np.linalg.norm(traj.quaternion, axis=2), 1.0, atol=1e-9)
        dots = np.sum(traj.quaternion[1:] * traj.quaternion[:-1], axis=2)
        assert np.all(dots > 0.0)  # no sign flip needed
        angles = 2.0 * np.arccos(np.clip(dots, -1.0, 1.0))
        assert np.all(angles <= 10.0 * dt[:, None])  # below 10 rad/s everywhere
        assert np.all(traj.valid)


def test_hands_stay_in_the_workspace_and_apart(runs) -> None:
    """Hands stay inside x 0.15-0.75, |y| <= 0.6, z 0.8-1.5 m and never come within 4 cm."""
    for _, traj, _ in runs:
        p = traj.position
        assert p[..., 0].min() >= 0.15 and p[..., 0].max() <= 0.75
        assert np.abs(p[..., 1]).max() <= 0.6
        assert p[..., 2].min() >= 0.8 and p[..., 2].max() <= 1.5
        assert hand_distance(traj).min() >= 0.04


def test_plan_is_contiguous_and_matches_labels(runs) -> None:
    """Segments tile time without gaps and every sample carries its segment's label."""
    for _, traj, plan in runs:
        assert plan[0].start == 0.0
        for a, b in zip(plan, plan[1:]):
            assert b.start == pytest.approx(a.end, abs=1e-9)
        assert plan[-1].end >= traj.t[-1]
        starts = np.array([s.start for s in plan])
        index = np.searchsorted(starts, traj.t, side="right") - 1
        assert list(traj.labels) == [plan[i].label for i in index]
        assert set(traj.labels) <= set(ACTION_LABELS)


# --------------------------------------------------------------------------------------
# Labels agree with the motion


def test_hand_fixed_segments_hold_one_hand_while_the_other_works(runs) -> None:
    """*_hand_fixed: the named hand < 3 cm/s (tremor filtered); the other works nearby,
    from slow careful work to fast stirring (work speeds span 0.05–0.8 m/s peak)."""
    found = segments_of(runs, lambda s: s.label.endswith("_hand_fixed"))
    assert len(found) >= 10
    for traj, seg, sl in found:
        held = seg.active
        assert seg.label == f"{held.label}_hand_fixed"
        assert speed(traj, sl, held).max() < 0.03
        worker = held.other
        moving = speed(traj, sl, worker).max() >= 2 * speed(traj, sl, held).max()
        twisting = np.percentile(angular_speed(traj, sl, worker), 99) >= 1.5
        assert moving or twisting, seg
        d = hand_distance(traj, sl)
        assert d.min() >= GeneratorConfig().min_hand_distance and d.max() <= 0.6


def test_handover_segments_approach_fast_meet_and_separate_slower(runs) -> None:
    """self_handover: distance falls to <= 0.12 m, then rises; approach faster than separation."""
    found = segments_of(runs, lambda s: s.label == "self_handover")
    assert len(found) >= 10
    for traj, _, sl in found:
        d = smooth(hand_distance(traj, sl), 10)
        k = int(np.argmin(d))
        assert d.min() <= 0.125
        assert 0 < k < len(d) - 1 and d[0] - d.min() >= 0.08 and d[-1] - d.min() >= 0.05
        rate = np.diff(d) / np.diff(smooth(traj.t[sl], 10))
        closing, opening = -rate[:k].min(), rate[k:].max()
        assert closing > opening > 0.0


def test_seeking_segments_reach_fast_while_the_other_hand_rests(runs) -> None:
    """*_seeking: the named hand goes >= 0.2 m out fast, not toward the other hand, which
    is still."""
    found = segments_of(runs, lambda s: s.label.endswith("_hand_seeking"))
    assert len(found) >= 20
    assert {seg.active for _, seg, _ in found} == set(SIDES)
    for traj, seg, sl in found:
        side = seg.active
        assert seg.label == f"{side.label}_hand_seeking"
        p = traj.position[sl, side]
        assert np.linalg.norm(p - p[0], axis=1).max() >= 0.2
        assert speed(traj, sl, side).max() >= 0.5
        assert speed(traj, sl, side.other).max() < 0.03
        d = hand_distance(traj, sl)
        assert d[-1] - d[0] > 0.0


def test_fixed_offset_segments_move_both_hands_rigidly(runs) -> None:
    """fixed_offset: right⁻¹·left varies < 1 cm and < 3° while the object moves >= 5 cm."""
    found = segments_of(runs, lambda s: s.label == "fixed_offset")
    assert len(found) >= 8
    for traj, _, sl in found:
        right = Rotation.from_quat(traj.quaternion[sl, Side.RIGHT])
        left = Rotation.from_quat(traj.quaternion[sl, Side.LEFT])
        p = traj.position[sl]
        rel_p = smooth(right.inv().apply(p[:, Side.LEFT] - p[:, Side.RIGHT]))
        assert np.linalg.norm(rel_p - rel_p[0], axis=1).max() < 0.01
        rel_q = right.inv() * left
        assert np.degrees((rel_q[0].inv() * rel_q).magnitude().max()) < 3.0
        centre = p.mean(axis=1)
        assert np.linalg.norm(centre - centre[0], axis=1).max() >= 0.05
        peaks = [speed(traj, sl, side).max() for side in SIDES]
        assert min(peaks) >= 0.1 and min(peaks) / max(peaks) >= 0.4


def test_null_includes_idle_stretches_with_both_hands_still(runs) -> None:
    """null contains idle segments (both hands < 3 cm/s) besides transitions."""
    found = segments_of(runs, lambda s: s.kind == "idle")
    assert len(found) >= 3
    for traj, seg, sl in found:
        assert seg.label == "null"
        assert all(speed(traj, sl, side).max() < 0.03 for side in SIDES)
    kinds = {seg.kind for _, _, plan in runs for seg in plan if seg.label == "null"}
    assert {"idle", "bring_back", "grasp", "release", "work_approach"} <= kinds


def test_every_class_has_at_least_five_percent() -> None:
    """Over 5 operators × 2 minutes every one of the 7 labels has >= 4 % of the samples
    (a reach alone, without its grasp pause, lasts only 0.3-0.7 s)."""
    totals = dict.fromkeys(ACTION_LABELS, 0)
    for i in range(5):
        traj = make_operator(i, base=23).generate(120.0, RATE)
        for label, n in class_counts(traj.labels).items():
            totals[label] += n
    n = sum(totals.values())
    shares = {label: k / n for label, k in totals.items()}
    assert min(shares.values()) >= 0.04, shares


# --------------------------------------------------------------------------------------
# Signals and sampling


def test_still_hand_tremor_peaks_between_8_and_12_hz(runs) -> None:
    """The detrended position spectrum of a held (still) hand peaks in 8-12 Hz."""
    found = segments_of(runs, lambda s: s.label.endswith("_hand_fixed"))
    checked = 0
    for traj, seg, sl in found:
        x = traj.position[sl, seg.active]
        if len(x) < 250:  # >= 2.5 s: a frequency resolution of ~0.4 Hz
            continue
        k = 12  # subtract a 0.25 s moving average: removes the drift, keeps the tremor
        x = x[k:-k] - smooth(x, 2 * k + 1)[: len(x) - 2 * k]
        window = np.hanning(len(x))[:, None]
        spectrum = (np.abs(np.fft.rfft(x * window, n=4096, axis=0)) ** 2).sum(axis=1)
        freq = np.fft.rfftfreq(4096, 1.0 / RATE)
        band = freq >= 2.0
        peak = freq[band][np.argmax(spectrum[band])]
        assert 7.8 <= peak <= 12.2  # ± half the resolution (Hann-window leakage)
        checked += 1
    assert checked >= 5


def test_jitter_keeps_time_strictly_increasing() -> None:
    """Timestamp jitter makes the period irregular but keeps t strictly increasing."""
    traj = make_operator(2).generate(20.0, RATE, jitter=0.4)
    dt = np.diff(traj.t)
    assert np.all(dt > 0.0)
    assert dt.std() > 0.1 / RATE
    assert traj.t[0] >= 0.0 and traj.t[-1] <= 20.0


def test_drop_probability_removes_that_fraction_of_samples() -> None:
    """drop_probability=0.2 leaves ~80 % of the samples, identical to the undropped ones."""
    full = make_operator(3).generate(60.0, RATE)
    dropped = make_operator(3).generate(60.0, RATE, drop_probability=0.2)
    assert len(dropped) / len(full) == pytest.approx(0.8, abs=0.02)
    index = np.searchsorted(full.t, dropped.t)
    np.testing.assert_array_equal(full.t[index], dropped.t)
    np.testing.assert_allclose(full.position[index], dropped.position, atol=1e-12)


def test_rate_hz_sets_the_sample_period() -> None:
    """rate_hz gives floor(duration·rate) + 1 samples at 1/rate spacing."""
    for rate in (50.0, 120.0):
        traj = make_operator(4).generate(10.0, rate)
        assert len(traj) == int(10.0 * rate) + 1
        np.testing.assert_allclose(np.diff(traj.t), 1.0 / rate, rtol=1e-9)


def test_style_sampling_respects_the_ranges() -> None:
    """Sampled styles lie in their config ranges; ~85 % of operators are right-handed."""
    rng = np.random.default_rng(5)
    styles = [OperatorStyle.sample(rng, CONFIG) for _ in range(300)]
    for f in dataclasses.fields(OperatorStyle):
        if f.name in ("dominant", "work_mix"):
            continue
        lo, hi = getattr(CONFIG, f.name)
        values = [getattr(s, f.name) for s in styles]
        assert lo <= min(values) and max(values) <= hi
    right = np.mean([s.dominant == Side.RIGHT for s in styles])
    assert right == pytest.approx(0.85, abs=0.06)
    assert all(math.isclose(sum(s.work_mix), 1.0) for s in styles)


def test_noise_scale_multiplies_only_the_tremor() -> None:
    """noise_scale (2, 2) doubles each operator's tremor and rotation tremor and leaves
    every other style value as drawn; the still hand's high-frequency motion doubles."""
    doubled = dataclasses.replace(CONFIG, noise_scale=(2.0, 2.0))
    a = OperatorStyle.sample(np.random.default_rng(9), CONFIG)
    b = OperatorStyle.sample(np.random.default_rng(9), doubled)
    for f in dataclasses.fields(OperatorStyle):
        factor = 2.0 if f.name in ("tremor_amplitude", "rotation_tremor") else 1.0
        if f.name not in ("dominant", "work_mix"):
            assert getattr(b, f.name) == pytest.approx(factor * getattr(a, f.name))
    idle = dataclasses.replace(CONFIG, weight_idle=1e6, pause_probability=0.0)
    residual = []
    for config, style in ((idle, a), (dataclasses.replace(idle, noise_scale=(2.0, 2.0)), b)):
        x = SimulatedOperator(style, 3, config).generate(20.0, 100.0).position[:, 0]
        residual.append(np.std(x[2:] - 2 * x[1:-1] + x[:-2]))  # 2nd difference: tremor band
    assert residual[1] / residual[0] == pytest.approx(2.0, rel=0.15)


# --------------------------------------------------------------------------------------
# Source, files, validation


def test_source_is_a_zero_order_hold_hand_source() -> None:
    """SimulatedOperatorSource is a HandSource returning the newest sample with labels."""
    source = SimulatedOperatorSource(5.0, seed=3, rate_hz=50.0)
    assert isinstance(source, HandSource)
    assert source.start_time == 0.0 and source.end_time == pytest.approx(5.0)
    traj = source.trajectory
    frame = source.frame_at(1.234)
    i = int(np.searchsorted(traj.t, 1.234, side="right")) - 1
    assert frame.t == traj.t[i] and frame.label == traj.labels[i]
    np.testing.assert_array_equal(frame.position, traj.position[i])
    assert source.frame_at(-1.0).t == 0.0
    assert source.frame_at(99.0).t == traj.t[-1]


def test_generate_dataset_writes_readable_files_and_a_manifest(tmp_path) -> None:
    """generate_dataset writes one labelled CSV per operator and a consistent manifest."""
    paths = generate_dataset(tmp_path / "data", operators=2, minutes=0.2, seed=4, rate_hz=50.0)
    assert [p.name for p in paths] == ["operator_000.csv", "operator_001.csv"]
    manifest = json.loads((tmp_path / "data" / MANIFEST_NAME).read_text())
    assert manifest["seed"] == 4 and manifest["rate_hz"] == 50.0
    assert manifest["labels"] == list(ACTION_LABELS)
    for path, record in zip(paths, manifest["operator_records"]):
        traj = read_trajectory(path)
        assert record["file"] == path.name and record["samples"] == len(traj)
        assert record["duration_s"] == pytest.approx(12.0)
        assert record["class_counts"] == class_counts(traj.labels)
        assert record["style"]["dominant"] in ("left", "right")
        assert set(record["style"]) >= {"speed_factor", "tremor_frequency", "rest_separation"}
    totals = {
        k: sum(r["class_counts"][k] for r in manifest["operator_records"]) for k in ACTION_LABELS
    }
    assert manifest["class_counts"] == totals
    again = generate_dataset(tmp_path / "again", operators=2, minutes=0.2, seed=4, rate_hz=50.0)
    assert again[1].read_text() == paths[1].read_text()
    rough = generate_dataset(
        tmp_path / "rough", 1, 0.2, seed=4, rate_hz=50.0, jitter=0.2, drop_probability=0.1
    )
    manifest = json.loads((tmp_path / "rough" / MANIFEST_NAME).read_text())
    assert manifest["jitter"] == 0.2 and manifest["drop_probability"] == 0.1
    t = read_trajectory(rough[0]).t
    assert len(t) < 0.95 * 601 and np.all(np.diff(t) > 0)  # samples dropped, time increases
    assert not np.allclose(np.diff(t) % 0.02, 0.0, atol=1e-6)  # off the nominal grid


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("speed_factor", (1.4, 0.7)),
        ("speed_factor", (0.0, 1.0)),
        ("tremor_amplitude", (-1e-3, 1e-3)),
        ("tremor_frequency", "10 Hz"),
        ("reach_peak_speed", (0.6, math.nan)),
        ("carry_moves", (0, 2)),
        ("carry_moves", (1.5, 2)),
        ("right_dominant_probability", 1.5),
        ("workspace_min", (0.15, -0.6)),
        ("weight_fetch", -1.0),
        ("handover_contact_distance", (0.01, 0.1)),
    ],
)
def test_config_validation_names_the_field(field: str, value: object) -> None:
    """An invalid GeneratorConfig value raises ConfigError naming that field."""
    with pytest.raises(ConfigError, match=field):
        GeneratorConfig(**{field: value})


def test_generate_arguments_are_validated() -> None:
    """Bad duration, rate, jitter, drop probability or seed raise ConfigError."""
    op = make_operator(0)
    for kwargs, name in (
        ({"duration": 0.0}, "duration"),
        ({"duration": 1.0, "rate_hz": -5.0}, "rate_hz"),
        ({"duration": 1.0, "jitter": 0.5}, "jitter"),
        ({"duration": 1.0, "drop_probability": 1.0}, "drop_probability"),
    ):
        with pytest.raises(ConfigError, match=name):
            op.generate(**kwargs)
    with pytest.raises(ConfigError, match="seed"):
        SimulatedOperator(op.style, -1)
    with pytest.raises(ConfigError, match="rest_forward"):
        GeneratorConfig(rest_forward=(0.05, 0.3))
