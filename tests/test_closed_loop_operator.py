"""The closed-loop operator (qp_bimanual.operators.closed_loop_operator), stepped against a
stand-in robot that follows the true mapping exactly (or stays frozen): it reaches
through a wrong belief of the mapping and corrects from what it sees, never sooner than
its visuomotor delay; a robot that does not move makes its reach fail at the timeout;
it reads object states one delay late; the trigger moves at the person's rate; the
still hand's mirror movement follows the documented law; a carry keeps the hands rigid;
the configuration is validated."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.operators import GeneratorConfig, OperatorStyle
from qp_bimanual.operators.closed_loop_operator import (
    Carry,
    ClosedLoopConfig,
    ClosedLoopOperator,
    ClosedLoopPerson,
    Grip,
    Hold,
    Move,
    Reach,
    WaitUntil,
)
from qp_bimanual.operators.mirror_movement import MIRROR_FADE

DT = 0.01  # [s]
EE0 = np.array([[0.40, 0.135, 1.075], [0.40, -0.135, 1.075]])  # [m] robot world


def _operator(seed: int = 0, mirror: float = 0.0, **person_changes) -> ClosedLoopOperator:
    """A person without tremor or drift (so that motion is the plan's alone)."""
    config = GeneratorConfig()
    style = OperatorStyle.sample(np.random.default_rng(seed), config)
    style = dataclasses.replace(
        style, tremor_amplitude=0.0, rotation_tremor=0.0, drift_amplitude=0.0, rotation_drift=0.0
    )
    person = ClosedLoopPerson.sample(np.random.default_rng([seed, 1]), ClosedLoopConfig())
    person = dataclasses.replace(person, **person_changes)
    T0 = np.tile(np.eye(4), (2, 1, 1))
    T0[:, :3, 3] = EE0
    return ClosedLoopOperator(
        style, person, seed, T0, np.eye(3), 1.0, 30.0, config, mirror_coupling=mirror
    )


def _run(op, program, robot: str = "follow", state=lambda t: {}, duration: float = 30.0):
    """Step ``op`` through ``program`` against a robot that follows the true mapping
    (R = I, s = 1) or is ``frozen``; returns (times, hand positions, grips)."""
    op.start(program)
    times, hands, grips, H0 = [], [], [], None
    for k in range(int(round(duration / DT))):
        t = k * DT
        frame = op.frame_at(t)
        H0 = frame.position.copy() if H0 is None else H0
        T = np.tile(np.eye(4), (2, 1, 1))
        T[:, :3, 3] = EE0 + (frame.position - H0 if robot == "follow" else 0.0)
        op.observe(t, T, state(t))
        times.append(t)
        hands.append(frame.position.copy())
        grips.append(frame.grip.copy())
        if op.finished:
            break
    return np.array(times), np.array(hands), np.array(grips)


def test_a_reach_arrives_through_a_wrong_belief_by_correcting_what_it_sees() -> None:
    """Scale +15 %, 10° rotation, 3 cm origin error: the first submovement misses by
    more than the tolerance; the corrected reach ends with the robot's hand within it."""
    R_error = np.array([[1.0, 0.0, 0.0], [0.0, 0.985, -0.174], [0.0, 0.174, 0.985]])
    op = _operator(
        scale_error=0.15, R_error=R_error, origin_error=np.array([0.03, 0.0, 0.0]),
        aim_error_m=0.0, perception_noise_m=0.0, adaptation_rate=0.0,
    )  # fmt: skip
    target = EE0[Side.RIGHT] + [0.12, -0.05, -0.10]
    results: list[bool] = []

    def program():
        results.append((yield Move({Side.RIGHT: op.start_position[Side.RIGHT] + [0, 0, 0.01]})))
        results.append((yield Reach({Side.RIGHT: target}, tol=0.005, timeout=8.0)))

    t, hands, _ = _run(op, program())
    robot = EE0[Side.RIGHT] + hands[:, Side.RIGHT] - hands[0, Side.RIGHT]
    assert results == [True, True]
    reach = op.log[1]
    # the primary submovement alone (planned from the seen rest through the wrong belief)
    first_stop = next(
        i for i in range(1, len(t))
        if t[i] > reach.start + 0.35 and np.linalg.norm(hands[i] - hands[i - 1]) < 1e-6
    )  # fmt: skip
    assert np.linalg.norm(robot[first_stop] - target) > 0.01
    end = int(round(reach.end / DT))
    assert np.linalg.norm(robot[end] - target) <= 0.005


def test_it_corrects_no_sooner_than_its_visuomotor_delay() -> None:
    """The corrective submovement starts one visuomotor delay (plus the robot's time to
    be seen still) after the primary one stopped, never before."""
    for delay in (0.1, 0.25):
        op = _operator(visuomotor_delay_s=delay, aim_error_m=0.0, scale_error=0.15)
        target = EE0[Side.RIGHT] + [0.1, 0.0, 0.0]
        _, hands, _ = _run(op, iter([Reach({Side.RIGHT: target}, tol=0.003)]), duration=6.0)
        moving = np.linalg.norm(np.diff(hands[:, Side.RIGHT], axis=0), axis=1) > 1e-7
        starts = np.flatnonzero(moving[1:] & ~moving[:-1]) + 1
        stops = np.flatnonzero(~moving[1:] & moving[:-1]) + 1
        assert len(starts) >= 1 and len(stops) >= 1  # primary, then a correction
        assert (starts[0] - stops[0]) * DT >= delay - DT


def test_a_frozen_robot_makes_the_reach_fail_at_its_timeout() -> None:
    op = _operator()
    results: list[bool] = []

    def program():
        results.append((yield Reach({Side.LEFT: EE0[Side.LEFT] + [0.1, 0.0, 0.0]}, timeout=2.0)))

    _run(op, program(), robot="frozen", duration=5.0)
    assert results == [False]
    record = op.log[0]
    assert not record.ok and record.end - record.start == pytest.approx(2.0, abs=DT)


def test_it_sees_object_states_one_delay_late() -> None:
    op = _operator(visuomotor_delay_s=0.2)
    results: list[bool] = []

    def program():
        results.append((yield WaitUntil(lambda seen: seen["done"], timeout=5.0)))

    _run(op, program(), state=lambda t: {"done": t >= 1.0}, duration=3.0)
    assert results == [True]
    assert op.log[0].end == pytest.approx(1.2, abs=1.5 * DT)


def test_the_trigger_moves_at_the_persons_rate_and_reaches_the_frames() -> None:
    op = _operator(trigger_time_s=0.3)
    program = iter([Hold(0.2), Grip((Side.RIGHT,), closed=True), Hold(0.2)])
    t, _, grips = _run(op, program, duration=2.0)
    assert np.all(grips[:, Side.LEFT] == 0.0)
    closing = t[(grips[:, Side.RIGHT] > 0.0) & (grips[:, Side.RIGHT] < 1.0)]
    assert closing.max() - closing.min() == pytest.approx(0.3, abs=2 * DT)
    assert grips[-1, Side.RIGHT] == 1.0


def test_the_still_hand_mirrors_the_working_hand_and_fades_after() -> None:
    """While the right hand moves and the left stays, the left is displaced by
    k·M·(the right hand's displacement), M = diag(1, −1, 1); after the run it fades out
    over MIRROR_FADE."""
    k = 0.2
    op = _operator(mirror=k)
    start = op.start_position
    move = np.array([0.08, -0.05, 0.06])
    program = iter([Move({Side.RIGHT: start[Side.RIGHT] + move}), Hold(0.3),
                    Move({s: start[s] for s in SIDES}), Hold(1.0)])  # fmt: skip
    t, hands, _ = _run(op, program, duration=6.0)
    end_hold = int(round(op.log[1].end / DT)) - 1
    np.testing.assert_allclose(
        hands[end_hold, Side.LEFT] - start[Side.LEFT], k * np.array([1, -1, 1]) * move, atol=1e-9
    )
    back = op.log[2].start
    faded = int(round((back + MIRROR_FADE) / DT)) + 1
    assert np.linalg.norm(hands[-1, Side.LEFT] - start[Side.LEFT]) < 1e-9
    assert t[faded] >= back + MIRROR_FADE


def test_a_carry_moves_the_hands_as_one_rigid_object() -> None:
    op = _operator(aim_error_m=0.0)
    target = EE0.mean(axis=0) + [0.05, 0.15, 0.08]
    program = iter([Carry(target, turn=np.array([0.0, 0.0, 0.5]), tol=0.01)])
    _, hands, _ = _run(op, program, duration=10.0)
    gap = np.linalg.norm(hands[:, Side.LEFT] - hands[:, Side.RIGHT], axis=1)
    assert np.ptp(gap) < 1e-9
    assert op.log[0].ok
    robot_mid = EE0.mean(axis=0) + hands[-1].mean(axis=0) - hands[0].mean(axis=0)
    assert np.linalg.norm(robot_mid - target) <= 0.01 + 0.006  # tolerance + perception


def test_same_seed_same_motion_other_seed_other_person() -> None:
    target = {Side.LEFT: EE0[Side.LEFT] + [0.1, 0.05, 0.0]}
    a = _run(_operator(seed=3), iter([Reach(target)]), duration=4.0)[1]
    b = _run(_operator(seed=3), iter([Reach(target)]), duration=4.0)[1]
    c = _run(_operator(seed=4), iter([Reach(target)]), duration=4.0)[1]
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_people_are_drawn_inside_the_documented_ranges() -> None:
    config = ClosedLoopConfig()
    rng = np.random.default_rng(0)
    for _ in range(200):
        p = ClosedLoopPerson.sample(rng, config)
        d = p.to_dict()
        assert 0.10 <= p.visuomotor_delay_s <= 0.25 and abs(p.scale_error) <= 0.15
        assert d["R_error_deg"] <= 10.0 + 1e-9 and d["origin_error_m"] <= 0.03 + 1e-12
        assert 0.0 <= p.contact_distance_m <= 0.06
        assert math.isclose(np.linalg.det(p.R_error), 1.0)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"visuomotor_delay_s": (0.1, 0.9)}, r"visuomotor_delay_s must be a range .* <= 0\.5"),
        ({"scale_error": (0.2, 0.1)}, "scale_error must be a range"),
        ({"contact_distance_m": (0.0, math.nan)}, "contact_distance_m must be a range"),
        ({"settle_speed_m_s": -1.0}, r"settle_speed_m_s must be in \(0, 0\.5\]"),
    ],
)
def test_a_configuration_outside_its_documented_ranges_is_a_clear_error(changes, message) -> None:
    with pytest.raises(ConfigError, match=message):
        ClosedLoopConfig(**changes)


