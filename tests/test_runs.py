"""A run as data: :class:`RunSpec` is validated, is what the command line parses into,
and runs the same as the ``run`` command."""

from __future__ import annotations

import json

import pytest

from qp_bimanual.cli import build_parser, main
from qp_bimanual.errors import ConfigError
from qp_bimanual.guards import json_text
from qp_bimanual.runs import RunSpec, run_scenario


def test_a_spec_names_the_field_it_refuses() -> None:
    for field, bad in (
        ("condition", "half-assisted"),
        ("classifier", "gpt"),
        ("self_collision", "maybe"),
        ("mirror_coupling", 1.5),
    ):
        with pytest.raises(ConfigError, match=f"RunSpec.{field}"):
            RunSpec(**{field: bad})
    with pytest.raises(ConfigError, match="RunSpec.condition"):
        RunSpec().replace(condition="nope")


def test_the_command_line_parses_into_a_spec() -> None:
    """Options a command has become fields; those it lacks keep the defaults."""
    args = build_parser().parse_args(
        ["run", "plates", "--condition", "unassisted", "--seed", "7", "--perturb-goals", "5",
         "--confidence-gate", "off", "--backend", "groove", "--groove-solver", "ipopt"]
    )  # fmt: skip
    spec = RunSpec.from_args(args)
    assert spec == RunSpec(
        condition="unassisted", seed=7, perturb_goals=5.0, confidence_gate="off",
        backend="groove", groove_solver="ipopt",
    )  # fmt: skip
    demo = RunSpec.from_args(build_parser().parse_args(["demo", "--seed", "3"]))
    assert demo == RunSpec(seed=3)  # demo has no --perturb-goals or --mirror-coupling


def test_run_scenario_is_the_run_command(capsys) -> None:
    """`qp-bimanual run` and `run_scenario` on the same spec report the same run."""
    assert main(["run", "trash_bin", "--headless", "--seed", "2", "--json", "-"]) == 0
    cli = json.loads(capsys.readouterr().out)
    _, report = run_scenario(RunSpec(seed=2), "trash_bin")
    report = json.loads(json_text(report))  # as the command writes it (NaN as null)
    for key in ("success", "s_max", "time_s", "score", "metrics", "classification", "seed"):
        assert cli[key] == report[key], key
