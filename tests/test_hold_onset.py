"""A hold back-dated to the working hand's movement onset (qp_bimanual/hold_onset.py)."""

from __future__ import annotations

import numpy as np
import pytest

from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import Side
from qp_bimanual.hold_onset import HoldOnset, MotionHistory
from qp_bimanual.policy import AssistanceConfig
from tests.conftest import REST_HANDS, hand_frame

DT = 0.01  # [s]
NOISE = 2e-4  # [m] tracker noise per sample


def _history(p_working: np.ndarray, dt: float = DT, p_held: np.ndarray | None = None):
    """A history whose right goal follows ``p_working`` (n, 3) and whose left (held) goal
    follows ``p_held`` (default: still at the origin); each end effector is at its goal."""
    history = MotionHistory(HoldOnset())
    held = np.zeros_like(p_working) if p_held is None else p_held
    for k, (p, q) in enumerate(zip(p_working, held, strict=True)):
        goal = np.tile(np.eye(4), (2, 1, 1))
        goal[Side.RIGHT, :3, 3] = p
        goal[Side.LEFT, :3, 3] = q
        history.record((k + 1) * dt, goal, goal.copy())
    return history


def _onset(history: MotionHistory, now: float) -> int | None:
    """The onset index for a hold of the left hand, its end effector where it is now."""
    T_now = np.eye(4)
    T_now[:3, 3] = history._ordered()[2][-1, Side.LEFT, :3, 3]
    return history.onset_index(Side.LEFT, now, T_now)


def _still_then_moving(still: float, moving: float, speed: float = 0.15) -> np.ndarray:
    rng = np.random.default_rng(0)
    n_still, n_moving = round(still / DT), round(moving / DT)
    x = np.concatenate([np.zeros(n_still), speed * DT * np.arange(1, n_moving + 1)])
    p = np.zeros((len(x), 3))
    p[:, 1] = x
    return p + rng.normal(0.0, NOISE, p.shape)


def test_the_onset_is_the_end_of_the_pause_before_the_movement() -> None:
    """Still for 1 s, then moving for 1.5 s: the onset found is within a speed window of
    the true one. With two 0.35 s pauses inside the movement (the pauses between a
    reach's submovements) it is still the first one: the walk passes over them."""
    p = _still_then_moving(1.0, 1.5)
    k = _onset(_history(p), len(p) * DT)
    assert k is not None and abs(k - 100) <= 10, k  # the movement starts after sample 99

    moving = p[100:]
    pause = np.repeat(moving[50:51], 35, axis=0)
    paused = np.concatenate(
        [
            p[:100],
            moving[:50],
            pause,
            moving[50:100],
            pause + moving[100] - moving[50],
            moving[100:],
        ]
    )
    history = _history(paused)
    assert len(history.pause_ends(Side.RIGHT, len(paused) * DT)) == 3  # all three are pauses
    k = _onset(history, len(paused) * DT)
    assert k is not None and abs(k - 100) <= 10, k

    # an earlier movement and a rest of 0.8 s before this one: the walk stops at the rest
    earlier = _still_then_moving(0.5, 0.3)
    rest = np.repeat(earlier[-1:], 80, axis=0)
    rested = np.concatenate([earlier, rest, paused[100:] + earlier[-1]])
    k = _onset(_history(rested), len(rested) * DT)
    assert k is not None and abs(k - 160) <= 10, k  # the rest ends after sample 159


def test_the_walk_stops_where_the_held_hand_moved_on_purpose() -> None:
    """The held hand is put in place (12 cm) while the working hand moves a little with
    it, both pause 0.7 s, then the working hand approaches (15 cm): the onset is the end
    of that pause, not the earlier one before the placement (the held hand moved farther
    than ``max_return`` and more than ``max_gain`` of the working hand since)."""
    rng = np.random.default_rng(1)
    n = 300
    t = np.arange(n) * DT
    held = np.zeros((n, 3))
    held[:, 0] = 0.12 * np.clip((t - 1.0) / 0.4, 0.0, 1.0)  # placed during 1.0-1.4 s
    working = np.zeros((n, 3))
    working[:, 0] = 0.03 * np.clip((t - 1.0) / 0.4, 0.0, 1.0)  # its sympathetic part
    working[:, 1] = 0.15 * np.clip((t - 2.1) / 0.9, 0.0, 1.0)  # the approach from 2.1 s
    working += rng.normal(0.0, NOISE, working.shape)
    history = _history(working, p_held=held)
    assert len(history.pause_ends(Side.RIGHT, n * DT)) == 2
    k = _onset(history, n * DT)
    assert k is not None and abs(k - 210) <= 10, k


