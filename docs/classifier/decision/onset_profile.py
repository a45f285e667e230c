"""What the model says as a reach begins (issue 12, eleventh round): the mean per-step
probabilities (the LSTM's output at each model-clock tick) and the voted ones (the
decision's, over ω ticks) of the previous label, ``null`` and the seek, from 10 ticks
before each ground-truth onset of a seek to 60 after, separately for seeks that follow
another action and seeks that follow ``null`` (then "previous" is ``null`` itself).

Usage: python onset_profile.py FOLDER... [--model MODEL.npz]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "round4"))
from false_switches import folders_and_model  # noqa: E402

from qp_bimanual.actions import ACTION_LABELS, LABEL_INDEX, NULL_LABEL  # noqa: E402
from qp_bimanual.classifier.dataset import load_sequences  # noqa: E402
from qp_bimanual.classifier.lstm import lstm_sequence, vote  # noqa: E402

OFFSETS = np.arange(-10, 61, 5)  # [ticks] from the onset (100 Hz: 10 ms a tick)


def main() -> None:
    folders, ck = folders_and_model(__doc__)
    null = LABEL_INDEX[NULL_LABEL]
    for folder in folders:
        rows: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"action": [], "null": []}
        for s in load_sequences([folder], ck.rate_hz, ck.feature_config, 1):
            per_step = lstm_sequence(ck.weights, (s.features - ck.feature_mean) / ck.feature_std)
            voted = vote(per_step, ck.window)
            y = s.labels
            for c in np.flatnonzero(y[1:] != y[:-1]) + 1:
                new, old = y[c], y[c - 1]
                inside = c + OFFSETS[0] >= 0 and c + OFFSETS[-1] < len(y)
                if old < 0 or not ACTION_LABELS[new].endswith("seeking") or not inside:
                    continue
                columns = [old, null, new]
                kind = "null" if old == null else "action"
                rows[kind].append(
                    (per_step[c + OFFSETS][:, columns], voted[c + OFFSETS][:, columns])
                )
        for kind, found in rows.items():
            if not found:
                continue
            per_step = np.mean([r[0] for r in found], axis=0)
            voted = np.mean([r[1] for r in found], axis=0)
            print(
                f"{folder}: seeks after {'null' if kind == 'null' else 'another action'}: "
                f"{len(found)} onsets"
            )
            print("  tick   per-step previous / null / seek   voted previous / null / seek")
            for k, offset in enumerate(OFFSETS):
                a, b = per_step[k], voted[k]
                print(
                    f"  {offset:+4d}   {a[0]:.2f} / {a[1]:.2f} / {a[2]:.2f}"
                    f"                  {b[0]:.2f} / {b[1]:.2f} / {b[2]:.2f}"
                )


if __name__ == "__main__":
    main()
