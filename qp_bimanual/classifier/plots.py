"""PNG plots of a classifier evaluation: confusion matrix and a decision timeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.classifier.dataset import LabelledSequence
from qp_bimanual.deps import require


def _pyplot():
    matplotlib = require("matplotlib", "the evaluation plots")
    matplotlib.use("Agg")  # files only, no display
    from matplotlib import pyplot

    return pyplot


def plot_confusion(confusion: list[list[int]], path: str | Path, title: str = "") -> Path:
    """Row-normalised confusion matrix (rows = truth) with counts, as a PNG."""
    plt = _pyplot()
    counts = np.asarray(confusion, dtype=float)
    rates = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1.0)
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    image = ax.imshow(rates, cmap="Blues", vmin=0.0, vmax=1.0)
    ticks = range(len(ACTION_LABELS))
    ax.set_xticks(ticks, ACTION_LABELS, rotation=40, ha="right")
    ax.set_yticks(ticks, ACTION_LABELS)
    ax.set_xlabel("decision")
    ax.set_ylabel("truth")
    for i in ticks:
        for j in ticks:
            if counts[i, j]:
                color = "white" if rates[i, j] > 0.5 else "black"
                ax.text(j, i, f"{rates[i, j]:.2f}\n{int(counts[i, j])}", ha="center",
                        va="center", fontsize=7, color=color)  # fmt: skip
    fig.colorbar(image, ax=ax, label="fraction of the true class")
    ax.set_title("confusion (rows: truth)" + (f"\n{title}" if title else ""), fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_timeline(
    sequence: LabelledSequence, decisions: np.ndarray, path: str | Path, seconds: float = 60.0
) -> Path:
    """Truth and decision (N,) per sample over (the first ``seconds`` of) one recording,
    as a PNG."""
    plt = _pyplot()
    keep = sequence.sample_t - sequence.sample_t[0] <= seconds
    t = sequence.sample_t[keep] - sequence.sample_t[0]
    fig, ax = plt.subplots(figsize=(11, 3.6))
    ax.step(t, sequence.sample_labels[keep], where="post", lw=2.5, alpha=0.5, label="truth")
    ax.step(t, decisions[keep], where="post", lw=1.0, color="k", label="decision")
    ax.set_yticks(range(len(ACTION_LABELS)), ACTION_LABELS)
    ax.set_xlabel("time [s]")
    ax.set_title(Path(sequence.name).name)
    ax.legend(loc="upper right")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
