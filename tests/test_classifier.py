"""The action classifier: NumPy LSTM = torch LSTM, streaming = whole-sequence inference,
model files round-trip and bad files fail clearly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import random_lstm_weights

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.classifier import (
    CHECKPOINT_FORMAT,
    HIDDEN_SIZE,
    ActionClassifier,
    ModelCheckpoint,
    classify_sequence,
    load_checkpoint,
    lstm_sequence,
)
from qp_bimanual.errors import ConfigError, ModelFileError
from qp_bimanual.features import N_FEATURES, FeatureConfig


def _random_checkpoint(
    seed: int = 0, window: int = 25, config: FeatureConfig | None = None, vote_floor_s: float = 0.0
) -> ModelCheckpoint:
    config = config or FeatureConfig("left")
    f = config.n_features
    weights = random_lstm_weights(seed, f)
    rng = np.random.default_rng(seed + 1)
    return ModelCheckpoint(
        weights=weights,
        feature_mean=rng.normal(0, 0.1, f),
        feature_std=rng.uniform(0.5, 2.0, f),
        window=window,
        vote_floor_s=vote_floor_s,
        feature_config=config,
        train_config={"epochs": 3},
        metrics={"core_accuracy": 0.5},
    )


def test_numpy_lstm_matches_torch() -> None:
    """The NumPy forward pass equals torch's nn.LSTM + Linear + softmax (float64)."""
    torch = pytest.importorskip("torch")
    ckpt = _random_checkpoint()
    w = ckpt.weights
    lstm = torch.nn.LSTM(N_FEATURES, HIDDEN_SIZE, batch_first=True).double()
    head = torch.nn.Linear(HIDDEN_SIZE, len(ACTION_LABELS)).double()
    with torch.no_grad():
        lstm.weight_ih_l0.copy_(torch.from_numpy(w.w_ih))
        lstm.weight_hh_l0.copy_(torch.from_numpy(w.w_hh))
        lstm.bias_ih_l0.copy_(torch.from_numpy(w.b))
        lstm.bias_hh_l0.zero_()
        head.weight.copy_(torch.from_numpy(w.w_out))
        head.bias.copy_(torch.from_numpy(w.b_out))
        x = np.random.default_rng(1).normal(size=(200, N_FEATURES))
        out, _ = lstm(torch.from_numpy(x)[None])
        reference = torch.softmax(head(out), dim=-1)[0].numpy()
    np.testing.assert_allclose(lstm_sequence(w, x), reference, atol=1e-12)


def test_online_steps_equal_whole_sequence_inference() -> None:
    """ActionClassifier.step, one row per tick, gives the same decisions and voted
    probabilities as classify_sequence on the whole recording; reset starts over."""
    ckpt = _random_checkpoint(window=5)
    rng = np.random.default_rng(2)
    # blocks of different input levels, so that the decisions change along the recording
    rows = np.repeat(rng.normal(0, 3, (6, N_FEATURES)), 50, axis=0)
    rows += rng.normal(0, 0.1, rows.shape)
    decisions, voted = classify_sequence(
        ckpt.weights, ckpt.window, rows, ckpt.feature_mean, ckpt.feature_std
    )
    online = ActionClassifier(ckpt)
    for _ in range(2):  # twice: reset must restore the initial state exactly
        online.reset()
        for k, row in enumerate(rows):
            label, probabilities = online.step(row)
            assert label == ACTION_LABELS[decisions[k]]
            np.testing.assert_allclose(probabilities, voted[k], rtol=0, atol=1e-15)
    assert len(set(decisions.tolist())) > 1  # the test data does exercise several classes
    with pytest.raises(ConfigError, match="feature row of 6 values"):
        online.step(rows[0, :4])


@pytest.mark.parametrize(
    ("rate", "clock"), [(50.0, "wall"), (120.0, "wall"), (50.0, "operator"), (120.0, "operator")]
)
def test_online_update_equals_batch_decisions_at_any_input_rate(rate: float, clock: str) -> None:
    """ActionClassifier.update, one hand sample at a time at 50 or 120 Hz (with dropped
    samples), gives at every sample the decision that evaluate.decide gives for the
    recording resampled onto the model clock (the operator clock with a floored vote,
    too)."""
    from qp_bimanual.classifier.dataset import sequence_from_trajectory
    from qp_bimanual.classifier.evaluate import decide
    from qp_bimanual.operators import GeneratorConfig, OperatorStyle, SimulatedOperator

    config = FeatureConfig("left", feature_set="invariant", clock=clock)
    floor = 0.08 if clock == "operator" else 0.0  # [s] more than ω = 5 ticks at 100 Hz
    ckpt = _random_checkpoint(window=5, config=config, vote_floor_s=floor)
    style = OperatorStyle.sample(np.random.default_rng(7), GeneratorConfig())
    trajectory = SimulatedOperator(style, 7).generate(8.0, rate, drop_probability=0.05)
    sequence = sequence_from_trajectory(trajectory, "op", ckpt.rate_hz, ckpt.feature_config)
    expected = decide(ckpt, sequence)
    online = ActionClassifier(ckpt)
    got = [online.update(trajectory.frame(i))[0] for i in range(len(trajectory))]
    assert got == [ACTION_LABELS[k] for k in expected]
    assert len(set(got)) > 1


