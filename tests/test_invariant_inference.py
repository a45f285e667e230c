"""Inference that generalises: the invariant feature set, training augmentation,
self-describing model files, temperature calibration and confidence-gated assistance."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import random_lstm_weights
from scipy.spatial.transform import Rotation

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.classifier import ModelCheckpoint, load_checkpoint
from qp_bimanual.classifier.augment import AugmentConfig, mirror_label, transform_trajectory
from qp_bimanual.classifier.checkpoint import FORMAT_1
from qp_bimanual.classifier.dataset import sequence_from_trajectory
from qp_bimanual.classifier.lstm import lstm_hidden_sequence, lstm_sequence, vote
from qp_bimanual.classifier.train import fit_temperature, with_temperature
from qp_bimanual.errors import ConfigError, ModelFileError
from qp_bimanual.features import (
    INVARIANT_FEATURE_NAMES,
    ClockedFeatureStream,
    FeatureConfig,
    TempoEstimate,
    _interpolate_hands,
    _world_rotvec,
    clocked_features,
)
from qp_bimanual.hands import Side
from qp_bimanual.operators import GeneratorConfig, OperatorStyle, SimulatedOperator
from qp_bimanual.policy import ConfidenceGate

INVARIANT = FeatureConfig(feature_set="invariant")


def _operator(seconds: float = 40.0, seed: int = 3, rate: float = 100.0):
    style = OperatorStyle.sample(np.random.default_rng(seed), GeneratorConfig())
    return SimulatedOperator(style, seed).generate(seconds, rate)


def _rows(trajectory, config: FeatureConfig = INVARIANT) -> np.ndarray:
    return clocked_features(
        trajectory.t, trajectory.position, trajectory.quaternion, 100.0, config, trajectory.valid
    )[1]


def test_world_rotation_vector_matches_scipy() -> None:
    """log(b a⁻¹) equals scipy's rotation vector of R_b R_aᵀ, including the short way."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = Rotation.random(random_state=rng), Rotation.random(random_state=rng)
        qb = b.as_quat() * (-1 if rng.random() < 0.5 else 1)  # either cover
        got = _world_rotvec(a.as_quat(), qb)
        np.testing.assert_allclose(got, (b * a.inv()).as_rotvec(), atol=1e-9)


def test_resampling_interpolates_like_scipy_slerp() -> None:
    """The model clock's resampling: positions linear, orientations equal to scipy's
    Slerp between the two samples (either quaternion cover)."""
    from scipy.spatial.transform import Slerp

    rng = np.random.default_rng(1)
    for _ in range(20):
        qa, qb = (
            Rotation.random(2, random_state=rng).as_quat(),
            Rotation.random(2, random_state=rng).as_quat(),
        )
        pa, pb = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
        s = float(rng.uniform())
        p, q = np.empty((2, 3)), np.empty((2, 4))
        _interpolate_hands(pa, qa, pb, qb, s, p, q)
        np.testing.assert_allclose(p, pa + s * (pb - pa), atol=1e-12)
        for h in range(2):
            ref = Slerp([0.0, 1.0], Rotation.from_quat([qa[h], qb[h]]))([s]).as_quat()[0]
            assert min(np.abs(ref - q[h]).max(), np.abs(ref + q[h]).max()) < 1e-9


def test_invariant_rows_are_unchanged_by_scaling_the_operator() -> None:
    """Positions ×0.5 and ×2 leave every invariant row unchanged once the priors are
    forgotten (after the scale time), to within 0.02 on the median row difference; the
    paper's rows change by the scale factor."""
    trajectory = _operator(45.0)
    nominal = _rows(trajectory)
    late = slice(2500, None)  # after 25 s: τ = 20 s plus the 1 s prior
    for k in (0.5, 2.0):
        scaled = _rows(transform_trajectory(trajectory, position_scale=k))
        difference = np.abs(scaled[late] - nominal[late])
        assert np.median(difference) < 0.02, (k, np.median(difference, axis=0))
        paper = _rows(transform_trajectory(trajectory, position_scale=k), FeatureConfig())
        ratio = paper[late, 0] / _rows(trajectory, FeatureConfig())[late, 0]
        np.testing.assert_allclose(ratio, k, rtol=1e-9)


