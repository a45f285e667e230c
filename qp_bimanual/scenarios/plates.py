"""Study 2, self-handover: pick three plates with the right hand, pass each to the
left, and drop it into a rack on the left.

For each plate the operator (closed loop):
1. reaches fast for the plate on the right table (``right_hand_seeking``), closes the
   right gripper on its near rim, and goes on only once it sees the plate held (a
   missed grasp is opened, backed off from and retried);
2. brings the plate to the front;
3. brings the hands together fast to their own contact distance (the person model's,
   0-6 cm: they feel their hands meet, so this is planned in their own frame; where the
   robot's hands end up depends on the operator-vs-robot size mismatch of the relative
   mapping) and closes the left gripper (``self_handover``); once it sees the left hand
   holding the plate it opens the right one (a left grasp that does not take is opened
   and tried again once);
4. takes the plate to its slot in the rack with the left hand, the right moving away
   (the hands moving apart ends the ``self_handover``, docs/classifier/labelling.md),
   and opens the left gripper;
5. the hands go back to rest.

The rules fire on the end effectors and gripper commands (``Command.grip``). Their
tolerances:
* **Grip**: when the right gripper closes, the top plate is taken if the right end
  effector is within GRIP_TOL of its rim.
* **Pass**: when the left gripper closes while the right holds the plate, the left takes
  it too if the robot's end effectors are at most PASS_DISTANCE apart (palm centres that
  far apart still both reach a 22 cm plate's rim). A plate the right lets go of that the
  left does not hold falls.
* **Rack**: when the left gripper opens, the plate goes into the free slot nearest the
  left end effector if that is within RACK_TOL; otherwise it misses the rack and falls.

Success: plates in the rack (s of 3). Time: when the third plate went in.
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.operators.closed_loop_operator import Grip, Hold, Move, Program, Reach, WaitUntil
from qp_bimanual.scenarios.base import Scenario, ScenarioOutcome
from qp_bimanual.scenarios.world import Box, pose

PLATES = 3
PLATE_SIZE = (0.22, 0.22, 0.015)  # [m] drawn as a thin square
TABLE_TOP = 0.90  # [m]
STACK = (0.46, -0.34)  # [m] plates on the right table (x, y)
HANDOVER_POINT = (0.42, -0.02, 1.08)  # [m] where the hands meet (between them)
RACK = (0.36, 0.36, 1.00)  # [m] first slot of the rack on the left
RACK_PITCH = 0.04  # [m] slot spacing along x
GRIP_TOL = 0.03  # [m]
PASS_DISTANCE = 0.12  # [m]
RACK_TOL = 0.04  # [m]
ATTEMPTS = 3  # grasps the operator tries per plate


class Plates(Scenario):
    name = "plates"
    target_mode = "self_handover"
    s_max = PLATES
    t_max = 120.0  # [s]

    def setup(self) -> None:
        table_r = Box(
            "right_table", (0.4, 0.35, 0.04), pose(0.5, -0.36, TABLE_TOP - 0.02), 0xB08850
        )
        rack = Box(
            "rack",
            (0.16, 0.06, 0.12),
            pose(RACK[0] + RACK_PITCH, RACK[1], RACK[2] - 0.06),
            0x707070,
        )
        heights = [TABLE_TOP + 0.01 + 0.016 * (PLATES - 1 - k) for k in range(PLATES)]
        self.plates = [
            Box(f"plate_{k}", PLATE_SIZE, pose(*STACK, z), 0xF0F0E8) for k, z in enumerate(heights)
        ]
        self.objects = [table_r, rack, *self.plates]
        # who holds each plate: frozenset of sides (empty: nobody)
        self.holders: list[frozenset[Side]] = [frozenset()] * PLATES
        self.state = ["stacked"] * PLATES
        self.rack_slots = [np.array(RACK) + [RACK_PITCH * k, 0.0, 0.0] for k in range(PLATES)]
        self.slot_free = [True] * PLATES
        self.t_done = math.nan
        self.pass_distance = [math.nan] * PLATES  # robot end-effector distance at the pass
        self.missed_grasps = 0
        self._offset = [np.eye(4)] * PLATES

    def observation(self) -> dict[str, object]:
        return {"state": list(self.state), "holders": list(self.holders)}

    def _rim(self, k: int) -> np.ndarray:
        return self.plates[k].centre + [-PLATE_SIZE[0] / 2, 0.0, 0.0]

    def reach_points(self) -> list[tuple[str, Side, np.ndarray]]:
        meet = np.array(HANDOVER_POINT)
        points = [("seek", Side.RIGHT, self._rim(k)) for k in range(PLATES)]
        points += [("handover", side, meet) for side in SIDES]
        return points + [("place", Side.LEFT, slot) for slot in self.rack_slots]

    def program(self) -> Program:
        op = self.operator
        meet = np.array(HANDOVER_POINT)
        contact = op.person.contact_distance_m
        yield Hold(1.0)
        for k in range(PLATES):
            held = False
            for attempt in range(ATTEMPTS):
                rim = self._rim(k)
                if attempt == 0:
                    yield Reach({Side.RIGHT: rim}, label="right_hand_seeking", kind="seek",
                                speed="reach", tol=0.5 * GRIP_TOL)  # fmt: skip
                else:
                    yield Reach({Side.RIGHT: rim}, kind="reach_object", tol=0.5 * GRIP_TOL)
                yield Grip((Side.RIGHT,), closed=True)
                held = yield WaitUntil(lambda seen, k=k: Side.RIGHT in seen["holders"][k])
                if held:
                    break
                yield Grip((Side.RIGHT,), closed=False)
                yield Reach({Side.RIGHT: rim + [0.0, 0.0, 0.05]}, kind="back_off", tol=0.02)
            if not held:
                yield Move({Side.RIGHT: op.rest[Side.RIGHT]}, kind="rest")
                continue
            yield Reach({Side.RIGHT: meet + [0.0, -0.12, 0.0]}, kind="bring_back", tol=0.03)
            # the hands meet by feel, about the midpoint the person believes maps to `meet`
            centre = 0.5 * sum(op.belief.hand_for(meet, side) for side in (Side.LEFT, Side.RIGHT))
            half = np.array([0.0, 0.5 * contact, 0.0])
            targets = {Side.RIGHT: centre - half, Side.LEFT: centre + half}
            yield Move(targets, label="self_handover", kind="handover", speed="reach")
            taken = False
            for _ in range(2):
                yield Grip((Side.LEFT,), closed=True, label="self_handover")
                taken = yield WaitUntil(
                    lambda seen, k=k: Side.LEFT in seen["holders"][k], label="self_handover"
                )
                if taken:
                    break
                yield Grip((Side.LEFT,), closed=False, label="self_handover")
            yield Grip((Side.RIGHT,), closed=False, label="self_handover")
            if taken:
                away = meet + [0.0, -0.15, -0.02]
                yield Reach({Side.LEFT: self.rack_slots[k], Side.RIGHT: away},
                            label="self_handover", kind="place", tol=0.5 * RACK_TOL)  # fmt: skip
                yield Grip((Side.LEFT,), closed=False)
            yield Move({Side.LEFT: op.rest[Side.LEFT] + [0.0, 0.05, 0.0]}, kind="rest")
        yield Move({Side.RIGHT: op.rest[Side.RIGHT], Side.LEFT: op.rest[Side.LEFT]}, kind="rest")
        yield Hold(0.5)

    def rules(self, command: Command) -> None:
        T_ee = command.T_world_ee
        for k, holders in enumerate(self.holders):
            if holders:  # the plate follows the hand that took it last
                side = Side.LEFT if Side.LEFT in holders else Side.RIGHT
                self.plates[k].T_world_box = T_ee[side] @ self._offset[k]

    def gripper_closed(self, side: Side, command: Command) -> None:
        T_ee = command.T_world_ee
        if side == Side.RIGHT:
            k = next((k for k, s in enumerate(self.state) if s == "stacked"), None)
            if k is None or np.linalg.norm(T_ee[Side.RIGHT, :3, 3] - self._rim(k)) > GRIP_TOL:
                self.missed_grasps += 1
                return
            self.state[k], self.holders[k] = "held", frozenset({Side.RIGHT})
            in_hand = self.plates[k].T_world_box.copy()
            in_hand[:3, 3] = T_ee[Side.RIGHT, :3, 3] + [PLATE_SIZE[0] / 2, 0.0, 0.0]
            self._offset[k] = np.linalg.inv(T_ee[Side.RIGHT]) @ in_hand
            return
        k = next((k for k, h in enumerate(self.holders) if h == {Side.RIGHT}), None)
        if k is None:
            return
        gap = float(np.linalg.norm(T_ee[Side.LEFT, :3, 3] - T_ee[Side.RIGHT, :3, 3]))
        self.pass_distance[k] = gap
        if gap <= PASS_DISTANCE:
            self.holders[k] = frozenset(SIDES)
            self._offset[k] = np.linalg.inv(T_ee[Side.LEFT]) @ self.plates[k].T_world_box

    def gripper_opened(self, side: Side, command: Command) -> None:
        T_ee, t = command.T_world_ee, command.t
        for k, holders in enumerate(self.holders):
            if side not in holders:
                continue
            self.holders[k] = holders - {side}
            if self.holders[k]:
                continue  # the other hand still holds it
            if side == Side.RIGHT:
                self._drop(k)  # let go before the left took it
                continue
            free = [j for j in range(PLATES) if self.slot_free[j]]
            p = T_ee[Side.LEFT, :3, 3]
            j = min(free, key=lambda j: float(np.linalg.norm(p - self.rack_slots[j])))
            if np.linalg.norm(p - self.rack_slots[j]) <= RACK_TOL:
                self.state[k], self.slot_free[j] = "racked", False
                self.plates[k].T_world_box = pose(*self.rack_slots[j])
                if sum(s == "racked" for s in self.state) == PLATES:
                    self.t_done = t
            else:
                self._drop(k)

    def _drop(self, k: int) -> None:
        self.holders[k] = frozenset()
        self.state[k] = "dropped"
        self.plates[k].T_world_box[2, 3] = PLATE_SIZE[2] / 2  # on the floor

    def outcome(self) -> ScenarioOutcome:
        racked = sum(s == "racked" for s in self.state)
        passes = [d for d in self.pass_distance if math.isfinite(d)]
        return ScenarioOutcome(
            successes=racked,
            s_max=self.s_max,
            time_s=self.t_done if racked == PLATES else self.t_max,
            t_max=self.t_max,
            metrics={
                "states": ",".join(self.state),
                # the worst plate's robot end-effector distance when the left closed
                "pass_ee_distance_mm": 1e3 * max(passes) if passes else math.nan,
                "missed_grasps": self.missed_grasps,
                "operator_contact_distance_mm": 1e3 * self.operator.person.contact_distance_m,
            },
        )
