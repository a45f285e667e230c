"""Per-tick cost of the hold's onset history (``AssistanceConfig.hold_onset``), median and
p99 [µs] of ``AssistancePolicy.step`` with recognised actions, with and without the rule,
in mimicry (``null``) and with a hold engaged; the two policies take turns in blocks of
500 calls so that the machine's slow and fast phases fall on both alike.

Usage: python benchmarks/bench_hold_onset.py [--robot qpb-torso] [--blocks 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.hold_onset import HoldOnset
from qp_bimanual.policy import AssistanceConfig
from qp_bimanual.robot import load_robot

BLOCK = 500  # calls per turn


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="qpb-torso")
    parser.add_argument("--blocks", type=int, default=20, help="turns per policy")
    args = parser.parse_args()
    robot = load_robot(args.robot)
    configs = {"with": AssistanceConfig(hold_onset=HoldOnset()), "without": AssistanceConfig()}
    for action in ("null", "right_hand_fixed"):
        policies = {
            name: SharedController(robot, ControllerConfig(assistance=config)).policy
            for name, config in configs.items()
        }
        T_world_ee = SharedController(robot, ControllerConfig()).T_world_ee.copy()
        rng = np.random.default_rng(0)
        times: dict[str, list[float]] = {name: [] for name in policies}
        for _ in range(args.blocks):
            for name, policy in policies.items():
                for _ in range(BLOCK):
                    T_world_goal = T_world_ee.copy()
                    T_world_goal[:, :3, 3] += rng.normal(0.0, 1e-3, (2, 3))  # [m] tracker noise
                    t0 = time.perf_counter()
                    policy.step(action, T_world_goal, T_world_ee, 0.3, 0.01, 1.0, True)
                    times[name].append(time.perf_counter() - t0)
        for name, samples in times.items():
            us = np.asarray(samples) * 1e6
            print(
                f"{action:17s} {name:7s} hold onset: median {np.median(us):6.2f} µs, "
                f"p99 {np.percentile(us, 99):6.2f} µs"
            )


if __name__ == "__main__":
    main()
