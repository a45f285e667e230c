"""The online classifier's model step (normalisation, LSTM step, vote) before and after
issue 12's seventh round, side by side in one process, interleaved in blocks of 1,000
ticks: before, NumPy normalisation, the compiled LSTM step with ``math.tanh`` and the
vote in a second kernel (commit 687ba3f); after, one compiled call with an exp-based
tanh (:class:`~qp_bimanual.classifier.lstm.StreamingLSTM`).

Usage (the old module is read from a checkout of that commit):
    git worktree add /tmp/old 687ba3f
    python step_side_by_side.py /tmp/old [--model MODEL.npz]
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import time
from pathlib import Path

import numpy as np

from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL, load_checkpoint
from qp_bimanual.classifier.lstm import StreamingLSTM
from qp_bimanual.features import clocked_features
from qp_bimanual.operators import SimulatedOperatorSource

BLOCK = 1000  # ticks per turn
WARMUP = 200  # ticks left out of the statistics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old_checkout", type=Path)
    parser.add_argument("--model", default=str(DEFAULT_MODEL))
    args = parser.parse_args()
    source = args.old_checkout / "qp_bimanual" / "classifier" / "lstm.py"
    spec = importlib.util.spec_from_file_location("old_lstm", source)
    old = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(old)

    ck = load_checkpoint(args.model)
    w = ck.weights
    motion = SimulatedOperatorSource(duration=60.0, seed=0)
    frames = [motion.frame_at(k * 0.01) for k in range(6000)]
    t = np.array([f.t for f in frames])
    position = np.array([f.position for f in frames])
    quaternion = np.array([f.quaternion for f in frames])
    ticks, rows, _ = clocked_features(t, position, quaternion, ck.rate_hz, ck.feature_config)

    class Before:
        def __init__(self) -> None:
            self.h, self.c = np.zeros(w.hidden_size), np.zeros(w.hidden_size)
            self.votes = old.VoteWindow(ck.window, w.n_classes)

        def step(self, row: np.ndarray, _t: float) -> np.ndarray | None:
            x = (row - ck.feature_mean) / ck.feature_std
            y, h, c = old.lstm_step(w, x, self.h, self.c)
            if not math.isfinite(sum(y.tolist())):
                return None
            self.h, self.c = h, c
            return self.votes.push(y)

    models = {
        "before": Before(),
        "after": StreamingLSTM(
            w, ck.feature_mean, ck.feature_std, ck.window, ck.vote_floor_s, ck.vote_max_span
        ),
    }
    times: dict[str, list[float]] = {name: [] for name in models}
    clock = time.perf_counter
    for start in range(0, len(rows), BLOCK):
        for name, model in models.items():
            for k in range(start, min(start + BLOCK, len(rows))):
                t0 = clock()
                model.step(rows[k], ticks[k])
                times[name].append((clock() - t0) * 1e6)
    last = [model.step(rows[0], ticks[0]) for model in models.values()]
    print(
        f"{len(rows)} ticks, {ck.feature_config.feature_set} features; "
        f"largest difference of the votes: {np.abs(last[0] - last[1]).max():.1e}"
    )
    medians = {}
    for name, values in times.items():
        v = np.array(values[WARMUP:])
        medians[name] = np.median(v)
        print(f"{name:7s} median {medians[name]:5.1f} µs  p99 {np.percentile(v, 99):5.1f} µs")
    print(f"ratio of medians {medians['before'] / medians['after']:.2f}")


if __name__ == "__main__":
    main()
