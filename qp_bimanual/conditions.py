"""The study conditions (SPEC section 7) as controller configuration.

* ``single-arm``: only the right arm follows its hand (the left stays at its ready
  pose); no assistance.
* ``unassisted``: two independent mimicry arms; no assistance.
* ``assisted``: both arms, the assistance modes of ``assist`` (default: all), selected
  each tick by the action classifier (``lstm``) or the input's ground-truth labels
  (``oracle``).

``assist`` subsets give Study 2's variations: ``none`` (all off), one family (only the
target on), all but one (``all,-seeking``), ``all``.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

from qp_bimanual.errors import ConfigError

if TYPE_CHECKING:  # the command line reads the names below without loading the solver stack
    from qp_bimanual.controller import ControllerConfig
    from qp_bimanual.policy import AssistanceFlags

CONDITIONS: tuple[str, ...] = ("single-arm", "unassisted", "assisted")
CLASSIFIERS: tuple[str, ...] = ("lstm", "oracle")
# the fields of AssistanceFlags, in order (tested)
ASSIST_FAMILIES: tuple[str, ...] = ("fixed_offset", "hold_still", "self_handover", "seeking")


def parse_assist(text: str) -> AssistanceFlags:
    """Assistance flags from ``all``, ``none``, a comma list of families
    (``fixed_offset,seeking``) or ``all`` minus families (``all,-seeking``)."""
    from qp_bimanual.policy import AssistanceFlags

    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise ConfigError("--assist: empty list; use all, none or families such as seeking")
    on: set[str] = set()
    for item in items:
        if item == "all":
            on |= set(ASSIST_FAMILIES)
        elif item == "none":
            continue
        elif item.startswith("-") and item[1:] in ASSIST_FAMILIES:
            on.discard(item[1:])
        elif item in ASSIST_FAMILIES:
            on.add(item)
        else:
            raise ConfigError(
                f"--assist: unknown mode {item!r}; use all, none or {', '.join(ASSIST_FAMILIES)}"
                " (prefix - to remove one from all)"
            )
    return AssistanceFlags.only(*sorted(on))


def assist_text(flags: AssistanceFlags) -> str:
    """The canonical ``--assist`` string of ``flags`` (``all``, ``none`` or a list)."""
    on = [name for name in ASSIST_FAMILIES if getattr(flags, name)]
    if len(on) == len(ASSIST_FAMILIES):
        return "all"
    return ",".join(on) if on else "none"


def condition_config(
    condition: str, assist: AssistanceFlags, base: ControllerConfig | None = None
) -> ControllerConfig:
    """``base`` (default: ControllerConfig()) set up for ``condition``: which arms follow
    their hands and which assistance modes may engage."""
    from qp_bimanual.controller import ControllerConfig
    from qp_bimanual.policy import AssistanceFlags

    base = base or ControllerConfig()
    if condition not in CONDITIONS:
        raise ConfigError(f"unknown condition {condition!r}; known: {', '.join(CONDITIONS)}")
    if condition != "assisted":
        assist = AssistanceFlags.none()
    arms = ("right",) if condition == "single-arm" else ("left", "right")
    assistance = dataclasses.replace(base.assistance, enabled=assist)
    return dataclasses.replace(base, arms=arms, assistance=assistance)
