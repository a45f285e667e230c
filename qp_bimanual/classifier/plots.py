"""PNG plots of a classifier evaluation: confusion matrix, decision timeline and
reliability diagram."""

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


def plot_reliability(calibration: dict, path: str | Path, title: str = "") -> Path:
    """Reliability diagram of :func:`~qp_bimanual.classifier.evaluate.calibration_metrics`
    output, as a PNG: accuracy per confidence bin (bars) against the bin's mean confidence
    (dots) and the diagonal accuracy = confidence (perfect calibration); the samples per
    bin as a histogram below; ECE in the title."""
    plt = _pyplot()
    bins = calibration["bins"]
    lo = np.array([b["lo"] for b in bins])
    width = np.array([b["hi"] - b["lo"] for b in bins])
    count = np.array([b["count"] for b in bins])
    filled = count > 0
    accuracy = np.array([b["accuracy"] if b["count"] else 0.0 for b in bins])
    confidence = np.array([b["confidence"] if b["count"] else np.nan for b in bins])
    fig, (ax, ax_n) = plt.subplots(
        2, 1, figsize=(6.0, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    ax.bar(lo[filled], accuracy[filled], width[filled], align="edge", color="tab:blue",
           alpha=0.75, edgecolor="k", lw=0.5, label="accuracy")  # fmt: skip
    ax.plot(confidence[filled], accuracy[filled], "o", color="tab:red", ms=4,
            label="mean confidence")  # fmt: skip
    ax.plot([0.0, 1.0], [0.0, 1.0], "--", color="gray", lw=1.0, label="perfect calibration")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel("accuracy")
    ax.legend(loc="upper left", fontsize=8)
    ece = calibration.get("ece", float("nan"))
    ax.set_title(f"reliability (ECE {ece:.3f})" + (f"\n{title}" if title else ""), fontsize=10)
    ax_n.bar(lo, count, width, align="edge", color="gray", edgecolor="k", lw=0.5)
    if count.any():
        ax_n.set_yscale("log")
    ax_n.set_xlabel("confidence (voted probability of the decided class)")
    ax_n.set_ylabel("samples")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
