"""Self-handover goal arbitration (SPEC 6.3b): objective, solver, fallbacks, blending."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from scipy.optimize import minimize

from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import Side
from qp_bimanual.tasks.handover_arbitration import (
    ArbitrationConfig,
    ArbitrationResult,
    ArbitrationWeights,
    HandoverArbitration,
    arbitration_objective,
    blend_goals,
)

WORKSPACE_CENTRE = np.array([0.4, 0.0, 1.0])  # [m]


def random_input(rng: np.random.Generator) -> tuple[np.ndarray, float, np.ndarray]:
    """Goals 0–0.5 m apart around the workspace centre, d_t in [0, 0.5] m, A_prev near g."""
    centre = WORKSPACE_CENTRE + rng.uniform(-0.1, 0.1, 3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    half = 0.5 * rng.uniform(0.0, 0.5) * axis
    g = np.stack([centre - half, centre + half])  # rows LEFT, RIGHT
    d_t = float(rng.uniform(0.0, 0.5))
    A_prev = g + rng.normal(scale=0.02, size=(2, 3))
    return g, d_t, A_prev


def scipy_reference(
    g: np.ndarray, d_t: float, A_prev: np.ndarray, config: ArbitrationConfig, x0: np.ndarray
) -> np.ndarray:
    """argmin of the NumPy objective by BFGS (central-difference gradient), from x0."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "precision loss" at gtol 1e-10 is expected
        result = minimize(
            lambda x: arbitration_objective(x, g, d_t, A_prev, config),
            x0.reshape(6),
            method="BFGS",
            jac="3-point",
            options={"gtol": 1e-10, "maxiter": 5000},
        )
    return result.x.reshape(2, 3)


# --- objective and gradient ------------------------------------------------------------


@pytest.mark.parametrize("smoothing_eps", [1e-4, 1.0])
def test_casadi_objective_equals_numpy_reference(smoothing_eps: float) -> None:
    """The CasADi objective equals the independent NumPy objective at random points."""
    config = ArbitrationConfig(smoothing_eps=smoothing_eps)
    arbitration = HandoverArbitration(config)
    rng = np.random.default_rng(0)
    for _ in range(30):
        g, d_t, A_prev = random_input(rng)
        A = g + rng.normal(scale=0.1, size=(2, 3))
        f, _ = arbitration.objective_and_gradient(A, g, d_t, A_prev)
        assert f == pytest.approx(arbitration_objective(A, g, d_t, A_prev, config), rel=1e-12)


@pytest.mark.parametrize("smoothing_eps", [1e-4, 1.0])
def test_gradient_matches_central_differences(smoothing_eps: float) -> None:
    """The CasADi gradient matches central finite differences of the NumPy objective."""
    config = ArbitrationConfig(smoothing_eps=smoothing_eps)
    arbitration = HandoverArbitration(config)
    rng = np.random.default_rng(1)
    h = 1e-6  # [m]
    for _ in range(20):
        g, d_t, A_prev = random_input(rng)
        A = g + rng.normal(scale=0.1, size=(2, 3))
        _, grad = arbitration.objective_and_gradient(A, g, d_t, A_prev)
        fd = np.zeros((2, 3))
        for index in np.ndindex(2, 3):
            step = np.zeros((2, 3))
            step[index] = h
            f_plus = arbitration_objective(A + step, g, d_t, A_prev, config)
            f_minus = arbitration_objective(A - step, g, d_t, A_prev, config)
            fd[index] = (f_plus - f_minus) / (2 * h)
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6)


