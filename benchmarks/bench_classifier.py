"""Per-sample cost of action inference, median and p99 [µs]: one classifier step
(ActionClassifier.step: LSTM step, softmax, vote) and the whole update
(ActionClassifier.update: model-clock resampling, feature row, the steps of the ticks the
sample completes) for simulated-operator input at 100 Hz (one tick per sample) and 50 Hz
(two ticks per sample). Several models are timed side by side in one process,
interleaved in blocks of 500 samples, with each one's median as a ratio to the first's.

Usage: python benchmarks/bench_classifier.py [--model MODEL.npz ...] [--samples 5000]
(default: the shipped model, or random weights of the same shape if none is shipped).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.classifier import HIDDEN_SIZE, ActionClassifier, LSTMWeights, ModelCheckpoint
from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL, load_checkpoint
from qp_bimanual.features import ClockedFeatureStream, FeatureConfig
from qp_bimanual.operators import SimulatedOperatorSource


def _random_model() -> ModelCheckpoint:
    rng = np.random.default_rng(0)
    features = FeatureConfig(feature_set="invariant")
    h, c, f = HIDDEN_SIZE, len(ACTION_LABELS), features.n_features
    weights = LSTMWeights(
        rng.normal(0, 0.3, (4 * h, f)),
        rng.normal(0, 0.3, (4 * h, h)),
        np.zeros(4 * h),
        rng.normal(0, 0.3, (c, h)),
        np.zeros(c),
    )
    return ModelCheckpoint(weights, np.zeros(f), np.ones(f), feature_config=features)


BLOCK = 500  # samples per model per turn
WARMUP = 100  # samples per model left out of the statistics


def _interleaved(calls: list, items: list[list]) -> list[np.ndarray]:
    """Time ``call(item)`` for each call over its own items [µs], the calls taking turns
    block by block, so that a slow phase of the machine falls on all of them alike."""
    clock = time.perf_counter
    out: list[list[float]] = [[] for _ in calls]
    for start in range(0, max(len(i) for i in items), BLOCK):
        for call, own, times in zip(calls, items, out):
            for item in own[start : start + BLOCK]:
                t0 = clock()
                call(item)
                times.append((clock() - t0) * 1e6)
    return [np.array(times[WARMUP:]) for times in out]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", nargs="+", default=None)
    parser.add_argument("--samples", type=int, default=5000)
    args = parser.parse_args()
    if args.model:
        checkpoints = {path: load_checkpoint(path) for path in args.model}
    elif DEFAULT_MODEL.is_file():
        checkpoints = {"shipped model": load_checkpoint(DEFAULT_MODEL)}
    else:
        checkpoints = {"random weights (no shipped model)": _random_model()}
    rows: dict[str, list[np.ndarray]] = {}
    for rate in (100.0, 50.0):
        motion = SimulatedOperatorSource(duration=args.samples / rate, seed=0, rate_hz=rate)
        frames = [motion.trajectory.frame(i) for i in range(args.samples)]
        classifiers = [ActionClassifier(checkpoint) for checkpoint in checkpoints.values()]
        if rate == 100.0:  # one tick per sample
            ticks = []
            for checkpoint in checkpoints.values():
                clock = ClockedFeatureStream(checkpoint.rate_hz, checkpoint.feature_config)
                ticks.append([row for frame in frames for _, row in clock.update(frame)])
            rows["step (one tick)"] = _interleaved([c.step for c in classifiers], ticks)
            for c in classifiers:
                c.reset()
        rows[f"update, {rate:.0f} Hz input"] = _interleaved(
            [c.update for c in classifiers], [frames] * len(classifiers)
        )
    print(f"action inference per sample, {args.samples} samples of a simulated operator")
    for name, checkpoint in checkpoints.items():
        w = checkpoint.weights
        print(
            f"  {name}: {checkpoint.feature_config.feature_set} features, "
            f"{w.hidden_size} hidden units, {checkpoint.feature_config.clock} clock"
        )
    for row, per_model in rows.items():
        reference = np.median(per_model[0])
        for name, v in zip(checkpoints, per_model):
            print(
                f"{row:<22} {Path(name).name:<24} median {np.median(v):6.1f} µs   "
                f"p99 {np.percentile(v, 99):6.1f} µs   x{np.median(v) / reference:.2f}"
            )


if __name__ == "__main__":
    main()