def test_no_onset_when_the_hand_never_paused_or_was_still_throughout() -> None:
    p = _still_then_moving(1.0, 1.0)
    # still now, after a movement: the pause going on is not one, the one before it is
    still_now = np.concatenate([p, np.repeat(p[-1:], 80, axis=0)])
    k = _onset(_history(still_now), len(still_now) * DT)
    assert k is not None and abs(k - 100) <= 10, k
    still = np.repeat(p[:1], 300, axis=0)
    assert _onset(_history(still), len(still) * DT) is None
    moving = _still_then_moving(0.0, 3.0)
    assert _onset(_history(moving), len(moving) * DT) is None
    # the pause ended longer ago than the lookback (4 s)
    long = _still_then_moving(1.0, 4.5)
    assert _onset(_history(long), len(long) * DT) is None
    # a lost goal (NaN) is not a still one
    lost = p.copy()
    lost[:100] = np.nan
    assert _onset(_history(lost), len(lost) * DT) is None


def test_the_history_samples_every_10_ms_whatever_the_tick() -> None:
    """At 1 kHz the ring buffer still spans the lookback."""
    p = _still_then_moving(1.0, 1.5)
    fine = np.repeat(p, 10, axis=0)  # the same motion at 1 ms ticks
    k = _onset(_history(fine, dt=DT / 10), len(fine) * DT / 10)
    assert k is not None and abs(k - 100) <= 11, k


def test_bad_onset_settings_are_rejected() -> None:
    with pytest.raises(ConfigError, match="still_time"):
        HoldOnset(still_time=-1.0)
    with pytest.raises(ConfigError, match="max_gain"):
        HoldOnset(max_gain=True)
    with pytest.raises(ConfigError, match="rest_time"):
        HoldOnset(rest_time=0.2)
    with pytest.raises(ConfigError, match="given_actions"):
        HoldOnset(given_actions=1)
    with pytest.raises(ConfigError, match="return_speed"):
        HoldOnset(return_speed=float("nan"))
    with pytest.raises(ConfigError, match="lookback"):
        HoldOnset(lookback=0.35)
    with pytest.raises(ConfigError, match="hold_onset"):
        AssistanceConfig(hold_onset=0.6)


def _drifting_hold(
    robot, hold_onset: HoldOnset | None, drift: float, recognised: float = 2.2, seed: int = 0
):
    """Both hands still for 1 s; then the left hand reaches toward the right at 0.15 m/s
    while the right follows it sympathetically (``drift`` of the left's displacement,
    in y) for 1.2 s; the hold is recognised at ``recognised`` [s] (null before it) and
    lasts until 3.7 s while the left keeps working and the right stays.
    Returns the right end effector's positions (n, 3) [m] and the joint velocities."""
    config = ControllerConfig(assistance=AssistanceConfig(hold_onset=hold_onset))
    controller = SharedController(robot, config)
    rng = np.random.default_rng(seed)
    hands = REST_HANDS.copy()
    p_ee, dq = [], []
    for k in range(370):
        t = k * DT
        approach = 0.15 * max(0.0, min(t, 2.2) - 1.0)  # [m] the left's displacement
        hands[Side.LEFT] = REST_HANDS[Side.LEFT] + [0.02 * np.sin(3 * t) * (t > 2.2), -approach, 0]
        hands[Side.RIGHT] = REST_HANDS[Side.RIGHT] + [0.0, -drift * approach, 0.0]
        label = "right_hand_fixed" if t >= recognised else "null"
        command = controller.step(hand_frame(t, hands + rng.normal(0, NOISE, (2, 3))), action=label)
        p_ee.append(controller.T_world_ee[Side.RIGHT, :3, 3].copy())
        dq.append(command.dq)
    return np.array(p_ee), np.array(dq)


