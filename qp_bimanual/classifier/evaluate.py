"""Classifier evaluation on labelled recordings (the ``evaluate-classifier`` metrics).

Decisions are the online classifier's (stateful LSTM on the model clock from the start
of each recording, plurality vote over ω), taken at every input sample (the decision in
force then). Metrics over the labelled samples:

* ``frame_accuracy``: decision = truth, all samples;
* ``core_accuracy``: the same, excluding samples within ``CHANGE_MARGIN`` (0.25 s) of a
  ground-truth label change (either side), where the decision is still catching up;
* ``macro_f1`` and ``per_class`` precision / recall / F1 / support on the same core
  samples (``frame_macro_f1``: on all samples, where every transition costs about an
  onset latency of each segment);
* ``confusion``: 7×7 counts over all samples, rows = truth, columns = decision, SPEC
  order (``core_confusion``: core samples);
* ``onset_latency_ms``: from each ground-truth onset (a label change inside a recording)
  to the first correct decision in that segment, median and p90 (``onsets_missed``:
  segments never recognised);
* ``false_switches_per_min``: decision changes that do not answer a ground-truth change.
  Each truth change is answered by at most one switch: the first decision change to the
  new true label within ``RESPONSE_WINDOW`` (1.5 s). Every other change (a wrong label,
  a flicker and its correction, a late switch) is false;
* ``calibration`` (:func:`calibration_metrics`): how well the voted probability of the
  decided class (its confidence) matches how often that decision is right, core samples.

:func:`evaluate_by_file` gives the headline metrics per recording and
:func:`evaluate_sweep` the scale / tempo invariance sweep (:data:`SWEEP_POINTS`).
Every decision and probability comes from :func:`decide_with_probabilities`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qp_bimanual.actions import ACTION_LABELS, LABEL_INDEX, NULL_LABEL
from qp_bimanual.classifier.augment import transform_trajectory
from qp_bimanual.classifier.checkpoint import ModelCheckpoint
from qp_bimanual.classifier.dataset import (
    UNLABELLED,
    LabelledSequence,
    label_indices,
    require_labels,
    sequence_from_trajectory,
)
from qp_bimanual.classifier.lstm import classify_sequence
from qp_bimanual.errors import ConfigError
from qp_bimanual.input.trajectory_file import HandTrajectory

CHANGE_MARGIN = 0.25  # [s] excluded around ground-truth changes for core accuracy
RESPONSE_WINDOW = 1.5  # [s] a decision change this soon after a truth change follows it
CALIBRATION_BINS = 15  # equal-width confidence bins on [0, 1] of the calibration metrics
NLL_FLOOR = 1e-12  # probabilities clipped to this before the log of the NLL
# (name, position scale, time scale) of the invariance sweep: positions scaled about the
# recording's hand centroid, times t' = t0 + k (t − t0); "nominal" first (the reference)
SWEEP_POINTS: tuple[tuple[str, float, float], ...] = (
    ("nominal", 1.0, 1.0),
    ("position x0.5", 0.5, 1.0),
    ("position x0.75", 0.75, 1.0),
    ("position x1.5", 1.5, 1.0),
    ("position x2", 2.0, 1.0),
    ("time x0.5", 1.0, 0.5),
    ("time x2", 1.0, 2.0),
)
SWEEP_MIN_CORE_S = 2.0  # [s] labelled core time every recording needs at every sweep point


def decide_with_probabilities(
    checkpoint: ModelCheckpoint, sequence: LabelledSequence, switch_margin: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(decisions (N,), voted class probabilities (N, C)) in force at each sample of one
    recording, as the online classifier with ``switch_margin`` gives them: the tick
    outputs of :func:`~qp_bimanual.classifier.lstm.classify_sequence` (the checkpoint's
    weights, ω and vote floor, mean / std) mapped to the samples by
    ``sequence.sample_tick``. Before the first model-clock tick the decision is ``null``
    and the probabilities are uniform (1/C each).

    The one place in this module that runs the model: every metric, table and plot of
    the evaluation takes its decisions and probabilities from here."""
    decisions, voted = classify_sequence(
        checkpoint.weights,
        checkpoint.window,
        sequence.features,
        checkpoint.feature_mean,
        checkpoint.feature_std,
        switch_margin,
        LABEL_INDEX[NULL_LABEL],
        sequence.t,
        checkpoint.vote_floor_s,
        checkpoint.vote_max_span,
    )
    n_classes = checkpoint.weights.n_classes
    voted = np.asarray(voted, dtype=float).reshape(len(decisions), n_classes)
    # index −1 (no tick yet) picks the appended "before the first tick" row
    decisions = np.concatenate([np.asarray(decisions, dtype=int), [LABEL_INDEX[NULL_LABEL]]])
    voted = np.vstack([voted, np.full((1, n_classes), 1.0 / n_classes)])
    return decisions[sequence.sample_tick], voted[sequence.sample_tick]


