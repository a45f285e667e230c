"""A labelled dataset of simulated operators, for any family: one SPEC §9 CSV per person
and a JSON manifest (``generate-data``; the classifier's loader reads
``operator_records[*].id`` and ``.file``), and the tracker-like sample timing
(:func:`sample_times`) of families B and C.

Motion-free on purpose: each family (:mod:`.submovement_operator`, :mod:`.via_point_operator`,
:mod:`.feedback_operator`) supplies how to draw a person and sample their motion, so the
families share this file writer and nothing of their motion models.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.errors import ConfigError
from qp_bimanual.guards import json_text, tick_count
from qp_bimanual.input.trajectory_file import HandTrajectory, write_trajectory

MANIFEST_NAME = "manifest.json"
"""File name of the JSON manifest written beside the CSVs."""

# (style rng, motion seed, duration [s], rate [Hz], jitter, drop probability)
#   -> (JSON record of the person's style, their labelled trajectory)
DrawOperator = Callable[
    [np.random.Generator, int, float, float, float, float], tuple[dict, HandTrajectory]
]


def class_counts(labels: Iterable[str | None]) -> dict[str, int]:
    """Samples per label, in ACTION_LABELS order (every label present, possibly 0)."""
    counts = dict.fromkeys(ACTION_LABELS, 0)
    for label in labels:
        if label is not None:
            counts[label] += 1
    return counts


def _positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    if not (float(value) > 0.0 and math.isfinite(float(value))):
        raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _fraction(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number in [0, 1), got {value!r}")
    if not 0.0 <= float(value) < 1.0:
        raise ConfigError(f"{name} must be in [0, 1), got {value!r}")
    return float(value)


def sample_times(
    duration_s: float,
    rate_hz: float,
    jitter: float,
    drop_probability: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Sample times [s] of a recording of ``duration_s`` at a nominal ``rate_hz``.

    Sample i is at t_i = i/rate + ε_i, ε_i ~ N(0, (jitter/rate)²) clipped to ±0.49/rate
    (so t stays strictly increasing); each sample is then dropped with
    ``drop_probability`` (the first is always kept, and at least two are). Families B and
    C share this tracker-like timing; nothing of their motion.
    """
    duration = _positive("duration_s", duration_s)
    rate = _positive("rate_hz", rate_hz)
    jitter = _fraction("jitter", jitter)
    drop = _fraction("drop_probability", drop_probability)
    period = 1.0 / rate
    # at most MAX_TICKS samples: a 1e308 s request is refused, not overflowed
    n = tick_count(duration, period, lambda problem: ConfigError(f"duration_s: {problem}"))
    t = np.arange(n) * period
    if jitter > 0.0:
        t = t + np.clip(rng.normal(0.0, jitter * period, n), -0.49 * period, 0.49 * period)
        t[0] = max(t[0], 0.0)
    keep = rng.random(n) >= drop
    keep[0] = True
    if keep.sum() < 2:
        keep[-1] = True
    return t[keep]


def write_operator_dataset(
    out_dir: str | os.PathLike[str],
    operators: int,
    minutes: float,
    seed: int,
    rate_hz: float,
    jitter: float,
    drop_probability: float,
    draw: DrawOperator,
    header: dict,
) -> list[Path]:
    """Write ``operator_000.csv``, ... and :data:`MANIFEST_NAME`; return the CSV paths.

    Operator i's style is drawn with the first child of ``SeedSequence([seed, i])`` and
    its motion seed from the second. The manifest holds ``header`` (the family, its
    generator and config), the arguments, per operator its id, file, seed, style,
    duration [s], rate [Hz], samples and class counts, and the totals.
    """
    if isinstance(operators, bool) or not isinstance(operators, (int, np.integer)):
        raise ConfigError(f"operators must be a positive integer, got {operators!r}")
    if operators < 1:
        raise ConfigError(f"operators must be a positive integer, got {operators!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    duration = 60.0 * _positive("minutes", minutes)
    rate = _positive("rate_hz", rate_hz)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    records: list[dict[str, object]] = []
    totals = dict.fromkeys(ACTION_LABELS, 0)
    for i in range(int(operators)):
        style_seq, motion_seq = np.random.SeedSequence([int(seed), i]).spawn(2)
        motion_seed = int(motion_seq.generate_state(1)[0])
        style, trajectory = draw(
            np.random.default_rng(style_seq), motion_seed, duration, rate, jitter,
            drop_probability,
        )  # fmt: skip
        path = out / f"operator_{i:03d}.csv"
        write_trajectory(path, trajectory)
        counts = class_counts(trajectory.labels or ())
        for label, n in counts.items():
            totals[label] += n
        paths.append(path)
        records.append(
            {
                "id": i,
                "file": path.name,
                "seed": motion_seed,
                "style": style,
                "duration_s": duration,
                "rate_hz": rate,
                "samples": len(trajectory),
                "class_counts": counts,
            }
        )
    samples = sum(totals.values())
    manifest = {
        **header,
        "seed": int(seed),
        "operators": int(operators),
        "minutes": float(minutes),
        "rate_hz": rate,
        "jitter": float(jitter),
        "drop_probability": float(drop_probability),
        "labels": list(ACTION_LABELS),
        "class_counts": totals,
        "totals": {
            "samples": samples,
            "duration_s": duration * int(operators),
            "class_shares": {k: (v / samples if samples else 0.0) for k, v in totals.items()},
        },
        "operator_records": records,
    }
    (out / MANIFEST_NAME).write_text(json_text(manifest) + "\n", encoding="utf-8")
    return paths


def write_family_dataset(
    out_dir: str | os.PathLike[str],
    operators: int,
    minutes: float,
    seed: int,
    rate_hz: float,
    jitter: float,
    drop_probability: float,
    *,
    family: str,
    generator: str,
    config: Any,
    draw_style: Callable[[Any, np.random.Generator], Any],
    make_operator: Callable[[Any, int, Any], Any],
) -> list[Path]:
    """:func:`write_operator_dataset` for a family whose styles come from
    ``draw_style(config, rng)`` (with ``as_record()``) and whose operators from
    ``make_operator(style, motion_seed, config)`` (with ``generate(duration, rate, jitter,
    drop)``); the manifest header names ``family``, ``generator`` and the config."""

    def draw(rng, motion_seed, duration, rate, jitter, drop):
        style = draw_style(config, rng)
        trajectory = make_operator(style, motion_seed, config).generate(
            duration, rate, jitter, drop
        )
        return style.as_record(), trajectory

    header = {"family": family, "generator": generator, "config": config.as_record()}
    return write_operator_dataset(
        out_dir, operators, minutes, seed, rate_hz, jitter, drop_probability, draw, header
    )
