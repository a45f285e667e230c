"""Per-tick cost of action inference: feature row (FeatureStream.update) and one
classifier step (ActionClassifier.step: LSTM step, softmax, vote), median and p99 [µs].

Usage: python benchmarks/bench_classifier.py [--model MODEL.npz] [--ticks 5000]
(default: the shipped model, or random weights of the same shape if none is shipped).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.classifier import HIDDEN_SIZE, ActionClassifier, LSTMWeights, ModelCheckpoint
from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL, load_checkpoint
from qp_bimanual.features import N_FEATURES, FeatureStream
from qp_bimanual.input import ScriptedBimanualSource


def _random_model() -> ModelCheckpoint:
    rng = np.random.default_rng(0)
    h, c = HIDDEN_SIZE, len(ACTION_LABELS)
    weights = LSTMWeights(
        rng.normal(0, 0.3, (4 * h, N_FEATURES)),
        rng.normal(0, 0.3, (4 * h, h)),
        np.zeros(4 * h),
        rng.normal(0, 0.3, (c, h)),
        np.zeros(c),
    )
    return ModelCheckpoint(weights, np.zeros(N_FEATURES), np.ones(N_FEATURES))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--ticks", type=int, default=5000)
    args = parser.parse_args()
    if args.model or DEFAULT_MODEL.is_file():
        checkpoint, source = load_checkpoint(args.model or DEFAULT_MODEL), "model"
    else:
        checkpoint, source = _random_model(), "random weights (no shipped model)"
    classifier = ActionClassifier(checkpoint)
    stream = FeatureStream(checkpoint.feature_config)
    motion = ScriptedBimanualSource(duration=args.ticks / 100.0, seed=0)
    frames = [motion.frame_at(k / 100.0) for k in range(args.ticks)]
    feature_us, step_us = [], []
    clock = time.perf_counter
    for frame in frames:
        t0 = clock()
        row = stream.update(frame)
        t1 = clock()
        classifier.step(row)
        t2 = clock()
        feature_us.append((t1 - t0) * 1e6)
        step_us.append((t2 - t1) * 1e6)
    print(f"action inference, {args.ticks} ticks of the demo motion, {source}")
    for name, values in (("features", feature_us), ("classifier step", step_us)):
        v = np.array(values[100:])
        print(f"{name:<16} median {np.median(v):6.1f} µs   p99 {np.percentile(v, 99):6.1f} µs")


if __name__ == "__main__":
    main()