def decide(
    checkpoint: ModelCheckpoint, sequence: LabelledSequence, switch_margin: float = 0.0
) -> np.ndarray:
    """Decision indices (N,) in force at each sample of one recording (``null`` before
    the first model-clock tick), as the online classifier with ``switch_margin`` gives
    them (:func:`decide_with_probabilities`)."""
    return decide_with_probabilities(checkpoint, sequence, switch_margin)[0]


def near_change(t: np.ndarray, truth: np.ndarray, margin: float) -> np.ndarray:
    """(N,) True within ``margin`` seconds of a change of ``truth``."""
    change_times = t[1:][truth[1:] != truth[:-1]]
    if len(change_times) == 0:
        return np.zeros(len(t), dtype=bool)
    pos = np.searchsorted(change_times, t)
    before = np.abs(t - change_times[np.maximum(pos - 1, 0)])
    after = np.abs(change_times[np.minimum(pos, len(change_times) - 1)] - t)
    return np.minimum(before, after) <= margin


def sequence_events(
    t: np.ndarray, truth: np.ndarray, decision: np.ndarray
) -> tuple[list[float], int, int]:
    """(onset latencies [s], onsets missed, false decision switches) of one recording."""
    latencies, missed = [], 0
    changes = np.flatnonzero(truth[1:] != truth[:-1]) + 1
    bounds = [*changes.tolist(), len(t)]
    for start, end in zip(changes.tolist(), bounds[1:]):
        if truth[start] == UNLABELLED:
            continue
        hit = np.flatnonzero(decision[start:end] == truth[start])
        if len(hit):
            latencies.append(float(t[start + hit[0]] - t[start]))
        else:
            missed += 1
    return latencies, missed, len(false_switch_indices(t, truth, decision))


def false_switch_indices(t: np.ndarray, truth: np.ndarray, decision: np.ndarray) -> list[int]:
    """The samples at which the decision switches falsely: every change that is not the
    first switch to a truth change's new label within ``RESPONSE_WINDOW`` of it."""
    changes = np.flatnonzero(truth[1:] != truth[:-1]) + 1
    change_times = t[changes]
    answered: set[int] = set()  # truth changes already followed by their decision switch
    out = []
    for j in np.flatnonzero(decision[1:] != decision[:-1]) + 1:
        k = int(np.searchsorted(change_times, t[j], side="right")) - 1
        follows = (
            k >= 0
            and k not in answered
            and t[j] - change_times[k] <= RESPONSE_WINDOW
            and decision[j] == truth[j]
        )
        if follows:
            answered.add(k)
        else:
            out.append(int(j))
    return out


def evaluate_sequences(
    checkpoint: ModelCheckpoint,
    sequences: Sequence[LabelledSequence],
    switch_margin: float = 0.0,
) -> dict:
    """The metrics above over ``sequences`` (JSON-ready), decisions with ``switch_margin``
    hysteresis; unlabelled data raises :class:`~qp_bimanual.errors.ConfigError`."""
    require_labels(sequences, "evaluation")
    return _metrics(sequences, _decide_all(checkpoint, sequences, switch_margin), switch_margin)


def evaluate_by_file(
    checkpoint: ModelCheckpoint,
    sequences: Sequence[LabelledSequence],
    switch_margin: float = 0.0,
) -> list[dict]:
    """One row per recording (:func:`evaluate_sequences` on that recording alone): file
    name, operator, minutes, core accuracy, macro-F1, onset latency median [ms], false
    switches per minute and ECE. A recording without labels raises
    :class:`~qp_bimanual.errors.ConfigError` naming it."""
    return _by_file(sequences, _decide_all(checkpoint, sequences, switch_margin), switch_margin)


