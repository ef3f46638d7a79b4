"""Benchmark armstack's constrained MPCs against mim-solvers' CSQP on one UR5 scene, in the same run.

The scene: the UR5 starts at its reference posture and takes its tool0 frame
to a goal position (--goal-offset m from its start) past a sphere (--radius m,
centred on the straight line at --sphere-at of the way, moved by
--sphere-shift), above a horizontal plane (--plane-below m under the goal),
with both clearances >= --margin.  Every controller has the same model
(example-robot-data's UR5 URDF, no armature), horizon (N = --horizon knots of
--dt s), cost and constraints:

    running    w/2 |p_WE(q) - p*|^2 + 1/2 |x - x_ref|^2_Q + 1/2 |u - g|^2_R        (x_ref the start posture at rest)
    terminal   c w/2 |p_WE(q_N) - p*|^2 + 1/2 |x_N - x_ref|^2_Q
    subject to |tau| <= the URDF's limits;  z_WE >= z_plane + margin;  |p_WE - c| >= r + margin  (knots 1..N)

- CSQP (``scripts/csqp_reference.py``, in Crocoddyl's environment, a
  subprocess): mim_solvers.SolverCSQP, --sqp-iterations SQP iteration(s) per
  step (at most --max-qp-iters ADMM iterations, eps 1e-4), warm-started from
  the shifted previous solution; the sphere, and the torque bounds scaled to
  |u_i / tau_max_i| <= 1, as small Python residuals (unscaled, in N m, the
  torque rows stall CSQP's ADMM -- it has one rho for all rows and no
  equilibration -- at its iteration cap, and the plan cuts into the sphere);
  the time inside those residuals is reported (``python_residuals_ms_*``);
- LTV-QP MPC (``stack.mpc.MPC``): ``task=FrameTarget("tool0", goal)``,
  ``constraints=ConstraintSet(arm, [HalfSpace, SphereClearance(points=("tool0",))])``,
  LTV about the previous plan, backend "auto", g the gravity torques of the
  predicted postures; its model ``--ltv-integrator`` (default
  constant_acceleration: semi-implicit Euler's position leads by dt²/2 a a
  step, so a braking plan at dt = 10 ms stops ~4 mm lower on the plant than it
  planned -- CSQP's plane shortfall), and the sphere's rows on the chord
  between knots too (``SphereClearance(between_knots=dt)``; the tool passes
  the sphere at ~4 m/s, and a 38 mm chord between two knots that hold sinks
  ~2 mm into it); ``--knots-only`` drops those;
- the same LTV-QP MPC on CSQP's own problem ("ltv_qp_csqp_model": semi-implicit
  Euler, sphere at the knots; context, not judged; ``--no-csqp-model`` skips it);
- nonlinear MPC (``stack.nmpc.NonlinearMPC``, box-iLQR, --nmpc-iterations
  per step, the constraints by its augmented Lagrangian): the same
  ``task=FrameTarget``, joint regularisation, model and rows as the LTV-QP
  MPC (``--nmpc-integrator``), its plan allowed to break a row by at most
  ``--nmpc-violation`` (default 0.2 mm: ``violation_tol`` and
  ``violation_cap``; at its default 1 mm the plant ends 1.0 mm inside the
  margin, the model's own error on top).

Plants.  "pin plant": the same simple simulator in each environment
(``csqp_reference.plant_step``: Pinocchio's ABA, semi-implicit Euler at
--plant-dt, the torque held over each dt) -- Pinocchio 4.0.0 on the CSQP
side, the armstack environment's Pinocchio on the other, the same URDF.
Every controller runs on it, the runs interleaved (CSQP, LTV-QP, NMPC,
CSQP, ...) for --repeats rounds from the same start(s).  "Drake plant":
the LTV-QP MPC once more, in its ``MPCController`` block on armstack's
MultibodyPlant (``systems.build_closed_loop``, default ``PlantScenario``);
CSQP cannot run there (another Pinocchio in another process).

Per controller: step time (the whole controller call: linearisation, QP,
warm start; median and p99 over every step of every round, ms), solver
iterations (CSQP: SQP iterations and ADMM iterations; LTV-QP: the dense QP's
working-set changes or OSQP's iterations; NMPC: iLQR iterations), and on the
plant (sampled every plant step): goal error |p_WE - p*| at --goal-time s,
the smallest sphere clearance |p - c| - r and plane margin z - z_plane (m).
Prints one JSON object (with the load average before and after) and the
verdict lines on stderr: LTV-QP step <= 0.5x CSQP's and NMPC <= 1.0x, clearances
on the plant >= margin - 1 mm, goal error at --goal-time <= CSQP's + 1 mm.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from armstack.experiments import cli
from armstack.experiments.report import print_verdict, verdict
from armstack.experiments.tasks import load_arm_or_exit
from armstack.models import INTEGRATORS
from armstack.stack import MPC, ConstraintSet, FrameTarget, HalfSpace, NonlinearMPC, Sphere, SphereClearance

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CROCODDYL = ROOT / ".venv-crocoddyl" / "bin" / "python"
REFERENCE = ROOT / "scripts" / "csqp_reference.py"
# The plant and the metrics of the CSQP side, loaded by file path (its solver imports wait for its main()).
_spec = importlib.util.spec_from_file_location("_csqp_reference", REFERENCE)
ref = sys.modules[_spec.name] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)

#: Joint-space regularisation of both task-space controllers (docs/mpc.md's task runs): Q = diag(q I, v I), R = r I.
REG = {"q": 1e-2, "v": 1.0, "r": 1e-3}
#: The task weight w: FrameTarget's default (per m^2).
TASK_WEIGHT = FrameTarget.__dataclass_fields__["weight"].default
#: The shortfalls the verdict allows (m): clearance below the margin, goal error above CSQP's.
TOLERANCE = 1e-3


def scene(arm, args) -> dict:
    """The scene as the CSQP side reads it (JSON-able; see csqp_reference.build_problem)."""
    q0 = arm.reference_q.copy()
    p0 = arm.frame_position(q0)
    goal = p0 + np.asarray(args.goal_offset)
    center = p0 + args.sphere_at * (goal - p0) + np.asarray(args.sphere_shift)
    nq = arm.nq
    Q = np.r_[args.q_weight * np.ones(nq), args.v_weight * np.ones(arm.nv)]
    return {"urdf": str(arm.urdf_path), "frame": arm.ee_frame, "x0": np.r_[q0, np.zeros(arm.nv)].tolist(),
            "x_ref": np.r_[q0, np.zeros(arm.nv)].tolist(), "goal": goal.tolist(),
            "plane_z": float(goal[2] - args.plane_below), "sphere_center": center.tolist(),
            "sphere_radius": args.radius, "margin": args.margin, "dt": args.dt, "N": args.horizon,
            "plant_dt": args.plant_dt, "duration": args.duration, "goal_time": args.goal_time,
            "task_weight": args.task_weight, "terminal_weight": args.terminal_weight, "Q_diag": Q.tolist(),
            "P_diag": Q.tolist(), "R_diag": (args.r_weight * np.ones(arm.nu)).tolist(),
            "torque_limits": arm.torque_limits.tolist(), "max_qp_iters": args.max_qp_iters, "eps_abs": 1e-4,
            "eps_rel": 1e-4, "termination_tolerance": 1e-4, "sqp_iterations": args.sqp_iterations,
            "scale_torque_rows": args.csqp_torque_rows == "scaled"}


def constraint_set(arm, sc, between_knots: float) -> ConstraintSet:
    return ConstraintSet(arm, [
        HalfSpace((0.0, 0.0, -1.0), -(sc["plane_z"] + sc["margin"]), points=(sc["frame"],), name="plane"),
        SphereClearance([Sphere(tuple(sc["sphere_center"]), sc["sphere_radius"], "sphere")],
                        points=(sc["frame"],), margin=sc["margin"], name="sphere", between_knots=between_knots),
    ])


def ik_posture(arm, q_start, p_goal, *, iterations: int = 200, tol: float = 1e-9) -> np.ndarray:
    """Damped least-squares IK for the tool position p_goal [3] from q_start [nq]
    (position only: the least-norm joint step each iteration), within the joint limits."""
    q = np.asarray(q_start, dtype=float).copy()
    for _ in range(iterations):
        p, J = arm.frame_position(q, jacobian=True)
        e = p_goal - p
        if np.linalg.norm(e) < tol:
            break
        Jp = J[:3]
        q = np.clip(q + Jp.T @ np.linalg.solve(Jp @ Jp.T + 1e-6 * np.eye(3), e), arm.position_lower,
                    arm.position_upper)
    return q


def controllers(arm, sc, args) -> dict:
    """{label: a RecedingHorizon with ``control(x)``} of the armstack side, and the IK posture.

    "ltv_qp" and "nmpc" as configured (--ltv-integrator, --nmpc-integrator,
    --between-knots); "ltv_qp_csqp_model" (unless --no-csqp-model) the LTV-QP
    MPC on CSQP's own problem: semi-implicit Euler, the sphere at the knots only."""
    chord = sc["dt"] if args.between_knots else 0.0
    x_ref = np.asarray(sc["x_ref"])
    _, u_ref = arm.equilibrium(x_ref[: arm.nq])
    Q, R = np.diag(sc["Q_diag"]), np.diag(sc["R_diag"])
    task = FrameTarget(sc["frame"], position=sc["goal"], weight=sc["task_weight"],
                       terminal_weight=sc["terminal_weight"])

    def ltv(integrator, between_knots):
        return MPC(arm.discretize(sc["dt"], integrator), N=sc["N"], Q=Q, R=R, P=Q, x_goal=x_ref, u_goal=u_ref,
                   mode="ltv", linearize_about="previous", constraints=constraint_set(arm, sc, between_knots),
                   task=task, backend=args.qp_backend)

    q_ik = ik_posture(arm, x_ref[: arm.nq], np.asarray(sc["goal"]))
    nmpc = NonlinearMPC(arm.discretize(sc["dt"], args.nmpc_integrator), N=sc["N"], Q=Q, R=R, P=Q, x_goal=x_ref,
                        u_goal=u_ref, constraints=constraint_set(arm, sc, chord), task=task,
                        iterations=args.nmpc_iterations, violation_tol=args.nmpc_violation,
                        violation_cap=args.nmpc_violation)
    out = {"ltv_qp": ltv(args.ltv_integrator, chord), "nmpc": nmpc}
    if not args.no_csqp_model:
        out["ltv_qp_csqp_model"] = ltv("semi_implicit_euler", 0.0)
    return out, q_ik


