"""Self-handover goal arbitration (SPEC 6.3b): a 6-variable NLP solved every tick.

Given the relative-mapped goal positions ``g`` (2, 3) (row :class:`~qp_bimanual.hands.Side`,
``LEFT = 0``, ``RIGHT = 1``; metres, robot world frame), the operator's hand distance
``d_t`` [m] and the previous output ``A_prev`` (2, 3), find candidate goals ``A`` (2, 3):

    min_A  ω1 χ1 + ω2 χ2 + ω3 χ3 + ω4 χ4
    χ1 = (‖A_r − A_l‖ − d_t)²                          robot hands as far apart as the operator's
    χ2 = ‖A_r − g_r‖² + ‖A_l − g_l‖²                    stay near the relative mapping
    χ3 = (‖g_r − A_r‖ − ‖g_l − A_l‖)²                    equal displacement on both sides
    χ4 = ‖A_r − A_r,prev‖ + ‖A_l − A_l,prev‖             smooth output

Every norm is smoothed, ‖v‖_ε = √(v·v + ε), so the NLP is twice differentiable: ε =
``norm_eps`` in χ1 and χ3 (it only matters at zero length) and ε4 = ``smoothing_eps`` in
χ4 (see :class:`ArbitrationConfig`). :func:`blend_goals` then blends ``A*`` with ``g`` by
the operator's hand distance (SPEC eq. 20).

The NLP is built once in CasADi with parameters ``p = [g (6), d_t, A_prev (6)]`` and
evaluated through :meth:`casadi.Function.buffer` s on preallocated NumPy arrays (no
per-call argument conversion; a dict call costs ≈ 30 µs more). Each tick first tries a
fast path: four undamped Newton steps from the warm start, compiled into one SX
function (≈ 25 µs), accepted only where the gradient vanishes (‖∇f‖_∞ ≤ 1e-8) and the
Hessian is positive definite; otherwise ``sqpmethod`` + ``qrqp`` (exact Hessian, line
search) solves the tick (≈ 45 µs warm). On the input of ``benchmarks/
bench_arbitration.py`` the fast path is accepted on 99.8 % of the ticks (three steps:
98 %, which put the slower sqpmethod ticks into the p99).
:func:`arbitration_objective` is an independent NumPy implementation (the test reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qp_bimanual.deps import require
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import Side

_N_X = 6  # decision variables: A.ravel() = [A_l (3), A_r (3)]
_N_P = 13  # parameters: [g.ravel() (6), d_t, A_prev.ravel() (6)]


def _check_number(value: Any, owner: str, name: str, *, positive: bool) -> None:
    """ConfigError naming ``owner.name`` unless ``value`` is a finite real (> 0 or >= 0)."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (value > 0.0 if positive else value >= 0.0)
    if not ok:
        bound = "> 0" if positive else ">= 0"
        raise ConfigError(f"{owner}.{name} must be a finite number {bound}, got {value!r}")


@dataclass(frozen=True)
class ArbitrationWeights:
    """The weights ω of the four terms (SPEC 6.3b: ω = 12, 1, 0.5, 5).

    Attributes:
        distance: ω1 of χ1, match the operator's hand distance  # [cost] / [m]²
        goal: ω2 of χ2, stay near the relative-mapped goals  # [cost] / [m]²
        balance: ω3 of χ3, equal displacement of both hands  # [cost] / [m]²
        smoothness: ω4 of χ4, small change from the previous output  # [cost] / [m]
    """

    distance: float = 12.0
    goal: float = 1.0
    balance: float = 0.5
    smoothness: float = 5.0

    def __post_init__(self) -> None:
        for name in ("distance", "goal", "balance", "smoothness"):
            _check_number(getattr(self, name), "ArbitrationWeights", name, positive=False)