def test_objective_terms_by_hand() -> None:
    """Each χ term, isolated by its weight, has its defining value (rows are LEFT, RIGHT)."""
    g = np.array([[0.4, 0.1, 1.0], [0.4, -0.1, 1.0]])
    A = g + np.array([[0.0, -0.03, 0.0], [0.0, 0.01, 0.0]])  # hands 0.16 m apart
    A_prev = A + np.array([[0.003, 0.0, 0.0], [0.0, 0.0, 0.004]])
    d_t = 0.1

    def f(**weights: float) -> float:
        w = {"distance": 0.0, "goal": 0.0, "balance": 0.0, "smoothness": 0.0, **weights}
        config = ArbitrationConfig(
            weights=ArbitrationWeights(**w), norm_eps=1e-30, smoothing_eps=1e-30
        )
        return arbitration_objective(A, g, d_t, A_prev, config)

    assert Side.LEFT == 0 and Side.RIGHT == 1
    assert f(distance=1.0) == pytest.approx((0.16 - 0.1) ** 2)
    assert f(goal=1.0) == pytest.approx(0.03**2 + 0.01**2)
    assert f(balance=1.0) == pytest.approx((0.01 - 0.03) ** 2)
    assert f(smoothness=1.0) == pytest.approx(0.003 + 0.004)


# --- solver ----------------------------------------------------------------------------


@pytest.mark.parametrize("newton_steps", [4, 0])
@pytest.mark.parametrize("smoothing_eps", [1e-4, 1.0])
def test_solution_matches_scipy_reference(smoothing_eps: float, newton_steps: int) -> None:
    """Over 50 seeded realistic inputs the solution equals SciPy's BFGS minimum to 1e-5 m,
    with the Newton fast path (and its sqpmethod fallback) and with sqpmethod alone."""
    config = ArbitrationConfig(smoothing_eps=smoothing_eps, newton_steps=newton_steps)
    arbitration = HandoverArbitration(config)
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(50):
        g, d_t, A_prev = random_input(rng)
        arbitration.reset(A_prev)  # both start from the same warm start
        result = arbitration.solve(g, d_t, A_prev)
        assert result.success, result.message
        reference = scipy_reference(g, d_t, A_prev, config, x0=A_prev)
        worst = max(worst, float(np.abs(result.A - reference).max()))
    assert worst < 1e-5
    assert arbitration.failures == 0 and arbitration.solves == 50


def test_result_shape_and_types() -> None:
    """solve returns a (2, 3) float copy, an int iteration count and an empty message."""
    arbitration = HandoverArbitration()
    g = np.array([[0.4, 0.1, 1.0], [0.4, -0.1, 1.0]])
    result = arbitration.solve(g, 0.1)
    assert isinstance(result, ArbitrationResult)
    assert result.success and result.message == ""
    assert result.A.shape == (2, 3) and result.A.dtype == np.float64
    assert isinstance(result.iterations, int) and result.iterations >= 1
    result.A[:] = 0.0  # the caller owns it: the warm start is unaffected
    assert arbitration.solve(g, 0.1).success


@pytest.mark.parametrize("newton_steps", [4, 0])
def test_warm_start_slowly_moving_inputs(newton_steps: int) -> None:
    """Slowly moving inputs: the Newton fast path always succeeds (or, alone, sqpmethod
    takes ≤ 2 iterations a tick) and the output is smooth, without jumps."""
    arbitration = HandoverArbitration(ArbitrationConfig(newton_steps=newton_steps))
    ticks = 300
    t = np.arange(ticks) * 0.01  # [s] 100 Hz
    centre = np.stack([0.4 + 0.05 * np.sin(t), 0.02 * np.sin(2 * t), np.ones(ticks)], axis=1)
    separation = 0.3 - 0.2 * t / t[-1]  # the hands approach at 7 cm/s
    half = np.outer(separation / 2, [0.0, 1.0, 0.0])
    g = np.stack([centre + half, centre - half], axis=1)  # left at +y
    d_t = separation - 0.04
    A = np.empty_like(g)
    iterations = np.empty(ticks, dtype=int)
    for k in range(ticks):
        result = arbitration.solve(g[k], d_t[k])
        assert result.success, result.message
        A[k], iterations[k] = result.A, result.iterations
    if newton_steps:
        assert arbitration.newton_fallbacks == 0
    else:
        assert iterations[1:].max() <= 2
    step = np.linalg.norm(np.diff(A, axis=0), axis=2)  # [m] per tick and hand
    goal_step = np.linalg.norm(np.diff(g, axis=0), axis=2)
    assert step.max() <= 2.5 * goal_step.max()  # the first tick only pulls partly toward A*
    assert step[10:].max() <= 1.1 * goal_step.max()
    jerk = np.linalg.norm(np.diff(A[10:], n=2, axis=0), axis=2)
    assert jerk.max() < 5e-5  # [m]: no kinks once the transient has passed