def test_switch_margin_hysteresis_online_equals_batch() -> None:
    """With a switch margin the online decisions equal classify_sequence's; a decision
    only changes when the new class leads the current one by more than the margin, so
    it never switches more often than the plain vote (plus the first switch away from
    null); margin 0 is the plain vote."""
    ckpt = _random_checkpoint(window=5)
    rng = np.random.default_rng(4)
    rows = np.repeat(rng.normal(0, 3, (8, N_FEATURES)), 40, axis=0)
    rows += rng.normal(0, 0.5, rows.shape)
    args = (ckpt.weights, ckpt.window, rows, ckpt.feature_mean, ckpt.feature_std)
    plain, voted = classify_sequence(*args)
    null = ACTION_LABELS.index("null")
    for margin in (0.0, 0.15):
        decisions, _ = classify_sequence(*args, switch_margin=margin, initial=null)
        online = ActionClassifier(ckpt, switch_margin=margin)
        assert [online.step(row)[0] for row in rows] == [ACTION_LABELS[k] for k in decisions]
        changes = np.flatnonzero(decisions[1:] != decisions[:-1]) + 1
        for k in changes:
            assert voted[k, decisions[k]] - voted[k, decisions[k - 1]] > margin
    assert np.array_equal(classify_sequence(*args, switch_margin=0.0)[0], plain)
    hysteretic, _ = classify_sequence(*args, switch_margin=0.15, initial=null)
    # between two hysteretic switches the plain vote changes at least once
    assert np.count_nonzero(np.diff(hysteretic)) <= np.count_nonzero(np.diff(plain)) + 1
    with pytest.raises(ConfigError, match="switch margin"):
        ActionClassifier(ckpt, switch_margin=1.5)


def test_vote_is_the_mean_of_the_last_window_outputs() -> None:
    """The voted probabilities are the mean of the last ω per-step outputs (fewer at the
    start), and they sum to one."""
    ckpt = _random_checkpoint(window=10)
    rows = np.random.default_rng(3).normal(size=(40, N_FEATURES))
    per_step = lstm_sequence(ckpt.weights, (rows - ckpt.feature_mean) / ckpt.feature_std)
    _, voted = classify_sequence(ckpt.weights, 10, rows, ckpt.feature_mean, ckpt.feature_std)
    np.testing.assert_allclose(voted[3], per_step[:4].mean(axis=0), atol=1e-15)
    np.testing.assert_allclose(voted[25], per_step[16:26].mean(axis=0), atol=1e-15)
    np.testing.assert_allclose(voted.sum(axis=1), 1.0, atol=1e-12)


def test_checkpoint_round_trip(tmp_path) -> None:
    """Saving and loading keeps weights, statistics, ω and its floor, handedness, configs
    and metrics."""
    ckpt = _random_checkpoint(vote_floor_s=0.4)
    path = ckpt.save(tmp_path / "model")
    assert path.suffix == ".npz"
    loaded = load_checkpoint(path)
    for name in ("w_ih", "w_hh", "b", "w_out", "b_out"):
        np.testing.assert_array_equal(getattr(loaded.weights, name), getattr(ckpt.weights, name))
    np.testing.assert_array_equal(loaded.feature_mean, ckpt.feature_mean)
    np.testing.assert_array_equal(loaded.feature_std, ckpt.feature_std)
    assert loaded.window == ckpt.window and loaded.labels == ACTION_LABELS
    assert loaded.vote_floor_s == 0.4 and loaded.vote_max_span == 41  # 0.4 s at 100 Hz, + 1
    assert loaded.feature_config == FeatureConfig("left")
    assert loaded.train_config == {"epochs": 3} and loaded.metrics == {"core_accuracy": 0.5}


def _rewrite(path, tmp_path, **changes):
    with np.load(path) as data:
        contents = {k: data[k] for k in data.files}
    for key, value in changes.items():
        if value is None:
            contents.pop(key)
        else:
            contents[key] = value
    out = tmp_path / "changed.npz"
    np.savez(out, **contents)
    return out


