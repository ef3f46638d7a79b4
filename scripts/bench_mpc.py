"""Benchmark one MPC step against the raw OSQP solve inside it.

For an arm (default UR5) regulated to its reference posture from a perturbed
start (closed loop on the discrete model), times every ``MPC.control`` call
(LTI: vector updates only; LTV: matrix values too) and reports the median
and p99 next to the OSQP solve + polish time OSQP itself measured in the same
calls.
Prints one JSON object; ``overhead_ratio`` = step time / OSQP solve time.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from armstack import models
from armstack.experiments import cli
from armstack.stack.mpc import MPC


def run(arm, mode: str, N: int, steps: int, seed: int) -> dict:
    dyn = arm.discretize(0.01)
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[1e3 * np.ones(arm.nq), np.ones(arm.nv)])
    mpc = MPC(dyn, N=N, Q=Q, R=1e-3 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, mode=mode)
    rng = np.random.default_rng(seed)
    x = x_g + np.r_[0.5 * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
    xs_ref, us_ref = np.tile(x_g, (N + 1, 1)), np.tile(u_g, (N, 1))
    wall, osqp_t, iters = [], [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        # LTI regulates to its goal (vector updates only); LTV is given the window.
        u, info = mpc.control(x) if mode == "lti" else mpc.control(x, xs_ref, us_ref)
        wall.append(time.perf_counter() - t0)
        osqp_t.append(info.solve_time_s)
        iters.append(info.iterations)
        x = dyn.step(x, u)
    wall, osqp_t = np.array(wall) * 1e3, np.array(osqp_t) * 1e3
    return {
        "mode": mode,
        "horizon": N,
        "steps": steps,
        "step_ms": {"median": float(np.median(wall)), "p99": float(np.percentile(wall, 99))},
        "osqp_solve_ms": {"median": float(np.median(osqp_t)), "p99": float(np.percentile(osqp_t, 99))},
        "osqp_iterations_median": float(np.median(iters)),
        "overhead_ratio_median": float(np.median(wall) / np.median(osqp_t)),
        "final_error_rad": float(np.max(np.abs(x - x_g)[: arm.nq])),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="ur5")
    parser.add_argument("--horizon", type=cli.int_range(1), default=20, help="MPC horizon (steps)")
    parser.add_argument("--steps", type=cli.int_range(1), default=200,
                        help="closed-loop steps timed per mode")
    parser.add_argument("--seed", type=cli.seed, default=0)
    args = parser.parse_args(argv)
    try:
        arm = models.load_arm(args.robot)
    except models.ArmstackError as exc:
        parser.error(str(exc))
    report = {"benchmark": "mpc", "robot": arm.name,
              "results": [run(arm, mode, args.horizon, args.steps, args.seed) for mode in ("lti", "ltv")]}
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
