"""Classifier data, training and evaluation: split by operator, metrics by hand, and a
tiny training run that learns clearly above chance."""

from __future__ import annotations

import numpy as np
import pytest

from qp_bimanual.actions import LABEL_INDEX
from qp_bimanual.classifier.dataset import (
    UNLABELLED,
    LabelledSequence,
    label_indices,
    normalisation,
    sequence_from_trajectory,
    split_by_operator,
    training_chunks,
)
from qp_bimanual.classifier.evaluate import evaluate_sequences, near_change, sequence_events
from qp_bimanual.classifier.train import TrainConfig, train
from qp_bimanual.errors import ConfigError
from qp_bimanual.operators import SimulatedOperatorSource


def _seq(operator: str, n: int = 50) -> LabelledSequence:
    """A sequence at the model's own rate: one tick per sample, labels shared."""
    t = np.arange(n) / 100.0
    labels = np.zeros(n, dtype=int)
    features = np.random.default_rng(0).normal(size=(n, 6))
    return LabelledSequence(operator, operator, t, features, labels, t, labels, np.arange(n))


def test_split_keeps_operators_disjoint() -> None:
    """Train, validation and test share no operator, and together hold every sequence."""
    seqs = [_seq(f"op{i % 7}") for i in range(21)]
    train_set, val, test = split_by_operator(seqs, 0.2, 0.2, seed=3)
    ops = [{s.operator for s in part} for part in (train_set, val, test)]
    assert all(ops) and not (ops[0] & ops[1] or ops[0] & ops[2] or ops[1] & ops[2])
    assert len(train_set) + len(val) + len(test) == 21
    with pytest.raises(ConfigError, match="at least 3 operators"):
        split_by_operator([_seq("a"), _seq("b")])


def test_labels_and_chunks() -> None:
    """Unknown labels fail clearly; unlabelled samples map to −1; chunks keep rows and
    labels aligned."""
    assert label_indices(["null", None, "fixed_offset"], 3, "x").tolist() == [6, UNLABELLED, 0]
    with pytest.raises(ConfigError, match="unknown label 'juggling'"):
        label_indices(["juggling"], 1, "x")
    s = _seq("a", 95)
    s.labels[:] = np.arange(95) % 7
    x, y = training_chunks([s], 30, np.random.default_rng(0))
    assert x.shape == (3, 30, 6) and y.shape == (3, 30)
    for chunk, labels in zip(x, y):
        i = int(np.flatnonzero((s.features == chunk[0]).all(axis=1))[0])
        np.testing.assert_array_equal(labels, s.labels[i : i + 30])
    mean, std = normalisation([s])
    np.testing.assert_allclose(mean, s.features.mean(axis=0))


def test_event_metrics_on_a_hand_made_sequence() -> None:
    """Onset latency, missed onsets and false switches are counted as defined."""
    t = np.arange(500) / 100.0
    truth = np.full(500, LABEL_INDEX["null"])
    truth[100:300] = LABEL_INDEX["fixed_offset"]  # onset at 1.00 s
    truth[400:] = LABEL_INDEX["self_handover"]  # onset at 4.00 s, never recognised
    decision = np.full(500, LABEL_INDEX["null"])
    decision[130:300] = LABEL_INDEX["fixed_offset"]  # 0.30 s late
    decision[200:210] = LABEL_INDEX["left_hand_fixed"]  # a spurious flicker: 2 false switches
    latencies, missed, false = sequence_events(t, truth, decision)
    assert latencies[0] == pytest.approx(0.30) and len(latencies) == 2  # onset, return to null
    assert missed == 1 and false == 2
    near = near_change(t, truth, 0.25)
    assert near[100] and near[76] and not near[74] and not near[200]


def test_tiny_training_run_learns_above_chance() -> None:
    """A few epochs on 8 simulated operators (1 min each) beat the majority class clearly
    on a held-out one (CPU, well under a minute)."""
    seqs = [
        sequence_from_trajectory(SimulatedOperatorSource(60.0, seed=s).trajectory, f"op{s}", 100.0)
        for s in range(8)
    ]
    train_set, val, test = split_by_operator(seqs, 0.125, 0.125, seed=0)
    checkpoint = train(train_set, val, TrainConfig(epochs=15, batch_size=8, chunk_seconds=6.0))
    metrics = evaluate_sequences(checkpoint, test)
    labels = np.concatenate([s.sample_labels for s in test])
    majority = np.bincount(labels[labels >= 0]).max() / np.count_nonzero(labels >= 0)
    assert metrics["frame_accuracy"] > majority + 0.1, (metrics["frame_accuracy"], majority)
    assert len(checkpoint.metrics["history"]) == 15
    assert checkpoint.metrics["validation_operators"] == sorted({s.operator for s in val})


