"""The model file: weights, normalisation statistics, labels, ω, feature and training
configuration and evaluation metrics in one ``.npz`` (NumPy arrays plus a JSON header;
no pickle, so loading a file never runs code).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.classifier.lstm import LSTMWeights
from qp_bimanual.errors import ConfigError, ModelFileError
from qp_bimanual.features import N_FEATURES, FeatureConfig

CHECKPOINT_FORMAT = "qp-bimanual/action-lstm/1"
# The model shipped with the package (trained on simulated operators; see the README).
DEFAULT_MODEL = Path(__file__).resolve().parent / "models" / "action_lstm.npz"
HIDDEN_SIZE = 30  # SPEC section 4
_ARRAYS = ("w_ih", "w_hh", "b", "w_out", "b_out", "feature_mean", "feature_std")


@dataclass(frozen=True)
class ModelCheckpoint:
    """A trained action classifier.

    Attributes:
        weights: the LSTM and head.
        feature_mean / feature_std: (6,) normalisation statistics of the training
            features (x_normalised = (x − mean) / std).
        labels: class names in output order (SPEC section 2).
        window: ω, the vote window [model-clock steps].
        rate_hz: the model clock [Hz]: input at any rate is resampled onto it
            (:class:`~qp_bimanual.features.ClockedFeatureStream`).
        feature_config: handedness of the features.
        train_config: how it was trained (free-form, JSON-serialisable).
        metrics: its evaluation (free-form, JSON-serialisable).
    """

    weights: LSTMWeights
    feature_mean: np.ndarray
    feature_std: np.ndarray
    labels: tuple[str, ...] = ACTION_LABELS
    window: int = 100
    rate_hz: float = 100.0
    feature_config: FeatureConfig = field(default_factory=FeatureConfig)
    train_config: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.weights.n_features != N_FEATURES:
            raise ConfigError(
                f"ModelCheckpoint: the LSTM takes {self.weights.n_features} features, "
                f"the feature set has {N_FEATURES}"
            )
        if tuple(self.labels) != ACTION_LABELS or self.weights.n_classes != len(ACTION_LABELS):
            raise ConfigError(
                f"ModelCheckpoint: labels must be the SPEC vocabulary {ACTION_LABELS} in "
                f"this order, got {tuple(self.labels)} ({self.weights.n_classes} outputs)"
            )
        for name in ("feature_mean", "feature_std"):
            value = getattr(self, name)
            if value.shape != (N_FEATURES,) or not np.isfinite(value).all():
                raise ConfigError(f"ModelCheckpoint.{name} must be {N_FEATURES} finite values")
        if not np.all(self.feature_std > 0):
            raise ConfigError("ModelCheckpoint.feature_std must be > 0")
        if not (isinstance(self.window, int) and self.window >= 1):
            raise ConfigError(f"ModelCheckpoint.window must be an integer >= 1, got {self.window}")

    def save(self, path: str | Path) -> Path:
        """Write the ``.npz`` (suffix added if missing); returns the path written."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz")
        header = {
            "format": CHECKPOINT_FORMAT,
            "labels": list(self.labels),
            "window": self.window,
            "rate_hz": self.rate_hz,
            "hidden_size": self.weights.hidden_size,
            "feature_config": self.feature_config.to_dict(),
            "train_config": self.train_config,
            "metrics": self.metrics,
        }
        arrays = {name: getattr(self.weights, name) for name in _ARRAYS[:5]}
        arrays["feature_mean"], arrays["feature_std"] = self.feature_mean, self.feature_std
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, header=np.array(json.dumps(header)), **arrays)
        return path


def load_checkpoint(path: str | Path) -> ModelCheckpoint:
    """Read a model file; a missing, corrupt or incompatible file raises
    :class:`ModelFileError` saying which and what to do."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(path, "no such model file (train one with `qp-bimanual train`)")
    try:
        with np.load(path, allow_pickle=False) as data:
            contents = {name: data[name] for name in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ModelFileError(path, f"not a readable .npz model file ({exc})") from exc
    missing = [name for name in ("header", *_ARRAYS) if name not in contents]
    if missing:
        raise ModelFileError(path, f"not a qp-bimanual model: missing {missing}")
    try:
        header = json.loads(str(contents["header"]))
    except json.JSONDecodeError as exc:
        raise ModelFileError(path, f"corrupt header ({exc})") from exc
    if header.get("format") != CHECKPOINT_FORMAT:
        raise ModelFileError(
            path,
            f"incompatible model format {header.get('format')!r}; this version reads "
            f"{CHECKPOINT_FORMAT!r} (retrain with `qp-bimanual train`)",
        )
    try:
        weights = LSTMWeights(**{k: contents[k].astype(float) for k in _ARRAYS[:5]})
        return ModelCheckpoint(
            weights=weights,
            feature_mean=contents["feature_mean"].astype(float),
            feature_std=contents["feature_std"].astype(float),
            labels=tuple(header["labels"]),
            window=int(header["window"]),
            rate_hz=float(header["rate_hz"]),
            feature_config=FeatureConfig.from_dict(header["feature_config"]),
            train_config=dict(header.get("train_config", {})),
            metrics=dict(header.get("metrics", {})),
        )
    except (ConfigError, KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(path, f"incompatible model ({exc})") from exc
