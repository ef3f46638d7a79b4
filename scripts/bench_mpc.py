"""Benchmark one MPC step, per backend, against the raw solver calls in the same run.

For each arm (default UR5 and Panda) and horizon (default 10, 20, 40) on its
discrete model in closed loop, times every ``MPC.control`` call of each
backend (``--backends``: "osqp", the sparse QP; "dense", the condensed QP on
DAQP; "auto", whichever the MPC's rule picks), LTI (linearised once at the
goal) and LTV (the dynamics linearised along the window), over two kinds of
window:

* constant -- regulation to the reference posture from a perturbed start:
  the window never moves, so an LTV step re-linearises nothing;
* moving -- tracking a smooth reference (each joint 0.3 (1 - cos(pi t)) rad
  from the reference posture, made exact for the discrete model: torques
  from inverse dynamics of its semi-implicit Euler step) from a perturbed
  start: the window moves one knot a step.

Per run (median and p99 over all steps of ``--repeats`` fresh runs, the
backends interleaved run by run): ``step_ms`` the whole step, ``solver_ms``
the solver's own time inside it (OSQP: its solve + polish + update times as
it measures them; dense: the wall time of DAQP's update and solve calls),
``condense_ms`` the dense backend's forming of the step's QP (Riccati factor
when the Jacobians changed, free response, linear term, bounds).  Then,
replayed on the very same per-step QPs of the dense run (``raw_ms``):

  daqp_ldp        the DAQP calls the dense backend makes (``daqp.Model`` update +
                  solve on its LDP data), alone;
  daqp_model      a ``daqp.Model`` on the condensed H, g (update + solve; LTV: new H);
  daqp_stateless  ``daqp.solve(H, g, ...)``, the call of a plain condensed MPC;
  osqp            the sparse QP on OSQP with the MPC's settings (update, warm
                  start, solve), wall time;

and the ratios of the dense step to each (``ratio_to_raw``).  ``auto_vs_slower``
is the "auto" step median over the slower backend's.

Prints one JSON object: ``grid`` holds every run; ``results`` (constant
window) and ``tracking`` (moving window), each [lti, ltv], are the OSQP runs
of the first robot and horizon, with OSQP's own ``solve``, ``polish`` and
``update`` times (``update_time``, outside ``solve_time``; for LTV it
includes the matrix refactorisation) and ``overhead_ratio_median``, the
median over the steps of step time / OSQP's total.  ``load`` records the
load average before and after (``os.getloadavg``): timings are wall-clock,
shared cores inflate them.

``constraints`` (skipped with ``--no-constraints``): the first robot at
``--constraint-horizon`` (default 20), LTV about the previous plan,
regulating from a perturbed start (0.5 +- 0.01 rad on every joint, seeded) to the
reference posture on the discrete model, per backend, the cells of a backend
(and the nonlinear MPCs, with the dense backend's) stepped in lockstep, one
step of each in turn, so their times are paired sample by sample (the
loops share the caches: a step reads about 20 % slower than a controller's
alone; the ratios are what the lockstep is for):

  torque_only     the MPC with torque bounds alone;
  constrained     the same with ``stack.constraints`` rows: velocity bounds
                  (``--velocity-fraction`` of the URDF's limits), one
                  half-space (a table 5 cm below the end effector's lowest
                  point along the straight path) and clearance from two
                  spheres (r = 5 cm, 13 cm beside the end effector's straight
                  path at a third and two thirds of the way, margin 0: the
                  straight path just touches them; ``arm_points``, 3 a link);
  nmpc            ``stack.nmpc.NonlinearMPC``, 1 iLQR iteration per step,
                  the same weights and constraints (as penalties), and
                  ``nmpc_torque_only`` without them;

each with ``step_ms`` (median, p99), ``solver_ms`` (OSQP's own solve +
polish + update times; DAQP's update and solve), fallbacks, the steps with
an active constraint row, and the ratios ``constrained / torque_only`` (target
<= 1.5) and ``nmpc / ltv`` (1 iteration, target <= 2; the LTV step of the
same constraints, and the torque-only ones) of the step medians.

``scene`` (skipped with ``--no-scene``; ``scripts/bench_scene.py``, whose
docstring describes it): the UR5 and the Panda reaching across a scene of
collision shapes (Panda: the "shelf"), N = ``--scene-horizon`` (default 20),
the LTV-QP MPC and the nonlinear MPC with ``stack.clearance.Clearance``
(self-collision on), exact hulls against the sphere fit: step times, the
distance queries' share of them, pairs watched, measured and active, and a
sweep of the step time against the number of pairs.

``--sections`` runs some of ``grid`` (the per-backend cells above),
``constraints`` and ``scene`` alone (default: all three).  The verdict
holds the targets of the constraints and the scene sections that ran.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import daqp
import numpy as np

from armstack import models
from armstack.experiments import cli
from armstack.experiments.report import print_verdict, verdict
from armstack.stack import MPC, ConstraintSet, HalfSpace, NonlinearMPC, Sphere, SphereClearance, VelocityBounds

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_dense_mpc as _raw  # noqa: E402  (the raw solver calls on the condensed and sparse QPs)
import bench_scene as _scene  # noqa: E402  (the scene section)

MODES = ("lti", "ltv")
WINDOWS = ("constant", "moving")
BACKENDS = ("osqp", "dense", "auto")
SECTIONS = ("grid", "constraints", "scene")
Q_POSITION, R_WEIGHT = 1e3, 1e-3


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


def _make(arm, mode: str, N: int, backend: str) -> MPC:
    dyn = arm.discretize(0.01)
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[Q_POSITION * np.ones(arm.nq), np.ones(arm.nv)])
    return MPC(dyn, N=N, Q=Q, R=R_WEIGHT * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, mode=mode, backend=backend)


def closed_loop(arm, mode: str, window: str, N: int, steps: int, seed: int, backend: str = "osqp",
                record: bool = False):
    """One closed loop of ``steps`` MPC steps: (per-step arrays, final errors, recorded QP data or None)."""
    mpc = _make(arm, mode, N, backend)
    dyn = mpc.dyn
    x_g, u_g = mpc.x_goal, mpc.u_goal
    rng = np.random.default_rng(seed)
    if window == "constant":
        x = x_g + np.r_[0.5 * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
        xs_ref, us_ref = np.tile(x_g, (steps + N + 1, 1)), np.tile(u_g, (steps + N, 1))
    else:
        xs_ref, us_ref = smooth_reference(arm, dyn, steps + N)
        x = xs_ref[0] + np.r_[0.05 * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
    ws = mpc.workspace
    pending = []
    if record and mpc.backend == "dense":
        solve = ws.qp.solve

        def recording_solve():
            pending.append(ws.qp.pending)
            return solve()

        ws.qp.solve = recording_solve
    cols = {k: [] for k in ("wall", "solver", "solve", "polish", "update", "condense", "iterations")}
    errors, data, fallbacks = [], [], 0
    for k in range(steps):
        # LTI regulation is given no window (its goal); every other run the window of step k.
        window_k = () if (mode == "lti" and window == "constant") else (xs_ref[k : k + N + 1], us_ref[k : k + N])
        t0 = time.perf_counter()
        u, info = mpc.control(x, *window_k)
        cols["wall"].append(time.perf_counter() - t0)
        dense = info.backend == "dense"
        cols["solver"].append(info.solve_time_s + (0.0 if dense else info.update_time_s))
        cols["solve"].append(info.solve_time_s - info.polish_time_s)
        cols["polish"].append(info.polish_time_s)
        cols["update"].append(info.update_time_s)
        cols["condense"].append(info.update_time_s if dense else 0.0)
        cols["iterations"].append(info.iterations)
        fallbacks += info.fallback
        if record:
            data.append(_step_data(mpc, x, window_k))
        x = dyn.step(x, u)
        errors.append(np.max(np.abs(x - xs_ref[k + 1])[: arm.nq]))
    arrays = {k: (1e3 * np.array(v) if k != "iterations" else np.array(v)) for k, v in cols.items()}
    return mpc, arrays, errors, fallbacks, (data, pending) if record else None


def _step_data(mpc, x, window):
    """The step's QP in the deviations of its linearisation (for the raw replays)."""
    m = mpc.memory
    N, nx, nu = mpc.N, mpc.nx, mpc.nu
    xs_ref, us_ref = window if window else (mpc.horizon.xbar0, mpc.horizon.ubar0)
    lin = mpc.workspace.lin if mpc.mode == "ltv" else None
    if lin is None:
        As, Bs, cs = np.broadcast_to(mpc.horizon.A0, (N, nx, nx)), np.broadcast_to(mpc.horizon.B0, (N, nx, nu)), np.zeros((N, nx))
    else:
        As, Bs, cs = np.array(lin.As), np.array(lin.Bs), lin.c
    return dict(x0=x - m.xbar[0], rx=xs_ref - m.xbar, ru=us_ref - m.ubar, u_lower=mpc.u_lower - m.ubar,
                u_upper=mpc.u_upper - m.ubar, As=As, Bs=Bs, cs=cs, xbar=m.xbar, ubar=m.ubar,
                du=m.z[mpc.nX : mpc.nX + mpc.nU].reshape(N, nu), dx=m.z[: mpc.nX].reshape(N + 1, nx))


