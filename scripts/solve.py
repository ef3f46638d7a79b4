"""Solve a problem spec (the format of problems/README.md) and report.

    python scripts/solve.py SPEC [--solver ilqr] [--json] [--save out/sol.npz]

Prints one JSON object with --json: solver, converged, iterations, cost,
wall_time_s, max_abs_u_over_limit, goal_error (and reason, horizon,
finite_trajectory, the problem name); otherwise a one-line summary.  A
non-finite number is written as null.  Exit status: 0 when the solve produced
a finite trajectory (converged or not), 1 when it did not (a diverged rollout:
converged false, goal_error null, and the reason), 2 for a usage error.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from tqdm import tqdm

from armstack.models.errors import ArmstackError
from armstack.problems import spec_path
from armstack.stack.ilqr import solve as ilqr_solve
from armstack.stack.problem import load_problem
from armstack.experiments import cli
from armstack.systems.files import atomic_write, check_writable
from armstack.experiments.report import jsonable as _jsonable

SOLVERS = ("ilqr",)
DEFAULT_SPEC = spec_path("pendulum_swingup")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec", nargs="?", default=str(DEFAULT_SPEC),
                        help=f"problem spec JSON file (default {DEFAULT_SPEC.name} of the shipped problems/)")
    parser.add_argument("--solver", default="ilqr", choices=SOLVERS, help="solver (default ilqr)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--maxiter", type=cli.int_range(1), default=None,
                        help="override solver_settings.maxiter")
    parser.add_argument("--save", default="", help="write xs, us, Ks to this .npz")
    parser.add_argument("--progress", action="store_true", help="progress bar over iterations")
    args = parser.parse_args(argv)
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

    # A diverging rollout overflows on its way to inf/NaN; the result says so.
    failure = None
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            result = ilqr_solve(problem, maxiter=args.maxiter, callback=callback)
        except (ArmstackError, ValueError, ArithmeticError) as exc:  # a numerical failure, reported as one
            result = None
            failure = f"the solver failed: {type(exc).__name__}: {exc}"
    bar.close()
    report = _report(args.solver, problem, result, failure)
    if args.save and result is not None:
        atomic_write(args.save, lambda f: np.savez(f, xs=result.xs, us=result.us, Ks=result.Ks))
    if args.json:
        print(json.dumps(_jsonable(report), allow_nan=False))
    else:
        print(f"{problem.name}: {args.solver} {'converged' if report['converged'] else 'did not converge'} "
              f"({report['reason']}) in {report['iterations']} iterations, cost {_num(report['cost'], '.6f')}, "
              f"goal error {_num(report['goal_error'], '.3g')}, {report['wall_time_s']:.2f} s")
    return report


def _report(solver: str, problem, result, failure: str | None) -> dict:
    """The result of one solve.  Without a finite trajectory (a diverged
    rollout, or ``failure``) it is converged false, goal_error nan and a reason."""
    finite = result is not None and bool(np.all(np.isfinite(result.xs)) and np.all(np.isfinite(result.us)))
    if result is None:
        reason = failure
    elif not finite:
        reason = f"no finite trajectory: {result.reason}"
    else:
        reason = result.reason
    return {
        "solver": solver,
        "problem": problem.name,
        "horizon": problem.N,
        "converged": bool(finite and result.converged),
        "reason": reason,
        "finite_trajectory": finite,
        "iterations": 0 if result is None else result.iterations,
        "cost": result.cost if finite else float("nan"),
        "wall_time_s": 0.0 if result is None else result.wall_time_s,
        "max_abs_u_over_limit": problem.max_abs_u_over_limit(result.us) if result is not None else float("nan"),
        "goal_error": problem.goal_error(result.xs) if finite else float("nan"),
    }


def _num(value, fmt: str) -> str:
    """A number for the summary line; nan (no value) as 'n/a'."""
    return format(value, fmt) if value is not None and np.isfinite(value) else "n/a"


def exit_status(report: dict) -> int:
    """0 when the solve produced a finite trajectory, 1 when it did not (a failed task)."""
    return 0 if report["finite_trajectory"] else 1


if __name__ == "__main__":
    sys.exit(exit_status(main()))
