"""The assistance policy in the loop: mode flags, switching, and each mode's effect."""

from __future__ import annotations

import numpy as np
import pytest

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import Side
from qp_bimanual.modes import MODE_NAMES, TARGETS, run_modes
from qp_bimanual.policy import AssistanceConfig, AssistanceFlags
from tests.conftest import REST_HANDS, hand_frame

DT = 0.01
NOISE = 5e-5  # [m] tracker noise per sample (a good optical tracker)
MODE_LABELS = [a for a in ACTION_LABELS if a != "null"]
# the fixed-offset mode released by its label alone: _operator's slow independent hands
# would otherwise keep it as a carry (tested on its own below)
_NO_KEEP = ControllerConfig(assistance=AssistanceConfig(fixed_offset_keep=None))


def _operator(k: int, rng: np.random.Generator) -> np.ndarray:
    """Both hands moving smoothly and independently, with tracker noise."""
    t = k * DT
    motion = np.array(
        [
            [0.05 * np.sin(1.3 * t), 0.03 * np.sin(0.9 * t), 0.04 * np.sin(1.1 * t)],
            [0.04 * np.sin(1.2 * t + 1), -0.03 * np.sin(0.8 * t), 0.05 * np.sin(1.0 * t)],
        ]
    )
    return REST_HANDS + motion + rng.normal(0.0, NOISE, (2, 3))


def _run(controller: SharedController, labels: list[str], seed: int = 0):
    rng = np.random.default_rng(seed)
    return [
        controller.step(hand_frame(k * DT, _operator(k, rng)), action=label)
        for k, label in enumerate(labels)
    ]


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("label", MODE_LABELS)
def test_switching_causes_no_joint_velocity_spike(default_robot, label, seed) -> None:
    """Entering and leaving every mode: velocities stay within limits, and the change of
    joint velocity at the switch tick is no larger than the largest in the 0.5 s before."""
    labels = ["null"] * 100 + [label] * 150 + ["null"] * 100
    commands = _run(SharedController(default_robot, _NO_KEEP), labels, seed)
    dq = np.array([c.dq for c in commands])
    assert np.all(np.abs(dq) <= default_robot.v_max + 1e-9)
    change = np.abs(np.diff(dq, axis=0)).max(axis=1)  # change[k - 1]: from tick k-1 to k
    for switch in (100, 250):
        before = change[switch - 1 - 50 : switch - 1].max()
        assert change[switch - 1] <= before, (label, switch, change[switch - 1], before)
    assert all(c.diagnostics.qp_status == "ok" for c in commands)


def test_blend_reaches_one_after_the_switch_time(default_robot) -> None:
    """α is the smoothstep of a linear 0.3 s ramp: fully on 0.3 s after activation, fully
    off 0.3 s after deactivation; the engaged mode is reported per tick."""
    commands = _run(
        SharedController(default_robot, _NO_KEEP), ["fixed_offset"] * 40 + ["null"] * 40
    )
    blends = [c.diagnostics.mode_blend.get("fixed_offset", 0.0) for c in commands]
    r = DT / 0.3
    assert blends[0] == pytest.approx(3 * r**2 - 2 * r**3)
    assert blends[14] == pytest.approx(0.5)
    assert blends[29] == pytest.approx(1.0) and blends[39] == 1.0
    assert blends[40] == pytest.approx(1.0 - (3 * r**2 - 2 * r**3))
    assert blends[69] == pytest.approx(0.0, abs=1e-12) and blends[79] == 0.0
    assert commands[0].diagnostics.mode == "fixed_offset" and commands[40].diagnostics.mode is None


def test_disabled_modes_leave_plain_mimicry(default_robot) -> None:
    """With every mode disabled, any action label gives exactly the null-action commands."""
    labels = (
        ["null"] * 20 + ["fixed_offset"] * 20 + ["self_handover"] * 20 + ["left_hand_fixed"] * 20
    )
    off = ControllerConfig(assistance=AssistanceConfig(enabled=AssistanceFlags.none()))
    assisted_off = _run(SharedController(default_robot, off), labels)
    plain = _run(SharedController(default_robot, ControllerConfig()), ["null"] * len(labels))
    assert np.array_equal(np.array([c.q for c in assisted_off]), np.array([c.q for c in plain]))
    assert all(c.diagnostics.mode is None for c in assisted_off)


def test_seeking_halves_the_other_hands_pose_weights(default_robot) -> None:
    """Once blended in, the seeking hand's pose weights are twice the other hand's."""
    controller = SharedController(default_robot, ControllerConfig())
    _run(controller, ["right_hand_seeking"] * 40)
    tasks = controller.policy.pose_tasks
    assert tasks[Side.RIGHT].position_weight == pytest.approx(2 * tasks[Side.LEFT].position_weight)
    assert tasks[Side.RIGHT].orientation_weight == pytest.approx(
        2 * tasks[Side.LEFT].orientation_weight
    )


def test_self_handover_velocity_weights_ramp_over_one_second(default_robot) -> None:
    """Both EE-velocity weights reach the paper's 2 (of its position weight 50) after 1 s
    of self-handover (after the 0.3 s blend)."""
    controller = SharedController(default_robot, ControllerConfig())
    _run(controller, ["self_handover"] * 50)
    w_half = [controller.policy.velocity_tasks[s].weight for s in Side]
    _run(controller, ["self_handover"] * 80)
    w_full = [controller.policy.velocity_tasks[s].weight for s in Side]
    assert w_half[0] == w_half[1] == pytest.approx(1.5 / 50.0, abs=0.02 / 50.0)
    assert w_full == pytest.approx([2.0 / 50.0, 2.0 / 50.0])