OPERATOR_CLOCK = FeatureConfig(feature_set="invariant", clock="operator")


def _ticks_on_own_axis(trajectory, config: FeatureConfig, k: float):
    """(tick times mapped back to the recording's own time axis, rows) of the recording
    replayed at time ×k."""
    x = transform_trajectory(trajectory, time_scale=k)
    t, rows, _ = clocked_features(x.t, x.position, x.quaternion, 100.0, config, x.valid)
    return trajectory.t[0] + (t - trajectory.t[0]) / k, rows


def test_operator_clock_makes_rows_invariant_to_tempo() -> None:
    """Replayed at half and at double speed, a recording gives (after 30 s, once the
    tempo estimate has settled) rows within 0.025 of the nominal ones at the same point
    of the motion on the operator clock (median over ticks and rows); on the wall clock
    they differ by more than twice as much (negative control: the filters and the LSTM's
    per-tick view then depend on the tempo)."""
    trajectory = _operator(60.0)
    for config, bound in ((OPERATOR_CLOCK, 0.025), (INVARIANT, None)):
        t1, r1 = _ticks_on_own_axis(trajectory, config, 1.0)
        late = t1 > trajectory.t[0] + 30.0
        for k in (0.5, 2.0):
            tk, rk = _ticks_on_own_axis(trajectory, config, k)
            j = np.clip(np.searchsorted(tk, t1[late]), 0, len(tk) - 1)
            difference = float(np.median(np.abs(rk[j] - r1[late])))
            if bound is not None:
                assert difference < bound, (k, difference)
            else:
                assert difference > 2 * 0.025, (k, difference)


def _rho(trajectory, time_scale: float = 1.0, position_scale: float = 1.0) -> np.ndarray:
    x = transform_trajectory(trajectory, position_scale=position_scale, time_scale=time_scale)
    estimate = TempoEstimate(OPERATOR_CLOCK)
    return np.array([estimate.update(x.t[i], x.position[i]) for i in range(len(x.t))])


def test_tempo_estimate_scales_with_time_not_with_size_and_is_clipped() -> None:
    """ρ of a recording replayed at half speed is half its nominal ρ (median ratio over
    the second half within 10 %), positions ×2 leave it unchanged, and it stays within
    [1 / range, range]: a pair that never moves ends exactly at the lower clip."""
    trajectory = _operator(60.0)
    nominal = _rho(trajectory)
    half = len(nominal) // 2
    slow = _rho(trajectory, time_scale=2.0)  # (slower, so clear of the upper clip)
    assert np.median(nominal[half:] / slow[half:]) == pytest.approx(2.0, rel=0.1)
    np.testing.assert_allclose(_rho(trajectory, position_scale=2.0), nominal, rtol=1e-9)
    limit = OPERATOR_CLOCK.tempo_range
    assert np.all((nominal >= 1.0 / limit) & (nominal <= limit))
    n = 2000  # 20 s at 100 Hz
    still = np.zeros((n, 2, 3))
    still[:, 0], still[:, 1] = [0.4, 0.2, 1.0], [0.4, -0.2, 1.0]
    estimate = TempoEstimate(OPERATOR_CLOCK)
    rho = [estimate.update(i / 100.0, still[i]) for i in range(n)]
    assert rho[0] == 1.0 and rho[-1] == 1.0 / limit
    # after a restart (a tracker jump) a 0.35 m step is not read as speed
    estimate = TempoEstimate(OPERATOR_CLOCK)
    x = transform_trajectory(trajectory)
    for i in range(1000):
        estimate.update(x.t[i], x.position[i])
    before = estimate.rho
    estimate.restart()
    estimate.update(x.t[1000], x.position[1000] + 0.35)
    assert estimate.rho == before
    assert estimate.update(x.t[1001], x.position[1001] + 0.35) == pytest.approx(before, rel=0.01)


