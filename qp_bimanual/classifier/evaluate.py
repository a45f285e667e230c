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
  a flicker and its correction, a late switch) is false.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qp_bimanual.actions import ACTION_LABELS, LABEL_INDEX, NULL_LABEL
from qp_bimanual.classifier.checkpoint import ModelCheckpoint
from qp_bimanual.classifier.dataset import UNLABELLED, LabelledSequence, require_labels
from qp_bimanual.classifier.lstm import classify_sequence

CHANGE_MARGIN = 0.25  # [s] excluded around ground-truth changes for core accuracy
RESPONSE_WINDOW = 1.5  # [s] a decision change this soon after a truth change follows it


def decide(
    checkpoint: ModelCheckpoint, sequence: LabelledSequence, switch_margin: float = 0.0
) -> np.ndarray:
    """Decision indices (N,) in force at each sample of one recording (``null`` before
    the first model-clock tick), as the online classifier with ``switch_margin`` gives
    them."""
    decisions, _ = classify_sequence(
        checkpoint.weights,
        checkpoint.window,
        sequence.features,
        checkpoint.feature_mean,
        checkpoint.feature_std,
        switch_margin,
        LABEL_INDEX[NULL_LABEL],
    )
    before_first = np.array([LABEL_INDEX[NULL_LABEL]])
    return np.concatenate([decisions, before_first])[sequence.sample_tick]


def _near_change(t: np.ndarray, truth: np.ndarray, margin: float) -> np.ndarray:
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
    false = 0
    change_times = t[changes]
    answered: set[int] = set()  # truth changes already followed by their decision switch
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
            false += 1
    return latencies, missed, false


def evaluate_sequences(
    checkpoint: ModelCheckpoint,
    sequences: Sequence[LabelledSequence],
    switch_margin: float = 0.0,
) -> dict:
    """The metrics above over ``sequences`` (JSON-ready), decisions with ``switch_margin``
    hysteresis; unlabelled data raises :class:`~qp_bimanual.errors.ConfigError`."""
    require_labels(sequences, "evaluation")
    n_classes = len(ACTION_LABELS)
    confusion = np.zeros((n_classes, n_classes), dtype=int)
    core_confusion = np.zeros((n_classes, n_classes), dtype=int)
    latencies: list[float] = []
    missed = false = 0
    minutes = 0.0
    for s in sequences:
        decision = decide(checkpoint, s, switch_margin)
        t, truth = s.sample_t, s.sample_labels
        labelled = truth != UNLABELLED
        core = labelled & ~_near_change(t, truth, CHANGE_MARGIN)
        np.add.at(confusion, (truth[labelled], decision[labelled]), 1)
        np.add.at(core_confusion, (truth[core], decision[core]), 1)
        lat, miss, fs = sequence_events(t, truth, decision)
        latencies += lat
        missed += miss
        false += fs
        minutes += s.duration / 60.0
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
    }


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
