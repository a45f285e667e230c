"""Study 2, one hand seeking: stack six cups from two rows of three placed close
together, using both hands, without knocking the others over.

The first cup of the right row is the stack's base. The operator (closed loop) alternates
hands and moves the other five cups onto it, one at a time, the other hand resting. For
each cup the moving hand:
1. reaches fast to above the cup (``<side>_hand_seeking``) and goes down beside it,
   correcting until it sees the robot's hand at the cup;
2. closes the gripper, and lifts only once it sees the cup held; a missed grasp is
   opened, backed off from and retried (up to ATTEMPTS times per cup);
3. carries it over the stack (the height it sees), lowers it onto the top, opens the
   gripper and rises.

The rules fire on the robot's end effectors and gripper commands (``Command.grip``,
:class:`~qp_bimanual.scenarios.world.GripperEdges`). Their tolerances:
* **Grip**: when a gripper closes, the standing cup whose grip point (beside the cup,
  towards that hand's side) is nearest its end effector is taken if it is within
  GRIP_TOL. A gripper closed too early or too far away takes nothing.
* **Knock**: a standing cup (not held, not stacked) is knocked over when an end effector,
  or a carried cup, passes within KNOCK_RADIUS of its axis below its rim plus
  KNOCK_CLEARANCE. That is the cup's radius plus half a hand's thickness. A hand beside
  the cup at its grip point (within GRIP_TOL horizontally) is alongside it, not in it.
* **Stack**: when the gripper opens, the carried cup within STACK_TOL horizontally of
  the stack's axis and within STACK_HEIGHT_TOL of its top. Otherwise it falls over.

Success: cups stacked onto the base (s of 5). Time: when the fifth went on.
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.operators.closed_loop_operator import Grip, Hold, Move, Program, Reach, WaitUntil
from qp_bimanual.scenarios.base import Scenario, ScenarioOutcome
from qp_bimanual.scenarios.world import Box, pose

CUP_SIZE = (0.07, 0.07, 0.08)  # [m] drawn as a box; radius 0.035
CUP_RADIUS = 0.035  # [m]
NEST_STEP = 0.02  # [m] a stacked cup adds this to the stack's height
TABLE_TOP = 0.90  # [m]
ROW_X = (0.46, 0.54, 0.62)  # [m] along each row (the first clear of the ready pose)
ROW_Y = {Side.RIGHT: -0.11, Side.LEFT: 0.11}  # [m]
GRIP_OFFSET = 0.055  # [m] palm centre from the cup's axis when gripping
GRIP_TOL = 0.02  # [m]
KNOCK_RADIUS = 0.06  # [m]
KNOCK_CLEARANCE = 0.01  # [m]
STACK_TOL = 0.025  # [m]
STACK_HEIGHT_TOL = 0.04  # [m]
LIFT = 0.14  # [m] carrying height above the rims
OUTWARD = {Side.LEFT: 1.0, Side.RIGHT: -1.0}
ATTEMPTS = 3  # grasps the operator tries per cup


class Cups(Scenario):
    name = "cups"
    target_mode = "seeking"
    s_max = 5
    t_max = 120.0  # [s]

    def setup(self) -> None:
        table = Box("front_table", (0.4, 0.7, 0.04), pose(0.56, 0.0, TABLE_TOP - 0.02), 0xB08850)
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
        self.knocked = 0
        self.missed_grasps = 0
        self.t_done = math.nan

    def observation(self) -> dict[str, object]:
        return {
            "state": dict(self.state),
            "held": dict(self.held),
            "stack_height": self.stack_height,
        }

    def _grip_point(self, key: tuple[Side, int], side: Side) -> np.ndarray:
        return self.cups[key].centre + [0.0, OUTWARD[side] * GRIP_OFFSET, 0.0]

    def reach_points(self) -> list[tuple[str, Side, np.ndarray]]:
        points = []
        for side, i in self.cups:
            if (side, i) != self.base:
                points.append(("reach_object", side, self._grip_point((side, i), side)))
        over = self.cups[self.base].centre + [0.0, 0.0, NEST_STEP * self.s_max + LIFT]
        return points + [("carry_cup", side, over + [0.0, OUTWARD[side] * GRIP_OFFSET, 0.0])
                         for side in SIDES]  # fmt: skip

    def program(self) -> Program:
        op = self.operator
        order = [(Side.LEFT, 0), (Side.RIGHT, 1), (Side.LEFT, 1), (Side.RIGHT, 2), (Side.LEFT, 2)]
        yield Hold(1.0)
        base = self.cups[self.base].centre.copy()
        for side, i in order:
            key = (side, i)
            held = False
            for attempt in range(ATTEMPTS):
                if op.seen_state()["state"][key] != "standing":
                    break  # knocked over: nothing to take
                grip = self._grip_point(key, side)
                above = grip + [0.0, 0.0, LIFT]
                if attempt == 0:  # a retry starts from above the cup, where it backed off
                    yield Reach(
                        {side: above},
                        label=f"{side.label}_hand_seeking",
                        kind="seek",
                        speed="reach",
                        tol=0.5 * GRIP_TOL,
                    )
                yield Reach({side: grip}, kind="reach_object", tol=0.5 * GRIP_TOL)
                yield Grip((side,), closed=True)
                held = yield WaitUntil(lambda seen, s=side, k=key: seen["held"][s] == k)
                if held:
                    break
                yield Grip((side,), closed=False)
                yield Reach({side: above}, kind="back_off", tol=0.5 * GRIP_TOL)
            if held:
                height = op.seen_state()["stack_height"]
                top = base + [0.0, 0.0, NEST_STEP * height]
                over = top + [0.0, OUTWARD[side] * GRIP_OFFSET, LIFT]
                yield Reach({side: grip + [0.0, 0.0, LIFT]}, kind="lift", tol=0.03)
                yield Reach({side: over}, kind="carry_cup", tol=0.5 * STACK_TOL)
                yield Reach({side: over - [0.0, 0.0, LIFT]}, kind="place", tol=0.5 * STACK_TOL)
                yield Grip((side,), closed=False)
                yield Reach({side: over}, kind="rise", tol=0.03)
            yield Move({side: op.rest[side]}, kind="rest")
        yield Hold(0.5)

    def rules(self, command: Command) -> None:
        T_ee = command.T_world_ee
        for side in SIDES:
            key = self.held[side]
            if key is not None:
                self.cups[key].T_world_box = T_ee[side] @ self.offsets[key]
        self._knocks(T_ee)

    def gripper_closed(self, side: Side, command: Command) -> None:
        T_ee = command.T_world_ee
        standing = [key for key, state in self.state.items() if state == "standing"]
        if not standing:
            return
        p = T_ee[side, :3, 3]
        key = min(standing, key=lambda k: float(np.linalg.norm(p - self._grip_point(k, side))))
        if np.linalg.norm(p - self._grip_point(key, side)) > GRIP_TOL:
            self.missed_grasps += 1
            return
        self.state[key], self.held[side] = "held", key
        in_hand = self.cups[key].T_world_box.copy()
        in_hand[:3, 3] = p - [0.0, OUTWARD[side] * GRIP_OFFSET, 0.0]
        self.offsets[key] = np.linalg.inv(T_ee[side]) @ in_hand

    def gripper_opened(self, side: Side, command: Command) -> None:
        t = command.t
        key = self.held[side]
        if key is None:
            return
        self.held[side] = None
        cup = self.cups[key]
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
        rim = TABLE_TOP + CUP_SIZE[2] + KNOCK_CLEARANCE
        for key, state in self.state.items():
            if state != "standing":
                continue
            axis = self.cups[key].centre
            knocked = False
            for side in SIDES:
                p = T_ee[side, :3, 3]
                beside = np.linalg.norm((p - self._grip_point(key, side))[:2]) <= GRIP_TOL
                knocked |= (
                    not beside and p[2] < rim and np.linalg.norm(p[:2] - axis[:2]) < KNOCK_RADIUS
                )
            for held in self.held.values():
                if held is not None:
                    c = self.cups[held].centre
                    knocked |= c[2] < rim and np.linalg.norm(c[:2] - axis[:2]) < KNOCK_RADIUS
            if knocked:
                self._fall(key)
                self.knocked += 1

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
                "missed_grasps": self.missed_grasps,
            },
        )
