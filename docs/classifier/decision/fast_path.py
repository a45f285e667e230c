"""The vote of w ticks with a fast path (issue 12, eleventh round): where the per-step
argmax has been one class c for the last k ticks, each with probability ≥ θ, decide c;
elsewhere the vote's argmax, as shipped (k = 0, w = 30: ``evaluate-classifier``'s
numbers exactly). The per-step outputs name a seek about 100 ms after its onset and the
30-tick vote about 120 ms later (``onset_profile.py``); the question is whether a
confident run can switch earlier without adding flicker.

Usage: python fast_path.py FOLDER... [--model MODEL.npz]
Prints core accuracy, onset latency median and false switches per minute per rule and
folder.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "round4"))
from decision_rules import decisions_cell  # noqa: E402
from false_switches import folders_and_model  # noqa: E402

from qp_bimanual.classifier.dataset import load_sequences  # noqa: E402
from qp_bimanual.classifier.lstm import lstm_sequence, vote  # noqa: E402

# (w vote ticks, k run ticks, θ); k = 0: the vote alone
RULES = (
    (30, 0, 0.0), (37, 0, 0.0), (45, 0, 0.0), (60, 0, 0.0),
    (30, 10, 0.6), (30, 15, 0.6), (45, 10, 0.6), (45, 15, 0.7),
    (60, 10, 0.8), (60, 15, 0.7), (60, 20, 0.7), (90, 15, 0.7),
)  # fmt: skip


def decide(per_step: np.ndarray, w: int, k: int, theta: float) -> tuple[np.ndarray, np.ndarray]:
    """(decisions per tick, voted probabilities) of the rule (w, k, θ)."""
    voted = vote(per_step, w)
    decisions = voted.argmax(axis=1)
    if k == 0:
        return decisions, voted
    leader = per_step.argmax(axis=1)
    confident = per_step.max(axis=1) >= theta
    run = np.zeros(len(leader), dtype=int)
    for t in range(len(leader)):
        same = t > 0 and leader[t] == leader[t - 1]
        run[t] = (run[t - 1] + 1 if same else 1) if confident[t] else 0
    return np.where(run >= k, leader, decisions), voted


def cell(seqs: list, per_step: list, w: int, k: int, theta: float) -> str:
    """Core accuracy, onset median and false switches per minute, as evaluated."""
    ruled = [decide(p, w, k, theta) for p in per_step]
    return decisions_cell(seqs, [v for _, v in ruled], [d for d, _ in ruled])


def main() -> None:
    folders, ck = folders_and_model(__doc__)
    sets = {f: load_sequences([f], ck.rate_hz, ck.feature_config, 1) for f in folders}
    per_step = {
        f: [lstm_sequence(ck.weights, (s.features - ck.feature_mean) / ck.feature_std) for s in ss]
        for f, ss in sets.items()
    }
    for w, k, theta in RULES:
        rule = f"vote {w}" + (f" + run of {k} at {theta:g}" if k else "")
        cells = [f"{Path(f).name}: {cell(sets[f], per_step[f], w, k, theta)}" for f in folders]
        print(" | ".join([rule, *cells]), flush=True)


if __name__ == "__main__":
    main()
