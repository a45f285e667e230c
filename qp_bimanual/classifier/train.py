"""Training of the action LSTM (SPEC section 4) with torch.

The model: one LSTM layer (hidden 30, the paper's; ``TrainConfig.hidden_size`` to try
others) over the normalised feature rows and a per-step linear head to the 7 classes.
Loss per labelled step: ``mse`` (the paper's choice), ‖softmax(z_t) − onehot(y_t)‖²; or
``ce``, cross-entropy. Adam. Training sequences are non-overlapping chunks of
``chunk_seconds`` cut at a new random phase every epoch, each started from a zero state
as a recording starts online, so the online classifier (stateful from the start of the
recording) sees the conditions it was trained in. The epoch kept is the one with the best
validation core accuracy (operators disjoint from training).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.classifier.checkpoint import (
    HIDDEN_SIZE,
    MAX_HIDDEN_SIZE,
    MAX_WINDOW,
    ModelCheckpoint,
)
from qp_bimanual.classifier.dataset import (
    UNLABELLED,
    LabelledSequence,
    normalisation,
    require_labels,
    training_chunks,
)
from qp_bimanual.classifier.evaluate import CHANGE_MARGIN, evaluate_sequences, near_change
from qp_bimanual.classifier.lstm import LSTMWeights, lstm_hidden_sequence, vote
from qp_bimanual.deps import require
from qp_bimanual.errors import ConfigError
from qp_bimanual.features import FeatureConfig

LOSSES = ("mse", "ce", "vote")
SMOOTHING_CLIP = 4.0  # τ of the smoothing loss, in log-probability (MS-TCN's choice)
MAX_SMOOTHING = 10.0  # λ above this drowns the classification loss


@dataclass(frozen=True)
class TrainConfig:
    """Training settings (validated).

    Attributes:
        epochs: passes over the training chunks.
        loss: ``mse`` (paper) or ``ce``.
        learning_rate: Adam's initial step size.
        final_learning_fraction: the step size decays along a cosine to this fraction of
            ``learning_rate`` by the last epoch (a constant step keeps the validation
            accuracy oscillating by ±1 % between epochs; the decay settles it).
        grad_clip: gradient-norm clip per step (bounds the rare batch whose gradient
            spikes, the usual guard for recurrent nets).
        batch_size: chunks per step.
        chunk_seconds: training sequence length [s].
        window_seconds: ω, the vote window [s]. The SPEC suggests about one second; a
            1 s vote cannot meet the ≤ 250 ms onset latency (the vote needs about half
            its window to turn). Measured with the previous model (commit ed638f8) on 20
            operators: ω = 1 s gives 81.5 % core accuracy and 540 ms median onset latency; 0.3 s
            gives 97.8 % and 190 ms with 5.3 false switches/min; 0.1 s gives 98.0 % and
            100 ms but 13 false switches/min. Hence 0.3 s.
        rate_hz: the model clock [Hz] the recordings were resampled onto (sets ω and
            the chunk length in steps; online input at any rate is resampled onto it).
        vote_floor_seconds: the vote's wall-time floor [s]
            (:attr:`~qp_bimanual.classifier.checkpoint.ModelCheckpoint.vote_floor_s`;
            0: none). It does not change training, only the vote (and so the fitted
            calibration temperature).
        hidden_size: LSTM units (SPEC section 4: 30). The step's arithmetic grows as
            H (H + F), but call overhead dominates it: 64 units measured 1.5x the step
            time of 30 (``benchmarks/bench_classifier.py``, side by side).
        class_weights: per-class weights of the cross-entropy, in
            :data:`~qp_bimanual.actions.ACTION_LABELS` order (empty: all 1; ``ce`` only):
            the loss is Σ w_y ℓ / Σ w_y over the labelled steps, so a class the model
            under-calls can count more. (Measured on seeking, the weakest class: its
            recall rises and the errors move to the classes it borders, docs/classifier,
            tenth round.)
        smoothing: λ of the truncated smoothing loss added to the classification loss
            (Farha & Gall's MS-TCN, CVPR 2019, against over-segmentation: an output that
            changes without evidence), λ · mean over steps and classes of
            min(|log p_t − log p_{t−1}|, τ)², τ = :data:`SMOOTHING_CLIP`, the previous
            step's log-probabilities held constant (0: none). (Measured on the shipped
            recipe's fine-tuning: at 0.15 no change beyond the run-to-run spread, at 1
            slower outputs and more false switches on every test set, docs/classifier,
            eleventh round.)
        seed: torch and NumPy seed.
        threads: torch CPU threads.
    """

    epochs: int = 50
    loss: str = "mse"
    learning_rate: float = 5e-3
    final_learning_fraction: float = 0.05
    grad_clip: float = 1.0
    batch_size: int = 32
    chunk_seconds: float = 8.0
    window_seconds: float = 0.3
    rate_hz: float = 100.0
    vote_floor_seconds: float = 0.0
    hidden_size: int = HIDDEN_SIZE
    class_weights: tuple[float, ...] = ()
    smoothing: float = 0.0
    seed: int = 0
    threads: int = 2

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise ConfigError(f"TrainConfig.loss must be one of {LOSSES}, got {self.loss!r}")
        if self.class_weights:
            weights = self.class_weights
            if len(weights) != len(ACTION_LABELS) or not all(
                isinstance(w, (int, float)) and math.isfinite(w) and 0.0 < w <= 100.0
                for w in weights
            ):
                raise ConfigError(
                    f"TrainConfig.class_weights must be {len(ACTION_LABELS)} numbers in "
                    f"(0, 100] (one per action, {ACTION_LABELS}), got {weights!r}"
                )
            if self.loss != "ce":
                raise ConfigError(
                    f"TrainConfig.class_weights weight the cross-entropy: use loss 'ce', "
                    f"not {self.loss!r}"
                )
        smoothing = self.smoothing
        if (
            isinstance(smoothing, bool)
            or not isinstance(smoothing, (int, float))
            or not (0.0 <= smoothing <= MAX_SMOOTHING)
        ):
            raise ConfigError(
                f"TrainConfig.smoothing must be a number in [0, {MAX_SMOOTHING:g}], got "
                f"{smoothing!r}"
            )
        for name in ("epochs", "batch_size", "threads", "hidden_size"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ConfigError(f"TrainConfig.{name} must be an integer >= 1")
        if self.hidden_size > MAX_HIDDEN_SIZE:  # a model file could not hold it
            raise ConfigError(
                f"TrainConfig.hidden_size must be at most {MAX_HIDDEN_SIZE}, got {self.hidden_size}"
            )
        if not 0.0 < self.final_learning_fraction <= 1.0:
            raise ConfigError("TrainConfig.final_learning_fraction must be in (0, 1]")
        for name in ("learning_rate", "grad_clip", "chunk_seconds", "window_seconds", "rate_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"TrainConfig.{name} must be > 0, got {value!r}")
        floor_ticks = self.vote_floor_seconds * self.rate_hz
        if not (self.vote_floor_seconds >= 0 and math.isfinite(floor_ticks)) or (
            floor_ticks > MAX_WINDOW
        ):  # checked here, so that a model file could hold it, not after the training
            raise ConfigError(
                f"TrainConfig.vote_floor_seconds must be >= 0 s and cover at most {MAX_WINDOW} "
                f"ticks of the {self.rate_hz:g} Hz model clock, got {self.vote_floor_seconds!r}"
            )

    @property
    def window(self) -> int:
        return max(1, round(self.window_seconds * self.rate_hz))

    @property
    def chunk_length(self) -> int:
        return max(self.window, round(self.chunk_seconds * self.rate_hz))


def _model(torch: object, n_features: int, hidden_size: int) -> object:
    nn = torch.nn

    class ActionLSTM(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.lstm = nn.LSTM(n_features, hidden_size, batch_first=True)
            self.head = nn.Linear(hidden_size, len(ACTION_LABELS))

        def forward(self, x: object) -> object:
            out, _ = self.lstm(x)
            return self.head(out)

    return ActionLSTM()


def _export(model: object) -> LSTMWeights:
    lstm, head = model.lstm, model.head

    def np_(tensor: object) -> np.ndarray:
        return tensor.detach().double().numpy().copy()

    return LSTMWeights(
        w_ih=np_(lstm.weight_ih_l0),
        w_hh=np_(lstm.weight_hh_l0),
        b=np_(lstm.bias_ih_l0) + np_(lstm.bias_hh_l0),
        w_out=np_(head.weight),
        b_out=np_(head.bias),
    )


def _import(torch: object, model: object, checkpoint: ModelCheckpoint) -> None:
    """Load a checkpoint's weights into ``model``: the head un-divided by the calibration
    temperature, the LSTM's summed bias put on its input side (the sum is what counts)."""
    w, temperature = checkpoint.weights, checkpoint.temperature
    state = {
        "lstm.weight_ih_l0": w.w_ih,
        "lstm.weight_hh_l0": w.w_hh,
        "lstm.bias_ih_l0": w.b,
        "lstm.bias_hh_l0": np.zeros_like(w.b),
        "head.weight": w.w_out * temperature,
        "head.bias": w.b_out * temperature,
    }
    model.load_state_dict(
        {key: torch.from_numpy(np.asarray(value, np.float32)) for key, value in state.items()}
    )