def evaluate_recordings(
    checkpoint: ModelCheckpoint,
    sequences: Sequence[LabelledSequence],
    switch_margin: float = 0.0,
    by_file: bool = False,
) -> dict:
    """:func:`evaluate_sequences`, plus ``"by_file"`` (:func:`evaluate_by_file`) when
    ``by_file``, running the model once per recording for both."""
    require_labels(sequences, "evaluation")
    decided = _decide_all(checkpoint, sequences, switch_margin)
    metrics = _metrics(sequences, decided, switch_margin)
    if by_file:
        metrics["by_file"] = _by_file(sequences, decided, switch_margin)
    return metrics


Decided = list[tuple[np.ndarray, np.ndarray]]  # (decisions (N,), probabilities (N, C)) each


def _decide_all(
    checkpoint: ModelCheckpoint, sequences: Sequence[LabelledSequence], switch_margin: float
) -> Decided:
    return [decide_with_probabilities(checkpoint, s, switch_margin) for s in sequences]


def _core_samples(t: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(N,) labelled samples more than ``CHANGE_MARGIN`` from a ground-truth change."""
    return (truth != UNLABELLED) & ~near_change(t, truth, CHANGE_MARGIN)


def _metrics(sequences: Sequence[LabelledSequence], decided: Decided, switch_margin: float) -> dict:
    """The module's metrics of ``sequences`` given their decisions and probabilities."""
    n_classes = len(ACTION_LABELS)
    confusion = np.zeros((n_classes, n_classes), dtype=int)
    core_confusion = np.zeros((n_classes, n_classes), dtype=int)
    latencies: list[float] = []
    missed = false = 0
    minutes = 0.0
    core_probabilities, core_truth, core_decision = [], [], []
    for s, (decision, probabilities) in zip(sequences, decided, strict=True):
        t, truth = s.sample_t, s.sample_labels
        labelled = truth != UNLABELLED
        core = _core_samples(t, truth)
        np.add.at(confusion, (truth[labelled], decision[labelled]), 1)
        np.add.at(core_confusion, (truth[core], decision[core]), 1)
        core_probabilities.append(probabilities[core])
        core_truth.append(truth[core])
        core_decision.append(decision[core])
        lat, miss, fs = sequence_events(t, truth, decision)
        latencies += lat
        missed += miss
        false += fs
        minutes += s.duration / 60.0
    p_core = np.concatenate(core_probabilities).reshape(-1, n_classes)
    y_core, d_core = np.concatenate(core_truth), np.concatenate(core_decision)
    confidence = np.take_along_axis(p_core, d_core[:, None], axis=1)[:, 0]
    calibration = calibration_metrics(
        confidence, d_core == y_core, probabilities=p_core, truth=y_core
    )
    precision, recall, f1, support = _per_class(core_confusion)
    present = support > 0
    total, core_total = int(confusion.sum()), int(core_confusion.sum())
    return {
        "switch_margin": switch_margin,
        "samples": total,
        "core_samples": core_total,
        "recordings": len(sequences),
        "minutes": minutes,
        "frame_accuracy": float(np.trace(confusion) / total) if total else float("nan"),
        "core_accuracy": (
            float(np.trace(core_confusion) / core_total) if core_total else float("nan")
        ),
        "macro_f1": float(f1[present].mean()) if present.any() else float("nan"),
        "frame_macro_f1": _macro_f1(confusion),
        "per_class": {
            label: {
                "precision": float(precision[i]),
                "recall": float(recall[i]),
                "f1": float(f1[i]),
                "support": int(support[i]),
            }
            for i, label in enumerate(ACTION_LABELS)
        },
        "confusion": confusion.tolist(),
        "core_confusion": core_confusion.tolist(),
        "labels": list(ACTION_LABELS),
        "onset_latency_ms": {
            "median": 1e3 * float(np.median(latencies)) if latencies else float("nan"),
            "p90": 1e3 * float(np.percentile(latencies, 90)) if latencies else float("nan"),
            "onsets": len(latencies) + missed,
        },
        "onsets_missed": missed,
        "false_switches_per_min": false / minutes if minutes > 0 else float("nan"),
        "calibration": calibration,
    }


def _by_file(
    sequences: Sequence[LabelledSequence], decided: Decided, switch_margin: float
) -> list[dict]:
    """The :func:`evaluate_by_file` rows given the decisions and probabilities."""
    rows = []
    for s, d in zip(sequences, decided, strict=True):
        require_labels([s], "evaluation by file")
        m = _metrics([s], [d], switch_margin)
        rows.append(
            {
                "file": Path(s.name).name,
                "path": s.name,
                "operator": s.operator,
                "minutes": m["minutes"],
                "core_accuracy": m["core_accuracy"],
                "macro_f1": m["macro_f1"],
                "onset_latency_median_ms": m["onset_latency_ms"]["median"],
                "false_switches_per_min": m["false_switches_per_min"],
                "ece": m["calibration"]["ece"],
            }
        )
    return rows


def calibration_metrics(
    confidence: np.ndarray,
    correct: np.ndarray,
    bins: int = CALIBRATION_BINS,
    *,
    probabilities: np.ndarray | None = None,
    truth: np.ndarray | None = None,
) -> dict:
    """Calibration of N decisions with ``confidence`` (N,) (the voted probability of the
    decided class) and ``correct`` (N,) (decision = truth), JSON-ready.

    With ``bins`` equal-width bins B_b = [b/B, (b+1)/B) on [0, 1] (the last one closed),
    n_b samples in B_b, acc_b = mean(correct) and conf_b = mean(confidence) there:

    * ``ece`` = Σ_b (n_b / N) |acc_b − conf_b| (expected calibration error);
    * ``mce`` = max over non-empty bins of |acc_b − conf_b| (maximum calibration error);
    * ``mean_confidence`` and ``accuracy`` over all N;
    * ``nll`` = −(1/N) Σ_i log max(p_i[y_i], 1e-12) and ``brier`` = (1/N) Σ_i Σ_c
      (p_i[c] − [c = y_i])², from the voted ``probabilities`` (N, C) and the true class
      indices ``truth`` (N,) (NaN when those are not given);
    * ``bins``: ``[{"lo", "hi", "count", "confidence", "accuracy"}, ...]`` (confidence
      and accuracy None for an empty bin).

    With N = 0 every number is NaN and every bin empty.
    """
    if bins < 1:
        raise ConfigError(f"calibration needs at least 1 bin, got {bins}")
    confidence = np.asarray(confidence, dtype=float).reshape(-1)
    correct = np.asarray(correct, dtype=bool).reshape(-1)
    if confidence.shape != correct.shape:
        raise ConfigError(f"calibration: {len(confidence)} confidences for {len(correct)} outcomes")
    n = len(confidence)
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.searchsorted(edges, confidence, side="right") - 1, 0, bins - 1)
    count = np.bincount(which, minlength=bins)
    conf_sum = np.bincount(which, weights=confidence, minlength=bins)
    acc_sum = np.bincount(which, weights=correct.astype(float), minlength=bins)
    filled = count > 0
    conf_b = np.divide(conf_sum, count, out=np.zeros(bins), where=filled)
    acc_b = np.divide(acc_sum, count, out=np.zeros(bins), where=filled)
    gap = np.abs(acc_b - conf_b)
    nan = float("nan")
    nll = brier = nan
    if probabilities is not None and truth is not None and n:
        p = np.asarray(probabilities, dtype=float).reshape(n, -1)
        y = np.asarray(truth, dtype=int).reshape(n)
        nll = float(-np.mean(np.log(np.maximum(p[np.arange(n), y], NLL_FLOOR))))
        one_hot = np.zeros_like(p)
        one_hot[np.arange(n), y] = 1.0
        brier = float(np.mean(np.sum((p - one_hot) ** 2, axis=1)))
    return {
        "ece": float(np.sum(count * gap) / n) if n else nan,
        "mce": float(gap[filled].max()) if n else nan,
        "mean_confidence": float(confidence.mean()) if n else nan,
        "accuracy": float(correct.mean()) if n else nan,
        "nll": nll,
        "brier": brier,
        "samples": n,
        "bins": [
            {
                "lo": float(edges[b]),
                "hi": float(edges[b + 1]),
                "count": int(count[b]),
                "confidence": float(conf_b[b]) if filled[b] else None,
                "accuracy": float(acc_b[b]) if filled[b] else None,
            }
            for b in range(bins)
        ],
    }


