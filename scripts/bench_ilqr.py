"""Benchmark armstack's iLQR against Crocoddyl on problem specs (default: every spec shipped in problems/).

For each spec (any file of the format of problems/README.md): armstack's
box-iLQR (median warm wall time of --repeats solves, iterations, cost, goal
error) and, in the same run, Crocoddyl 3.2.1's SolverBoxFDDP on the same
problem (``scripts/crocoddyl_reference.py``, run in its own environment, since
Crocoddyl 3.2.1 needs ``pin==4.0.0``; create it with ``make crocoddyl-venv`` or
pass --crocoddyl-python).  Crocoddyl also evaluates the cost of armstack's
solution, which checks that both solve the same problem.  The two solvers'
solves alternate in blocks (``bench_spec``), so both meet the same load.
Prints one JSON object: per problem both results, the wall-time ratio armstack / Crocoddyl and
the relative cost difference; and a summary (every problem converged, the
largest ratio, the largest cost excess).  A table goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import select
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from armstack.models import _jit
from armstack.errors import ArmstackError
from armstack.problems import spec_names, spec_path
from armstack.stack import load_problem, solve_ilqr
from armstack.experiments import cli
from armstack.experiments.report import print_verdict, verdict

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SPECS = [spec_path(name) for name in spec_names()]
DEFAULT_CROCODDYL = ROOT / ".venv-crocoddyl" / "bin" / "python"
# Blocks of solves per solver (``bench_spec``).
ROUNDS = 4


class _CrocoddylServer:
    """``scripts/crocoddyl_reference.py --serve`` in Crocoddyl's environment: one
    solve per ``solve()`` call, its wall time returned; ``finish()`` gives its
    summary JSON (with its cost of armstack's solution ``sol``)."""

    def __init__(self, crocoddyl_python: Path, path: Path, sol: Path):
        self.proc = subprocess.Popen(
            [str(crocoddyl_python), str(ROOT / "scripts" / "crocoddyl_reference.py"), str(path), "--serve",
             "--evaluate", str(sol)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.error = "" if self._line() == "ready" else self._failure()

    def _line(self, timeout: float = 900.0) -> str:
        """The server's next line; "" if it closed its output or gave none within ``timeout`` s."""
        if not select.select([self.proc.stdout], [], [], timeout)[0]:
            return ""
        return self.proc.stdout.readline().strip()

    def _failure(self) -> str:
        self.proc.kill()
        _, err = self.proc.communicate(timeout=60)
        return (err.strip().splitlines()[-1:] or ["failed"])[0]

    def solve(self) -> float:
        self.proc.stdin.write("solve\n")
        self.proc.stdin.flush()
        return float(json.loads(self._line())["wall_time_s"])

    def finish(self) -> dict:
        out, err = self.proc.communicate("done\n", timeout=900)
        if self.proc.returncode != 0:
            raise RuntimeError((err.strip().splitlines()[-1:] or ["failed"])[0])
        return json.loads(out.strip().splitlines()[-1])


def bench_spec(path: Path, repeats: int, crocoddyl_python: Path | None, min_time: float = 1.0) -> dict:
    """One spec.  Each solver runs n >= ``repeats`` solves, n chosen so that
    armstack's take at least ``min_time`` seconds.  With Crocoddyl the solves
    come in ``ROUNDS`` rounds, each a block of armstack's and a block of
    Crocoddyl's (Crocoddyl's in its own process, waiting for its turn:
    ``crocoddyl_reference.py --serve``), the blocks' order swapped every round, so
    that a burst of load on the machine falls on both solvers alike.  Each block
    starts with an untimed solve: one solve of each in turn measured both solvers
    cold (each evicting the other's code and data from the caches), armstack's
    about 1.5x slower on kinova_reach, Crocoddyl's about the same.  Wall times are
    medians; the ratio is that of the medians."""
    problem = load_problem(path)
    solve_ilqr(problem, maxiter=1)  # loads the kernels (from the cache, or compiles them): not solve time
    result = solve_ilqr(problem)
    n = int(min(200, max(repeats, np.ceil(min_time / max(result.wall_time_s, 1e-6)))))
    times, croc_times, croc, error = [], [], None, ""

    def solve_ours():
        nonlocal result
        result = solve_ilqr(problem)
        times.append(result.wall_time_s)

    with tempfile.TemporaryDirectory() as tmp:
        sol = Path(tmp) / "sol.npz"
        np.savez(sol, xs=result.xs, us=result.us)
        server = None if crocoddyl_python is None else _CrocoddylServer(crocoddyl_python, path, sol)
        error = "" if server is None else server.error
        paired = server is not None and not error
        rounds = ROUNDS if paired else 1
        per_block = -(-n // rounds)

        def our_block():
            solve_ilqr(problem)  # untimed: warm again after the other solver's block
            for _ in range(per_block):
                solve_ours()

        def crocoddyl_block():
            server.solve()
            croc_times.extend(server.solve() for _ in range(per_block))

        try:
            for i in range(rounds):
                blocks = (our_block, crocoddyl_block) if paired else (our_block,)
                for block in (blocks if i % 2 == 0 else blocks[::-1]):
                    block()
            if paired:
                croc = server.finish()
                # the timed solves alone (the server's own median counts the blocks' warm-ups)
                croc["wall_time_s"], croc["solves"] = float(np.median(croc_times)), len(croc_times)
        except (RuntimeError, subprocess.TimeoutExpired, ValueError, OSError) as exc:
            croc, error = None, f"Crocoddyl's solver process failed: {exc}"
        finally:
            if server is not None and server.proc.poll() is None:
                server.proc.kill()
    phases = [h.get("phase") for h in result.history]
    ours = {
        "converged": result.converged,
        "iterations": result.iterations,
        "unconstrained_iterations": phases.count("unconstrained"),
        "cost": result.cost,
        "wall_time_s": float(np.median(times)),
        "solves": len(times),
        "goal_error": problem.goal_error(result.xs),
        "max_abs_u_over_limit": problem.max_abs_u_over_limit(result.us),
        "first_stop": result.history[0]["stop"] if result.history else None,
    }
    out = {"armstack_ilqr": ours}
    if error:
        out["crocoddyl_error"] = [error]
    if croc is not None:
        out["crocoddyl"] = croc
        out["ratio_wall_time_armstack_over_crocoddyl"] = ours["wall_time_s"] / croc["wall_time_s"]
        out["ratio_time_per_iteration"] = (ours["wall_time_s"] / ours["iterations"]) / (
            croc["wall_time_s"] / max(croc["iterations"], 1))
        out["cost_relative_difference"] = (ours["cost"] - croc["cost"]) / croc["cost"]
        out["crocoddyl_cost_of_armstack_solution"] = croc["evaluated_cost"]
        out["same_cost_definition_rel_error"] = abs(croc["evaluated_cost"] - ours["cost"]) / ours["cost"]
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("specs", nargs="*", type=Path, default=DEFAULT_SPECS, help="problem spec files")
    parser.add_argument("--repeats", type=cli.count(1, cli.MAX_REPEATS), default=5,
                        help="at least this many solves per solver (median wall time)")
    parser.add_argument("--min-time", type=cli.finite_float(0, at_most=cli.MAX_SECONDS_WAIT), default=1.0,
                        help="and at least this many seconds of armstack solves per problem (default 1)")
    parser.add_argument("--crocoddyl-python", type=Path, default=None,
                        help=f"python of the Crocoddyl environment (default {DEFAULT_CROCODDYL} if present)")
    args = parser.parse_args(argv)
    if not args.specs:
        parser.error("no problem specs given and none shipped in problems/")
    croc = args.crocoddyl_python or (DEFAULT_CROCODDYL if DEFAULT_CROCODDYL.exists() else None)
    if croc is not None and not Path(croc).exists():
        parser.error(f"--crocoddyl-python: {str(croc)!r} does not exist")
    if croc is None:
        print(f"Crocoddyl's environment not found ({DEFAULT_CROCODDYL}): timing armstack alone, no "
              "ratios; make it with `make crocoddyl-venv` (Crocoddyl 3.2.1 needs pin==4.0.0, so it "
              "lives apart), or pass --crocoddyl-python", file=sys.stderr, flush=True)
    try:
        results = {p.stem: bench_spec(p, args.repeats, croc, args.min_time) for p in args.specs}
    except ArmstackError as exc:
        parser.error(str(exc))
    report = {"benchmark": "ilqr", "crocoddyl": str(croc) if croc else None, "repeats": args.repeats,
              "compile_s": _jit.compile_seconds(), "problems": results, "summary": _summary(results)}
    if croc is None:
        report["crocoddyl_missing"] = "make crocoddyl-venv (or --crocoddyl-python PATH) to compare with Crocoddyl"
    # No target ratio is stated for this comparison: the verdict lists none and says so.
    report["verdict"] = verdict([], note="no target stated: armstack / Crocoddyl wall-time ratios are a "
                                "measurement" + ("" if croc else "; Crocoddyl not run (make crocoddyl-venv)"))
    _table(results)
    print_verdict(report["verdict"], "bench_ilqr")
    print(json.dumps(report, indent=2, default=float))
    return report


def _summary(results: dict) -> dict:
    ratios = {k: r["ratio_wall_time_armstack_over_crocoddyl"] for k, r in results.items()
              if "ratio_wall_time_armstack_over_crocoddyl" in r}
    excess = {k: r["cost_relative_difference"] for k, r in results.items() if "cost_relative_difference" in r}
    return {
        "all_converged": all(r["armstack_ilqr"]["converged"] for r in results.values()),
        "max_ratio_wall_time": max(ratios.values()) if ratios else None,
        "geometric_mean_ratio_wall_time": float(np.exp(np.mean(np.log(list(ratios.values()))))) if ratios else None,
        "max_cost_relative_difference": max(excess.values()) if excess else None,
    }


def _table(results: dict) -> None:
    """One line per problem on stderr."""
    head = f"{'problem':<22} {'iters':>9} {'cost armstack':>14} {'cost croc':>12} {'rel':>9} " \
           f"{'ms armstack':>12} {'ms croc':>8} {'ratio':>6}"
    print(head, file=sys.stderr)
    for name, r in results.items():
        a, c = r["armstack_ilqr"], r.get("crocoddyl")
        it = f"{a['iterations']}/{c['iterations']}" if c else f"{a['iterations']}"
        line = f"{name:<22} {it:>9} {a['cost']:>14.7g} "
        if c:
            line += (f"{c['cost']:>12.7g} {r['cost_relative_difference']:>+9.1e} {1e3 * a['wall_time_s']:>12.2f} "
                     f"{1e3 * c['wall_time_s']:>8.2f} {r['ratio_wall_time_armstack_over_crocoddyl']:>6.2f}")
        else:
            line += f"{'':>12} {'':>9} {1e3 * a['wall_time_s']:>12.2f}"
        print(line + ("" if a["converged"] else "  NOT CONVERGED"), file=sys.stderr)


if __name__ == "__main__":
    main()
