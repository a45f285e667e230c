"""Study 1, the breakfast task: the paper's 15 sub-tasks in one 10-minute trial.

The operator (closed loop) works through the sub-tasks in the paper's order, each from
and back to the rest pose, watching the robot: every grasp is retried if it sees it
miss, every lid action if it sees the lid still on. With two arms (``unassisted`` and
``assisted``) they use the two-handed strategy; in the ``single-arm`` condition the left
hand hangs down and they attempt every sub-task the one-handed strategy allows:

============  ============================================  ===============================
sub-tasks     two arms                                      one arm (right)
============  ============================================  ===============================
egg_1, 2      the right hand takes an egg and brings it     not attempted: a prop egg's
              over the bowl; the hands meet on it, the      halves must be pulled apart
              left closes on the other half
              (``self_handover``) and they pull apart
open_peppers  the left hand holds the canister up           the right grips the lid of the
pour_peppers  (``left_hand_fixed``), the right grips its    standing canister and pulls;
              lid and pulls it off; the left pours into     it pours if it sees it open
              the bowl
open_salt     the left holds the bottle up, the right       the right flicks the standing
pour_salt     flicks the flip-top open; the left pours      bottle's top, then takes it
                                                            and pours
mix_1, 2, 3   each hand holds a cup; they pour A→B, B→A,    the cups stand; the right
              A→B, the receiving hand holding still         hand pours A into B, puts A
              (``<receiver>_hand_fixed``)                   down, takes B, and so on
move_bowl     the palms on both sides carry the bowl to     the right hand grips the rim
              the left table (``fixed_offset``)             and carries it
open_juice    the left holds the bottle up, the right       the right twists the standing
pour_juice    grips and twists the cap three times; the     bottle's cap; it pours if it
              left pours into the glass                     sees it open
plate_1, 2, 3 the right takes a plate from the drying       the right carries it across
              rack and passes it to the left                to the left table
              (``self_handover``), which sets it down
============  ============================================  ===============================

Rules and their tolerances (they fire on the robot's end effectors and gripper
commands, ``Command.grip``):

* **Grip**: when a gripper closes, the free object whose grip point (palm centre
  PALM_GAP outside its side, towards the hand; an egg in the palm; a plate's near rim;
  the bowl's rim for one hand) is nearest the end effector is taken if it is within
  GRIP_TOL. It then follows the end effector rigidly until the gripper opens, and stands
  where it is let go if that is on a table (SET_DROP).
* **Lid contact**: the right end effector within LID_TOL of the lid point (the
  container's top plus LID_REACH: the hand works the lid from the right); for a pull or
  a twist the right gripper closes there (it grips the lid or cap).
* **Lid action**: a pull that raises the gripping hand PULL_RISE, a flick that turns the
  touching hand TURN_ANGLE, each of TWISTS twists that turns the gripping hand
  TURN_ANGLE. The container must move less than SLIP_TOL during the action (it slips in
  the hand otherwise, as in ``open_bottle``). A pull or a twist also needs the
  container *held by the other hand*: a standing canister comes up with its pull-off
  lid, and a standing bottle turns with its cap (table friction is lower than the
  lid's). A flick does not: the table holds a standing bottle against a downward thumb.
  A lid or cap that came off is in the right hand until its gripper opens.
* **Pour**: a held, open, full container tilted by at least POUR_ANGLE empties; into a
  receiver if its mouth is above the receiver's rim and within the receiver's radius
  less POUR_MARGIN of its axis, else onto the table (spilled). The sub-task is the
  container's pour (peppers and salt into the bowl, juice into the glass; the cups in
  the order A→B, B→A, A→B).
* **Egg**: the left gripper closing while the right holds the egg with the end
  effectors within MEET_DISTANCE takes the other half; the halves split once the end
  effectors are CRACK_PULL further apart than that, and the contents fall where the egg
  is then: within the bowl's radius less POUR_MARGIN, above its rim, or beside it.
* **Bowl, two palms**: the trash bin's friction grip (:class:`~.world.PalmGrip`,
  CONTACT_TOL, SQUEEZE_TOL, SLIP_TOL_BOWL); placed when the grip ends with the bowl's
  bottom within PLACE_HEIGHT_TOL of the left table and its centre within PLACE_TOL of
  the target, otherwise it falls.
* **Bowl, one hand**: gripped by the rim, a full bowl spills if it tilts more than
  SPILL_TILT during the carry; the same placement rule.
* **Plate**: the right gripper takes the rack's top plate (a plate under another cannot
  be gripped); the left gripper closing while the right holds a plate with the end
  effectors within PASS_DISTANCE takes it (as in ``plates``); it is set when the gripper
  of the hand holding it alone opens within SET_TOL of its setting point, and falls
  otherwise.

Success: s of 15 binary sub-tasks; time: when the fifteenth succeeded (t_max when not
all did). ``metrics`` lists the sub-tasks done and, for the others, the last reason the
rules gave (or that the strategy did not attempt it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.geometry import axis_angle_to_matrix, rotation_angle
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.operators.closed_loop_operator import (
    Carry,
    Grip,
    Hold,
    Move,
    Program,
    Reach,
    WaitUntil,
)
from qp_bimanual.scenarios.base import Scenario, ScenarioOutcome
from qp_bimanual.scenarios.world import (
    Box,
    PalmGrip,
    pose,
    tilt_angle,
    top_centre,
)

SUBTASKS: tuple[str, ...] = (
    "egg_1", "egg_2", "open_peppers", "pour_peppers", "open_salt", "pour_salt",
    "mix_1", "mix_2", "mix_3", "move_bowl", "open_juice", "pour_juice",
    "plate_1", "plate_2", "plate_3",
)  # fmt: skip

TABLE_TOP = 0.90  # [m] every table
BOWL = (0.44, 0.0)  # [m] (x, y) on the front table
BOWL_SIZE = (0.18, 0.18, 0.08)  # [m]
BOWL_TARGET = (0.38, 0.33)  # [m] (x, y) on the left table
EGGS = ((0.40, -0.26), (0.50, -0.26))  # [m]
EGG_SIZE = (0.05, 0.05, 0.06)  # [m]
CONTAINERS = {  # name: ((x, y) on the front table [m], size [m], lid action, colour)
    "peppers": ((0.38, 0.19), (0.08, 0.08, 0.12), "pull", 0x3F9F3F),
    "salt": ((0.48, 0.19), (0.07, 0.07, 0.16), "flick", 0x3F6FBF),
    "juice": ((0.58, 0.19), (0.08, 0.08, 0.18), "twist", 0xE08020),
}
CUPS = {"A": (0.60, 0.07), "B": (0.60, -0.07)}  # [m] A holds the "egg yolks"
CUP_SIZE = (0.07, 0.07, 0.08)  # [m]
GLASS = (0.40, -0.14)  # [m] the juice glass
GLASS_SIZE = (0.07, 0.07, 0.10)  # [m]
RACK = (0.46, -0.42)  # [m] the drying rack's plate stack (right table)
PLATE_SIZE = (0.22, 0.22, 0.015)  # [m]
PLATES = 3
SETTING = (0.44, 0.46, 0.97)  # [m] where the holding end effector sets a plate down
PLATE_PITCH = 0.016  # [m] each set plate raises the next setting

WORK_POINT = (0.40, 0.06, 1.05)  # [m] the left end effector holding a container up
CRACK_POINT = (0.44, 0.0, 1.12)  # [m] where the hands meet on an egg (over the bowl)
HANDOVER_POINT = (0.42, -0.02, 1.08)  # [m] where the hands pass a plate (as in plates)
CUP_POUR_POSE = {Side.LEFT: (0.46, 0.13, 1.04), Side.RIGHT: (0.46, -0.13, 1.00)}  # [m]
ASIDE = (0.56, -0.06, 0.96)  # [m] where the right hand puts a lid down

PALM_GAP = 0.015  # [m] palm centre outside an object's side when gripping it
# [m] the right palm gripping the bowl's rim (one-handed): outside its right side, 1 cm
# below the rim
BOWL_RIM_GRIP = np.array([0.0, -(0.5 * BOWL_SIZE[1] + PALM_GAP), 0.5 * BOWL_SIZE[2] - 0.01])
LID_REACH = np.array([0.0, -0.07, 0.0])  # [m, world] right palm centre from the lid
PULL_APART = 0.07  # [m] how far each hand pulls an egg's half away
POUR_TURN = 1.5  # [rad] the operator's wrist tilt for a pour
FLICK_TURN = 1.1  # [rad] the operator's wrist turn for a flick or a twist
LIFT = 0.10  # [m]
ARM_DOWN = np.array([-0.15, 0.12, -0.30])  # [m, tracking] the idle hand lowered from rest
ATTEMPTS = 3  # tries per grasp, lid action or press

GRIP_TOL = 0.025  # [m]
LID_TOL = 0.025  # [m]
SLIP_TOL = 0.008  # [m] as open_bottle
PULL_RISE = 0.04  # [m]
TURN_ANGLE = math.radians(50.0)  # [rad] as open_bottle's flick
TWISTS = 3
POUR_ANGLE = math.radians(70.0)  # [rad] a dry or liquid content runs out past this
POUR_MARGIN = 0.01  # [m] the stream's spread
MEET_DISTANCE = 0.10  # [m]
CRACK_PULL = 0.03  # [m] an egg held by both hands splits once they are this much further apart
PASS_DISTANCE = 0.12  # [m] as plates
SET_TOL = 0.04  # [m] as plates' rack
CONTACT_TOL, SQUEEZE_TOL, SLIP_TOL_BOWL = 0.03, 0.012, 0.015  # [m] as trash_bin
PLACE_TOL, PLACE_HEIGHT_TOL = 0.06, 0.03  # [m] as trash_bin
SPILL_TILT = math.radians(15.0)  # [rad]
SET_DROP = 0.08  # [m] an object let go at most this high above a table lands on it
OUT = {Side.LEFT: 1.0, Side.RIGHT: -1.0}  # each hand works from its own side (world y)

POURS = {"peppers": ("bowl", "pour_peppers"), "salt": ("bowl", "pour_salt"),
         "juice": ("glass", "pour_juice")}  # fmt: skip
MIXES = (("cup_A", "cup_B"), ("cup_B", "cup_A"), ("cup_A", "cup_B"))  # mix_1, 2, 3
RECEIVERS = ("bowl", "glass", "cup_A", "cup_B")


@dataclass
class _Item:
    """A movable object: who holds it (and where), whether it is open and full."""

    box: Box
    holders: frozenset[Side] = frozenset()
    T_ee_box: np.ndarray = field(default_factory=lambda: np.eye(4))
    is_open: bool = True
    full: bool = False
    max_tilt: float = 0.0  # [rad] while held
    gone: bool = False  # used up: an egg split, a plate set or fallen
    grip_side: Side | None = None  # the hand it follows

    @property
    def radius(self) -> float:
        return 0.5 * self.box.size[0]


@dataclass
class _LidAction:
    """A lid action in progress: the container, the right end effector at the contact
    (T0), the container's centre then (c0) [m], its largest motion since [m], whether
    the lid is gripped (a pull or a twist; else a thumb on a flip-top) and whether this
    contact already did its part."""

    name: str
    T0: np.ndarray
    c0: np.ndarray
    gripped: bool
    slip: float = 0.0
    done: bool = False


class Breakfast(Scenario):
    """The breakfast task (the module docstring has the sub-tasks and rules)."""

    name = "breakfast"
    s_max = len(SUBTASKS)
    t_max = 600.0  # [s] the paper's ten minutes

    # -- world ------------------------------------------------------------------------
    def setup(self) -> None:
        wood = 0xB08850
        self.objects = [
            Box("front_table", (0.45, 0.48, 0.04), pose(0.55, 0.0, TABLE_TOP - 0.02), wood),
            Box("left_table", (0.50, 0.30, 0.04), pose(0.40, 0.40, TABLE_TOP - 0.02), wood),
            Box("right_table", (0.36, 0.24, 0.04), pose(0.48, -0.42, TABLE_TOP - 0.02), wood),
            Box("rack", (0.26, 0.26, 0.02), pose(*RACK, TABLE_TOP + 0.01), 0x707070),
        ]
        self.items: dict[str, _Item] = {}
        self._add("bowl", BOWL_SIZE, BOWL, 0xE8E0D0)
        for k, xy in enumerate(EGGS, start=1):
            self._add(f"egg_{k}", EGG_SIZE, xy, 0xF2E6C8)
        self.lids: dict[str, Box] = {}
        for name, (xy, size, _, colour) in CONTAINERS.items():
            self._add(name, size, xy, colour, is_open=False, full=True)
            self.lids[name] = Box(f"{name}_lid", (size[0] + 0.005, size[1] + 0.005, 0.02))
            self.objects.append(self.lids[name])
        for name, xy in CUPS.items():
            self._add(f"cup_{name}", CUP_SIZE, xy, 0xC84A3A, full=name == "A")
        self._add("glass", GLASS_SIZE, GLASS, 0xA0C8E0)
        for k in range(PLATES):  # the top plate first
            z = TABLE_TOP + 0.03 + PLATE_PITCH * (PLATES - 1 - k)
            self._add(f"plate_{k + 1}", PLATE_SIZE, RACK, 0xF0F0E8, z=z)
        self.lid_state = dict.fromkeys(CONTAINERS, "on")  # on | open | in_hand | aside
        self.twists = dict.fromkeys(CONTAINERS, 0)
        self.bowl_grip = PalmGrip(self.items["bowl"].box, CONTACT_TOL, SQUEEZE_TOL, SLIP_TOL_BOWL)
        self.done: dict[str, float] = {}  # sub-task → time [s]
        self.why: dict[str, str] = {}  # sub-task → the last reason it did not succeed
        self._contact: _LidAction | None = None
        self._lid_in_hand = np.eye(4)
        self._bowl_state = "resting"  # resting | carried | released
        self.plates_set = 0
        self.one_armed = Side.LEFT not in self.arms
        self._place_lids()

    def _add(self, name: str, size, xy, color: int, z: float | None = None, **state) -> None:
        z = TABLE_TOP + size[2] / 2 if z is None else z
        item = _Item(Box(name, size, pose(xy[0], xy[1], z), color), **state)
        self.items[name] = item
        self.objects.append(item.box)

    def observation(self) -> dict[str, object]:
        items = self.items.items()
        return {
            "holders": {name: item.holders for name, item in items},
            "full": {name: item.full for name, item in items},
            "open": {name: item.is_open for name, item in items},
            "gone": {name: item.gone for name, item in items},
            "top": {name: top_centre(item.box) for name, item in items},
            "lid": dict(self.lid_state),
            "twists": dict(self.twists),
            "bowl": self._bowl_state,
            "done": frozenset(self.done),
        }

    def reach_points(self) -> list[tuple[str, Side, np.ndarray]]:
        points = [("egg", Side.RIGHT, self.items[f"egg_{k}"].box.centre) for k in (1, 2)]
        points += [("take", Side.LEFT, self._grip_point(self.items[n], Side.LEFT))
                   for n in CONTAINERS]  # fmt: skip
        points += [("plate", Side.RIGHT, self._grip_point(self.items["plate_1"], Side.RIGHT))]
        points += [("set_plate", Side.LEFT, np.array(SETTING))]
        return points + [("lid", Side.RIGHT, np.array(WORK_POINT) + LID_REACH)]

    @staticmethod
    def _grip_point(item: _Item, side: Side) -> np.ndarray:
        """Where ``side``'s palm grips ``item``: beside it, towards the hand (an egg:
        in the palm; a plate: its near rim)."""
        if item.box.name.startswith("egg"):
            return item.box.centre.copy()
        if item.box.name.startswith("plate"):  # the near rim
            return item.box.centre - [0.5 * item.box.size[0], 0.0, 0.0]
        return item.box.centre + [0.0, OUT[side] * (item.radius + PALM_GAP), 0.0]

    # -- the operator's program -------------------------------------------------------
    def program(self) -> Program:
        yield Hold(1.0)
        if self.one_armed:  # the free hand hangs by the side, out of the working hand's way
            down = self.operator.start_position[Side.LEFT] + ARM_DOWN
            yield Move({Side.LEFT: down}, kind="arm_down")
        for k in (1, 2):
            yield from self._egg(k)
        for name in CONTAINERS:
            yield from self._open_and_pour(name)
            if name == "salt":
                yield from self._mix()
                yield from self._move_bowl()
        for k in range(1, PLATES + 1):
            yield from self._plate(k)
        yield Hold(0.5)

    def _seen(self) -> dict:
        return self.operator.seen_state()

    def _rest(self, *sides: Side) -> Program:
        """The hands (default: the controlled ones) back to the rest pose."""
        rest = self.operator.rest
        yield Move({s: rest[s] for s in sides or self.arms}, kind="rest")

    def _take(self, side: Side, name: str, seek: bool = True, grip: np.ndarray | None = None):
        """Reach (fast, ``<side>_hand_seeking``) above the item, go down, close the
        gripper; retried from above while it sees the grasp miss. Returns whether it
        sees the item held."""
        grip = self._grip_point(self.items[name], side) if grip is None else grip
        above = grip + [0.0, 0.0, 0.06]
        for attempt in range(ATTEMPTS):
            if self._seen()["gone"][name] or self._seen()["holders"][name]:
                break
            if attempt == 0:
                label, speed = (f"{side.label}_hand_seeking", "reach") if seek else (
                    "null", "transition")  # fmt: skip
                yield Reach({side: above}, label=label, kind="seek", speed=speed,
                            tol=0.5 * GRIP_TOL)  # fmt: skip
            yield Reach({side: grip}, kind="reach_object", tol=0.5 * GRIP_TOL)
            yield Grip((side,), closed=True)
            held = yield WaitUntil(lambda seen: side in seen["holders"][name])
            if held:
                return True
            yield Grip((side,), closed=False)
            yield Reach({side: above}, kind="back_off", tol=0.5 * GRIP_TOL)
        return False

    def _put_down(self, side: Side, at: np.ndarray, label: str = "null") -> Program:
        """Lower what the hand holds to ``at`` (the end effector's target), open the
        gripper and rise."""
        yield Reach({side: at + [0.0, 0.0, 0.03]}, label=label, kind="carry_object", tol=0.02)
        yield Reach({side: at}, label=label, kind="put_down", tol=0.5 * SET_TOL)
        yield Grip((side,), closed=False, label=label)
        yield Reach({side: at + [0.0, 0.0, 0.06]}, kind="let_go", tol=0.03)

    def _meet(self, point: np.ndarray) -> Program:
        """The hands come together fast about ``point``, by feel, to the person's own
        contact distance (``self_handover``)."""
        op = self.operator
        centre = 0.5 * sum(op.belief.hand_for(point, side) for side in SIDES)
        half = np.array([0.0, 0.5 * op.person.contact_distance_m, 0.0])
        targets = {Side.RIGHT: centre - half, Side.LEFT: centre + half}
        yield Move(targets, label="self_handover", kind="hands_meet", speed="reach")

    def _left_takes(self, name: str) -> Program:
        """The left gripper closes on what the right holds; retried once if it sees it
        did not take. Returns whether it sees it taken."""
        for _ in range(2):
            yield Grip((Side.LEFT,), closed=True, label="self_handover")
            taken = yield WaitUntil(
                lambda seen: Side.LEFT in seen["holders"][name], label="self_handover"
            )
            if taken:
                return True
            yield Grip((Side.LEFT,), closed=False, label="self_handover")
        return False

    def _pour(self, side: Side, name: str, receiver: str, label: str = "null") -> Program:
        """Bring the held item over the receiver (as seen), tilt its mouth over it, hold
        it there, come back upright."""
        seen_hands = self.operator.seen_hands()
        back = seen_hands[side].copy()
        rim = np.asarray(self._seen()["top"][receiver])
        height = 0.05 if receiver == "bowl" else 0.03
        target, turn = self._pour_pose(side, name, rim + [0.0, 0.0, height])
        # over there upright first, then tilt in place: the contents run out only past
        # POUR_ANGLE, with the mouth already over the receiver
        yield Reach({side: target}, label=label, kind="to_pour", tol=0.015)
        yield Reach({side: target}, label=label, kind="pour", turn=turn, tol=0.015)
        yield Hold(0.6, label=label, kind="pouring")
        untilt = {s: -v for s, v in turn.items()}
        yield Reach({side: back}, label=label, kind="upright", turn=untilt, tol=0.03)

    def _pour_pose(self, side: Side, name: str, mouth: np.ndarray) -> tuple[np.ndarray, dict]:
        """The end-effector target and world wrist turn that put the held item's mouth at
        ``mouth`` [m], tilted by POUR_TURN about world x, mouth away from the hand."""
        item = self.items[name]
        top_from_ee = np.array([0.0, 0.0, 0.5 * item.box.size[2]]) - (
            self._grip_point(item, side) - item.box.centre
        )
        sign = 1.0 if top_from_ee[1] < 0.0 else -1.0  # the mouth tips away from the hand
        R = axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), sign * POUR_TURN)
        return mouth - R @ top_from_ee, {side: np.array([sign * POUR_TURN, 0.0, 0.0])}

    # -- the sub-tasks ----------------------------------------------------------------
    def _egg(self, k: int) -> Program:
        name = f"egg_{k}"
        if self.one_armed:
            self.why[name] = "not attempted: one hand cannot pull a prop egg's halves apart"
            return
        if not (yield from self._take(Side.RIGHT, name)):
            yield from self._rest()
            return
        crack = np.array(CRACK_POINT)
        yield Reach({Side.RIGHT: crack + [0.0, -0.10, 0.0]}, kind="over_bowl", tol=0.03)
        yield from self._meet(crack)
        if (yield from self._left_takes(name)):
            # pulling the halves apart ends the self-handover (docs/classifier/labelling.md);
            # the person pulls further until they see the egg open
            apart = np.array([0.0, PULL_APART, 0.0])
            for _ in range(ATTEMPTS):
                hands = self.operator.planned_position()
                yield Move({Side.RIGHT: hands[Side.RIGHT] - apart,
                            Side.LEFT: hands[Side.LEFT] + apart},
                           label="self_handover", kind="crack_open")  # fmt: skip
                if (yield WaitUntil(lambda seen: seen["gone"][name], timeout=0.5)):
                    break
        yield Grip(SIDES, closed=False)
        yield from self._rest()

    def _open_and_pour(self, name: str) -> Program:
        action = CONTAINERS[name][2]
        receiver, pouring = POURS[name]
        if self.one_armed:
            yield from self._lid_action(name, action, label="null")
            if self._seen()["open"][name] and (yield from self._take(Side.RIGHT, name)):
                grip = self._grip_point(self.items[name], Side.RIGHT)
                yield Reach({Side.RIGHT: grip + [0.0, 0.0, LIFT]}, kind="lift", tol=0.03)
                yield from self._pour(Side.RIGHT, name, receiver)
                yield from self._put_down(Side.RIGHT, grip)
            elif not self._seen()["open"][name]:
                self.why.setdefault(pouring, f"not attempted: the {name} was not opened")
            yield from self._rest()
            return
        grip = self._grip_point(self.items[name], Side.LEFT)
        if not (yield from self._take(Side.LEFT, name)):
            yield from self._rest()
            return
        yield Reach({Side.LEFT: grip + [0.0, 0.0, 0.05]}, kind="lift", tol=0.03)
        yield Reach({Side.LEFT: np.array(WORK_POINT)}, kind="bring_up", tol=0.02)
        yield from self._lid_action(name, action, label="left_hand_fixed")
        yield from self._rest(Side.RIGHT)
        if self._seen()["open"][name]:
            yield from self._pour(Side.LEFT, name, receiver)
        yield from self._put_down(Side.LEFT, grip)
        yield from self._rest(Side.LEFT)

    def _lid_action(self, name: str, action: str, label: str) -> Program:
        """The right hand works the lid until it sees it open (ATTEMPTS tries, TWISTS
        more for a cap): a flick with the thumb, or a pull or twists with the gripper;
        a lid that came off is put aside."""
        lid = np.asarray(self._seen()["top"][name]) + LID_REACH
        above = lid + [0.0, -0.03, 0.04]
        # the approach and putting the lid aside are transitions, null; ``label`` covers
        # the lid work itself (docs/classifier/labelling.md)
        yield Reach({Side.RIGHT: above}, kind="lid_approach", tol=0.02)
        turn = np.array([0.0, 0.0, -FLICK_TURN]) if action == "twist" else [0.0, FLICK_TURN, 0.0]
        turn = np.asarray(turn)
        tries = ATTEMPTS + (TWISTS if action == "twist" else 0)
        for _ in range(tries):
            if self._seen()["lid"][name] != "on":
                break
            lid = np.asarray(self._seen()["top"][name]) + LID_REACH
            yield Reach({Side.RIGHT: lid}, label=label, kind="lid_contact", tol=0.5 * LID_TOL)
            if action == "flick":
                yield Reach({Side.RIGHT: lid}, label=label, kind="flick",
                            turn={Side.RIGHT: turn}, tol=LID_TOL)  # fmt: skip
                yield Reach({Side.RIGHT: above}, label=label, kind="lid_off",
                            turn={Side.RIGHT: -turn}, tol=0.02)  # fmt: skip
                yield WaitUntil(lambda seen: seen["lid"][name] != "on", label=label)
                continue
            yield Grip((Side.RIGHT,), closed=True, label=label)
            if action == "pull":
                yield Reach({Side.RIGHT: lid + [0.0, 0.0, 0.08]}, label=label,
                            kind="pull_lid", tol=0.03)  # fmt: skip
            else:
                yield Reach({Side.RIGHT: lid}, label=label, kind="twist",
                            turn={Side.RIGHT: turn}, tol=LID_TOL)  # fmt: skip
            off = yield WaitUntil(lambda seen: seen["lid"][name] == "in_hand", label=label,
                                  timeout=0.5)  # fmt: skip
            if off:
                break
            yield Grip((Side.RIGHT,), closed=False, label=label)
            back = {Side.RIGHT: -turn} if action == "twist" else None
            yield Reach({Side.RIGHT: above}, label=label, kind="lid_off", turn=back, tol=0.02)
        if self._seen()["lid"][name] == "in_hand":  # put the lid (or cap) aside
            yield Reach({Side.RIGHT: np.array(ASIDE)}, kind="lid_aside", tol=0.03)
            yield Grip((Side.RIGHT,), closed=False)

    def _mix(self) -> Program:
        if self.one_armed:  # the cups stand; the right hand pours one into the other
            for src, dst in MIXES:
                if not (yield from self._take(Side.RIGHT, src)):
                    continue
                grip = self._grip_point(self.items[src], Side.RIGHT)
                yield Reach({Side.RIGHT: grip + [0.0, 0.0, LIFT]}, kind="lift", tol=0.03)
                yield from self._pour(Side.RIGHT, src, dst)
                yield from self._put_down(Side.RIGHT, grip)
            yield from self._rest()
            return
        grips, held = {}, {}
        for side in SIDES:
            cup = _cup_name(side)
            grips[side] = self._grip_point(self.items[cup], side)
            held[side] = yield from self._take(side, cup, seek=False)
            if held[side]:
                yield Reach({side: np.array(CUP_POUR_POSE[side])}, kind="lift_cup", tol=0.02)
        if all(held.values()):
            for pourer in (Side.LEFT, Side.RIGHT, Side.LEFT):  # mix_1, 2, 3
                receiver = pourer.other
                yield from self._pour(pourer, _cup_name(pourer), _cup_name(receiver),
                                      label=f"{receiver.label}_hand_fixed")  # fmt: skip
        for side in SIDES:
            if held[side]:
                yield from self._put_down(side, grips[side])
        yield from self._rest()

    def _move_bowl(self) -> Program:
        bowl = self.items["bowl"].box
        centre = bowl.centre.copy()
        target = np.array([*BOWL_TARGET, centre[2]])
        lift = np.array([0.0, 0.0, LIFT])
        if self.one_armed:
            rim = centre + BOWL_RIM_GRIP
            if (yield from self._take(Side.RIGHT, "bowl", grip=rim)):
                for step in (rim + lift, rim + lift + (target - centre), rim + (target - centre)):
                    yield Reach({Side.RIGHT: step}, kind="carry_bowl", speed="carry", tol=0.02)
                yield Grip((Side.RIGHT,), closed=False)
                yield Reach({Side.RIGHT: rim + (target - centre) + [0.0, -0.05, 0.05]},
                            kind="let_go", tol=0.03)  # fmt: skip
            yield from self._rest()
            return
        w = 0.5 * BOWL_SIZE[1]
        y_hat = np.array([0.0, 1.0, 0.0])
        yield Reach({s: centre + OUT[s] * (w + 0.06) * y_hat for s in SIDES}, kind="approach",
                    tol=0.02)  # fmt: skip
        for attempt in range(ATTEMPTS):  # press the palms on, harder each time
            press = (w - 0.01 * (attempt + 1)) * y_hat
            yield Reach({s: centre + OUT[s] * press for s in SIDES}, kind="grasp",
                        tol=0.5 * CONTACT_TOL)  # fmt: skip
            if (yield WaitUntil(lambda seen: seen["bowl"] == "carried", timeout=0.5)):
                yield Carry(centre + lift)
                yield Carry(target + lift, tol=0.5 * PLACE_TOL)
                yield Carry(target, tol=0.5 * PLACE_HEIGHT_TOL)
                break
        apart = 0.05 * self.operator.belief.hand_delta(y_hat)
        hands = self.operator.planned_position()
        yield Move({s: hands[s] + OUT[s] * apart for s in SIDES}, kind="release")
        yield from self._rest()

    def _plate(self, k: int) -> Program:
        name = f"plate_{k}"
        setting = np.array(SETTING) + [0.0, 0.0, PLATE_PITCH * (k - 1)]
        if not (yield from self._take(Side.RIGHT, name)):
            yield from self._rest()
            return
        meet = np.array(HANDOVER_POINT)
        yield Reach({Side.RIGHT: meet + [0.0, -0.12, 0.0]}, kind="bring_back", tol=0.03)
        if self.one_armed:
            yield from self._put_down(Side.RIGHT, setting)
            yield from self._rest()
            return
        yield from self._meet(meet)
        taken = yield from self._left_takes(name)
        yield Grip((Side.RIGHT,), closed=False, label="self_handover")
        if taken:
            apart = {Side.LEFT: setting + [0.0, 0.0, 0.03], Side.RIGHT: meet + [0.0, -0.15, -0.02]}
            yield Reach(apart, label="self_handover", kind="let_go", tol=0.03)
            yield from self._put_down(Side.LEFT, setting)
        yield from self._rest()

    # -- rules --------------------------------------------------------------------------
    def _succeed(self, subtask: str, t: float) -> None:
        if subtask not in self.done:
            self.done[subtask] = t
            self.why.pop(subtask, None)

    def _fail(self, subtask: str, why: str) -> None:
        if subtask not in self.done:
            self.why[subtask] = why

    def rules(self, command: Command) -> None:
        T_ee, t = command.T_world_ee, command.t
        self._carry_bowl(T_ee, t)
        self._egg_split(T_ee, t)
        self._lid_work(T_ee, t)
        for item in self.items.values():
            if item.grip_side is not None:
                item.box.T_world_box = T_ee[item.grip_side] @ item.T_ee_box
                item.max_tilt = max(item.max_tilt, tilt_angle(item.box.T_world_box))
        self._pours(t)
        for name, state in self.lid_state.items():
            if state == "in_hand":
                self.lids[name].T_world_box = T_ee[Side.RIGHT] @ self._lid_in_hand
        self._place_lids()

    def _hold(self, item: _Item, side: Side, T_ee: np.ndarray) -> None:
        item.holders, item.grip_side = item.holders | {side}, side
        item.max_tilt = 0.0 if len(item.holders) == 1 else item.max_tilt
        item.T_ee_box = np.linalg.inv(T_ee[side]) @ item.box.T_world_box

    def gripper_closed(self, side: Side, command: Command) -> None:
        T_ee = command.T_world_ee
        p = T_ee[side, :3, 3]
        if side == Side.LEFT:  # taking what the right hand holds (an egg, a plate)
            for name, item in self.items.items():
                if item.holders == {Side.RIGHT} and name.startswith(("egg", "plate")):
                    gap = float(np.linalg.norm(p - T_ee[Side.RIGHT, :3, 3]))
                    limit = MEET_DISTANCE if name.startswith("egg") else PASS_DISTANCE
                    if gap <= limit:
                        self._hold(item, Side.LEFT, T_ee)
                    else:
                        self._fail(name, f"the hands were {1e3 * gap:.0f} mm apart")
                    return
        if side == Side.RIGHT:  # gripping a lid or cap
            for name, (_, _, action, _) in CONTAINERS.items():
                lid = top_centre(self.items[name].box) + LID_REACH
                gripped = self.lid_state[name] == "on" and np.linalg.norm(p - lid) <= LID_TOL
                if action != "flick" and gripped:
                    self._contact = _LidAction(
                        name, T_ee[Side.RIGHT].copy(), self.items[name].box.centre.copy(), True
                    )
                    return
        free = [(n, i) for n, i in self.items.items() if not i.holders and not i.gone]
        # only the rack's top plate can be taken: a gripper cannot close on one under it
        racked = [i for _, i in free if _in_rack(i)]
        top = max((i.box.centre[2] for i in racked), default=math.inf)
        free = [(n, i) for n, i in free if not (_in_rack(i) and i.box.centre[2] < top)]
        if not free:
            return

        def miss(entry) -> float:
            name, item = entry
            point = self._grip_point(item, side)
            if name == "bowl":
                point = item.box.centre + BOWL_RIM_GRIP
            return float(np.linalg.norm(p - point))

        name, item = min(free, key=miss)
        if miss((name, item)) <= GRIP_TOL and name != "glass":
            self._hold(item, side, T_ee)
        else:
            self._fail(_subtask_of(name), f"{side.label} grip missed {name} by "
                       f"{1e3 * miss((name, item)):.0f} mm")  # fmt: skip

    def gripper_opened(self, side: Side, command: Command) -> None:
        T_ee, t = command.T_world_ee, command.t
        if side == Side.RIGHT and self._contact is not None and self._contact.gripped:
            self._contact = None  # a lid grip let go
        for name, state in self.lid_state.items():
            if side == Side.RIGHT and state == "in_hand":
                self.lid_state[name] = "aside"
                self.lids[name].T_world_box = pose(*T_ee[Side.RIGHT, :2, 3], TABLE_TOP + 0.01)
        for name, item in self.items.items():
            if side not in item.holders:
                continue
            item.holders = item.holders - {side}
            if item.holders:  # the other hand holds it now
                (other,) = item.holders
                item.grip_side = other
                item.T_ee_box = np.linalg.inv(T_ee[other]) @ item.box.T_world_box
                continue
            item.grip_side = None
            self._released(name, item, side, T_ee, t)

    def _released(self, name: str, item: _Item, side: Side, T_ee: np.ndarray, t: float) -> None:
        if name.startswith("egg"):
            item.gone = True
            item.box.T_world_box[2, 3] = EGG_SIZE[2] / 2  # dropped on the floor
            self._fail(name, "the egg was let go before the hands split it")
            return
        if name.startswith("plate"):
            setting = np.array(SETTING) + [0.0, 0.0, PLATE_PITCH * self.plates_set]
            miss = float(np.linalg.norm(T_ee[side, :3, 3] - setting))
            item.gone = True
            if miss <= SET_TOL:
                self.plates_set += 1
                self._succeed(name, t)
                item.box.T_world_box = pose(*(setting - [0.0, 0.0, 0.03]))
            else:
                self._fail(name, f"set {1e3 * miss:.0f} mm from its place")
                item.box.T_world_box[2, 3] = PLATE_SIZE[2] / 2
            return
        if name == "bowl":
            # a full bowl carried by its rim spills if it tilted too far
            spilled = item.max_tilt > SPILL_TILT
            self._place_bowl(t, "let go", f"spilled: tilted {math.degrees(item.max_tilt):.0f} deg"
                             if spilled else None)  # fmt: skip
            return
        _settle(item)

    def _egg_split(self, T_ee: np.ndarray, t: float) -> None:
        for name, item in self.items.items():
            if not name.startswith("egg") or item.holders != frozenset(SIDES):
                continue
            gap = float(np.linalg.norm(T_ee[Side.LEFT, :3, 3] - T_ee[Side.RIGHT, :3, 3]))
            if gap < MEET_DISTANCE + CRACK_PULL:
                continue
            item.holders, item.grip_side, item.gone = frozenset(), None, True
            split = 0.5 * (T_ee[Side.LEFT, :3, 3] + T_ee[Side.RIGHT, :3, 3])
            bowl = self.items["bowl"].box
            off = float(np.linalg.norm(split[:2] - bowl.centre[:2]))
            if off <= 0.5 * BOWL_SIZE[0] - POUR_MARGIN and split[2] > top_centre(bowl)[2]:
                self._succeed(name, t)
                item.box.T_world_box = pose(*bowl.centre[:2], TABLE_TOP + 0.03)  # in the bowl
            else:
                self._fail(name, f"egg opened {1e3 * off:.0f} mm from the bowl's centre")
                item.box.T_world_box = pose(*split[:2], TABLE_TOP + EGG_SIZE[2] / 2)

    def _lid_work(self, T_ee: np.ndarray, t: float) -> None:
        """Flicks (thumb contact) and pulls / twists (a gripped lid) in progress."""
        p, R = T_ee[Side.RIGHT, :3, 3], T_ee[Side.RIGHT, :3, :3]
        if self._contact is None:  # a new thumb contact on a flip-top
            for name, (_, _, action, _) in CONTAINERS.items():
                lid = top_centre(self.items[name].box) + LID_REACH
                touching = self.lid_state[name] == "on" and np.linalg.norm(p - lid) <= LID_TOL
                if action == "flick" and touching:
                    self._contact = _LidAction(
                        name, T_ee[Side.RIGHT].copy(), self.items[name].box.centre.copy(), False
                    )
            return
        contact = self._contact
        item = self.items[contact.name]
        action = CONTAINERS[contact.name][2]
        lid = top_centre(item.box) + LID_REACH
        if not contact.gripped and np.linalg.norm(p - lid) > LID_TOL:
            self._contact = None  # the thumb left the lid
            return
        if contact.done:
            return  # this contact already did its part
        contact.slip = max(contact.slip, float(np.linalg.norm(item.box.centre - contact.c0)))
        subtask = f"open_{contact.name}"
        turned = rotation_angle(contact.T0[:3, :3].T @ R)
        if contact.slip > SLIP_TOL:
            self._fail(subtask, f"the {contact.name} moved {1e3 * contact.slip:.0f} mm")
            contact.done = True
        elif action == "flick" and turned >= TURN_ANGLE:
            self.lid_state[contact.name], item.is_open = "open", True
            self._succeed(subtask, t)
            contact.done = True
        elif action == "pull" and p[2] - contact.T0[2, 3] >= PULL_RISE:
            contact.done = True
            if Side.LEFT not in item.holders:
                self._fail(subtask, "the standing canister came up with its lid")
            else:
                self._lid_off(contact.name, T_ee, t)
        elif action == "twist" and turned >= TURN_ANGLE:
            contact.done = True
            if Side.LEFT not in item.holders:
                self._fail(subtask, "the standing bottle turned with its cap")
                return
            self.twists[contact.name] += 1
            if self.twists[contact.name] >= TWISTS:
                self._lid_off(contact.name, T_ee, t)
            else:
                self._fail(subtask, f"{self.twists[contact.name]} of {TWISTS} twists")

    def _lid_off(self, name: str, T_ee: np.ndarray, t: float) -> None:
        self.lid_state[name], self.items[name].is_open = "in_hand", True
        self._lid_in_hand = np.linalg.inv(T_ee[Side.RIGHT]) @ self.lids[name].T_world_box
        self._succeed(f"open_{name}", t)

    def _pours(self, t: float) -> None:
        """A held, open, full container tilted past POUR_ANGLE empties: into the
        receiver under its mouth, or onto the table."""
        for name, item in self.items.items():
            if not (item.holders and item.is_open and item.full):
                continue
            if name in RECEIVERS[:2] or tilt_angle(item.box.T_world_box) < POUR_ANGLE:
                continue
            mouth = top_centre(item.box)
            item.full = False
            into, highest = None, -math.inf  # the stream falls into the first rim it meets
            for receiver in RECEIVERS:
                recv = self.items[receiver]
                rim = top_centre(recv.box)
                off = float(np.linalg.norm(mouth[:2] - rim[:2]))
                under = off <= recv.radius - POUR_MARGIN and highest < rim[2] <= mouth[2]
                if receiver != name and under:
                    into, highest = receiver, rim[2]
            if into is not None:
                self.items[into].full = True
            subtask = self._pour_subtask(name, into)
            if subtask is None:
                continue
            if into is not None and self._pour_target(name) == into:
                self._succeed(subtask, t)
            else:
                self._fail(subtask, f"poured {name} {'into the ' + into if into else 'beside'}")

    def _pour_target(self, name: str) -> str | None:
        if name in POURS:
            return POURS[name][0]
        k = sum(f"mix_{j}" in self.done for j in (1, 2, 3))
        return MIXES[k][1] if k < 3 and MIXES[k][0] == name else None

    def _pour_subtask(self, name: str, into: str | None) -> str | None:
        if name in POURS:
            return POURS[name][1]
        k = sum(f"mix_{j}" in self.done for j in (1, 2, 3))
        return f"mix_{k + 1}" if k < 3 else None

    def _carry_bowl(self, T_ee: np.ndarray, t: float) -> None:
        bowl = self.items["bowl"]
        if bowl.grip_side is not None or bowl.gone:
            return  # one-handed (gripped by the rim), or already placed
        if self._bowl_state == "resting" and self.bowl_grip.take(T_ee):
            self._bowl_state = "carried"
        elif self._bowl_state == "carried" and not self.bowl_grip.carry(T_ee):
            self._bowl_state = "released"
            self._place_bowl(t, f"slipped {1e3 * self.bowl_grip.max_slip:.0f} mm")

    def _place_bowl(self, t: float, how: str, spilled: str | None = None) -> None:
        bowl = self.items["bowl"]
        box = bowl.box
        bottom = box.centre[2] - 0.5 * BOWL_SIZE[2]
        error = float(np.linalg.norm(box.centre[:2] - np.array(BOWL_TARGET)))
        on_table = abs(bottom - TABLE_TOP) <= PLACE_HEIGHT_TOL
        _settle(bowl)
        if spilled is not None:
            self._fail("move_bowl", spilled)
        elif on_table and error <= PLACE_TOL:
            self._succeed("move_bowl", t)
            bowl.gone = True  # placed: not taken again
        else:
            where = f"{1e3 * error:.0f} mm from the target" if on_table else "in the air"
            self._fail("move_bowl", f"{how} {where}")
            if not on_table:
                box.T_world_box[2, 3] = 0.5 * BOWL_SIZE[2]  # on the floor
                bowl.gone = True

    def _place_lids(self) -> None:
        for name, state in self.lid_state.items():
            if state in ("on", "open"):
                box = self.items[name].box
                T = box.T_world_box.copy()
                T[:3, 3] = top_centre(box) + T[:3, 2] * 0.01
                if state == "open":  # hinged open: standing up behind the top
                    T[:3, 3] += T[:3, 0] * -0.04
                self.lids[name].T_world_box = T

    def outcome(self) -> ScenarioOutcome:
        done = [s for s in SUBTASKS if s in self.done]
        complete = len(done) == len(SUBTASKS)
        return ScenarioOutcome(
            successes=len(done),
            s_max=self.s_max,
            time_s=max(self.done.values()) if complete else self.t_max,
            t_max=self.t_max,
            metrics={
                "done": ",".join(done),
                "failed": "; ".join(
                    f"{s}: {self.why.get(s, 'not reached')}" for s in SUBTASKS if s not in done
                ),
            },
        )


def _in_rack(item: _Item) -> bool:
    """Whether ``item`` is a plate standing in the rack's stack."""
    return item.box.name.startswith("plate") and bool(
        np.all(np.abs(item.box.centre[:2] - np.array(RACK)) <= 0.5 * PLATE_SIZE[0])
    )


def _cup_name(side: Side) -> str:
    """The cup each hand holds in the two-handed mixing: A left, B right."""
    return "cup_A" if side == Side.LEFT else "cup_B"


def _subtask_of(name: str) -> str:
    """The sub-task an object's grasp belongs to (for the failure reasons)."""
    if name.startswith(("egg", "plate")):
        return name
    if name in POURS:
        return f"open_{name}"
    return "move_bowl" if name == "bowl" else "mix_1"


def _settle(item: _Item) -> None:
    """A released item stands upright where it is: on the table if its bottom is at most
    SET_DROP above it (it is set down), else where it was let go (the rules decide what
    that means)."""
    T = item.box.T_world_box
    yaw = math.atan2(T[1, 0], T[0, 0])
    bottom = T[2, 3] - 0.5 * item.box.size[2]
    z = TABLE_TOP + 0.5 * item.box.size[2] if -0.01 <= bottom - TABLE_TOP <= SET_DROP else T[2, 3]
    item.box.T_world_box = pose(T[0, 3], T[1, 3], z, yaw)
