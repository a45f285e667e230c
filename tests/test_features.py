"""Kinematic features (SPEC section 3) and the bilateral filter (SPEC eqs. 3–6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qp_bimanual.errors import ConfigError
from qp_bimanual.features import (
    FEATURE_NAMES,
    MAX_CLOCK_GAP,
    BilateralFilterConfig,
    CausalBilateralFilter,
    ClockedFeatureStream,
    FeatureConfig,
    FeatureStream,
    bilateral_filter,
    clocked_features,
    compute_features,
)
from qp_bimanual.geometry import quat_angle_between, quat_exp
from qp_bimanual.hands import HandFrame, Side


def _analytic(n: int = 200, rate: float = 100.0):
    """Left hand still at y = +0.2; right hand moving at v = 0.3 m/s along −y (away),
    spinning at ω = 2 rad/s about z; left spinning at 0.5 rad/s about x."""
    t = np.arange(n) / rate
    position = np.zeros((n, 2, 3))
    position[:, Side.LEFT] = [0.4, 0.2, 1.0]
    position[:, Side.RIGHT, 0] = 0.4
    position[:, Side.RIGHT, 1] = -0.2 - 0.3 * t
    position[:, Side.RIGHT, 2] = 1.0
    quaternion = np.zeros((n, 2, 4))
    quaternion[:, Side.RIGHT] = quat_exp(np.outer(2.0 * t, [0.0, 0.0, 1.0]))
    quaternion[:, Side.LEFT] = quat_exp(np.outer(0.5 * t, [1.0, 0.0, 0.0]))
    return t, position, quaternion


def test_features_of_an_analytic_motion_are_exact() -> None:
    """Known distance, separation rate, speeds and angular rates are reproduced."""
    t, p, q = _analytic()
    rows = compute_features(t, p, q)  # right-dominant
    assert FEATURE_NAMES[0] == "hand_distance"
    np.testing.assert_allclose(rows[:, 0], 0.4 + 0.3 * t, atol=1e-12)
    np.testing.assert_allclose(rows[1:, 1], 0.3, atol=1e-9)
    np.testing.assert_allclose(rows[1:, 2], 0.3, atol=1e-9)  # dominant (right) speed
    np.testing.assert_allclose(rows[1:, 3], 2.0, atol=1e-9)  # dominant angular speed
    np.testing.assert_allclose(rows[1:, 4], 0.0, atol=1e-12)
    np.testing.assert_allclose(rows[1:, 5], 0.5, atol=1e-9)
    assert np.all(rows[0, 1:] == 0.0)  # no predecessor: rates are 0


def test_features_are_rates_independent_of_the_sampling_rate() -> None:
    """The same motion sampled at 50 and 120 Hz gives the same rates."""
    for rate in (50.0, 120.0):
        rows = compute_features(*_analytic(rate=rate))
        np.testing.assert_allclose(rows[1:, 2], 0.3, atol=1e-9)
        np.testing.assert_allclose(rows[1:, 3], 2.0, atol=1e-9)


def test_left_dominance_swaps_the_hand_columns() -> None:
    """Left-handed configuration: dominant and non-dominant columns swap."""
    t, p, q = _analytic()
    right = compute_features(t, p, q, FeatureConfig("right"))
    left = compute_features(t, p, q, FeatureConfig("left"))
    np.testing.assert_array_equal(left[:, :2], right[:, :2])
    np.testing.assert_array_equal(left[:, 2:4], right[:, 4:6])
    np.testing.assert_array_equal(left[:, 4:6], right[:, 2:4])
    with pytest.raises(ConfigError, match="dominant"):
        FeatureConfig("both")


def _random_recording(seed: int, n: int = 300):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.005, 0.015, n))  # jittery timestamps
    p = np.cumsum(rng.normal(0, 0.003, (n, 2, 3)), axis=0) + [0.4, 0.0, 1.0]
    q = quat_exp(np.cumsum(rng.normal(0, 0.02, (n, 2, 3)), axis=0))
    q[rng.random((n, 2)) < 0.5] *= -1.0  # the double cover must not matter
    valid = rng.random((n, 2)) > 0.05
    return t, p, q, valid


def test_streaming_equals_batch_with_jitter_and_invalid_samples() -> None:
    """FeatureStream row by row equals compute_features on the whole recording, with
    jittery timestamps, sign-flipped quaternions and invalid samples."""
    t, p, q, valid = _random_recording(1)
    batch = compute_features(t, p, q, valid=valid)
    stream = FeatureStream()
    rows = np.array([stream.update(HandFrame(t[i], p[i], q[i], valid[i])) for i in range(len(t))])
    np.testing.assert_allclose(rows, batch, rtol=1e-12, atol=1e-12)
    assert np.all(rows >= -1e9) and np.isfinite(rows).all()


def test_invalid_sample_repeats_the_row_and_is_not_a_predecessor() -> None:
    """An invalid sample yields the previous row; the next valid one uses the time since
    the last valid sample."""
    t, p, q = _analytic(n=5)
    valid = np.ones((5, 2), dtype=bool)
    valid[2, Side.LEFT] = False
    p_bad = p.copy()
    p_bad[2] = np.nan
    rows = compute_features(t, p_bad, q, valid=valid)
    np.testing.assert_array_equal(rows[2], rows[1])
    np.testing.assert_allclose(rows[3, 2], 0.3, atol=1e-9)  # (p3 − p1) / (t3 − t1)


def test_model_clock_at_its_own_rate_is_the_identity() -> None:
    """At the model's rate every sample is one tick, with its own features."""
    t, p, q = _analytic()
    ticks, rows, sample_tick = clocked_features(t, p, q, 100.0)
    np.testing.assert_allclose(ticks, t, atol=1e-12)
    np.testing.assert_allclose(rows, compute_features(t, p, q), atol=1e-9)
    np.testing.assert_array_equal(sample_tick, np.arange(len(t)))


