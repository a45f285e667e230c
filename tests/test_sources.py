"""Replay and scripted hand sources."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qp_bimanual.actions import ACTION_LABELS
from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import pose_from_pos_quat, pose_inverse
from qp_bimanual.hands import HandSource, Side
from qp_bimanual.input import (
    SCRIPT_PERIOD,
    HandTrajectory,
    ReplaySource,
    ScriptedBimanualSource,
    min_jerk,
    read_trajectory,
    write_trajectory,
)

TIMES = np.array([0.0, 0.1, 0.2, 0.5, 0.6])


def make_trajectory(t: np.ndarray = TIMES) -> HandTrajectory:
    n = len(t)
    position = np.zeros((n, 2, 3))
    position[:, :, 0] = np.arange(n)[:, None]  # x encodes the sample index
    quaternion = np.tile([0.0, 0.0, 0.0, 1.0], (n, 2, 1))
    return HandTrajectory.from_arrays(t, position, quaternion, ["null"] * n)


# --------------------------------------------------------------------------------------
# ReplaySource


def test_replay_implements_hand_source() -> None:
    """ReplaySource satisfies the HandSource protocol and spans the samples' times."""
    src = ReplaySource(make_trajectory())
    assert isinstance(src, HandSource)
    assert src.start_time == 0.0 and src.end_time == 0.6


@pytest.mark.parametrize(
    ("t", "index"),
    [(-1.0, 0), (0.0, 0), (0.05, 0), (0.1 - 1e-10, 1), (0.1, 1), (0.19, 1), (0.55, 3), (0.6, 4)],
)
def test_replay_is_a_zero_order_hold(t: float, index: int) -> None:
    """frame_at(t) is the newest sample with t_i <= t + 1e-9 (the first before the start)."""
    frame = ReplaySource(make_trajectory(), max_sample_age=math.inf).frame_at(t)
    assert frame.t == TIMES[index]
    assert frame.position[Side.LEFT, 0] == index
    assert frame.all_valid


def test_replay_marks_stale_samples_invalid() -> None:
    """A sample older than max_sample_age is returned with both hands invalid and a reason."""
    src = ReplaySource(make_trajectory(), max_sample_age=0.1)
    assert src.frame_at(0.3).all_valid  # sample 0.2 is 0.1 s old: not stale yet
    stale = src.frame_at(0.45)
    assert stale.t == 0.2 and not stale.valid.any()
    assert stale.invalid_reason == "stale: newest sample is 0.250 s old"
    assert src.frame_at(0.5).all_valid
    past_end = src.frame_at(0.8)
    assert not past_end.valid.any() and past_end.invalid_reason.startswith("stale:")


def test_replay_keeps_invalid_hands_from_the_file() -> None:
    """A hand invalid in the file stays invalid (only that hand) when replayed."""
    traj = make_trajectory()
    position = traj.position.copy()
    position[2, Side.RIGHT, 1] = np.nan
    traj = HandTrajectory.from_arrays(traj.t, position, traj.quaternion, traj.labels)
    frame = ReplaySource(traj).frame_at(0.2)
    assert frame.valid.tolist() == [True, False]
    assert frame.invalid_reason == "right: non-finite value"


@settings(max_examples=50, deadline=None, derandomize=True)
@given(
    steps=st.lists(st.floats(1e-4, 0.3), min_size=1, max_size=40),
    queries=st.lists(st.floats(-0.5, 6.0), min_size=1, max_size=60),
)
def test_replay_cursor_matches_bisection(steps: list[float], queries: list[float]) -> None:
    """The moving cursor gives the same index as a fresh searchsorted, for any query order."""
    t = np.cumsum(steps)
    src = ReplaySource(make_trajectory(t), max_sample_age=math.inf)
    for q in sorted(queries) + queries:  # increasing, then arbitrary (backward jumps)
        expected = max(int(np.searchsorted(t, q + 1e-9, side="right")) - 1, 0)
        assert src.index_at(q) == expected


def test_replay_from_file(tmp_path: Path) -> None:
    """ReplaySource.from_file replays what read_trajectory reads."""
    path = tmp_path / "r.csv"
    write_trajectory(path, make_trajectory())
    assert ReplaySource.from_file(path).frame_at(0.25).t == 0.2