def _vote_loss(torch: object, logits: object, target: object, mask: object, window: int) -> object:
    """Cross-entropy of the plurality vote, the decision's own probabilities: v_t = the
    mean of softmax(z_k) over the last ω steps of the chunk (fewer at its start, as at
    the start of a recording), −log v_t[label] averaged over the labelled steps."""
    p = torch.softmax(logits, -1)
    total = torch.cumsum(p, dim=1)
    behind = torch.nn.functional.pad(total, (0, 0, window, 0))[:, : -window or None]
    steps = torch.arange(1, p.shape[1] + 1, device=p.device).clamp(max=window)
    voted = (total - behind) / steps[None, :, None]
    picked = voted[mask].gather(-1, target[mask][:, None])[:, 0]
    return -torch.log(picked.clamp_min(1e-12)).mean()


def _smoothing_loss(torch: object, logits: object) -> object:
    """Truncated mean squared change of the per-step log-probabilities between
    consecutive steps (:attr:`TrainConfig.smoothing`), the earlier step held constant
    (a gradient only moves the later step toward it)."""
    log_p = torch.log_softmax(logits, -1)
    change = (log_p[:, 1:] - log_p[:, :-1].detach()).abs().clamp(max=SMOOTHING_CLIP)
    return (change**2).mean()