@pytest.mark.parametrize("rate", [50.0, 90.0, 120.0])
def test_model_clock_resamples_any_input_rate_exactly(rate: float) -> None:
    """An analytic motion sampled at 50, 90 or 120 Hz gives 100 Hz ticks whose features
    are the motion's (linear positions and constant-rate rotations interpolate exactly),
    and each sample maps to the last tick at or before it."""
    t, p, q = _analytic(n=int(2 * rate), rate=rate)
    ticks, rows, sample_tick = clocked_features(t, p, q, 100.0)
    np.testing.assert_allclose(ticks, np.arange(len(ticks)) / 100.0, atol=1e-12)
    assert ticks[-1] <= t[-1] + 1e-9 < ticks[-1] + 0.01
    np.testing.assert_allclose(rows[:, 0], 0.4 + 0.3 * ticks, atol=1e-12)
    np.testing.assert_allclose(rows[1:, 1:4], [[0.3, 0.3, 2.0]] * (len(ticks) - 1), atol=1e-8)
    np.testing.assert_allclose(rows[1:, 4:], [[0.0, 0.5]] * (len(ticks) - 1), atol=1e-8)
    assert np.all(ticks[sample_tick] <= t + 1e-9)
    later = sample_tick + 1 < len(ticks)
    assert np.all(ticks[sample_tick[later] + 1] > t[later] + 1e-9)


def test_model_clock_stream_equals_batch_and_reanchors_after_a_gap() -> None:
    """ClockedFeatureStream sample by sample gives the ticks of clocked_features, with
    jitter and invalid samples; a tracking gap longer than MAX_CLOCK_GAP restarts the
    clock at the next valid sample instead of emitting a burst of ticks."""
    t, p, q, valid = _random_recording(4)
    t = t.copy()
    t[150:] += MAX_CLOCK_GAP + 0.2  # a 0.45 s tracking gap before sample 150
    ticks, rows, sample_tick = clocked_features(t, p, q, 100.0, valid=valid)
    stream = ClockedFeatureStream(100.0)
    got = [
        out for i in range(len(t)) for out in stream.update(HandFrame(t[i], p[i], q[i], valid[i]))
    ]
    np.testing.assert_allclose([tk for tk, _ in got], ticks, atol=0)
    np.testing.assert_allclose([row for _, row in got], rows, rtol=0, atol=0)
    first_after_gap = int(np.flatnonzero(valid[150:].all(axis=1))[0]) + 150
    assert ticks[sample_tick[first_after_gap]] == t[first_after_gap]  # re-anchored
    steps = np.diff(ticks)
    assert np.count_nonzero(steps > 0.01 + 1e-9) == 1 and steps.max() > MAX_CLOCK_GAP  # no burst
    with pytest.raises(ConfigError, match="rate_hz"):
        ClockedFeatureStream(0.0)


