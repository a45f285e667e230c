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


def _history(p_working: np.ndarray, dt: float = DT) -> MotionHistory:
    """A history whose right goal follows ``p_working`` (n, 3); the left is still, and the
    end effectors' poses carry the sample index in their x (to read back which one)."""
    history = MotionHistory(HoldOnset())
    for k, p in enumerate(p_working):
        goal = np.tile(np.eye(4), (2, 1, 1))
        goal[Side.RIGHT, :3, 3] = p
        ee = np.tile(np.eye(4), (2, 1, 1))
        ee[:, 0, 3] = k
        history.record((k + 1) * dt, goal, ee)
    return history


def _still_then_moving(still: float, moving: float, speed: float = 0.15) -> np.ndarray:
    rng = np.random.default_rng(0)
    n_still, n_moving = round(still / DT), round(moving / DT)
    x = np.concatenate([np.zeros(n_still), speed * DT * np.arange(1, n_moving + 1)])
    p = np.zeros((len(x), 3))
    p[:, 1] = x
    return p + rng.normal(0.0, NOISE, p.shape)


def test_the_onset_is_the_end_of_the_last_long_pause() -> None:
    """Still for 1 s, then moving for 1.5 s: the onset found is within a speed window of
    the true one; the pause must be long (0.3 s pauses inside the movement do not count)."""
    p = _still_then_moving(1.0, 1.5)
    now = len(p) * DT
    k = _history(p).onset_index(Side.RIGHT, now)
    assert k is not None and abs(k - 100) <= 10, k  # the movement starts after sample 99

    # the same movement with two 0.3 s pauses in it: still the first onset
    moving = p[100:]
    pause = np.repeat(moving[50:51], 30, axis=0)
    paused = np.concatenate([p[:100], moving[:50], pause, moving[50:]])
    k = _history(paused).onset_index(Side.RIGHT, len(paused) * DT)
    assert k is not None and abs(k - 100) <= 10, k


def test_no_onset_when_the_hand_is_still_now_or_never_paused() -> None:
    p = _still_then_moving(1.0, 1.0)
    still_now = np.concatenate([p, np.repeat(p[-1:], 80, axis=0)])
    assert _history(still_now).onset_index(Side.RIGHT, len(still_now) * DT) is None
    moving = _still_then_moving(0.0, 3.0)
    assert _history(moving).onset_index(Side.RIGHT, len(moving) * DT) is None
    # the pause ended longer ago than the lookback (4 s)
    long = _still_then_moving(1.0, 4.5)
    assert _history(long).onset_index(Side.RIGHT, len(long) * DT) is None
    # a lost goal (NaN) is not a still one
    lost = p.copy()
    lost[:100] = np.nan
    assert _history(lost).onset_index(Side.RIGHT, len(lost) * DT) is None


def test_the_history_samples_every_10_ms_whatever_the_tick() -> None:
    """At 1 kHz the ring buffer still spans the lookback."""
    p = _still_then_moving(1.0, 1.5)
    fine = np.repeat(p, 10, axis=0)  # the same motion at 1 ms ticks
    k = _history(fine, dt=DT / 10).onset_index(Side.RIGHT, len(fine) * DT / 10)
    assert k is not None and abs(k - 100) <= 11, k


def test_bad_onset_settings_are_rejected() -> None:
    with pytest.raises(ConfigError, match="still_time"):
        HoldOnset(still_time=-1.0)
    with pytest.raises(ConfigError, match="max_gain"):
        HoldOnset(max_gain=True)
    with pytest.raises(ConfigError, match="return_speed"):
        HoldOnset(return_speed=float("nan"))
    with pytest.raises(ConfigError, match="lookback"):
        HoldOnset(lookback=0.5)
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
    for onset, expect_back in ((HoldOnset(), True), (None, False)):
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
    p_ee, _ = _drifting_hold(default_robot, HoldOnset(max_return=0.03), drift=0.3)
    at_recognition = p_ee[220]
    assert np.linalg.norm(at_recognition - p_ee[99]) > 0.045
    assert np.linalg.norm(p_ee[240:] - at_recognition, axis=1).max() < 0.003


def test_a_hold_recognised_at_the_onset_is_unchanged(default_robot) -> None:
    """Recognised as the working hand starts (as oracle labels are), the hold latches
    the pose at activation: the run is the one without the onset rule, tick for tick."""
    with_onset, _ = _drifting_hold(default_robot, HoldOnset(), drift=0.3, recognised=1.0)
    without, _ = _drifting_hold(default_robot, None, drift=0.3, recognised=1.0)
    np.testing.assert_array_equal(with_onset, without)
    assert np.linalg.norm(with_onset[300:] - with_onset[100], axis=1).max() < 0.003


def test_a_held_hand_that_moved_more_than_max_gain_is_kept(default_robot) -> None:
    """A held hand whose goal moved 0.3 times as far as the working hand's since the
    onset, with ``max_gain`` 0.25, was moved on purpose: the hold keeps it where it is at
    recognition (with the default 0.5 the same run brings it back: the test above)."""
    p_ee, _ = _drifting_hold(default_robot, HoldOnset(max_gain=0.25), drift=0.3)
    at_recognition = p_ee[220]
    assert np.linalg.norm(at_recognition - p_ee[99]) > 0.045
    assert np.linalg.norm(p_ee[240:] - at_recognition, axis=1).max() < 0.003


def test_the_rule_is_off_by_default_and_on_with_the_option() -> None:
    """``--hold-onset`` (RunSpec.hold_onset) switches it on; the default is the latch at
    activation (the populations' ablation: docs/study/README.md)."""
    from qp_bimanual.cli import build_parser
    from qp_bimanual.runs import RunSpec, build_controller

    assert AssistanceConfig().hold_onset is None
    for command in (["study", "breakfast"], ["ablate", "x.csv"], ["run", "breakfast"]):
        assert build_parser().parse_args([*command, "--hold-onset"]).hold_onset, command
    spec = RunSpec.from_args(build_parser().parse_args(["run", "breakfast", "--hold-onset"]))
    assert build_controller(spec).config.assistance.hold_onset == HoldOnset()
    assert build_controller(RunSpec()).config.assistance.hold_onset is None