def test_self_handover_fixed_point() -> None:
    """Goals 0.11 m apart, d_t = 0.05 m: the fixed point brings the hands to ≈ d_t, symmetric."""
    arbitration = HandoverArbitration()
    middle = WORKSPACE_CENTRE
    axis = np.array([0.3, -1.0, 0.2]) / np.linalg.norm([0.3, -1.0, 0.2])  # left → right
    g = np.stack([middle - 0.055 * axis, middle + 0.055 * axis])
    d_t = 0.05
    A = g
    for _ in range(200):
        result = arbitration.solve(g, d_t)  # A_prev = the previous solution
        assert result.success, result.message
        moved = float(np.abs(result.A - A).max())
        A = result.A
        if moved < 1e-10:
            break
    assert moved < 1e-10
    distance = float(np.linalg.norm(A[1] - A[0]))
    assert abs(distance - d_t) < 5e-3
    # On the axis: min 12 (r − 0.05)² + 2 ((0.11 − r)/2)²  ⇒  r = 1.31/25 = 52.4 mm.
    assert distance == pytest.approx(1.31 / 25, abs=1e-6)
    np.testing.assert_allclose(A.mean(axis=0), middle, atol=1e-7)
    np.testing.assert_allclose(A[1] - A[0], distance * axis, atol=1e-7)
    shift = np.linalg.norm(A - g, axis=1)
    assert shift[0] == pytest.approx(shift[1], abs=1e-8)


def test_smoothness_dead_band_with_tiny_epsilon() -> None:
    """ε4 = (1 mm)²: χ4 is a 5 cost/m dead band, A stays at A_prev while ‖A_prev − g‖ < 2.5 m."""
    config = ArbitrationConfig(smoothing_eps=1e-6)  # ℓ = 1 mm
    arbitration = HandoverArbitration(config)
    g = np.array([[0.4, 0.1, 1.0], [0.4, -0.1, 1.0]])
    d_t = 0.2  # = ‖g_r − g_l‖: χ1 and χ3 are zero along a common shift
    shift = np.array([1.0, 0.0, 0.0])
    for offset in (0.1, 1.0, 2.4):  # [m] the goal pull 2·offset < ω4 = 5: frozen
        A_prev = g + offset * shift
        arbitration.reset(A_prev)
        result = arbitration.solve(g, d_t, A_prev)
        assert result.success, result.message
        assert np.abs(result.A - A_prev).max() < 4e-3  # within a few ℓ of A_prev
    for offset in (2.6, 3.0):  # beyond 2.5 m the goal pull wins: ‖A − g‖ = ω4/(2ω2) = 2.5 m
        A_prev = g + offset * shift
        arbitration.reset(A_prev)
        result = arbitration.solve(g, d_t, A_prev)
        assert result.success, result.message
        np.testing.assert_allclose((result.A - g) @ shift, [2.5, 2.5], atol=1e-3)
    # The default ε4 = 1 m² (ℓ = 1 m) is quadratic here, χ4 ≈ 2.5‖δ‖² per hand: a tick
    # moves A by 2/7 of the way from A_prev to g (min t² + 2.5 (t − 0.1)² ⇒ t = 0.1·5/7).
    default = HandoverArbitration()
    A_prev = g + 0.1 * shift
    default.reset(A_prev)
    result = default.solve(g, d_t, A_prev)
    np.testing.assert_allclose((result.A - g) @ shift, 0.1 * 5 / 7, rtol=1e-3)


