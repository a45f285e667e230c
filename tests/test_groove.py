"""The groove-loss backend: the loss and its derivative (finite differences, g = 4
too), CasADi kinematics equal to Pinocchio's on every bundled robot, static goals
reached by both backends inside the limits, and each mode moving its metric the same
way in both backends."""

from __future__ import annotations

import numpy as np
import pytest

from qp_bimanual.backends.casadi_kinematics import SymbolicKinematics, box_of, capsule_of
from qp_bimanual.backends.groove import Groove, GrooveBackend, GrooveConfig
from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.modes import run_modes
from qp_bimanual.robot import load_robot


@pytest.mark.parametrize("shape", [Groove(), Groove(t=0.3, d=2, c=0.2, f=5.0, g=4),
                                   Groove(d=4, c=0.05, f=1.0, g=6)])  # fmt: skip
def test_groove_derivative_matches_finite_differences(shape: Groove) -> None:
    """Including g = 4, where upstream RelaxedIK's hand-written derivative (2 f u) is
    wrong; and of_square(x²) equals groove(x) for t = 0."""
    x = np.linspace(-1.0, 1.5, 41)
    h = 1e-6
    numeric = (shape(x + h) - shape(x - h)) / (2 * h)
    np.testing.assert_allclose(shape.derivative(x), numeric, rtol=1e-6, atol=1e-6)
    if shape.t == 0.0:  # the squared-argument forms the NLP uses
        np.testing.assert_allclose(shape.of_square(x**2), shape(x), rtol=1e-12, atol=1e-12)
        s2 = np.linspace(0.01, 2.0, 30)
        slope = (shape.of_square(s2 + h) - shape.of_square(s2 - h)) / (2 * h)
        np.testing.assert_allclose(shape.slope_of_square(s2), slope, rtol=1e-6, atol=1e-6)
        assert (shape.slope_of_square(s2) >= 0.0).all()  # the Gauss–Newton weight
    with pytest.raises(ConfigError, match="positive even integer"):
        Groove(g=3)