def test_a_late_hold_returns_the_held_hand_to_its_pose_at_the_onset(default_robot) -> None:
    """With the hold recognised 1.2 s late, the held end effector is brought back to
    within 3 mm of where it was when the working hand started (it had drifted 5 cm), no
    faster than ``return_speed`` (0.1 m/s; +10 % for the tracking around it), and held
    there; latched at recognition (``hold_onset=None``) it stays where it drifted to.
    Joint velocities stay within limits throughout."""
    late = HoldOnset(given_actions=True)  # the hold is given here, at a known time
    for onset, expect_back in ((late, True), (None, False), (HoldOnset(), False)):
        p_ee, dq = _drifting_hold(default_robot, onset, drift=0.3)
        drift = np.linalg.norm(p_ee[219] - p_ee[99])
        assert drift > 0.045, drift  # 30 % of the left's 18 cm
        off = np.linalg.norm(p_ee[320:] - p_ee[99], axis=1)  # 1 s after recognition on
        if expect_back:
            assert off.max() < 0.003, off.max()
            speed = np.linalg.norm(np.diff(p_ee[220:], axis=0), axis=1) / DT
            assert speed.max() < 1.1 * onset.return_speed, speed.max()
        else:
            assert off.min() > 0.9 * drift, (off.min(), drift)
        assert np.all(np.abs(dq) <= default_robot.v_max + 1e-9)


def test_a_hold_is_not_brought_back_from_farther_than_max_return(default_robot) -> None:
    """A held hand farther than ``max_return`` from its onset pose was moved there on
    purpose: the hold keeps it where it is at recognition."""
    p_ee, _ = _drifting_hold(
        default_robot, HoldOnset(max_return=0.03, given_actions=True), drift=0.3
    )
    at_recognition = p_ee[220]
    assert np.linalg.norm(at_recognition - p_ee[99]) > 0.045
    assert np.linalg.norm(p_ee[240:] - at_recognition, axis=1).max() < 0.003


def test_a_hold_recognised_at_the_onset_is_unchanged(default_robot) -> None:
    """Recognised as the working hand starts (as oracle labels are), the hold latches
    the pose at activation: the run is the one without the onset rule, tick for tick."""
    late = HoldOnset(given_actions=True)
    with_onset, _ = _drifting_hold(default_robot, late, drift=0.3, recognised=1.0)
    without, _ = _drifting_hold(default_robot, None, drift=0.3, recognised=1.0)
    np.testing.assert_array_equal(with_onset, without)
    assert np.linalg.norm(with_onset[300:] - with_onset[100], axis=1).max() < 0.003


def test_a_held_hand_that_moved_more_than_max_gain_is_kept(default_robot) -> None:
    """A held hand whose goal moved 0.3 times as far as the working hand's since the
    onset, with ``max_gain`` 0.25, was moved on purpose: the hold keeps it where it is at
    recognition (with the default 0.5 the same run brings it back: the test above)."""
    p_ee, _ = _drifting_hold(default_robot, HoldOnset(max_gain=0.25, given_actions=True), drift=0.3)
    at_recognition = p_ee[220]
    assert np.linalg.norm(at_recognition - p_ee[99]) > 0.045
    assert np.linalg.norm(p_ee[240:] - at_recognition, axis=1).max() < 0.003


def test_only_recognised_holds_are_back_dated_and_the_rule_is_opt_in(default_robot) -> None:
    """The controller tells the policy whether its action was recognised (the classifier
    decided) or given; ``--hold-onset`` (RunSpec.hold_onset) switches the rule on, the
    default is the latch at activation (the populations' ablation: docs/study/README.md)."""
    from qp_bimanual.classifier import ActionClassifier
    from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL
    from qp_bimanual.cli import build_parser
    from qp_bimanual.runs import RunSpec, build_controller

    controller = SharedController(
        default_robot, ControllerConfig(), ActionClassifier.load(DEFAULT_MODEL)
    )
    seen = []
    step = controller.policy.step

    def spy(*args, **kwargs):
        seen.append(args[-1])  # recognised
        return step(*args, **kwargs)

    controller.policy.step = spy
    controller.step(hand_frame(0.0, REST_HANDS))
    controller.step(hand_frame(0.01, REST_HANDS), action="right_hand_fixed")
    assert seen == [True, False]

    assert AssistanceConfig().hold_onset is None
    assert build_controller(RunSpec()).config.assistance.hold_onset is None
    for command in (["study", "breakfast"], ["ablate", "x.csv"], ["run", "breakfast"]):
        assert not build_parser().parse_args(command).hold_onset, command
        assert build_parser().parse_args([*command, "--hold-onset"]).hold_onset, command
    args = build_parser().parse_args(["run", "breakfast", "--hold-onset"])
    assert build_controller(RunSpec.from_args(args)).config.assistance.hold_onset == HoldOnset()
