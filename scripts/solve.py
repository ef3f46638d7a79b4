"""Solve a problem spec (the format of problems/README.md) and report.

    python scripts/solve.py SPEC [--solver ilqr] [--json] [--goal-tol 1e-2] [--save out/sol.npz]

Prints one JSON object with --json: solver, converged (the solver stopped at
a stationary point), iterations, cost, wall_time_s (the solve alone),
compile_s (numba compilation in this process: 0 when the kernels came from
the on-disk cache that ``make install`` fills), process_s (the whole process
so far, imports included), max_u_over_limit (max over k, i of |u_i| /
limit_i on the sign's side, the ratio every task reports: <= 1 within the
bounds), goal_error (the spec's goal measure: m for an end-effector goal,
the state norm for a state goal), reached (the task succeeded: a finite
trajectory with goal_error <= --goal-tol and max_u_over_limit <= 1) and
criterion (that test in words), and reason, horizon, finite_trajectory, the
problem name; otherwise a one-line summary.  A non-finite number is written
as null.  Exit status, the tasks' rule: 0 when the goal was reached, 1 when
it was missed (the report is printed all the same: a finite trajectory that
misses --goal-tol or the torque limits, or a diverged rollout, converged and
reached false, goal_error null and the reason), 2 for a usage error.
"""

from __future__ import annotations

import time

_T0 = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402


import numpy as np  # noqa: E402

from armstack.models import _jit  # noqa: E402
from armstack.errors import ArmstackError  # noqa: E402
from armstack.problems import spec_path  # noqa: E402
from armstack.stack import load_problem, solve_ilqr  # noqa: E402

from armstack.experiments import cli  # noqa: E402  (no Drake: a solve does not need it)

SOLVERS = ("ilqr",)
GOAL_TOL = 1e-2  # m or state norm: the default goal tolerance of ``reached``
DEFAULT_SPEC = spec_path("pendulum_swingup")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    parser.add_argument("spec", nargs="?", default=str(DEFAULT_SPEC),
                        help=f"problem spec JSON file ({DEFAULT_SPEC.name} is one of the shipped problems/)")
    parser.add_argument("--solver", default="ilqr", choices=SOLVERS, help="solver")
    parser.add_argument("--goal-tol", type=cli.length(), default=GOAL_TOL,
                        help="reached when goal_error <= this (m for an end-effector goal, state norm for a "
                             "state goal) and max_u_over_limit <= 1")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--maxiter", type=cli.count(1, cli.MAX_ITERATIONS), default=None,
                        help="override solver_settings.maxiter")
    parser.add_argument("--save", default="", help="write xs, us, Ks to this .npz ('' for none)")
    parser.add_argument("--progress", action="store_true", help="progress bar over iterations")
    args = parser.parse_args(argv)
    try:
        problem = load_problem(args.spec)
        if args.save:
            from armstack.models.files import check_writable

            check_writable(args.save)
    except ArmstackError as exc:
        parser.error(str(exc))
    callback = None
    if args.progress:
        from armstack.models.progress import progress_bar

        bar = progress_bar(args.maxiter or problem.settings.get("maxiter", 100), "iLQR", leave=False)

        def callback(it, record):
            bar.update(1)
            bar.set_postfix(cost=f"{record['cost']:.6g}", reg=f"{record['reg']:.0e}")

    # A diverging rollout overflows on its way to inf/NaN; the result says so.
    failure = None
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            result = solve_ilqr(problem, maxiter=args.maxiter, callback=callback)
        except (ArmstackError, ValueError, ArithmeticError) as exc:  # a numerical failure, reported as one
            result = None
            failure = f"the solver failed: {type(exc).__name__}: {exc}"
    if args.progress:
        bar.close()
    report = _report(args.solver, problem, result, failure, goal_tol=args.goal_tol)
    if args.save and result is not None:
        from armstack.models.files import atomic_write

        atomic_write(args.save, lambda f: np.savez(f, xs=result.xs, us=result.us, Ks=result.Ks))
    report["compile_s"] = _jit.compile_seconds()
    report["process_s"] = process_seconds()
    if args.json:
        print(json.dumps({k: _json_value(v) for k, v in report.items()}, allow_nan=False))
    else:
        compiled = f" (+ {report['compile_s']:.1f} s compiling numba kernels)" if report["compile_s"] > 0 else ""
        print(f"{problem.name}: {args.solver} {'converged' if report['converged'] else 'did not converge'} "
              f"({report['reason']}) in {report['iterations']} iterations, cost {_num(report['cost'], '.6f')}, "
              f"goal error {_num(report['goal_error'], '.3g')}, max |u|/limit {_num(report['max_u_over_limit'], '.2f')}, "
              f"{report['wall_time_s']:.2f} s{compiled}; goal {'reached' if report['reached'] else 'missed'}: "
              f"{report['criterion']}")
    return report


def process_seconds() -> float:
    """Wall time since this process started (Linux: /proc/self/stat; else
    since this script's first line ran)."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - _T0


def _json_value(v):
    """A report value as JSON: numpy scalars as Python ones, non-finite numbers as null."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def _report(solver: str, problem, result, failure: str | None, *, goal_tol: float = GOAL_TOL) -> dict:
    """The result of one solve.  Without a finite trajectory (a diverged
    rollout, or ``failure``) it is converged and reached false, goal_error
    nan and a reason.  ``reached``: goal_error <= goal_tol and
    max_u_over_limit <= 1 (the ratio; nan counts as missed)."""
    finite = result is not None and bool(np.all(np.isfinite(result.xs)) and np.all(np.isfinite(result.us)))
    if result is None:
        reason = failure
    elif not finite:
        reason = f"no finite trajectory: {result.reason}"
    else:
        reason = result.reason
    report = {
        "solver": solver,
        "problem": problem.name,
        "horizon": problem.N,
        "converged": bool(finite and result.converged),
        "reason": reason,
        "finite_trajectory": finite,
        "iterations": 0 if result is None else result.iterations,
        "cost": result.cost if finite else float("nan"),
        "wall_time_s": 0.0 if result is None else result.wall_time_s,
        "max_u_over_limit": problem.max_u_over_limit(result.us) if result is not None else float("nan"),
        "goal_error": problem.goal_error(result.xs) if finite else float("nan"),
    }
    ratio, err = report["max_u_over_limit"], report["goal_error"]
    report["reached"] = bool(finite and np.isfinite(err) and err <= goal_tol
                             and np.isfinite(ratio) and ratio <= 1.0 + 1e-9)
    report["criterion"] = f"goal_error <= {goal_tol:g} and max |u|/limit <= 1"
    return report


def _num(value, fmt: str) -> str:
    """A number for the summary line; nan (no value) as 'n/a'."""
    return format(value, fmt) if value is not None and np.isfinite(value) else "n/a"


def exit_status(report: dict) -> int:
    """0 when the goal was reached, 1 when it was missed (a failed task, as every task exits)."""
    return 0 if report["reached"] else 1


if __name__ == "__main__":
    sys.exit(exit_status(main()))
