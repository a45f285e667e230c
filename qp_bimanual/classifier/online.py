"""The online action classifier: one LSTM step per tick, plurality vote over ω."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qp_bimanual.classifier.checkpoint import ModelCheckpoint, load_checkpoint
from qp_bimanual.classifier.lstm import VoteWindow, lstm_step


class ActionClassifier:
    """Stateful classifier: :meth:`step` takes one raw feature row and returns the
    decision (label) and the voted class probabilities (C,), exactly as
    :func:`~qp_bimanual.classifier.lstm.classify_sequence` gives for the same rows."""

    def __init__(self, checkpoint: ModelCheckpoint) -> None:
        self.checkpoint = checkpoint
        self._w = checkpoint.weights
        self._mean, self._std = checkpoint.feature_mean, checkpoint.feature_std
        self.labels = checkpoint.labels
        self.window = checkpoint.window
        self.reset()

    @classmethod
    def load(cls, path: str | Path) -> ActionClassifier:
        return cls(load_checkpoint(path))

    def reset(self) -> None:
        """Zero state, empty vote (the start of a recording or session)."""
        self._h = np.zeros(self._w.hidden_size)
        self._c = np.zeros(self._w.hidden_size)
        self._votes = VoteWindow(self.window, len(self.labels))

    def step(self, feature_row: np.ndarray) -> tuple[str, np.ndarray]:
        """(label, voted probabilities (C,)) after the row (6,) of this tick."""
        x = (feature_row - self._mean) / self._std
        y, self._h, self._c = lstm_step(self._w, x, self._h, self._c)
        voted = self._votes.push(y)
        return self.labels[int(voted.argmax())], voted
