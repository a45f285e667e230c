"""Sympathetic (mirror) movement of a still hand while the other one works.

People holding an object still with one hand while the other works move the holding
hand a little with the working one, mirrored about the body's midline (mirror movements
of healthy adults: Armatas, Summers & Bradshaw 1994; Cincotta & Ziemann 2008). During a
run in which one hand stays still while the other works, the still hand is displaced by

    Δp_held(t) = k · M · (p_work(t) − p_work(t_start)),   M = diag(1, −1, 1)

(the working hand's displacement since the run began, mirrored about the sagittal x–z
plane of the tracking frame), and after the run the offset fades out linearly over
:data:`MIRROR_FADE`. The scenarios' closed-loop operator applies the same law online
wherever its motor plan keeps one hand still while the other moves (the
``--mirror-coupling`` disturbance, never keyed on the labels the oracle reads:
:mod:`qp_bimanual.operators.closed_loop_operator`), and training augmentation where a
recording's labels mark a hold (:func:`add_mirror_movement`), so that a holding hand need
not be perfectly still to be recognised.
"""

from __future__ import annotations

import numpy as np

from qp_bimanual.hands import SIDES, Side
from qp_bimanual.input.trajectory_file import HandTrajectory

MIRROR_FADE = 0.5  # [s] a holding hand's mirror offset fades out over this after the hold
_MIRROR = np.array([1.0, -1.0, 1.0])  # the sagittal mirror, tracking frame
_HELD_OF = {f"{side.label}_hand_fixed": side for side in SIDES}


def add_mirror_movement(trajectory: HandTrajectory, k: float) -> None:
    """Add the mirror movement of gain ``k`` (≥ 0) to ``trajectory``'s positions in place,
    at the runs its labels mark as ``<held>_hand_fixed`` (nothing without labels; a run
    whose working hand has a non-finite position is left as it is). Training
    augmentation uses this form: a recording knows its labels, not its motor plan."""
    labels = trajectory.labels
    if labels is None or k == 0.0:
        return
    runs: list[tuple[int, int, Side]] = []
    i, n = 0, len(labels)
    while i < n:
        held = _HELD_OF.get(labels[i])
        j = i + 1
        while j < n and labels[j] == labels[i]:
            j += 1
        if held is not None:
            runs.append((i, j, held))
        i = j
    _add_runs(trajectory, k, runs)


def _add_runs(trajectory: HandTrajectory, k: float, runs: list[tuple[int, int, Side]]) -> None:
    """The mirror offset over sample runs [i, j) of a still hand, each faded out on that
    hand over :data:`MIRROR_FADE` after the run (or until that hand's next run begins),
    so that an offset never snaps back, also where the other hand's run starts at once."""
    t, position = trajectory.t, trajectory.position
    n = t.shape[0]
    offset = np.zeros((n, 2, 3))
    for r, (i, j, held) in enumerate(runs):
        work = position[i:j, held.other] - position[i, held.other]
        if not np.all(np.isfinite(work)):  # an invalid working hand: leave this run alone
            continue
        offset[i:j, held] = k * _MIRROR * work
        later = [start for start, _, side in runs[r + 1 :] if side == held]
        stop = later[0] if later else n
        end = j  # fade out after the run (until this hand's next run begins)
        while end < stop and t[end] - t[j - 1] < MIRROR_FADE:
            offset[end, held] = offset[j - 1, held] * (1.0 - (t[end] - t[j - 1]) / MIRROR_FADE)
            end += 1
    position += offset