@dataclass(frozen=True)
class ArbitrationConfig:
    """Objective and solver settings of :class:`HandoverArbitration` (validated).

    Attributes:
        weights: the term weights ω.
        norm_eps: ε of the smoothed norms in χ1 and χ3  # [m²]
        smoothing_eps: ε4 of the two norms in χ4  # [m²]. ε4 = ℓ² sets the step length ℓ
            below which χ4 is quadratic, ≈ ω4/(2ℓ)‖δ‖² per hand; above ℓ it is ≈ ω4‖δ‖.
            A tiny ε4 makes χ4 an L1-like dead band of ω4 = 5 [cost]/[m] per hand that
            freezes the output: a hand's goal pull 2ω2‖A − g‖ overcomes it only when
            ‖A − g‖ > ω4/(2ω2) = 2.5 m; only a large χ1 error (pull 2ω1|r − d_t| = 24 |r − d_t|,
            r = ‖A_r − A_l‖) still moves the hands. The default ℓ = 1 m is quadratic over the
            workspace (≈ 2.5‖δ‖²): against the goal term alone a tick moves A 2/7 of the way
            from A_prev to g, a first-order filter of ≈ 3 ticks.
        max_iter: sqpmethod iteration limit (a warm-started tick typically needs 1–3).
        max_iter_ls: sqpmethod line-search iterations (backtracking halvings). CasADi's
            default 3 accepts an ascent step where χ1 makes the Hessian indefinite (hands
            much closer than ``d_t``), which can then diverge; 10 avoided that in stress tests.
        tol_pr: sqpmethod primal tolerance (there are no constraints: never binding).
        tol_du: sqpmethod dual tolerance, ‖∇f‖_∞ at the returned point  # [cost] / [m].
            The position error is ≈ tol_du / (smallest Hessian eigenvalue, ≈ 2ω2 or more);
            below ≈ 1e-7 solves start to stop at round-off (Search_Direction_Becomes_Too_Small).
        retry: after a failed solve, retry once from the "spread" start (the goals'
            midpoint ± d_t/2 along g_r − g_l, where χ1 = 0 and its Hessian is PSD)
            before falling back to ``g``.
        newton_steps: length of the fast path, a fixed sequence of undamped Newton steps
            from the warm start evaluated as one compiled CasADi expression (0: always
            sqpmethod). Accepted only at a verified strict local minimum (below); else the
            tick falls back to sqpmethod.
        newton_tol: the fast path's acceptance: ‖∇f‖_∞ ≤ newton_tol  # [cost] / [m],
            and a positive-definite Hessian (all LDLᵀ pivots > 0).
    """

    weights: ArbitrationWeights = field(default_factory=ArbitrationWeights)
    norm_eps: float = 1e-8
    smoothing_eps: float = 1.0
    max_iter: int = 20
    max_iter_ls: int = 10
    tol_pr: float = 1e-6
    tol_du: float = 1e-6
    retry: bool = True
    newton_steps: int = 4
    newton_tol: float = 1e-8

    def __post_init__(self) -> None:
        if not isinstance(self.weights, ArbitrationWeights):
            raise ConfigError(
                f"ArbitrationConfig.weights must be ArbitrationWeights, got {self.weights!r}"
            )
        for name in ("norm_eps", "smoothing_eps", "tol_pr", "tol_du", "newton_tol"):
            _check_number(getattr(self, name), "ArbitrationConfig", name, positive=True)
        for name in ("max_iter", "max_iter_ls"):
            value = getattr(self, name)
            if not (
                isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 1
            ):
                raise ConfigError(
                    f"ArbitrationConfig.{name} must be an integer >= 1, got {value!r}"
                )
        steps = self.newton_steps
        if not (
            isinstance(steps, (int, np.integer)) and not isinstance(steps, bool) and steps >= 0
        ):
            raise ConfigError(
                f"ArbitrationConfig.newton_steps must be an integer >= 0, got {steps!r}"
            )
        if not isinstance(self.retry, bool):
            raise ConfigError(f"ArbitrationConfig.retry must be a bool, got {self.retry!r}")


@dataclass(frozen=True, slots=True)
class ArbitrationResult:
    """One tick of the arbitration.

    Attributes:
        A: (2, 3) candidate goal positions [m], row ``Side``. On failure: a copy of ``g``.
        success: the solver converged to a finite point.
        iterations: Newton steps of the fast path, or sqpmethod iterations (0 when no
            solver was called).
        message: ``""`` on success, else the solver's return status or the reason.
    """

    A: np.ndarray
    success: bool
    iterations: int
    message: str


