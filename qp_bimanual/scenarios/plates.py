"""Study 2, self-handover: pick three plates with the right hand, pass each to the
left, and drop it into a rack on the left.

For each plate the operator makes the same five moves:
1. The right hand reaches fast for the plate on the right table (``right_hand_seeking``)
   and grips its near rim.
2. It brings the plate to the front.
3. The hands come together fast, ease up and meet at the operator's contact distance,
   and hold (``self_handover``). The operator feels their own hands meet, so this step
   is planned in their own frame: where the robot's hands end up depends on the
   operator-vs-robot size mismatch of the relative mapping.
4. The left hand takes the plate to its slot in the rack and lets go. The hands move
   apart, which ends the ``self_handover`` (docs/classifier/labelling.md).
5. The right hand goes back to rest.

The rules are checked at the moments the operator closes or opens a hand (the script
knows them). Their tolerances:
* **Grip**: the right end effector within GRIP_TOL of the plate's rim when the operator
  closes the right hand. The plate then follows it.
* **Pass**: the plate passes to the left hand only if, at some tick while the operator's
  hands are together, the robot's end effectors are at most PASS_DISTANCE apart. Palm
  centres that far apart still both reach a 22 cm plate's rim. Otherwise the right hand
  opens at the end of the handover and the plate falls.
* **Rack**: the left end effector within RACK_TOL of the plate's slot when the operator
  opens the left hand. Otherwise the plate misses the rack.

Success: plates in the rack (s of 3). Time: when the third plate went in.
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.hands import Side
from qp_bimanual.scenarios.base import Scenario, ScenarioOutcome
from qp_bimanual.scenarios.world import Box, pose

PLATES = 3
PLATE_SIZE = (0.22, 0.22, 0.015)  # [m] drawn as a thin square
TABLE_TOP = 0.90  # [m]
STACK = (0.46, -0.34)  # [m] plates on the right table (x, y)
HANDOVER_POINT = (0.42, -0.02, 1.08)  # [m] where the hands meet (between them)
RACK = (0.36, 0.36, 1.00)  # [m] first slot of the rack on the left
RACK_PITCH = 0.04  # [m] slot spacing along x
CONTACT_DISTANCE = 0.08  # [m] the operator's hand distance when the hands meet
GRIP_TOL = 0.03  # [m]
PASS_DISTANCE = 0.12  # [m]
RACK_TOL = 0.04  # [m]


class Plates(Scenario):
    name = "plates"
    target_mode = "self_handover"
    s_max = PLATES
    t_max = 120.0  # [s]

    def script(self) -> None:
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
        self.holder: list[Side | None] = [None] * PLATES
        self.state = ["stacked"] * PLATES
        self.events: list[tuple[float, str, int]] = []  # (time, event, plate)
        self.t_done = math.nan
        self.closest = [math.inf] * PLATES  # robot end-effector distance in the handover
        self._offset = [np.eye(4)] * PLATES
        self._window: list[tuple[float, float]] = [(math.inf, math.inf)] * PLATES
        self.rack_slots: list[np.ndarray] = []

        op = self.operator
        rest = op.start_position.copy()
        op.hold(1.0)
        meet = np.array(HANDOVER_POINT)
        for k, plate in enumerate(self.plates):
            rim = plate.centre + [-PLATE_SIZE[0] / 2, 0.0, 0.0]
            self.hands_to(
                {Side.RIGHT: rim}, label="right_hand_seeking", kind="seek", speed="reach", pause=0.3
            )
            self.events.append((op.duration - 0.1, "grip", k))
            self.hands_to({Side.RIGHT: meet + [0.0, -0.12, 0.0]}, kind="bring_back")
            seg = self.hands_meet(meet, CONTACT_DISTANCE, label="self_handover",
                                  kind="handover", speed="reach", pause=0.4)  # fmt: skip
            self._window[k] = (seg.start, op.duration)
            slot = np.array(RACK) + [RACK_PITCH * k, 0.0, 0.0]
            # the hands moving apart ends the handover (docs/classifier/labelling.md)
            self.hands_to({Side.LEFT: slot, Side.RIGHT: meet + [0.0, -0.15, -0.02]},
                          label="self_handover", kind="place", pause=0.3)  # fmt: skip
            self.events.append((op.duration - 0.1, "release", k))
            self.rack_slots.append(slot)
            op.move({Side.LEFT: rest[Side.LEFT] + [0.0, 0.05, 0.0]}, kind="rest", pause=0.1)
        op.move({Side.RIGHT: rest[Side.RIGHT], Side.LEFT: rest[Side.LEFT]}, kind="rest")
        op.hold(0.5)
        self.events.sort()

    def write(self, command: Command) -> None:
        T_ee, t = command.T_world_ee, command.t
        gap = float(np.linalg.norm(T_ee[0, :3, 3] - T_ee[1, :3, 3]))
        for k in range(PLATES):
            lo, hi = self._window[k]
            if lo <= t < hi:
                self.closest[k] = min(self.closest[k], gap)
            if lo <= t < hi and self.holder[k] == Side.RIGHT:
                if gap <= PASS_DISTANCE:  # the left hand takes it
                    self.holder[k] = Side.LEFT
                    self._offset[k] = np.linalg.inv(T_ee[Side.LEFT]) @ self.plates[k].T_world_box
            elif t >= hi and self.holder[k] == Side.RIGHT and self.state[k] == "held":
                self._drop(k)  # the right hand opened without the left holding it
        while self.events and self.events[0][0] <= t:
            _, event, k = self.events.pop(0)
            self._event(event, k, T_ee, t)
        for k, side in enumerate(self.holder):
            if side is not None:
                self.plates[k].T_world_box = T_ee[side] @ self._offset[k]

    def _event(self, event: str, k: int, T_ee: np.ndarray, t: float) -> None:
        plate = self.plates[k]
        if event == "grip" and self.state[k] == "stacked":
            rim = plate.centre + [-PLATE_SIZE[0] / 2, 0.0, 0.0]
            if np.linalg.norm(T_ee[Side.RIGHT, :3, 3] - rim) <= GRIP_TOL:
                self.state[k], self.holder[k] = "held", Side.RIGHT
                in_hand = plate.T_world_box.copy()
                in_hand[:3, 3] = T_ee[Side.RIGHT, :3, 3] + [PLATE_SIZE[0] / 2, 0.0, 0.0]
                self._offset[k] = np.linalg.inv(T_ee[Side.RIGHT]) @ in_hand
            else:
                self.state[k] = "missed"
        elif event == "release" and self.holder[k] == Side.LEFT:
            self.holder[k] = None
            slot = self.rack_slots[k]
            if np.linalg.norm(T_ee[Side.LEFT, :3, 3] - slot) <= RACK_TOL:
                self.state[k] = "racked"
                plate.T_world_box = pose(*slot)
                if sum(s == "racked" for s in self.state) == PLATES:
                    self.t_done = t
            else:
                self._drop(k)

    def _drop(self, k: int) -> None:
        self.holder[k] = None
        self.state[k] = "dropped"
        self.plates[k].T_world_box[2, 3] = PLATE_SIZE[2] / 2  # on the floor

    def outcome(self) -> ScenarioOutcome:
        racked = sum(s == "racked" for s in self.state)
        finite = [d for d in self.closest if math.isfinite(d)]
        return ScenarioOutcome(
            successes=racked,
            s_max=self.s_max,
            time_s=self.t_done if racked == PLATES else self.t_max,
            t_max=self.t_max,
            metrics={
                "states": ",".join(self.state),
                # the worst plate's closest approach of the robot's hands
                "closest_ee_distance_in_handover_mm": 1e3 * max(finite) if finite else math.nan,
            },
        )
