"""The command line end to end: demo, replay (JSON summary), bad files, reproducibility."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qp_bimanual.cli import main
from qp_bimanual.input import REQUIRED_COLUMNS, write_trajectory
from qp_bimanual.operators import SimulatedOperatorSource
from qp_bimanual.recorder import read_recording
from tests.conftest import run_scenario_script

SUMMARY_KEYS = {
    "ticks", "invalid_samples", "tracking_error_mm", "tracking_error_deg", "limit_violations",
    "velocity_violations", "qp_failures", "tick_us",
}  # fmt: skip


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("traj") / "demo.csv"
    write_trajectory(path, SimulatedOperatorSource(4.0, seed=3).trajectory)
    return path


def test_demo_headless_runs_to_completion() -> None:
    """`qp-bimanual demo --headless` runs the simulated operator and exits 0 (real process)."""
    out = subprocess.run(
        [sys.executable, "-m", "qp_bimanual", "demo", "--headless", "--duration", "3"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "301 ticks" in out.stdout
    assert "limit violations 0, velocity violations 0" in out.stdout


def test_scenario_script_runs_from_a_checkout() -> None:
    """`python scenarios/demo.py --headless` runs like `qp-bimanual demo --headless`."""
    out = run_scenario_script("demo", "--headless", "--duration", "1")
    assert out.returncode == 0, out.stderr
    assert "101 ticks" in out.stdout


def test_replay_json_summary(demo_file: Path, capsys) -> None:
    """`replay --json -` prints the documented summary; limits hold and tracking is tight."""
    assert main(["replay", str(demo_file), "--headless", "--json", "-"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) >= SUMMARY_KEYS
    assert summary["ticks"] == 401
    assert summary["limit_violations"] == 0 and summary["velocity_violations"] == 0
    for side in ("left", "right"):
        assert set(summary["tracking_error_mm"][side]) == {"median", "max"}
        assert summary["tracking_error_mm"][side]["median"] < 2.0
    assert set(summary["tick_us"]) == {"median", "p99"}


def test_replay_of_a_malformed_file_exits_nonzero_naming_file_and_row(
    tmp_path: Path, capsys
) -> None:
    """A bad row makes `replay` exit non-zero with the file, the row and the problem."""
    bad = tmp_path / "bad.csv"
    header = ",".join(REQUIRED_COLUMNS)
    bad.write_text(
        f"{header}\n0.0,0,0,0,0,0,0,1,0,0,0,0,0,0,1\n0.01,0,zero,0,0,0,0,1,0,0,0,0,0,0,1\n"
    )
    assert main(["replay", str(bad), "--headless"]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "row 3" in err and "zero" in err


def test_replaying_a_recording_reproduces_the_joint_trajectory(
    demo_file: Path, tmp_path: Path
) -> None:
    """Replaying a run's own recording gives the same joint trajectory, bit for bit."""
    first, second = tmp_path / "first.csv", tmp_path / "second.csv"
    assert main(["replay", str(demo_file), "--headless", "--log", str(first)]) == 0
    assert main(["replay", str(first), "--headless", "--log", str(second)]) == 0
    a, b = read_recording(first), read_recording(second)
    assert len(a) == len(b) == 401
    assert np.array_equal(a.t, b.t)
    assert np.array_equal(a.q, b.q)
    assert np.all(a.limit_violations == 0)


def test_bench_reports_every_stage_for_each_configuration(capsys) -> None:
    """`bench` reports median/p99 per stage for each configuration (mimicry, shared
    control with the classifier, each assistance mode on the default robot), the
    classifier and NLP stages only where they run (no timing asserts)."""
    assert main(["bench", "--ticks", "20", "--robots", "qpb-torso", "--json", "-"]) == 0
    results = json.loads(capsys.readouterr().out)["results"]
    assert [(r["robot"], r["self_collision"], r["action"]) for r in results] == [
        ("qpb-torso", True, "null"),
        ("qpb-torso", True, "lstm"),
        ("qpb-torso", True, "fixed_offset"),
        ("qpb-torso", True, "fixed_offset (hard)"),
        ("qpb-torso", True, "right_hand_fixed"),
        ("qpb-torso", True, "self_handover"),
        ("qpb-torso", True, "right_hand_seeking"),
        ("qpb-torso", False, "null"),
    ]
    for r in results:
        assert r["ticks"] == 20 and r["limit_violations"] == 0
        assert {"retarget", "policy", "qp", "safety", "tick"} <= set(r["stages_us"])
        assert ("self_collision" in r["stages_us"]) == r["self_collision"]
        assert ("classify" in r["stages_us"]) == (r["action"] == "lstm")
        if r["action"] != "lstm":  # with the classifier, the NLP runs when it says handover
            assert ("arbitration" in r["stages_us"]) == (r["action"] == "self_handover")


