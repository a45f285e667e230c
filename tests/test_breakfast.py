"""The breakfast scenario (Study 1): the three conditions run headless and order as the
rules make them on one seed, and its rules (pour, lid, egg, one-handed bowl) behave as
documented on hand-made end-effector poses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from qp_bimanual.cli import main
from qp_bimanual.geometry import axis_angle_to_matrix
from qp_bimanual.hands import Side
from qp_bimanual.robot import load_robot
from qp_bimanual.scenarios import Breakfast
from qp_bimanual.scenarios.breakfast import LID_REACH, POUR_ANGLE, PULL_RISE, SPILL_TILT, SUBTASKS
from qp_bimanual.scenarios.world import top_centre
from tests.conftest import EETick, ready_ee, run_scenario_script


def _run(capsys, *args: str) -> dict:
    assert main(["run", "breakfast", "--headless", "--json", "-", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_breakfast_conditions_on_one_seed(capsys) -> None:
    """Oracle labels, seed 0: assisted does all 15 sub-tasks with the modes engaged and
    the robot inside its limits; single-arm does fewer, skipping the eggs (a prop egg
    needs two hands) and failing the standing bottle's cap; it also runs as a script."""
    assisted = _run(capsys, "--classifier", "oracle")
    assert assisted["s_max"] == len(SUBTASKS) == 15 and assisted["success"] == 15
    assert assisted["t_max"] == 600.0 and assisted["time_s"] < 600.0
    assert {"fixed_offset", "hold_left", "self_handover"} <= set(assisted["mode_ticks"])
    assert assisted["limit_violations"] == assisted["velocity_violations"] == 0
    single = _run(capsys, "--classifier", "oracle", "--condition", "single-arm")
    assert single["success"] < assisted["success"]
    assert "egg_1: skipped" in single["metrics"]["failed"]
    assert "open_juice: 0 of 3 twists (the standing bottle turned" in single["metrics"]["failed"]
    assert single["limit_violations"] == single["velocity_violations"] == 0
    out = run_scenario_script("breakfast", "--headless", "--classifier", "oracle")
    assert out.returncode == 0 and "15 of 15" in out.stdout, out.stderr


@pytest.fixture()
def breakfast() -> Breakfast:
    robot = load_robot("qpb-torso")
    T0 = ready_ee()
    return Breakfast(T0, robot.description.R_world_tracking, 1.0, seed=0)


def _ee(left, right) -> np.ndarray:
    return EETick(0.0, left, right).T_world_ee


def _hold_tilted(sc: Breakfast, name: str, side: Side, tilt: float, mouth: np.ndarray) -> None:
    """Put ``name`` in ``side``'s hand, tilted by ``tilt`` rad about x, mouth at ``mouth``."""
    item = sc.items[name]
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), tilt)
    T[:3, 3] = mouth - T[:3, 2] * 0.5 * item.box.size[2]
    item.box.T_world_box, item.holder = T, side


def test_pour_needs_an_open_container_tilted_over_the_receiver(breakfast: Breakfast) -> None:
    over_bowl = top_centre(breakfast.items["bowl"].box) + [0.0, 0.0, 0.05]
    _hold_tilted(breakfast, "salt", Side.LEFT, POUR_ANGLE + 0.1, over_bowl)
    breakfast._pour_rule(Side.LEFT, "salt", "bowl", "pour_salt", 1.0)
    assert "pour_salt" not in breakfast.done
    assert breakfast.failed["pour_salt"] == "salt is closed"
    breakfast.failed.clear()
    breakfast.items["salt"].is_open = True
    _hold_tilted(breakfast, "salt", Side.LEFT, POUR_ANGLE - 0.1, over_bowl)
    breakfast._pour_rule(Side.LEFT, "salt", "bowl", "pour_salt", 1.0)
    assert breakfast.failed.pop("pour_salt").startswith("tilted only")
    _hold_tilted(breakfast, "salt", Side.LEFT, POUR_ANGLE + 0.1, over_bowl + [0.0, 0.2, 0.0])
    breakfast._pour_rule(Side.LEFT, "salt", "bowl", "pour_salt", 1.0)
    assert "off the bowl's axis" in breakfast.failed.pop("pour_salt")
    _hold_tilted(breakfast, "salt", Side.LEFT, POUR_ANGLE + 0.1, over_bowl)
    breakfast._pour_rule(Side.LEFT, "salt", "bowl", "pour_salt", 2.0)
    assert breakfast.done["pour_salt"] == 2.0
    assert not breakfast.items["salt"].full and breakfast.items["bowl"].full


def test_pull_off_lid_needs_the_other_hand_holding_the_canister(breakfast: Breakfast) -> None:
    """A pull on a standing canister's lid fails (it comes up with the lid); with the
    left hand holding it still, a pull of PULL_RISE takes the lid off into the hand."""
    lid = top_centre(breakfast.items["peppers"].box) + LID_REACH
    far = np.array([0.4, 0.4, 1.0])
    risen = lid + [0.0, 0.0, PULL_RISE + 0.01]
    breakfast._touch_lid("peppers", _ee(far, lid))
    breakfast._lid_done("peppers", "pull", "open_peppers", _ee(far, risen), 1.0, last=True)
    assert breakfast.failed.pop("open_peppers") == "the standing canister came up with its lid"
    breakfast.items["peppers"].holder = Side.LEFT
    breakfast._touch_lid("peppers", _ee(far, lid))
    breakfast._lid_done("peppers", "pull", "open_peppers", _ee(far, lid + [0, 0, 0.02]), 1.0, True)
    assert breakfast.failed.pop("open_peppers").startswith("pulled only 20 mm")
    breakfast._touch_lid("peppers", _ee(far, lid))
    breakfast._lid_done("peppers", "pull", "open_peppers", _ee(far, risen), 2.0, last=True)
    assert breakfast.done["open_peppers"] == 2.0 and breakfast.items["peppers"].is_open
    assert breakfast.lid_state["peppers"] == "in_hand"


def test_egg_needs_the_hands_to_meet_and_opens_over_the_bowl(breakfast: Breakfast) -> None:
    egg = breakfast.items["egg_1"]
    egg.holder = Side.RIGHT
    over = top_centre(breakfast.items["bowl"].box) + [0.0, 0.0, 0.1]
    apart = 0.2
    breakfast._meet_egg("egg_1", _ee(over + [0, apart / 2, 0], over - [0, apart / 2, 0]))
    breakfast._crack("egg_1", 1.0)
    assert breakfast.failed["egg_1"] == "hands did not meet (closest 200 mm)"
    egg2 = breakfast.items["egg_2"]
    egg2.holder = Side.RIGHT
    breakfast._meet_egg("egg_2", _ee(over + [0, 0.04, 0], over - [0, 0.04, 0]))
    breakfast._crack("egg_2", 3.0)
    assert breakfast.done["egg_2"] == 3.0


def test_one_handed_bowl_spills_when_tilted(breakfast: Breakfast) -> None:
    bowl = breakfast.items["bowl"]
    bowl.holder, bowl.max_tilt = Side.RIGHT, SPILL_TILT + math.radians(2.0)
    breakfast._release_rim(5.0)
    assert breakfast.failed["move_bowl"].startswith("spilled: tilted 17 deg")
    assert "move_bowl" not in breakfast.done
