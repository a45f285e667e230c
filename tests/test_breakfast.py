"""The breakfast scenario (Study 1): the three conditions run headless and order as the
rules make them on one seed, and its rules (pour, lid, egg, one-handed bowl) behave as
documented on hand-made end-effector poses and gripper commands."""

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
from qp_bimanual.scenarios.breakfast import (
    BOWL_RIM_GRIP,
    LID_REACH,
    POUR_ANGLE,
    PULL_RISE,
    SPILL_TILT,
    SUBTASKS,
)
from qp_bimanual.scenarios.world import top_centre
from tests.conftest import EETick, ready_ee, run_scenario_script


def _run(capsys, *args: str) -> dict:
    assert main(["run", "breakfast", "--headless", "--json", "-", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_breakfast_conditions_on_one_seed(capsys) -> None:
    """Oracle labels, seed 0: assisted does all 15 sub-tasks with the modes engaged and
    the robot inside its limits; single-arm does fewer: it does not attempt the eggs (a
    prop egg needs two hands) and the standing bottle turns with its cap; it also runs
    as a script."""
    assisted = _run(capsys, "--classifier", "oracle")
    assert assisted["s_max"] == len(SUBTASKS) == 15 and assisted["success"] == 15
    assert assisted["t_max"] == 600.0 and assisted["time_s"] < 600.0
    assert {"fixed_offset", "hold_left", "self_handover"} <= set(assisted["mode_ticks"])
    assert assisted["limit_violations"] == assisted["velocity_violations"] == 0
    single = _run(capsys, "--classifier", "oracle", "--condition", "single-arm")
    assert single["success"] < assisted["success"]
    assert "egg_1: not attempted" in single["metrics"]["failed"]
    assert "open_juice: the standing bottle turned with its cap" in single["metrics"]["failed"]
    assert single["limit_violations"] == single["velocity_violations"] == 0
    out = run_scenario_script("breakfast", "--headless", "--classifier", "oracle")
    assert out.returncode == 0 and "15 of 15" in out.stdout, out.stderr


@pytest.fixture()
def breakfast() -> Breakfast:
    robot = load_robot("qpb-torso")
    T0 = ready_ee()
    return Breakfast(T0, robot.description.R_world_tracking, 1.0, seed=0)


FAR = np.array([0.4, 0.4, 1.0])  # [m] a hand out of the way


def _hold_tilted(sc: Breakfast, name: str, side: Side, tilt: float, mouth: np.ndarray) -> None:
    """Put ``name`` in ``side``'s hand, tilted by ``tilt`` rad about x, mouth at ``mouth``."""
    item = sc.items[name]
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), tilt)
    T[:3, 3] = mouth - T[:3, 2] * 0.5 * item.box.size[2]
    item.box.T_world_box, item.holders = T, frozenset({side})


def test_pour_needs_an_open_container_tilted_over_the_receiver(breakfast: Breakfast) -> None:
    """Closed, or tilted less than POUR_ANGLE, nothing runs out; tilted past it off the
    bowl it spills (and is empty); over the bowl it pours in."""
    salt, bowl = breakfast.items["salt"], breakfast.items["bowl"]
    over_bowl = top_centre(bowl.box) + [0.0, 0.0, 0.05]
    _hold_tilted(breakfast, "salt", Side.LEFT, POUR_ANGLE + 0.1, over_bowl)
    breakfast._pours(1.0)
    assert salt.full and "pour_salt" not in breakfast.done  # closed
    salt.is_open = True
    _hold_tilted(breakfast, "salt", Side.LEFT, POUR_ANGLE - 0.1, over_bowl)
    breakfast._pours(1.0)
    assert salt.full and "pour_salt" not in breakfast.done  # not tilted far enough
    _hold_tilted(breakfast, "salt", Side.LEFT, POUR_ANGLE + 0.1, over_bowl + [0.0, 0.2, 0.0])
    breakfast._pours(1.0)
    assert not salt.full and not bowl.full
    assert breakfast.why["pour_salt"] == "poured salt beside"
    salt.full = True
    _hold_tilted(breakfast, "salt", Side.LEFT, POUR_ANGLE + 0.1, over_bowl)
    breakfast._pours(2.0)
    assert breakfast.done["pour_salt"] == 2.0 and not salt.full and bowl.full


def test_a_stream_falls_into_the_first_rim_it_meets(breakfast: Breakfast) -> None:
    """Cup B poured over cup A held above the bowl fills cup A (mix_2 after mix_1), not
    the bowl below it."""
    cup_a, cup_b = breakfast.items["cup_A"], breakfast.items["cup_B"]
    bowl = top_centre(breakfast.items["bowl"].box)
    cup_a.box.T_world_box[:3, 3] = bowl + [0.0, 0.0, 0.1]
    cup_a.holders, cup_a.full, cup_b.full = frozenset({Side.LEFT}), False, True
    breakfast.done["mix_1"] = 1.0
    _hold_tilted(breakfast, "cup_B", Side.RIGHT, POUR_ANGLE + 0.1,
                 top_centre(cup_a.box) + [0.0, 0.0, 0.03])  # fmt: skip
    breakfast._pours(3.0)
    assert cup_a.full and not breakfast.items["bowl"].full and breakfast.done["mix_2"] == 3.0