def test_chi4_is_quadratic_below_its_length_scale() -> None:
    """For ‖δ‖ ≪ ℓ = √ε4, ω4‖δ‖_ε4 ≈ ω4 ℓ + ω4/(2ℓ)‖δ‖² (the documented quadratic regime)."""
    ell = 0.5  # [m]
    w = ArbitrationWeights(distance=0.0, goal=0.0, balance=0.0, smoothness=5.0)
    config = ArbitrationConfig(weights=w, smoothing_eps=ell**2)
    g = np.zeros((2, 3))
    A_prev = np.zeros((2, 3))
    A = np.array([[0.01, 0.0, 0.0], [0.0, 0.02, 0.0]])  # ‖δ‖ = 1 cm and 2 cm
    expected = 2 * 5.0 * ell + 5.0 / (2 * ell) * (0.01**2 + 0.02**2)
    assert arbitration_objective(A, g, 0.0, A_prev, config) == pytest.approx(expected, rel=1e-6)


# --- failures --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad",
    [
        {"g_nan": True},
        {"d_t": float("nan")},
        {"d_t": float("inf")},
        {"d_t": -0.01},
        {"A_prev_inf": True},
        {"d_t": "far"},
    ],
)
def test_bad_numeric_input_falls_back_to_g(bad: dict) -> None:
    """Non-finite g, d_t or A_prev (or d_t < 0): A = g, a counted failure, then recovery."""
    arbitration = HandoverArbitration()
    g = np.array([[0.4, 0.1, 1.0], [0.4, -0.1, 1.0]])
    assert arbitration.solve(g, 0.1).success
    g_bad = g.copy()
    if bad.get("g_nan"):
        g_bad[1, 2] = np.nan
    A_prev = np.full((2, 3), np.inf) if bad.get("A_prev_inf") else None
    result = arbitration.solve(g_bad, bad.get("d_t", 0.1), A_prev)
    assert not result.success and result.message
    assert result.iterations == 0
    np.testing.assert_array_equal(result.A, g_bad)  # NaN positions compare equal here
    assert result.A is not g_bad
    assert arbitration.failures == 1 and arbitration.solves == 2
    recovered = arbitration.solve(g, 0.1)
    assert recovered.success and np.isfinite(recovered.A).all()
    assert arbitration.failures == 1


def test_forced_solver_failure_falls_back_and_resets_warm_start() -> None:
    """max_iter = 1 from a far warm start fails: A = g, counted, next tick starts from g."""
    arbitration = HandoverArbitration(ArbitrationConfig(max_iter=1, newton_steps=0))
    g = np.array([[0.4, 0.1, 1.0], [0.4, -0.1, 1.0]])
    arbitration.reset(g + 0.5)
    result = arbitration.solve(g, 0.05)
    assert not result.success
    assert "Maximum_Iterations_Exceeded" in result.message
    assert result.iterations == 2  # the first attempt and the retry from the spread start
    np.testing.assert_array_equal(result.A, g)
    assert arbitration.failures == 1 and arbitration.retries == 1
    # A = g is optimal when d_t = ‖g_r − g_l‖ and A_prev = g: it converges at once only if
    # the warm start (x0 and the default A_prev) was reset to g by the failure.
    result = arbitration.solve(g, 0.2)
    assert result.success and result.iterations == 0
    np.testing.assert_allclose(result.A, g, atol=1e-12)


