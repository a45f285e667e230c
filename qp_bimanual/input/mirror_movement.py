"""Sympathetic (mirror) movement of a holding hand, driven by a recording's labels.

People holding an object still with one hand while the other works move the holding
hand a little with the working one, mirrored about the body's midline (mirror movements
of healthy adults: Armatas, Summers & Bradshaw 1994; Cincotta & Ziemann 2008). During a
run of ``<held>_hand_fixed`` samples the held hand is displaced by

    Δp_held(t) = k · M · (p_work(t) − p_work(t_start)),   M = diag(1, −1, 1)

(the working hand's displacement since the run began, mirrored about the sagittal x–z
plane of the tracking frame), and after the run the offset fades out linearly over
:data:`MIRROR_FADE`. The scenarios' operator uses it as a disturbance
(``--mirror-coupling``), and training augmentation uses it so that a holding hand need
not be perfectly still to be recognised.
"""

from __future__ import annotations

import numpy as np

from qp_bimanual.hands import SIDES
from qp_bimanual.input.trajectory_file import HandTrajectory

MIRROR_FADE = 0.5  # [s] a holding hand's mirror offset fades out over this after the hold
_MIRROR = np.array([1.0, -1.0, 1.0])  # the sagittal mirror, tracking frame
_HELD_OF = {f"{side.label}_hand_fixed": side for side in SIDES}


def add_mirror_movement(trajectory: HandTrajectory, k: float) -> None:
    """Add the mirror movement of gain ``k`` (≥ 0) to ``trajectory``'s positions in place,
    at the runs its labels mark as ``<held>_hand_fixed`` (nothing without labels; a run
    whose working hand has a non-finite position is left as it is)."""
    labels, t, position = trajectory.labels, trajectory.t, trajectory.position
    if labels is None or k == 0.0:
        return
    offset = np.zeros((t.shape[0], 3))
    held_by = np.full(t.shape[0], -1)
    i, n = 0, t.shape[0]
    while i < n:
        held = _HELD_OF.get(labels[i])
        if held is None:
            i += 1
            continue
        j = i
        while j < n and labels[j] == labels[i]:
            j += 1
        work = position[i:j, held.other] - position[i, held.other]
        if not np.all(np.isfinite(work)):  # an invalid working hand: leave this run alone
            i = j
            continue
        offset[i:j] = k * _MIRROR * work
        held_by[i:j] = held
        # fade out after the run (until the next hold run begins)
        end = j
        while end < n and _HELD_OF.get(labels[end]) is None and t[end] - t[j - 1] < MIRROR_FADE:
            offset[end] = offset[j - 1] * (1.0 - (t[end] - t[j - 1]) / MIRROR_FADE)
            held_by[end] = held
            end += 1
        i = j
    for side in SIDES:
        mask = held_by == side
        position[mask, side] += offset[mask]
