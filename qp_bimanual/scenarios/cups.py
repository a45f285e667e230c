"""Study 2, one hand seeking: stack six cups from two rows of three placed close
together, using both hands, without knocking the others over.

The first cup of the right row is the stack's base. The operator alternates hands and
moves the other five cups onto it, one at a time, the other hand resting. For each cup
the moving hand:
1. reaches fast to above the cup (``<side>_hand_seeking``) and goes down beside it;
2. grips it, lifts it, carries it over the stack and lowers it onto the top;
3. lets go and rises.

The rules are checked at the moments the operator closes or opens a hand. Their
tolerances:
* **Grip**: the end effector within GRIP_TOL of the cup's grip point (beside the cup,
  towards the moving hand's side) when the operator closes the hand. The cup then
  follows the end effector.
* **Knock**: a standing cup (not held, not stacked) is knocked over when an end effector,
  or a carried cup, passes within KNOCK_RADIUS of its axis below its rim plus
  KNOCK_CLEARANCE. That is the cup's radius plus half a hand's thickness. The one
  exception is the cup a hand is about to grip, against that hand.
* **Stack**: at the release, the carried cup within STACK_TOL horizontally of the
  stack's axis and within STACK_HEIGHT_TOL of its top. Otherwise it falls over.

Success: cups stacked onto the base (s of 5). Time: when the fifth went on.
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.scenarios.base import Scenario, ScenarioOutcome
from qp_bimanual.scenarios.world import Box, pose

CUP_SIZE = (0.07, 0.07, 0.08)  # [m] drawn as a box; radius 0.035
CUP_RADIUS = 0.035  # [m]
NEST_STEP = 0.02  # [m] a stacked cup adds this to the stack's height
TABLE_TOP = 0.90  # [m]
ROW_X = (0.42, 0.50, 0.58)  # [m] cup positions along each row
ROW_Y = {Side.RIGHT: -0.11, Side.LEFT: 0.11}  # [m]
GRIP_OFFSET = 0.055  # [m] palm centre from the cup's axis when gripping
GRIP_TOL = 0.02  # [m]
KNOCK_RADIUS = 0.06  # [m]
KNOCK_CLEARANCE = 0.01  # [m]
STACK_TOL = 0.025  # [m]
STACK_HEIGHT_TOL = 0.04  # [m]
LIFT = 0.14  # [m] carrying height above the rims
OUTWARD = {Side.LEFT: 1.0, Side.RIGHT: -1.0}


class Cups(Scenario):
    name = "cups"
    target_mode = "seeking"
    s_max = 5
    t_max = 120.0  # [s]

    def script(self) -> None:
        table = Box("front_table", (0.4, 0.7, 0.04), pose(0.52, 0.0, TABLE_TOP - 0.02), 0xB08850)
        z = TABLE_TOP + CUP_SIZE[2] / 2
        self.cups = {
            (side, i): Box(f"cup_{side.label}_{i}", CUP_SIZE, pose(x, ROW_Y[side], z), 0xC84A3A)
            for side in SIDES
            for i, x in enumerate(ROW_X)
        }
        self.objects = [table, *self.cups.values()]
        self.base = (Side.RIGHT, 0)
        self.state = {key: "standing" for key in self.cups}
        self.state[self.base] = "stacked"
        self.stack_height = 1  # cups in the stack
        self.held: dict[Side, tuple[Side, int] | None] = {Side.LEFT: None, Side.RIGHT: None}
        self.offsets: dict[tuple[Side, int], np.ndarray] = {}
        self.events: list[tuple[float, str, Side, tuple[Side, int]]] = []
        self.knocked = 0
        self.t_done = math.nan

        op = self.operator
        rest = op.start_position.copy()
        order = [(Side.LEFT, 0), (Side.RIGHT, 1), (Side.LEFT, 1), (Side.RIGHT, 2), (Side.LEFT, 2)]
        op.hold(1.0)
        base = self.cups[self.base].centre
        for n, (side, i) in enumerate(order, start=1):
            cup = self.cups[(side, i)].centre
            grip = cup + [0.0, OUTWARD[side] * GRIP_OFFSET, 0.0]
            above = grip + [0.0, 0.0, LIFT]
            seeking = f"{side.label}_hand_seeking"
            self.hands_to({side: above}, label=seeking, kind="seek", speed="reach", pause=0.1)
            self.hands_to({side: grip}, kind="reach_object", pause=0.25)
            self.events.append((op.duration - 0.1, "grip", side, (side, i)))
            top = base + [0.0, 0.0, NEST_STEP * n]
            over = top + [0.0, OUTWARD[side] * GRIP_OFFSET, LIFT]
            self.hands_to({side: grip + [0.0, 0.0, LIFT]}, kind="lift")
            self.hands_to({side: over}, kind="carry_cup")
            self.hands_to({side: over - [0.0, 0.0, LIFT]}, kind="place", pause=0.25)
            self.events.append((op.duration - 0.1, "release", side, (side, i)))
            self.hands_to({side: over}, kind="rise", pause=0.05)
            op.move({side: rest[side]}, kind="rest", pause=0.2)
        op.hold(0.5)

    def write(self, command: Command) -> None:
        T_ee, t = command.T_world_ee, command.t
        while self.events and self.events[0][0] <= t:
            _, event, side, key = self.events.pop(0)
            self._event(event, side, key, T_ee, t)
        for side in SIDES:
            key = self.held[side]
            if key is not None:
                self.cups[key].T_world_box = T_ee[side] @ self.offsets[key]
        self._knocks(T_ee)

    def _event(self, event: str, side: Side, key, T_ee: np.ndarray, t: float) -> None:
        cup = self.cups[key]
        if event == "grip" and self.state[key] == "standing":
            grip = cup.centre + [0.0, OUTWARD[side] * GRIP_OFFSET, 0.0]
            if np.linalg.norm(T_ee[side, :3, 3] - grip) <= GRIP_TOL:
                self.state[key], self.held[side] = "held", key
                in_hand = cup.T_world_box.copy()
                in_hand[:3, 3] = T_ee[side, :3, 3] - [0.0, OUTWARD[side] * GRIP_OFFSET, 0.0]
                self.offsets[key] = np.linalg.inv(T_ee[side]) @ in_hand
        elif event == "release" and self.held[side] == key:
            self.held[side] = None
            base = self.cups[self.base].centre
            top = base[2] + NEST_STEP * self.stack_height
            horizontal = float(np.linalg.norm(cup.centre[:2] - base[:2]))
            if horizontal <= STACK_TOL and abs(cup.centre[2] - top) <= STACK_HEIGHT_TOL:
                self.state[key] = "stacked"
                cup.T_world_box = pose(base[0], base[1], top)
                self.stack_height += 1
                if self.stack_height - 1 == self.s_max:
                    self.t_done = t
            else:
                self._fall(key)

    def _knocks(self, T_ee: np.ndarray) -> None:
        # (point, the cup it may touch): each hand may touch the cup it will grip next
        upcoming = {side: None for side in SIDES}
        for _, event, side, key in self.events:
            if event == "grip" and upcoming[side] is None:
                upcoming[side] = key
        sweepers = [(T_ee[side, :3, 3], upcoming[side]) for side in SIDES]
        sweepers += [(self.cups[k].centre, k) for k in self.held.values() if k is not None]
        for key, state in self.state.items():
            if state != "standing":
                continue
            axis = self.cups[key].centre
            rim = TABLE_TOP + CUP_SIZE[2] + KNOCK_CLEARANCE
            for p, allowed in sweepers:
                if allowed == key:
                    continue
                if p[2] < rim and np.linalg.norm(p[:2] - axis[:2]) < KNOCK_RADIUS:
                    self._fall(key)
                    self.knocked += 1
                    break

    def _fall(self, key) -> None:
        self.state[key] = "fallen"
        T = self.cups[key].T_world_box
        T[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]  # on its side
        T[2, 3] = TABLE_TOP + CUP_RADIUS

    def outcome(self) -> ScenarioOutcome:
        stacked = self.stack_height - 1
        return ScenarioOutcome(
            successes=stacked,
            s_max=self.s_max,
            time_s=self.t_done if stacked == self.s_max else self.t_max,
            t_max=self.t_max,
            metrics={
                "knocked_over": self.knocked,
                "fallen": sum(s == "fallen" for s in self.state.values()),
            },
        )