def test_pull_off_lid_needs_the_other_hand_holding_the_canister(breakfast: Breakfast) -> None:
    """The right gripper closed on a standing canister's lid and pulled up: it comes up
    with the lid. With the left hand holding it, a pull of PULL_RISE takes the lid off
    into the right hand."""
    lid = top_centre(breakfast.items["peppers"].box) + LID_REACH
    risen = lid + [0.0, 0.0, PULL_RISE + 0.01]
    breakfast.write(EETick(0.0, FAR, lid))
    breakfast.write(EETick(0.1, FAR, lid, grip=(0.0, 1.0)))
    breakfast.write(EETick(0.2, FAR, risen, grip=(0.0, 1.0)))
    assert breakfast.why["open_peppers"] == "the standing canister came up with its lid"
    assert breakfast.lid_state["peppers"] == "on"
    breakfast.write(EETick(0.3, FAR, lid))  # let go
    breakfast.items["peppers"].holders = frozenset({Side.LEFT})
    breakfast.write(EETick(0.4, FAR, lid, grip=(0.0, 1.0)))
    breakfast.write(EETick(0.5, FAR, lid + [0.0, 0.0, 0.02], grip=(0.0, 1.0)))
    assert breakfast.lid_state["peppers"] == "on"  # pulled only 2 cm
    breakfast.write(EETick(0.6, FAR, risen, grip=(0.0, 1.0)))
    assert breakfast.done["open_peppers"] == 0.6 and breakfast.items["peppers"].is_open
    assert breakfast.lid_state["peppers"] == "in_hand"


def test_egg_needs_the_hands_to_meet_and_opens_over_the_bowl(breakfast: Breakfast) -> None:
    """The left gripper closing 20 cm from the right hand takes nothing; within
    MEET_DISTANCE it takes the other half, and pulling apart over the bowl opens it."""
    egg = breakfast.items["egg_1"]
    over = top_centre(breakfast.items["bowl"].box) + [0.0, 0.0, 0.1]
    breakfast.write(EETick(0.0, FAR, egg.box.centre, grip=(0.0, 1.0)))  # the right takes it
    assert egg.holders == {Side.RIGHT}
    breakfast.write(EETick(0.1, over + [0, 0.1, 0], over - [0, 0.1, 0], grip=(1.0, 1.0)))
    assert egg.holders == {Side.RIGHT}
    assert breakfast.why["egg_1"] == "the hands were 200 mm apart"
    breakfast.write(EETick(0.2, over + [0, 0.1, 0], over - [0, 0.1, 0], grip=(0.0, 1.0)))
    breakfast.write(EETick(0.3, over + [0, 0.04, 0], over - [0, 0.04, 0], grip=(1.0, 1.0)))
    assert egg.holders == {Side.LEFT, Side.RIGHT} and "egg_1" not in breakfast.done
    breakfast.write(EETick(0.4, over + [0, 0.1, 0], over - [0, 0.1, 0], grip=(1.0, 1.0)))
    assert breakfast.done["egg_1"] == 0.4 and egg.gone


def test_one_handed_bowl_spills_when_tilted(breakfast: Breakfast) -> None:
    bowl = breakfast.items["bowl"]
    rim = bowl.box.centre + BOWL_RIM_GRIP
    breakfast.write(EETick(0.0, FAR, rim, grip=(0.0, 1.0)))  # gripped by the rim
    assert bowl.holders == {Side.RIGHT}
    bowl.max_tilt = SPILL_TILT + math.radians(2.0)
    breakfast.write(EETick(0.1, FAR, rim))
    assert breakfast.why["move_bowl"].startswith("spilled: tilted 17 deg")
    assert "move_bowl" not in breakfast.done


def test_only_the_racks_top_plate_can_be_taken(breakfast: Breakfast) -> None:
    """The right gripper closing at a lower plate's rim takes the top plate when that is
    within GRIP_TOL (the second plate's rim, a pitch below) and nothing when it is not
    (the third's, two pitches below): a gripper cannot close on a plate under another."""
    grip = {k: breakfast._grip_point(breakfast.items[f"plate_{k}"], Side.RIGHT) for k in (1, 2, 3)}
    assert grip[1][2] > grip[2][2] > grip[3][2]  # plate 1 lies on plate 2, on plate 3
    breakfast.write(EETick(0.0, FAR, grip[3], grip=(0.0, 1.0)))
    assert not any(breakfast.items[f"plate_{k}"].holders for k in (1, 2, 3))
    assert breakfast.why["plate_1"].startswith("right grip missed plate_1 by 32 mm")
    breakfast.write(EETick(0.1, FAR, grip[3], grip=(0.0, 0.0)))
    breakfast.write(EETick(0.2, FAR, grip[2], grip=(0.0, 1.0)))
    assert breakfast.items["plate_1"].holders == {Side.RIGHT}
    assert not breakfast.items["plate_2"].holders


def test_a_plate_off_the_rack_does_not_cover_the_stack(breakfast: Breakfast) -> None:
    """A plate lying higher elsewhere (not gone) leaves the rack's top plate grippable."""
    plate_1 = breakfast.items["plate_1"]
    plate_1.box.T_world_box = plate_1.box.T_world_box.copy()
    plate_1.box.T_world_box[:3, 3] = [0.44, 0.46, 1.2]  # off the rack, above its stack
    grip = breakfast._grip_point(breakfast.items["plate_2"], Side.RIGHT)
    breakfast.write(EETick(0.0, FAR, grip, grip=(0.0, 1.0)))
    assert breakfast.items["plate_2"].holders == {Side.RIGHT}