def test_operator_clock_survives_absurd_samples() -> None:
    """A sample with NaN, 1e308 or a position beyond the workspace bound leaves ρ as it
    was and the clock keeps ticking (before the guard, one such sample made ρ NaN and
    stopped the clock for good)."""
    trajectory = _operator(10.0)
    for bad in (np.nan, 1e308, 50.0):
        stream = ClockedFeatureStream(100.0, OPERATOR_CLOCK)
        ticks_after = 0
        for i in range(len(trajectory.t)):
            p = trajectory.position[i].copy()
            if i == 500:
                rho = stream.tempo.rho
                p[0] = bad
            out = stream.update_arrays(trajectory.t[i], p, trajectory.quaternion[i])
            if i == 500:
                assert stream.tempo.rho == rho
            if i > 500:
                ticks_after += len(out)
        assert np.isfinite(stream.tempo.rho)
        assert ticks_after > 0.5 * 100 * (trajectory.t[-1] - trajectory.t[501]) * stream.tempo.rho


def test_clock_settings_are_validated_and_old_blocks_mean_the_wall_clock() -> None:
    """An unknown clock, the operator clock on the paper set and a tempo range below 1 are
    refused naming the field; a features block without a clock (model files before it)
    is the wall clock."""
    for kwargs, message in (
        ({"feature_set": "invariant", "clock": "tempo"}, "clock must be one of"),
        ({"clock": "operator"}, "needs the 'invariant' feature set"),
        ({"feature_set": "invariant", "tempo_range": 0.5}, "tempo_range must be >= 1"),
        ({"feature_set": "invariant", "tempo_reference": 0.0}, "tempo_reference must be > 0"),
    ):
        with pytest.raises(ConfigError, match=message):
            FeatureConfig(**kwargs)
    block = INVARIANT.to_dict()
    for key in ("clock", "tempo_reference", "tempo_range"):
        block.pop(key)
    assert FeatureConfig.from_dict(block) == INVARIANT and INVARIANT.clock == "wall"


def test_a_truly_still_hand_reads_exactly_still() -> None:
    """A hand that does not move at all gives log(κ) speed rows and no tremor-like speed;
    the moving hand's rows are well above."""
    n = 300
    t = np.arange(n) / 100.0
    position = np.zeros((n, 2, 3))
    position[:, Side.LEFT] = [0.4, 0.2, 1.0]
    position[:, Side.RIGHT] = np.stack([0.4 + 0.1 * t, -0.2 + 0 * t, 1.0 + 0 * t], axis=1)
    quaternion = np.zeros((n, 2, 4))
    quaternion[..., 3] = 1.0
    rows = clocked_features(t, position, quaternion, 100.0, INVARIANT)[1]
    names = INVARIANT_FEATURE_NAMES
    still = rows[:, names.index("log_speed_nondominant")]
    np.testing.assert_allclose(still, np.log(INVARIANT.floor), atol=1e-12)
    assert np.all(rows[50:, names.index("log_speed_dominant")] > np.log(INVARIANT.floor) + 1.0)
    assert np.all(np.isfinite(rows))


def test_mirrored_motion_with_swapped_handedness_gives_the_same_rows() -> None:
    """Mirroring the recording (hands swapped, reflected) and making the left hand
    dominant gives exactly the rows of the original, right-dominant: the features are
    symmetric, handedness is data."""
    trajectory = _operator(10.0)
    mirrored = transform_trajectory(trajectory, mirror=True)
    left = FeatureConfig("left", feature_set="invariant")
    np.testing.assert_allclose(_rows(mirrored, left), _rows(trajectory), atol=1e-9)