def _noisy_step(seed: int = 0, n: int = 400):
    """A hand at rest that jumps 10 cm at t = 2 s, with 1 mm white noise; the other
    hand still."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    truth = np.zeros((n, 2, 3)) + [0.4, 0.0, 1.0]
    truth[t >= 2.0, Side.RIGHT, 1] += 0.1
    p = truth + rng.normal(0, 0.001, truth.shape)
    q = quat_exp(rng.normal(0, 0.005, (n, 2, 3)))
    return t, truth, p, q


def test_bilateral_filter_smooths_noise_and_keeps_edges() -> None:
    """Noise falls, a constant stays constant, and the step edge stays sharp (a plain
    Gaussian of the same width would blur it over several samples)."""
    t, truth, p, q = _noisy_step()
    config = BilateralFilterConfig()
    fp, fq = bilateral_filter(t, p, q, config)
    rest = np.abs(t - 2.0) > 0.1
    assert np.std((fp - truth)[rest]) < 0.7 * np.std((p - truth)[rest])
    step = np.argmax(t >= 2.0)
    assert abs(fp[step - 1, Side.RIGHT, 1] - truth[step - 1, Side.RIGHT, 1]) < 0.003
    assert abs(fp[step, Side.RIGHT, 1] - truth[step, Side.RIGHT, 1]) < 0.003
    const = np.tile([0.3, 0.1, 1.2], (len(t), 2, 1))
    fc, _ = bilateral_filter(t, const, q, config)
    np.testing.assert_allclose(fc, const, atol=1e-15)
    # orientation noise falls too, outputs are unit quaternions
    identity = np.zeros_like(q)
    identity[..., 3] = 1.0
    assert np.mean(quat_angle_between(fq, identity)) < np.mean(quat_angle_between(q, identity))
    np.testing.assert_allclose(np.linalg.norm(fq, axis=-1), 1.0, atol=1e-12)


def test_bilateral_filter_ignores_the_quaternion_double_cover() -> None:
    """Flipping the sign of input quaternions does not change the filtered rotations."""
    t, _, p, q = _noisy_step(n=120)
    flipped = q.copy()
    flipped[::3] *= -1.0
    _, a = bilateral_filter(t, p, q)
    _, b = bilateral_filter(t, p, flipped)
    assert np.max(quat_angle_between(a, b)) < 1e-12


def test_causal_filter_online_equals_batch_causal() -> None:
    """CausalBilateralFilter sample by sample equals bilateral_filter(causal=True), and
    uses no future sample."""
    t, p, q, valid = _random_recording(2, n=150)
    bp, bq = bilateral_filter(t, p, q, causal=True, valid=valid)
    online = CausalBilateralFilter()
    for i in range(len(t)):
        out = online.update(HandFrame(t[i], p[i], q[i], valid[i]))
        np.testing.assert_allclose(out.position, bp[i], atol=1e-12)
        assert np.max(quat_angle_between(out.quaternion, bq[i])) < 1e-9
    # causality: changing the future does not change the past
    p2 = p.copy()
    p2[100:] += 0.5
    cp, _ = bilateral_filter(t, p2, q, causal=True, valid=valid)
    np.testing.assert_array_equal(cp[:100], bp[:100])


@pytest.mark.parametrize("name", ["half_window", "sigma_time", "sigma_position", "sigma_rotation"])
def test_filter_config_is_validated(name: str) -> None:
    """Non-positive or non-finite filter parameters are rejected, naming the field."""
    with pytest.raises(ConfigError, match=name):
        BilateralFilterConfig(**{name: 0.0})
    with pytest.raises(ConfigError, match=name):
        BilateralFilterConfig(**{name: math.nan})