def test_demo_with_oracle_labels_engages_the_modes(capsys) -> None:
    """`demo --classifier oracle` engages the mode of every action the simulated
    operator performs in those 20 s (seed 0: a carry, a held hand, a handover, a
    right-hand reach), within limits."""
    args = ["demo", "--headless", "--classifier", "oracle", "--duration", "20", "--json", "-"]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["classification"]["frame_accuracy"] == 1.0  # the labels themselves
    assert set(summary["mode_ticks"]) == {
        "seek_right",
        "self_handover",
        "fixed_offset",
        "hold_left",
    }
    assert summary["limit_violations"] == summary["velocity_violations"] == 0
    assert summary["qp_failures"] == summary["arbitration_failures"] == 0


def test_demo_in_the_loop_classifier_and_conditions(capsys) -> None:
    """By default the LSTM recognises the actions and engages their modes; the summary
    names the condition and scores the recognition against the labels. Unassisted, the
    classifier still runs but no mode engages; a bad --assist list is a clear error."""
    args = ["demo", "--headless", "--duration", "20", "--json", "-"]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["condition"], summary["assist"], summary["classifier"]) == (
        "assisted",
        "all",
        "lstm",
    )
    assert summary["classification"]["frame_accuracy"] > 0.8
    assert {"fixed_offset", "self_handover"} <= set(summary["mode_ticks"])
    assert summary["stage_us"]["classify"]["median"] > 0
    assert summary["limit_violations"] == summary["velocity_violations"] == 0
    assert main([*args, "--condition", "unassisted"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["mode_ticks"] == {} and summary["assist"] == "none"
    assert summary["classification"]["frame_accuracy"] > 0.8
    assert main([*args, "--assist", "fixed_offset,juggling"]) == 2
    assert "unknown mode 'juggling'" in capsys.readouterr().err


def test_modes_json_reports_on_and_off(capsys) -> None:
    """`modes --json -` prints ON and OFF metrics with targets; exit 0 when all are met."""
    assert main(["modes", "--modes", "hold_still", "--json", "-"]) == 0
    results = json.loads(capsys.readouterr().out)
    assert results["meta"]["simulated_operator"] is True
    assert set(results) == {"hold_still", "meta"}
    entry = results["hold_still"]
    assert entry["on"]["held_ee_drift_mm"] <= 2.0 < entry["off"]["held_ee_drift_mm"]
    assert entry["targets"]["held_ee_drift_mm"]["met"] is True
    assert main(["modes", "--modes", "juggling"]) == 2  # unknown experiment: clear error


def test_train_and_evaluate_classifier_end_to_end(tmp_path, capsys) -> None:
    """`generate-data` writes labelled simulated operators; `train` writes a model from
    them; `evaluate-classifier` reports the documented metrics and writes the plots."""
    data = tmp_path / "data"
    args = ["generate-data", "--operators", "5", "--minutes", "0.4", "--out", str(data)]
    assert main(args) == 0
    assert len(list(data.glob("*.csv"))) == 5 and (data / "manifest.json").is_file()
    model = tmp_path / "model.npz"
    args = ["train", "--data", str(data), "--out", str(model), "--epochs", "2"]
    assert main([*args, "--validation-fraction", "0.2", "--test-fraction", "0.2"]) == 0
    assert model.is_file()
    from qp_bimanual.classifier import load_checkpoint

    trained = load_checkpoint(model)  # the default recipe: invariant features, augmented
    assert trained.feature_config.feature_set == "invariant"
    assert trained.metrics["augmentation"]["copies"] == 1
    assert main([*args, "--augment", "-1"]) == 2  # a clear error, no traceback
    # fine-tuning the model just trained, with the data weighted; a weight on a path
    # that is not a --data entry is refused by name
    tuned = tmp_path / "tuned.npz"
    args_ft = ["train", "--data", str(data), "--out", str(tuned), "--epochs", "1"]
    args_ft += ["--init", str(model), "--weight", f"{data}/=2", "--learning-rate", "1e-3"]
    assert main([*args_ft, "--validation-fraction", "0.2", "--test-fraction", "0.2"]) == 0
    fine = load_checkpoint(tuned)
    np.testing.assert_array_equal(fine.feature_mean, trained.feature_mean)
    assert fine.metrics["initial_model"] == str(model)
    assert fine.metrics["data_weights"] == {f"{data}/": 2}  # a trailing slash names it too
    assert fine.metrics["train_recordings"] == 2 * 2 * 3  # 3 operators, augmented, twice
    capsys.readouterr()
    assert main([*args_ft[:-4], "--weight", f"{tmp_path}=2"]) == 2
    assert "is not one of the --data entries" in capsys.readouterr().err
    assert main([*args_ft[:-4], "--weight", f"{data}=0"]) == 2
    # moving the model onto the operator clock; the paper set cannot have one
    moved = tmp_path / "moved.npz"
    args_clock = ["train", "--data", str(data), "--out", str(moved), "--epochs", "1"]
    args_clock += ["--init", str(model), "--clock", "operator", "--learning-rate", "1e-3"]
    split = ["--validation-fraction", "0.2", "--test-fraction", "0.2"]
    assert main([*args_clock, *split, "--vote-floor", "0.3", "--loss", "vote"]) == 0
    assert load_checkpoint(moved).feature_config.clock == "operator"
    assert load_checkpoint(moved).vote_floor_s == 0.3
    again = tmp_path / "again.npz"  # fine-tuning keeps the initial model's floor
    args_again = ["train", "--data", str(data), "--out", str(again), "--epochs", "1"]
    assert main([*args_again, "--init", str(moved), *split]) == 0
    assert load_checkpoint(again).vote_floor_s == 0.3
    assert main([*args_again, "--vote-floor", "-1"]) == 2
    capsys.readouterr()  # 10 s at 10 kHz: more ticks than a model file may hold, refused
    assert main([*args_again, "--vote-floor", "10", "--rate", "10000", *split]) == 2
    assert "cover at most 10000 ticks" in capsys.readouterr().err
    capsys.readouterr()  # the units are a choice for a new model, kept by fine-tuning
    assert main([*args_again, "--init", str(moved), "--hidden", "12", *split]) == 2
    assert "keeps the initial model's 30 hidden units" in capsys.readouterr().err
    assert main([*args_again, "--hidden", "2000", *split]) == 2
    assert "hidden_size must be at most 1024" in capsys.readouterr().err
    # settings are refused before any recording is read (a missing folder is not reached)
    absent = ["train", "--data", str(tmp_path / "absent"), "--out", str(again), "--hidden", "2000"]
    assert main(absent) == 2
    assert "hidden_size must be at most 1024" in capsys.readouterr().err
    assert main([*args, "--features", "paper", "--clock", "operator"]) == 2
    assert "needs the 'invariant' feature set" in capsys.readouterr().err
    plots = tmp_path / "plots"
    args = ["evaluate-classifier", str(data), "--model", str(model), "--json", "-"]
    assert main([*args, "--plots", str(plots)]) == 0
    metrics = json.loads(capsys.readouterr().out)
    for key in ("frame_accuracy", "core_accuracy", "macro_f1", "per_class", "confusion",
                "onset_latency_ms", "false_switches_per_min"):  # fmt: skip
        assert key in metrics
    assert np.array(metrics["confusion"]).shape == (7, 7)
    for name in ("confusion.png", "core_confusion.png", "timeline_0.png"):
        assert (plots / name).stat().st_size > 1000
    missing = ["evaluate-classifier", str(data), "--model", str(tmp_path / "none.npz")]
    assert main(missing) == 2
    assert "no such model file" in capsys.readouterr().err