def sweep_trajectory(
    trajectory: HandTrajectory, position_scale: float = 1.0, time_scale: float = 1.0
) -> HandTrajectory:
    """``trajectory`` scaled in space about its centroid and in time about its start
    (:func:`~qp_bimanual.classifier.augment.transform_trajectory`, the same transform the
    training augmentation draws from); errors name the sweep."""
    try:
        return transform_trajectory(trajectory, position_scale, time_scale)
    except ConfigError as exc:
        raise ConfigError(f"sweep: {exc}") from None


def _sweep_name(trajectory: HandTrajectory, index: int) -> str:
    return str(trajectory.path) if trajectory.path is not None else f"trajectory {index}"


def check_sweep_input(trajectories: Sequence[HandTrajectory]) -> None:
    """Raise :class:`~qp_bimanual.errors.ConfigError` naming the recording and the problem
    unless each of ``trajectories`` has labels, only known ones, and at least
    ``SWEEP_MIN_CORE_S`` of labelled core time (samples more than ``CHANGE_MARGIN`` from
    a label change, each counted for the time to the next sample) at every point of
    ``SWEEP_POINTS``."""
    if not trajectories:
        raise ConfigError("sweep: no recordings")
    for i, trajectory in enumerate(trajectories):
        name = _sweep_name(trajectory, i)
        n = len(trajectory.t)
        truth = label_indices(trajectory.labels, n, name)  # unknown labels raise here
        if not np.any(truth != UNLABELLED):
            raise ConfigError(
                f"{name}: no labelled samples (the sweep needs a 'label' column, SPEC section 9)"
            )
        for point, _, time_scale in SWEEP_POINTS:
            t = trajectory.t[0] + time_scale * (trajectory.t - trajectory.t[0])
            dt = np.diff(t)
            dt = np.append(dt, np.median(dt)) if n > 1 else np.zeros(n)
            core_s = float(dt[_core_samples(t, truth)].sum())
            if core_s < SWEEP_MIN_CORE_S:
                raise ConfigError(
                    f"{name}: too little labelled data for the sweep: {core_s:.2f} s of "
                    f"labelled samples away from label changes at '{point}' (time x"
                    f"{time_scale:g}), at least {SWEEP_MIN_CORE_S:g} s needed"
                )


