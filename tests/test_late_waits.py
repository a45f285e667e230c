"""The two late recoveries of the 10⁶-tick fuzz benchmark (``benchmarks/fuzz_ticks.py``,
shipped LSTM, before the posture fade and the coordinated braking path), replayed
through the controller: each wait's first configuration and step and the goals of its
ticks, as the fuzz recorded them after retargeting (``tests/data/fuzz_late_waits.npz``).

* ``joint_limits`` (seed 0, after the clutch burst ending at tick 348,395): the right arm
  stretched at two joint limits while its goal moves away; the way out turns the waist
  away from the ready posture, which the posture pull resisted.
* ``standoff`` (seed 1, after the far-reach burst ending at tick 398,575): the left arm
  near the other arm; braking every joint at its limit bends toward the other body,
  so the safety stage replaced every other command by a braking step.

Each is run with the shipped settings and with the mechanism turned off (the negative
control, which must stay late), and never comes below the margin."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.hands import HandFrame
from qp_bimanual.policy import MimicryWeights
from qp_bimanual.retargeting import RetargetOutput
from qp_bimanual.safety import CLEARANCE_TOLERANCE, ClearanceMonitor

WAITS = np.load(Path(__file__).parent / "data" / "fuzz_late_waits.npz")
DEADLINE = 50  # [ticks] the fuzz's recovery time, 0.5 s
TOLERANCE = (0.010, math.radians(5.0))  # [m], [rad] the fuzz's "tracking again"


def _replay(robot, name: str, config: ControllerConfig) -> tuple[int, SharedController, float]:
    """(ticks until both arms are within the tolerance of their goals, the controller,
    the least exact clearance [m]) of the recorded wait ``name``. The recorded goals
    replace the retargeter's output (they were recorded after it); everything after it
    is the controller's own step."""
    controller = SharedController(robot, config, None)
    # moving, as the wait began
    controller.reset(WAITS[f"{name}_q0"], WAITS[f"{name}_step0"] / config.dt)
    goals = WAITS[f"{name}_goals"]
    both = np.ones(2, dtype=bool)
    neither = np.zeros(2, dtype=bool)
    tick_goal = {}

    def recorded(frame: HandFrame, T_world_ee: np.ndarray) -> RetargetOutput:
        T = tick_goal["T"]
        return RetargetOutput(T.copy(), T.copy(), both, neither, neither, both, False)

    controller.retargeter.update = recorded
    frame = HandFrame(0.0, np.zeros((2, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (2, 1)), both)
    exact = ClearanceMonitor(robot)
    reached, lowest = None, math.inf
    for k, T in enumerate(goals, start=1):
        tick_goal["T"] = T
        command = controller.step(frame, k * controller.config.dt, "null")
        lowest = min(lowest, exact.clearance_at(command.q))
        d = command.diagnostics
        on_goal = (
            d.position_error_m.max() <= TOLERANCE[0]
            and d.orientation_error_rad.max() <= TOLERANCE[1]
        )
        if on_goal and reached is None:
            reached = k
    return (len(goals) + 1 if reached is None else reached), controller, lowest


@pytest.mark.parametrize(
    ("name", "off"),
    [
        ("joint_limits", ControllerConfig(weights=MimicryWeights(posture_fade=None))),
        ("standoff", ControllerConfig(coordinated_braking=False)),
    ],
)
def test_a_late_wait_of_the_fuzz_now_recovers_in_time(default_robot, name, off) -> None:
    """Shipped: within 0.4 s (measured 0.38 s and 0.34 s). Mechanism off: later than
    1.0 s and 0.6 s (measured 1.40 s and 0.67 s). The margin holds throughout."""
    ticks, controller, lowest = _replay(default_robot, name, ControllerConfig())
    ticks_off, controller_off, lowest_off = _replay(default_robot, name, off)
    assert ticks <= 0.8 * DEADLINE, (name, ticks)
    assert ticks_off > {"joint_limits": 2.0, "standoff": 1.2}[name] * DEADLINE, (name, ticks_off)
    floor = controller.self_collision.margin - CLEARANCE_TOLERANCE
    assert min(lowest, lowest_off) >= floor
    if name == "standoff":
        # the braking steps that held the arm back are (nearly) gone
        assert controller_off.stats.clearance_fallbacks >= 10
        assert (
            controller.stats.clearance_fallbacks <= 0.25 * controller_off.stats.clearance_fallbacks
        )
        assert controller.stats.coordinated_brakes > 10
