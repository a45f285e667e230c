"""`qp-bimanual compare`: every requested backend on the same scenario input in one run,
with the documented keys, ratios against the QP of the same run, and zero hard-
constraint violations for the QP."""

from __future__ import annotations

import json

import pytest

from qp_bimanual.cli import main
from qp_bimanual.compare import BACKENDS, parse_backends
from qp_bimanual.errors import ConfigError

KEYS = {
    "tick_us", "ratio_to_qp", "ik_us", "ik_ratio_to_qp", "tracking_error_mm",
    "fixed_offset_deviation_mm", "hold_drift_mm", "handover_mismatch_mm",
    "limit_violations", "velocity_violations", "clearance_min_mm", "jerk_rms", "jerk_max",
    "solver_failures", "capped_solves", "success", "s_max", "score_mean", "runs",
}  # fmt: skip


def test_compare_qp_and_groove_on_the_trash_bin(capsys, tmp_path) -> None:
    args = ["compare", "--scenarios", "trash_bin", "--backends", "groove-sqp-bounded",
            "--classifier", "oracle", "--json", "-", "--plots", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    backends = result["backends"]
    assert list(backends) == ["qp", "groove-sqp-bounded"]
    for entry in backends.values():
        assert set(entry) >= KEYS and {"median", "p99"} <= set(entry["tick_us"])
    qp, groove = backends["qp"], backends["groove-sqp-bounded"]
    assert qp["ratio_to_qp"] == {"median": 1.0, "p99": 1.0}
    assert groove["ratio_to_qp"]["median"] > 1.0  # the NLP costs more than the QP
    assert qp["limit_violations"] == qp["velocity_violations"] == qp["solver_failures"] == 0
    assert qp["success"] == groove["success"] == 1  # both carry the bin (fixed offset)
    assert qp["clearance_min_mm"] > 0.0 and groove["clearance_min_mm"] > 0.0
    assert {p.split("/")[-1] for p in result["meta"]["plots"]} == {
        "latency.png", "tracking_error.png"}  # fmt: skip


def test_backend_lists() -> None:
    assert parse_backends("all") == BACKENDS and len(BACKENDS) == 7
    assert parse_backends("groove-ipopt-relaxedik")[0][0] == "qp"
    with pytest.raises(ConfigError, match="unknown"):
        parse_backends("groove-newton-bounded")
