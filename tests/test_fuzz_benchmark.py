"""The 10⁶-tick fuzz benchmark's recovery judge (``benchmarks/fuzz_ticks.py``): its
clock counts only ticks with goals the robot can reach, and it can fail."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

DEADLINE = 50  # [ticks]


@pytest.fixture(scope="module")
def fuzz_ticks():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "fuzz_ticks.py"
    spec = importlib.util.spec_from_file_location("fuzz_ticks", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Reach:
    """The reference meets the goals from tick ``from_tick`` of the wait on (the tick
    is q[0]), and ends at ``edge`` of the tolerance before."""

    def __init__(self, from_tick: float, edge: float = 3.0) -> None:
        self.from_tick, self.edge, self.calls = from_tick, edge, 0

    def residual(self, q: np.ndarray, goals: np.ndarray) -> float:
        self.calls += 1
        return 0.0 if q[0] >= self.from_tick else self.edge


def _wait(
    fuzz_ticks, reach: _Reach, ticks: int, ended_by_burst: bool = False, share: float = 0.5
) -> str:
    judge = fuzz_ticks._RecoveryJudge(reach, DEADLINE, "teleport", {})
    for k in range(ticks):
        judge.count(np.array([float(k)]), np.eye(4)[None])
    return judge.verdict(ended_by_burst, share)


def test_a_wait_within_the_deadline_recovers_without_a_reach_query(fuzz_ticks) -> None:
    reach = _Reach(from_tick=np.inf)
    assert _wait(fuzz_ticks, reach, DEADLINE) == "recovered" and reach.calls == 0


def test_a_long_wait_for_reachable_goals_is_late(fuzz_ticks) -> None:
    """The negative control: reachable all along, 0.6 s waited: not recovered, also when
    the next burst cuts the wait short."""
    assert _wait(fuzz_ticks, _Reach(from_tick=0), 60) == "not_recovered"
    assert _wait(fuzz_ticks, _Reach(from_tick=0), 60, ended_by_burst=True) == "not_recovered"


def test_only_ticks_with_reachable_goals_count(fuzz_ticks) -> None:
    """Goals out of reach for the first 0.6 s, then 0.4 s more of waiting: on time;
    0.6 s more: late (each reach sample stands for its 5 ticks)."""
    assert _wait(fuzz_ticks, _Reach(from_tick=60), 100) == "recovered"
    assert _wait(fuzz_ticks, _Reach(from_tick=60), 125) == "not_recovered"
    # the next burst comes before the goals were reachable for 0.5 s of a long wait
    assert _wait(fuzz_ticks, _Reach(from_tick=60), 100, ended_by_burst=True) == "out_of_reach"
    assert _wait(fuzz_ticks, _Reach(from_tick=0), 20, ended_by_burst=True) == "interrupted"


def test_goals_the_reference_meets_only_at_the_edge_count_at_share_one(fuzz_ticks) -> None:
    """A reference ending at 0.8 of the tolerance: unreachable at the default share
    (half), reachable at share 1, where the same long wait is late."""
    assert fuzz_ticks.REACH_SHARE == 0.5
    assert _wait(fuzz_ticks, _Reach(from_tick=np.inf, edge=0.8), 60, True) == "out_of_reach"
    assert _wait(fuzz_ticks, _Reach(np.inf, edge=0.8), 60, True, share=1.0) == "not_recovered"