def test_bad_model_files_fail_clearly(tmp_path) -> None:
    """Missing, corrupt, foreign or incompatible files raise ModelFileError naming the
    file and the problem."""
    good = _random_checkpoint().save(tmp_path / "good.npz")
    with pytest.raises(ModelFileError, match="no such model file"):
        load_checkpoint(tmp_path / "absent.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    with pytest.raises(ModelFileError, match="not a readable"):
        load_checkpoint(garbage)
    with pytest.raises(ModelFileError, match="missing"):
        load_checkpoint(_rewrite(good, tmp_path, w_hh=None))
    header = json.loads(str(np.load(good)["header"]))
    header["format"] = "someone-else/9"
    with pytest.raises(ModelFileError, match="incompatible model format"):
        load_checkpoint(_rewrite(good, tmp_path, header=np.array(json.dumps(header))))
    with pytest.raises(ModelFileError, match="inconsistent shapes"):
        load_checkpoint(_rewrite(good, tmp_path, w_hh=np.zeros((3, 3))))
    header = json.loads(str(np.load(good)["header"]))
    header["labels"] = list(reversed(ACTION_LABELS))
    with pytest.raises(ModelFileError, match="labels"):
        load_checkpoint(_rewrite(good, tmp_path, header=np.array(json.dumps(header))))
    for floor in ("0.3", -0.1, 1e9):  # not a number, negative, beyond 10,000 ticks
        header = json.loads(str(np.load(good)["header"]))
        header["vote_floor_s"] = floor
        with pytest.raises(ModelFileError, match="vote_floor_s"):
            load_checkpoint(_rewrite(good, tmp_path, header=np.array(json.dumps(header))))
    header.pop("vote_floor_s")  # files written before the floor: none
    assert (
        load_checkpoint(_rewrite(good, tmp_path, header=np.array(json.dumps(header)))).vote_floor_s
        == 0
    )
    assert CHECKPOINT_FORMAT in str(np.load(good)["header"])


def test_packaged_models_load_by_name_and_a_file_takes_precedence(tmp_path, monkeypatch) -> None:
    """`--model action_lstm_h64` names the packaged 64-unit model (the default) and
    `--model action_lstm` the paper's 30 units; a file of that name in the working folder
    is read instead; an unknown name fails naming the packaged ones."""
    from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL, PAPER_SIZE_MODEL, model_path

    monkeypatch.chdir(tmp_path)
    assert model_path("action_lstm_h64") == DEFAULT_MODEL
    assert model_path("action_lstm") == PAPER_SIZE_MODEL
    assert load_checkpoint("action_lstm_h64").weights.hidden_size == 64
    assert load_checkpoint("action_lstm").weights.hidden_size == 30
    _random_checkpoint().save(tmp_path / "action_lstm_h64")  # np.savez adds .npz
    (tmp_path / "action_lstm_h64.npz").rename(tmp_path / "action_lstm_h64")
    assert model_path("action_lstm_h64") == Path("action_lstm_h64")
    assert load_checkpoint("action_lstm_h64").weights.hidden_size == 30
    with pytest.raises(ModelFileError, match=r"packaged model: .*action_lstm_h64"):
        load_checkpoint("action_lstm_h65")


def _floored_reference(p: np.ndarray, t: np.ndarray, window: int, floor_s: float) -> np.ndarray:
    """The floored vote by its definition: the mean over the last ω steps or over every
    step with t_j > t_k − floor, whichever holds more."""
    out = np.empty_like(p)
    for k in range(len(p)):
        recent = np.count_nonzero(t[: k + 1] > t[k] - floor_s)
        span = max(min(k + 1, window), recent)
        out[k] = p[k + 1 - span : k + 1].mean(axis=0)
    return out


def test_floored_vote_spans_the_wall_time_floor_whatever_the_tick_rate() -> None:
    """With a floor the vote covers every tick of the last floor seconds (checked
    against its definition on jittered ticks); a class change in the per-step outputs
    then takes over the vote after the same wall time at ρ = 1 and ρ = 3 (ticks three
    times as dense), where the plain ω-tick vote (the control) settles three times
    sooner at ρ = 3; the floor is validated."""
    from qp_bimanual.classifier.lstm import VoteWindow, vote

    rng = np.random.default_rng(5)
    p = rng.dirichlet(np.ones(7), 300)
    t = np.cumsum(rng.uniform(0.002, 0.012, 300))
    np.testing.assert_allclose(
        vote(p, 10, t, 0.1, 200), _floored_reference(p, t, 10, 0.1), atol=1e-14
    )
    np.testing.assert_allclose(vote(p, 10, t, 0.0), vote(p, 10), atol=0)  # no floor: ω ticks

    period, window = 0.01, 30  # [s], ticks: a 0.3 s floor
    settle = {}
    for rho in (1.0, 3.0):
        n = int(4.0 * rho / period)
        ticks = np.arange(n) * period / rho  # wall times of the operator-clock ticks
        step_outputs = np.zeros((n, 7))
        change = ticks >= 2.0  # class 1 until 2 s, class 4 after
        step_outputs[~change, 1] = step_outputs[change, 4] = 1.0
        for floor, name in ((window * period, "floored"), (0.0, "plain")):
            voted = vote(step_outputs, window, ticks, floor, int(3 * window) + 1)
            settle[name, rho] = ticks[np.argmax(voted.argmax(axis=1) == 4)] - 2.0
    assert settle["floored", 3.0] == pytest.approx(settle["floored", 1.0], abs=0.011)
    assert settle["floored", 1.0] == pytest.approx(0.15, abs=0.011)  # half the 0.3 s floor
    assert settle["plain", 3.0] < 0.4 * settle["plain", 1.0]
    with pytest.raises(ConfigError, match="vote floor"):
        VoteWindow(5, 7, floor_s=-1.0)
    with pytest.raises(ConfigError, match="max_span"):
        VoteWindow(5, 7, floor_s=0.1)
