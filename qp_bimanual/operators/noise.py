"""Physiological noise of family A's person model, a pure function of time.

On top of the nominal motion every hand gets, independently: physiological tremor (a sum of
sines near the operator's tremor frequency, 8-12 Hz, 0.1-1 mm RMS), slow postural drift
(sines at 0.02-0.25 Hz, a few mm) and the same two kinds of rotation noise (a fraction of a
degree). Noise is a pure function of time, so samples may be taken at any (jittered) times.
(The fixed-offset hands therefore keep their relative pose up to these independent errors.)
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.operators.person import GeneratorConfig, OperatorStyle


class PersonNoise:
    """Per-hand tremor and drift of position (m) and orientation (rotation vector, rad)."""

    _TREMOR_SINES = 5
    _DRIFT_SINES = 4

    def __init__(self, style: OperatorStyle, config: GeneratorConfig, rng: np.random.Generator):
        f_lo, f_hi = config.tremor_frequency
        spread = config.tremor_spread
        self._terms: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (f, phase, amp)
        for rms, tremor in (
            (style.tremor_amplitude, True),
            (style.drift_amplitude, False),
            (style.rotation_tremor, True),
            (style.rotation_drift, False),
        ):
            k = self._TREMOR_SINES if tremor else self._DRIFT_SINES
            shape = (2, 3, k)
            if tremor:
                freq = style.tremor_frequency + rng.uniform(-spread, spread, shape)
                freq = np.clip(freq, f_lo, f_hi)
            else:
                freq = np.exp(rng.uniform(*np.log(config.drift_band), shape))
            phase = rng.uniform(0.0, 2.0 * math.pi, shape)
            amp = rng.uniform(0.5, 1.0, shape)
            # ``rms`` is the RMS of the 3-D vector: rms/√3 per axis; Σ a²/2 = per-axis power
            amp *= rms * math.sqrt(2.0 / 3.0) / np.sqrt((amp**2).sum(axis=-1, keepdims=True))
            self._terms.append((freq, phase, amp))

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position offsets (n, 2, 3) m and rotation vectors (n, 2, 3) rad at times ``t``."""
        if t.shape == (1,):
            return self._evaluate_one(float(t[0]))
        out = []
        for pair in ((0, 1), (2, 3)):
            acc = np.zeros((t.shape[0], 2, 3))
            for i in pair:
                freq, phase, amp = self._terms[i]
                for k in range(freq.shape[-1]):
                    arg = 2.0 * math.pi * freq[..., k] * t[:, None, None] + phase[..., k]
                    acc += amp[..., k] * np.sin(arg)
            out.append(acc)
        return out[0], out[1]

    def _evaluate_one(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`evaluate` at one time (the closed-loop operator's every tick): each
        term's sines in one call, summed in the same order, so the result is the same."""
        out = []
        for pair in ((0, 1), (2, 3)):
            acc = np.zeros((1, 2, 3))
            for i in pair:
                freq, phase, amp = self._terms[i]
                terms = amp * np.sin(2.0 * math.pi * freq * t + phase)
                for k in range(freq.shape[-1]):
                    acc += terms[..., k]
            out.append(acc)
        return out[0], out[1]


__all__ = ["PersonNoise"]