def test_mirror_is_an_involution_that_swaps_sides_and_labels() -> None:
    """Mirroring twice is the identity; once, it swaps the hands and right/left labels,
    keeps unit quaternions and keeps each hand's angular speed."""
    trajectory = _operator(5.0)
    once = transform_trajectory(trajectory, mirror=True)
    twice = transform_trajectory(once, mirror=True)
    np.testing.assert_allclose(twice.position, trajectory.position, atol=1e-12)
    np.testing.assert_allclose(twice.quaternion, trajectory.quaternion, atol=1e-15)
    assert twice.labels == trajectory.labels
    assert mirror_label("right_hand_fixed") == "left_hand_fixed"
    assert mirror_label("left_hand_seeking") == "right_hand_seeking"
    assert mirror_label("self_handover") == "self_handover"
    np.testing.assert_allclose(np.linalg.norm(once.quaternion, axis=-1), 1.0, atol=1e-12)
    for side in (Side.LEFT, Side.RIGHT):
        a = Rotation.from_quat(trajectory.quaternion[:, side])
        b = Rotation.from_quat(once.quaternion[:, side.other])
        np.testing.assert_allclose(
            (a[1:] * a[:-1].inv()).magnitude(), (b[1:] * b[:-1].inv()).magnitude(), atol=1e-9
        )
    np.testing.assert_allclose(once.position[:, 0, 1], -trajectory.position[:, 1, 1])


def test_augmentation_config_is_validated() -> None:
    """Bad augmentation ranges are refused naming the field."""
    with pytest.raises(ConfigError, match="position_scale"):
        AugmentConfig(position_scale=(2.0, 1.0))
    with pytest.raises(ConfigError, match="copies"):
        AugmentConfig(copies=-1)
    with pytest.raises(ConfigError, match="sympathetic_gain"):
        AugmentConfig(sympathetic_gain=(0.2, 1.5))
    with pytest.raises(ConfigError, match="sympathetic_probability"):
        AugmentConfig(sympathetic_probability=-0.1)


def test_sympathetic_movement_follows_the_working_hand_only_in_holds() -> None:
    """With gain k the holding hand moves by k × the working hand's mirrored displacement
    during each hold run, and outside holds (after a 0.5 s fade) nothing moves."""
    trajectory = _operator(120.0, seed=5)
    labels = np.array(trajectory.labels)
    k = 0.25
    moved = transform_trajectory(trajectory, sympathetic_gain=k)
    delta = moved.position - trajectory.position
    held_runs = 0
    for side in (Side.LEFT, Side.RIGHT):
        in_hold = labels == f"{side.label}_hand_fixed"
        assert in_hold.any()
        starts = np.flatnonzero(in_hold & ~np.r_[False, in_hold[:-1]])
        for i in starts:
            j = i
            while j < len(labels) and labels[j] == labels[i]:
                j += 1
            work = trajectory.position[i:j, side.other] - trajectory.position[i, side.other]
            np.testing.assert_allclose(delta[i:j, side], k * work * [1.0, -1.0, 1.0], atol=1e-12)
            held_runs += 1
        assert np.abs(delta[:, side.other][in_hold]).max() == 0.0  # the worker is untouched
    assert held_runs >= 2
    fixed = np.char.endswith(labels.astype(str), "_hand_fixed")
    after = np.zeros_like(fixed)
    for i in np.flatnonzero(fixed):
        after |= (trajectory.t > trajectory.t[i]) & (trajectory.t - trajectory.t[i] < 0.5)
    untouched = ~fixed & ~after
    assert untouched.sum() > 0.3 * len(labels)
    assert np.abs(delta[untouched]).max() == 0.0
    assert np.abs(delta).max() > 0.01  # the work moved the holding hand by > 1 cm somewhere
    # a non-finite working-hand sample leaves its run alone instead of spreading NaN
    i, j = _runs_of(labels, "right_hand_fixed")[0]
    broken = transform_trajectory(trajectory)
    broken.position[i + 5, Side.LEFT] = np.nan
    moved = transform_trajectory(broken, sympathetic_gain=k)
    assert np.all(np.isfinite(moved.position[:, Side.RIGHT]))
    np.testing.assert_array_equal(
        moved.position[i:j, Side.RIGHT], trajectory.position[i:j, Side.RIGHT]
    )


