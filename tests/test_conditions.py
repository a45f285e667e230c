"""Study conditions and the classifier in the loop: single-arm keeps the left arm at its
ready pose, unassisted engages no mode, --assist subsets really disable modes, and the
controller's classifier gives the decisions of a standalone ActionClassifier."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qp_bimanual.classifier import ActionClassifier
from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL
from qp_bimanual.conditions import (
    ASSIST_FAMILIES,
    assist_text,
    condition_config,
    parse_assist,
)
from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import Side
from qp_bimanual.operators import SimulatedOperatorSource
from qp_bimanual.policy import AssistanceFlags
from qp_bimanual.robot import load_robot
from qp_bimanual.session import run_session

DURATION = 8.0  # [s] seed 5: both hands busy, several actions (reaches, a handover)


@pytest.fixture(scope="module")
def source() -> SimulatedOperatorSource:
    return SimulatedOperatorSource(DURATION, seed=5)


def test_assist_families_are_the_flag_fields() -> None:
    """The command line's mode names are exactly AssistanceFlags' fields."""
    assert tuple(f.name for f in dataclasses.fields(AssistanceFlags)) == ASSIST_FAMILIES


def test_parse_assist() -> None:
    """all, none, lists and all-minus round-trip; unknown names fail clearly."""
    assert parse_assist("all") == AssistanceFlags()
    assert parse_assist("none") == AssistanceFlags.none()
    assert parse_assist("seeking") == AssistanceFlags.only("seeking")
    minus = parse_assist("all,-self_handover")
    assert not minus.self_handover and minus.fixed_offset and minus.seeking
    for text in ("all", "none", "seeking", "fixed_offset,hold_still"):
        assert assist_text(parse_assist(text)) == text
    for bad in ("", "juggling", "all,-juggling"):
        with pytest.raises(ConfigError, match="--assist"):
            parse_assist(bad)
    with pytest.raises(ConfigError, match="unknown condition"):
        condition_config("two-robots", AssistanceFlags())
    with pytest.raises(ConfigError, match="arms"):
        ControllerConfig(arms=("middle",))


def _run(source, condition: str, assist: str = "all", oracle: bool = True):
    config = condition_config(condition, parse_assist(assist))
    controller = SharedController(load_robot("qpb-torso"), config)
    ee = []

    class Sink:
        def write(self, command) -> None:
            ee.append(command.T_world_ee[:, :3, 3].copy())

    summary = run_session(source, controller, sinks=(Sink(),), oracle_actions=oracle)
    return summary, np.array(ee), controller


def test_single_arm_keeps_the_left_arm_at_its_ready_pose(source) -> None:
    """single-arm: the right arm follows its hand; the left arm is never engaged and its
    end effector stays at the ready pose, to 5 mm (measured: 3.6 mm, where self-collision
    avoidance moves it out of the right arm's way: the braking-curve rows act before the
    bodies are close and keep a buffer that grows with the sliding speed; 1.3 mm with
    placo's dead-stop constraint before the acceleration limits; 0.04 mm without
    self-collision, the weighted trade-off while the shared waist turns); no mode
    engages."""
    summary, ee, controller = _run(source, "single-arm")
    left = ee[:, Side.LEFT]
    assert np.linalg.norm(left - left[0], axis=1).max() < 5e-3
    assert np.linalg.norm(ee[:, Side.RIGHT] - ee[0, Side.RIGHT], axis=1).max() > 0.05
    assert not controller.retargeter.engaged[Side.LEFT]
    assert summary.mode_ticks == {} and summary.limit_violations == 0


def test_unassisted_engages_no_mode_and_assist_subsets_gate_modes(source) -> None:
    """With oracle labels, unassisted engages nothing; ``all`` engages every labelled
    action's mode; ``all,-X`` drops exactly mode family X."""
    unassisted, _, _ = _run(source, "unassisted")
    assert unassisted.mode_ticks == {}
    full, _, _ = _run(source, "assisted", "all")
    engaged = set(full.mode_ticks)
    assert len(engaged) >= 2
    family = {"fixed_offset": "fixed_offset", "hold_left": "hold_still",
              "hold_right": "hold_still", "self_handover": "self_handover",
              "seek_left": "seeking", "seek_right": "seeking"}  # fmt: skip
    dropped = family[sorted(engaged)[0]]
    partial, _, _ = _run(source, "assisted", f"all,-{dropped}")
    assert {family[m] for m in partial.mode_ticks} == {family[m] for m in engaged} - {dropped}


def test_controller_classifier_equals_a_standalone_classifier(source) -> None:
    """A controller with a classifier and no given action uses, each tick, the decision
    a standalone ActionClassifier gives for the same hand samples; it times the stage."""
    classifier = ActionClassifier.load(DEFAULT_MODEL)
    controller = SharedController(load_robot("qpb-torso"), ControllerConfig(), classifier)
    reference = ActionClassifier.load(DEFAULT_MODEL)
    for k in range(400):
        frame = source.frame_at(k * 0.01)
        command = controller.step(frame, k * 0.01)
        assert command.diagnostics.action == reference.update(frame)[0]
        assert command.diagnostics.timing_us["classify"] > 0.0
    controller.reset()  # resets the classifier too
    reference.reset()
    frame = source.frame_at(0.0)
    assert controller.step(frame, 0.0).diagnostics.action == reference.update(frame)[0]
