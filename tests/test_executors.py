"""Sweep executors: the same results, in the same order, in this process, in local
worker processes and on a (local) Ray instance; bad settings fail with the fix."""

from __future__ import annotations

import socket
import sys

import pytest

from qp_bimanual.errors import ConfigError, MissingDependencyError
from qp_bimanual.executors import Executor
from qp_bimanual.runs import RunSpec
from qp_bimanual.scenarios.study import run_study


def _without_timing(study: dict) -> dict:
    for cell in study["cells"]:
        for run in cell["runs"]:
            run.pop("tick_us")  # wall-clock timing: the only thing allowed to differ
    return study


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kind": "dask"}, "executor must be one of local, ray"),
        ({"jobs": 0}, "jobs must be an integer >= 1"),
        ({"jobs": 2.5}, "jobs must be an integer >= 1"),
        ({"ray_address": "auto"}, "needs the ray executor"),
        ({"kind": "ray", "ray_address": " "}, "non-empty string"),
    ],
)
def test_bad_settings_name_the_problem(kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        Executor(**kwargs)


def test_local_processes_keep_the_order_of_the_calls() -> None:
    bases, exponents = list(range(7)), [3] * 7
    expected = [b**3 for b in bases]
    assert Executor("local", 1).map(pow, bases, exponents) == expected
    assert Executor("local", 2).map(pow, bases, exponents) == expected
    assert Executor("local", 2).map(pow, [], []) == []


def test_ray_study_equals_the_local_one() -> None:
    """The trash-bin study (oracle, two operators) on a local Ray instance gives exactly
    the local executor's runs, cell by cell and seed by seed."""
    base = RunSpec()
    local = run_study("trash_bin", [0, 1], ("oracle",), Executor("local", 1), base)
    on_ray = run_study("trash_bin", [0, 1], ("oracle",), Executor("ray", 2), base)
    assert _without_timing(on_ray) == _without_timing(local)
    # not a vacuous equality: the cells differ from one another (the mode matters)
    successes = [c["summary"]["successes"] for c in local["cells"]]
    assert successes[0] < successes[1]


def test_an_address_nobody_answers_fails_fast() -> None:
    with socket.socket() as s:  # a free port on this machine, closed again
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ConfigError, match="nothing answers at the Ray address"):
        Executor("ray", 1, f"127.0.0.1:{port}").map(pow, [2], [2])
    with pytest.raises(ConfigError, match="not auto, HOST:PORT"):
        Executor("ray", 1, "localhost").map(pow, [2], [2])


def test_missing_ray_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(MissingDependencyError, match=r'pip install -e "\.\[ray\]"'):
        Executor("ray", 1).map(pow, [2], [2])