def test_retry_rescues_a_failed_first_attempt() -> None:
    """A first attempt that fails (max_iter = 1, far start) is retried from the spread start."""
    g = np.array([[0.4, 0.1, 1.0], [0.4, -0.1, 1.0]])
    config = ArbitrationConfig(max_iter=1, newton_steps=0)
    no_retry = HandoverArbitration(dataclasses.replace(config, retry=False))
    no_retry.reset(g + 0.5)
    assert not no_retry.solve(g, 0.2, A_prev=g).success
    assert no_retry.retries == 0 and no_retry.failures == 1
    with_retry = HandoverArbitration(config)
    with_retry.reset(g + 0.5)
    result = with_retry.solve(g, 0.2, A_prev=g)  # spread start = g here: already optimal
    assert result.success and with_retry.retries == 1 and with_retry.failures == 0
    assert result.iterations == 1  # 1 (failed) + 0 (converged at the spread start)
    np.testing.assert_allclose(result.A, g, atol=1e-9)


def test_casadi_exception_and_non_finite_output_fall_back() -> None:
    """A CasADi exception or a non-finite solver output gives A = g and counts a failure."""
    arbitration = HandoverArbitration(ArbitrationConfig(retry=False, newton_steps=0))
    g = np.array([[0.4, 0.1, 1.0], [0.4, -0.1, 1.0]])
    evaluate = arbitration._evaluate

    def raising() -> None:
        raise RuntimeError("simulated CasADi failure")

    arbitration._evaluate = raising
    result = arbitration.solve(g, 0.1)
    assert not result.success and "simulated CasADi failure" in result.message
    np.testing.assert_array_equal(result.A, g)

    def nan_output() -> None:
        evaluate()
        arbitration._x[:] = np.nan

    arbitration._evaluate = nan_output
    result = arbitration.solve(g, 0.1)
    assert not result.success and "non-finite" in result.message
    np.testing.assert_array_equal(result.A, g)
    assert arbitration.failures == 2
    arbitration._evaluate = evaluate
    assert arbitration.solve(g, 0.1).success


def test_solver_is_silent(capfd: pytest.CaptureFixture[str]) -> None:
    """Nothing is printed: not on success, not on failure, not on an indefinite Hessian."""
    g = np.array([[0.4, 0.1, 1.0], [0.4, -0.1, 1.0]])
    HandoverArbitration().solve(g, 0.1)
    failing = HandoverArbitration(ArbitrationConfig(max_iter=1))
    failing.reset(g + 0.5)
    failing.solve(g, 0.05)
    close = np.array([[0.4, 0.001, 1.0], [0.4, -0.001, 1.0]])  # hands 2 mm apart, d_t 0.4 m
    HandoverArbitration().solve(close, 0.4)
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""


def test_wrong_shapes_raise() -> None:
    """Wrongly shaped arrays are programming errors and raise ValueError."""
    arbitration = HandoverArbitration()
    with pytest.raises(ValueError, match="shape"):
        arbitration.solve(np.zeros(6), 0.1)
    with pytest.raises(ValueError, match="shape"):
        arbitration.solve(np.zeros((2, 3)), 0.1, A_prev=np.zeros(3))
    with pytest.raises(ValueError, match="A_prev"):
        arbitration.reset(np.full((2, 3), np.nan))


# --- blending --------------------------------------------------------------------------

A_STAR = np.array([[0.4, 0.03, 1.0], [0.4, -0.03, 1.0]])
G = np.array([[0.4, 0.1, 1.0], [0.4, -0.1, 1.0]])


def test_blend_endpoints_are_exact() -> None:
    """d_t >= d_max gives g exactly, d_t <= d_touch gives A exactly."""
    for d_t in (0.5, 0.6, 10.0, float("inf")):
        np.testing.assert_array_equal(blend_goals(A_STAR, G, d_t, 0.02, 0.5), G)
    for d_t in (0.0, 0.01, 0.02):
        np.testing.assert_array_equal(blend_goals(A_STAR, G, d_t, 0.02, 0.5), A_STAR)
    np.testing.assert_array_equal(blend_goals(A_STAR, G, float("nan"), 0.02, 0.5), G)


def test_blend_is_monotone_between_the_endpoints() -> None:
    """Between d_touch and d_max the blend moves monotonically from A toward g."""
    d_ts = np.linspace(0.02, 0.5, 101)
    distance_to_g = [np.linalg.norm(blend_goals(A_STAR, G, d, 0.02, 0.5) - G) for d in d_ts]
    assert np.all(np.diff(distance_to_g) < 0)