def run_pin_plant(mpc, sc, model, data, fid) -> dict:
    """One closed loop of ``mpc`` on the Pinocchio plant (``ref.plant_step``) from sc["x0"]."""
    import pinocchio as pin

    mpc.reset()
    x = np.asarray(sc["x0"], dtype=float)
    substeps = int(round(sc["dt"] / sc["plant_dt"]))
    ms, iters, fallbacks, xs = [], [], 0, [x.copy()]
    for _ in range(int(round(sc["duration"] / sc["dt"]))):
        t0 = time.perf_counter()
        u, info = mpc.control(x)
        ms.append(1e3 * (time.perf_counter() - t0))
        iters.append(int(info.iterations))
        fallbacks += bool(info.fallback)
        for _ in range(substeps):
            x = ref.plant_step(pin, model, data, x, u, sc["plant_dt"], 1)
            xs.append(x)
    xs = np.array(xs)
    p = ref.tool_positions(pin, model, data, fid, xs[:, : model.nq])
    return {**ref.step_stats(ms), "iterations_median": float(np.median(iters)), "iterations_max": int(max(iters)),
            "fallbacks": fallbacks, **ref.scene_metrics(p, sc), "_ms": ms}


def run_drake_plant(arm, mpc, sc) -> dict:
    """The LTV-QP MPC in its MPCController block on armstack's Drake plant."""
    from armstack.systems import MPCController, build_closed_loop, simulate

    mpc.reset()
    block = MPCController(mpc, name="ltv_qp")
    loop = build_closed_loop(arm, block, log_period=sc["plant_dt"])
    trace = simulate(loop, x0=np.asarray(sc["x0"]), duration=sc["duration"])
    p = np.array([arm.frame_position(x[: arm.nq]) for x in trace.x])
    k = int(np.argmin(np.abs(trace.t - sc["goal_time"])))  # the logged sample nearest the goal time
    metrics = ref.scene_metrics(p, {**sc, "goal_time": float(k), "plant_dt": 1.0})
    ms = 1e3 * np.asarray(trace.compute_time.get("ltv_qp", []))
    return {**ref.step_stats(ms), **metrics, "samples_logged": int(len(trace.t))}


