"""The action LSTM in NumPy: one layer, a per-step linear head, softmax, plurality vote.

    gates = W_ih x_t + W_hh h_{t−1} + b,   [i, f, g, o] = split(gates)   (torch's order)
    c_t = σ(f) ⊙ c_{t−1} + σ(i) ⊙ tanh(g),   h_t = σ(o) ⊙ tanh(c_t)
    y_t = softmax(W_out h_t + b_out)

The state starts at zero at the beginning of a sequence and is carried from step to
step; the decision at t is the plurality vote argmax Σ_{k=t−ω+1..t} y_k (SPEC section 4),
optionally over a wall-time floor (:class:`VoteWindow`) and with hysteresis
(:class:`SwitchRule`). :func:`classify_sequence` (a whole recording at once) and the
online :class:`StreamingLSTM` (one step per tick, in
:class:`~qp_bimanual.classifier.online.ActionClassifier`) run the same compiled step and
vote, so they give the same outputs.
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
def _tanh(z: float) -> float:
    """tanh z = sign(z) (1 − e^−2|z|) / (1 + e^−2|z|): within 3e-16 of ``math.tanh`` and
    a third of its cost compiled (the step's 150 tanh were half its time); e^−2|z| ≤ 1
    cannot overflow."""
    e = math.exp(-2.0 * abs(z))
    magnitude = (1.0 - e) / (1.0 + e)
    return magnitude if z >= 0.0 else -magnitude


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
    tanh(z/2)), which cannot overflow). A step is ~5k multiply-adds and 150 tanh: in
    NumPy its dozen small operations cost ~40 µs, mostly call overhead; compiled, ~4 µs
    of arithmetic."""
    n, n_classes = len(h), len(b_out)
    gates = np.dot(w_ih, x) + np.dot(w_hh, h) + b  # BLAS matrix-vector products
    c_new, h_new = np.empty(n), np.empty(n)
    for k in range(n):
        i = 0.5 * (1.0 + _tanh(0.5 * gates[k]))
        f = 0.5 * (1.0 + _tanh(0.5 * gates[n + k]))
        o = 0.5 * (1.0 + _tanh(0.5 * gates[3 * n + k]))
        c_new[k] = f * c[k] + i * _tanh(gates[2 * n + k])
        h_new[k] = o * _tanh(c_new[k])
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
    """Running plurality vote: :meth:`push` adds this step's probabilities y_k and
    returns their mean over the last ``window`` steps (fewer at the start).

    With ``floor_s`` > 0 the span also covers every step of the last ``floor_s`` seconds
    of tick time t (at most ``max_span`` steps): on the operator clock ω ticks are
    ω / ρ periods of wall time, and a fast person (ρ > 1) would otherwise get a vote
    shorter than a slow one's; with the floor no one's decision settles faster than on
    the wall clock. ``floor_s`` = 0 is a running sum (add the new, subtract the one
    leaving), O(C) a step whatever ω; with a floor a step sums the span, O(span · C).
    The batch vote uses the same object, so both give bit-identical results."""

    def __init__(
        self, window: int, n_classes: int, floor_s: float = 0.0, max_span: int | None = None
    ) -> None:
        if not (math.isfinite(floor_s) and floor_s >= 0.0):
            raise ConfigError(f"vote floor must be >= 0 s, got {floor_s!r}")
        if floor_s > 0.0 and max_span is None:
            raise ConfigError("a vote with a floor needs max_span, the most ticks it may span")
        self.window = window
        self.floor_s = floor_s
        capacity = window if floor_s == 0.0 else max(window, max_span)
        self._ring = np.zeros((capacity, n_classes))
        self._times = np.zeros(capacity)
        self._sum = np.zeros(n_classes)
        self._count = 0

    def push(self, y: np.ndarray, t: float = 0.0) -> np.ndarray:
        """The vote after step probabilities ``y`` (C,) at tick time ``t`` [s]."""
        mean = _vote_push(
            self._ring, self._times, self._sum, self._count, self.window, self.floor_s, y, t
        )
        self._count += 1
        return mean


@kernel
def _vote_push(
    ring: np.ndarray,
    times: np.ndarray,
    total: np.ndarray,
    count: int,
    window: int,
    floor_s: float,
    y: np.ndarray,
    t: float,
) -> np.ndarray:
    """:meth:`VoteWindow.push` compiled: ``y`` and ``t`` into the rings (capacity, C)
    and (capacity,) as the ``count``-th push (and into the running ``total`` without a
    floor); returns the mean over the span."""
    capacity = len(ring)
    slot = count % capacity
    n_classes = len(y)
    mean = np.empty(n_classes)
    if floor_s == 0.0:  # ring capacity = ω: a running sum
        filled = min(count + 1, capacity)
        for k in range(n_classes):
            if count >= capacity:
                total[k] -= ring[slot, k]
            ring[slot, k] = y[k]
            total[k] += y[k]
            mean[k] = total[k] / filled
        return mean
    for k in range(n_classes):
        ring[slot, k] = y[k]
        mean[k] = 0.0
    times[slot] = t
    stored = min(count + 1, capacity)
    span = 0
    while span < stored:
        back = (slot - span) % capacity
        if span >= window and times[back] <= t - floor_s:
            break
        for k in range(n_classes):
            mean[k] += ring[back, k]
        span += 1
    for k in range(n_classes):
        mean[k] /= span
    return mean


def vote(
    probabilities: np.ndarray,
    window: int,
    t: np.ndarray | None = None,
    floor_s: float = 0.0,
    max_span: int | None = None,
) -> np.ndarray:
    """Plurality vote (N, C): at step k, the mean of the per-step probabilities over the
    last ``window`` steps (fewer at the start), or over the steps of the last
    ``floor_s`` seconds of the tick times ``t`` (N,) where those are more
    (:class:`VoteWindow`)."""
    votes = VoteWindow(window, probabilities.shape[1], floor_s, max_span)
    times = np.zeros(len(probabilities)) if t is None else t
    out = [votes.push(y, float(tk)) for y, tk in zip(probabilities, times)]
    return np.array(out).reshape(probabilities.shape)


class StreamingLSTM:
    """The LSTM and its vote run one tick at a time (the online classifier's model).

    :meth:`step` normalises a raw feature row, takes one LSTM step and pushes the step's
    probabilities into the vote, in one compiled call (:func:`_online_tick`; separate
    NumPy and kernel calls cost twice as much, mostly call overhead). A row whose step
    is not finite (a non-finite row, or overflow) never enters the state: the tick is
    skipped and the state restarts from zero, as at the start of a session.
    Its outputs equal :func:`classify_sequence`'s for the same rows."""

    def __init__(
        self,
        weights: LSTMWeights,
        mean: np.ndarray,
        std: np.ndarray,
        window: int,
        floor_s: float = 0.0,
        max_span: int | None = None,
    ) -> None:
        self.weights = weights
        self._mean, self._std = np.asarray(mean, dtype=float), np.asarray(std, dtype=float)
        self._vote_args = (window, weights.n_classes, floor_s, max_span)
        self.reset()

    def reset(self) -> None:
        """Zero state, empty vote."""
        self.h = np.zeros(self.weights.hidden_size)
        self.c = np.zeros(self.weights.hidden_size)
        self.votes = VoteWindow(*self._vote_args)

    def step(self, row: np.ndarray, t: float = 0.0) -> np.ndarray | None:
        """The vote (C,) after the raw feature row (F,) of the tick at ``t`` [s], or None
        when the step was not finite (skipped)."""
        row = np.asarray(row, dtype=float)
        if row.shape != self._mean.shape:  # the kernel reads F values: check before it does
            raise ConfigError(
                f"StreamingLSTM.step: a feature row of {self._mean.shape[0]} values expected, "
                f"got shape {row.shape}"
            )
        w, v = self.weights, self.votes
        voted = _online_tick(
            w.w_ih, w.w_hh, w.b, w.w_out, w.b_out, self._mean, self._std, row,
            self.h, self.c, v._ring, v._times, v._sum, v._count, v.window, v.floor_s, t,
        )  # fmt: skip
        if len(voted) == 0:
            self.h[:] = 0.0
            self.c[:] = 0.0
            return None
        v._count += 1
        return voted


@kernel
def _online_tick(
    w_ih: np.ndarray,
    w_hh: np.ndarray,
    b: np.ndarray,
    w_out: np.ndarray,
    b_out: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    row: np.ndarray,
    h: np.ndarray,
    c: np.ndarray,
    ring: np.ndarray,
    times: np.ndarray,
    total: np.ndarray,
    count: int,
    window: int,
    floor_s: float,
    t: float,
) -> np.ndarray:
    """:meth:`StreamingLSTM.step` compiled: x = (row − mean) / std, one
    :func:`_lstm_step` from (h, c), updated in place, and the vote (:func:`_vote_push`,
    the ``count``-th push); an empty array, state and vote untouched, when the step's
    probabilities are not finite (with finite weights any NaN or overflow in the
    state reaches them)."""
    x = np.empty(len(row))
    for j in range(len(row)):
        x[j] = (row[j] - mean[j]) / std[j]
    y, h_new, c_new = _lstm_step(w_ih, w_hh, b, w_out, b_out, x, h, c)
    if not math.isfinite(y.sum()):
        return np.empty(0)
    h[:] = h_new
    c[:] = c_new
    return _vote_push(ring, times, total, count, window, floor_s, y, t)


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
    t: np.ndarray | None = None,
    vote_floor_s: float = 0.0,
    vote_max_span: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(decisions (N,) class indices, voted probabilities (N, C)) of raw feature rows
    (N, F), normalised with ``mean`` / ``std``; decisions by :class:`SwitchRule`
    (``initial``: the decision before the first step, only used with a margin); the
    vote over ``window`` steps, with the wall-time floor ``vote_floor_s`` over the tick
    times ``t`` (N,) [s] (:class:`VoteWindow`)."""
    per_step = lstm_sequence(weights, (features - mean) / std)
    voted = vote(per_step, window, t, vote_floor_s, vote_max_span)
    if switch_margin == 0.0:
        return voted.argmax(axis=1), voted
    rule = SwitchRule(switch_margin, initial)
    return np.array([rule.push(v) for v in voted], dtype=int), voted
