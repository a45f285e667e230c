"""What the false switches are: every decision change that ``evaluate-classifier``
counts as false, sorted by what the decision changed to against the truth at that
moment, with how long the new decision lasted (issue 12, seventh round).

Usage: python false_switches.py FOLDER... [--model MODEL.npz]
Prints per folder how many false switches go to a wrong action and how many back to the
truth after one, how long the wrong decisions lasted, and the largest (truth, decision)
groups with how long the truth's segment was and how much of it was still to go.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL, ModelCheckpoint, load_checkpoint
from qp_bimanual.classifier.dataset import UNLABELLED, load_sequences
from qp_bimanual.classifier.evaluate import decide, false_switch_indices


def false_switches(t: np.ndarray, truth: np.ndarray, decision: np.ndarray) -> list[tuple]:
    """(time [s], decision before, decision after, truth, how long the new decision
    lasted [s], the truth segment's length [s], its time still to go [s]) of each false
    switch (``evaluate.false_switch_indices``)."""
    switches = np.flatnonzero(decision[1:] != decision[:-1]) + 1
    changes = np.flatnonzero(truth[1:] != truth[:-1]) + 1
    starts, ends = np.r_[0, changes], np.r_[changes, len(t)] - 1
    out = []
    for j in false_switch_indices(t, truth, decision):
        later = switches[switches > j]
        end = later[0] if len(later) else len(t) - 1
        k = np.searchsorted(starts, j, side="right") - 1
        segment, left = t[ends[k]] - t[starts[k]], t[ends[k]] - t[j]
        out.append((t[j], decision[j - 1], decision[j], truth[j], t[end] - t[j], segment, left))
    return out


def folders_and_model(doc: str) -> tuple[list[str], ModelCheckpoint]:
    """The command line of this folder's diagnostics: FOLDER... [--model MODEL.npz]."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("folders", nargs="+")
    parser.add_argument("--model", default=str(DEFAULT_MODEL))
    args = parser.parse_args()
    return args.folders, load_checkpoint(args.model)


def main() -> None:
    folders, ck = folders_and_model(__doc__)
    for folder in folders:
        events, minutes = [], 0.0
        for s in load_sequences([folder], ck.rate_hz, ck.feature_config, 1):
            events += false_switches(s.sample_t, s.sample_labels, decide(ck, s))
            minutes += s.duration / 60.0
        to_wrong = [e for e in events if e[2] != e[3] and e[3] != UNLABELLED]
        to_truth = [e for e in events if e[2] == e[3]]
        lasted = np.array([e[4] for e in to_wrong])
        pairs = Counter((ACTION_LABELS[e[3]], ACTION_LABELS[e[2]]) for e in to_wrong)
        print(f"{folder}: {len(events)} false switches in {minutes:.1f} min")
        print(f"  to a wrong action {len(to_wrong)}, back to the truth {len(to_truth)}")
        if len(lasted):
            q = np.percentile(lasted, [25, 50, 75])
            short = np.mean(lasted < 0.3)
            print(
                f"  wrong decisions lasted {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} s "
                f"(quartiles), {100 * short:.0f} % under 0.3 s"
            )
        for (truth, wrong), n in pairs.most_common(6):
            group = [
                e for e in to_wrong if (ACTION_LABELS[e[3]], ACTION_LABELS[e[2]]) == (truth, wrong)
            ]
            segment, left = (np.median([e[k] for e in group]) for k in (5, 6))
            print(
                f"  truth {truth} -> decided {wrong}: {n} (the truth's segment {segment:.2f} s, "
                f"{left:.2f} s of it still to go; medians)"
            )


if __name__ == "__main__":
    main()
