"""Assistance ablations on labelled files and false-engagement accounting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qp_bimanual.ablation import FLOOR_MM, TOLERANCE, ablate_file, markdown, populations
from qp_bimanual.assist_metrics import EngagementMetrics
from qp_bimanual.errors import ConfigError
from qp_bimanual.input.trajectory_file import HandTrajectory, write_trajectory
from qp_bimanual.operators import GeneratorConfig, OperatorStyle, SimulatedOperator
from qp_bimanual.runs import RunSpec


def _mode_of(label: str) -> str | None:
    return {"right_hand_fixed": "hold_right", "fixed_offset": "fixed_offset"}.get(label)


def test_engagement_metrics_count_false_engagements_and_their_cost() -> None:
    """An engagement is a change into a mode; it is false when the truth's mode differs.
    The hand error is collected on falsely engaged ticks and on correct mimicry ticks."""
    metrics = EngagementMetrics(_mode_of, dt=0.01)
    ee = np.tile(np.eye(4), (2, 1, 1))
    hand = ee.copy()
    hand[:, :3, 3] += [0.0, 0.0, 0.004]  # 4 mm from the end effectors
    ticks = [
        ("null", None),  # correct mimicry
        ("right_hand_fixed", "hold_right"),  # a true engagement
        ("right_hand_fixed", "hold_right"),
        ("null", "fixed_offset"),  # a false one
        ("null", "fixed_offset"),
        ("null", None),
    ]
    for label, mode in ticks:
        metrics.add(label, mode, ee, hand)
    out = metrics.result()
    assert out["engagements"] == 2 and out["false_engagements"] == 1
    assert out["false_engaged_ticks"] == 2
    assert out["false_engagements_per_min"] == pytest.approx(1 / (6 * 0.01 / 60))
    assert out["hand_error_mm"]["false_engaged"]["median"] == pytest.approx(4.0)
    assert out["hand_error_mm"]["correct_mimicry"]["median"] == pytest.approx(4.0)
    assert EngagementMetrics(_mode_of, 0.01).result() is None  # unlabelled run


def test_ablation_replays_unassisted_lstm_and_oracle(tmp_path) -> None:
    """Each metric has the three medians and the verdict m_lstm <= 1.05 m_un + floor;
    an unlabelled file is refused."""
    style = OperatorStyle.sample(np.random.default_rng(4), GeneratorConfig())
    trajectory = SimulatedOperator(style, 4).generate(20.0, 100.0)
    path = tmp_path / "op.csv"
    write_trajectory(path, trajectory)
    result = ablate_file(str(path), RunSpec(robot="qpb-torso"))
    assert result["metrics"], "a 20 s simulated operator exercises at least one mode"
    for m in result["metrics"].values():
        assert set(m) >= {"unassisted", "lstm", "oracle", "alone", "limit", "ok"}
        assert m["limit"] == pytest.approx((1 + TOLERANCE) * m["unassisted"] + FLOOR_MM)
        assert m["ok"] == (m["lstm"] <= m["limit"])
        assert not math.isnan(m["oracle"])
    assert result["ok"] == all(m["ok"] for m in result["metrics"].values())
    unlabelled = tmp_path / "unlabelled.csv"
    write_trajectory(
        unlabelled,
        HandTrajectory(trajectory.t, trajectory.position, trajectory.quaternion, trajectory.valid),
    )
    with pytest.raises(ConfigError, match="labelled recording"):
        ablate_file(str(unlabelled))


def test_populations_take_the_median_over_each_folders_files() -> None:
    """One row per folder and metric; a mode helps a population when its alone median is
    below the unassisted one by more than FLOOR_MM, whatever the other columns say, and
    ties within it."""

    def f(path: str, unassisted: float, alone: float) -> dict:
        m = {"unassisted": unassisted, "lstm": unassisted, "oracle": 9.0, "alone": alone,
             "limit": 0.0, "ok": True}  # fmt: skip
        return {"file": path, "metrics": {"seeking.tracking_error_mm": m}}

    files = [f("x/B/a.csv", 10.0, 8.0), f("x/B/b.csv", 20.0, 30.0), f("x/B/c.csv", 30.0, 12.0),
             f("x/C/a.csv", 5.0, 6.0), f("x/D/a.csv", 5.0, 5.0 + 0.5 * FLOOR_MM)]  # fmt: skip
    out = populations(files)
    b, c = out["B"]["seeking.tracking_error_mm"], out["C"]["seeking.tracking_error_mm"]
    d = out["D"]["seeking.tracking_error_mm"]
    assert (b["unassisted"], b["alone"], b["files"], b["helps"]) == (20.0, 12.0, 3, True)
    assert (c["unassisted"], c["alone"], c["helps"]) == (5.0, 6.0, False)
    assert (b["verdict"], c["verdict"], d["verdict"]) == ("helps", "DOES NOT HELP", "tie")
    text = markdown({"files": [], "populations": out})
    assert "| B | seeking.tracking_error_mm | 3 |" in text and "DOES NOT HELP" in text
    assert "| tie |" in text
