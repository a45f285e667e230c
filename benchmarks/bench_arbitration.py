"""Per-tick cost of the self-handover goal arbitration (SPEC 6.3b), warm-started.

Feeds ``HandoverArbitration.solve`` a realistic moving input at 100 Hz: goals around
(0.4, 0, 1.0) m whose separation sweeps 0.05–0.40 m (the hands coming together for a
handover and parting again), an operator hand distance that lags and undershoots it,
and 1 mm / 2 mm of tracking noise; ``A_prev`` is the previous solution (the default).
Prints median / p99 / max wall time of ``solve`` [µs], iterations (Newton steps or
sqpmethod iterations), failures and Newton fast-path rejections ("to sqp") for a few
settings, plus the bare sqpmethod call (buffer evaluation + stats) and a dict call.

Usage: python benchmarks/bench_arbitration.py [--ticks 3000] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from qp_bimanual.tasks.handover_arbitration import ArbitrationConfig, HandoverArbitration

DT = 0.01  # [s] control tick


def moving_input(ticks: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(ticks, 2, 3) goals [m] and (ticks,) operator hand distances [m]."""
    rng = np.random.default_rng(seed)
    t = np.arange(ticks) * DT
    centre = np.stack(
        [0.4 + 0.05 * np.sin(0.6 * t), 0.03 * np.sin(0.9 * t + 0.3), 1.0 + 0.04 * np.sin(0.4 * t)],
        axis=1,
    )
    separation = 0.225 + 0.175 * np.cos(2 * np.pi * t / 6.0)  # [m], 6 s period
    heading = 0.3 * np.sin(0.5 * t)  # the hand axis turns slowly in the horizontal plane
    axis = np.stack([np.sin(heading), -np.cos(heading), np.zeros_like(t)], axis=1)  # left→right
    g = np.stack(
        [centre - 0.5 * separation[:, None] * axis, centre + 0.5 * separation[:, None] * axis],
        axis=1,
    )
    g += rng.normal(scale=0.001, size=g.shape)
    d_t = np.clip(
        0.9 * np.roll(separation, 5) - 0.02 + rng.normal(scale=0.002, size=ticks), 0, None
    )
    return g, d_t


def run(config: ArbitrationConfig, g: np.ndarray, d_t: np.ndarray) -> dict[str, float]:
    arbitration = HandoverArbitration(config)
    for k in range(50):  # warm-up (first calls allocate)
        arbitration.solve(g[k], float(d_t[k]))
    arbitration = HandoverArbitration(config)
    times = np.empty(len(d_t))
    iterations = np.empty(len(d_t))
    clock = time.perf_counter_ns
    for k in range(len(d_t)):
        d = float(d_t[k])
        t0 = clock()
        result = arbitration.solve(g[k], d)
        times[k] = clock() - t0
        iterations[k] = result.iterations
    times *= 1e-3
    return {
        "median": float(np.median(times)),
        "p99": float(np.percentile(times, 99)),
        "max": float(times.max()),
        "it_mean": float(iterations.mean()),
        "it_max": float(iterations.max()),
        "failures": float(arbitration.failures),
        "retries": float(arbitration.retries),
        "fallbacks": float(arbitration.newton_fallbacks),
    }


def bare_calls(g: np.ndarray, d_t: np.ndarray) -> tuple[float, float]:
    """Median µs of the bare sqpmethod buffer call (+ stats) and of a dict call."""
    arbitration = HandoverArbitration()
    solver = arbitration._solver
    buffer_times, dict_times = [], []
    x0 = g[0].reshape(6).copy()
    for k in range(len(d_t)):
        p = np.concatenate([g[k].reshape(6), [d_t[k]], x0])
        arbitration._x0[:] = x0
        arbitration._p[:] = p
        t0 = time.perf_counter_ns()
        arbitration._evaluate()
        arbitration._buffer.stats()
        t1 = time.perf_counter_ns()
        solver(x0=x0, p=p)
        t2 = time.perf_counter_ns()
        buffer_times.append(t1 - t0)
        dict_times.append(t2 - t1)
        x0 = arbitration._x.copy()
    return float(np.median(buffer_times)) * 1e-3, float(np.median(dict_times)) * 1e-3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    g, d_t = moving_input(args.ticks, args.seed)
    settings = {
        "default (eps4 = 1 m^2)": ArbitrationConfig(),
        "3 Newton steps": ArbitrationConfig(newton_steps=3),
        "sqpmethod only": ArbitrationConfig(newton_steps=0),
        "eps4 = 1e-4 m^2": ArbitrationConfig(smoothing_eps=1e-4),
        "sqp only, tol_du = 1e-8": ArbitrationConfig(newton_steps=0, tol_du=1e-8, tol_pr=1e-8),
    }
    print(f"HandoverArbitration.solve, {args.ticks} warm-started ticks (seed {args.seed})")
    header = f"{'setting':<24}{'median':>9}{'p99':>9}{'max':>9}{'it mean':>9}{'it max':>8}"
    print(header + f"{'fail':>6}{'retry':>7}{'to sqp':>8}   [µs]")
    for name, config in settings.items():
        r = run(config, g, d_t)
        print(
            f"{name:<24}{r['median']:>9.1f}{r['p99']:>9.1f}{r['max']:>9.1f}{r['it_mean']:>9.2f}"
            f"{r['it_max']:>8.0f}{r['failures']:>6.0f}{r['retries']:>7.0f}{r['fallbacks']:>8.0f}"
        )
    buffer_us, dict_us = bare_calls(g, d_t)
    print(
        f"bare sqpmethod buffer call + stats(): median {buffer_us:.1f} µs; "
        f"dict call {dict_us:.1f} µs"
    )


if __name__ == "__main__":
    main()