def evaluate_sweep(
    checkpoint: ModelCheckpoint,
    trajectories: Sequence[HandTrajectory],
    operators: Sequence[str],
    switch_margin: float = 0.0,
) -> dict:
    """Scale / tempo invariance: the recordings evaluated at every point of
    ``SWEEP_POINTS`` (:func:`sweep_trajectory`, then the checkpoint's model clock and
    features, as in evaluation). Each row: core accuracy, macro-F1, onset latency median
    [ms], false switches per minute and ``core_accuracy_change_points`` = 100 (acc −
    acc_nominal); ``worst_drop_points`` = max over the other points of 100 (acc_nominal −
    acc) (positive: a loss), ``worst_point`` the point giving it.

    The metrics are measured on the recording's own time axis, t = t₀ + (t' − t₀) / k:
    the change margin, the response window, latencies and minutes mean the same part of
    the same motion at every point, so a classifier that is exactly invariant to tempo
    scores exactly the nominal figures. On the stretched axis (``wall_time`` in each
    row: what a clock beside the person reads) a fixed 0.25 s margin around each change
    would cover half as much of the motion at time ×2, counting samples that are
    excluded at nominal. Bad input (no labels, unknown labels, too little data at a
    point) raises :class:`~qp_bimanual.errors.ConfigError` naming the file
    (:func:`check_sweep_input`)."""
    if len(trajectories) != len(operators):
        raise ConfigError(f"sweep: {len(trajectories)} recordings but {len(operators)} operators")
    check_sweep_input(trajectories)
    rows = []
    for point, position_scale, time_scale in SWEEP_POINTS:
        sequences = [
            sequence_from_trajectory(
                sweep_trajectory(trajectory, position_scale, time_scale),
                operator,
                checkpoint.rate_hz,
                checkpoint.feature_config,
                _sweep_name(trajectory, i),
            )
            for i, (trajectory, operator) in enumerate(zip(trajectories, operators))
        ]
        decided = _decide_all(checkpoint, sequences, switch_margin)
        own_axis = [_rescaled_time(s, 1.0 / time_scale) for s in sequences]
        m = _metrics(own_axis, decided, switch_margin)
        wall = m if time_scale == 1.0 else _metrics(sequences, decided, switch_margin)
        rows.append(
            {
                "point": point,
                "position_scale": position_scale,
                "time_scale": time_scale,
                "core_accuracy": m["core_accuracy"],
                "macro_f1": m["macro_f1"],
                "onset_latency_median_ms": m["onset_latency_ms"]["median"],
                "false_switches_per_min": m["false_switches_per_min"],
                "wall_time": {
                    "core_accuracy": wall["core_accuracy"],
                    "onset_latency_median_ms": wall["onset_latency_ms"]["median"],
                    "false_switches_per_min": wall["false_switches_per_min"],
                },
            }
        )
    nominal = rows[0]["core_accuracy"]
    for row in rows:
        row["core_accuracy_change_points"] = 100.0 * (row["core_accuracy"] - nominal)
        wall = row["wall_time"]
        wall["core_accuracy_change_points"] = 100.0 * (wall["core_accuracy"] - nominal)
    worst = min(rows[1:], key=lambda r: r["core_accuracy_change_points"])
    return {
        "switch_margin": switch_margin,
        "recordings": len(trajectories),
        "points": rows,
        "worst_drop_points": -worst["core_accuracy_change_points"],
        "worst_point": worst["point"],
    }


