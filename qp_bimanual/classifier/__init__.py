"""Action inference (SPEC section 4): the LSTM, its checkpoint, and the online classifier.

Inference runs in NumPy (one LSTM step per tick, no torch needed at run time); training
(:mod:`qp_bimanual.classifier.train`) uses torch.
"""

from qp_bimanual.classifier.checkpoint import (
    CHECKPOINT_FORMAT,
    HIDDEN_SIZE,
    ModelCheckpoint,
    load_checkpoint,
)
from qp_bimanual.classifier.lstm import LSTMWeights, classify_sequence, lstm_sequence
from qp_bimanual.classifier.online import ActionClassifier

__all__ = [
    "CHECKPOINT_FORMAT",
    "HIDDEN_SIZE",
    "ActionClassifier",
    "LSTMWeights",
    "ModelCheckpoint",
    "classify_sequence",
    "load_checkpoint",
    "lstm_sequence",
]
