"""Task scenarios (SPEC §7): a simulated operator performs one of the paper's tasks in
front of the robot, and kinematic rules score it. ``run_scenario`` runs one trial."""

from __future__ import annotations

from qp_bimanual.errors import ConfigError
from qp_bimanual.scenarios.base import Scenario, ScenarioOutcome
from qp_bimanual.scenarios.breakfast import Breakfast
from qp_bimanual.scenarios.cups import Cups
from qp_bimanual.scenarios.open_bottle import OpenBottle
from qp_bimanual.scenarios.plates import Plates
from qp_bimanual.scenarios.trash_bin import TrashBin
from qp_bimanual.session import RunSummary

SCENARIOS: dict[str, type[Scenario]] = {
    cls.name: cls for cls in (TrashBin, OpenBottle, Plates, Cups, Breakfast)
}


def scenario_class(name: str) -> type[Scenario]:
    """The scenario called ``name`` (clear error listing the known ones)."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(
            f"unknown scenario {name!r}; known: {', '.join(sorted(SCENARIOS))}"
        ) from None


def report(scenario: Scenario, summary: RunSummary, seed: int) -> dict:
    """The ``run`` command's JSON: the scenario's measures and the run's health."""
    outcome = scenario.outcome()
    return {
        "scenario": scenario.name,
        "robot": summary.robot,
        "condition": summary.condition,
        "assist": summary.assist,
        "classifier": summary.classifier,
        "seed": seed,
        "simulated_operator": True,
        "success": outcome.successes,
        "s_max": outcome.s_max,
        "time_s": outcome.time_s,
        "t_max": outcome.t_max,
        "score": outcome.score,
        "metrics": outcome.metrics,
        "classification": summary.classification,
        "mode_ticks": summary.mode_ticks,
        "assist_metrics": summary.assist_metrics,
        "engagements": summary.engagements,
        "timing": {"tick_us": summary.tick_us, "stages_us": summary.stage_us},
        "limit_violations": summary.limit_violations,
        "velocity_violations": summary.velocity_violations,
        "qp_failures": summary.qp_failures,
        "arbitration_failures": summary.arbitration_failures,
    }


__all__ = [
    "SCENARIOS",
    "Breakfast",
    "Cups",
    "OpenBottle",
    "Plates",
    "Scenario",
    "ScenarioOutcome",
    "TrashBin",
    "report",
    "scenario_class",
]