def test_blend_square_root_exponent() -> None:
    """Exponent 0.5 (the SPEC's √λ): λ = 1/4 is the midpoint; d_touch = 0 gives λ = d_t/d_max."""
    middle = 0.5 * (A_STAR + G)
    d_t = 0.02 + 0.25 * (0.5 - 0.02)  # λ = 1/4
    np.testing.assert_allclose(blend_goals(A_STAR, G, d_t, 0.02, 0.5), middle, atol=1e-15)
    np.testing.assert_allclose(blend_goals(A_STAR, G, 0.125, 0.0, 0.5), middle, atol=1e-15)
    s = 0.25  # exponent 1: linear in λ
    linear = (1 - s) * A_STAR + s * G
    np.testing.assert_allclose(blend_goals(A_STAR, G, 0.125, 0.0, 0.5, exponent=1.0), linear)


@pytest.mark.parametrize(
    ("d_touch", "d_max", "exponent"),
    [(-0.01, 0.5, 0.5), (0.5, 0.5, 0.5), (0.6, 0.5, 0.5), (0.0, float("nan"), 0.5), (0, 0.5, 0)],
)
def test_blend_rejects_bad_calibration(d_touch: float, d_max: float, exponent: float) -> None:
    """0 <= d_touch < d_max (finite) and exponent > 0, else ConfigError."""
    with pytest.raises(ConfigError):
        blend_goals(A_STAR, G, 0.1, d_touch, d_max, exponent)


# --- configuration ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field_name", "value"),
    [
        ("distance", -1.0),
        ("goal", float("nan")),
        ("balance", float("inf")),
        ("smoothness", "5"),
    ],
)
def test_weights_validation_names_the_field(field_name: str, value: object) -> None:
    """A negative, non-finite or non-numeric weight raises ConfigError naming the field."""
    with pytest.raises(ConfigError, match=field_name):
        ArbitrationWeights(**{field_name: value})


@pytest.mark.parametrize(
    ("field_name", "value"),
    [
        ("norm_eps", 0.0),
        ("smoothing_eps", -1.0),
        ("smoothing_eps", float("nan")),
        ("max_iter", 0),
        ("max_iter", 2.5),
        ("max_iter", True),
        ("max_iter_ls", 0),
        ("tol_pr", 0.0),
        ("tol_du", float("inf")),
        ("retry", "yes"),
        ("weights", {"distance": 1.0}),
    ],
)
def test_config_validation_names_the_field(field_name: str, value: object) -> None:
    """An invalid ArbitrationConfig field raises ConfigError naming the field."""
    with pytest.raises(ConfigError, match=field_name):
        ArbitrationConfig(**{field_name: value})


def test_defaults_are_the_spec_weights() -> None:
    """The default weights are SPEC 6.3b's ω = (12, 1, 0.5, 5)."""
    w = ArbitrationConfig().weights
    assert (w.distance, w.goal, w.balance, w.smoothness) == (12.0, 1.0, 0.5, 5.0)


def test_newton_fast_path_rejects_a_saddle_and_falls_back() -> None:
    """A Newton end point that is not a strict minimum (here: started on the symmetric
    saddle where both hands sit on the same point) is rejected; sqpmethod then finds the
    SciPy minimum."""
    config = ArbitrationConfig()
    arbitration = HandoverArbitration(config)
    g = np.array([[0.4, 0.05, 1.0], [0.4, -0.05, 1.0]])
    centre = np.tile(g.mean(axis=0), (2, 1))
    arbitration.reset(centre)
    result = arbitration.solve(g, 0.3, A_prev=g)
    assert result.success
    reference = scipy_reference(g, 0.3, g, config, x0=g)
    assert np.abs(result.A - reference).max() < 1e-5
    assert arbitration.newton_fallbacks == 1
