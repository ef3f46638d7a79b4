"""Solve a problem spec (the format of problems/README.md) and report.

    python scripts/solve.py SPEC [--solver ilqr] [--json] [--save out/sol.npz]

Prints one JSON object with --json: solver, converged, iterations, cost,
wall_time_s, max_abs_u_over_limit, goal_error (and reason, horizon, the
problem name); otherwise a one-line summary.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from armstack.models.errors import ArmstackError
from armstack.problems import spec_path
from armstack.stack.ilqr import solve as ilqr_solve
from armstack.stack.problem import load_problem
from armstack.systems.files import atomic_write, check_writable
from armstack.systems.report import _jsonable

SOLVERS = ("ilqr",)
DEFAULT_SPEC = spec_path("pendulum_swingup")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec", nargs="?", default=str(DEFAULT_SPEC),
                        help=f"problem spec JSON file (default {DEFAULT_SPEC.name} of the shipped problems/)")
    parser.add_argument("--solver", default="ilqr", choices=SOLVERS, help="solver (default ilqr)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--maxiter", type=int, default=None, help="override solver_settings.maxiter")
    parser.add_argument("--save", default="", help="write xs, us, Ks to this .npz")
    parser.add_argument("--progress", action="store_true", help="progress bar over iterations")
    args = parser.parse_args(argv)
    if args.maxiter is not None and args.maxiter < 1:
        parser.error(f"--maxiter: expected >= 1, got {args.maxiter}")
    try:
        problem = load_problem(args.spec)
        if args.save:
            check_writable(args.save)
    except ArmstackError as exc:
        parser.error(str(exc))
    bar = tqdm(total=args.maxiter or problem.settings.get("maxiter", 100), desc="iLQR", disable=not args.progress,
               leave=False)

    def callback(it, record):
        bar.update(1)
        bar.set_postfix(cost=f"{record['cost']:.6g}", reg=f"{record['reg']:.0e}")

    result = ilqr_solve(problem, maxiter=args.maxiter, callback=callback)
    bar.close()
    report = {
        "solver": args.solver,
        "problem": problem.name,
        "horizon": problem.N,
        "converged": result.converged,
        "reason": result.reason,
        "iterations": result.iterations,
        "cost": result.cost,
        "wall_time_s": result.wall_time_s,
        "max_abs_u_over_limit": problem.max_abs_u_over_limit(result.us),
        "goal_error": problem.goal_error(result.xs),
    }
    if args.save:
        atomic_write(args.save, lambda f: np.savez(f, xs=result.xs, us=result.us, Ks=result.Ks))
    if args.json:
        print(json.dumps(_jsonable(report)))
    else:
        print(f"{problem.name}: {args.solver} {'converged' if result.converged else 'did not converge'} "
              f"({result.reason}) in {result.iterations} iterations, cost {result.cost:.6f}, "
              f"goal error {report['goal_error']:.3g}, {result.wall_time_s:.2f} s")
    return report


if __name__ == "__main__":
    main()
