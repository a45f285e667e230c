"""Study 1, the breakfast task: the paper's 15 sub-tasks in one 10-minute trial.

The operator works through the sub-tasks in the paper's order, each from and back to
the rest pose. With two arms (``unassisted`` and ``assisted``) they use the two-handed
strategy; in the ``single-arm`` condition the left hand rests and they use the best
one-handed strategy there is:

============  ============================================  ===============================
sub-tasks     two arms                                      one arm (right)
============  ============================================  ===============================
egg_1, 2      the right hand takes an egg and brings it     skipped: a prop egg's halves
              over the bowl; the hands meet on it           must be pulled apart
              (``self_handover``) and pull the halves
              apart
open_peppers  the left hand holds the canister up           the right hand pulls the lid
pour_peppers  (``left_hand_fixed``), the right pulls its    of the standing canister;
              lid off; the left pours into the bowl         the pour is skipped
open_salt     the left holds the bottle up, the right       the right flicks the standing
pour_salt     flicks the flip-top open; the left pours      bottle's top, then takes it
                                                            and pours
mix_1, 2, 3   each hand holds a cup; they pour A→B, B→A,    the cups stand; the right
              A→B, the receiving hand holding still         hand pours A into B, puts A
              (``<receiver>_hand_fixed``)                   down, takes B, and so on
move_bowl     the palms on both sides carry the bowl to     the right hand grips the rim
              the left table (``fixed_offset``)             and carries it
open_juice    the left holds the bottle up, the right       the right twists the standing
pour_juice    unscrews the cap in three twists; the left    bottle's cap; the pour is
              pours into the glass                          skipped
plate_1, 2, 3 the right takes a plate from the drying       the right carries it across
              rack and passes it to the left                to the left table
              (``self_handover``), which sets it down
============  ============================================  ===============================

The operator is open-loop, as in every scenario: they do not see a failure and retry
(a person might). Which steps a one-armed operator skips is decided before the trial,
from the physics below.

Rules and their tolerances:

* **Grip**: when the operator closes a hand, the end effector within GRIP_TOL of the
  object's grip point (palm centre PALM_GAP outside the object's side, towards the
  hand; an egg in the palm). The object then follows the end effector rigidly.
* **Lid contact**: the right end effector within LID_TOL of the lid point (the
  container's top plus LID_REACH: the hand works the lid from the right) when the
  action starts; a fingertip's reach.
* **Lid action**: a pull that raises the hand PULL_RISE, a flick that turns it
  TURN_ANGLE, each of TWISTS twists that turns it TURN_ANGLE. The held container must
  move less than SLIP_TOL during the action (it slips in the hand otherwise, as in
  ``open_bottle``). A pull or a twist also needs the container *held by the other
  hand*: a standing canister comes up with its pull-off lid, and a standing bottle
  turns with its cap (table friction is lower than the lid's). A flick does not: the
  table holds a standing bottle against a downward thumb.
* **Pour**: the container held, open and not empty, tilted by at least POUR_ANGLE, its
  mouth above the receiver's rim and within the receiver's radius less POUR_MARGIN of
  its axis. A failed pour leaves the contents where they were, so a pour from an empty
  cup transfers nothing.
* **Egg**: the left hand takes the other half once the end effectors are within
  MEET_DISTANCE while the operator's hands are together (palm centres that far apart
  both touch a 6 cm egg). The contents fall where the egg is at the split: within the
  bowl's radius less POUR_MARGIN, above its rim.
* **Bowl, two palms**: the trash bin's friction grip (:class:`~.world.PalmGrip`,
  CONTACT_TOL, SQUEEZE_TOL, SLIP_TOL_BOWL); placed when the grip ends with the bowl's
  bottom within PLACE_HEIGHT_TOL of the left table and its centre within PLACE_TOL of
  the target, otherwise it falls.
* **Bowl, one hand**: gripped by the rim, a full bowl spills if it tilts more than
  SPILL_TILT during the carry; the same placement rule.
* **Plate**: passed to the left hand when the end effectors come within PASS_DISTANCE
  while the operator's hands are together (as in ``plates``); set when the holding end
  effector is within SET_TOL of its setting point as the hand opens.

Success: s of 15 binary sub-tasks; time: when the fifteenth succeeded (t_max when not
all did). ``metrics`` lists the sub-tasks done and why each failed one failed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from qp_bimanual.actions import NULL_LABEL
from qp_bimanual.command import Command
from qp_bimanual.geometry import axis_angle_to_matrix, rotation_angle
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.scenarios.base import Scenario, ScenarioOutcome
from qp_bimanual.scenarios.world import Box, PalmGrip, pose, tilt_angle, top_centre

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
CONTACT_DISTANCE = 0.07  # [m] the operator's hand distance when the hands meet on an egg
PLATE_CONTACT_DISTANCE = 0.08  # [m] ... and on a plate (as plates)
POUR_TURN = 1.5  # [rad] the operator's wrist tilt for a pour
FLICK_TURN = 1.1  # [rad] the operator's wrist turn for a flick or a twist
LIFT = 0.10  # [m]
ARM_DOWN = np.array([-0.15, 0.12, -0.30])  # [m, tracking] the idle hand lowered from rest

GRIP_TOL = 0.025  # [m]
LID_TOL = 0.025  # [m]
SLIP_TOL = 0.008  # [m] as open_bottle
PULL_RISE = 0.04  # [m]
TURN_ANGLE = math.radians(50.0)  # [rad] as open_bottle's flick
TWISTS = 3
POUR_ANGLE = math.radians(70.0)  # [rad] a dry or liquid content runs out past this
POUR_MARGIN = 0.01  # [m] the stream's spread
MEET_DISTANCE = 0.10  # [m]
PASS_DISTANCE = 0.12  # [m] as plates
SET_TOL = 0.04  # [m] as plates' rack
CONTACT_TOL, SQUEEZE_TOL, SLIP_TOL_BOWL = 0.03, 0.012, 0.015  # [m] as trash_bin
PLACE_TOL, PLACE_HEIGHT_TOL = 0.06, 0.03  # [m] as trash_bin
SPILL_TILT = math.radians(15.0)  # [rad]
SET_DROP = 0.08  # [m] an object let go at most this high above a table lands on it
OUT = {Side.LEFT: 1.0, Side.RIGHT: -1.0}  # each hand works from its own side (world y)

Rule = Callable[[np.ndarray, float], None]  # (T_world_ee (2, 4, 4), t [s])


@dataclass
class _Item:
    """A movable object: who holds it (and where), whether it is open and full."""

    box: Box
    holder: Side | None = None
    T_ee_box: np.ndarray = field(default_factory=lambda: np.eye(4))
    is_open: bool = True
    full: bool = False
    max_tilt: float = 0.0  # [rad] while held
    passed: bool = False  # an egg or a plate taken by the other hand too
    closest: float = math.inf  # [m] the end effectors' closest approach while passing
    split_point: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))

    @property
    def radius(self) -> float:
        return 0.5 * self.box.size[0]


class Breakfast(Scenario):
    """The breakfast task (the module docstring has the sub-tasks and rules)."""

    name = "breakfast"
    s_max = len(SUBTASKS)
    t_max = 600.0  # [s] the paper's ten minutes

    # -- world ------------------------------------------------------------------------
    def script(self) -> None:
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
        self.lid_state = dict.fromkeys(CONTAINERS, "on")  # on | in_hand | aside
        self.twists = dict.fromkeys(CONTAINERS, 0)
        self.bowl_grip = PalmGrip(self.items["bowl"].box, CONTACT_TOL, SQUEEZE_TOL, SLIP_TOL_BOWL)
        self.done: dict[str, float] = {}  # sub-task → time [s]
        self.failed: dict[str, str] = {}  # sub-task → why
        self._events: list[tuple[float, int, Rule]] = []
        self._monitors: list[tuple[float, float, Rule]] = []
        # the lid action in progress: right end effector at the contact, container centre
        # then, and its largest motion since [m]
        self._contact: tuple[np.ndarray, np.ndarray, float] | None = None
        self._lid_miss = "no lid contact"
        self._bowl_state = "resting"  # resting | carried | released
        self._place_lids()

        self.one_armed = Side.LEFT not in self.arms
        self.operator.hold(1.0)
        if self.one_armed:  # the free hand hangs by the side, out of the working hand's way
            down = self.operator.start_position[Side.LEFT] + ARM_DOWN
            self.operator.move({Side.LEFT: down}, kind="arm_down")
        for k in (1, 2):
            self._egg(k)
        for name in CONTAINERS:
            self._open_and_pour(name)
            if name == "salt":
                self._mix()
                self._move_bowl()
        for k in range(1, PLATES + 1):
            self._plate(k)
        self.operator.hold(0.5)
        self._events.sort(key=lambda e: (e[0], e[1]))

    def _add(self, name: str, size, xy, color: int, z: float | None = None, **state) -> None:
        z = TABLE_TOP + size[2] / 2 if z is None else z
        item = _Item(Box(name, size, pose(xy[0], xy[1], z), color), **state)
        self.items[name] = item
        self.objects.append(item.box)

    # -- script helpers ---------------------------------------------------------------
    def _at(self, t: float, rule: Rule) -> None:
        self._events.append((t, len(self._events), rule))

    def _during(self, t0: float, t1: float, rule: Rule) -> None:
        self._monitors.append((t0, t1, rule))

    def _rest(self, *sides: Side) -> None:
        """The hands (default: the controlled ones) back to the rest pose."""
        rest = self.operator.start_position
        self.operator.move({s: rest[s] for s in sides or self.arms}, kind="rest")

    @staticmethod
    def _grip_point(item: _Item, side: Side) -> np.ndarray:
        """Where ``side``'s palm grips ``item``: beside it, towards the hand (an egg:
        in the palm)."""
        if item.box.name.startswith("egg"):
            return item.box.centre.copy()
        if item.box.name.startswith("plate"):  # the near rim
            return item.box.centre - [0.5 * item.box.size[0], 0.0, 0.0]
        return item.box.centre + [0.0, OUT[side] * (item.radius + PALM_GAP), 0.0]

    def _take(self, side: Side, name: str, subtask: str, seek: bool = True) -> np.ndarray:
        """Reach (fast, ``<side>_hand_seeking``) above the item, go down and grip it.
        Returns the grip point."""
        item = self.items[name]
        grip = self._grip_point(item, side)
        label = f"{side.label}_hand_seeking" if seek else NULL_LABEL
        self.hands_to({side: grip + [0.0, 0.0, 0.06]}, label=label, kind="seek",
                      speed="reach" if seek else "transition", pause=0.1)  # fmt: skip
        self.hands_to({side: grip}, kind="reach_object", pause=0.25)
        self._at(self.operator.duration - 0.1, lambda T, t: self._grip(side, name, subtask, T))
        return grip

    def _put_down(self, side: Side, name: str, at: np.ndarray, rule: Rule | None = None) -> None:
        """Lower the item to ``at`` (the end effector's target) and open the hand."""
        self.hands_to({side: at + [0.0, 0.0, 0.03]}, kind="carry_object")
        self.hands_to({side: at}, kind="put_down", pause=0.25)

        def release(T_ee: np.ndarray, t: float) -> None:
            item = self.items[name]
            if item.holder == side:
                item.holder = None
                _settle(item)
                if rule is not None:
                    rule(T_ee, t)

        self._at(self.operator.duration - 0.1, release)
        self.hands_to({side: at + [0.0, 0.0, 0.06]}, kind="let_go", pause=0.05)

    def _pour_pose(self, side: Side, name: str, mouth: np.ndarray) -> tuple[np.ndarray, dict]:
        """The end-effector target and wrist turn that put the held item's mouth at
        ``mouth`` [m], tilted by POUR_TURN about world x, mouth away from the hand."""
        item = self.items[name]
        top_from_ee = np.array([0.0, 0.0, 0.5 * item.box.size[2]]) - (
            self._grip_point(item, side) - item.box.centre
        )
        sign = 1.0 if top_from_ee[1] < 0.0 else -1.0  # the mouth tips away from the hand
        R = axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), sign * POUR_TURN)
        turn = self.R.T @ np.array([sign * POUR_TURN, 0.0, 0.0])  # world → tracking
        return mouth - R @ top_from_ee, {side: turn}

    def _pour(self, side: Side, name: str, receiver: str, subtask: str, label=NULL_LABEL):
        """From the hand's current target: tilt the held item's mouth over the
        receiver, hold it there, and come back upright."""
        recv = self.items[receiver]
        rim = top_centre(recv.box)
        if receiver.startswith("cup") and not self.one_armed:  # held up by the other hand
            hand = _cup_hand(receiver)
            rim = np.array(CUP_POUR_POSE[hand]) + rim - self._grip_point(recv, hand)
        back = self.operator.position[side]
        height = 0.05 if receiver == "bowl" else 0.03
        target, turn = self._pour_pose(side, name, rim + [0.0, 0.0, height])
        self.hands_to({side: target}, label=label, kind="pour", turn=turn, pause=0.6)
        self._at(self.operator.duration - 0.2,
                 lambda T, t: self._pour_rule(side, name, receiver, subtask, t))  # fmt: skip
        untilt = {s: -v for s, v in turn.items()}
        self.operator.move({side: back}, label=label, kind="upright", turn=untilt)

    # -- the sub-tasks ----------------------------------------------------------------
    def _egg(self, k: int) -> None:
        subtask = f"egg_{k}"
        if self.one_armed:
            self.failed[subtask] = "skipped: one hand cannot pull a prop egg's halves apart"
            return
        op = self.operator
        self._take(Side.RIGHT, subtask, subtask)
        crack = np.array(CRACK_POINT)
        self.hands_to({Side.RIGHT: crack + [0.0, -0.10, 0.0]}, kind="over_bowl")
        seg = self.hands_meet(crack, CONTACT_DISTANCE, label="self_handover",
                              kind="hands_meet", speed="reach", pause=0.3)  # fmt: skip
        self._during(seg.start, op.duration, lambda T, t: self._meet_egg(subtask, T))
        hands, apart = op.position, np.array([0.0, CONTACT_DISTANCE, 0.0])
        # pulling the halves apart ends the self-handover (docs/classifier/labelling.md)
        op.move({Side.RIGHT: hands[Side.RIGHT] - apart, Side.LEFT: hands[Side.LEFT] + apart},
                label="self_handover", kind="crack_open")  # fmt: skip
        self._at(op.duration - 0.1, lambda T, t: self._crack(subtask, t))
        self._rest()

    def _open_and_pour(self, name: str) -> None:
        _, size, action, _ = CONTAINERS[name]
        opening, pouring = f"open_{name}", f"pour_{name}"
        item = self.items[name]
        op = self.operator
        if self.one_armed:
            self._lid_action(name, action, opening, label=NULL_LABEL)
            if action != "flick":  # the lid did not come off a standing container
                self.failed[pouring] = "skipped: the container could not be opened one-handed"
                self._rest()
                return
            grip = self._take(Side.RIGHT, name, pouring)
            self.hands_to({Side.RIGHT: grip + [0.0, 0.0, LIFT]}, kind="lift")
            self._pour(Side.RIGHT, name, "bowl", pouring)
            self._put_down(Side.RIGHT, name, grip)
            self._rest()
            return
        grip = self._take(Side.LEFT, name, opening)
        self.hands_to({Side.LEFT: grip + [0.0, 0.0, 0.05]}, kind="lift")
        self.hands_to({Side.LEFT: np.array(WORK_POINT)}, kind="bring_up")
        # the container's top where the left hand holds it up
        top = np.array(WORK_POINT) - (grip - item.box.centre) + [0.0, 0.0, size[2] / 2]
        self._lid_action(name, action, opening, label="left_hand_fixed", top=top)
        self._rest(Side.RIGHT)
        receiver = "glass" if name == "juice" else "bowl"
        self._pour(Side.LEFT, name, receiver, pouring)
        self._put_down(Side.LEFT, name, grip)
        op.move({Side.LEFT: op.start_position[Side.LEFT]}, kind="rest")

    def _lid_action(self, name: str, action: str, subtask: str, label: str, top=None) -> None:
        """The right hand works the lid: a pull, a flick, or TWISTS twists."""
        op = self.operator
        if top is None:  # standing on the table
            top = top_centre(self.items[name].box)
        lid = top + LID_REACH
        above = lid + [0.0, -0.03, 0.04]
        # the approach and putting the lid aside are transitions, null; ``label`` covers
        # the lid work itself (docs/classifier/labelling.md)
        self.hands_to({Side.RIGHT: above}, kind="lid_approach")
        turn = np.array([0.0, 0.0, -FLICK_TURN]) if action == "twist" else [0.0, FLICK_TURN, 0.0]
        actions = TWISTS if action == "twist" else 1
        for n in range(actions):
            self.hands_to({Side.RIGHT: lid}, label=label, kind="lid_contact", pause=0.15)
            t0 = op.duration - 0.05
            self._at(t0, lambda T, t: self._touch_lid(name, T))
            if action == "pull":
                self.hands_to({Side.RIGHT: lid + [0.0, 0.0, 0.08]}, label=label, kind="pull_lid")
            else:
                self.hands_to({Side.RIGHT: lid}, label=label, kind=action,
                              turn={Side.RIGHT: np.asarray(turn)})  # fmt: skip
            t1 = op.duration - 0.1
            self._during(t0, t1, lambda T, t: self._track_slip(name))
            last = n == actions - 1
            self._at(t1, lambda T, t, last=last: self._lid_done(name, action, subtask, T, t, last))
            if action != "pull":
                self.hands_to({Side.RIGHT: above}, label=label, kind="lid_off",
                              turn={Side.RIGHT: -np.asarray(turn)})  # fmt: skip
        if action != "flick":  # put the lid (or cap) aside; it follows the hand if it came off
            aside = np.array(ASIDE)
            self.hands_to({Side.RIGHT: aside}, kind="lid_aside", pause=0.25)
            self._at(op.duration - 0.1, lambda T, t: self._lid_aside(name))

    def _mix(self) -> None:
        subtasks = ("mix_1", "mix_2", "mix_3")
        if self.one_armed:  # the cups stand; the right hand pours one into the other
            for subtask, (src, dst) in zip(subtasks, (("A", "B"), ("B", "A"), ("A", "B"))):
                grip = self._take(Side.RIGHT, f"cup_{src}", subtask)
                self.hands_to({Side.RIGHT: grip + [0.0, 0.0, LIFT]}, kind="lift")
                self._pour(Side.RIGHT, f"cup_{src}", f"cup_{dst}", subtask)
                self._put_down(Side.RIGHT, f"cup_{src}", grip)
            self._rest()
            return
        grips = {}
        for side in SIDES:
            grips[side] = self._take(side, f"cup_{_cup_name(side)}", subtasks[0], seek=False)
            self.hands_to({side: np.array(CUP_POUR_POSE[side])}, kind="lift_cup")
        for subtask, pourer in zip(subtasks, (Side.LEFT, Side.RIGHT, Side.LEFT)):
            receiver = pourer.other
            self._pour(pourer, f"cup_{_cup_name(pourer)}", f"cup_{_cup_name(receiver)}",
                       subtask, label=f"{receiver.label}_hand_fixed")  # fmt: skip
        for side in SIDES:
            self._put_down(side, f"cup_{_cup_name(side)}", grips[side])
        self._rest()

    def _move_bowl(self) -> None:
        op = self.operator
        bowl = self.items["bowl"].box
        centre = bowl.centre.copy()
        target = np.array([*BOWL_TARGET, centre[2]])
        lift = np.array([0.0, 0.0, LIFT])
        if self.one_armed:
            rim = centre + BOWL_RIM_GRIP
            self.hands_to({Side.RIGHT: rim + [0.0, 0.0, 0.06]}, label="right_hand_seeking",
                          kind="seek", speed="reach", pause=0.1)  # fmt: skip
            self.hands_to({Side.RIGHT: rim}, kind="reach_object", pause=0.25)
            self._at(op.duration - 0.1, lambda T, t: self._grip_rim(T))
            for step in (rim + lift, rim + lift + (target - centre), rim + (target - centre)):
                self.hands_to({Side.RIGHT: step}, kind="carry_bowl", speed="carry")
            self._at(op.duration - 0.1, lambda T, t: self._release_rim(t))
            self.hands_to({Side.RIGHT: rim + (target - centre) + [0.0, -0.05, 0.05]},
                          kind="let_go")  # fmt: skip
            self._rest()
            return
        w = 0.5 * BOWL_SIZE[1]
        y_hat = np.array([0.0, 1.0, 0.0])
        start = op.duration
        self.hands_to({s: centre + OUT[s] * (w + 0.06) * y_hat for s in SIDES}, kind="approach")
        self.hands_to({s: centre + OUT[s] * w * y_hat for s in SIDES}, kind="grasp")
        op.carry([(lift, np.zeros(3)), (target - centre, np.zeros(3)), (-lift, np.zeros(3))])
        hands = op.position
        op.move({s: hands[s] + OUT[s] * 0.05 * y_hat for s in SIDES}, kind="release")
        self._during(start, op.duration + 0.5, lambda T, t: self._carry_bowl(T, t))
        self._at(op.duration + 0.5, lambda T, t: self._bowl_not_gripped())
        self._rest()

    def _plate(self, k: int) -> None:
        subtask, name = f"plate_{k}", f"plate_{k}"
        op = self.operator
        setting = np.array(SETTING) + [0.0, 0.0, PLATE_PITCH * (k - 1)]
        self._take(Side.RIGHT, name, subtask)
        if self.one_armed:
            self.hands_to({Side.RIGHT: np.array(HANDOVER_POINT) + [0.0, -0.12, 0.0]},
                          kind="bring_back")  # fmt: skip
            self._put_down(
                Side.RIGHT,
                name,
                setting,
                lambda T, t: self._set_plate(Side.RIGHT, subtask, T, t, setting),
            )
            self._rest()
            return
        meet = np.array(HANDOVER_POINT)
        self.hands_to({Side.RIGHT: meet + [0.0, -0.12, 0.0]}, kind="bring_back")
        seg = self.hands_meet(meet, PLATE_CONTACT_DISTANCE, label="self_handover",
                              kind="handover", speed="reach", pause=0.4)  # fmt: skip
        self._during(seg.start, op.duration, lambda T, t: self._pass_plate(name, T))
        self._at(op.duration, lambda T, t: self._after_pass(name, subtask))
        self.hands_to({Side.RIGHT: meet + [0.0, -0.15, -0.02]}, label="self_handover",
                      kind="let_go")  # fmt: skip
        self._put_down(
            Side.LEFT,
            name,
            setting,
            lambda T, t: self._set_plate(Side.LEFT, subtask, T, t, setting),
        )
        self._rest()

    # -- rules --------------------------------------------------------------------------
    def _succeed(self, subtask: str, t: float) -> None:
        if subtask not in self.done and subtask not in self.failed:
            self.done[subtask] = t

    def _fail(self, subtask: str, why: str) -> None:
        if subtask not in self.done and subtask not in self.failed:
            self.failed[subtask] = why

    def _grip(self, side: Side, name: str, subtask: str, T_ee: np.ndarray) -> None:
        item = self.items[name]
        miss = float(np.linalg.norm(T_ee[side, :3, 3] - self._grip_point(item, side)))
        if item.holder is None and miss <= GRIP_TOL:
            item.holder, item.max_tilt = side, 0.0
            item.T_ee_box = np.linalg.inv(T_ee[side]) @ item.box.T_world_box
        elif item.holder is None:
            self._fail(subtask, f"{side.label} grip missed {name} by {1e3 * miss:.0f} mm")

    def _meet_egg(self, subtask: str, T_ee: np.ndarray) -> None:
        egg = self.items[subtask]
        gap = float(np.linalg.norm(T_ee[Side.LEFT, :3, 3] - T_ee[Side.RIGHT, :3, 3]))
        egg.closest = min(egg.closest, gap)
        if egg.holder == Side.RIGHT and gap <= MEET_DISTANCE:
            egg.passed = True  # both halves held: ready to crack
        egg.split_point = 0.5 * (T_ee[Side.LEFT, :3, 3] + T_ee[Side.RIGHT, :3, 3])

    def _crack(self, subtask: str, t: float) -> None:
        egg, bowl = self.items[subtask], self.items["bowl"].box
        if egg.holder != Side.RIGHT:
            self._fail(subtask, "egg not in hand")
            return
        egg.holder = None
        if not egg.passed:  # the left hand never took the other half
            self._fail(subtask, f"hands did not meet (closest {1e3 * egg.closest:.0f} mm)")
            egg.box.T_world_box[2, 3] = EGG_SIZE[2] / 2  # dropped on the floor
            return
        off = float(np.linalg.norm(egg.split_point[:2] - bowl.centre[:2]))
        if off <= 0.5 * BOWL_SIZE[0] - POUR_MARGIN and egg.split_point[2] > top_centre(bowl)[2]:
            self._succeed(subtask, t)
            egg.box.T_world_box = pose(*bowl.centre[:2], TABLE_TOP + 0.03)  # in the bowl
        else:
            self._fail(subtask, f"egg opened {1e3 * off:.0f} mm from the bowl's centre")
            egg.box.T_world_box[2, 3] = TABLE_TOP + EGG_SIZE[2] / 2

    def _touch_lid(self, name: str, T_ee: np.ndarray) -> None:
        lid = top_centre(self.items[name].box) + LID_REACH
        miss = float(np.linalg.norm(T_ee[Side.RIGHT, :3, 3] - lid))
        self._contact = None
        if self.lid_state[name] == "on" and miss <= LID_TOL:
            self._contact = (T_ee[Side.RIGHT].copy(), self.items[name].box.centre.copy(), 0.0)
        elif self.lid_state[name] == "on":
            self._lid_miss = f"missed the lid by {1e3 * miss:.0f} mm"

    def _track_slip(self, name: str) -> None:
        if self._contact is not None:
            T0, c0, slip = self._contact
            moved = float(np.linalg.norm(self.items[name].box.centre - c0))
            self._contact = (T0, c0, max(slip, moved))

    def _lid_done(self, name: str, action: str, subtask: str, T_ee, t: float, last: bool):
        contact, self._contact = self._contact, None
        item = self.items[name]
        why = None
        if contact is None:
            why = self._lid_miss
        elif contact[2] > SLIP_TOL:
            why = f"the held {name} moved {1e3 * contact[2]:.0f} mm"
        elif action != "flick" and item.holder not in (Side.LEFT,):
            why = ("the standing canister came up with its lid" if action == "pull"
                   else "the standing bottle turned with its cap")  # fmt: skip
        elif action == "pull" and T_ee[Side.RIGHT, 2, 3] - contact[0][2, 3] < PULL_RISE:
            why = f"pulled only {1e3 * (T_ee[Side.RIGHT, 2, 3] - contact[0][2, 3]):.0f} mm"
        elif action != "pull":
            turned = rotation_angle(contact[0][:3, :3].T @ T_ee[Side.RIGHT, :3, :3])
            if turned < TURN_ANGLE:
                why = f"turned only {math.degrees(turned):.0f} deg"
        if why is None:
            self.twists[name] += 1
        if why is not None:
            self._lid_miss = why
        if not last:
            return
        needed = TWISTS if action == "twist" else 1
        if self.twists[name] >= needed:
            item.is_open = True
            self._succeed(subtask, t)
            if action != "flick":  # the lid (cap) is in the right hand
                self.lid_state[name] = "in_hand"
                self._lid_in_hand = np.linalg.inv(T_ee[Side.RIGHT]) @ self.lids[name].T_world_box
        else:
            if action == "twist":
                why = f"{self.twists[name]} of {TWISTS} twists ({self._lid_miss})"
            self._fail(subtask, why or self._lid_miss)

    def _lid_aside(self, name: str) -> None:
        if self.lid_state[name] == "in_hand":
            self.lid_state[name] = "aside"
            self.lids[name].T_world_box = pose(*ASIDE[:2], TABLE_TOP + 0.01)

    def _pour_rule(self, side: Side, name: str, receiver: str, subtask: str, t: float) -> None:
        item, recv = self.items[name], self.items[receiver]
        mouth, rim = top_centre(item.box), top_centre(recv.box)
        off = float(np.linalg.norm(mouth[:2] - rim[:2]))
        if item.holder != side:
            why = f"{name} not in the {side.label} hand"
        elif not item.is_open:
            why = f"{name} is closed"
        elif not item.full:
            why = f"{name} is empty"
        elif tilt_angle(item.box.T_world_box) < POUR_ANGLE:
            why = f"tilted only {math.degrees(tilt_angle(item.box.T_world_box)):.0f} deg"
        elif off > recv.radius - POUR_MARGIN or mouth[2] < rim[2]:
            why = f"poured {1e3 * off:.0f} mm off the {receiver}'s axis"
        else:
            item.full, recv.full = False, True
            self._succeed(subtask, t)
            return
        self._fail(subtask, why)

    def _carry_bowl(self, T_ee: np.ndarray, t: float) -> None:
        if self._bowl_state == "resting" and self.bowl_grip.take(T_ee):
            self._bowl_state = "carried"
        elif self._bowl_state == "carried" and not self.bowl_grip.carry(T_ee):
            self._bowl_state = "released"
            self._place_bowl(t, f"slipped {1e3 * self.bowl_grip.max_slip:.0f} mm")

    def _bowl_not_gripped(self) -> None:
        if self._bowl_state == "resting":
            self._fail("move_bowl", "the palms never gripped the bowl")

    def _grip_rim(self, T_ee: np.ndarray) -> None:
        bowl = self.items["bowl"]
        rim = bowl.box.centre + BOWL_RIM_GRIP
        miss = float(np.linalg.norm(T_ee[Side.RIGHT, :3, 3] - rim))
        if miss <= GRIP_TOL:
            bowl.holder, bowl.max_tilt = Side.RIGHT, 0.0
            bowl.T_ee_box = np.linalg.inv(T_ee[Side.RIGHT]) @ bowl.box.T_world_box
        else:
            self._fail("move_bowl", f"rim grip missed by {1e3 * miss:.0f} mm")

    def _release_rim(self, t: float) -> None:
        bowl = self.items["bowl"]
        if bowl.holder != Side.RIGHT:
            return
        bowl.holder = None
        if bowl.max_tilt > SPILL_TILT:
            self._fail("move_bowl", f"spilled: tilted {math.degrees(bowl.max_tilt):.0f} deg")
        self._place_bowl(t, "let go")

    def _place_bowl(self, t: float, how: str) -> None:
        box = self.items["bowl"].box
        bottom = box.centre[2] - 0.5 * BOWL_SIZE[2]
        error = float(np.linalg.norm(box.centre[:2] - np.array(BOWL_TARGET)))
        on_table = abs(bottom - TABLE_TOP) <= PLACE_HEIGHT_TOL
        _settle(self.items["bowl"])
        if on_table and error <= PLACE_TOL:
            self._succeed("move_bowl", t)
        else:
            where = f"{1e3 * error:.0f} mm from the target" if on_table else "in the air"
            self._fail("move_bowl", f"{how} {where}")
            if not on_table:
                box.T_world_box[2, 3] = 0.5 * BOWL_SIZE[2]  # on the floor

    def _pass_plate(self, name: str, T_ee: np.ndarray) -> None:
        plate = self.items[name]
        gap = float(np.linalg.norm(T_ee[Side.LEFT, :3, 3] - T_ee[Side.RIGHT, :3, 3]))
        plate.closest = min(plate.closest, gap)
        if plate.holder == Side.RIGHT and gap <= PASS_DISTANCE:
            plate.holder, plate.passed = Side.LEFT, True
            plate.T_ee_box = np.linalg.inv(T_ee[Side.LEFT]) @ plate.box.T_world_box

    def _after_pass(self, name: str, subtask: str) -> None:
        plate = self.items[name]
        if plate.holder == Side.RIGHT:  # the right hand opens: the plate falls
            plate.holder = None
            plate.box.T_world_box[2, 3] = PLATE_SIZE[2] / 2
            self._fail(subtask, f"not passed (hands {1e3 * plate.closest:.0f} mm apart)")

    def _set_plate(self, side: Side, subtask: str, T_ee, t: float, setting: np.ndarray) -> None:
        miss = float(np.linalg.norm(T_ee[side, :3, 3] - setting))
        if miss <= SET_TOL:
            self._succeed(subtask, t)
        else:
            self._fail(subtask, f"set {1e3 * miss:.0f} mm from its place")

    # -- tick ---------------------------------------------------------------------------
    def rules(self, command: Command) -> None:
        T_ee, t = command.T_world_ee, command.t
        while self._events and self._events[0][0] <= t:
            self._events.pop(0)[2](T_ee, t)
        for t0, t1, rule in self._monitors:
            if t0 <= t < t1:
                rule(T_ee, t)
        for item in self.items.values():
            if item.holder is not None:
                item.box.T_world_box = T_ee[item.holder] @ item.T_ee_box
                item.max_tilt = max(item.max_tilt, tilt_angle(item.box.T_world_box))
        if any(state == "in_hand" for state in self.lid_state.values()):
            for name, state in self.lid_state.items():
                if state == "in_hand":
                    self.lids[name].T_world_box = T_ee[Side.RIGHT] @ self._lid_in_hand
        self._place_lids()

    def _place_lids(self) -> None:
        for name, state in self.lid_state.items():
            if state == "on":
                box = self.items[name].box
                T = box.T_world_box.copy()
                T[:3, 3] = top_centre(box) + T[:3, 2] * 0.01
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
                    f"{s}: {self.failed.get(s, 'not reached')}" for s in SUBTASKS if s not in done
                ),
            },
        )


def _cup_name(side: Side) -> str:
    """The cup each hand holds in the two-handed mixing: A left, B right."""
    return "A" if side == Side.LEFT else "B"


def _cup_hand(receiver: str) -> Side:
    return Side.LEFT if receiver == "cup_A" else Side.RIGHT


def _settle(item: _Item) -> None:
    """A released item stands upright where it is: on the table if its bottom is at most
    SET_DROP above it (it is set down), else where it was let go (the rules decide what
    that means)."""
    T = item.box.T_world_box
    yaw = math.atan2(T[1, 0], T[0, 0])
    bottom = T[2, 3] - 0.5 * item.box.size[2]
    z = TABLE_TOP + 0.5 * item.box.size[2] if -0.01 <= bottom - TABLE_TOP <= SET_DROP else T[2, 3]
    item.box.T_world_box = pose(T[0, 3], T[1, 3], z, yaw)
