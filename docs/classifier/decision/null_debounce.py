"""A decision that leaves one action for the next without a step through ``null``: on
fixed per-step probabilities (the model's vote, as shipped), a switch *to* ``null``
happens only once ``null`` has led the vote for more than d ticks, a switch to any other
action at once (issue 12, tenth round). d = 0 is the shipped decision.

Usage: python null_debounce.py FOLDER... [--model MODEL.npz]
Prints core accuracy, onset latency median and false switches per minute per d and
folder.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "round4"))
from decision_rules import rule_cell  # noqa: E402
from false_switches import folders_and_model  # noqa: E402

from qp_bimanual.actions import LABEL_INDEX, NULL_LABEL  # noqa: E402
from qp_bimanual.classifier.dataset import load_sequences  # noqa: E402
from qp_bimanual.classifier.lstm import lstm_sequence, vote  # noqa: E402

DELAYS = (0, 5, 10, 20, 30)  # [ticks] d, at the model clock (100 Hz: 10 ms a tick)


def null_debounce(candidates: np.ndarray, ticks: int, null: int) -> np.ndarray:
    """Decisions following ``candidates`` (the vote's argmax per tick): another action at
    once, ``null`` only after it has led for more than ``ticks`` ticks."""
    out = np.empty_like(candidates)
    current, run = null, 0
    for k, c in enumerate(candidates):
        run = run + 1 if c == null else 0
        if c != current and (c != null or run > ticks):
            current = c
        out[k] = current
    return out


def main() -> None:
    folders, ck = folders_and_model(__doc__)
    null = LABEL_INDEX[NULL_LABEL]
    sets = {f: load_sequences([f], ck.rate_hz, ck.feature_config, 1) for f in folders}
    votes = {
        f: [
            vote(lstm_sequence(ck.weights, (s.features - ck.feature_mean) / ck.feature_std),
                 ck.window)
            for s in seqs
        ]
        for f, seqs in sets.items()
    }  # fmt: skip
    for ticks in DELAYS:
        cells = [f"null after {ticks} ticks"]
        for f, seqs in sets.items():
            rule = lambda v, d=ticks: null_debounce(v.argmax(axis=1), d, null)  # noqa: E731
            cells.append(rule_cell(f, seqs, votes[f], rule))
        print(" | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
