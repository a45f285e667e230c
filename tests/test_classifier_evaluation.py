"""Classifier evaluation extras: calibration metrics, one decision entry point, per-file
table, scale / tempo sweep and their CLI (tiny random models, short simulated data)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import random_lstm_weights

from qp_bimanual.actions import ACTION_LABELS, LABEL_INDEX, NULL_LABEL
from qp_bimanual.classifier import ModelCheckpoint, evaluate
from qp_bimanual.classifier.dataset import (
    UNLABELLED,
    LabelledSequence,
    sequence_from_trajectory,
)
from qp_bimanual.classifier.evaluate import (
    CALIBRATION_BINS,
    SWEEP_POINTS,
    calibration_metrics,
    decide,
    decide_with_probabilities,
    evaluate_by_file,
    evaluate_recordings,
    evaluate_sequences,
    evaluate_sweep,
    sweep_trajectory,
)
from qp_bimanual.cli import main
from qp_bimanual.errors import ConfigError
from qp_bimanual.features import N_FEATURES
from qp_bimanual.input.trajectory_file import HandTrajectory, write_trajectory
from qp_bimanual.operators import GeneratorConfig, OperatorStyle, SimulatedOperator

HIDDEN = 8  # tiny LSTM: fast, and its outputs still vary with the input
RECORDING_S = 20.0  # [s] per simulated recording


def _tiny_checkpoint(seed: int = 2, window: int = 10) -> ModelCheckpoint:
    """A random 8-unit model (seed 2 gets ~12 % of the test data's core samples right
    and catches onsets, so the latency and accuracy comparisons are not all NaN / 0)."""
    f = N_FEATURES
    weights = random_lstm_weights(seed, f, HIDDEN, input_scale=0.8, head_scale=1.5)
    return ModelCheckpoint(
        weights=weights,
        feature_mean=np.zeros(f),
        feature_std=np.ones(f),
        window=window,
    )


def _trajectory(seed: int, seconds: float = RECORDING_S, name: str = "") -> HandTrajectory:
    style = OperatorStyle.sample(np.random.default_rng(seed), GeneratorConfig())
    trajectory = SimulatedOperator(style, seed).generate(seconds, 100.0)
    return dataclasses.replace(trajectory, path=Path(name or f"op{seed}.csv"))


def _sequence(ckpt: ModelCheckpoint, trajectory: HandTrajectory, op: str) -> LabelledSequence:
    return sequence_from_trajectory(
        trajectory, op, ckpt.rate_hz, ckpt.feature_config, str(trajectory.path)
    )


def _headline(metrics: dict) -> list[object]:
    """Core accuracy, macro-F1, onset latency median, false switches/min of a metrics
    dict or a table row (NaN as the string "nan", so that equal NaNs compare equal)."""
    latency = metrics.get("onset_latency_median_ms")
    if latency is None:
        latency = metrics["onset_latency_ms"]["median"]
    values = [metrics["core_accuracy"], metrics["macro_f1"], latency]
    values.append(metrics["false_switches_per_min"])
    return ["nan" if math.isnan(v) else v for v in values]


@pytest.fixture(scope="module")
def ckpt() -> ModelCheckpoint:
    return _tiny_checkpoint()


@pytest.fixture(scope="module")
def trajectories() -> list[HandTrajectory]:
    return [_trajectory(1), _trajectory(2)]


@pytest.fixture(scope="module")
def sequences(ckpt, trajectories) -> list[LabelledSequence]:
    return [_sequence(ckpt, tr, f"operator_{i}") for i, tr in enumerate(trajectories)]


# --- calibration ------------------------------------------------------------------


def test_ece_of_perfectly_calibrated_confidences_is_zero() -> None:
    """ECE ≈ 0 when every bin's accuracy equals its confidence (exactly by construction,
    and within sampling noise for correct ~ Bernoulli(confidence))."""
    confidence = np.repeat([0.2, 0.5, 0.8, 1.0], 10)
    correct = np.concatenate([np.arange(10) < k for k in (2, 5, 8, 10)])
    exact = calibration_metrics(confidence, correct)
    assert exact["ece"] == pytest.approx(0.0, abs=1e-12)
    assert exact["mce"] == pytest.approx(0.0, abs=1e-12)
    rng = np.random.default_rng(0)
    confidence = rng.uniform(0.0, 1.0, 200_000)
    sampled = calibration_metrics(confidence, rng.uniform(size=confidence.size) < confidence)
    assert sampled["ece"] < 0.01


def test_ece_mce_nll_brier_of_an_overconfident_set_match_hand_computation() -> None:
    """100 decisions at 0.9 with 60 right and 50 at 0.95 with 40 right: ECE =
    (100/150)·0.3 + (50/150)·0.15 = 0.25, MCE = 0.3; NLL and Brier from the class
    probabilities as by hand (a zero true-class probability clipped at 1e-12)."""
    confidence = np.concatenate([np.full(100, 0.9), np.full(50, 0.95)])
    correct = np.concatenate([np.arange(100) < 60, np.arange(50) < 40])
    m = calibration_metrics(confidence, correct)
    assert m["ece"] == pytest.approx(0.25, abs=1e-12)
    assert m["mce"] == pytest.approx(0.3, abs=1e-12)
    assert m["mean_confidence"] == pytest.approx((100 * 0.9 + 50 * 0.95) / 150)
    assert m["accuracy"] == pytest.approx(100 / 150)
    assert math.isnan(m["nll"]) and math.isnan(m["brier"])  # no class probabilities given

    p = np.array([[0.9, 0.1], [0.2, 0.8], [0.0, 1.0]])
    truth = np.array([0, 0, 0])
    m = calibration_metrics(p.max(axis=1), p.argmax(axis=1) == truth, probabilities=p, truth=truth)
    assert m["nll"] == pytest.approx(-(math.log(0.9) + math.log(0.2) + math.log(1e-12)) / 3)
    assert m["brier"] == pytest.approx((0.02 + 1.28 + 2.0) / 3)


def test_calibration_bins_partition_the_samples() -> None:
    """The per-bin counts sum to N (confidences 0 and 1 included), the bins tile [0, 1]
    and empty bins carry no confidence or accuracy."""
    rng = np.random.default_rng(1)
    confidence = np.concatenate([[0.0, 1.0, 0.5], rng.uniform(0.3, 0.7, 500)])
    m = calibration_metrics(confidence, rng.uniform(size=confidence.size) < 0.5, bins=10)
    assert sum(b["count"] for b in m["bins"]) == confidence.size == m["samples"]
    assert [b["lo"] for b in m["bins"]][0] == 0.0 and m["bins"][-1]["hi"] == 1.0
    for b, nxt in zip(m["bins"], m["bins"][1:]):
        assert b["hi"] == nxt["lo"]
    empty = [b for b in m["bins"] if b["count"] == 0]
    assert empty and all(b["confidence"] is None and b["accuracy"] is None for b in empty)


def test_evaluation_calibration_covers_the_core_samples(ckpt, sequences) -> None:
    """evaluate_sequences' calibration counts every core sample once and its accuracy is
    the core accuracy."""
    m = evaluate_sequences(ckpt, sequences)
    cal = m["calibration"]
    assert len(cal["bins"]) == CALIBRATION_BINS
    assert sum(b["count"] for b in cal["bins"]) == m["core_samples"] == cal["samples"]
    assert cal["accuracy"] == pytest.approx(m["core_accuracy"], abs=1e-12)
    assert 0.0 <= cal["ece"] <= 1.0 and cal["nll"] > 0 and 0 <= cal["brier"] <= 2


# --- one decision entry point ------------------------------------------------------


@pytest.mark.parametrize("margin", [0.0, 0.1])
def test_decide_is_decide_with_probabilities(ckpt, trajectories, margin: float) -> None:
    """decide equals decide_with_probabilities(...)[0]; the probabilities are one (N, C)
    row per sample summing to 1, uniform with decision null before the first tick."""
    valid = trajectories[0].valid.copy()
    valid[:30] = False  # hands not tracked yet: no model-clock tick for 0.3 s
    s = _sequence(ckpt, dataclasses.replace(trajectories[0], valid=valid), "a")
    decisions, probabilities = decide_with_probabilities(ckpt, s, margin)
    assert np.array_equal(decide(ckpt, s, margin), decisions)
    assert probabilities.shape == (len(s.sample_t), len(ACTION_LABELS))
    np.testing.assert_allclose(probabilities.sum(axis=1), 1.0, atol=1e-12)
    before = s.sample_tick == -1
    assert before.any()
    assert np.all(decisions[before] == LABEL_INDEX[NULL_LABEL])
    np.testing.assert_allclose(probabilities[before], 1.0 / len(ACTION_LABELS))
    assert len(set(decisions[~before].tolist())) > 1  # the tiny model does vary


# --- per-file table ------------------------------------------------------------------


def test_by_file_rows_reproduce_single_file_evaluation(ckpt, sequences) -> None:
    """Each by-file row holds what evaluate_sequences gives on that recording alone, and
    evaluate_recordings(by_file=True) adds the same rows to the pooled metrics."""
    rows = evaluate_by_file(ckpt, sequences, 0.1)
    assert len(rows) == len(sequences)
    for row, s in zip(rows, sequences):
        single = evaluate_sequences(ckpt, [s], 0.1)
        assert row["file"] == Path(s.name).name and row["operator"] == s.operator
        assert row["minutes"] == pytest.approx(s.duration / 60.0)
        assert _headline(row) == _headline(single)
        assert row["ece"] == single["calibration"]["ece"]
    pooled = evaluate_recordings(ckpt, sequences, 0.1, by_file=True)
    assert json.dumps(pooled["by_file"]) == json.dumps(rows)  # NaN-aware equality
    assert pooled["core_accuracy"] == evaluate_sequences(ckpt, sequences, 0.1)["core_accuracy"]


# --- sweep -----------------------------------------------------------------------------


def test_sweep_trajectory_identity_and_scaling(trajectories) -> None:
    """Scale 1 / time 1 is the identity; position ×2 doubles every hand distance (between
    the hands and between samples) and keeps the centroid; time ×2 doubles the duration;
    quaternions, validity and labels are unchanged."""
    tr = trajectories[0]
    same = sweep_trajectory(tr, 1.0, 1.0)
    assert np.array_equal(same.t, tr.t) and np.array_equal(same.position, tr.position)
    big = sweep_trajectory(tr, position_scale=2.0)
    between = np.linalg.norm(tr.position[:, 0] - tr.position[:, 1], axis=1)
    np.testing.assert_allclose(
        np.linalg.norm(big.position[:, 0] - big.position[:, 1], axis=1), 2 * between
    )
    np.testing.assert_allclose(np.diff(big.position, axis=0), 2 * np.diff(tr.position, axis=0))
    centre = tr.position[tr.valid].mean(axis=0)
    np.testing.assert_allclose(big.position[tr.valid].mean(axis=0), centre, atol=1e-12)
    slow = sweep_trajectory(tr, time_scale=2.0)
    assert slow.t[-1] - slow.t[0] == pytest.approx(2 * (tr.t[-1] - tr.t[0]))
    assert slow.t[0] == tr.t[0]
    for out in (big, slow):
        assert np.array_equal(out.quaternion, tr.quaternion)
        assert np.array_equal(out.valid, tr.valid) and out.labels == tr.labels
    with pytest.raises(ConfigError, match="time_scale"):
        sweep_trajectory(tr, time_scale=0.0)


def test_sweep_nominal_row_equals_plain_evaluation(ckpt, trajectories, sequences) -> None:
    """The sweep has one row per SWEEP_POINTS entry; its nominal row is the plain
    evaluation, with change 0, and worst_drop_points is the largest loss from it."""
    operators = [s.operator for s in sequences]
    sweep = evaluate_sweep(ckpt, trajectories, operators, 0.1)
    assert [r["point"] for r in sweep["points"]] == [p[0] for p in SWEEP_POINTS]
    nominal, plain = sweep["points"][0], evaluate_sequences(ckpt, sequences, 0.1)
    assert _headline(nominal) == _headline(plain)
    assert nominal["core_accuracy_change_points"] == 0.0
    drops = [-r["core_accuracy_change_points"] for r in sweep["points"][1:]]
    assert sweep["worst_drop_points"] == pytest.approx(max(drops))


def test_sweep_measures_on_the_recordings_own_time_axis(sequences) -> None:
    """A decision stream that is exactly invariant to tempo (the same decision at every
    sample, whatever the speed) scores the nominal figures at time ×2 on the recording's
    own axis; on the stretched axis, where the 0.25 s change margin covers half as much
    of the motion, its core accuracy moves (the confound the own axis removes)."""
    s = sequences[0]
    truth = s.sample_labels
    decision = np.roll(truth, 20)  # the truth 0.2 s late: wrong just after each change
    decision[:20] = truth[0]
    probabilities = np.eye(len(ACTION_LABELS))[decision]
    decided = [(decision, probabilities)]
    nominal = evaluate._metrics([s], decided, 0.0)
    slow = evaluate._rescaled_time(s, 2.0)
    own = evaluate._metrics([evaluate._rescaled_time(slow, 0.5)], decided, 0.0)
    wall = evaluate._metrics([slow], decided, 0.0)
    assert _headline(own) == pytest.approx(_headline(nominal))
    assert abs(wall["core_accuracy"] - nominal["core_accuracy"]) > 0.01


def test_sweep_bad_input_raises_config_error_naming_the_file(ckpt, trajectories) -> None:
    """An unlabelled recording, an unknown label and a recording with under 2 s of
    labelled core data at time ×0.5 each raise ConfigError naming the file."""
    unlabelled = dataclasses.replace(trajectories[0], labels=None, path=Path("nolabels.csv"))
    with pytest.raises(ConfigError, match=r"nolabels\.csv.*no labelled samples"):
        evaluate_sweep(ckpt, [trajectories[1], unlabelled], ["a", "b"])
    labels = ("juggling", *trajectories[0].labels[1:])
    unknown = dataclasses.replace(trajectories[0], labels=labels, path=Path("odd.csv"))
    with pytest.raises(ConfigError, match=r"odd\.csv.*unknown label 'juggling'"):
        evaluate_sweep(ckpt, [unknown], ["a"])
    short = _trajectory(3, seconds=3.0, name="short.csv")
    with pytest.raises(ConfigError, match=r"short\.csv.*too little labelled data.*time x0\.5"):
        evaluate_sweep(ckpt, [trajectories[0], short], ["a", "b"])


# --- CLI -------------------------------------------------------------------------------


def _write_folder(tmp_path: Path, ckpt: ModelCheckpoint) -> tuple[Path, Path]:
    data = tmp_path / "data"
    data.mkdir()
    for seed in (1, 2):
        write_trajectory(data / f"op{seed}.csv", _trajectory(seed))
    return data, ckpt.save(tmp_path / "model.npz")


def test_cli_by_file_and_sweep(tmp_path, capsys, ckpt) -> None:
    """`evaluate-classifier --by-file --sweep --json -` exits 0 with "calibration",
    "by_file" and "sweep"; without --json - it prints both markdown tables; an
    unlabelled CSV exits 2 with a one-line message naming it."""
    data, model = _write_folder(tmp_path, ckpt)
    args = ["evaluate-classifier", str(data), "--model", str(model), "--by-file", "--sweep"]
    assert main([*args, "--json", "-"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert {"calibration", "by_file", "sweep"} <= set(metrics)
    assert [r["file"] for r in metrics["by_file"]] == ["op1.csv", "op2.csv"]
    assert len(metrics["sweep"]["points"]) == len(SWEEP_POINTS)
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "| op1.csv |" in out and "| position x2 |" in out and "worst core-accuracy" in out

    bad = tmp_path / "bad"
    bad.mkdir()
    write_trajectory(bad / "unlabelled.csv", dataclasses.replace(_trajectory(4, 5.0), labels=None))
    assert main(["evaluate-classifier", str(bad), "--model", str(model), "--json", "-"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unlabelled.csv" in err and "no labelled samples" in err and "\n" not in err


def test_cli_plots_write_reliability_diagram(tmp_path, capsys, ckpt) -> None:
    """`--plots DIR` writes reliability.png beside the confusion matrices."""
    data, model = _write_folder(tmp_path, ckpt)
    plots = tmp_path / "plots"
    args = ["evaluate-classifier", str(data), "--model", str(model), "--plots", str(plots)]
    assert main([*args, "--timelines", "0", "--json", "-"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert str(plots / "reliability.png") in metrics["plots"]
    assert (plots / "reliability.png").stat().st_size > 1000


def test_unlabelled_samples_are_outside_the_core(ckpt, trajectories) -> None:
    """Samples without a label take no part in the core samples or the calibration."""
    tr = trajectories[0]
    labels = tuple(None if i < 500 else lab for i, lab in enumerate(tr.labels))
    s = _sequence(ckpt, dataclasses.replace(tr, labels=labels), "a")
    assert np.all(s.sample_labels[:500] == UNLABELLED)
    m = evaluate_sequences(ckpt, [s])
    assert m["calibration"]["samples"] == m["core_samples"] < len(s.sample_t) - 500
