"""A run described as data, and the one code path that builds and runs it.

:class:`RunSpec` holds what shapes a run: the robot, the study condition and assistance
modes, where the actions come from, the IK backend, the simulated operator's options and
the negative control. :func:`build_controller` turns it into a
:class:`~qp_bimanual.controller.SharedController`, :func:`make_scenario` into a task
scenario, and :func:`execute` runs a hand source through them. The command line
(``qp_bimanual.cli``), the backend comparison (``qp_bimanual.compare``), the ablation
(``qp_bimanual.ablation``) and the scenario studies (``qp_bimanual.scenarios.study``)
all go through here: nobody builds command-line strings to run something.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from qp_bimanual.conditions import CLASSIFIERS, CONDITIONS
from qp_bimanual.errors import ConfigError
from qp_bimanual.guards import parse_float

if TYPE_CHECKING:
    from qp_bimanual.controller import SharedController
    from qp_bimanual.policy import ConfidenceGate
    from qp_bimanual.scenarios import Scenario
    from qp_bimanual.session import RunSummary

SELF_COLLISION = ("auto", "on", "off")
DEFAULT_CONFIDENCE_GATE = "0.6,0.5,0.8"  # ENGAGE,RELEASE,FULL


@dataclass(frozen=True)
class RunSpec:
    """One run's configuration (the ``run`` / ``replay`` options, as data).

    Attributes:
        robot: a bundled robot name or a ``.toml`` record.
        condition: ``single-arm``, ``unassisted`` or ``assisted``.
        assist: the modes that may engage when assisted (``all``, ``none``, a comma
            list, ``all,-seeking``).
        classifier: ``lstm`` (the online classifier) or ``oracle`` (the input's labels).
        model: the classifier's model file (None: the shipped one).
        switch_margin: the decision hysteresis [-].
        confidence_gate: ``ENGAGE,RELEASE,FULL`` or ``off``.
        backend / groove_solver / groove_variant: the IK backend.
        dt: control tick [s].
        self_collision: ``auto`` (the record's), ``on`` or ``off``;
            ``collision_margin`` / ``collision_trigger`` [m] (None: the record's).
        scale: motion scale (None: the record's).
        seed: the simulated operator's seed, and the negative control's.
        mirror_coupling: the operator's holding hand's sympathetic movement [-].
        perturb_goals: the negative control's goal noise, RMS [mm] (0: off).
        hold_onset: back-date a recognised hold to the onset of the working hand's
            movement (:mod:`qp_bimanual.hold_onset`; default off).
    """

    robot: str = "qpb-torso"
    condition: str = "assisted"
    assist: str = "all"
    classifier: str = "lstm"
    model: str | None = None
    switch_margin: float = 0.0
    confidence_gate: str = DEFAULT_CONFIDENCE_GATE
    backend: str = "qp"
    groove_solver: str = "sqp"
    groove_variant: str = "bounded"
    dt: float = 0.01  # [s]
    self_collision: str = "auto"
    collision_margin: float | None = None  # [m]
    collision_trigger: float | None = None  # [m]
    scale: float | None = None
    seed: int = 0
    mirror_coupling: float = 0.0
    perturb_goals: float = 0.0  # [mm]
    hold_onset: bool = False

    def __post_init__(self) -> None:
        for name, allowed in (
            ("condition", CONDITIONS),
            ("classifier", CLASSIFIERS),
            ("self_collision", SELF_COLLISION),
        ):
            if getattr(self, name) not in allowed:
                raise ConfigError(
                    f"RunSpec.{name} must be one of {allowed}, got {getattr(self, name)!r}"
                )
        if not (math.isfinite(self.mirror_coupling) and 0.0 <= self.mirror_coupling <= 1.0):
            raise ConfigError(
                f"RunSpec.mirror_coupling must be in [0, 1], got {self.mirror_coupling!r}"
            )
        # the rest is checked where it is used (ControllerConfig, the robot loader, ...)

    @classmethod
    def from_args(cls, args: object) -> RunSpec:
        """The spec of parsed command-line options (an ``argparse.Namespace``; options a
        command lacks keep their defaults)."""
        names = [f.name for f in dataclasses.fields(cls)]
        return cls(**{name: getattr(args, name) for name in names if hasattr(args, name)})

    def replace(self, **changes: object) -> RunSpec:
        """This spec with ``changes`` (validated again)."""
        return dataclasses.replace(self, **changes)


def confidence_gate(text: str) -> ConfidenceGate:
    """The :class:`~qp_bimanual.policy.ConfidenceGate` of a ``--confidence-gate`` value."""
    from qp_bimanual.policy import ConfidenceGate

    if text.strip().lower() == "off":
        return ConfidenceGate.off()
    try:
        engage, release, full = (parse_float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(
            f"--confidence-gate: expected 'off' or three numbers ENGAGE,RELEASE,FULL, got {text!r}"
        ) from None
    return ConfidenceGate(engage=engage, release=release, full=full)


def build_controller(spec: RunSpec) -> SharedController:
    """The shared controller (and classifier) of ``spec``."""
    from qp_bimanual.backends.groove import GrooveConfig
    from qp_bimanual.classifier import ActionClassifier
    from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL
    from qp_bimanual.conditions import condition_config, parse_assist
    from qp_bimanual.controller import ControllerConfig, SharedController
    from qp_bimanual.hold_onset import HoldOnset
    from qp_bimanual.retargeting import RetargetConfig
    from qp_bimanual.robot import load_robot

    robot = load_robot(spec.robot)
    config = ControllerConfig(
        dt=spec.dt,
        self_collision={"auto": None, "on": True, "off": False}[spec.self_collision],
        self_collision_margin=spec.collision_margin,
        self_collision_trigger=spec.collision_trigger,
        retarget=RetargetConfig(motion_scale=spec.scale),
        backend=spec.backend,
        groove=GrooveConfig(solver=spec.groove_solver, variant=spec.groove_variant),
        goal_noise=spec.perturb_goals / 1000.0,
        goal_noise_seed=spec.seed,
    )
    config = condition_config(spec.condition, parse_assist(spec.assist), config)
    config = dataclasses.replace(
        config,
        assistance=dataclasses.replace(
            config.assistance,
            confidence=confidence_gate(spec.confidence_gate),
            hold_onset=HoldOnset() if spec.hold_onset else None,
        ),
    )
    # the classifier runs in every condition (its accuracy is reported), but only the
    # assisted condition acts on it
    classifier = None
    if spec.classifier == "lstm":
        classifier = ActionClassifier.load(spec.model or DEFAULT_MODEL, spec.switch_margin)
    return SharedController(robot, config, classifier)


def make_scenario(spec: RunSpec, controller: SharedController, name: str) -> Scenario:
    """The scenario ``name`` laid out for ``controller``'s robot and mapping, its
    simulated operator drawn from ``spec.seed``."""
    from qp_bimanual.scenarios import scenario_class

    return scenario_class(name)(
        controller.T_world_ee,
        controller.robot.description.R_world_tracking,
        controller.retargeter.scale,
        spec.seed,
        arms=controller.config.arm_sides,
        mirror_coupling=spec.mirror_coupling,
    )


def execute(
    spec: RunSpec,
    controller: SharedController,
    source: object | None = None,
    *,
    scenario: Scenario | None = None,
    sinks: tuple = (),
    realtime: bool = False,
    duration: float | None = None,
    progress: bool = False,
) -> tuple[RunSummary, dict | None]:
    """Run ``source`` (default: the ``scenario``'s operator) through ``controller`` into
    the scenario (first: it moves the objects others draw) and ``sinks``. Returns the run
    summary, labelled with the spec's condition, modes and classifier, and for a scenario
    its report (the ``run`` command's JSON)."""
    from qp_bimanual.conditions import assist_text
    from qp_bimanual.session import run_session

    if scenario is not None:
        source = scenario.source() if source is None else source
        sinks = (scenario, *sinks)
    if source is None:
        raise ConfigError("execute: give a hand source or a scenario")
    summary = run_session(
        source,
        controller,
        sinks=sinks,
        realtime=realtime,
        duration=duration,
        progress=progress,
        oracle_actions=spec.classifier == "oracle",
    )
    summary = dataclasses.replace(
        summary,
        condition=spec.condition,
        assist=assist_text(controller.config.assistance.enabled),
        classifier=spec.classifier,
    )
    if scenario is None:
        return summary, None
    from qp_bimanual.scenarios import report

    return summary, report(scenario, summary, spec.seed)


def run_scenario(
    spec: RunSpec, name: str, *, controller: SharedController | None = None, sinks: tuple = ()
) -> tuple[RunSummary, dict]:
    """One headless run of scenario ``name`` (``controller``: default, the spec's)."""
    controller = controller if controller is not None else build_controller(spec)
    summary, report = execute(
        spec, controller, scenario=make_scenario(spec, controller, name), sinks=sinks
    )
    return summary, report


__all__ = [
    "RunSpec",
    "build_controller",
    "confidence_gate",
    "execute",
    "make_scenario",
    "run_scenario",
]