@pytest.mark.parametrize("age", [0.0, -1.0, math.nan, "x"])
def test_replay_rejects_bad_arguments(age: object) -> None:
    """A non-positive or non-numeric max_sample_age raises ConfigError."""
    with pytest.raises(ConfigError, match="max_sample_age"):
        ReplaySource(make_trajectory(), max_sample_age=age)  # type: ignore[arg-type]


def test_replay_rejects_empty_trajectory() -> None:
    """An empty trajectory raises ConfigError."""
    empty = HandTrajectory(
        np.zeros(0), np.zeros((0, 2, 3)), np.zeros((0, 2, 4)), np.zeros((0, 2), dtype=bool)
    )
    with pytest.raises(ConfigError, match="no samples"):
        ReplaySource(empty)


# --------------------------------------------------------------------------------------
# ScriptedBimanualSource

RATE_HZ = 240.0


def sample(src: ScriptedBimanualSource, t_end: float, rate: float = RATE_HZ):
    t = np.arange(int(t_end * rate) + 1) / rate
    frames = [src.frame_at(float(x)) for x in t]
    position = np.stack([f.position for f in frames])
    quaternion = np.stack([f.quaternion for f in frames])
    return t, position, quaternion, [f.label for f in frames]


def test_min_jerk_profile() -> None:
    """min_jerk goes 0 → 1 with zero slope at the ends and peak slope 1.875 mid-way."""
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and min_jerk(0.5) == 0.5
    h = 1e-6
    assert abs(min_jerk(h) - min_jerk(0.0)) / h < 1e-9
    assert abs((min_jerk(0.5 + h) - min_jerk(0.5 - h)) / (2 * h) - 1.875) < 1e-6
    assert min_jerk(-1.0) == 0.0 and min_jerk(2.0) == 1.0


def test_scripted_implements_hand_source() -> None:
    """ScriptedBimanualSource satisfies HandSource, spanning [0, duration]."""
    src = ScriptedBimanualSource(duration=12.5)
    assert isinstance(src, HandSource)
    assert src.start_time == 0.0 and src.end_time == 12.5


def test_scripted_is_deterministic() -> None:
    """Two sources with the same seed give identical frames; another seed differs."""
    a, b = ScriptedBimanualSource(seed=3), ScriptedBimanualSource(seed=3)
    c = ScriptedBimanualSource(seed=4)
    for t in np.linspace(0.0, 20.0, 57):
        fa, fb = a.frame_at(t), b.frame_at(t)
        assert np.array_equal(fa.position, fb.position)
        assert np.array_equal(fa.quaternion, fb.quaternion) and fa.label == fb.label
    assert not np.array_equal(a.frame_at(1.0).position, c.frame_at(1.0).position)


@pytest.mark.parametrize("noise", [True, False])
def test_scripted_motion_is_smooth(noise: bool) -> None:
    """Finite-difference hand speed stays below 2 m/s over more than one loop."""
    t, position, _, _ = sample(ScriptedBimanualSource(duration=20.0, noise=noise), 20.0)
    speed = np.linalg.norm(np.diff(position, axis=0), axis=-1) / np.diff(t)[:, None]
    assert speed.max() < 2.0
    assert speed.max() > 0.3  # it does move


def test_scripted_motion_is_in_a_plausible_workspace() -> None:
    """Hands stay in front of the chest, never cross or touch, with unit quaternions."""
    _, position, quaternion, labels = sample(ScriptedBimanualSource(), SCRIPT_PERIOD)
    x, y, z = position[..., 0], position[..., 1], position[..., 2]
    assert x.min() > 0.25 and x.max() < 0.7
    assert np.abs(y).max() < 0.5 and z.min() > 0.85 and z.max() < 1.3
    assert (position[:, Side.LEFT, 1] > position[:, Side.RIGHT, 1]).all()  # left is +y
    gap = np.linalg.norm(position[:, 0] - position[:, 1], axis=-1)
    assert 0.07 < gap.min() < 0.09 and gap.max() > 0.75
    assert np.allclose(np.linalg.norm(quaternion, axis=-1), 1.0)
    assert set(labels) <= set(ACTION_LABELS)
    assert {"right_hand_seeking", "self_handover", "fixed_offset", "null"} <= set(labels)