def raw_ldp(mpc, pending) -> dict:
    """The dense backend's own DAQP calls (its LDP data, as it hands them over) replayed on a fresh Model."""
    pending = [p for p in pending if p is not None]  # (a step whose data were refused has none)
    qp = mpc.make_workspace().qp
    model = daqp.Model()
    f0 = pending[0]["f"]
    model.setup(np.eye(qp.n_vars), f0, qp.row_matrix, pending[0].get("bupper", np.zeros(0)),
                pending[0].get("blower", np.zeros(0)), qp.sense.copy())
    model.settings = {"iter_limit": qp.max_iter, "primal_tol": qp.primal_tol}
    t = []
    for data in pending:
        t0 = time.perf_counter()
        model.update(**data)
        model.solve()
        t.append(time.perf_counter() - t0)
    return _stats(1e3 * np.array(t))


def _record(arm, mode, window, N, backend, runs, errors, fallbacks) -> dict:
    cat = {k: np.concatenate([r[k] for r in runs]) for k in runs[0]}
    out = {"robot": arm.name, "horizon": N, "mode": mode, "window": window, "backend": backend,
           "steps": int(len(cat["wall"])), "repeats": len(runs),
           "step_ms": _stats(cat["wall"]), "step_ms_repeat_medians": [float(np.median(r["wall"])) for r in runs],
           "solver_ms": _stats(cat["solver"]), "iterations_median": float(np.median(cat["iterations"])),
           "fallbacks": int(fallbacks), "final_error_rad": float(errors[-1]),
           "max_error_after_half_rad": float(np.max(errors[len(errors) // 2 :]))}
    if backend == "osqp":
        total = cat["solve"] + cat["polish"] + cat["update"]
        out["osqp_ms"] = {"solve": _stats(cat["solve"]), "polish": _stats(cat["polish"]),
                          "update": _stats(cat["update"]), "total": _stats(total)}
        out["overhead_ms_median"] = float(np.median(cat["wall"] - total))
        out["osqp_iterations_median"] = out["iterations_median"]
        out["overhead_ratio_median"] = float(np.median(cat["wall"] / total))
        out["overhead_ratio_of_medians"] = float(np.median(cat["wall"]) / np.median(total))
    else:
        out["condense_ms"] = _stats(cat["condense"])
    return out


def bench_cell(arm, mode, window, N, steps, seed, backends, repeats, raw: bool) -> list[dict]:
    """Every backend on one (robot, N, mode, window), ``repeats`` interleaved runs each, and the raw replays."""
    runs = {b: [] for b in backends}
    last = {}
    recorded = None
    for rep in range(repeats):
        for backend in backends:
            want = raw and recorded is None and backend == "dense"
            mpc, arrays, errors, fallbacks, rec = closed_loop(arm, mode, window, N, steps, seed, backend, want)
            runs[backend].append(arrays)
            last[backend] = (mpc, errors, last.get(backend, (None, None, 0))[2] + fallbacks)
            if want:
                recorded = (mpc, rec)
    records = {}
    for backend in backends:
        mpc, errors, fallbacks = last[backend]
        r = _record(arm, mode, window, N, backend, runs[backend], errors, fallbacks)
        r["resolved_backend"] = mpc.backend
        records[backend] = r
    if recorded is not None:
        mpc, (data, pending) = recorded
        pb = _raw.Problem(arm, N, False, Q_POSITION, R_WEIGHT)
        raw_ms = {"daqp_ldp": raw_ldp(mpc, pending)}
        rd = _raw.raw_daqp(pb, mode, data)
        raw_ms["daqp_model"] = rd["daqp_model_ms"]
        raw_ms["daqp_stateless"] = rd["daqp_stateless_ms"]
        ro = _raw.raw_osqp(pb, mode, data)
        raw_ms["osqp"] = ro["osqp_step_ms"]
        raw_ms["osqp_own"] = ro["osqp_solve_ms"]
        agree = {"daqp_model": rd["daqp_model_du0_vs_dense"], "daqp_stateless": rd["daqp_stateless_du0_vs_dense"],
                 "osqp": ro["osqp_du0_vs_dense"]}
        d = records["dense"]
        d["raw_ms"] = raw_ms
        d["raw_du0_vs_dense"] = agree
        d["ratio_to_raw"] = {k: d["step_ms"]["median"] / v["median"] for k, v in raw_ms.items()}
    if "auto" in records and "osqp" in records and "dense" in records:
        slower = max(records["osqp"]["step_ms"]["median"], records["dense"]["step_ms"]["median"])
        records["auto"]["auto_vs_slower"] = records["auto"]["step_ms"]["median"] / slower
    return list(records.values())


def constraint_scene(arm, fraction: float) -> ConstraintSet:
    """Velocity bounds, a table under the straight path and two spheres beside it (see the module docstring)."""
    q_g = arm.reference_q
    q0 = q_g + 0.5  # the path runs from about here (the starts are seeded around it)
    path = np.array([arm.frame_position(q0 + s * (q_g - q0)) for s in np.linspace(0, 1, 21)])
    table = float(path[:, 2].min()) - 0.05
    spheres = []
    for i in (7, 14):
        side = np.cross(path[i + 1] - path[i - 1], [0.0, 0.0, 1.0])
        side = side / max(np.linalg.norm(side), 1e-9)
        spheres.append(Sphere(tuple(path[i] + 0.13 * side), 0.05, f"sphere {len(spheres)}"))
    return ConstraintSet(arm, [VelocityBounds(fraction=fraction), HalfSpace((0.0, 0.0, -1.0), -table, name="table"),
                               SphereClearance(spheres, margin=0.0)])


def _constraint_controller(arm, kind: str, N: int, backend: str, cs):
    dyn = arm.discretize(0.01)
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[Q_POSITION * np.ones(arm.nq), np.ones(arm.nv)])
    R = R_WEIGHT * np.eye(arm.nu)
    if kind.startswith("nmpc"):
        return NonlinearMPC(dyn, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, iterations=1,
                            constraints=cs if kind == "nmpc" else None)
    return MPC(dyn, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", linearize_about="previous",
               backend=backend, constraints=cs if kind == "constrained" else None)


class _ConstraintLoop:
    """One closed loop of a ``constraints`` cell from the seeded start, a step at a time."""

    def __init__(self, arm, kind, N, backend, cs, seed):
        self.kind, self.cs = kind, cs
        self.ctrl = _constraint_controller(arm, kind, N, backend, cs)
        rng = np.random.default_rng(seed)
        self.x = self.ctrl.x_goal + np.r_[0.5 + 0.01 * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
        self.wall, self.solver, self.active, self.fallbacks, self.violation = [], [], 0, 0, -np.inf

    def step(self):
        t0 = time.perf_counter()
        u, info = self.ctrl.control(self.x)
        self.wall.append(time.perf_counter() - t0)
        if self.kind.startswith("nmpc"):
            self.solver.append(info.solve_time_s)
        else:
            self.solver.append(info.solve_time_s + (0.0 if info.backend == "dense" else info.update_time_s))
            self.active += info.active_constraint_rows > 0
        self.fallbacks += info.fallback
        self.x = self.ctrl.dyn.step(self.x, u)
        self.violation = max(self.violation, float(self.cs.evaluate(self.x).max()))

    def result(self) -> dict:
        """Per-step arrays (ms), the counts and the worst violation along the run."""
        return {"wall": 1e3 * np.array(self.wall), "solver": 1e3 * np.array(self.solver),
                "active_steps": self.active, "fallbacks": self.fallbacks, "worst_violation": self.violation}


def constraint_runs(arm, cells, N, cs, steps, seed) -> list[dict]:
    """The closed loops of ``cells`` [(kind, backend)] from the same seeded
    start, stepped in lockstep (each step every loop once, the order rotated
    step by step): the cells' step times are paired sample by sample, so a
    burst of load on the shared cores inflates them all alike."""
    loops = [_ConstraintLoop(arm, kind, N, backend, cs, seed) for kind, backend in cells]
    for i in range(steps):
        for j in range(len(loops)):
            loops[(i + j) % len(loops)].step()
    return [loop.result() for loop in loops]


def constraint_run(arm, kind, N, backend, cs, steps, seed) -> dict:
    """One closed loop of ``steps`` steps from the seeded start: per-step arrays (ms)."""
    return constraint_runs(arm, [(kind, backend)], N, cs, steps, seed)[0]


def bench_constraints(arm, N, steps, seed, backends, repeats, fraction) -> dict:
    """The ``constraints`` section of the report (module docstring).  The
    cells of a backend and the two nonlinear MPCs run in lockstep; OSQP's
    cells in a lockstep of their own (a constrained OSQP step, 100 times
    the others, would crowd the caches of the small ones)."""
    cs = constraint_scene(arm, fraction)
    backends = [b for b in backends if b != "auto"] or ["dense"]
    nmpc = [("nmpc_torque_only", None), ("nmpc", None)]
    groups = [[(k, b) for k in ("torque_only", "constrained")] + (nmpc if b == "dense" else []) for b in backends]
    if "dense" not in backends:
        groups.append(nmpc)
    runs = {c: [] for group in groups for c in group}
    for rep in range(repeats):
        for group in groups:
            for cell, result in zip(group, constraint_runs(arm, group, N, cs, steps, seed + rep)):
                runs[cell].append(result)
    out = {"robot": arm.name, "horizon": N, "mode": "ltv", "linearize_about": "previous", "steps": steps,
           "repeats": repeats, "rows_per_knot": cs.m, "rows": cs.m * N, "arm_points": len(cs.point_labels),
           "velocity_fraction": fraction, "runs": {}}
    for (kind, backend), rs in runs.items():
        name = kind if backend is None else f"{kind}/{backend}"
        out["runs"][name] = {
            "step_ms": _stats(np.concatenate([r["wall"] for r in rs])),
            "solver_ms": _stats(np.concatenate([r["solver"] for r in rs])),
            "fallbacks": int(sum(r["fallbacks"] for r in rs)),
            "steps_with_active_constraint_rows": int(sum(r["active_steps"] for r in rs)),
            "worst_violation_along_the_run": float(max(r["worst_violation"] for r in rs))}
    med = {name: r["step_ms"]["median"] for name, r in out["runs"].items()}
    out["ratios"] = {}
    for b in backends:
        out["ratios"][f"constrained/torque_only ({b})"] = med[f"constrained/{b}"] / med[f"torque_only/{b}"]
        out["ratios"][f"nmpc/constrained ({b})"] = med["nmpc"] / med[f"constrained/{b}"]
        out["ratios"][f"nmpc_torque_only/torque_only ({b})"] = med["nmpc_torque_only"] / med[f"torque_only/{b}"]
    out["targets"] = {"constrained/torque_only": 1.5, "nmpc/ltv": 2.0}
    checks = []
    for b in backends:
        checks.append((f"constrained/torque_only ({b})", out["ratios"][f"constrained/torque_only ({b})"],
                       out["targets"]["constrained/torque_only"]))
        for key in (f"nmpc/constrained ({b})", f"nmpc_torque_only/torque_only ({b})"):  # nmpc / ltv
            checks.append((key, out["ratios"][key], out["targets"]["nmpc/ltv"]))
    out["verdict"] = verdict(checks, note="targets of this benchmark's docstring")
    return out


def merged_verdict(parts) -> dict:
    """One verdict of the sections' verdicts (``experiments.report.verdict`` records): their checks in order."""
    rows = [r for v in parts for r in v["checks"]]
    met = sum(r["met"] for r in rows)
    return {"checks": rows, "met": met, "missed": len(rows) - met, "all_met": (met == len(rows)) if rows else None,
            "note": "; ".join(v["note"] for v in parts if v["note"])}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default=None, help="one arm (default: --robots)")
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda"])
    parser.add_argument("--horizon", type=cli.count(1, 1000), default=None, help="one MPC horizon (steps)")
    parser.add_argument("--horizons", nargs="+", type=cli.count(1, 1000), default=[10, 20, 40],
                        help="MPC horizons (steps)")
    parser.add_argument("--backends", nargs="+", choices=BACKENDS, default=list(BACKENDS))
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    parser.add_argument("--steps", type=cli.count(1), default=200,
                        help="closed-loop steps timed per run")
    parser.add_argument("--repeats", type=cli.count(1, cli.MAX_REPEATS), default=3,
                        help="fresh runs per backend and cell, interleaved")
    parser.add_argument("--seed", type=cli.seed, default=0)
    parser.add_argument("--no-raw", action="store_true", help="skip the raw solver replays")
    parser.add_argument("--no-constraints", action="store_true", help="skip the constraints section")
    parser.add_argument("--constraint-horizon", type=cli.count(1, 1000), default=20,
                        help="horizon of the constraints section (steps)")
    parser.add_argument("--velocity-fraction", type=cli.positive_float(at_most=10.0), default=0.3,
                        help="constraints section: velocity bounds at this fraction of the URDF's limits")
    parser.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS),
                        help="the sections to run (default: all)")
    parser.add_argument("--no-scene", action="store_true", help="skip the scene section")
    parser.add_argument("--no-scene-guide", action="store_true",
                        help="scene section: the Panda regulates straight to the shelf goal (no guide)")
    parser.add_argument("--scene-horizon", type=cli.count(1, 1000), default=20,
                        help="horizon of the scene section (steps)")
    parser.add_argument("--scene-sweep-steps", type=cli.count(0, 100000), default=50,
                        help="scene section: steps of each run of the sweep over the number of pairs (0: no sweep)")
    parser.add_argument("--quick", action="store_true",
                        help="a small grid: the first robot, the first horizon, 1 repeat")
    args = parser.parse_args(argv)
    if not 0 < args.velocity_fraction <= 1:
        parser.error(f"--velocity-fraction: expected a number in (0, 1], got {args.velocity_fraction!r}")
    robots = [args.robot] if args.robot else args.robots
    horizons = [args.horizon] if args.horizon else args.horizons
    if args.quick:
        robots, horizons, args.repeats = robots[:1], horizons[:1], 1
    arms = []
    for name in robots:
        try:
            arms.append(models.load_arm(name))
        except models.ArmstackError as exc:
            parser.error(str(exc))
    sections = [s for s in SECTIONS if s in args.sections and not getattr(args, f"no_{s}", False)]
    load_before = os.getloadavg()
    grid = []
    with _raw.c_stdout_to_stderr():  # OSQP 1.x prints to C stdout even with verbose=False
        for arm in arms if "grid" in sections else ():
            for N in horizons:
                for window in WINDOWS:
                    for mode in args.modes:
                        t0 = time.perf_counter()
                        cell = bench_cell(arm, mode, window, N, args.steps, args.seed, args.backends,
                                          args.repeats, raw=not args.no_raw and "dense" in args.backends)
                        grid += cell
                        print(f"{arm.name} N={N} {mode} {window}: "
                              + ", ".join(f"{r['backend']} {r['step_ms']['median']:.3f} ms" for r in cell)
                              + f" ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    constraints = scene = None
    if "constraints" in sections:
        N_c = horizons[0] if args.quick else args.constraint_horizon
        t0 = time.perf_counter()
        with _raw.c_stdout_to_stderr():
            constraints = bench_constraints(arms[0], N_c, args.steps, args.seed, args.backends, args.repeats,
                                            args.velocity_fraction)
        print(f"{arms[0].name} N={N_c} constraints: "
              + ", ".join(f"{k} {v['step_ms']['median']:.3f} ms" for k, v in constraints["runs"].items())
              + f" ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    if "scene" in sections:
        N_s = horizons[0] if args.quick else args.scene_horizon
        with _raw.c_stdout_to_stderr():
            sweep_steps = min(args.scene_sweep_steps, args.steps) if args.quick else args.scene_sweep_steps
            # (the first step of a run is reported apart: the times need two)
            scene = _scene.bench_scene(arms, N=N_s, steps=max(args.steps, 2), seed=args.seed, repeats=args.repeats,
                                       backend="auto", sweep_steps=sweep_steps and max(sweep_steps, 2),
                                       guided=not args.no_scene_guide)
    first = [r for r in grid if r["robot"] == arms[0].name and r["horizon"] == horizons[0]
             and r["backend"] == "osqp"]
    report = {"benchmark": "mpc", "robot": arms[0].name, "horizon": horizons[0], "steps": args.steps,
              "repeats": args.repeats, "load": {"before": list(load_before), "after": list(os.getloadavg())},
              "cpus": os.cpu_count(),
              "results": [r for r in first if r["window"] == "constant"],
              "tracking": [r for r in first if r["window"] == "moving"],
              "grid": grid}
    parts = []
    for name, section in (("constraints", constraints), ("scene", scene)):
        if section is not None:
            report[name] = section
            parts.append(section["verdict"])
    report["verdict"] = merged_verdict(parts) if parts else verdict(
        [], note="no constraints or scene section: the targets are on their runs")
    print_verdict(report["verdict"], "bench_mpc")
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