def _rescaled_time(s: LabelledSequence, k: float) -> LabelledSequence:
    """``s`` with its tick and sample times mapped t₀ + k (t − t₀) (t₀: its first sample)."""
    if k == 1.0 or len(s.sample_t) == 0:
        return s
    t0 = s.sample_t[0]
    return dataclasses.replace(s, t=t0 + k * (s.t - t0), sample_t=t0 + k * (s.sample_t - t0))


# markdown table columns: (header, row key, decimals; None = as text, "+" = signed 1 decimal)
_BY_FILE_COLUMNS = (
    ("file", "file", None),
    ("operator", "operator", None),
    ("min", "minutes", 2),
    ("core acc", "core_accuracy", 3),
    ("macro-F1", "macro_f1", 3),
    ("onset median [ms]", "onset_latency_median_ms", 0),
    ("false switches/min", "false_switches_per_min", 2),
    ("ECE", "ece", 3),
)
_SWEEP_COLUMNS = (
    ("point", "point", None),
    ("core acc", "core_accuracy", 3),
    ("Δ core acc [points]", "core_accuracy_change_points", "+"),
    ("macro-F1", "macro_f1", 3),
    ("onset median [ms]", "onset_latency_median_ms", 0),
    ("false switches/min", "false_switches_per_min", 2),
    ("Δ on the wall axis [points]", "wall_change_points", "+"),
)


def _markdown(columns: Sequence[tuple[str, str, int | str | None]], rows: Sequence[dict]) -> str:
    """``rows`` as a markdown table of ``columns``."""

    def cell(value: object, digits: int | str | None) -> str:
        if digits is None or not isinstance(value, float):
            return str(value)
        if not np.isfinite(value):
            return "nan"
        return f"{value:+.1f}" if digits == "+" else f"{value:.{digits}f}"

    lines = ["| " + " | ".join(c[0] for c in columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        lines.append("| " + " | ".join(cell(row[key], d) for _, key, d in columns) + " |")
    return "\n".join(lines)


def by_file_table(rows: Sequence[dict]) -> str:
    """The :func:`evaluate_by_file` rows as a markdown table."""
    return _markdown(_BY_FILE_COLUMNS, rows)


def sweep_table(sweep: dict) -> str:
    """The :func:`evaluate_sweep` points as a markdown table, the worst drop below."""
    rows = [
        {**row, "wall_change_points": row["wall_time"]["core_accuracy_change_points"]}
        for row in sweep["points"]
    ]
    return (
        f"{_markdown(_SWEEP_COLUMNS, rows)}\n\nworst core-accuracy drop from "
        f"nominal: {sweep['worst_drop_points']:.1f} points ({sweep['worst_point']})"
    )


def _per_class(confusion: np.ndarray) -> tuple[np.ndarray, ...]:
    """(precision, recall, F1, support) per class of a confusion matrix (rows = truth)."""
    n = len(confusion)
    support = confusion.sum(axis=1)
    predicted = confusion.sum(axis=0)
    tp = np.diag(confusion)
    precision = np.divide(tp, predicted, out=np.zeros(n), where=predicted > 0)
    recall = np.divide(tp, support, out=np.zeros(n), where=support > 0)
    denom = precision + recall
    f1 = np.divide(2 * precision * recall, denom, out=np.zeros(n), where=denom > 0)
    return precision, recall, f1, support


def _macro_f1(confusion: np.ndarray) -> float:
    """Mean F1 over the classes present in the truth."""
    _, _, f1, support = _per_class(confusion)
    return float(f1[support > 0].mean()) if (support > 0).any() else float("nan")
