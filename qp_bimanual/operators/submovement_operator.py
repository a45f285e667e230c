"""Simulated operators, family A: labelled, human-like two-hand motion (SPEC sections
2, 3, 9) from submovements, a person model and a task grammar.

The generator produces continuous hand poses in the operator's tracking frame (x forward,
y left, z up; metres; quaternions x, y, z, w) together with a per-sample action label from
:data:`qp_bimanual.actions.ACTION_LABELS`, for training and testing the action classifier.
Its parts are modules of their own: the person (:mod:`.person`), the motion primitives
(:mod:`.primitives`), tremor and drift (:mod:`.noise`) and the task grammar
(:mod:`.grammar`); this module samples them.

Every tunable number lives in :class:`GeneratorConfig`; one simulated person is an
:class:`OperatorStyle`; :class:`SimulatedOperator` turns (style, seed) into a labelled
:class:`~qp_bimanual.input.trajectory_file.HandTrajectory`; :class:`SimulatedOperatorSource`
replays one as a :class:`~qp_bimanual.hands.HandSource`; :func:`generate_dataset` writes a
labelled CSV per operator and a JSON manifest.

These are simulated operators, not people; nothing generated here is a human-subject result.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from qp_bimanual.actions import NULL_LABEL
from qp_bimanual.errors import ConfigError
from qp_bimanual.guards import tick_count
from qp_bimanual.hands import SIDES
from qp_bimanual.input.sources import ReplaySource
from qp_bimanual.input.trajectory_file import HandTrajectory
from qp_bimanual.operators.dataset import MANIFEST_NAME, class_counts, write_operator_dataset
from qp_bimanual.operators.grammar import TaskGrammar
from qp_bimanual.operators.noise import PersonNoise
from qp_bimanual.operators.person import GeneratorConfig, OperatorStyle
from qp_bimanual.operators.primitives import Segment, SegmentInfo

__all__ = [
    "MANIFEST_NAME",
    "GeneratorConfig",
    "OperatorStyle",
    "SegmentInfo",
    "SimulatedOperator",
    "SimulatedOperatorSource",
    "class_counts",
    "generate_dataset",
]


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _check_positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not (v > 0.0 and math.isfinite(v)):
        raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
    return v


class SimulatedOperator:
    """A simulated person (``style``) performing a random task sequence (``seed``).

    Output is a deterministic function of (style, seed, config, call arguments): the motion
    plan, the noise, the timestamp jitter and the dropped samples each use their own random
    stream derived from ``seed``, so e.g. changing ``jitter`` never changes the motion, and a
    longer ``duration`` extends a shorter one (same prefix).
    """

    def __init__(
        self, style: OperatorStyle, seed: int, config: GeneratorConfig | None = None
    ) -> None:
        if not isinstance(style, OperatorStyle):
            raise ConfigError(f"style must be an OperatorStyle, got {type(style)!r}")
        if config is not None and not isinstance(config, GeneratorConfig):
            raise ConfigError(f"config must be a GeneratorConfig, got {type(config)!r}")
        self.style = style
        self.seed = _check_seed(seed)
        self.config = config if config is not None else GeneratorConfig()

    def _rng(self, stream: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([self.seed, stream]))

    def _segments(self, duration: float) -> list[Segment]:
        return TaskGrammar(self.style, self.config, self._rng(0)).run(duration)

    def plan(self, duration: float) -> tuple[SegmentInfo, ...]:
        """The building blocks covering ``[0, duration]`` (s), as :meth:`generate` uses
        them (the last one may extend past ``duration``)."""
        duration = _check_positive("duration", duration)
        return tuple(
            SegmentInfo(s.kind, s.label, s.start, s.start + s.duration, s.active)
            for s in self._segments(duration)
        )

    def generate(
        self,
        duration: float,
        rate_hz: float = 100.0,
        jitter: float = 0.0,
        drop_probability: float = 0.0,
    ) -> HandTrajectory:
        """Sample ``duration`` seconds of labelled two-hand motion.

        Args:
            duration: length (s); samples at ``i / rate_hz`` for ``0 <= i / rate_hz <=
                duration``.
            rate_hz: nominal sampling rate (Hz).
            jitter: timestamp noise, std as a fraction of the period (Gaussian, clipped to
                ±0.45 periods so ``t`` stays strictly increasing; times clipped to
                ``[0, duration]``); poses are evaluated at the jittered times. In [0, 0.5).
            drop_probability: each sample is independently left out with this probability
                (in [0, 1)); at least one sample is always kept.

        Returns:
            A :class:`HandTrajectory` (positions m, quaternions x, y, z, w with no sign
            flips between samples) whose ``labels`` hold one ACTION_LABELS string per
            sample.
        """
        duration = _check_positive("duration", duration)
        t = _sample_times(duration, rate_hz, jitter, drop_probability, self._rng)
        segments = self._segments(float(t[-1]) + 1e-9)
        return _sample(segments, t, PersonNoise(self.style, self.config, self._rng(1)))


def _sample_times(
    duration: float,
    rate_hz: float,
    jitter: float,
    drop_probability: float,
    rng: Callable[[int], np.random.Generator],
) -> np.ndarray:
    """Sample times [s] on ``[0, duration]`` at ``rate_hz``, jittered and thinned with
    the random streams 2 and 3 of ``rng`` (see :meth:`SimulatedOperator.generate`)."""
    rate = _check_positive("rate_hz", rate_hz)
    jitter = float(jitter)
    if not 0.0 <= jitter < 0.5:
        raise ConfigError(f"jitter must be in [0, 0.5) (fraction of a period), got {jitter!r}")
    drop = float(drop_probability)
    if not 0.0 <= drop < 1.0:
        raise ConfigError(f"drop_probability must be in [0, 1), got {drop_probability!r}")
    # at most MAX_TICKS samples: a 1e308 s request is refused, not overflowed
    n = tick_count(duration, 1.0 / rate, lambda problem: ConfigError(f"duration: {problem}"))
    t = np.arange(n) / rate
    if jitter > 0.0:
        noise = rng(2).normal(0.0, jitter, n)
        t = np.clip(t + np.clip(noise, -0.45, 0.45) / rate, 0.0, duration)
    if drop > 0.0:
        keep = rng(3).random(n) >= drop
        if not keep.any():
            keep[0] = True
        t = t[keep]
    return t


def _sample(segments: Sequence[Segment], t: np.ndarray, noise: PersonNoise) -> HandTrajectory:
    """The labelled trajectory of ``segments`` at times ``t`` with tremor and drift."""
    starts = np.array([s.start for s in segments])
    index = np.searchsorted(starts, t, side="right") - 1
    position = np.empty((t.shape[0], 2, 3))
    quat = np.empty((t.shape[0], 2, 4))
    labels: list[str] = [NULL_LABEL] * t.shape[0]
    bounds = np.searchsorted(index, np.arange(len(segments) + 1), side="left")
    for k, seg in enumerate(segments):
        lo, hi = int(bounds[k]), int(bounds[k + 1])
        if hi <= lo:
            continue
        position[lo:hi], quat[lo:hi] = seg.evaluate(t[lo:hi] - seg.start)
        labels[lo:hi] = [seg.label] * (hi - lo)
    dp, dr = noise.evaluate(t)
    position += dp
    for side in SIDES:
        rot = Rotation.from_rotvec(dr[:, side]) * Rotation.from_quat(quat[:, side])
        q = rot.as_quat()
        # no sign flips: keep every quaternion in the previous one's hemisphere
        flip = np.concatenate([[q[0, 3] < 0.0], np.sum(q[1:] * q[:-1], axis=1) < 0.0])
        sign = np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)
        quat[:, side] = q * sign[:, None]
    return HandTrajectory.from_arrays(t, position, quat, labels)


class SimulatedOperatorSource(ReplaySource):
    """A :class:`~qp_bimanual.hands.HandSource` replaying one simulated operator: the
    trajectory is generated once at construction and replayed by
    :class:`~qp_bimanual.input.sources.ReplaySource` (zero-order hold; frames carry the
    ground-truth label). The operator's style is drawn from ``seed`` unless given.
    ``max_sample_age`` defaults to no staleness check (the generator's own dropped
    samples are short gaps)."""

    def __init__(
        self,
        duration: float,
        seed: int,
        rate_hz: float = 100.0,
        config: GeneratorConfig | None = None,
        style: OperatorStyle | None = None,
        max_sample_age: float = math.inf,
    ) -> None:
        seed = _check_seed(seed)
        config = config if config is not None else GeneratorConfig()
        if style is None:
            style = OperatorStyle.sample(np.random.default_rng([seed, 99]), config)
        self.operator = SimulatedOperator(style, seed, config)
        super().__init__(self.operator.generate(duration, rate_hz), max_sample_age)

    @property
    def style(self) -> OperatorStyle:
        return self.operator.style


def generate_dataset(
    out_dir: str | os.PathLike[str],
    operators: int,
    minutes: float,
    seed: int,
    rate_hz: float = 100.0,
    config: GeneratorConfig | None = None,
    jitter: float = 0.0,
    drop_probability: float = 0.0,
) -> list[Path]:
    """Write one labelled CSV per simulated operator plus :data:`MANIFEST_NAME`.

    Operator ``i`` (``operator_000.csv``, ...) gets a style drawn from
    ``SeedSequence([seed, i])`` and a motion seed derived from the same sequence, and
    ``minutes`` of motion at ``rate_hz`` (SPEC section 9 columns and a ``label`` column),
    with ``jitter`` and ``drop_probability`` as in :meth:`SimulatedOperator.generate`. The
    JSON manifest records the generator config, and per operator: id, file, seed, style
    parameters, duration (s), rate (Hz), sample count and class counts; plus the totals.

    Returns:
        The CSV paths, in operator order (the manifest is ``out_dir / MANIFEST_NAME``).
    """
    config = config if config is not None else GeneratorConfig()

    def draw(rng, motion_seed, duration, rate, jitter, drop):
        style = OperatorStyle.sample(rng, config)
        trajectory = SimulatedOperator(style, motion_seed, config).generate(
            duration, rate, jitter, drop
        )
        return style.to_dict(), trajectory

    header = {"family": "A", "generator": "qp_bimanual.operators.submovement_operator",
              "config": asdict(config)}  # fmt: skip
    return write_operator_dataset(
        out_dir, operators, minutes, seed, rate_hz, jitter, drop_probability, draw, header
    )