def test_scripted_labels_match_the_motion() -> None:
    """The right hand reaches ~0.25 m while seeking, the left is still; fixed_offset is rigid."""
    _, position, quaternion, labels = sample(ScriptedBimanualSource(noise=False), SCRIPT_PERIOD)
    home = position[0]
    seeking = np.array([lab == "right_hand_seeking" for lab in labels])
    reach = np.linalg.norm(position[seeking, Side.RIGHT] - home[Side.RIGHT], axis=-1)
    assert 0.2 < reach.max() < 0.3
    assert np.allclose(position[seeking, Side.LEFT], home[Side.LEFT])
    rigid = [i for i, lab in enumerate(labels) if lab == "fixed_offset"]
    relative = [
        pose_inverse(pose_from_pos_quat(position[i, 0], quaternion[i, 0]))
        @ pose_from_pos_quat(position[i, 1], quaternion[i, 1])
        for i in rigid
    ]
    assert np.allclose(relative, relative[0], atol=1e-9)
    moved = np.linalg.norm(position[rigid, Side.LEFT] - home[Side.LEFT], axis=-1)
    assert moved.max() > 0.15


def test_scripted_loop_is_continuous() -> None:
    """Without noise the script returns to its start pose at every loop boundary."""
    src = ScriptedBimanualSource(duration=40.0, noise=False)
    for k in (1, 2):
        a, b = src.frame_at(0.0), src.frame_at(k * SCRIPT_PERIOD - 1e-9)
        assert np.allclose(a.position, b.position, atol=1e-9)
        assert np.allclose(a.quaternion, b.quaternion, atol=1e-9)


def test_scripted_tremor_is_small_and_fast() -> None:
    """The seeded tremor is ~0.5 mm RMS per axis with its energy in 8-12 Hz."""
    t, noisy, _, _ = sample(ScriptedBimanualSource(seed=7), 10.0, rate=200.0)
    _, clean, _, _ = sample(ScriptedBimanualSource(seed=7, noise=False), 10.0, rate=200.0)
    tremor = noisy - clean
    rms = np.sqrt(np.mean(tremor**2, axis=0))
    assert (rms > 0.3e-3).all() and (rms < 0.7e-3).all()
    spectrum = np.abs(np.fft.rfft(tremor[:, Side.LEFT, 0])) ** 2
    freq = np.fft.rfftfreq(len(t), 1.0 / 200.0)
    in_band = spectrum[(freq >= 7.5) & (freq <= 12.5)].sum()
    assert in_band > 0.95 * spectrum.sum()


def test_scripted_frames_are_valid() -> None:
    """Every scripted frame has both hands valid, for times inside and beyond duration."""
    src = ScriptedBimanualSource(duration=5.0)
    for t in (0.0, 2.5, 5.0, 31.7):
        frame = src.frame_at(t)
        assert frame.all_valid and frame.t == t


def test_scripted_to_trajectory_round_trips(tmp_path: Path) -> None:
    """to_trajectory samples [0, duration] and is a valid, labelled trajectory file."""
    traj = ScriptedBimanualSource(duration=3.0).to_trajectory(rate_hz=50.0)
    assert len(traj) == 151 and traj.t[-1] == 3.0
    write_trajectory(tmp_path / "demo.csv", traj)
    back = read_trajectory(tmp_path / "demo.csv")
    assert np.array_equal(back.position, traj.position) and back.labels == traj.labels


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"duration": 0.0}, "duration"),
        ({"duration": -3.0}, "duration"),
        ({"duration": math.inf}, "duration"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"noise": "yes"}, "noise"),
    ],
)
def test_scripted_rejects_bad_arguments(kwargs: dict, field: str) -> None:
    """Non-positive durations, bad seeds and non-bool noise raise ConfigError naming them."""
    with pytest.raises(ConfigError, match=field):
        ScriptedBimanualSource(**kwargs)