def test_vote_loss_is_the_votes_negative_log_likelihood() -> None:
    """The "vote" loss equals −log of the plurality vote's probability of the label
    (the NumPy vote of the softmax, ω steps, fewer at a chunk's start), averaged over the
    labelled steps only."""
    torch = pytest.importorskip("torch")
    from qp_bimanual.classifier.lstm import vote
    from qp_bimanual.classifier.train import _vote_loss

    generator = torch.Generator().manual_seed(0)
    logits = torch.randn(3, 40, 7, generator=generator, dtype=torch.float64)
    target = torch.randint(0, 7, (3, 40), generator=generator)
    mask = torch.rand(3, 40, generator=generator) > 0.3
    p = torch.softmax(logits, -1).numpy()
    expected = np.mean(
        [-np.log(vote(p[b], 8)[t, target[b, t]]) for b in range(3) for t in range(40) if mask[b, t]]
    )
    assert float(_vote_loss(torch, logits, target, mask, 8)) == pytest.approx(expected, rel=1e-12)
    assert TrainConfig(loss="vote").loss == "vote"


@pytest.mark.parametrize(
    ("model", "family", "rate"),
    [
        *[
            ("action_lstm", f, r)
            for f, r in (("a", 100.0), ("a", 50.0), ("b", 100.0), ("c", 100.0))
        ],
        ("action_lstm_h64", "b", 100.0),
        ("action_lstm_h64", "c", 50.0),
    ],
)
def test_shipped_model_recognises_unseen_simulated_operators(tmp_path, model, family, rate) -> None:
    """The packaged models (the default, 30 units, and the 64-unit one) are
    self-describing (invariant features, calibrated) and recognise the actions of
    simulated operators of every family that they have never seen, at their own rate and
    at half of it (loose bound on 2 minutes of data: docs/classifier has the real scores)."""
    from qp_bimanual.classifier.checkpoint import load_checkpoint
    from qp_bimanual.classifier.dataset import load_sequences
    from qp_bimanual.operators import generate_dataset, generate_dataset_b, generate_dataset_c

    checkpoint = load_checkpoint(model)
    assert checkpoint.feature_config.feature_set == "invariant"
    assert checkpoint.temperature != 1.0  # calibrated on validation operators
    # its own held-out operators: three families and the closed-loop scenario operator
    assert checkpoint.metrics["test"]["core_accuracy"] >= 0.9
    write = {"a": generate_dataset, "b": generate_dataset_b, "c": generate_dataset_c}[family]
    write(tmp_path, operators=2, minutes=1.0, seed=12345, rate_hz=rate)
    sequences = load_sequences([tmp_path], checkpoint.rate_hz, checkpoint.feature_config)
    metrics = evaluate_sequences(checkpoint, sequences)
    assert metrics["core_accuracy"] > 0.9, metrics["core_accuracy"]
    assert metrics["calibration"]["ece"] < 0.1


@pytest.mark.parametrize("scenario", ["trash_bin", "open_bottle"])
def test_shipped_model_recognises_scenario_operators_it_never_saw(tmp_path, scenario) -> None:
    """On a closed-loop scenario operator of a seed outside its training seeds
    (1000-1019), the shipped model recognises the labelled actions (loose bound on one
    short run: docs/classifier has the real scores; the previous model, trained on the
    three families only, scored 0.52-0.68 core accuracy on the bottle)."""
    from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL, load_checkpoint
    from qp_bimanual.classifier.dataset import load_sequences
    from qp_bimanual.cli import main

    log = tmp_path / f"{scenario}.csv"
    args = ["run", scenario, "--headless", "--seed", "4242", "--condition", "unassisted"]
    assert main([*args, "--log", str(log)]) == 0
    checkpoint = load_checkpoint(DEFAULT_MODEL)
    sequences = load_sequences([log], checkpoint.rate_hz, checkpoint.feature_config)
    metrics = evaluate_sequences(checkpoint, sequences)
    assert metrics["core_accuracy"] > 0.85, metrics["core_accuracy"]


