"""Study 2, fixed offset: move a bin resting between the two hands (no grippers) from
a table in front to a table on the left.

The operator (closed loop) approaches the bin's two sides, presses the palms onto them
(squeezing harder if it sees that the bin did not come with the hands), carries it (lift,
move left while turning it towards the left table, lower, each leg corrected on what it
sees of the bin), and lets go by opening the hands.

Rules and their tolerances:
* **Contact**: a palm touches a side when its end effector is within CONTACT_TOL of the
  side's centre. A palm is about 8 cm across; a grip further off-centre would tip the bin.
* **Grip**: both palms in contact and the palms no further apart than the bin's width
  plus SQUEEZE_TOL. Held only by friction, a bin needs the palms pressed onto it.
* **Slip**: while carried, the bin follows the frame between the two end effectors. It
  is lost when the left end effector moves more than SLIP_TOL, in the right one's frame,
  from where it was at the grip, by the palms opening or shearing. That is about the give
  of a squeezed plastic bin before friction fails. Squeezing tighter does not lose it.
* **Placed**: it counts as placed when the grip ends (hands open, or a slip) with the
  bin's bottom within PLACE_HEIGHT_TOL of the left table top and its centre within
  PLACE_TOL of the target. Otherwise it is dropped, and the trial fails.

Success: 1 of 1 (the bin placed); time: when it was placed.
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.operators.closed_loop_operator import Carry, Hold, Move, Program, Reach, WaitUntil
from qp_bimanual.scenarios.base import Scenario, ScenarioOutcome
from qp_bimanual.scenarios.world import Box, PalmGrip, pose

BIN_SIZE = (0.24, 0.30, 0.22)  # [m] depth (x), width between the palms (y), height
TABLE_TOP = 0.90  # [m] both tables
FRONT_BIN = (0.50, 0.0)  # [m] bin centre on the front table (x, y)
LEFT_BIN = (0.36, 0.26, 0.5)  # [m, m, rad] target centre and yaw on the left table
LIFT = 0.08  # [m] the carry's lift
APPROACH_GAP = 0.06  # [m] the palms' clearance from the sides before closing in
RELEASE_GAP = 0.05  # [m] how far each palm opens to let go
CONTACT_TOL = 0.03  # [m]
SQUEEZE_TOL = 0.012  # [m]
SLIP_TOL = 0.015  # [m]
PLACE_HEIGHT_TOL = 0.03  # [m]
PLACE_TOL = 0.06  # [m]
SQUEEZE = 0.01  # [m] how far inside a side the operator aims a palm, per attempt
ATTEMPTS = 3  # presses the operator tries
OUT = {Side.LEFT: 1.0, Side.RIGHT: -1.0}


class TrashBin(Scenario):
    name = "trash_bin"
    target_mode = "fixed_offset"
    s_max = 1
    t_max = 120.0  # [s] the paper's two-minute trial

    def setup(self) -> None:
        h = BIN_SIZE[2]
        self.bin = Box("bin", BIN_SIZE, pose(*FRONT_BIN, TABLE_TOP + h / 2), 0x4F7F3F)
        front = Box("front_table", (0.4, 0.7, 0.04), pose(0.55, 0.0, TABLE_TOP - 0.02), 0xB08850)
        left = Box("left_table", (0.45, 0.4, 0.04), pose(0.30, 0.42, TABLE_TOP - 0.02), 0xB08850)
        self.target = pose(LEFT_BIN[0], LEFT_BIN[1], TABLE_TOP + h / 2, LEFT_BIN[2])
        self.left_table = left
        self.objects = [front, left, self.bin]
        self.state = "on_table"
        self.t_grip = self.t_placed = math.nan
        self.grip = PalmGrip(self.bin, CONTACT_TOL, SQUEEZE_TOL, SLIP_TOL)
        self.place_error = math.nan

    def observation(self) -> dict[str, object]:
        return {"state": self.state}

    def reach_points(self) -> list[tuple[str, Side, np.ndarray]]:
        half = 0.5 * BIN_SIZE[1]
        faces = [("grasp", s, self.bin.centre + [0.0, OUT[s] * half, 0.0]) for s in SIDES]
        target, y = self.target[:3, 3], self.target[:3, 1]
        return faces + [("carry", s, target + OUT[s] * half * y) for s in SIDES]

    def program(self) -> Program:
        op = self.operator
        w = BIN_SIZE[1]
        centre = self.bin.centre.copy()
        y_hat = np.array([0.0, 1.0, 0.0])
        yield Hold(1.0)
        faces = {s: centre + OUT[s] * (w / 2 + APPROACH_GAP) * y_hat for s in SIDES}
        yield Reach(faces, kind="approach", tol=0.02)
        carried = False
        for attempt in range(ATTEMPTS):  # press the palms on, harder each time
            press = (w / 2 - SQUEEZE * (attempt + 1)) * y_hat
            yield Reach({s: centre + OUT[s] * press for s in SIDES}, kind="grasp",
                        tol=0.5 * CONTACT_TOL)  # fmt: skip
            carried = yield WaitUntil(lambda seen: seen["state"] == "carried", timeout=0.5)
            if carried:
                break
        if carried:
            target = self.target[:3, 3]
            lift = np.array([0.0, 0.0, LIFT])
            yield Carry(centre + lift)
            yield Carry(target + lift, turn=np.array([0.0, 0.0, LEFT_BIN[2]]), tol=0.5 * PLACE_TOL)
            yield Carry(target, tol=0.5 * PLACE_HEIGHT_TOL)
        # open the hands along the bin's width axis, where it is put down
        y_bin = self.target[:3, 1] if carried else y_hat
        hands, apart = op.planned_position(), RELEASE_GAP * op.belief.hand_delta(y_bin)
        opened = {s: hands[s] + OUT[s] * apart for s in SIDES}
        yield Move(opened, kind="release")
        yield Move({s: op.rest[s] for s in SIDES}, kind="rest")
        yield Hold(0.5)

    def rules(self, command: Command) -> None:
        T_ee = command.T_world_ee
        if self.state == "on_table" and self.grip.take(T_ee):
            self.state, self.t_grip = "carried", command.t
        elif self.state == "carried" and not self.grip.carry(T_ee):
            # the grip ends: placed on the left table, or dropped
            bottom = self.bin.T_world_box[2, 3] - 0.5 * BIN_SIZE[2]
            self.place_error = float(np.linalg.norm(self.bin.centre[:2] - self.target[:2, 3]))
            if abs(bottom - TABLE_TOP) <= PLACE_HEIGHT_TOL and self.place_error <= PLACE_TOL:
                self.state, self.t_placed = "placed", command.t
                self.bin.T_world_box[2, 3] = TABLE_TOP + 0.5 * BIN_SIZE[2]
            else:
                self.state = "dropped"
                self.bin.T_world_box[2, 3] = 0.5 * BIN_SIZE[2]  # on the floor

    def outcome(self) -> ScenarioOutcome:
        placed = self.state == "placed"
        return ScenarioOutcome(
            successes=int(placed),
            s_max=self.s_max,
            time_s=self.t_placed if placed else self.t_max,
            t_max=self.t_max,
            metrics={
                "state": self.state,
                "grip_time_s": self.t_grip,
                "max_grip_slip_mm": 1e3 * self.grip.max_slip,
                "place_error_mm": 1e3 * self.place_error,
            },
        )