def _runs_of(labels: np.ndarray, label: str) -> list[tuple[int, int]]:
    inside = labels == label
    starts = np.flatnonzero(inside & ~np.r_[False, inside[:-1]])
    ends = np.flatnonzero(inside & ~np.r_[inside[1:], False]) + 1
    return list(zip(starts, ends, strict=True))


def _checkpoint(features: FeatureConfig = INVARIANT, seed: int = 0) -> ModelCheckpoint:
    f = features.n_features
    weights = random_lstm_weights(seed, f, head_scale=2.0)
    return ModelCheckpoint(
        weights, np.zeros(f), np.ones(f), window=10, feature_config=features, temperature=1.5
    )


def _rewrite_header(path, out, change) -> object:
    with np.load(path) as data:
        contents = {k: data[k] for k in data.files}
    header = json.loads(str(contents["header"]))
    change(header)
    contents["header"] = np.array(json.dumps(header))
    np.savez(out, **contents)
    return out


def test_model_files_describe_their_features_and_reject_bad_blocks(tmp_path) -> None:
    """A saved model carries its feature set, constants, column names, normalisation and
    temperature and loads back equal; a missing or malformed block, a foreign column list
    or an absurd window is refused naming the problem; a format-1 file loads as the paper
    set."""
    ckpt = _checkpoint()
    path = ckpt.save(tmp_path / "m.npz")
    loaded = load_checkpoint(path)
    assert loaded.feature_config == INVARIANT and loaded.temperature == 1.5
    np.testing.assert_array_equal(loaded.weights.w_out, ckpt.weights.w_out)
    header = json.loads(str(np.load(path)["header"]))
    assert header["features"]["names"] == list(INVARIANT_FEATURE_NAMES)
    bad = {
        "no 'normalisation' block": lambda h: h.pop("normalisation"),
        "no 'features' block": lambda h: h.pop("features"),
        "normalisation.std must be 14 numbers": lambda h: h["normalisation"].update(std=[1.0]),
        "normalisation.mean must be 14 numbers": lambda h: h["normalisation"].update(mean="x"),
        "names": lambda h: h["features"].update(names=["a"] * 14),
        "window must be an integer": lambda h: h.update(window=10**13),
        "rate_hz must be in": lambda h: h.update(rate_hz=1e9),
        "unknown fields": lambda h: h["features"].update(tremor=1),
        "temperature must be a number": lambda h: h["calibration"].update(temperature="hot"),
    }
    for k, (message, change) in enumerate(bad.items()):
        broken = _rewrite_header(path, tmp_path / f"bad{k}.npz", change)
        with pytest.raises(ModelFileError, match=message):
            load_checkpoint(broken)
    paper = _checkpoint(FeatureConfig())
    old = paper.save(tmp_path / "old.npz")
    with np.load(old) as data:
        contents = {k: data[k] for k in data.files}
    contents["header"] = np.array(
        json.dumps({"format": FORMAT_1, "labels": list(ACTION_LABELS), "window": 10,
                    "rate_hz": 100.0, "feature_config": {"dominant": "right"}})
    )  # fmt: skip
    contents["feature_mean"], contents["feature_std"] = np.zeros(6), np.ones(6)
    np.savez(tmp_path / "v1.npz", **contents)
    v1 = load_checkpoint(tmp_path / "v1.npz")
    assert v1.feature_config.feature_set == "paper" and v1.temperature == 1.0
    clocked = _checkpoint(OPERATOR_CLOCK).save(tmp_path / "operator.npz")
    assert load_checkpoint(clocked).feature_config.clock == "operator"


def test_temperature_is_folded_into_the_head_exactly() -> None:
    """with_temperature(T) gives per-step probabilities softmax(z / T) of the original
    logits, and records T."""
    ckpt = _checkpoint()
    x = np.random.default_rng(1).normal(size=(50, ckpt.feature_config.n_features))
    hot = with_temperature(ckpt, 2.0)
    z = lstm_hidden_sequence(ckpt.weights, x) @ ckpt.weights.w_out.T + ckpt.weights.b_out
    e = np.exp((z - z.max(axis=1, keepdims=True)) / 2.0)
    np.testing.assert_allclose(lstm_sequence(hot.weights, x), e / e.sum(1, keepdims=True))
    assert hot.temperature == pytest.approx(3.0)


