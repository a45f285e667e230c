"""Labelled data for the classifier: recordings → feature sequences with per-step labels,
split by operator, normalisation statistics, training chunks.

Any SPEC section 9 file with a ``label`` column works. The operator of a file (for the
disjoint-people split) is taken from the ``manifest.json`` that ``generate-data`` writes
beside its files (``"operator_records": [{"id": ..., "file": ...}, ...]``) when there is
one, as ``<folder>/operator_<id>`` (several generated folders number their operators from
0 alike), and is the file's stem otherwise (one operator per file).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qp_bimanual.actions import ACTION_LABELS, LABEL_INDEX
from qp_bimanual.errors import ConfigError, TrajectoryFileError
from qp_bimanual.features import FeatureConfig, clocked_features
from qp_bimanual.guards import tick_count
from qp_bimanual.input.trajectory_file import HandTrajectory, read_trajectory

UNLABELLED = -1  # label index of samples without a label (ignored by loss and metrics)
TRAJECTORY_SUFFIXES = (".csv", ".npz")


@dataclass(frozen=True)
class LabelledSequence:
    """One recording as the classifier sees it: its features on the model clock (see
    :class:`~qp_bimanual.features.ClockedFeatureStream`) and the map back to its samples.

    Attributes:
        name: where it came from (file path or a given name).
        operator: who performed it (split unit).
        t: (K,) model-clock tick times [s].
        features: (K, 6) raw feature rows (SPEC section 3) at the ticks.
        labels: (K,) class indices into ``ACTION_LABELS`` at the ticks (the label of the
            sample that completed the tick; ``UNLABELLED`` = −1).
        sample_t: (N,) the recording's sample times [s].
        sample_labels: (N,) class indices of the samples.
        sample_tick: (N,) the last tick at or before each sample (−1: none yet); the
            decision in force at sample i is the one of tick ``sample_tick[i]``.
    """

    name: str
    operator: str
    t: np.ndarray
    features: np.ndarray
    labels: np.ndarray
    sample_t: np.ndarray
    sample_labels: np.ndarray
    sample_tick: np.ndarray

    @property
    def duration(self) -> float:
        """Recording length [s]."""
        return float(self.sample_t[-1] - self.sample_t[0]) if len(self.sample_t) > 1 else 0.0


def label_indices(labels: Sequence[str | None] | None, n: int, name: str) -> np.ndarray:
    """(n,) class indices of label strings (None → UNLABELLED); unknown labels raise."""
    if labels is None:
        return np.full(n, UNLABELLED)
    out = np.empty(n, dtype=int)
    for i, label in enumerate(labels):
        if label is None or label == "":
            out[i] = UNLABELLED
            continue
        index = LABEL_INDEX.get(label)
        if index is None:
            raise ConfigError(
                f"{name}: unknown label {label!r} at sample {i}; known: {ACTION_LABELS}"
            )
        out[i] = index
    return out


def sequence_from_trajectory(
    trajectory: HandTrajectory,
    operator: str,
    rate_hz: float,
    feature_config: FeatureConfig | None = None,
    name: str | None = None,
) -> LabelledSequence:
    """Features on the ``rate_hz`` model clock and label indices of one recording."""
    name = name or str(trajectory.path or "trajectory")
    # at most MAX_TICKS model-clock steps: a file spanning 1e6 s is refused, not allocated
    # (an operator clock runs up to tempo_range times faster than the wall)
    config = feature_config or FeatureConfig()
    fastest = config.tempo_range if config.clock == "operator" else 1.0
    tick_count(
        trajectory.duration * fastest,
        1.0 / rate_hz,
        lambda problem: TrajectoryFileError(name, f"{problem} (model clock {rate_hz:g} Hz)"),
        "split the recording",
    )
    t_tick, features, sample_tick = clocked_features(
        trajectory.t,
        trajectory.position,
        trajectory.quaternion,
        rate_hz,
        feature_config,
        trajectory.valid,
    )
    sample_labels = label_indices(trajectory.labels, len(trajectory.t), name)
    # tick j was completed by the first sample whose last tick is j
    completed_by = np.searchsorted(sample_tick, np.arange(len(t_tick)), side="left")
    return LabelledSequence(
        name,
        operator,
        t_tick,
        features,
        sample_labels[completed_by],
        trajectory.t.copy(),
        sample_labels,
        sample_tick,
    )


def trajectory_files(paths: Iterable[str | Path]) -> list[Path]:
    """Files given directly, plus every .csv/.npz inside given folders (sorted)."""
    out: list[Path] = []
    for path in map(Path, paths):
        if path.is_dir():
            out += sorted(p for p in path.iterdir() if p.suffix.lower() in TRAJECTORY_SUFFIXES)
        elif path.is_file() or os.path.lexists(path):  # special files: read_trajectory refuses
            out.append(path)
        else:
            raise ConfigError(f"{path}: no such file or folder")
    if not out:
        raise ConfigError(f"no hand-trajectory files (.csv, .npz) in {list(map(str, paths))}")
    return out


def _operators_from_manifest(folder: Path) -> dict[str, str]:
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        return {}
    try:
        data = json.loads(manifest.read_text())
        return {
            str(e["file"]): f"{folder.name}/operator_{e['id']}"
            for e in data.get("operator_records", [])
        }
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError, KeyError, TypeError,
            AttributeError) as exc:  # fmt: skip
        raise ConfigError(f"{manifest}: unreadable manifest ({exc})") from exc


def files_with_operators(paths: Iterable[str | Path]) -> list[tuple[Path, str]]:
    """(file, operator) of every recording in ``paths`` (:func:`trajectory_files`): the
    operator from the folder's ``manifest.json`` when it lists the file, else the stem."""
    out = []
    manifests: dict[Path, dict[str, str]] = {}
    for path in trajectory_files(paths):
        folder = path.parent
        if folder not in manifests:
            manifests[folder] = _operators_from_manifest(folder)
        out.append((path, manifests[folder].get(path.name, path.stem)))
    return out


