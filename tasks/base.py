"""The task contract shared by every backend.

A task is *data*: what should hold (a target, a relation), how strongly (weights with
units) and with which priority. Backends compile tasks into their own terms — the QP
backend into persistent placo tasks, the groove-loss backend into loss terms — so a task
never refers to a solver. Each task also states its error in NumPy (``error``), which
is what tests, diagnostics and backends without a task library of their own use.

Priorities are words, as in placo:

* ``"hard"``: an equality/inequality constraint of the QP (must hold; brittle when it
  competes with limits, so use it for what really must hold);
* ``"soft"``: a weighted least-squares cost term;
* ``"scaled"``: hard direction, scaled magnitude (placo's "scaled" priority).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from qp_bimanual.errors import ConfigError

Priority = Literal["hard", "soft", "scaled"]
PRIORITIES: tuple[str, ...] = ("hard", "soft", "scaled")


def check_priority(priority: str, owner: str) -> None:
    if priority not in PRIORITIES:
        raise ConfigError(f"{owner}: priority must be one of {PRIORITIES}, got {priority!r}")


def check_weight(value: float, field_name: str, owner: str) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"{owner}: {field_name} must be a finite number >= 0, got {value!r}")


def blend_weight(weight: float, blend: float, engaging: bool) -> float:
    """Weight of a *dominant* task (``weight`` W ≫ 1 against unit-weight tracking) that
    is latched with zero error at activation (hold, fixed-offset relative pose), at
    switching blend α ∈ [0, 1]:

        engaging:   w = α W
        releasing:  w = α W / (1 + W (1 − α))

    Engaging, there is nothing to correct (zero error), so the task takes over fast: it
    stops the motion it exists to stop (the operator's hands already move that way when
    the action is recognised). Releasing, the task holds back a discrepancy between the
    end effector and its goal; the second form makes the task's share of the solution,
    w / (w + 1), fall in proportion to α, so the discrepancy is let go smoothly (scaling
    W itself would keep the task in charge until the last ticks, then drop it at once).
    Both forms equal W at α = 1.
    """
    if engaging:
        return blend * weight
    return blend * weight / (1.0 + weight * (1.0 - blend))


@dataclass(eq=False)
class Task:
    """Base of all tasks. ``name`` identifies the task across ticks (backends keep the
    compiled form keyed by it and update it in place)."""

    name: str
    priority: Priority = "soft"

    def __post_init__(self) -> None:
        check_priority(self.priority, type(self).__name__)


@dataclass(eq=False)
class Constraint:
    """Base of all constraints (limits, collision avoidance): always enforced as
    ``priority`` (hard by default), independent of the active assistance mode."""

    name: str
    priority: Priority = "hard"

    def __post_init__(self) -> None:
        check_priority(self.priority, type(self).__name__)
