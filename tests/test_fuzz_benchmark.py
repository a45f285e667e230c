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
    """Reachable from tick ``from_tick`` of the wait on (the tick is q[0])."""

    def __init__(self, from_tick: float) -> None:
        self.from_tick, self.calls = from_tick, 0

    def reachable(self, q: np.ndarray, goals: np.ndarray) -> bool:
        self.calls += 1
        return bool(q[0] >= self.from_tick)


def _wait(fuzz_ticks, reach: _Reach, ticks: int, ended_by_burst: bool = False) -> str:
    judge = fuzz_ticks._RecoveryJudge(reach, DEADLINE, "teleport", {})
    for k in range(ticks):
        judge.count(np.array([float(k)]), np.eye(4)[None])
    return judge.verdict(ended_by_burst)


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