def _smooth_norm(v: np.ndarray, eps: float) -> float:
    """‖v‖_ε = √(v·v + ε)  [m] (``eps`` in [m²])."""
    return math.sqrt(float(v @ v) + eps)


def arbitration_objective(
    A: np.ndarray, g: np.ndarray, d_t: float, A_prev: np.ndarray, config: ArbitrationConfig
) -> float:
    """Independent NumPy implementation of the objective (the test reference).

    f(A) = ω1 χ1 + ω2 χ2 + ω3 χ3 + ω4 χ4 [cost] for ``A``, ``g``, ``A_prev`` (2, 3) [m]
    (row ``Side``) and ``d_t`` [m], with the smoothed norms of the module docstring.
    """
    A = np.asarray(A, dtype=float).reshape(2, 3)
    g = np.asarray(g, dtype=float).reshape(2, 3)
    A_prev = np.asarray(A_prev, dtype=float).reshape(2, 3)
    w, eps, eps4 = config.weights, config.norm_eps, config.smoothing_eps
    left, right = Side.LEFT, Side.RIGHT
    chi1 = (_smooth_norm(A[right] - A[left], eps) - float(d_t)) ** 2
    chi2 = float(np.sum((A - g) ** 2))
    chi3 = (_smooth_norm(g[right] - A[right], eps) - _smooth_norm(g[left] - A[left], eps)) ** 2
    chi4 = _smooth_norm(A[right] - A_prev[right], eps4) + _smooth_norm(A[left] - A_prev[left], eps4)
    return w.distance * chi1 + w.goal * chi2 + w.balance * chi3 + w.smoothness * chi4


def blend_goals(
    A: np.ndarray,
    g: np.ndarray,
    d_t: float,
    d_touch: float,
    d_max: float,
    exponent: float = 0.5,
) -> np.ndarray:
    """SPEC eq. 20: p = (1 − λ^e) A + λ^e g, λ = clip((d_t − d_touch)/(d_max − d_touch), 0, 1).

    ``d_touch`` is the operator's calibrated hand distance when the hands touch (λ = 0
    there, as the paper defines it); ``d_touch = 0`` gives the SPEC's λ = clip(d_t/d_max,
    0, 1). Distances in [m]; ``A``, ``g`` (2, 3) [m]. ``d_t >= d_max`` returns ``g``
    exactly, ``d_t <= d_touch`` returns ``A`` exactly, and a non-finite ``d_t`` returns
    ``g`` (the relative mapping, the same fallback as a failed arbitration). Raises
    :class:`ConfigError` unless 0 <= d_touch < d_max (finite) and exponent > 0.
    """
    if not (math.isfinite(d_touch) and math.isfinite(d_max) and 0.0 <= d_touch < d_max):
        raise ConfigError(
            f"blend_goals: need 0 <= d_touch < d_max (finite, [m]), got d_touch={d_touch!r}, "
            f"d_max={d_max!r}"
        )
    if not (math.isfinite(exponent) and exponent > 0.0):
        raise ConfigError(f"blend_goals: exponent must be finite and > 0, got {exponent!r}")
    A = np.asarray(A, dtype=float)
    g = np.asarray(g, dtype=float)
    if A.shape != g.shape:
        raise ValueError(f"blend_goals: A {A.shape} and g {g.shape} must have the same shape")
    d_t = float(d_t)
    if not math.isfinite(d_t):
        return g.copy()
    lam = min(max((d_t - d_touch) / (d_max - d_touch), 0.0), 1.0)
    if lam >= 1.0:
        return g.copy()
    if lam <= 0.0:
        return A.copy()
    s = lam**exponent
    return (1.0 - s) * A + s * g