def test_features_on_worker_processes_equal_the_serial_ones(tmp_path) -> None:
    """Feature extraction on 2 processes gives the serial result, in the same order."""
    from qp_bimanual.classifier.dataset import load_sequences
    from qp_bimanual.operators import generate_dataset

    generate_dataset(tmp_path, operators=3, minutes=0.2, seed=7, rate_hz=60.0)
    serial = load_sequences([tmp_path], 100.0)
    parallel = load_sequences([tmp_path], 100.0, jobs=2)
    assert [s.name for s in parallel] == [s.name for s in serial]
    for a, b in zip(serial, parallel, strict=True):
        np.testing.assert_array_equal(a.features, b.features)
        np.testing.assert_array_equal(a.labels, b.labels)
    with pytest.raises(ConfigError, match="jobs"):
        load_sequences([tmp_path], 100.0, jobs=0)


def test_unlabelled_data_is_refused_clearly() -> None:
    """Training or evaluating on recordings without labels fails with a clear error."""
    unlabelled = [_seq(f"op{i}") for i in range(3)]
    for s in unlabelled:
        s.labels[:] = UNLABELLED
    with pytest.raises(ConfigError, match="no labelled samples"):
        train(unlabelled, [], TrainConfig(epochs=1))
    with pytest.raises(ConfigError, match="no labelled samples"):
        evaluate_sequences(None, unlabelled)


def test_fine_tuning_starts_from_the_initial_model() -> None:
    """`train(initial=...)` keeps the initial model's feature set and normalisation and
    starts from its weights with the calibration temperature undone: with a vanishing
    step size the trained weights are the initial ones (to float32)."""
    import dataclasses

    from qp_bimanual.classifier.checkpoint import ModelCheckpoint
    from qp_bimanual.features import FeatureConfig
    from tests.conftest import random_lstm_weights

    seqs = [
        sequence_from_trajectory(SimulatedOperatorSource(20.0, seed=s).trajectory, f"op{s}", 100.0)
        for s in range(3)
    ]
    n = seqs[0].features.shape[1]
    mean, std = np.full(n, 0.5), np.full(n, 2.0)
    initial = ModelCheckpoint(random_lstm_weights(1, n), mean, std, temperature=1.7)
    config = TrainConfig(epochs=1, batch_size=8, chunk_seconds=4.0, learning_rate=1e-12)
    tuned = train(seqs[:2], seqs[2:], config, initial=initial)
    np.testing.assert_array_equal(tuned.feature_mean, mean)
    np.testing.assert_array_equal(tuned.feature_std, std)
    assert tuned.feature_config == initial.feature_config
    w0, w1 = initial.weights, tuned.weights
    np.testing.assert_allclose(w1.w_ih, w0.w_ih, atol=1e-6)
    np.testing.assert_allclose(w1.w_hh, w0.w_hh, atol=1e-6)
    np.testing.assert_allclose(w1.b, w0.b, atol=1e-6)
    # the head as trained: the folded-in temperatures divided out again
    np.testing.assert_allclose(w1.w_out * tuned.temperature, w0.w_out * 1.7, atol=1e-5)
    np.testing.assert_allclose(w1.b_out * tuned.temperature, w0.b_out * 1.7, atol=1e-5)
    other = dataclasses.replace(FeatureConfig(), dominant="left")
    with pytest.raises(ConfigError, match="keeps the initial model's feature set"):
        train(seqs[:2], seqs[2:], config, other, initial=initial)
    with pytest.raises(ConfigError, match="clock"):
        train(seqs[:2], seqs[2:], dataclasses.replace(config, rate_hz=50.0), initial=initial)


