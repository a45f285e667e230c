"""Per-action assistance metrics: exact on hand-made poses, and the ablation moves the
targeted metric (assisted vs unassisted on the same labelled input)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qp_bimanual.assist_metrics import AssistMetrics
from qp_bimanual.conditions import condition_config, parse_assist
from qp_bimanual.controller import SharedController
from qp_bimanual.geometry import axis_angle_to_matrix
from qp_bimanual.hands import Side
from qp_bimanual.operators import SimulatedOperatorSource
from qp_bimanual.robot import load_robot
from qp_bimanual.session import run_session


def _poses(left: tuple[float, float, float], right: tuple[float, float, float], yaw: float = 0.0):
    T = np.tile(np.eye(4), (2, 1, 1))
    T[Side.LEFT, :3, 3] = left
    T[Side.RIGHT, :3, 3] = right
    T[Side.LEFT, :3, :3] = axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), yaw)
    return T


def test_metrics_on_hand_made_poses() -> None:
    """Relative-pose deviation, held drift, handover mismatch at the closest approach and
    seeking error are what their definitions give, segment by segment."""
    m = AssistMetrics(motion_scale=2.0)
    hands = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])
    nan = np.full((2, 4, 4), np.nan)
    # fixed offset: the left EE slides 3 mm and turns 2 degrees relative to the right
    m.add("fixed_offset", _poses((0, 0.2, 1), (0, -0.2, 1)), nan, hands, True)
    m.add(
        "fixed_offset", _poses((0.003, 0.2, 1), (0, -0.2, 1), math.radians(2.0)), nan, hands, True
    )
    # the right hand held: its EE drifts 4 mm
    m.add("right_hand_fixed", _poses((0, 0.2, 1), (0, -0.2, 1)), nan, hands, True)
    m.add("right_hand_fixed", _poses((0.1, 0.2, 1), (0, -0.2, 1.004)), nan, hands, True)
    # handover: operator hands 0.03 m apart at the closest (x2 scale = 0.06 m), EEs 0.10 m
    for gap, ee_gap in ((0.2, 0.3), (0.03, 0.1), (0.05, 0.12)):
        op = np.array([[0.0, gap / 2, 0.0], [0.0, -gap / 2, 0.0]])
        m.add("self_handover", _poses((0, ee_gap / 2, 1), (0, -ee_gap / 2, 1)), nan, op, True)
    # right hand seeking: the EE 5 mm from its mapped hand
    mapped = _poses((0, 0.2, 1), (0.5, -0.2, 1))
    m.add("right_hand_seeking", _poses((0, 0.2, 1), (0.5, -0.205, 1)), mapped, hands, True)
    m.add("null", _poses((0, 0.2, 1), (0, -0.2, 1)), nan, hands, True)
    out = m.result()
    assert out["fixed_offset"]["segments"] == 1
    assert out["fixed_offset"]["relative_position_deviation_mm"]["max"] == pytest.approx(3.0)
    assert out["fixed_offset"]["relative_orientation_deviation_deg"]["max"] == pytest.approx(2.0)
    assert out["hand_fixed"]["held_ee_drift_mm"]["max"] == pytest.approx(4.0)
    assert out["self_handover"]["distance_mismatch_mm"]["max"] == pytest.approx(40.0)
    assert out["seeking"]["tracking_error_mm"]["max"] == pytest.approx(5.0)
    assert AssistMetrics(1.0).result() is None


def test_a_robot_touching_where_the_operator_comes_closer_meets_its_hands() -> None:
    """With the hands' slack s: |d_robot − max(d_operator, d_robot − s)| at the closest
    approach: the rest of the slack where the operator's hands come closer than the robot
    can, the plain mismatch where they do not; the raw mismatch beside it."""
    slack = iter([0.05, 0.01, 0.2, 0.2])
    m = AssistMetrics(motion_scale=1.0, hand_slack=lambda: next(slack))
    nan = np.full((2, 4, 4), np.nan)

    def tick(label: str, operator_gap: float, ee_gap: float) -> None:
        op = np.array([[0.0, operator_gap / 2, 0.0], [0.0, -operator_gap / 2, 0.0]])
        m.add(label, _poses((0, ee_gap / 2, 1), (0, -ee_gap / 2, 1)), nan, op, True)

    tick("self_handover", 0.10, 0.20)
    tick("self_handover", 0.03, 0.10)  # the robot can close 10 mm more; the operator 70
    tick("null", 0.3, 0.3)
    tick("self_handover", 0.15, 0.20)  # slack 0.2: the operator's 150 mm is reachable
    tick("self_handover", 0.12, 0.21)
    out = m.result()["self_handover"]
    assert out["segments"] == 2
    assert out["distance_mismatch_mm"]["max"] == pytest.approx(90.0)
    assert out["distance_mismatch_mm"]["median"] == pytest.approx(50.0)  # (10 + 90) / 2
    assert out["distance_mismatch_raw_mm"]["max"] == pytest.approx(90.0)
    assert out["distance_mismatch_raw_mm"]["median"] == pytest.approx(80.0)  # (70 + 90) / 2


@pytest.fixture(scope="module")
def runs():
    """The demo's 20 s (a carry, a held hand, a handover, reaches) with oracle labels,
    assisted and unassisted."""
    source = SimulatedOperatorSource(20.0, seed=0)
    out = {}
    for condition in ("assisted", "unassisted"):
        config = condition_config(condition, parse_assist("all"))
        controller = SharedController(load_robot("qpb-torso"), config)
        out[condition] = run_session(source, controller, oracle_actions=True).assist_metrics
    return out


def test_ablation_moves_the_targeted_metrics(runs) -> None:
    """Switching the modes off makes the carried pair less rigid and lets the held hand
    drift (the same labelled input, oracle actions)."""
    on, off = runs["assisted"], runs["unassisted"]
    key = "relative_position_deviation_mm"
    assert on["fixed_offset"][key]["max"] < 1.0 < 10.0 < off["fixed_offset"][key]["max"]
    drift_on = on["hand_fixed"]["held_ee_drift_mm"]["max"]
    drift_off = off["hand_fixed"]["held_ee_drift_mm"]["max"]
    assert drift_on < 1.0 < drift_off