def test_a_program_that_yields_something_else_is_a_clear_error() -> None:
    op = _operator()
    with pytest.raises(ConfigError, match="not a step"):
        _run(op, iter(["reach the cup"]), duration=0.1)


def _alternating(k: float, label: str = "null"):
    """The left hand works, then at once the right: (times, hands)."""
    op = _operator(seed=5, mirror=k)
    start = op.start_position
    program = iter([
        Hold(0.3),
        Move({Side.LEFT: start[Side.LEFT] + [0.25, 0.05, 0.1]}, label=label, pause=0.0),
        Move({Side.RIGHT: start[Side.RIGHT] + [0.25, -0.05, 0.1]}, label=label),
        Hold(1.0),
    ])  # fmt: skip
    return _run(op, program, duration=8.0)[:2]


def test_mirror_movement_follows_the_motor_plan_never_the_labels_and_never_snaps() -> None:
    """The same motion labelled as a hold or as null is disturbed the same, sample for
    sample; when the other hand starts its own run at once, the first still hand's
    offset fades out (a snap would read as a tracker jump)."""
    _, as_null = _alternating(0.3)
    _, as_hold = _alternating(0.3, label="left_hand_fixed")
    np.testing.assert_array_equal(as_null, as_hold)
    _, still = _alternating(0.0)
    assert np.abs(as_null - still).max() > 0.05  # the disturbance is there
    steps = np.linalg.norm(np.diff(as_null, axis=0), axis=2)
    assert steps.max() < 0.02  # [m] per 10 ms: nothing near a 2 m/s jump
    with pytest.raises(ConfigError, match="mirror_coupling must be in"):
        _operator(mirror=1.5)