def _casadi_objective(ca: Any, x: Any, p: Any, config: ArbitrationConfig) -> Any:
    """The objective as a CasADi SX expression of ``x`` (6) and ``p`` (13)."""
    w, eps, eps4 = config.weights, config.norm_eps, config.smoothing_eps

    def norm(v: Any, e: float) -> Any:
        return ca.sqrt(ca.dot(v, v) + e)

    A_l, A_r = x[0:3], x[3:6]
    g_l, g_r, d_t = p[0:3], p[3:6], p[6]
    prev_l, prev_r = p[7:10], p[10:13]
    chi1 = (norm(A_r - A_l, eps) - d_t) ** 2
    chi2 = ca.sumsqr(A_r - g_r) + ca.sumsqr(A_l - g_l)
    chi3 = (norm(g_r - A_r, eps) - norm(g_l - A_l, eps)) ** 2
    chi4 = norm(A_r - prev_r, eps4) + norm(A_l - prev_l, eps4)
    return w.distance * chi1 + w.goal * chi2 + w.balance * chi3 + w.smoothness * chi4


class HandoverArbitration:
    """Solve the self-handover arbitration NLP once per tick, warm-started.

    The NLP is built once, at construction, and evaluated through a CasADi function
    buffer bound to preallocated arrays (no per-call conversion). :meth:`solve` never
    raises on bad numeric input: non-finite inputs or ``d_t < 0`` (the solver is then not
    called), an unsuccessful or non-finite solve (after the optional retry, see
    :attr:`ArbitrationConfig.retry`), or a CasADi exception all return ``A = g`` with
    ``success=False``, count in :attr:`failures` and drop the warm start, so the next
    tick starts from its ``g``.

    Attributes:
        config: the objective and solver settings.
        solves: number of :meth:`solve` calls.
        failures: number of those that fell back to ``g``.
        retries: number of failed first attempts that were retried from the spread start.
    """

    solves: int
    failures: int
    retries: int

    def __init__(self, config: ArbitrationConfig | None = None) -> None:
        if config is None:
            config = ArbitrationConfig()
        if not isinstance(config, ArbitrationConfig):
            raise ConfigError(
                f"HandoverArbitration: config must be an ArbitrationConfig, got {config!r}"
            )
        self.config = config
        self.solves = 0
        self.failures = 0
        self.retries = 0
        ca = require("casadi", "self-handover goal arbitration")
        x = ca.SX.sym("A", _N_X)
        p = ca.SX.sym("p", _N_P)
        f = _casadi_objective(ca, x, p, config)
        options = {
            "qpsol": "qrqp",
            "qpsol_options": {
                "print_iter": False,
                "print_header": False,
                "print_info": False,
                "error_on_fail": False,
                "record_time": False,
            },
            "hessian_approximation": "exact",
            "max_iter": int(config.max_iter),
            "max_iter_ls": int(config.max_iter_ls),
            "tol_pr": float(config.tol_pr),
            "tol_du": float(config.tol_du),
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
            "record_time": False,
        }
        nlp = {"x": x, "p": p, "f": f}
        self._solver = ca.nlpsol("handover_arbitration", "sqpmethod", nlp, options)
        self._fg = ca.Function(
            "handover_arbitration_fg", [x, p], [f, ca.gradient(f, x)], ["A", "p"], ["f", "grad"]
        )
        self._newton = _newton_function(ca, x, p, f, config.newton_steps)
        # Caller-owned buffers bound once; a tick only writes into them. An unbound (null)
        # input reads as zeros, so the bounds lbx = -inf, ubx = +inf must be bound too.
        self._x0 = np.zeros(_N_X)
        self._p = np.zeros(_N_P)
        self._lbx = np.full(_N_X, -np.inf)
        self._ubx = np.full(_N_X, np.inf)
        self._x = np.zeros(_N_X)
        self._f = np.zeros(1)
        self._buffer, self._evaluate = self._solver.buffer()
        for i, arr in enumerate((self._x0, self._p, self._lbx, self._ubx)):
            self._buffer.set_arg(i, memoryview(arr))
        self._buffer.set_res(0, memoryview(self._x))
        self._buffer.set_res(1, memoryview(self._f))
        self._warm = False  # True: self._x0 holds the previous solution (or reset's A_prev)
        self._newton_check = np.zeros(1 + _N_X)  # [‖∇f‖_∞, LDLᵀ pivots of ∇²f]
        if self._newton is not None:
            self._newton_buffer, self._newton_evaluate = self._newton.buffer()
            self._newton_buffer.set_arg(0, memoryview(self._x0))
            self._newton_buffer.set_arg(1, memoryview(self._p))
            self._newton_buffer.set_res(0, memoryview(self._x))
            self._newton_buffer.set_res(1, memoryview(self._newton_check))
        self.newton_fallbacks = 0  # ticks whose fast path was rejected (sqpmethod ran)

    def reset(self, A_prev: np.ndarray | None = None) -> None:
        """Forget the warm start: the next :meth:`solve` starts from its ``g``, or from
        ``A_prev`` (2, 3) [m] if given (which is then also that solve's default ``A_prev``).
        Raises ``ValueError`` unless ``A_prev`` is ``None`` or a finite (2, 3) array."""
        if A_prev is None:
            self._warm = False
            return
        A_prev = np.asarray(A_prev, dtype=float)
        if A_prev.shape != (2, 3) or not np.isfinite(A_prev).all():
            raise ValueError(f"reset: A_prev must be a finite (2, 3) array, got {A_prev!r}")
        self._x0[:] = A_prev.reshape(_N_X)
        self._warm = True

    def solve(
        self, g: np.ndarray, d_t: float, A_prev: np.ndarray | None = None
    ) -> ArbitrationResult:
        """One tick: A* = argmin_A f(A; g, d_t, A_prev), warm-started at the previous A*.

        Args:
            g: (2, 3) relative-mapped goals [m], row ``Side``.
            d_t: the operator's hand distance [m] (finite, >= 0).
            A_prev: (2, 3) reference of χ4 [m]; ``None`` = the previous solution (``g``
                right after construction, :meth:`reset` or a failure).

        Returns:
            The result; on failure ``A`` is a copy of ``g`` (see the class docstring).
            Raises ``ValueError`` only for wrongly shaped arrays (a programming error).
        """
        self.solves += 1
        g = np.array(g, dtype=float)  # a copy: it is also the fallback result
        if g.shape != (2, 3):
            raise ValueError(f"solve: g must have shape (2, 3), got {g.shape}")
        p, x0 = self._p, self._x0
        p[0:6] = g.reshape(_N_X)
        try:
            p[6] = d_t
        except (TypeError, ValueError):
            return self._fail(g, f"d_t must be a finite number >= 0, got {d_t!r}", 0)
        if not self._warm:
            x0[:] = p[0:6]
        if A_prev is None:
            p[7:13] = x0
        else:
            A_prev = np.asarray(A_prev, dtype=float)
            if A_prev.shape != (2, 3):
                raise ValueError(f"solve: A_prev must have shape (2, 3), got {A_prev.shape}")
            p[7:13] = A_prev.reshape(_N_X)
        if not (np.isfinite(p).all() and p[6] >= 0.0):
            return self._fail(g, "non-finite input or d_t < 0: solver not called", 0)
        if self._newton is not None and self._run_newton():
            x0[:] = self._x
            self._warm = True
            return ArbitrationResult(
                self._x.reshape(2, 3).copy(), True, self.config.newton_steps, ""
            )
        success, iterations, message = self._run()
        if not success and self.config.retry:
            self.retries += 1
            x0[:] = _spread_start(g, float(p[6]), x0)
            success, more, message = self._run()
            iterations += more
        if not success:
            return self._fail(g, message, iterations)
        x0[:] = self._x
        self._warm = True
        return ArbitrationResult(self._x.reshape(2, 3).copy(), True, iterations, "")

    def objective_and_gradient(
        self, A: np.ndarray, g: np.ndarray, d_t: float, A_prev: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """The CasADi objective f [cost] and its gradient ∂f/∂A (2, 3) [cost]/[m] at ``A``:
        the expressions the solver uses, for tests and diagnostics."""
        x = np.asarray(A, dtype=float).reshape(_N_X)
        p = np.concatenate(
            [
                np.asarray(g, dtype=float).reshape(6),
                [float(d_t)],
                np.asarray(A_prev, dtype=float).reshape(6),
            ]
        )
        f, grad = self._fg(x, p)
        return float(f), np.asarray(grad, dtype=float).reshape(2, 3)

    def _run_newton(self) -> bool:
        """The fast path: True when it reached a verified strict local minimum."""
        try:
            self._newton_evaluate()
        except RuntimeError:  # pragma: no cover - CasADi reports every error so
            return False
        check = self._newton_check
        ok = (
            bool(np.isfinite(self._x).all())
            and check[0] <= self.config.newton_tol
            and bool((check[1:] > 0.0).all())
        )
        if not ok:
            self.newton_fallbacks += 1
        return ok

    def _run(self) -> tuple[bool, int, str]:
        """One sqpmethod call on the bound buffers: (success, iterations, message)."""
        try:
            self._evaluate()
            stats = self._buffer.stats()
        except RuntimeError as exc:  # CasADi reports every error as RuntimeError
            return False, 0, f"CasADi error: {exc}"
        iterations = int(stats["iter_count"])
        if not stats["success"]:
            status = str(stats["return_status"])
            if status == "Solve_Succeeded":  # a stale status: the solver did not set one
                status = f"solver failed without a status ({stats['unified_return_status']})"
            return False, iterations, status
        if not np.isfinite(self._x).all():
            return False, iterations, "solver returned a non-finite point"
        return True, iterations, ""

    def _fail(self, g: np.ndarray, message: str, iterations: int) -> ArbitrationResult:
        self.failures += 1
        self._warm = False
        return ArbitrationResult(g, False, iterations, message)


def _newton_function(ca: Any, x: Any, p: Any, f: Any, steps: int) -> Any:
    """CasADi Function (x0, p) → (x_K, [‖∇f(x_K)‖_∞, the LDLᵀ pivots of ∇²f(x_K)]) for
    K = ``steps`` undamped Newton steps x ← x − ∇²f⁻¹ ∇f, unrolled into one SX expression
    (one call, no per-iteration overhead); ``None`` when ``steps`` is 0. Positive pivots
    certify a strict local minimum (Sylvester's criterion), so a saddle is rejected."""
    if steps == 0:
        return None
    H, grad = ca.hessian(f, x)
    hess_grad = ca.Function("hess_grad", [x, p], [H, grad])
    xk = x
    for _ in range(steps):
        Hk, gk = hess_grad(xk, p)
        xk = xk - ca.solve(Hk, gk)
    Hk, gk = hess_grad(xk, p)
    check = ca.vertcat(ca.norm_inf(gk), *_ldl_pivots(Hk))
    return ca.Function("handover_newton", [x, p], [xk, check])


def _ldl_pivots(H: Any) -> list[Any]:
    """Pivots d of H = L D Lᵀ (unpivoted, symbolic). H is positive definite iff every
    d_j > 0 (d_j is the ratio of consecutive leading principal minors); a zero or
    negative pivot makes the later ones non-finite or meaningless, and the check fails."""
    n = H.shape[0]
    L: list[list[Any]] = [[0.0] * n for _ in range(n)]
    d: list[Any] = []
    for j in range(n):
        d_j = H[j, j] - sum(L[j][k] * L[j][k] * d[k] for k in range(j))
        d.append(d_j)
        for i in range(j + 1, n):
            L[i][j] = (H[i, j] - sum(L[i][k] * L[j][k] * d[k] for k in range(j))) / d_j
    return d


def _spread_start(g: np.ndarray, d_t: float, x0: np.ndarray) -> np.ndarray:
    """The retry start (6,): the goals' midpoint ± d_t/2 along g_r − g_l (where χ1 = 0);
    the direction falls back to the previous start's, then to −y (right of left)."""
    left, right = g[Side.LEFT], g[Side.RIGHT]
    direction = right - left
    length = float(np.linalg.norm(direction))
    if length < 1e-9:
        direction = x0[3:6] - x0[0:3]
        length = float(np.linalg.norm(direction))
        if length < 1e-9:
            direction, length = np.array([0.0, -1.0, 0.0]), 1.0
    half = (0.5 * d_t / length) * direction
    middle = 0.5 * (left + right)
    return np.concatenate([middle - half, middle + half])
