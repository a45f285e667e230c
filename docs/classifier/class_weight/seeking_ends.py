"""Where each source labels the end of a reach (issue 12, tenth round), and whether the
false switches from seeking to ``null`` fall after the hand has stopped.

Usage: python seeking_ends.py FOLDER... [--model MODEL.npz]

For every ``<h>_hand_seeking`` segment of each folder's recordings, the working hand's
speed v (finite differences of its positions over the samples' own times, averaged over
3 samples) against the segment's peak speed: the labelled time after the hand's last
motion above 10 % of the peak (the slow end of the reach), and whether the hand still
moves there (above 2 % of the peak: a slow corrective submovement, which
`labelling.md` includes in the seek) or not (a dwell at the target, which it makes
``null``). Then, for the model's false switches that decide ``null`` inside a seeking
segment, how many come in that slow end, and for the others where in the reach they
come: the share of the segment's time elapsed and the hand's speed then, as a share of
the peak.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "round4"))
from false_switches import false_switches, folders_and_model  # noqa: E402

from qp_bimanual.actions import LABEL_INDEX, NULL_LABEL  # noqa: E402
from qp_bimanual.classifier.dataset import load_sequences  # noqa: E402
from qp_bimanual.classifier.evaluate import decide  # noqa: E402
from qp_bimanual.hands import SIDES  # noqa: E402
from qp_bimanual.input.trajectory_file import read_trajectory  # noqa: E402

MOVING = 0.1  # [-] of the segment's peak speed: above it the reach is under way
STILL = 0.02  # [-] of the peak: below it throughout, the slow end is a dwell


def _speed(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """[m/s] per sample, 3-sample running mean (0 at the first sample and across gaps)."""
    v = np.zeros(len(t))
    dt = np.diff(t)
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    v[1:] = np.nan_to_num(np.where(dt > 0, step / np.maximum(dt, 1e-9), 0.0))
    return np.convolve(v, np.ones(3) / 3, mode="same")


def slow_ends(
    path: str,
) -> tuple[list[tuple[float, bool]], dict[str, list[tuple]], tuple[np.ndarray, dict]]:
    """Each seeking segment's slow end (its length [s], whether the hand still moves in
    it); per label the segments' (start, time of the last motion above MOVING of the
    peak, end) [s] and peak speed [m/s]; the samples' times and each label's working-hand
    speeds [m/s]."""
    trajectory = read_trajectory(path)
    t, labels = trajectory.t, np.asarray(trajectory.labels)
    ends, segments = [], {}
    speeds = {}
    for side in SIDES:
        label = f"{side.label}_hand_seeking"
        v = _speed(t, trajectory.position[:, side])
        inside = labels == label
        edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            peak = v[a:b].max()
            if b - a < 10 or peak <= 0.0:
                continue
            last = a + np.flatnonzero(v[a:b] > MOVING * peak)[-1]
            moving = bool(b - last > 2 and v[last + 2 : b].max() > STILL * peak)
            ends.append((float(t[b - 1] - t[last]), moving))
            segments.setdefault(label, []).append((t[a], t[last], t[b - 1], peak))
        speeds[label] = v
    return ends, segments, (t, speeds)


def main() -> None:
    folders, checkpoint = folders_and_model(__doc__)
    null = LABEL_INDEX[NULL_LABEL]
    for folder in folders:
        ends, in_slow_end, early, progress, speed_share = [], 0, 0, [], []
        for s in load_sequences([folder], checkpoint.rate_hz, checkpoint.feature_config, 1):
            found, segments, (t, speeds) = slow_ends(s.name)
            ends += found
            for time, _, after, truth, *_ in false_switches(
                s.sample_t, s.sample_labels, decide(checkpoint, s)
            ):
                label = next((k for k, v in LABEL_INDEX.items() if v == truth), None)
                if after != null or label not in segments:
                    continue
                for start, last, end, peak in segments[label]:
                    if start <= time <= end:
                        early += 1
                        in_slow_end += time > last
                        if time <= last:
                            i = min(int(np.searchsorted(t, time)), len(t) - 1)
                            progress.append((time - start) / max(end - start, 1e-9))
                            speed_share.append(speeds[label][i] / peak)
        length = np.array([e[0] for e in ends])
        long = length > 0.15
        moving = np.array([e[1] for e in ends])
        q = np.percentile(length, [25, 50, 75])
        print(
            f"{folder}: {len(ends)} seeking segments; labelled after the hand's last motion "
            f"above {100 * MOVING:.0f} % of its peak: {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} s "
            f"(quartiles); {100 * np.mean(long):.0f} % over 0.15 s, of those "
            f"{100 * np.mean(moving[long]) if long.any() else 0:.0f} % still moving above "
            f"{100 * STILL:.0f} % (a correction), the rest still (a dwell); false switches to "
            f"null inside a seek: {early}, {in_slow_end} of them in that slow end"
        )
        if progress:
            p, v = np.percentile(progress, [25, 50, 75]), np.percentile(speed_share, [25, 50, 75])
            print(
                f"  the others: at {p[0]:.2f} / {p[1]:.2f} / {p[2]:.2f} of the seek's time, "
                f"the hand at {v[0]:.2f} / {v[1]:.2f} / {v[2]:.2f} of its peak speed"
            )


if __name__ == "__main__":
    main()
