"""The action LSTM in NumPy: one layer, a per-step linear head, softmax, plurality vote.

    gates = W_ih x_t + W_hh h_{t−1} + b,   [i, f, g, o] = split(gates)   (torch's order)
    c_t = σ(f) ⊙ c_{t−1} + σ(i) ⊙ tanh(g),   h_t = σ(o) ⊙ tanh(c_t)
    y_t = softmax(W_out h_t + b_out)

The state starts at zero at the beginning of a sequence and is carried from step to
step; the decision at t is the plurality vote argmax Σ_{k=t−ω+1..t} y_k (SPEC section 4),
optionally with hysteresis (:class:`SwitchRule`).
:func:`classify_sequence` (a whole recording at once) and the online
:class:`~qp_bimanual.classifier.online.ActionClassifier` (one step per tick) share
:func:`lstm_step`, so they give the same outputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.jit import kernel


@dataclass(frozen=True)
class LSTMWeights:
    """Weights of the LSTM and its head (float64).

    Attributes:
        w_ih: (4H, F) input weights, gate order i, f, g, o.
        w_hh: (4H, H) recurrent weights.
        b: (4H,) bias (torch's b_ih + b_hh).
        w_out: (C, H) head weights.
        b_out: (C,) head bias.
    """

    w_ih: np.ndarray
    w_hh: np.ndarray
    b: np.ndarray
    w_out: np.ndarray
    b_out: np.ndarray

    def __post_init__(self) -> None:
        hidden = self.w_hh.shape[1] if self.w_hh.ndim == 2 else -1
        n_features = self.w_ih.shape[1] if self.w_ih.ndim == 2 else -1
        n_classes = self.w_out.shape[0] if self.w_out.ndim == 2 else -1
        want = {
            "w_ih": (4 * hidden, n_features),
            "w_hh": (4 * hidden, hidden),
            "b": (4 * hidden,),
            "w_out": (n_classes, hidden),
            "b_out": (n_classes,),
        }
        got = {name: getattr(self, name).shape for name in want}
        if got != want or min(min(s) for s in want.values()) <= 0:
            raise ConfigError(
                f"LSTMWeights: inconsistent shapes {got}; expected w_ih (4H, F), w_hh (4H, H), "
                "b (4H,), w_out (C, H), b_out (C,)"
            )
        for name in want:
            if not np.isfinite(getattr(self, name)).all():
                raise ConfigError(f"LSTMWeights.{name} has non-finite values")

    @property
    def hidden_size(self) -> int:
        return self.w_hh.shape[1]

    @property
    def n_features(self) -> int:
        return self.w_ih.shape[1]

    @property
    def n_classes(self) -> int:
        return self.w_out.shape[0]


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * z))  # = 1 / (1 + e^−z), without overflow


def lstm_step(
    weights: LSTMWeights, x: np.ndarray, h: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step: (class probabilities y_t (C,), h_t, c_t) from normalised input x (F,)."""
    w = weights
    return _lstm_step(w.w_ih, w.w_hh, w.b, w.w_out, w.b_out, x, h, c)


@kernel
def _lstm_step(
    w_ih: np.ndarray,
    w_hh: np.ndarray,
    b: np.ndarray,
    w_out: np.ndarray,
    b_out: np.ndarray,
    x: np.ndarray,
    h: np.ndarray,
    c: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`lstm_step` compiled (the module docstring's equations; σ(z) = ½(1 +
    tanh(z/2)), which cannot overflow). A step is ~5k multiply-adds: in NumPy its dozen
    small operations cost ~40 µs, mostly call overhead; compiled ~11 µs."""
    n, n_classes = len(h), len(b_out)
    gates = np.dot(w_ih, x) + np.dot(w_hh, h) + b  # BLAS matrix-vector products
    c_new, h_new = np.empty(n), np.empty(n)
    for k in range(n):
        i = 0.5 * (1.0 + math.tanh(0.5 * gates[k]))
        f = 0.5 * (1.0 + math.tanh(0.5 * gates[n + k]))
        o = 0.5 * (1.0 + math.tanh(0.5 * gates[3 * n + k]))
        c_new[k] = f * c[k] + i * math.tanh(gates[2 * n + k])
        h_new[k] = o * math.tanh(c_new[k])
    z = np.dot(w_out, h_new) + b_out
    top = z.max()
    y = np.empty(n_classes)
    total = 0.0
    for r in range(n_classes):
        y[r] = math.exp(z[r] - top)
        total += y[r]
    for r in range(n_classes):
        y[r] /= total
    return y, h_new, c_new


def lstm_sequence(weights: LSTMWeights, x: np.ndarray) -> np.ndarray:
    """Per-step class probabilities (N, C) of a normalised sequence x (N, F), the state
    starting at zero."""
    h = np.zeros(weights.hidden_size)
    c = np.zeros(weights.hidden_size)
    out = np.empty((len(x), weights.n_classes))
    for k in range(len(x)):
        out[k], h, c = lstm_step(weights, x[k], h, c)
    return out


def lstm_hidden_sequence(weights: LSTMWeights, x: np.ndarray) -> np.ndarray:
    """Hidden states h_t (N, H) of a normalised sequence x (N, F), the state starting at
    zero (the head's logits are h_t W_outᵀ + b_out)."""
    n = weights.hidden_size
    h = np.zeros(n)
    c = np.zeros(n)
    out = np.empty((len(x), n))
    inputs = x @ weights.w_ih.T + weights.b  # the input part of every step at once
    for k in range(len(x)):
        gates = inputs[k] + weights.w_hh @ h
        if_ = _sigmoid(gates[: 2 * n])
        c = if_[n:] * c + if_[:n] * np.tanh(gates[2 * n : 3 * n])
        h = out[k] = _sigmoid(gates[3 * n :]) * np.tanh(c)
    return out


class VoteWindow:
    """Running plurality vote: :meth:`push` adds this step's probabilities and returns
    the mean of the last ``window`` (fewer at the start). A running sum (add the new,
    subtract the one leaving), so a step costs O(C) whatever ω; the batch vote uses the
    same object, so both give bit-identical results."""

    def __init__(self, window: int, n_classes: int) -> None:
        self.window = window
        self._ring = np.zeros((window, n_classes))
        self._sum = np.zeros(n_classes)
        self._count = 0

    def push(self, y: np.ndarray) -> np.ndarray:
        mean = _vote_push(self._ring, self._sum, self._count, y)
        self._count += 1
        return mean


@kernel
def _vote_push(ring: np.ndarray, total: np.ndarray, count: int, y: np.ndarray) -> np.ndarray:
    """:meth:`VoteWindow.push` compiled: ``y`` into the ring (ω, C) and the running
    ``total`` in place (the ``count``-th push); returns the mean of the window."""
    window = len(ring)
    slot = count % window
    mean = np.empty(len(y))
    filled = min(count + 1, window)
    for k in range(len(y)):
        if count >= window:
            total[k] -= ring[slot, k]
        ring[slot, k] = y[k]
        total[k] += y[k]
        mean[k] = total[k] / filled
    return mean


def vote(probabilities: np.ndarray, window: int) -> np.ndarray:
    """Plurality vote (N, C): at t, the mean of the per-step probabilities over the last
    ``window`` steps (fewer at the start)."""
    votes = VoteWindow(window, probabilities.shape[1])
    return np.array([votes.push(y) for y in probabilities]).reshape(probabilities.shape)


class SwitchRule:
    """Decision from the voted probabilities, with optional hysteresis: the decision
    moves to the voted argmax c only when v_c − v_d > ``margin`` over the current
    decision d (``margin`` = 0: plain argmax). Starts at ``initial``.

    Measured with the previous model (paper features, commit ed638f8) on 20 fresh
    operators (ω = 0.3 s), the margin trades onset latency for fewer false switches a
    little better than a longer vote does: margin 0.2 gives 230 ms / 3.3 false switches
    per min / 97.3 % core accuracy, where ω = 0.4 s gives 240 ms / 3.8 / 97.3 % (margin
    0: 190 ms / 5.3 / 97.8 %)."""

    def __init__(self, margin: float, initial: int) -> None:
        if not (math.isfinite(margin) and 0.0 <= margin < 1.0):
            raise ConfigError(f"switch margin must be in [0, 1), got {margin!r}")
        self.margin = margin
        self.initial = initial
        self.decision = initial

    def reset(self) -> None:
        self.decision = self.initial

    def push(self, voted: np.ndarray) -> int:
        """The decision after this step's voted probabilities (C,)."""
        c = int(voted.argmax())
        if self.margin == 0.0 or voted[c] - voted[self.decision] > self.margin:
            self.decision = c
        return self.decision


def classify_sequence(
    weights: LSTMWeights,
    window: int,
    features: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    switch_margin: float = 0.0,
    initial: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """(decisions (N,) class indices, voted probabilities (N, C)) of raw feature rows
    (N, F), normalised with ``mean`` / ``std``; decisions by :class:`SwitchRule`
    (``initial``: the decision before the first step, only used with a margin)."""
    per_step = lstm_sequence(weights, (features - mean) / std)
    voted = vote(per_step, window)
    if switch_margin == 0.0:
        return voted.argmax(axis=1), voted
    rule = SwitchRule(switch_margin, initial)
    return np.array([rule.push(v) for v in voted], dtype=int), voted
