"""The online action classifier: one LSTM step per model-clock tick, plurality vote
over ω."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from qp_bimanual.actions import NULL_LABEL
from qp_bimanual.classifier.checkpoint import ModelCheckpoint, load_checkpoint
from qp_bimanual.classifier.lstm import SwitchRule, VoteWindow, lstm_step
from qp_bimanual.features import ClockedFeatureStream
from qp_bimanual.hands import HandFrame


class ActionClassifier:
    """Stateful classifier.

    :meth:`update` is the control-loop entry: one hand sample in, the decision in force
    out. It resamples the hands onto the model clock (``checkpoint.rate_hz``, see
    :class:`~qp_bimanual.features.ClockedFeatureStream`) and takes one :meth:`step` per
    tick, so any input rate sees the dynamics the model was trained on. :meth:`step`
    takes one raw feature row (one tick) and returns the decision (label) and the voted
    class probabilities (C,), exactly as
    :func:`~qp_bimanual.classifier.lstm.classify_sequence` gives for the same rows.
    Before the first tick the decision is ``null`` (no assistance). ``switch_margin``
    adds hysteresis to the decision (:class:`~qp_bimanual.classifier.lstm.SwitchRule`;
    0: plain argmax of the vote).
    """

    def __init__(self, checkpoint: ModelCheckpoint, switch_margin: float = 0.0) -> None:
        self.checkpoint = checkpoint
        self._w = checkpoint.weights
        self._mean, self._std = checkpoint.feature_mean, checkpoint.feature_std
        self.labels = checkpoint.labels
        self.window = checkpoint.window
        self._clock = ClockedFeatureStream(checkpoint.rate_hz, checkpoint.feature_config)
        self._rule = SwitchRule(switch_margin, self.labels.index(NULL_LABEL))
        self.reset()

    @classmethod
    def load(cls, path: str | Path, switch_margin: float = 0.0) -> ActionClassifier:
        return cls(load_checkpoint(path), switch_margin)

    def reset(self) -> None:
        """Zero state, empty vote (the start of a recording or session)."""
        self.non_finite_rows = 0  # feature rows refused for a non-finite LSTM step
        self._h = np.zeros(self._w.hidden_size)
        self._c = np.zeros(self._w.hidden_size)
        self._votes = VoteWindow(self.window, len(self.labels))
        self._clock.reset()
        self._rule.reset()
        self.decision = (NULL_LABEL, np.full(len(self.labels), 1.0 / len(self.labels)))

    def restart_stream(self) -> None:
        """Restart the feature stream (filters, velocity history, model clock) at the next
        valid sample, keeping the LSTM state and the vote: after a tracker jump or lost
        tracking the hands' motion across the gap is not motion."""
        self._clock.restart()

    def update(self, frame: HandFrame) -> tuple[str, np.ndarray]:
        """(label, voted probabilities (C,)) in force after the hand sample ``frame``
        (unchanged when it completes no model-clock tick or is invalid)."""
        for _, row in self._clock.update(frame):
            self.decision = self.step(row)
        return self.decision

    def step(self, feature_row: np.ndarray) -> tuple[str, np.ndarray]:
        """(label, voted probabilities (C,)) after the row (6,) of this tick."""
        x = (feature_row - self._mean) / self._std
        y, h, c = lstm_step(self._w, x, self._h, self._c)
        # (y is finite only if h is, and c is: with finite weights any NaN or overflow
        # in the state reaches the head)
        if not math.isfinite(sum(y.tolist())):
            # a non-finite row (or overflow) never enters the state: skip the tick and
            # recover from a zero state, as at the start of a session
            self.non_finite_rows += 1
            self._h = np.zeros_like(self._h)
            self._c = np.zeros_like(self._c)
            return self.decision
        self._h, self._c = h, c
        voted = self._votes.push(y)
        return self.labels[self._rule.push(voted)], voted
