"""`qp-bimanual study`: the paper's cells per scenario, every run the `run` command's
own result, aggregated into mean ± sd over seeds."""

from __future__ import annotations

import json

import pytest

from qp_bimanual.cli import main
from qp_bimanual.runs import RunSpec
from qp_bimanual.scenarios.study import differences, run_one, study_cells, summarise


def test_cells_are_the_papers_conditions() -> None:
    assert [c.name for c in study_cells("breakfast")] == ["single-arm", "unassisted", "assisted"]
    cells = study_cells("trash_bin")
    assert [c.spec(RunSpec()).assist for c in cells] == [
        "none",
        "fixed_offset",
        "all,-fixed_offset",
        "all",
    ]
    assert cells[1].name == "only fixed_offset"
    assert [c.spec(RunSpec()).condition for c in study_cells("breakfast")] == [
        "single-arm", "unassisted", "assisted",
    ]  # fmt: skip


def test_trash_bin_study_in_worker_processes_matches_single_runs(capsys) -> None:
    """Seed 0 with oracle labels, two worker processes: the bin is lost without the
    fixed-offset mode and carried with it, exactly as the single `run`s report."""
    assert main(["study", "trash_bin", "--seeds", "1", "--classifier", "oracle",
                 "--jobs", "2", "--json", "-"]) == 0  # fmt: skip
    study = json.loads(capsys.readouterr().out)
    assert study["simulated_operator"] is True and study["seeds"] == [0]
    by_cell = {c["cell"]: c for c in study["cells"]}
    assert by_cell["all off"]["summary"]["successes"] == 0
    assert by_cell["only fixed_offset"]["summary"]["successes"] == 1
    alone = run_one(RunSpec(assist="fixed_offset", classifier="oracle"), "trash_bin")
    assert by_cell["only fixed_offset"]["runs"][0]["score"] == alone["score"]
    assert main(["study", "trash_bin", "--seeds", "0"]) == 2
    assert "--seeds" in capsys.readouterr().err


def test_summary_is_mean_and_sample_sd() -> None:
    runs = [
        {"score": s, "success": k, "s_max": 2, "time_s": t, "classification": {},
         "limit_violations": 0, "velocity_violations": 0, "qp_failures": 0}
        for s, k, t in ((1.5, 2, 30.0), (0.5, 1, 120.0))
    ]  # fmt: skip
    summary = summarise(runs)
    assert summary["score_mean"] == pytest.approx(1.0)
    assert summary["score_sd"] == pytest.approx(0.7071, abs=1e-4)
    assert summary["successes"] == 3 and summary["successes_max"] == 4
    assert summary["completed"] == 1 and summary["time_completed_mean_s"] == 30.0


def test_differences_count_operators_whose_outcome_changes_with_the_cell() -> None:
    """Per classifier, each cell against the first one, operator by operator."""

    def run(seed: int, success: int, score: float) -> dict:
        return {"seed": seed, "success": success, "score": score}

    study = {"cells": [
        {"cell": "all off", "classifier": "oracle", "runs": [run(0, 0, 0.0), run(1, 1, 1.5)]},
        {"cell": "all on", "classifier": "oracle", "runs": [run(0, 1, 1.9), run(1, 1, 1.505)]},
        {"cell": "only x", "classifier": "oracle", "runs": [run(0, 0, 0.0), run(1, 1, 1.7)]},
    ]}  # fmt: skip
    d = differences(study)["oracle"]
    assert d["all on"] == {"successes": 1, "score": 1, "operators": 2}
    assert d["only x"] == {"successes": 0, "score": 1, "operators": 2}
    assert "all off" not in d


def test_plot_study_draws_the_papers_bar_chart_and_refuses_other_files(tmp_path, capsys) -> None:
    runs = [{"seed": k, "success": 1, "score": 1.5 + 0.1 * k} for k in range(3)]
    study = {"scenario": "trash_bin", "seeds": [0, 1, 2], "cells": [
        {"cell": cell, "classifier": clf, "runs": runs}
        for cell in ("all off", "all on") for clf in ("lstm", "oracle")
    ]}  # fmt: skip
    path = tmp_path / "trash_bin.json"
    path.write_text(json.dumps(study))
    assert main(["plot-study", str(path), "--out", str(tmp_path / "plots")]) == 0
    png = tmp_path / "plots" / "trash_bin.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    (tmp_path / "notes.json").write_text("[1, 2]")
    assert main(["plot-study", str(tmp_path / "notes.json"), "--out", str(tmp_path)]) == 2
    assert "not a study's --json output" in capsys.readouterr().err


def test_plot_study_refuses_a_study_with_an_empty_cell(tmp_path, capsys) -> None:
    study = {"scenario": "cups", "seeds": [0], "cells": [
        {"cell": "all off", "classifier": "oracle", "runs": []}]}  # fmt: skip
    path = tmp_path / "empty.json"
    path.write_text(json.dumps(study))
    assert main(["plot-study", str(path), "--out", str(tmp_path)]) == 2
    assert "not a study's --json output" in capsys.readouterr().err


def test_a_cell_without_modes_runs_once_and_is_what_the_oracle_would_do() -> None:
    """All off: the oracle column reuses the LSTM's run, and that is exactly a real
    oracle run's outcome (the action source cannot change what the robot does)."""
    from qp_bimanual.scenarios.study import run_study

    study = run_study("trash_bin", [1], ("lstm", "oracle"))
    off = {c["classifier"]: c for c in study["cells"] if c["cell"] == "all off"}
    shared = off["oracle"]["runs"][0]
    assert shared["run_shared_with"] == "lstm"
    real = run_one(RunSpec(assist="none", classifier="oracle", seed=1), "trash_bin")
    for key in ("success", "score", "time_s", "metrics"):
        assert shared[key] == real[key] == off["lstm"]["runs"][0][key], key
    on = {c["classifier"]: c for c in study["cells"] if c["cell"] == "all on"}
    assert "run_shared_with" not in on["oracle"]["runs"][0]  # modes engage: a run of its own
