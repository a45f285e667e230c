"""Family-C simulated operators (qp_bimanual.operators.feedback_operator)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from qp_bimanual.actions import ACTION_LABELS, NULL_LABEL
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.input.trajectory_file import HandTrajectory, read_trajectory
from qp_bimanual.operators import FeedbackConfig, FeedbackOperator, generate_dataset_c
from qp_bimanual.operators.feedback_operator import (
    FIXED_OFFSET,
    HAND_FIXED,
    HAND_SEEKING,
    MANIFEST_NAME,
    SELF_HANDOVER,
    draw_style,
)

MINUTES_3 = 180.0  # s
NOISY_SEED = 3  # a right-handed operator with tremor (from_seed)
STILL_SEED = 2  # a "still" operator: no noise of any kind


def _segments(traj: HandTrajectory, label: str, min_samples: int = 5) -> list[slice]:
    """Maximal runs of samples carrying ``label`` that end before the recording does."""
    hit = np.array([lb == label for lb in traj.labels], dtype=int)
    edges = np.flatnonzero(np.diff(np.r_[0, hit, 0]))
    n = len(traj)
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_samples and b < n]


def _speed(traj: HandTrajectory) -> np.ndarray:
    """(n, 2) hand speeds [m/s] over ±5 samples (averages the ~10 Hz tremor out)."""
    p, t = traj.position, traj.t
    v = np.zeros(p.shape[:2])
    v[5:-5] = np.linalg.norm(p[10:] - p[:-10], axis=2) / (t[10:] - t[:-10])[:, None]
    return v


def _spread(p: np.ndarray) -> float:
    """95th percentile distance [m] of positions (m, 3) from their median."""
    return float(np.percentile(np.linalg.norm(p - np.median(p, axis=0), axis=1), 95))


@pytest.fixture(scope="module")
def noisy_run() -> tuple[FeedbackOperator, HandTrajectory]:
    op = FeedbackOperator.from_seed(NOISY_SEED)
    assert not op.style.still and op.style.tremor_rms_m > 0.0
    return op, op.generate(MINUTES_3, 100.0)


def test_deterministic_given_seed() -> None:
    a = FeedbackOperator.from_seed(11).generate(20.0, 100.0, jitter=0.1, drop_probability=0.05)
    b = FeedbackOperator.from_seed(11).generate(20.0, 100.0, jitter=0.1, drop_probability=0.05)
    c = FeedbackOperator.from_seed(12).generate(20.0, 100.0, jitter=0.1, drop_probability=0.05)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.quaternion, b.quaternion)
    assert a.labels == b.labels
    assert a.position.shape != c.position.shape or not np.allclose(a.position, c.position)
    assert np.all(np.diff(a.t) > 0.0) and len(a) < 2001  # jittered, some samples dropped


def test_all_labels_and_shares(noisy_run) -> None:
    _, traj = noisy_run
    labels = np.array(traj.labels)
    shares = {lb: float(np.mean(labels == lb)) for lb in ACTION_LABELS}
    # per operator roughly 25-40 % (population mean ~35 %; single operators 28-45 %)
    assert 0.25 <= shares[NULL_LABEL] <= 0.45, shares
    for lb in ACTION_LABELS:
        assert shares[lb] > 0.003, (lb, shares)
    assert np.all(np.isfinite(traj.position)) and np.all(traj.valid)
    norms = np.linalg.norm(traj.quaternion, axis=2)
    np.testing.assert_allclose(norms, 1.0, atol=1e-9)


def test_seeking_is_fast_with_the_other_hand_still(noisy_run) -> None:
    _, traj = noisy_run
    v = _speed(traj)
    n_seen = 0
    for side in SIDES:
        for sl in _segments(traj, HAND_SEEKING[side]):
            n_seen += 1
            seeker, other = np.median(v[sl, side]), np.median(v[sl, side.other])
            assert seeker > 0.25 and seeker > 5.0 * other, (side, seeker, other)
            assert _spread(traj.position[sl, side.other]) < 0.012
            reach = np.linalg.norm(traj.position[sl.stop - 1, side] - traj.position[sl.start, side])
            assert reach > 0.1
    assert n_seen >= 2


def test_hold_keeps_the_held_hand_still(noisy_run) -> None:
    _, traj = noisy_run
    dist = np.linalg.norm(traj.position[:, 0] - traj.position[:, 1], axis=1)
    n_seen = 0
    for side in SIDES:
        for sl in _segments(traj, HAND_FIXED[side], 50):
            n_seen += 1
            held, worker = traj.position[sl, side], traj.position[sl, side.other]
            assert _spread(held) < 0.012
            assert _spread(worker) > 3.0 * _spread(held), (side, _spread(worker), _spread(held))
            assert np.median(dist[sl]) < 0.5
    assert n_seen >= 2


def test_handover_ends_apart(noisy_run) -> None:
    _, traj = noisy_run
    dist = np.linalg.norm(traj.position[:, 0] - traj.position[:, 1], axis=1)
    segs = _segments(traj, SELF_HANDOVER)
    assert segs
    for sl in segs:
        d = dist[sl]
        assert d[-1] - d.min() > 0.1, (d[0], d.min(), d[-1])
        assert d[0] - d.min() > 0.1  # it starts with the hands coming together
        assert d.min() < 0.12


def test_fixed_offset_is_rigid_and_moves(noisy_run) -> None:
    _, traj = noisy_run
    dist = np.linalg.norm(traj.position[:, 0] - traj.position[:, 1], axis=1)
    segs = _segments(traj, FIXED_OFFSET)
    assert segs
    ranges = []
    for sl in segs:
        ranges.append(np.ptp(dist[sl]))
        centre = 0.5 * (traj.position[sl, 0] + traj.position[sl, 1])
        assert np.linalg.norm(centre - centre[0], axis=1).max() >= 0.05
    assert max(ranges) < 0.02 and float(np.median(ranges)) < 0.01, ranges


def test_still_operator_holds_exactly_still() -> None:
    op = FeedbackOperator.from_seed(STILL_SEED)
    assert op.style.still
    assert op.style.tremor_rms_m == op.style.drift_rms_m == op.style.tracker_noise_m == 0.0
    traj = op.generate(75.0, 100.0, jitter=0.2)
    n_seen = 0
    for side in SIDES:
        for label, held in ((HAND_FIXED[side], side), (HAND_SEEKING[side], side.other)):
            for sl in _segments(traj, label):
                n_seen += 1
                assert np.ptp(traj.position[sl, held], axis=0).max() == 0.0, label
                assert np.ptp(traj.quaternion[sl, held], axis=0).max() == 0.0, label
    assert n_seen >= 3


def test_population_covers_invariance_ranges() -> None:
    config = FeedbackConfig(internal_rate_hz=125.0)  # coarser grid: a fast population
    seps, speeds, seek_speeds = [], [], []
    for seed in range(20):
        traj = FeedbackOperator.from_seed(100 + seed, config).generate(65.0, 50.0)
        v2 = _speed(traj)
        dist = np.linalg.norm(traj.position[:, 0] - traj.position[:, 1], axis=1)
        for side in SIDES:
            for sl in _segments(traj, HAND_FIXED[side]):
                seps.append(np.median(dist[sl]))
                speeds.append(np.percentile(v2[sl, side.other], 90))
            for sl in _segments(traj, HAND_SEEKING[side]):
                seek_speeds.append(v2[sl, side].max())
    seps, speeds = np.array(seps), np.array(speeds)
    assert seps.min() < 0.15 and seps.max() > 0.4, (seps.min(), seps.max())
    assert np.any((seps > 0.3) & (seps < 0.45) & (speeds < 0.1))  # wide, slow careful work
    assert speeds.min() < 0.1 and speeds.max() > 0.3, (speeds.min(), speeds.max())
    assert np.median(seek_speeds) > 2.0 * np.median(speeds)


def test_left_handed_operators_swap_roles() -> None:
    config = FeedbackConfig()
    styles = [draw_style(config, np.random.default_rng(s)) for s in range(200)]
    left = sum(st.dominant == "left" for st in styles) / len(styles)
    still = sum(st.still for st in styles) / len(styles)
    assert 0.15 < left < 0.35 and 0.08 < still < 0.25
    scales = [st.body_scale for st in styles]
    tempos = [st.tempo for st in styles]
    assert min(scales) < 0.85 and max(scales) > 1.2 and min(tempos) < 0.6 and max(tempos) > 1.7
    for dominant in ("left", "right"):
        style = next(st for st in styles if st.dominant == dominant and not st.still)
        op = FeedbackOperator(style, 7, config)
        episodes = op.episodes(900.0)  # the task grammar alone, no simulation
        work = [lead for _, _, kind, lead in episodes if kind == "work"]
        seek = [lead for _, _, kind, lead in episodes if kind == "seek"]
        dom = int(style.dominant_side)
        assert sum(w == dom for w in work) > 0.6 * len(work), (dominant, work)
        assert sum(s == dom for s in seek) > 0.55 * len(seek), (dominant, seek)
        assert any(w != dom for w in work) and any(s != dom for s in seek)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("tempo", (2.0, 0.5)),
        ("tempo", (0.0, 1.0)),
        ("tremor_rms_m", (-1e-3, 1e-3)),
        ("sensory_delay_s", (0.05,)),
        ("left_handed_share", 1.5),
        ("still_operator_share", float("nan")),
        ("internal_rate_hz", 20.0),
        ("hold_separation_m", (0.0, 0.4)),
        ("rest_sigma", 0.0),
        ("work_speed_m_s", ("slow", 0.5)),
    ],
)
def test_bad_config_raises(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        FeedbackConfig(**{field: value})


def test_generate_validates_arguments() -> None:
    op = FeedbackOperator.from_seed(1)
    with pytest.raises(ConfigError, match="rate_hz"):
        op.generate(1.0, rate_hz=0.0)
    with pytest.raises(ConfigError, match="jitter"):
        op.generate(1.0, jitter=1.0)
    with pytest.raises(ConfigError, match="seed"):
        FeedbackOperator(op.style, -1)


def test_config_record_is_json() -> None:
    record = FeedbackConfig().as_record()
    assert json.loads(json.dumps(record)) == record
    assert dataclasses.replace(FeedbackConfig(), tempo=(1.0, 1.0)).tempo == (1.0, 1.0)


def test_dataset_writer(tmp_path) -> None:
    paths = generate_dataset_c(
        tmp_path, 2, 0.25, seed=4, rate_hz=50.0, jitter=0.1, drop_probability=0.03
    )
    assert [p.name for p in paths] == ["operator_000.csv", "operator_001.csv"]
    manifest = json.loads((tmp_path / MANIFEST_NAME).read_text())
    assert manifest["family"] == "C" and manifest["generator"] == "feedback_control"
    assert manifest["config"] == FeedbackConfig().as_record()
    for record, path in zip(manifest["operator_records"], paths):
        traj = read_trajectory(path)
        assert record["file"] == path.name and record["samples"] == len(traj)
        assert sum(record["class_counts"].values()) == len(traj)
        assert set(traj.labels) <= set(ACTION_LABELS)
        assert traj.position.shape == (len(traj), 2, 3)
        assert abs(traj.t[-1] - 15.0) < 0.1
    assert Side.LEFT == 0  # hand index convention of the CSV columns
