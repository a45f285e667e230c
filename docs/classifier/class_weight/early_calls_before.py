"""What the decision was before the false switches to ``null`` that come in the first
half of a reach, while the hand still moves (issue 12, tenth round).

Usage: python early_calls_before.py FOLDER... [--model MODEL.npz]

Per folder, the decisions in force just before each such switch, counted; "(the truth)"
marks a reach that was already recognised and is dropped.
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "round4")]
from false_switches import false_switches, folders_and_model  # noqa: E402
from seeking_ends import slow_ends  # noqa: E402

from qp_bimanual.actions import ACTION_LABELS, LABEL_INDEX, NULL_LABEL  # noqa: E402
from qp_bimanual.classifier.dataset import load_sequences  # noqa: E402
from qp_bimanual.classifier.evaluate import decide  # noqa: E402


def main() -> None:
    folders, checkpoint = folders_and_model(__doc__)
    null = LABEL_INDEX[NULL_LABEL]
    for folder in folders:
        before_switch: Counter = Counter()
        for s in load_sequences([folder], checkpoint.rate_hz, checkpoint.feature_config, 1):
            _, segments, _ = slow_ends(s.name)
            decisions = decide(checkpoint, s)
            for time, before, after, truth, *_ in false_switches(
                s.sample_t, s.sample_labels, decisions
            ):
                label = ACTION_LABELS[truth] if truth >= 0 else None
                if after != null or label not in segments:
                    continue
                for start, last, end, _ in segments[label]:
                    if start <= time <= last and (time - start) < 0.5 * (end - start):
                        name = ACTION_LABELS[before] + (" (the truth)" if before == truth else "")
                        before_switch[name] += 1
        total = sum(before_switch.values())
        print(f"{folder}: {total} false switches to null in the first half of a reach, from:")
        for name, n in before_switch.most_common():
            print(f"  {name}: {n}")


if __name__ == "__main__":
    main()