def test_fitted_temperature_calibrates_an_overconfident_model() -> None:
    """A random model with large logits is overconfident on real motion: the fitted T is
    > 1 and lowers the voted negative log-likelihood of the truth by > 20 %."""
    ckpt = _checkpoint()
    sequences = [
        sequence_from_trajectory(_operator(30.0, seed=s), f"op{s}", 100.0, INVARIANT)
        for s in (1, 2)
    ]

    def nll(model: ModelCheckpoint) -> float:
        losses = []
        for s in sequences:
            p = lstm_sequence(model.weights, (s.features - model.feature_mean) / model.feature_std)
            v = vote(p, model.window)
            losses.append(-np.log(np.maximum(v[np.arange(len(v)), s.labels], 1e-12)))
        return float(np.mean(np.concatenate(losses)))

    temperature = fit_temperature(ckpt, sequences)
    assert temperature > 1.0
    assert nll(with_temperature(ckpt, temperature)) < 0.8 * nll(ckpt)


def test_confidence_gate_levels_and_validation() -> None:
    """ℓ(p) is 0 at or below release, 1 from full, linear between; bad thresholds are
    refused; the off gate engages at full weight on any confidence."""
    gate = ConfidenceGate(engage=0.6, release=0.5, full=0.8)
    assert gate.level(0.5) == 0.0 and gate.level(0.65) == pytest.approx(0.5)
    assert gate.level(0.8) == 1.0 and gate.level(0.99) == 1.0
    assert ConfidenceGate.off().level(0.01) == 1.0
    with pytest.raises(ConfigError, match="release <= engage"):
        ConfidenceGate(engage=0.4, release=0.5)


def test_policy_engages_only_with_confidence_and_scales_the_weight(default_robot) -> None:
    """Below the engage threshold a recognised hold leaves plain mimicry; above it the
    hold engages and its blend settles at ℓ(p) < 1 for a middling p; it stays engaged
    down to the release threshold and drops below it."""
    from qp_bimanual.policy import HOLD, AssistanceConfig, AssistancePolicy, MimicryWeights

    policy = AssistancePolicy(default_robot, MimicryWeights(), None, AssistanceConfig())
    T_ee = np.stack([default_robot.T_world_ee(s) for s in (Side.LEFT, Side.RIGHT)])
    key = HOLD[Side.RIGHT]

    def run(p: float, ticks: int = 60):
        for _ in range(ticks):
            out = policy.step("right_hand_fixed", T_ee, T_ee, 0.3, 0.01, confidence=p)
        return out

    assert run(0.55).mode is None  # never reached the engage threshold
    out = run(0.65)
    assert out.mode == key
    level = policy.config.confidence.level(0.65)
    assert policy._ramp[key] == pytest.approx(level)  # settles at ℓ(p), not at 1
    assert run(0.52).mode == key  # hysteresis: still above release
    assert run(0.45).mode is None  # below release: mimicry again


def test_confidence_gate_option_is_parsed_and_checked() -> None:
    """``--confidence-gate`` takes 'off' or ENGAGE,RELEASE,FULL; anything else is a
    clear error (exit 2 from the command line)."""
    from qp_bimanual.cli import main
    from qp_bimanual.runs import confidence_gate

    assert confidence_gate("0.7,0.55,0.9") == ConfidenceGate(0.7, 0.55, 0.9)
    assert confidence_gate("off") == ConfidenceGate.off()
    for bad in ("0.6,0.5", "a,b,c", "0.4,0.5,0.8", "nan,nan,nan"):
        with pytest.raises(ConfigError):
            confidence_gate(bad)
    assert main(["run", "trash_bin", "--headless", "--confidence-gate", "0.6"]) == 2
