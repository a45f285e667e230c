"""Per-sample cost of action inference, median and p99 [µs]: one classifier step
(ActionClassifier.step: LSTM step, softmax, vote) and the whole update
(ActionClassifier.update: model-clock resampling, feature row, the steps of the ticks the
sample completes) for simulated-operator input at 100 Hz (one tick per sample) and 50 Hz
(two ticks per sample).

Usage: python benchmarks/bench_classifier.py [--model MODEL.npz] [--samples 5000]
(default: the shipped model, or random weights of the same shape if none is shipped).
"""

from __future__ import annotations

import argparse
import time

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


def _timed(fn, items) -> np.ndarray:
    clock = time.perf_counter
    out = []
    for item in items:
        t0 = clock()
        fn(item)
        out.append((clock() - t0) * 1e6)
    return np.array(out[100:])  # without the warm-up


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--samples", type=int, default=5000)
    args = parser.parse_args()
    if args.model or DEFAULT_MODEL.is_file():
        checkpoint, source = load_checkpoint(args.model or DEFAULT_MODEL), "model"
    else:
        checkpoint, source = _random_model(), "random weights (no shipped model)"
    rows = {}
    for rate in (100.0, 50.0):
        motion = SimulatedOperatorSource(duration=args.samples / rate, seed=0, rate_hz=rate)
        frames = [motion.trajectory.frame(i) for i in range(args.samples)]
        clock = ClockedFeatureStream(checkpoint.rate_hz, checkpoint.feature_config)
        ticks = [row for frame in frames for _, row in clock.update(frame)]
        classifier = ActionClassifier(checkpoint)
        if rate == 100.0:
            rows["step (one tick)"] = _timed(classifier.step, ticks)
            classifier.reset()
        rows[f"update, {rate:.0f} Hz input"] = _timed(classifier.update, frames)
    print(
        f"action inference per sample, {args.samples} samples of a simulated operator, {source} "
        f"({checkpoint.feature_config.feature_set} features)"
    )
    for name, v in rows.items():
        print(f"{name:<22} median {np.median(v):6.1f} µs   p99 {np.percentile(v, 99):6.1f} µs")


if __name__ == "__main__":
    main()