def train(
    train_set: Sequence[LabelledSequence],
    validation_set: Sequence[LabelledSequence],
    config: TrainConfig | None = None,
    feature_config: FeatureConfig | None = None,
    progress: bool = False,
    initial: ModelCheckpoint | None = None,
) -> ModelCheckpoint:
    """Train and return the checkpoint of the best validation epoch (its ``metrics``
    hold that epoch's validation metrics and the training history).

    ``initial`` fine-tunes a trained model instead of starting from random weights: its
    weights (calibration temperature undone), feature set and normalisation are kept,
    so new recordings refine the model rather than redefine its input scaling."""
    config = config or TrainConfig()
    torch = require("torch", "training the action classifier")
    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    rng = np.random.default_rng(config.seed)
    require_labels(train_set, "training")
    if initial is not None:
        if feature_config is not None and feature_config != initial.feature_config:
            raise ConfigError(
                "fine-tuning keeps the initial model's feature set "
                f"({initial.feature_config.feature_set!r}, dominant "
                f"{initial.feature_config.dominant!r}); do not pass another one"
            )
        if config.hidden_size != initial.weights.hidden_size:
            raise ConfigError(
                f"fine-tuning keeps the initial model's {initial.weights.hidden_size} hidden "
                f"units; got hidden_size {config.hidden_size}"
            )
        if not math.isclose(config.rate_hz, initial.rate_hz):
            raise ConfigError(
                f"fine-tuning keeps the initial model's clock ({initial.rate_hz:g} Hz); "
                f"got rate {config.rate_hz:g} Hz"
            )
        feature_config = initial.feature_config
    feature_config = feature_config or FeatureConfig()
    n_features = feature_config.n_features
    for s in (*train_set, *validation_set):
        if s.features.shape[1] != n_features:
            raise ConfigError(
                f"{s.name}: {s.features.shape[1]} feature columns, the "
                f"{feature_config.feature_set!r} set has {n_features}"
            )
    model = _model(torch, n_features, config.hidden_size)
    if initial is None:
        mean, std = normalisation(train_set)
    else:
        mean, std = initial.feature_mean, initial.feature_std
        _import(torch, model, initial)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    class_weight = (
        torch.tensor(config.class_weights, dtype=torch.float32) if config.class_weights else None
    )
    lowest = config.final_learning_fraction * config.learning_rate
    best: tuple[float, dict, dict] | None = None
    history = []
    epochs = range(config.epochs)
    if progress:
        from tqdm import tqdm

        epochs = tqdm(epochs, unit="epoch", desc="training")
    started = time.perf_counter()
    for epoch in epochs:
        progress_fraction = epoch / max(1, config.epochs - 1)
        for group in optimiser.param_groups:
            group["lr"] = lowest + 0.5 * (config.learning_rate - lowest) * (
                1.0 + math.cos(math.pi * progress_fraction)
            )
        x, y = training_chunks(train_set, config.chunk_length, rng)
        x = torch.from_numpy(((x - mean) / std).astype(np.float32))
        y = torch.from_numpy(y.astype(np.int64))
        order = torch.from_numpy(rng.permutation(len(x)))
        model.train()
        losses = []
        for start in range(0, len(x), config.batch_size):
            batch = order[start : start + config.batch_size]
            logits = model(x[batch])
            target = y[batch]
            mask = target != UNLABELLED
            if not bool(mask.any()):
                continue
            if config.loss == "ce":
                loss = torch.nn.functional.cross_entropy(
                    logits[mask], target[mask], weight=class_weight
                )
            elif config.loss == "vote":
                loss = _vote_loss(torch, logits, target, mask, config.window)
            else:
                onehot = torch.nn.functional.one_hot(target[mask], len(ACTION_LABELS))
                loss = ((torch.softmax(logits[mask], -1) - onehot) ** 2).sum(-1).mean()
            if config.smoothing > 0.0:
                loss = loss + config.smoothing * _smoothing_loss(torch, logits)
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            optimiser.step()
            losses.append(loss.item())
        checkpoint = _checkpoint(model, mean, std, config, feature_config, {})
        metrics = evaluate_sequences(checkpoint, validation_set) if validation_set else {}
        score = metrics.get("core_accuracy", -float(np.mean(losses)))
        history.append(
            {"epoch": epoch + 1, "loss": float(np.mean(losses)), "validation_core_accuracy": score}
        )
        if progress:
            epochs.set_postfix(loss=f"{np.mean(losses):.4f}", val_core=f"{score:.3f}")
        if best is None or score > best[0]:
            best = (score, copy.deepcopy(model.state_dict()), metrics)
    model.load_state_dict(best[1])
    checkpoint = _checkpoint(model, mean, std, config, feature_config, {})
    temperature = fit_temperature(checkpoint, validation_set) if validation_set else 1.0
    checkpoint = with_temperature(checkpoint, temperature)
    metrics = {
        "validation": evaluate_sequences(checkpoint, validation_set) if validation_set else {},
        "history": history,
        "train_seconds": time.perf_counter() - started,
        "train_recordings": len(train_set),
        "train_operators": sorted({s.operator for s in train_set}),
        "validation_operators": sorted({s.operator for s in validation_set}),
    }
    return dataclasses.replace(checkpoint, metrics=metrics)


