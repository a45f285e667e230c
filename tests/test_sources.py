"""File replay (ReplaySource) and the min-jerk profile."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import HandSource, Side
from qp_bimanual.input import HandTrajectory, ReplaySource, write_trajectory
from qp_bimanual.operators import min_jerk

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


def test_min_jerk_profile() -> None:
    """min_jerk goes 0 → 1 with zero slope at the ends and peak slope 1.875 mid-way."""
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and min_jerk(0.5) == 0.5
    h = 1e-6
    assert abs(min_jerk(h) - min_jerk(0.0)) / h < 1e-9
    assert abs((min_jerk(0.5 + h) - min_jerk(0.5 - h)) / (2 * h) - 1.875) < 1e-6
    assert min_jerk(-1.0) == 0.0 and min_jerk(2.0) == 1.0