def _sequence_of(
    item: tuple[HandTrajectory, str, str], rate_hz: float, feature_config: FeatureConfig | None
) -> LabelledSequence:
    trajectory, operator, name = item
    return sequence_from_trajectory(trajectory, operator, rate_hz, feature_config, name)


def sequences_from_trajectories(
    items: Sequence[tuple[HandTrajectory, str, str]],
    rate_hz: float,
    feature_config: FeatureConfig | None = None,
    jobs: int = 1,
) -> list[LabelledSequence]:
    """:func:`sequence_from_trajectory` of each (trajectory, operator, name), in order.
    ``jobs`` > 1 computes them in that many worker processes: the feature streams are
    sequential Python per recording, so recordings are what parallelises."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs must be an integer >= 1, got {jobs!r}")
    if jobs == 1 or len(items) < 2:
        return [_sequence_of(item, rate_hz, feature_config) for item in items]
    from concurrent.futures import ProcessPoolExecutor
    from itertools import repeat

    chunk = max(1, len(items) // (4 * jobs))
    with ProcessPoolExecutor(jobs) as pool:
        mapped = pool.map(
            _sequence_of, items, repeat(rate_hz), repeat(feature_config), chunksize=chunk
        )
        return list(mapped)


def load_sequences(
    paths: Iterable[str | Path],
    rate_hz: float,
    feature_config: FeatureConfig | None = None,
    jobs: int = 1,
) -> list[LabelledSequence]:
    """Read labelled recordings (files or folders) into feature sequences on the
    ``rate_hz`` model clock (features on ``jobs`` processes)."""
    items = [
        (read_trajectory(path), operator, str(path))
        for path, operator in files_with_operators(paths)
    ]
    return sequences_from_trajectories(items, rate_hz, feature_config, jobs)


def split_by_operator(
    sequences: Sequence[LabelledSequence],
    validation: float = 0.15,
    test: float = 0.15,
    seed: int = 0,
) -> tuple[list[LabelledSequence], list[LabelledSequence], list[LabelledSequence]]:
    """(train, validation, test) with disjoint operators (at least one operator in each
    non-empty part; fractions are of the operators, not of the samples)."""
    operators = sorted({s.operator for s in sequences})
    if len(operators) < 3 and (validation > 0 or test > 0):
        raise ConfigError(f"a split by operator needs at least 3 operators, got {len(operators)}")
    rng = np.random.default_rng(seed)
    order = [operators[i] for i in rng.permutation(len(operators))]
    n_val = max(1, round(validation * len(order))) if validation > 0 else 0
    n_test = max(1, round(test * len(order))) if test > 0 else 0
    val_ops, test_ops = set(order[:n_val]), set(order[n_val : n_val + n_test])
    train = [s for s in sequences if s.operator not in val_ops | test_ops]
    return (
        train,
        [s for s in sequences if s.operator in val_ops],
        [s for s in sequences if s.operator in test_ops],
    )


def require_labels(sequences: Sequence[LabelledSequence], purpose: str) -> None:
    """Raise a clear error unless ``sequences`` hold at least one labelled sample."""
    if not sequences:
        raise ConfigError(f"{purpose}: no recordings")
    if all(np.all(s.sample_labels == UNLABELLED) for s in sequences):
        names = ", ".join(s.name for s in sequences[:3])
        raise ConfigError(
            f"{purpose}: no labelled samples in {names}{' ...' if len(sequences) > 3 else ''} "
            "(the files need a 'label' column, SPEC section 9)"
        )


def normalisation(sequences: Sequence[LabelledSequence]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation (6,) of the features over ``sequences`` (std floored
    at 1e-6 so a constant feature cannot divide by zero)."""
    rows = np.concatenate([s.features for s in sequences])
    return rows.mean(axis=0), np.maximum(rows.std(axis=0), 1e-6)


def training_chunks(
    sequences: Sequence[LabelledSequence], length: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Non-overlapping chunks (B, length, 6) and their labels (B, length) cut from every
    sequence at a random phase (a new one each epoch); the LSTM starts each chunk from a
    zero state, as it starts each recording online."""
    xs, ys = [], []
    for s in sequences:
        n = len(s.t)
        if n < length:
            continue
        start = int(rng.integers(0, n % length + 1))
        count = (n - start) // length
        idx = start + np.arange(count * length).reshape(count, length)
        xs.append(s.features[idx])
        ys.append(s.labels[idx])
    if not xs:
        raise ConfigError(f"no sequence is as long as one training chunk ({length} samples)")
    return np.concatenate(xs), np.concatenate(ys)