TEMPERATURE_BOUNDS = (0.2, 8.0)  # search range of the calibration temperature


def with_temperature(checkpoint: ModelCheckpoint, temperature: float) -> ModelCheckpoint:
    """The checkpoint with temperature T folded into its head (softmax(z / T) per step,
    on top of any temperature it already had)."""
    w = checkpoint.weights
    weights = dataclasses.replace(w, w_out=w.w_out / temperature, b_out=w.b_out / temperature)
    return dataclasses.replace(
        checkpoint, weights=weights, temperature=checkpoint.temperature * temperature
    )


def fit_temperature(
    checkpoint: ModelCheckpoint, sequences: Sequence[LabelledSequence], iterations: int = 40
) -> float:
    """Temperature scaling (Guo et al. 2017) of the *voted* probabilities: the T that
    minimises the mean negative log-likelihood −log v̄_y(T) of the true class over the
    labelled core ticks of ``sequences``, where v̄(T) is the plurality vote of
    softmax(z_t / T). The LSTM states do not depend on T, so the logits z_t are computed
    once; T by golden-section search on log T within :data:`TEMPERATURE_BOUNDS`."""
    w = checkpoint.weights
    logits, labels = [], []
    for s in sequences:
        x = (s.features - checkpoint.feature_mean) / checkpoint.feature_std
        h = lstm_hidden_sequence(w, x)
        keep = (s.labels != UNLABELLED) & ~near_change(s.t, s.labels, CHANGE_MARGIN)
        logits.append((h @ w.w_out.T + w.b_out, keep))
        labels.append((s.labels, s.t))
    if not any(keep.any() for _, keep in logits):
        return 1.0

    def nll(log_t: float) -> float:
        total, count = 0.0, 0
        for (z, keep), (y, t) in zip(logits, labels):
            e = np.exp((z - z.max(axis=1, keepdims=True)) / math.exp(log_t))
            p = e / e.sum(axis=1, keepdims=True)
            v = vote(p, checkpoint.window, t, checkpoint.vote_floor_s, checkpoint.vote_max_span)
            total -= np.log(np.maximum(v[keep, y[keep]], 1e-12)).sum()
            count += int(keep.sum())
        return total / count

    lo, hi = (math.log(b) for b in TEMPERATURE_BOUNDS)
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    fa, fb = nll(a), nll(b)
    for _ in range(iterations):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - ratio * (hi - lo)
            fa = nll(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + ratio * (hi - lo)
            fb = nll(b)
    return float(math.exp(0.5 * (lo + hi)))


def _checkpoint(
    model: object,
    mean: np.ndarray,
    std: np.ndarray,
    config: TrainConfig,
    feature_config: FeatureConfig,
    metrics: dict,
) -> ModelCheckpoint:
    return ModelCheckpoint(
        weights=_export(model),
        feature_mean=mean,
        feature_std=std,
        window=config.window,
        rate_hz=config.rate_hz,
        vote_floor_s=config.vote_floor_seconds,
        feature_config=feature_config,
        train_config=asdict(config),
        metrics=metrics,
    )