def test_hidden_size_is_a_training_choice_the_model_file_carries(tmp_path) -> None:
    """`TrainConfig.hidden_size` sets the LSTM's units; the saved file reloads with them
    and classifies; fine-tuning keeps the initial model's units (another size is refused
    by name), and a size no model file could hold is refused before training."""
    import dataclasses

    from qp_bimanual.classifier.checkpoint import MAX_HIDDEN_SIZE, load_checkpoint

    seqs = [
        sequence_from_trajectory(SimulatedOperatorSource(20.0, seed=s).trajectory, f"op{s}", 100.0)
        for s in range(3)
    ]
    config = TrainConfig(epochs=1, batch_size=8, chunk_seconds=4.0, hidden_size=12)
    small = train(seqs[:2], seqs[2:], config)
    assert small.weights.hidden_size == 12 and small.weights.w_hh.shape == (48, 12)
    loaded = load_checkpoint(small.save(tmp_path / "h12.npz"))
    assert loaded.weights.hidden_size == 12
    accuracy = evaluate_sequences(small, seqs[2:])["frame_accuracy"]
    assert evaluate_sequences(loaded, seqs[2:])["frame_accuracy"] == accuracy
    with pytest.raises(ConfigError, match="keeps the initial model's 12 hidden units"):
        train(seqs[:2], seqs[2:], dataclasses.replace(config, hidden_size=30), initial=loaded)
    for bad in (0, MAX_HIDDEN_SIZE + 1):
        with pytest.raises(ConfigError, match="hidden_size"):
            TrainConfig(hidden_size=bad)


def test_a_class_weight_makes_the_model_call_that_class_more() -> None:
    """The same tiny run with the seeking classes' cross-entropy weighted ×20: the model
    calls seeking on at least twice as many held-out samples (the control: weights 1);
    weights are refused for a loss they do not weight, or out of range."""
    from qp_bimanual.actions import ACTION_LABELS
    from qp_bimanual.classifier.evaluate import decide

    seqs = [
        sequence_from_trajectory(SimulatedOperatorSource(40.0, seed=s).trajectory, f"op{s}", 100.0)
        for s in range(6)
    ]
    train_set, val, test = split_by_operator(seqs, 0.17, 0.17, seed=0)
    seeking = [LABEL_INDEX["right_hand_seeking"], LABEL_INDEX["left_hand_seeking"]]
    weights = tuple(20.0 if i in seeking else 1.0 for i in range(len(ACTION_LABELS)))
    called = {}
    for name, class_weights in (("plain", ()), ("weighted", weights)):
        config = TrainConfig(
            epochs=6, batch_size=8, chunk_seconds=6.0, loss="ce", class_weights=class_weights
        )
        checkpoint = train(train_set, [], config)
        decisions = np.concatenate([decide(checkpoint, s) for s in test])
        called[name] = np.isin(decisions, seeking).mean()
    assert called["weighted"] >= 2.0 * called["plain"] + 0.02, called
    with pytest.raises(ConfigError, match="use loss 'ce'"):
        TrainConfig(loss="mse", class_weights=weights)
    with pytest.raises(ConfigError, match="class_weights must be 7 numbers"):
        TrainConfig(loss="ce", class_weights=(1.0, 2.0))
    with pytest.raises(ConfigError, match="class_weights must be 7 numbers"):
        TrainConfig(loss="ce", class_weights=(0.0,) * 7)


def test_the_smoothing_loss_is_the_truncated_squared_change_of_log_probabilities() -> None:
    """The smoothing loss equals the NumPy mean over chunks, steps and classes of
    min(|log p_t − log p_{t−1}|, τ)²; a change beyond τ adds no gradient, and the earlier
    step gets none (it is held constant); λ out of range is refused."""
    torch = pytest.importorskip("torch")
    from qp_bimanual.classifier.train import SMOOTHING_CLIP, _smoothing_loss

    generator = torch.Generator().manual_seed(0)
    logits = (
        3.0 * torch.randn(3, 40, 7, generator=generator, dtype=torch.float64)
    ).requires_grad_()
    log_p = torch.log_softmax(logits, -1).detach().numpy()
    change = np.abs(np.diff(log_p, axis=1))
    assert (change > SMOOTHING_CLIP).any() and (change < SMOOTHING_CLIP).any()  # both branches
    expected = np.mean(np.minimum(change, SMOOTHING_CLIP) ** 2)
    assert float(_smoothing_loss(torch, logits).detach()) == pytest.approx(expected, rel=1e-12)
    # a two-step chunk: the gradient moves only the later step
    two = torch.tensor(
        [[[0.0, 1.0, 2.0], [2.0, 0.0, 1.0]]], dtype=torch.float64, requires_grad=True
    )
    _smoothing_loss(torch, two).backward()
    assert torch.all(two.grad[0, 0] == 0.0) and torch.any(two.grad[0, 1] != 0.0)
    for bad in (-0.1, 10.5, float("nan"), True, "1"):
        with pytest.raises(ConfigError, match="smoothing must be a number in"):
            TrainConfig(smoothing=bad)
