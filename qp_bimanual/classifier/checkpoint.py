"""The model file: weights, normalisation statistics, labels, ω, feature and training
configuration, calibration and evaluation metrics in one ``.npz`` (NumPy arrays plus a
JSON header; no pickle, so loading a file never runs code).

Format 2 (this version writes it) is self-describing: the header's ``features`` block is
the whole :class:`~qp_bimanual.features.FeatureConfig` (feature set, handedness, filter
and scale constants) with the column names, and its ``normalisation`` block holds the
mean and standard deviation of every named column. Format 1 files (the six SPEC rows,
statistics as arrays) still load, as the ``paper`` feature set.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.classifier.lstm import LSTMWeights
from qp_bimanual.errors import ConfigError, ModelFileError
from qp_bimanual.features import FeatureConfig
from qp_bimanual.guards import check_input_file, load_npz

CHECKPOINT_FORMAT = "qp-bimanual/action-lstm/2"
FORMAT_1 = "qp-bimanual/action-lstm/1"  # six paper features, statistics as arrays
# The models shipped with the package (trained on simulated operators; docs/classifier),
# both the paper's single-layer LSTM by one recipe, selectable by name (``--model NAME``):
# the default with 64 hidden units (issue 12, eleventh round: better on every held-out
# family and scenario) and ``action_lstm`` with the paper's 30.
PACKAGED_MODELS = Path(__file__).resolve().parent / "models"
DEFAULT_MODEL = PACKAGED_MODELS / "action_lstm_h64.npz"
PAPER_SIZE_MODEL = PACKAGED_MODELS / "action_lstm.npz"
HIDDEN_SIZE = 30  # SPEC section 4: `train`'s default (the shipped model used --hidden 64)
_WEIGHTS = ("w_ih", "w_hh", "b", "w_out", "b_out")


@dataclass(frozen=True)
class ModelCheckpoint:
    """A trained action classifier.

    Attributes:
        weights: the LSTM and head.
        feature_mean / feature_std: (F,) normalisation statistics of the training
            features (x_normalised = (x − mean) / std).
        labels: class names in output order (SPEC section 2).
        window: ω, the vote window [model-clock steps].
        vote_floor_s: the vote's wall-time floor [s]: the vote also covers every tick
            of the last ``vote_floor_s`` seconds of wall time
            (:class:`~qp_bimanual.classifier.lstm.VoteWindow`). On the operator clock ω
            ticks are ω / ρ periods of wall time; a floor of ω periods keeps a fast
            person's decisions from settling sooner than on the wall clock, at the cost
            of tempo invariance. 0: exactly ω ticks.
        rate_hz: the model clock [Hz]: input at any rate is resampled onto it
            (:class:`~qp_bimanual.features.ClockedFeatureStream`).
        feature_config: the feature set, its constants and the handedness.
        temperature: T of the temperature scaling fitted on validation data after
            training (already folded into the head: ``w_out``, ``b_out`` are the trained
            ones divided by T, so the per-step softmax is softmax(z / T)); recorded so
            the file says how its probabilities were calibrated (1: uncalibrated).
        train_config: how it was trained (free-form, JSON-serialisable).
        metrics: its evaluation (free-form, JSON-serialisable).
    """

    weights: LSTMWeights
    feature_mean: np.ndarray
    feature_std: np.ndarray
    labels: tuple[str, ...] = ACTION_LABELS
    window: int = 100
    rate_hz: float = 100.0
    vote_floor_s: float = 0.0
    feature_config: FeatureConfig = field(default_factory=FeatureConfig)
    temperature: float = 1.0
    train_config: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n_features = self.feature_config.n_features
        if self.weights.n_features != n_features:
            raise ConfigError(
                f"ModelCheckpoint: the LSTM takes {self.weights.n_features} features, "
                f"the {self.feature_config.feature_set!r} feature set has {n_features}"
            )
        if tuple(self.labels) != ACTION_LABELS or self.weights.n_classes != len(ACTION_LABELS):
            raise ConfigError(
                f"ModelCheckpoint: labels must be the SPEC vocabulary {ACTION_LABELS} in "
                f"this order, got {tuple(self.labels)} ({self.weights.n_classes} outputs)"
            )
        for name in ("feature_mean", "feature_std"):
            value = getattr(self, name)
            if value.shape != (n_features,) or not np.isfinite(value).all():
                raise ConfigError(f"ModelCheckpoint.{name} must be {n_features} finite values")
        if not np.all(self.feature_std > 0):
            raise ConfigError("ModelCheckpoint.feature_std must be > 0")
        if not (isinstance(self.window, int) and self.window >= 1):
            raise ConfigError(f"ModelCheckpoint.window must be an integer >= 1, got {self.window}")
        floor_ticks = self.vote_floor_s * self.rate_hz
        if not (
            math.isfinite(floor_ticks) and self.vote_floor_s >= 0 and floor_ticks <= MAX_WINDOW
        ):
            raise ConfigError(
                f"ModelCheckpoint.vote_floor_s must be >= 0 s and cover at most {MAX_WINDOW} "
                f"model-clock ticks, got {self.vote_floor_s!r}"
            )
        if not (np.isfinite(self.temperature) and self.temperature > 0):
            raise ConfigError(f"ModelCheckpoint.temperature must be > 0, got {self.temperature}")

    @property
    def vote_max_span(self) -> int:
        """The most ticks the vote spans: ω, or with a floor as many ticks as the floor
        can hold, ⌈floor · rate · ρ_max⌉ + 1 (ρ_max = ``tempo_range`` on the operator
        clock, 1 on the wall clock)."""
        if self.vote_floor_s == 0.0:
            return self.window
        config = self.feature_config
        rho_max = config.tempo_range if config.clock == "operator" else 1.0
        return max(self.window, math.ceil(self.vote_floor_s * self.rate_hz * rho_max) + 1)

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
            "vote_floor_s": self.vote_floor_s,
            "hidden_size": self.weights.hidden_size,
            "features": {**self.feature_config.to_dict(), "names": list(self.feature_config.names)},
            "normalisation": {
                "mean": self.feature_mean.tolist(),
                "std": self.feature_std.tolist(),
            },
            "calibration": {"temperature": self.temperature},
            "train_config": self.train_config,
            "metrics": self.metrics,
        }
        arrays = {name: getattr(self.weights, name) for name in _WEIGHTS}
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, header=np.array(json.dumps(header)), **arrays)
        return path


def packaged_model_names() -> list[str]:
    """The names of the models shipped with the package (their files' stems)."""
    return sorted(p.stem for p in PACKAGED_MODELS.glob("*.npz"))


def model_path(path_or_name: str | Path) -> Path:
    """The model file a ``--model`` argument names: the path itself if it exists, else
    the packaged model of that name (``action_lstm_h64``), else the path (which then
    fails to load, naming the packaged models)."""
    path = Path(path_or_name)
    packaged = PACKAGED_MODELS / f"{path.name}.npz"
    if not path.exists() and str(path_or_name) == path.name and packaged.is_file():
        return packaged
    return path


def load_checkpoint(path: str | Path) -> ModelCheckpoint:
    """Read a model file, given by its path or a packaged model's name
    (:func:`model_path`); a missing, corrupt or incompatible file raises
    :class:`ModelFileError` saying which and what to do."""
    path = model_path(path)

    def fail(problem: str) -> ModelFileError:
        return ModelFileError(path, problem)

    if not path.exists():
        raise fail(
            "no such model file (train one with `qp-bimanual train`, or name a packaged "
            f"model: {', '.join(packaged_model_names())})"
        )
    check_input_file(path, fail, "model file")
    # header-checked, pickle-free loading: sizes are checked before anything is allocated
    contents = load_npz(path, lambda problem: fail(f"model file: {problem}"))
    if "header" not in contents:
        raise ModelFileError(path, "not a qp-bimanual model: missing ['header']")
    header_array = contents["header"]
    if header_array.dtype.kind != "U" or header_array.shape != ():
        raise fail(f"corrupt header (a JSON text expected, got a {header_array.dtype} array)")
    try:
        header = json.loads(str(header_array))
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ModelFileError(path, f"corrupt header ({type(exc).__name__}: {exc})") from None
    if not isinstance(header, dict):
        raise ModelFileError(path, f"corrupt header (a JSON object expected, got {header!r})")
    fmt = header.get("format")
    if fmt not in (CHECKPOINT_FORMAT, FORMAT_1):
        raise ModelFileError(
            path,
            f"incompatible model format {fmt!r}; this version reads {CHECKPOINT_FORMAT!r} "
            f"and {FORMAT_1!r} (retrain with `qp-bimanual train`)",
        )
    wanted = _WEIGHTS + (("feature_mean", "feature_std") if fmt == FORMAT_1 else ())
    missing = [name for name in wanted if name not in contents]
    if missing:
        raise ModelFileError(path, f"not a qp-bimanual model: missing {missing}")
    try:
        for k in _WEIGHTS:
            if contents[k].dtype.kind not in "fiu":
                raise ConfigError(f"weights {k!r} have non-numeric dtype {contents[k].dtype}")
        weights = LSTMWeights(**{k: contents[k].astype(float) for k in _WEIGHTS})
        _check_hidden_size(weights, header)
        if fmt == FORMAT_1:  # stated default: the six paper features, statistics as arrays
            features = FeatureConfig.from_dict(header["feature_config"])
            mean, std = contents["feature_mean"], contents["feature_std"]
            temperature = 1.0
        else:
            features, mean, std = _features_block(header)
            temperature = _temperature(header)
        return ModelCheckpoint(
            weights=weights,
            feature_mean=np.asarray(mean, dtype=float),
            feature_std=np.asarray(std, dtype=float),
            labels=_labels(header["labels"]),
            window=_integer(header["window"], "window"),
            rate_hz=_rate(header["rate_hz"]),
            vote_floor_s=_vote_floor(header),
            feature_config=features,
            temperature=temperature,
            train_config=dict(header.get("train_config", {})),
            metrics=dict(header.get("metrics", {})),
        )
    except (ConfigError, KeyError, TypeError, ValueError, AttributeError, ArithmeticError) as exc:
        raise ModelFileError(path, f"incompatible model ({exc})") from exc


MAX_WINDOW = 10_000  # [steps] a vote window beyond this is a corrupt file, not a model
MAX_RATE_HZ = 10_000.0  # [Hz] model clock: 1 Hz to 10 kHz (1e9 would hang, 1e-300 never tick)
MAX_HIDDEN_SIZE = 1024  # [units] the paper's LSTM has 30; larger is a corrupt file
MAX_LAYERS = 1  # the NumPy inference runs one LSTM layer


def _labels(value: object) -> tuple[str, ...]:
    if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
        raise ConfigError(f"labels must be a list of class names, got {value!r}")
    return tuple(value)


def _check_hidden_size(weights: LSTMWeights, header: dict) -> None:
    """Hidden size within [1, MAX_HIDDEN_SIZE] and as the header states; one layer."""
    if not 1 <= weights.hidden_size <= MAX_HIDDEN_SIZE:
        raise ConfigError(f"hidden size {weights.hidden_size} is not in [1, {MAX_HIDDEN_SIZE}]")
    stated = header.get("hidden_size", weights.hidden_size)
    if isinstance(stated, bool) or stated != weights.hidden_size:
        raise ConfigError(
            f"header hidden_size {stated!r} differs from the weights' {weights.hidden_size}"
        )
    layers = header.get("layers", header.get("num_layers", 1))
    if isinstance(layers, bool) or layers != MAX_LAYERS:
        raise ConfigError(f"layers must be {MAX_LAYERS} (one LSTM layer), got {layers!r}")


def _integer(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_WINDOW:
        raise ConfigError(f"{name} must be an integer in [1, {MAX_WINDOW}], got {value!r}")
    return value


def _rate(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"rate_hz must be a number, got {value!r}")
    if not 1.0 <= float(value) <= MAX_RATE_HZ:
        raise ConfigError(f"rate_hz must be in [1, {MAX_RATE_HZ:g}] Hz, got {value!r}")
    return float(value)


def _vote_floor(header: dict) -> float:
    """The vote floor [s]; files written before it existed have none (0)."""
    value = header.get("vote_floor_s", 0.0)
    if not _is_number(value):
        raise ConfigError(f"vote_floor_s must be a number of seconds, got {value!r}")
    return float(value)


def _features_block(header: dict) -> tuple[FeatureConfig, list, list]:
    """The feature configuration and normalisation of a format-2 header, checked against
    each other (same columns, same count, finite statistics)."""
    block, norm = header.get("features"), header.get("normalisation")
    if not isinstance(block, dict):
        raise ConfigError("the header has no 'features' block (feature set and constants)")
    if not isinstance(norm, dict) or not {"mean", "std"} <= set(norm):
        raise ConfigError("the header has no 'normalisation' block with 'mean' and 'std'")
    block = dict(block)
    names = block.pop("names", None)
    features = FeatureConfig.from_dict(block)
    if names != list(features.names):
        raise ConfigError(
            f"the features block names {names} but the {features.feature_set!r} set has "
            f"{list(features.names)}"
        )
    mean, std = norm["mean"], norm["std"]
    for key, value in (("mean", mean), ("std", std)):
        ok = isinstance(value, list) and len(value) == len(names)
        if not ok or not all(_is_number(v) for v in value):
            raise ConfigError(f"normalisation.{key} must be {len(names)} numbers, got {value!r}")
    return features, mean, std


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _temperature(header: dict) -> float:
    block = header.get("calibration", {"temperature": 1.0})
    value = block.get("temperature") if isinstance(block, dict) else None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"calibration.temperature must be a number, got {value!r}")
    return float(value)
