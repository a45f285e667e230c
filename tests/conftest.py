"""Shared fixtures. Everything is headless and seeded."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.geometry import matrix_to_quat
from qp_bimanual.hands import SIDES, HandFrame, Side
from qp_bimanual.robot import DEFAULT_ROBOT, LoadedRobot, load_robot


@pytest.fixture(scope="module")
def default_robot() -> LoadedRobot:
    return load_robot(DEFAULT_ROBOT)


@pytest.fixture()
def controller(default_robot: LoadedRobot) -> SharedController:
    return SharedController(default_robot, ControllerConfig())


def hand_frame(t: float, position: np.ndarray, R: np.ndarray | None = None) -> HandFrame:
    """A frame with hand positions (2, 3) and rotations (2, 3, 3) (identity default)."""
    if R is None:
        R = np.tile(np.eye(3), (2, 1, 1))
    quat = np.stack([matrix_to_quat(R[s]) for s in SIDES])
    return HandFrame.from_poses(t, position, quat)


REST_HANDS = np.array([[0.35, 0.2, 1.0], [0.35, -0.2, 1.0]])  # [m] operator frame


def run_scenario_script(name: str, *args: str) -> subprocess.CompletedProcess:
    """Run ``python scenarios/<name>.py ARGS`` from the checkout (a real process)."""
    script = Path(__file__).resolve().parent.parent / "scenarios" / f"{name}.py"
    return subprocess.run(
        [sys.executable, str(script), *args], capture_output=True, text=True, timeout=300
    )


class EETick:
    """The part of a Command a scenario's rules read: time, end-effector poses, both
    turned by ``R`` (3, 3), or each by its own (2, 3, 3) (default: identity), and the
    gripper commands ``grip`` (2,) (default: open)."""

    def __init__(self, t: float, left, right, R: np.ndarray | None = None, grip=(0.0, 0.0)):
        self.t = t
        self.grip = np.asarray(grip, dtype=float)
        self.T_world_ee = np.tile(np.eye(4), (2, 1, 1))
        self.T_world_ee[Side.LEFT, :3, 3] = left
        self.T_world_ee[Side.RIGHT, :3, 3] = right
        if R is not None:
            self.T_world_ee[:, :3, :3] = R


def ready_ee() -> np.ndarray:
    """(2, 4, 4) end-effector poses near the default robot's ready pose (identity
    rotations): the start a scenario's rule tests build their scenario from."""
    return EETick(0.0, (0.40, 0.135, 1.075), (0.40, -0.135, 1.075)).T_world_ee


def random_lstm_weights(
    seed: int,
    n_features: int,
    hidden: int | None = None,
    input_scale: float = 0.5,
    head_scale: float = 0.5,
):
    """Random LSTMWeights (hidden size default: the paper's 30) for classifier tests:
    input and head weights ~ N(0, scale), recurrent ~ N(0, 0.3), biases ~ N(0, 0.1)."""
    from qp_bimanual.actions import ACTION_LABELS
    from qp_bimanual.classifier import HIDDEN_SIZE, LSTMWeights

    rng = np.random.default_rng(seed)
    h, c = hidden or HIDDEN_SIZE, len(ACTION_LABELS)
    return LSTMWeights(
        w_ih=rng.normal(0, input_scale, (4 * h, n_features)),
        w_hh=rng.normal(0, 0.3, (4 * h, h)),
        b=rng.normal(0, 0.1, 4 * h),
        w_out=rng.normal(0, head_scale, (c, h)),
        b_out=rng.normal(0, 0.1, c),
    )
