"""Study 2, one hand fixed: hold a flip-top bottle with the left hand and open and
close its lid with the right, three times.

The operator (closed loop) reaches for the bottle on the front table with the left hand
(``left_hand_seeking``), closes the gripper on it (retrying a grasp it sees miss), brings
it up in front of the body and holds it still (``left_hand_fixed``, from the right
thumb's first move to the lid) while the right hand works the lid. For each of the three
cycles, the right thumb goes to the lid, flicks it open with a fast wrist turn, lets go,
and presses it shut the same way; a flick that it sees did not toggle the lid is tried
again. Then the left hand puts the bottle back and opens the gripper.

Rules and their tolerances:
* **Grasp**: when the left gripper closes, the left end effector within GRASP_TOL of
  the bottle's grasp point. The closing hand pulls the bottle into the palm, with its
  side at the palm centre, and the bottle then follows the left end effector rigidly
  until the gripper opens.
* **Lid contact**: the right end effector within LID_TOL of the thumb pose, the lid
  (the bottle's top) plus THUMB_REACH. The end effector is the palm centre and the
  thumb reaches the lid from the right, so the palm stays that far from the lid. The
  tolerance is about a thumb pad.
* **Flick**: during one contact, the right end effector turns by more than FLICK_ANGLE,
  and the lid toggles open or shut. A flip-top lid needs a turn of about that size
  with the thumb under its lip.
* **Slip**: during a contact, the *held* bottle moves more than SLIP_TOL. The thumb
  then loses the lid, and that contact toggles nothing. This is the rule the "one hand
  fixed" mode addresses.

Success: the open/close cycles completed (s of 3). Time: when the third cycle closed.
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.hands import Side
from qp_bimanual.operators.closed_loop_operator import Grip, Hold, Move, Program, Reach, WaitUntil
from qp_bimanual.scenarios.base import Scenario, ScenarioOutcome
from qp_bimanual.scenarios.world import Box, pose

BOTTLE_SIZE = (0.06, 0.06, 0.18)  # [m]
TABLE_TOP = 0.90  # [m]
BOTTLE_ON_TABLE = (0.48, 0.10)  # [m] (x, y) of the bottle on the front table
WORK_POINT = (0.40, 0.02, 1.05)  # [m] where the left hand holds the bottle up
GRASP_TOL = 0.03  # [m]
LID_TOL = 0.025  # [m]
THUMB_REACH = np.array([0.0, -0.08, 0.0])  # [m, world] right palm centre from the lid
FLICK_ANGLE = math.radians(50.0)  # [rad]
FLICK_TURN = 1.1  # [rad] the operator's wrist turn for a flick (beyond FLICK_ANGLE)
SLIP_TOL = 0.008  # [m]
CYCLES = 3
ATTEMPTS = 3  # grasps the operator tries


def _angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, 0.5 * (float(np.trace(R_a.T @ R_b)) - 1.0))))


class OpenBottle(Scenario):
    name = "open_bottle"
    target_mode = "hold_still"
    s_max = CYCLES
    t_max = 120.0  # [s]

    def setup(self) -> None:
        h = BOTTLE_SIZE[2]
        self.bottle = Box(
            "bottle", BOTTLE_SIZE, pose(*BOTTLE_ON_TABLE, TABLE_TOP + h / 2), 0x3F6FBF
        )
        table = Box("front_table", (0.4, 0.7, 0.04), pose(0.55, 0.0, TABLE_TOP - 0.02), 0xB08850)
        self.lid = Box("lid", (0.065, 0.065, 0.02), np.eye(4), 0xD0D0D0)
        self.objects = [table, self.bottle, self.lid]
        self.state = "on_table"
        self.T_ee_bottle = np.eye(4)
        self.lid_open = False
        self.cycles = 0
        self.t_done = math.nan
        self.contact: tuple[np.ndarray, np.ndarray, bool] | None = None
        self.slips = 0
        self.max_slip = 0.0
        self.missed_grasps = 0
        grasp = self.bottle.centre.copy()  # the left palm on the bottle's side
        grasp[1] += BOTTLE_SIZE[1] / 2
        self.grasp_point = grasp
        self._place_lid()

    def observation(self) -> dict[str, object]:
        return {
            "state": self.state,
            "lid_open": self.lid_open,
            "cycles": self.cycles,
            "thumb_point": self._thumb_point(),
        }

    def _thumb_point(self) -> np.ndarray:
        """Where the right end effector must be for the thumb to be on the lid [m]."""
        top = self.bottle.centre + self.bottle.T_world_box[:3, 2] * BOTTLE_SIZE[2] / 2
        return top + THUMB_REACH

    def reach_points(self) -> list[tuple[str, Side, np.ndarray]]:
        return [
            ("grasp", Side.LEFT, self.grasp_point),
            ("bring_back", Side.LEFT, np.array(WORK_POINT)),
            ("work_approach", Side.RIGHT, np.array(WORK_POINT) + THUMB_REACH),
        ]

    def program(self) -> Program:
        op = self.operator
        work = np.array(WORK_POINT)
        yield Hold(1.0)
        held = False
        for attempt in range(ATTEMPTS):
            if attempt == 0:  # a retry starts from where it backed off, beside the bottle
                yield Reach({Side.LEFT: self.grasp_point + [0, 0.05, 0.03]},
                            label="left_hand_seeking", kind="reach_object", speed="reach",
                            tol=0.02)  # fmt: skip
            yield Reach({Side.LEFT: self.grasp_point}, kind="grasp", tol=0.5 * GRASP_TOL)
            yield Grip((Side.LEFT,), closed=True)
            held = yield WaitUntil(lambda seen: seen["state"] == "held")
            if held:
                break
            yield Grip((Side.LEFT,), closed=False)
            yield Reach({Side.LEFT: self.grasp_point + [0, 0.05, 0.03]}, kind="back_off", tol=0.02)
        if held:
            yield Reach({Side.LEFT: work}, kind="bring_back", tol=0.02)
            # labels follow docs/classifier/labelling.md: the right hand's approach to the
            # lid is a transition (null), the lid work the hold
            lid = np.asarray(op.seen_state()["thumb_point"])
            above = lid + [0.0, -0.03, 0.04]
            flick = np.array([0.0, FLICK_TURN, 0.0])  # a wrist turn about the lateral axis
            fixed = "left_hand_fixed"
            yield Reach({Side.RIGHT: above}, kind="work_approach", tol=0.02)
            # flick until it sees three cycles done: each flick aims to toggle the lid
            # from the state it sees, so a failed flick is simply tried again
            while op.seen_state()["cycles"] < CYCLES:
                lid = np.asarray(op.seen_state()["thumb_point"])
                want_open = not op.seen_state()["lid_open"]
                yield Reach({Side.RIGHT: lid}, label=fixed, kind="thumb_on_lid",
                            tol=0.5 * LID_TOL)  # fmt: skip
                yield Reach({Side.RIGHT: lid}, label=fixed, kind="flick",
                            turn={Side.RIGHT: flick}, tol=LID_TOL)  # fmt: skip
                yield Reach({Side.RIGHT: above}, label=fixed, kind="thumb_off",
                            turn={Side.RIGHT: -flick}, tol=0.02)  # fmt: skip
                yield WaitUntil(lambda seen, w=want_open: seen["lid_open"] == w, label=fixed)
            rest = op.rest
            yield Move({Side.RIGHT: rest[Side.RIGHT]}, kind="rest")
            yield Reach({Side.LEFT: self.grasp_point}, kind="put_down", tol=0.02)
            yield Grip((Side.LEFT,), closed=False)
        yield Move({Side.LEFT: op.rest[Side.LEFT]}, kind="rest")
        yield Hold(0.5)

    def _place_lid(self) -> None:
        T = self.bottle.T_world_box.copy()
        T[:3, 3] += T[:3, 2] * (BOTTLE_SIZE[2] / 2 + 0.01)
        if self.lid_open:  # hinged open: standing up behind the top
            T[:3, 3] += T[:3, 0] * -0.03
        self.lid.T_world_box = T

    def gripper_closed(self, side: Side, command: Command) -> None:
        if side != Side.LEFT or self.state != "on_table":
            return
        T_ee = command.T_world_ee
        p = T_ee[Side.LEFT, :3, 3]
        if np.linalg.norm(p - self.grasp_point) <= GRASP_TOL:
            self.state = "held"
            in_hand = self.bottle.T_world_box.copy()
            in_hand[:3, 3] = p - [0.0, BOTTLE_SIZE[1] / 2, 0.0]
            self.T_ee_bottle = np.linalg.inv(T_ee[Side.LEFT]) @ in_hand
        else:
            self.missed_grasps += 1

    def gripper_opened(self, side: Side, command: Command) -> None:
        if side == Side.LEFT and self.state == "held":
            self._put_down()

    def rules(self, command: Command) -> None:
        T_ee = command.T_world_ee
        if self.state == "held":
            self.bottle.T_world_box = T_ee[Side.LEFT] @ self.T_ee_bottle
            self._work_lid(command.t, T_ee)
        self._place_lid()

    def _put_down(self) -> None:
        """The gripper opened: the bottle stands where it is if that is on the table (its
        bottom within GRASP_TOL of the top), else it falls over."""
        T = self.bottle.T_world_box
        bottom = T[2, 3] - BOTTLE_SIZE[2] / 2
        self.state = "put_down" if abs(bottom - TABLE_TOP) <= GRASP_TOL else "dropped"
        if self.state == "dropped":
            T[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]  # on its side
            T[2, 3] = TABLE_TOP + BOTTLE_SIZE[0] / 2

    def _work_lid(self, t: float, T_ee: np.ndarray) -> None:
        touching = np.linalg.norm(T_ee[Side.RIGHT, :3, 3] - self._thumb_point()) < LID_TOL
        if not touching:
            self.contact = None
            return
        if self.contact is None:  # a new contact
            self.contact = (T_ee[Side.RIGHT, :3, :3].copy(), self.bottle.centre.copy(), False)
            return
        R0, bottle0, done = self.contact
        if done:
            return
        slip = float(np.linalg.norm(self.bottle.centre - bottle0))
        self.max_slip = max(self.max_slip, slip)
        if slip > SLIP_TOL:
            self.slips += 1
            self.contact = (R0, bottle0, True)  # the thumb lost the lid: nothing toggles
            return
        if _angle(R0, T_ee[Side.RIGHT, :3, :3]) > FLICK_ANGLE:
            self.lid_open = not self.lid_open
            self.contact = (R0, bottle0, True)
            if not self.lid_open and self.cycles < CYCLES:
                self.cycles += 1
                if self.cycles == CYCLES:
                    self.t_done = t

    def outcome(self) -> ScenarioOutcome:
        return ScenarioOutcome(
            successes=self.cycles,
            s_max=self.s_max,
            time_s=self.t_done if self.cycles == CYCLES else self.t_max,
            t_max=self.t_max,
            metrics={
                "state": self.state,
                "lid_slips": self.slips,
                "missed_grasps": self.missed_grasps,
                "max_bottle_motion_during_contact_mm": 1e3 * self.max_slip,
            },
        )
