"""Decision rules on fixed per-step probabilities: a shorter vote followed by a debounce
(a switch only after the new class has led the vote for d ticks), for the shipped model
on the families' test sets and the scenario recordings (issue 12, seventh round).

Usage: python decision_rules.py A_test B_test C_test scen_cl [--model MODEL.npz]
(the folders made by reproduce.sh). Prints core accuracy, onset median and false
switches per minute per rule and test set.
"""

from __future__ import annotations

import numpy as np
from false_switches import folders_and_model  # the script beside this one

from qp_bimanual.actions import LABEL_INDEX, NULL_LABEL
from qp_bimanual.classifier import evaluate
from qp_bimanual.classifier.dataset import load_sequences
from qp_bimanual.classifier.lstm import lstm_sequence, vote

WINDOWS = (30, 20, 15, 10)  # [ticks] vote window ω
DEBOUNCES = (0, 5, 10, 15)  # [ticks] d


def debounce(candidates: np.ndarray, ticks: int, initial: int) -> np.ndarray:
    """Decisions that follow ``candidates`` only once one has led for > ``ticks`` ticks."""
    out = np.empty_like(candidates)
    current, leader, run = initial, -1, 0
    for k, c in enumerate(candidates):
        run = run + 1 if c == leader else 1
        leader = c
        if c != current and run > ticks:
            current = c
        out[k] = current
    return out


def decisions_cell(seqs: list, votes: list, decisions: list) -> str:
    """``core accuracy, onset median, false switches/min`` of fixed per-tick
    ``decisions`` (with each sequence's voted probabilities), as ``evaluate-classifier``
    counts them (``null`` before the first tick)."""
    null = LABEL_INDEX[NULL_LABEL]
    decided = []
    for s, voted, ticks in zip(seqs, votes, decisions):
        ticks = np.append(ticks, null)
        padded = np.vstack([voted, np.full((1, voted.shape[1]), 1.0 / voted.shape[1])])
        decided.append((ticks[s.sample_tick], padded[s.sample_tick]))
    m = evaluate._metrics(seqs, decided, 0.0)
    return (
        f"{100 * m['core_accuracy']:.1f} %, "
        f"{m['onset_latency_ms']['median']:.0f} ms, "
        f"{m['false_switches_per_min']:.1f}/min"
    )


def rule_cell(folder: str, seqs: list, votes: list, decide_ticks) -> str:
    """``folder: ...`` (:func:`decisions_cell`) of the decisions ``decide_ticks(voted)``
    (per model-clock tick, from each sequence's voted probabilities)."""
    return f"{folder}: {decisions_cell(seqs, votes, [decide_ticks(v) for v in votes])}"


def main() -> None:
    folders, ck = folders_and_model(__doc__)
    null = LABEL_INDEX[NULL_LABEL]
    sets = {f: load_sequences([f], ck.rate_hz, ck.feature_config, 1) for f in folders}

    def normalised(s):
        return (s.features - ck.feature_mean) / ck.feature_std

    per_step = {
        f: [lstm_sequence(ck.weights, normalised(s)) for s in seqs] for f, seqs in sets.items()
    }
    for window in WINDOWS:
        for ticks in DEBOUNCES:
            cells = [f"vote {window} + debounce {ticks}"]
            for f, seqs in sets.items():
                votes = [vote(p, window) for p in per_step[f]]
                rule = lambda v, d=ticks: debounce(v.argmax(axis=1), d, null)  # noqa: E731
                cells.append(rule_cell(f, seqs, votes, rule))
            print(" | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