def test_failed_arbitration_falls_back_to_relative_goals(default_robot, monkeypatch) -> None:
    """When the handover NLP fails, the relative goals are tracked and the failure counted."""
    controller = SharedController(default_robot, ControllerConfig())
    arbitration = controller.policy.handover.arbitration
    monkeypatch.setattr(arbitration, "solve", _failing_solve(arbitration))
    rng = np.random.default_rng(0)
    for k in range(40):
        frame = hand_frame(k * DT, _operator(k, rng))
        command = controller.step(frame, action="self_handover")
        relative = controller.retargeter.T_world_goal
        assert np.allclose(command.T_world_goal, relative)
        assert command.diagnostics.arbitration_ok is False
    assert controller.stats.arbitration_failures == controller.stats.arbitration_solves == 40
    assert controller.stats.qp_failures == 0


def _failing_solve(arbitration):
    from qp_bimanual.tasks.handover_arbitration import ArbitrationResult

    def solve(g, d_t, A_prev=None):
        arbitration.failures += 1
        return ArbitrationResult(
            A=np.array(g, dtype=float), success=False, iterations=0, message="forced"
        )

    return solve


def test_unknown_action_and_bad_config_are_rejected(default_robot) -> None:
    """An unknown action label or an invalid assistance config fails with a clear error."""
    controller = SharedController(default_robot, ControllerConfig())
    with pytest.raises(ConfigError, match="unknown action"):
        controller.step(hand_frame(0.0, REST_HANDS), action="juggling")
    with pytest.raises(ConfigError, match="fixed_offset_priority"):
        AssistanceConfig(fixed_offset_priority="firm")
    with pytest.raises(ConfigError, match="switch_time"):
        AssistanceConfig(switch_time=-0.1)
    with pytest.raises(ConfigError, match="unknown assistance modes"):
        AssistanceFlags.only("telepathy")


@pytest.fixture(scope="module")
def mode_results() -> dict:
    return run_modes(seed=0)


@pytest.mark.parametrize("mode", MODE_NAMES)
def test_each_mode_meets_its_target(mode_results, mode) -> None:
    """`qp-bimanual modes`: every mode meets its targets ON (fixed offset: soft and hard),
    clearly beats OFF, and no run has QP failures, limit or velocity violations
    (simulated operator, seed 0)."""
    entry = mode_results[mode]
    assert len(entry["targets"]) >= len(TARGETS[mode])
    for key, target in entry["targets"].items():
        assert target["met"], (mode, key, target)
    for target in TARGETS[mode]:
        if target.metric in entry["off"]:
            assert entry["off"][target.metric] > 5 * entry["on"][target.metric]
    for state in [s for s in ("on", "on_hard", "off") if s in entry]:
        for key in ("qp_failures", "limit_violations", "velocity_violations"):
            assert entry[state][key] == 0, (mode, state, key)


def test_inactive_mode_tasks_leave_the_solver(default_robot) -> None:
    """A mode's placo tasks exist only while it is engaged or fading: the solver's task
    count grows at activation and returns to the mimicry count once the mode is off."""
    controller = SharedController(default_robot, _NO_KEEP)
    solver = controller.backend.solver
    _run(controller, ["null"] * 5)
    mimicry = solver.tasks_count()
    _run(controller, ["fixed_offset"] * 40)
    engaged = solver.tasks_count()
    _run(controller, ["null"] * 40)
    assert engaged > mimicry and solver.tasks_count() == mimicry
    _run(controller, ["fixed_offset"] * 40)  # re-created on the next use
    assert solver.tasks_count() == engaged


def _carry_then_let_go(k: int, rng: np.random.Generator) -> np.ndarray:
    """A mimed carry: both hands move 0.1 m forward together over ticks 0-100 while
    drifting 2 cm apart (the mime's slow relative drift), then from tick 150 the hands
    part at 0.3 m/s each (letting go of the object)."""
    t = k * DT
    s = min(t / 1.0, 1.0)
    hands = REST_HANDS + np.array([[0.1 * s, 0.01 * s, 0.0], [0.1 * s, -0.01 * s, 0.0]])
    part = max(0.0, t - 1.5) * 0.3
    hands[0, 1] += part
    hands[1, 1] -= part
    return hands + rng.normal(0.0, NOISE, (2, 3))


def test_a_carry_is_kept_while_the_hands_do_not_part(default_robot) -> None:
    """The classifier drops the carry's label half-way (tick 60, hands still moving
    together): the fixed-offset mode stays engaged until the hands part (tick 150), and
    releases within 0.2 s of that; with the rule off it releases at the label."""

    def modes(config: ControllerConfig) -> list[str | None]:
        controller, rng = SharedController(default_robot, config), np.random.default_rng(3)
        labels = ["fixed_offset"] * 60 + ["null"] * 140
        return [
            controller.step(
                hand_frame(k * DT, _carry_then_let_go(k, rng)), action=label
            ).diagnostics.mode
            for k, label in enumerate(labels)
        ]

    kept = modes(ControllerConfig())
    assert all(m == "fixed_offset" for m in kept[:150])
    released = kept.index(None)
    assert 150 < released <= 170, released
    assert all(m is None for m in kept[released:])
    plain = modes(_NO_KEEP)
    assert plain[59] == "fixed_offset" and plain[60] is None
    with pytest.raises(ConfigError, match="fixed_offset_keep"):
        AssistanceConfig(fixed_offset_keep=(0.1, -1.0))
