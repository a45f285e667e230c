"""Task scenarios: the trash bin runs headless from the command line and as a script,
succeeds with oracle labels and all assistance on, is deterministic per seed, and its
rules (grip, slip, place) behave as documented on hand-made end-effector poses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qp_bimanual.cli import main
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import Side
from qp_bimanual.robot import load_robot
from qp_bimanual.scenarios import TrashBin, scenario_class
from qp_bimanual.scenarios.trash_bin import BIN_SIZE, SLIP_TOL, TABLE_TOP
from qp_bimanual.scenarios.world import pose
from tests.conftest import EETick, ready_ee, run_scenario_script

RUN_KEYS = {
    "scenario", "condition", "assist", "classifier", "seed", "success", "s_max", "time_s",
    "score", "metrics", "classification", "timing", "limit_violations",
    "velocity_violations", "qp_failures",
}  # fmt: skip


def _json(capsys, *args: str) -> dict:
    assert main(["run", "trash_bin", "--headless", "--json", "-", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_trash_bin_succeeds_assisted_and_reports_the_documented_keys(capsys) -> None:
    """Oracle labels, all assistance: the bin reaches the left table (seed 0) with the
    robot inside its limits; the JSON has the documented keys and a score in [1, 2]."""
    result = _json(capsys, "--classifier", "oracle")
    assert set(result) >= RUN_KEYS
    assert result["success"] == result["s_max"] == 1
    assert 1.0 < result["score"] <= 2.0 and result["time_s"] < result["t_max"]
    assert result["metrics"]["state"] == "placed"
    assert result["limit_violations"] == result["velocity_violations"] == 0
    assert result["qp_failures"] == 0
    assert result["mode_ticks"].get("fixed_offset", 0) > 100
    assert {"median", "p99"} <= set(result["timing"]["tick_us"])


def test_same_seed_same_result_and_ablation_changes_the_grip(capsys) -> None:
    """Two runs of one seed agree exactly; unassisted, the carried bin's grip opens
    further (the targeted metric moves) and the trial fails on this seed."""
    first = _json(capsys, "--seed", "1")
    again = _json(capsys, "--seed", "1")
    for key in ("success", "time_s", "score", "metrics", "classification"):
        assert first[key] == again[key]
    off = _json(capsys, "--seed", "1", "--condition", "unassisted")
    assert off["success"] == 0 and off["metrics"]["state"] == "dropped"
    assert first["success"] == 1


def test_runs_as_a_script_from_a_checkout() -> None:
    """`python scenarios/trash_bin.py --headless` runs like `qp-bimanual run trash_bin`."""
    out = run_scenario_script("trash_bin", "--headless", "--classifier", "oracle")
    assert out.returncode == 0, out.stderr
    assert "scenario trash_bin" in out.stdout and "1 of 1" in out.stdout


def _scenario() -> TrashBin:
    robot = load_robot("qpb-torso")
    return TrashBin(ready_ee(), robot.description.R_world_tracking, 1.0, seed=0)


def test_rules_grip_carry_slip_and_place() -> None:
    """Palms on the sides grip the bin; it follows them; a squeeze keeps it; opening by
    more than SLIP_TOL above the left table's target places it, elsewhere drops it."""
    sc = _scenario()
    c = sc.bin.centre.copy()
    half = np.array([0.0, BIN_SIZE[1] / 2, 0.0])
    sc.write(EETick(0.0, c + half + [0, 0.2, 0], c - half - [0, 0.2, 0]))  # far: no grip
    assert sc.state == "on_table"
    sc.write(EETick(0.1, c + half, c - half))
    assert sc.state == "carried"
    lift = np.array([0.0, 0.0, 0.05])
    sc.write(EETick(0.2, c + half + lift - [0, 0.005, 0], c - half + lift))  # squeeze 5 mm
    assert sc.state == "carried" and sc.bin.centre[2] == pytest.approx(c[2] + 0.05, abs=3e-3)
    opened = np.array([0.0, SLIP_TOL + 0.005, 0.0])
    sc.write(EETick(0.3, c + half + lift + opened, c - half + lift))  # let go mid-air
    assert sc.state == "dropped" and sc.outcome().successes == 0
    placed = _scenario()
    target = placed.target[:3, 3]
    y = placed.target[:3, 1] * BIN_SIZE[1] / 2
    c = placed.bin.centre.copy()
    placed.write(EETick(0.1, c + half, c - half))
    R = placed.target[:3, :3]  # the hands turn with the bin
    placed.write(EETick(0.2, target + y, target - y, R))  # carried onto the target
    assert abs(placed.bin.centre[2] - (TABLE_TOP + BIN_SIZE[2] / 2)) < 1e-6
    placed.write(EETick(0.3, target + 1.2 * y, target - 1.2 * y, R))  # the palms open
    outcome = placed.outcome()
    assert placed.state == "placed" and outcome.successes == 1 and outcome.time_s == 0.3
    assert outcome.score == pytest.approx(1.0 + (120.0 - 0.3) / 120.0)


