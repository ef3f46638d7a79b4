"""Benchmark one MPC step against OSQP's own time inside it.

For an arm (default UR5) on its discrete model in closed loop, times every
``MPC.control`` call, LTI (vector updates only) and LTV (the dynamics
linearised along the window, its Jacobians written into OSQP's matrix), over
two kinds of window:

* constant -- regulation to the reference posture from a perturbed start:
  the window never moves, so an LTV step re-linearises nothing;
* moving -- tracking a smooth reference (each joint 0.3 (1 - cos(pi t)) rad
  from the reference posture, made exact for the discrete model: torques
  from inverse dynamics of its semi-implicit Euler step) from a perturbed
  start: the window moves one knot a step.

OSQP's own time is what it measures itself: ``solve_time`` (ADMM),
``polish_time`` and ``update_time`` (the data updates, which OSQP reports
outside ``solve_time``; for LTV they include the matrix refactorisation).
``overhead_ratio_median`` is the median over the steps of
step time / (solve + polish + update) of the same call;
``overhead_ratio_of_medians`` the ratio of the medians.

Prints one JSON object: ``results`` holds the constant-window runs and
``tracking`` the moving-window runs, each [lti, ltv].
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from armstack import models
from armstack.experiments import cli
from armstack.stack.mpc import MPC

MODES = ("lti", "ltv")


def smooth_reference(arm, dyn, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(xs [steps+1, nx], us [steps, nu]): every joint 0.3 (1 - cos(pi t)) rad
    from the reference posture, an exact trajectory of ``dyn`` (semi-implicit
    Euler: v_{k+1} = (q_{k+1} - q_k) / dt, u_k = ID(q_k, v_k, (v_{k+1} - v_k) / dt))."""
    dt = dyn.dt
    t = np.arange(-1, steps + 2) * dt
    qs = arm.reference_q + 0.3 * (1.0 - np.cos(np.pi * t))[:, None] * np.ones(arm.nq)
    vs = np.diff(qs, axis=0) / dt  # vs[k] = v at knot k (qs[k+1] - qs[k] over the step before it)
    qs = qs[1:]
    us = np.array([arm.inverse_dynamics(qs[k], vs[k], (vs[k + 1] - vs[k]) / dt) for k in range(steps)])
    return np.c_[qs[: steps + 1], vs[: steps + 1]], us


def _stats(a) -> dict:
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def run(arm, mode: str, window: str, N: int, steps: int, seed: int) -> dict:
    """One closed loop of ``steps`` MPC steps; its timing record."""
    dyn = arm.discretize(0.01)
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[1e3 * np.ones(arm.nq), np.ones(arm.nv)])
    mpc = MPC(dyn, N=N, Q=Q, R=1e-3 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, mode=mode)
    rng = np.random.default_rng(seed)
    if window == "constant":
        x = x_g + np.r_[0.5 * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
        xs_ref, us_ref = np.tile(x_g, (steps + N + 1, 1)), np.tile(u_g, (steps + N, 1))
    else:
        xs_ref, us_ref = smooth_reference(arm, dyn, steps + N)
        x = xs_ref[0] + np.r_[0.05 * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
    wall, solve, polish, update, iters, errors = [], [], [], [], [], []
    for k in range(steps):
        # LTI regulation is given no window (its goal); every other run the window of step k.
        window_k = () if (mode == "lti" and window == "constant") else (xs_ref[k : k + N + 1], us_ref[k : k + N])
        t0 = time.perf_counter()
        u, info = mpc.control(x, *window_k)
        wall.append(time.perf_counter() - t0)
        solve.append(info.solve_time_s - info.polish_time_s)
        polish.append(info.polish_time_s)
        update.append(info.update_time_s)
        iters.append(info.iterations)
        x = dyn.step(x, u)
        errors.append(np.max(np.abs(x - xs_ref[k + 1])[: arm.nq]))
    wall, solve, polish, update = (1e3 * np.array(a) for a in (wall, solve, polish, update))
    osqp_total = solve + polish + update
    return {
        "mode": mode,
        "window": window,
        "horizon": N,
        "steps": steps,
        "step_ms": _stats(wall),
        "osqp_ms": {"solve": _stats(solve), "polish": _stats(polish), "update": _stats(update),
                    "total": _stats(osqp_total)},
        "overhead_ms_median": float(np.median(wall - osqp_total)),
        "osqp_iterations_median": float(np.median(iters)),
        "overhead_ratio_median": float(np.median(wall / osqp_total)),
        "overhead_ratio_of_medians": float(np.median(wall) / np.median(osqp_total)),
        "final_error_rad": float(errors[-1]),
        "max_error_after_half_rad": float(np.max(errors[steps // 2 :])),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="ur5")
    parser.add_argument("--horizon", type=cli.int_range(1), default=20, help="MPC horizon (steps)")
    parser.add_argument("--steps", type=cli.int_range(1), default=200,
                        help="closed-loop steps timed per mode and window")
    parser.add_argument("--seed", type=cli.seed, default=0)
    args = parser.parse_args(argv)
    try:
        arm = models.load_arm(args.robot)
    except models.ArmstackError as exc:
        parser.error(str(exc))
    report = {"benchmark": "mpc", "robot": arm.name, "horizon": args.horizon, "steps": args.steps,
              "results": [run(arm, mode, "constant", args.horizon, args.steps, args.seed) for mode in MODES],
              "tracking": [run(arm, mode, "moving", args.horizon, args.steps, args.seed) for mode in MODES]}
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
