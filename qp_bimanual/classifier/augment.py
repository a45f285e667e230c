"""Training-time augmentation of labelled recordings over the ranges inference must hold
across: operator and object scale, motion tempo, and handedness.

Each augmented copy of a recording applies, with a fresh draw per copy:

* **position scale** k_p ~ log-uniform(``position_scale``): p' = c + k_p (p − c) about
  the recording's centroid c (hand separations and speeds scale by k_p, as for a larger
  or smaller person or object);
* **tempo** k_t ~ log-uniform(``time_scale``): t' = t₀ + k_t (t − t₀) (k_t > 1: slower
  motion, speeds / k_t, durations × k_t);
* **mirror** with probability ``mirror_probability``: the left and right hands swap and
  the motion is reflected about the sagittal (x–z) plane, p' = M p with M = diag(1, −1, 1)
  and R' = M R M, i.e. q' = (−x, y, −z, w); labels swap ``right_*`` ↔ ``left_*``. A
  right-handed operator becomes a left-handed one doing the mirrored task;
* **sympathetic movement** of a holding hand with probability
  ``sympathetic_probability``: gain k_s ~ uniform(``sympathetic_gain``), the holding hand
  displaced by k_s times the working hand's displacement mirrored about the midline,
  during the recording's ``*_hand_fixed`` runs
  (:func:`qp_bimanual.operators.mirror_movement.add_mirror_movement`). People's holding hands
  follow their working hands a little (mirror movements); without this, a model learns
  that a hold needs a perfectly still hand.

Positions, quaternions and labels stay consistent, so a copy is a valid recording of a
different (simulated) person; features are computed from it as from any file. The
invariant feature set is scale-free by construction, so k_p mostly exercises its priors
and floors; k_t and the mirror are where the model needs the data.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from qp_bimanual.classifier.dataset import LabelledSequence, sequences_from_trajectories
from qp_bimanual.errors import ConfigError
from qp_bimanual.features import FeatureConfig
from qp_bimanual.input.trajectory_file import HandTrajectory
from qp_bimanual.operators.mirror_movement import add_mirror_movement

_MIRROR = np.array([1.0, -1.0, 1.0])  # reflection about the x–z plane, on positions
_MIRROR_QUAT = np.array([-1.0, 1.0, -1.0, 1.0])  # M R M on (x, y, z, w)


def mirror_label(label: str | None) -> str | None:
    """The label of the mirrored action (``right_hand_fixed`` ↔ ``left_hand_fixed``, ...)."""
    if label is None:
        return None
    for a, b in (("right_", "left_"), ("left_", "right_")):
        if label.startswith(a):
            return b + label[len(a) :]
    return label


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the augmentation (validated).

    Attributes:
        copies: augmented copies per training recording (the original is kept too).
        position_scale: (lo, hi) of k_p, drawn log-uniformly [-].
        time_scale: (lo, hi) of k_t, drawn log-uniformly [-].
        mirror_probability: P(a copy is mirrored) [-].
        sympathetic_probability: P(a copy's holding hands move with the working hand) [-].
        sympathetic_gain: (lo, hi) of that movement's gain k_s, drawn uniformly [-].
    """

    copies: int = 1
    position_scale: tuple[float, float] = (0.5, 2.0)
    time_scale: tuple[float, float] = (0.5, 2.0)
    mirror_probability: float = 0.5
    sympathetic_probability: float = 0.5
    sympathetic_gain: tuple[float, float] = (0.0, 0.3)

    def __post_init__(self) -> None:
        if isinstance(self.copies, bool) or not isinstance(self.copies, int) or self.copies < 0:
            raise ConfigError(f"AugmentConfig.copies must be an integer >= 0, got {self.copies!r}")
        for name in ("position_scale", "time_scale"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ConfigError(f"AugmentConfig.{name} must be 0 < lo <= hi, got {(lo, hi)}")
        for name in ("mirror_probability", "sympathetic_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"AugmentConfig.{name} must be in [0, 1]")
        lo, hi = self.sympathetic_gain
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi <= 1):
            raise ConfigError(
                f"AugmentConfig.sympathetic_gain must be 0 <= lo <= hi <= 1, got {(lo, hi)}"
            )


def transform_trajectory(
    trajectory: HandTrajectory,
    position_scale: float = 1.0,
    time_scale: float = 1.0,
    mirror: bool = False,
    sympathetic_gain: float = 0.0,
) -> HandTrajectory:
    """The recording with valid hand positions scaled about c, the centroid of both hands'
    valid positions, p' = c + k_p (p − c), times t' = t₀ + k_t (t − t₀), optionally with
    holding hands' sympathetic movement of gain k_s and mirrored (module docstring).
    k = 1 (k_s = 0) leaves positions / times exactly as they are. The features are
    translation-invariant, so c only keeps the hands in a plausible workspace."""
    for name, value in (("position_scale", position_scale), ("time_scale", time_scale)):
        if not (np.isfinite(value) and value > 0):
            raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    if not (np.isfinite(sympathetic_gain) and 0.0 <= sympathetic_gain <= 1.0):
        raise ConfigError(f"sympathetic_gain must be in [0, 1], got {sympathetic_gain!r}")
    t, position = trajectory.t.copy(), trajectory.position.copy()
    quaternion, valid, labels = trajectory.quaternion.copy(), trajectory.valid, trajectory.labels
    if sympathetic_gain > 0.0:
        moved = HandTrajectory(t, position, quaternion, valid, labels, trajectory.path)
        add_mirror_movement(moved, sympathetic_gain)  # in place
        position = moved.position
    if time_scale != 1.0:
        t = t[0] + time_scale * (t - t[0])
    if position_scale != 1.0:
        ok = valid.astype(bool)
        centre = position[ok].mean(axis=0) if ok.any() else np.zeros(3)
        position = np.where(ok[..., None], centre + position_scale * (position - centre), position)
    if mirror:
        position = np.ascontiguousarray((position * _MIRROR)[:, ::-1])
        quaternion = np.ascontiguousarray((quaternion * _MIRROR_QUAT)[:, ::-1])
        valid = np.ascontiguousarray(valid[:, ::-1])
        labels = None if labels is None else tuple(mirror_label(x) for x in labels)
    return HandTrajectory(t, position, quaternion, valid, labels, trajectory.path)


def augmented_copies(
    trajectory: HandTrajectory, config: AugmentConfig, rng: np.random.Generator
) -> list[tuple[HandTrajectory, dict[str, float]]]:
    """``config.copies`` augmented copies of one recording, each with its draw
    (``position_scale``, ``time_scale``, ``mirror``, ``sympathetic_gain``)."""
    out = []
    for _ in range(config.copies):
        draw = {
            "position_scale": _log_uniform(rng, config.position_scale),
            "time_scale": _log_uniform(rng, config.time_scale),
            "mirror": float(rng.random() < config.mirror_probability),
            # no draw at probability 0, so such copies equal those made before this option
            "sympathetic_gain": (
                float(rng.uniform(*config.sympathetic_gain))
                if config.sympathetic_probability > 0.0
                and rng.random() < config.sympathetic_probability
                else 0.0
            ),
        }
        copy = transform_trajectory(
            trajectory,
            draw["position_scale"],
            draw["time_scale"],
            bool(draw["mirror"]),
            draw["sympathetic_gain"],
        )
        out.append((copy, draw))
    return out


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    lo, hi = bounds
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


AUGMENTED_TAG = "#aug"  # an augmented copy is named <recording>#aug<k>(<draws>)


def source_recording(name: str) -> str:
    """The recording an (augmented or original) sequence's name comes from."""
    return name.split(AUGMENTED_TAG, 1)[0]


def augment_sequences(
    sequences: Sequence[LabelledSequence],
    trajectories: Mapping[str, HandTrajectory],
    config: AugmentConfig,
    rate_hz: float,
    feature_config: FeatureConfig,
    seed: int = 0,
    jobs: int = 1,
) -> list[LabelledSequence]:
    """``config.copies`` augmented copies of each sequence (its recording looked up in
    ``trajectories`` by the sequence's name), as sequences of the same operator (so a
    split by operator stays disjoint); the draws are seeded by ``seed``, the features
    computed on ``jobs`` processes."""
    rng = np.random.default_rng(seed)
    items = []
    for s in sequences:
        for k, (copy, draw) in enumerate(augmented_copies(trajectories[s.name], config, rng)):
            tag = ",".join(f"{key}={value:.3g}" for key, value in draw.items())
            items.append((copy, s.operator, f"{s.name}{AUGMENTED_TAG}{k}({tag})"))
    return sequences_from_trajectories(items, rate_hz, feature_config, jobs)