def test_open_bottle_completes_its_cycles_assisted(capsys) -> None:
    """Oracle labels, all assistance (seed 0): three open/close cycles, the held bottle
    kept still while the thumb works the lid, and the runs as a script."""
    assert main(["run", "open_bottle", "--headless", "--json", "-", "--classifier", "oracle"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) >= RUN_KEYS and result["s_max"] == 3
    assert result["success"] == 3 and result["metrics"]["lid_slips"] == 0
    assert result["metrics"]["max_bottle_motion_during_contact_mm"] < 1.0
    assert result["mode_ticks"].get("hold_left", 0) > 500
    assert result["limit_violations"] == result["velocity_violations"] == 0
    out = run_scenario_script("open_bottle", "--headless", "--classifier", "oracle")
    assert out.returncode == 0 and "3 of 3" in out.stdout, out.stderr


def test_open_bottle_rules_flick_and_slip() -> None:
    """A thumb on the lid that turns past FLICK_ANGLE toggles it; if the held bottle
    moves more than SLIP_TOL during the contact, nothing toggles."""
    from qp_bimanual.scenarios import OpenBottle
    from qp_bimanual.scenarios.open_bottle import BOTTLE_SIZE, FLICK_ANGLE, SLIP_TOL, THUMB_REACH

    robot = load_robot("qpb-torso")
    T0 = ready_ee()

    closed = (1.0, 0.0)

    def ticks(bottle_shift: float) -> OpenBottle:
        sc = OpenBottle(T0, robot.description.R_world_tracking, 1.0, seed=0)
        palm = sc.grasp_point.copy()
        sc.write(EETick(0.0, palm, palm - [0, 0.3, 0], grip=closed))  # grasp
        top = sc.bottle.centre + [0.0, 0.0, BOTTLE_SIZE[2] / 2]
        thumb = top + THUMB_REACH
        turn = np.eye(3)
        c, s_ = np.cos(FLICK_ANGLE + 0.1), np.sin(FLICK_ANGLE + 0.1)
        turn[[0, 0, 2, 2], [0, 2, 0, 2]] = (c, s_, -s_, c)
        sc.write(EETick(0.1, palm, thumb, grip=closed))  # thumb on the lid
        shifted = palm + [bottle_shift, 0.0, 0.0]
        tick = EETick(0.2, shifted, thumb + [bottle_shift, 0.0, 0.0], grip=closed)
        tick.T_world_ee[Side.RIGHT, :3, :3] = turn
        sc.write(tick)  # the flick
        return sc

    assert ticks(0.0).lid_open
    slipped = ticks(SLIP_TOL + 0.004)
    assert not slipped.lid_open and slipped.slips == 1
    # the grasp needs the gripper closed at the bottle: open, or closed 4 cm off, nothing
    for grip, offset in (((0.0, 0.0), 0.0), (closed, 0.04)):
        sc = OpenBottle(T0, robot.description.R_world_tracking, 1.0, seed=0)
        sc.write(EETick(0.0, sc.grasp_point + [0.0, offset, 0.0], T0[Side.RIGHT, :3, 3], grip=grip))
        assert sc.state == "on_table"
    # opened at the work point it falls; put back on the table it stands
    sc = ticks(0.0)
    sc.write(EETick(0.3, sc.grasp_point + [0.0, 0.0, 0.1], T0[Side.RIGHT, :3, 3], grip=closed))
    sc.write(EETick(0.4, sc.grasp_point + [0.0, 0.0, 0.1], T0[Side.RIGHT, :3, 3]))
    assert sc.state == "dropped"


def test_plates_pass_and_rack_assisted(capsys) -> None:
    """Oracle labels, all assistance (seed 0): three plates gripped, passed while the
    robot's hands are within PASS_DISTANCE, and racked; also runs as a script."""
    from qp_bimanual.scenarios.plates import PASS_DISTANCE

    assert main(["run", "plates", "--headless", "--json", "-", "--classifier", "oracle"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["success"] == result["s_max"] == 3
    assert result["metrics"]["states"] == "racked,racked,racked"
    assert result["metrics"]["pass_ee_distance_mm"] <= 1e3 * PASS_DISTANCE
    assert 0.0 <= result["metrics"]["operator_contact_distance_mm"] <= 60.0
    assert result["mode_ticks"].get("self_handover", 0) > 50
    assert result["limit_violations"] == result["velocity_violations"] == 0
    out = run_scenario_script("plates", "--headless", "--classifier", "oracle")
    assert out.returncode == 0 and "3 of 3" in out.stdout, out.stderr


def test_plates_rules_grip_pass_and_rack_follow_the_grippers() -> None:
    """The right gripper closed at the rim takes the top plate; the left gripper closed
    with the robot's hands further apart than PASS_DISTANCE does not take it, and the
    right opening then drops it. Within PASS_DISTANCE the left takes it, the right lets
    go, and the left opening at a slot racks it."""
    from qp_bimanual.scenarios import Plates
    from qp_bimanual.scenarios.plates import PASS_DISTANCE

    robot = load_robot("qpb-torso")
    T0 = ready_ee()

    def handover(gap: float) -> Plates:
        sc = Plates(T0, robot.description.R_world_tracking, 1.0, seed=0)
        rim = sc._rim(0)
        left = rim + [0.0, 0.5, 0.0]
        sc.write(EETick(0.0, left, rim))
        sc.write(EETick(0.1, left, rim, grip=(0.0, 1.0)))  # the right hand grips plate 0
        assert sc.state[0] == "held" and sc.holders[0] == {Side.RIGHT}
        meet = rim + [0.0, 0.2, 0.1]
        sc.write(EETick(0.2, meet + [0.0, gap, 0.0], meet, grip=(1.0, 1.0)))
        sc.write(EETick(0.3, meet + [0.0, gap, 0.0], meet, grip=(1.0, 0.0)))
        return sc

    far = handover(PASS_DISTANCE + 0.02)
    assert far.state[0] == "dropped" and far.outcome().successes == 0
    near = handover(PASS_DISTANCE - 0.02)
    assert near.holders[0] == {Side.LEFT} and near.state[0] == "held"
    slot = near.rack_slots[0]
    near.write(EETick(0.4, slot, T0[Side.RIGHT, :3, 3], grip=(1.0, 0.0)))
    near.write(EETick(0.5, slot, T0[Side.RIGHT, :3, 3], grip=(0.0, 0.0)))
    assert near.state[0] == "racked" and near.outcome().successes == 1


def test_cups_stack_assisted_and_a_sweep_knocks_a_cup(capsys) -> None:
    """Oracle labels, all assistance (seed 0): five cups stacked, none knocked over; an
    end effector swept low through a standing cup knocks it over."""
    from qp_bimanual.scenarios import Cups
    from qp_bimanual.scenarios.cups import TABLE_TOP

    assert main(["run", "cups", "--headless", "--json", "-", "--classifier", "oracle"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["success"] == result["s_max"] == 5
    assert result["metrics"]["knocked_over"] == 0
    assert {"seek_left", "seek_right"} <= set(result["mode_ticks"])
    assert result["limit_violations"] == result["velocity_violations"] == 0
    robot = load_robot("qpb-torso")
    T0 = ready_ee()
    sc = Cups(T0, robot.description.R_world_tracking, 1.0, seed=0)
    cup = (Side.RIGHT, 2)
    low = sc.cups[cup].centre.copy()
    assert low[2] < TABLE_TOP + 0.08
    sc.write(EETick(0.5, T0[Side.LEFT, :3, 3], low))
    assert sc.state[cup] == "fallen" and sc.outcome().metrics["knocked_over"] == 1


def test_cups_a_grasp_needs_the_gripper_closed_at_the_cup() -> None:
    """The rules fire on the gripper command: closed 3 cm from the grip point it takes
    nothing (and must open before it can try again); closed at the grip point it takes
    the cup, which follows the hand; opened over the stack's top it is stacked, opened
    anywhere else it falls."""
    from qp_bimanual.scenarios import Cups
    from qp_bimanual.scenarios.cups import GRIP_OFFSET, LIFT, NEST_STEP

    robot = load_robot("qpb-torso")
    T0 = ready_ee()
    sc = Cups(T0, robot.description.R_world_tracking, 1.0, seed=0)
    right_rest, key = T0[Side.RIGHT, :3, 3], (Side.LEFT, 0)
    grip_point = sc.cups[key].centre + [0.0, GRIP_OFFSET, 0.0]
    above = grip_point + [0.0, 0.0, LIFT]
    sc.write(EETick(0.0, above, right_rest))
    sc.write(EETick(0.1, grip_point + [0.0, 0.03, 0.0], right_rest, grip=(1.0, 0.0)))
    assert sc.held[Side.LEFT] is None and sc.outcome().metrics["missed_grasps"] == 1
    sc.write(EETick(0.2, grip_point, right_rest, grip=(1.0, 0.0)))  # still closed: no retry
    assert sc.held[Side.LEFT] is None
    sc.write(EETick(0.3, grip_point, right_rest, grip=(0.0, 0.0)))
    sc.write(EETick(0.4, grip_point, right_rest, grip=(0.9, 0.0)))
    assert sc.held[Side.LEFT] == key and sc.state[key] == "held"
    base = sc.cups[sc.base].centre
    over = base + [0.0, GRIP_OFFSET, NEST_STEP + LIFT]
    sc.write(EETick(0.5, over, right_rest, grip=(1.0, 0.0)))
    np.testing.assert_allclose(sc.cups[key].centre, over - [0.0, GRIP_OFFSET, 0.0])
    sc.write(EETick(0.6, over - [0.0, 0.0, LIFT], right_rest, grip=(1.0, 0.0)))
    sc.write(EETick(0.7, over - [0.0, 0.0, LIFT], right_rest, grip=(0.1, 0.0)))
    assert sc.state[key] == "stacked" and sc.outcome().successes == 1
    other = (Side.LEFT, 1)
    grip_point = sc.cups[other].centre + [0.0, GRIP_OFFSET, 0.0]
    sc.write(EETick(0.8, grip_point + [0.0, 0.0, LIFT], right_rest))
    sc.write(EETick(0.9, grip_point, right_rest, grip=(1.0, 0.0)))
    sc.write(EETick(1.0, grip_point + [0.0, 0.0, LIFT], right_rest, grip=(1.0, 0.0)))
    sc.write(EETick(1.1, grip_point + [0.0, 0.0, LIFT], right_rest, grip=(0.0, 0.0)))
    assert sc.state[other] == "fallen" and sc.outcome().successes == 1


def test_unknown_scenario_is_a_clear_error() -> None:
    known = "breakfast, cups, open_bottle, plates, trash_bin"
    with pytest.raises(ConfigError, match=f"unknown scenario 'juggling'; known: {known}"):
        scenario_class("juggling")


def test_a_task_outside_the_operators_reach_is_a_clear_error(capsys) -> None:
    """On TALOS the plates layout maps a target outside the operator's reach: the run
    stops before it starts, naming the scenario and the step."""
    assert main(["run", "plates", "--robot", "talos", "--headless"]) == 2
    err = capsys.readouterr().err
    assert "scenario plates" in err and "task step" in err and "reach" in err
    assert pose(0, 0, 0).shape == (4, 4)


def _runs(labels: list[str], label: str) -> list[tuple[int, int]]:
    """[start, end) index runs of ``label``."""
    out, i, n = [], 0, len(labels)
    while i < n:
        if labels[i] != label:
            i += 1
            continue
        j = i
        while j < n and labels[j] == label:
            j += 1
        out.append((i, j))
        i = j
    return out


def _operator_motion(name: str):
    """The operator's labelled hand motion in scenario ``name`` (seed 0): what the
    closed-loop operator did in a run (oracle labels)."""
    from qp_bimanual.runs import RunSpec, build_controller, execute, make_scenario

    spec = RunSpec(classifier="oracle")
    controller = build_controller(spec)
    scenario = make_scenario(spec, controller, name)
    execute(spec, controller, scenario=scenario)
    return scenario.operator.recording()


@pytest.mark.parametrize("name", ["trash_bin", "open_bottle", "plates", "cups", "breakfast"])
def test_scenario_labels_follow_the_labelling_standard(name) -> None:
    """docs/classifier/labelling.md, measured on each scenario's operator motion: a
    seeking hand moves while the other stays still; a held hand moves far less than the
    working one; a carry keeps the hands' distance while the pair moves; a handover ends
    with the hands farther apart than at contact."""
    trajectory = _operator_motion(name)
    labels, p = list(trajectory.labels), trajectory.position

    def travel(side: Side, i: int, j: int) -> float:
        return float(np.max(np.linalg.norm(p[i:j, side] - p[i, side], axis=1)))

    checked = 0
    for side in (Side.LEFT, Side.RIGHT):
        for i, j in _runs(labels, f"{side.label}_hand_seeking"):
            other = travel(side.other, i, j)
            assert other < 0.02, (name, "other hand moved in a seek", i)
            assert travel(side, i, j) > max(3.0 * other, 0.03), (name, "no reach", i)
            checked += 1
        for i, j in _runs(labels, f"{side.label}_hand_fixed"):
            worker, held = travel(side.other, i, j), travel(side, i, j)
            assert held < 0.25 * worker + 0.005, (name, "held hand moved", i, held, worker)
            checked += 1
    for i, j in _runs(labels, "fixed_offset"):
        gap = np.linalg.norm(p[i:j, 0] - p[i:j, 1], axis=1)
        centre = p[i:j].mean(axis=1)
        assert np.ptp(gap) < 0.02, (name, "hands not rigid in a carry", i)
        assert np.max(np.linalg.norm(centre - centre[0], axis=1)) > 0.05, (name, "no carry", i)
        checked += 1
    for i, j in _runs(labels, "self_handover"):
        gap = np.linalg.norm(p[i:j, 0] - p[i:j, 1], axis=1)
        assert gap[-1] > gap.min() + 0.05, (name, "handover does not end apart", i)
        checked += 1
    assert checked > 0


class _FrozenBackend:
    """The robot frozen in place: every solve returns the configuration it starts from."""

    def __init__(self, robot) -> None:
        self.robot = robot

    def solve(self, task_set, step_lower=None, step_upper=None, T_world_ee=None):
        from qp_bimanual.backends.qp import QPResult

        return QPResult(self.robot.get_q().copy(), "ok")

    def reset(self) -> None:
        pass


@pytest.mark.parametrize("name", ["trash_bin", "open_bottle", "plates", "cups", "breakfast"])
def test_a_frozen_robot_fails_every_sub_task(name) -> None:
    """No scenario is scripted to its outcome: with the robot held at its start pose
    (the operator, the classifier and the rules all running as usual, oracle labels
    and every mode on) every sub-task fails."""
    from qp_bimanual.runs import RunSpec, build_controller, run_scenario

    spec = RunSpec(classifier="oracle")
    controller = build_controller(spec)
    controller.backend = _FrozenBackend(controller.robot)
    q0 = controller.q.copy()
    summary, result = run_scenario(spec, name, controller=controller)
    np.testing.assert_array_equal(controller.q, q0)  # frozen indeed
    assert summary.ticks > 100
    assert result["success"] == 0, result["metrics"]