def test_casadi_gradient_of_the_objective_matches_finite_differences() -> None:
    """The NLP objective's CasADi gradient (what SQP and SLSQP use) against central
    differences at a random configuration, every term active."""
    import casadi as ca

    robot = load_robot("qpb-torso")
    controller = SharedController(robot, ControllerConfig(backend="groove"))
    backend = controller.backend
    params, _ = backend._parameters(controller.policy._task_set, robot.q_ready)
    grad = ca.Function("g", [backend._theta, backend._P.vector()],
                       [ca.gradient(backend._objective(backend._theta, backend._P.vector()),
                                    backend._theta)])  # fmt: skip
    q = robot.q_ready + np.random.default_rng(0).uniform(-0.2, 0.2, robot.n_joints)
    g = np.asarray(grad(q, params)).ravel()
    h = 1e-6
    numeric = [
        (
            float(backend._objective(q + h * e, params))
            - float(backend._objective(q - h * e, params))
        )
        / (2 * h)
        for e in np.eye(robot.n_joints)
    ]
    np.testing.assert_allclose(g, numeric, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", ["qpb-torso", "baxter", "talos"])
def test_casadi_kinematics_equal_pinocchio(name: str) -> None:
    """End-effector poses to 1e-9 on random configurations; every collision geometry
    has a primitive (a box or a conservative capsule)."""
    robot = load_robot(name)
    kin = SymbolicKinematics(robot)
    fk = kin.function([robot.ee_frame(side) for side in SIDES])
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = rng.uniform(robot.q_lower, robot.q_upper)
        robot.set_q(q)
        for side, T in zip(SIDES, fk(q)):
            np.testing.assert_allclose(np.array(T), robot.T_world_ee(side), atol=1e-9)
    for obj in robot.wrapper.collision_model.geometryObjects:
        capsule = capsule_of(obj)
        assert capsule.radius > 0.0 or box_of(obj) is not None


@pytest.mark.parametrize("backend", ["qp", "groove"])
def test_static_goal_reached_within_limits(backend: str) -> None:
    """A reachable goal 8.7 cm away: both backends end within 1 mm and never leave the
    joint position or velocity limits (the solver output, before the safety stage)."""
    from tests.conftest import REST_HANDS, hand_frame

    robot = load_robot("qpb-torso")
    controller = SharedController(robot, ControllerConfig(backend=backend))
    controller.step(hand_frame(0.0, REST_HANDS), action="null")
    goal = controller.T_world_ee.copy()
    shift = np.array([0.05, 0.05, 0.05])  # [m], reached over 1 s (no tracker jump)
    goal[Side.LEFT, :3, 3] += shift
    for k in range(1, 300):
        hands = REST_HANDS.copy()
        hands[Side.LEFT] += min(k / 100, 1.0) * shift
        command = controller.step(hand_frame(0.01 * k, hands), action="null")
    error = np.linalg.norm(command.T_world_ee[Side.LEFT, :3, 3] - goal[Side.LEFT, :3, 3])
    assert error < 1e-3
    assert controller.stats.limit_violations == controller.stats.velocity_violations == 0
    assert controller.stats.qp_failures == 0


def test_every_mode_moves_its_metric_the_same_way_in_both_backends() -> None:
    """The `modes` experiments on the groove backend (sqp, bounded): each mode but the
    hold, ON against OFF, improves its targeted metric as it does on the QP."""
    groove = run_modes(backend="groove", groove=GrooveConfig())
    qp = run_modes()
    metrics = {
        "fixed_offset": "relative_position_deviation_mm",
        "hold_still": "held_ee_drift_mm",
        "self_handover": "distance_mismatch_mm",
        "seeking": "seeking_error_mean_mm",
    }
    assert groove["meta"]["backend"] == "groove-sqp-bounded"
    for mode, metric in metrics.items():
        for results in (qp, groove):
            on, off = results[mode]["on"][metric], results[mode]["off"][metric]
            if results is groove and mode == "hold_still":
                # groove compiles HoldStill as the paper's end-effector velocity weight
                # (5), which does not hold against mimicry (issue 16 makes the two
                # backends' holds comparable): the held hand drifts about as far as
                # without it. The SQP's capped iterations make the figure sensitive to
                # rounding (1e-16 m changes in the goals move it between 23 and 27 mm
                # either way), so the statement has a margin: the hold removes less
                # than half of the drift, where the QP's removes over nine tenths.
                assert on > 0.5 * off, (mode, on, off)
                qp_on, qp_off = qp[mode]["on"][metric], qp[mode]["off"][metric]
                assert qp_on < 0.1 * qp_off, (mode, qp_on, qp_off)
                continue
            assert on < off, (results["meta"]["backend"], mode, on, off)


def test_failures_hold_the_configuration() -> None:
    """A solver that raises, or ends above standing still, holds q (status hold)."""
    robot = load_robot("qpb-torso")
    controller = SharedController(robot, ControllerConfig(backend="groove"))
    backend: GrooveBackend = controller.backend

    def broken(*_):
        raise RuntimeError("solver exploded")

    backend._solve = broken
    result = backend.solve(controller.policy._task_set)
    assert result.status == "hold" and "exploded" in result.error
    np.testing.assert_array_equal(result.q, robot.get_q())
    assert backend.stats.holds == 1


def test_command_line_selects_the_backend(capsys) -> None:
    """`demo --backend groove --groove-solver ipopt --groove-variant relaxedik` runs the
    groove backend and says so in its summary."""
    import json

    from qp_bimanual.cli import main

    args = ["demo", "--headless", "--duration", "0.5", "--json", "-", "--backend", "groove",
            "--groove-solver", "ipopt", "--groove-variant", "relaxedik"]  # fmt: skip
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["backend"] == "groove-ipopt-relaxedik" and summary["ticks"] == 51
    assert summary["qp_failures"] == 0


def test_groove_shapes_are_named_data_per_term() -> None:
    """Each term has its own loss shape; a shape with t ≠ 0 is refused (the NLP takes
    each groove of a distance from its square)."""
    from qp_bimanual.backends.groove import GrooveShapes

    shapes = GrooveShapes(position=Groove(c=0.05, g=4))
    assert shapes.position.g == 4 and shapes.orientation == Groove()
    with pytest.raises(ConfigError, match="GrooveShapes.joint_jerk must be a Groove with t = 0"):
        GrooveShapes(joint_jerk=Groove(t=0.1))
    robot = load_robot("qpb-torso")
    backend = GrooveBackend(robot, 0.01, GrooveConfig(shapes=shapes))  # builds with g = 4
    assert (
        backend.solve(SharedController(robot, ControllerConfig()).policy._task_set).status == "ok"
    )
