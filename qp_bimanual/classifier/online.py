"""The online action classifier: one LSTM step per model-clock tick, plurality vote
over ω."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qp_bimanual.actions import NULL_LABEL
from qp_bimanual.classifier.checkpoint import ModelCheckpoint, load_checkpoint
from qp_bimanual.classifier.lstm import StreamingLSTM, SwitchRule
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
        self._model = StreamingLSTM(
            checkpoint.weights,
            checkpoint.feature_mean,
            checkpoint.feature_std,
            checkpoint.window,
            checkpoint.vote_floor_s,
            checkpoint.vote_max_span,
        )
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
        self._model.reset()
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
        for t, row in self._clock.update(frame):
            self.decision = self.step(row, t)
        return self.decision

    def step(self, feature_row: np.ndarray, t: float = 0.0) -> tuple[str, np.ndarray]:
        """(label, voted probabilities (C,)) after the row (F,) of the tick at wall time
        ``t`` [s] (used by the operator clock's vote floor). A row whose LSTM step is not
        finite is skipped (the decision stays) and counted in ``non_finite_rows``."""
        voted = self._model.step(feature_row, t)
        if voted is None:
            self.non_finite_rows += 1
            return self.decision
        return self.labels[self._rule.push(voted)], voted