class CSQPServer:
    """scripts/csqp_reference.py --serve in Crocoddyl's environment: one scene a line in, one result a line out."""

    def __init__(self, python: Path):
        self.proc = subprocess.Popen([str(python), str(REFERENCE), "--serve"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        first = self.proc.stdout.readline()
        if not first.strip():
            err = self.proc.stderr.read().strip().splitlines()
            raise RuntimeError(f"CSQP side did not start: {(err or ['no output'])[-1]}")

    def run(self, sc) -> dict:
        self.proc.stdin.write(json.dumps(sc) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line.strip():
            raise RuntimeError("CSQP side ended: " + (self.proc.stderr.read().strip().splitlines() or ["?"])[-1])
        return json.loads(line)

    def close(self):
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


def pooled(runs: list[dict]) -> dict:
    """One controller's rounds: step times pooled, the worst plant metrics, the first round's iterations."""
    traces = [r.pop("trace", None) for r in runs]
    ms = np.concatenate([r.pop("_ms") if "_ms" in r else tr["step_ms"] for r, tr in zip(runs, traces)])
    out = dict(runs[0])
    if traces[0] is not None:  # CSQP: the share of its step spent in its Python residuals
        py = np.concatenate([tr["python_residuals_ms"] for tr in traces])
        out.update(python_residuals_ms_median=float(np.median(py)), python_residuals_ms_p99=float(np.percentile(py, 99)),
                   # a lower bound of the step as it would be with those residuals in C++ (the
                   # Python-call overhead around them is not measured, so it stays in)
                   step_ms_median_less_python_residuals=float(np.median(ms - py)))
    out.update(ref.step_stats(ms), rounds=len(runs),
               goal_error_m=max(r["goal_error_m"] for r in runs),
               min_clearance_m=min(r["min_clearance_m"] for r in runs),
               min_plane_margin_m=min(r["min_plane_margin_m"] for r in runs),
               round_medians_ms=[r["step_ms_median"] for r in runs])
    return out


def checks(results: dict, margin: float) -> list:
    """The verdict's (name, value, target) triples (value <= target)."""
    c = results.get("csqp")
    rows = []
    if c is not None:
        rows += [("ltv_qp step median / csqp", results["ltv_qp"]["step_ms_median"] / c["step_ms_median"], 0.5),
                 ("nmpc step median / csqp", results["nmpc"]["step_ms_median"] / c["step_ms_median"], 1.0)]
    for name in [n for n in ("ltv_qp", "nmpc", "ltv_qp_drake_plant") if n in results]:
        r = results[name]
        rows.append((f"{name} (margin - min sphere clearance) mm", 1e3 * (margin - r["min_clearance_m"]), 1.0))
        rows.append((f"{name} (margin - min plane margin) mm", 1e3 * (margin - r["min_plane_margin_m"]), 1.0))
        if c is not None:
            rows.append((f"{name} goal error at 2 s - csqp's, mm", 1e3 * (r["goal_error_m"] - c["goal_error_m"]), 1.0))
    return rows


def _table(results: dict, margin: float) -> None:
    """One line per run on stderr (CSQP's included: the verdict judges armstack's runs only)."""
    print(f"{'run':<20} {'ms median':>9} {'ms p99':>8} {'iters':>9} {'goal err mm':>11} "
          f"{'sphere mm':>9} {'plane mm':>8}  (margin {1e3 * margin:g} mm)", file=sys.stderr)
    for name, r in results.items():
        iters = (f"{r['sqp_iterations_median']:g}/{r['qp_iterations_median']:g}" if "qp_iterations_median" in r
                 else f"{r.get('iterations_median', float('nan')):g}")
        print(f"{name:<20} {r['step_ms_median']:>9.3f} {r['step_ms_p99']:>8.2f} {iters:>9} "
              f"{1e3 * r['goal_error_m']:>11.3f} {1e3 * r['min_clearance_m']:>9.2f} {1e3 * r['min_plane_margin_m']:>8.2f}",
              file=sys.stderr)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dt", type=cli.step(), default=0.01, help="MPC step (s)")
    parser.add_argument("--horizon", type=cli.count(1, 1000), default=20, help="N (knots of --dt)")
    parser.add_argument("--plant-dt", type=cli.step(), default=0.001, help="plant step of the pin plant (s)")
    parser.add_argument("--duration", type=cli.duration(), default=2.0, help="simulated seconds")
    parser.add_argument("--goal-time", type=cli.duration(), default=2.0, help="goal error at this time (s)")
    parser.add_argument("--goal-offset", type=cli.finite_float(at_most=cli.MAX_LENGTH), nargs=3, default=(-0.05, 0.30, -0.05),
                        help="goal = tool start + this (m)")
    parser.add_argument("--radius", type=cli.length(), default=0.05, help="sphere radius (m)")
    parser.add_argument("--sphere-at", type=cli.fraction(), default=0.5, help="sphere centre at this fraction of the line")
    parser.add_argument("--sphere-shift", type=cli.finite_float(at_most=cli.MAX_LENGTH), nargs=3, default=(0.01, 0.0, 0.0), help="and moved by this (m)")
    parser.add_argument("--plane-below", type=cli.length(allow_zero=True), default=0.03,
                        help="plane this far below the goal (m)")
    parser.add_argument("--margin", type=cli.length(allow_zero=True), default=0.02, help="clearance margin (m)")
    parser.add_argument("--task-weight", type=cli.finite_float(0, at_most=cli.MAX_WEIGHT), default=TASK_WEIGHT,
                        help="w (per m^2; default FrameTarget's)")
    parser.add_argument("--terminal-weight", type=cli.finite_float(0, at_most=cli.MAX_WEIGHT), default=10.0,
                        help="c, the terminal factor of w")
    parser.add_argument("--q-weight", type=cli.finite_float(0, at_most=cli.MAX_WEIGHT), default=REG["q"], help="Q on q (per rad^2)")
    parser.add_argument("--v-weight", type=cli.finite_float(0, at_most=cli.MAX_WEIGHT), default=REG["v"], help="Q on v (per (rad/s)^2)")
    parser.add_argument("--r-weight", type=cli.finite_float(0, at_most=cli.MAX_WEIGHT), default=REG["r"], help="R (per (N m)^2)")
    parser.add_argument("--sqp-iterations", type=cli.count(1, 100), default=1, help="CSQP SQP iterations per step")
    parser.add_argument("--max-qp-iters", type=cli.count(1, 100000), default=1000, help="CSQP ADMM iterations cap")
    parser.add_argument("--csqp-torque-rows", choices=("scaled", "newton-metres"), default="scaled",
                        help="CSQP's torque rows: |u/tau_max| <= 1 (Python residual) or |u| <= tau_max "
                        "(Crocoddyl's ResidualModelControl, on which its ADMM stalls)")
    parser.add_argument("--nmpc-iterations", type=cli.count(1, 100), default=1, help="NMPC iLQR iterations per step")
    parser.add_argument("--qp-backend", choices=("osqp", "dense", "auto"), default="auto")
    parser.add_argument("--ltv-integrator", choices=INTEGRATORS, default="constant_acceleration",
                        help="the LTV-QP MPC's model (constant_acceleration: the braking it plans is the plant's)")
    parser.add_argument("--nmpc-integrator", choices=INTEGRATORS, default="constant_acceleration",
                        help="the nonlinear MPC's model")
    parser.add_argument("--nmpc-violation", type=cli.finite_float(0, min_inclusive=False, at_most=0.1), default=2e-4,
                        help="the nonlinear MPC's violation_tol and violation_cap (m): how far its plan may break a "
                             "row (its default 1e-3 leaves the plant ~1 mm inside the margin here)")
    parser.add_argument("--knots-only", dest="between_knots", action="store_false",
                        help="the sphere rows at the knots only (default: also the chord between knots, "
                             "SphereClearance(between_knots=dt))")
    parser.add_argument("--no-csqp-model", action="store_true",
                        help="skip the LTV-QP run on CSQP's own problem (semi-implicit Euler, knots only)")
    parser.add_argument("--repeats", type=cli.count(1, 100), default=3, help="interleaved rounds on the pin plant")
    parser.add_argument("--no-drake", action="store_true", help="skip the run on the Drake plant")
    parser.add_argument("--crocoddyl-python", type=Path, default=None,
                        help=f"python of the Crocoddyl environment (default {DEFAULT_CROCODDYL} if present)")
    parser.add_argument("--no-csqp", action="store_true", help="armstack's side alone")
    args = parser.parse_args(argv)
    if args.goal_time > args.duration:
        parser.error(f"--goal-time {args.goal_time:g} is after the end of the run (--duration {args.duration:g})")
    if abs(args.dt / args.plant_dt - round(args.dt / args.plant_dt)) > 1e-9:
        parser.error(f"--dt {args.dt:g} is not a multiple of --plant-dt {args.plant_dt:g}")
    croc = None if args.no_csqp else (args.crocoddyl_python or (DEFAULT_CROCODDYL if DEFAULT_CROCODDYL.exists()
                                                                  else None))
    if croc is not None and not Path(croc).exists():
        parser.error(f"--crocoddyl-python: {str(croc)!r} does not exist")
    load_before = os.getloadavg()
    arm = load_arm_or_exit(parser, "ur5")
    sc = scene(arm, args)
    mpcs, q_ik = controllers(arm, sc, args)
    import pinocchio as pin

    model = ref.load_model(sc["urdf"])
    data = model.createData()
    fid = model.getFrameId(sc["frame"])
    for mpc in mpcs.values():  # loads the compiled kernels: not step time
        mpc.reset()
        mpc.control(np.asarray(sc["x0"]))
    server, csqp_error = None, None
    if croc is not None:
        try:
            server = CSQPServer(croc)
        except RuntimeError as exc:
            csqp_error = str(exc)
    rounds = {"csqp": [], **{k: [] for k in mpcs}}
    for _ in range(args.repeats):
        if server is not None:
            r = server.run({**sc, "trace": True})
            if "error" in r:
                csqp_error = r["error"]
                server.close()
                server = None
            else:
                rounds["csqp"].append(r)
        for label, mpc in mpcs.items():
            rounds[label].append(run_pin_plant(mpc, sc, model, data, fid))
    if server is not None:
        server.close()
    results = {k: pooled(v) for k, v in rounds.items() if v}
    for k in mpcs:
        results[k]["plant"] = f"pinocchio {pin.__version__} ABA, semi-implicit Euler at plant_dt, ZOH at dt (armstack venv)"
    chords = ", sphere rows between knots too" if args.between_knots else ", sphere rows at the knots"
    results["ltv_qp"].update(controller=f"stack.mpc.MPC ltv/previous, task FrameTarget, backend {mpcs['ltv_qp'].backend}, "
                                        f"{args.ltv_integrator}{chords}")
    results["nmpc"].update(controller="stack.nmpc.NonlinearMPC, task FrameTarget, augmented Lagrangian, "
                                      f"{args.nmpc_iterations} it/step, {args.nmpc_integrator}{chords}, "
                                      f"violation <= {args.nmpc_violation:g}",
                           q_goal_ik=q_ik.tolist())
    if "ltv_qp_csqp_model" in results:
        results["ltv_qp_csqp_model"].update(
            controller="context: the ltv_qp MPC on CSQP's own problem (semi-implicit Euler, sphere at the knots)")
    if not args.no_drake:
        results["ltv_qp_drake_plant"] = run_drake_plant(arm, mpcs["ltv_qp"], sc) | {
            "plant": "armstack Drake MultibodyPlant (systems.build_closed_loop, default PlantScenario)",
            "controller": "the ltv_qp MPC in systems.MPCController"}
    report = {"benchmark": "csqp", "scene": {k: v for k, v in sc.items() if k not in ("urdf",)},
              "urdf": sc["urdf"], "results": results,
              "load_average_before": list(load_before), "load_average_after": list(os.getloadavg())}
    if "csqp" in results:
        report["ratio_step_median_ltv_qp_over_csqp"] = results["ltv_qp"]["step_ms_median"] / results["csqp"]["step_ms_median"]
        report["ratio_step_median_nmpc_over_csqp"] = (results["nmpc"]["step_ms_median"]
                                                      / results["csqp"]["step_ms_median"])
        if "ltv_qp_csqp_model" in results:  # context: the same problem as CSQP's
            report["ratio_step_median_ltv_qp_csqp_model_over_csqp"] = (
                results["ltv_qp_csqp_model"]["step_ms_median"] / results["csqp"]["step_ms_median"])
        # context, not a target: against CSQP's step less the time inside its Python residuals
        report["ratio_step_median_ltv_qp_over_csqp_less_python_residuals"] = (
            results["ltv_qp"]["step_ms_median"] / results["csqp"]["step_ms_median_less_python_residuals"])
    if csqp_error or croc is None:
        report["csqp_missing"] = csqp_error or "no Crocoddyl environment: make crocoddyl-venv (or --crocoddyl-python)"
    report["verdict"] = verdict(checks(results, args.margin), note=(
        "issue item 4's targets; clearance and goal-error rows in mm (margin - clearance <= 1, "
        "goal error - CSQP's <= 1)" + ("" if "csqp" in results else "; CSQP not run: no ratios")))
    _table(results, args.margin)
    print_verdict(report["verdict"], "bench_csqp")
    print(json.dumps(report, indent=2, default=float))
    return report


if __name__ == "__main__":
    main()
