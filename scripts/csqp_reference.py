"""Closed-loop MPC with mim-solvers' CSQP on Crocoddyl (the reference side of scripts/bench_csqp.py).

Runs in Crocoddyl's own environment (``make crocoddyl-venv``: crocoddyl 3.2.1,
pin 4.0.0, mim-solvers 0.3.0); armstack is not importable there.
``scripts/bench_csqp.py`` starts it with ``--serve`` and sends it one scene
per line (JSON) on stdin; it answers one JSON line per run.  ``SCENE`` (a
JSON file of the same form) runs one scene and prints the result.

The optimal control problem, every knot k of the horizon N at step dt:

    minimise  sum_{k<N} [ w/2 |p_WE(q_k) - p*|^2 + 1/2 |x_k - x_ref|^2_Q + 1/2 |u_k - g(q_k)|^2_R ]
              + c w/2 |p_WE(q_N) - p*|^2 + 1/2 |x_N - x_ref|^2_P
    s.t.      x_{k+1} = Euler(x_k, ABA(q_k, v_k, u_k), dt)   (IntegratedActionModelEuler on
                                                             DifferentialActionModelFreeFwdDynamics)
              -1 <= u_k / tau_max <= 1                        (k = 0..N-1; ``ResidualModelScaledControl``)
              z_WE(q_k) >= z_plane + margin                  (ResidualModelFrameTranslation, k = 1..N)
              |p_WE(q_k) - c| >= r + margin                   (``ResidualModelSphereDistance``, k = 1..N)

with E the tool frame, ``SolverCSQP`` running --sqp-iterations SQP iterations
per control step (at most max_qp_iters ADMM iterations each), warm-started
from its previous solution shifted by one knot (the last knot repeated).
Crocoddyl has no point-to-sphere distance residual, so the sphere is a small
Python residual (the scalar distance and its gradient n' J_p, as the
``ResidualDistanceCollision`` of colmpc, the obstacle-avoidance package built on
mim-solvers).  The torque rows are scaled to about one, also in Python: in N m
(``ResidualModelControl``, scene key ``scale_torque_rows: false``) CSQP's
ADMM, with one rho for every row and no equilibration, runs to its iteration
cap through the whole reach and the tool cuts into the sphere.  The time
inside both Python residuals is part of CSQP's step time and is reported
apart (``python_residuals_ms_median``; the Python-call overhead around them not included).

The plant (``plant_step``, shared with the armstack side of bench_csqp.py):
Pinocchio's ABA with semi-implicit Euler at plant_dt (1 ms), the torque held
over each control step dt (zero-order hold), the same URDF as the controller.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np

# The option types of every script, loaded by file path: armstack itself is not
# installed in Crocoddyl's environment (and experiments/cli.py needs only argparse).
_CLI_PATH = Path(__file__).resolve().parents[1] / "experiments" / "cli.py"
_spec = importlib.util.spec_from_file_location("_armstack_cli", _CLI_PATH)
cli = sys.modules[_spec.name] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cli)

# Imported in main(), so that bench_csqp.py can load ``plant_step`` and the
# metrics from this file in armstack's environment (no Crocoddyl there).
crocoddyl = mim_solvers = None
#: Seconds spent in the Python residuals' calc / calcDiff (the part of CSQP's step that is Python, not C++).
PYTHON_RESIDUAL_S = [0.0]


def load_model(urdf: str):
    """The Pinocchio model of ``urdf`` (no armature; revolute joints, nq == nv)."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(urdf)
    if model.nq != model.nv:
        raise ValueError(f"{urdf!r}: nq = {model.nq} != nv = {model.nv} (continuous joints)")
    model.armature = np.zeros(model.nv)
    return model


def plant_step(pin, model, data, x, u, plant_dt: float, substeps: int) -> np.ndarray:
    """x [nx] after ``substeps`` semi-implicit Euler steps of ``plant_dt`` (s) under the torque u [nu] held."""
    nq = model.nq
    q, v = x[:nq].copy(), x[nq:].copy()
    for _ in range(substeps):
        v = v + plant_dt * pin.aba(model, data, q, v, u)
        q = q + plant_dt * v
    return np.r_[q, v]


def tool_positions(pin, model, data, frame_id: int, qs) -> np.ndarray:
    """[T, 3] the frame's origin (m, world) at the postures qs [T, nq]."""
    out = np.empty((len(qs), 3))
    for i, q in enumerate(qs):
        pin.framesForwardKinematics(model, data, q)
        out[i] = data.oMf[frame_id].translation
    return out


def scene_metrics(p, scene) -> dict:
    """Plant metrics from the tool positions p [T, 3] sampled every plant step
    (row 0 the start): goal error at ``scene["goal_time"]``, the smallest
    sphere clearance |p - c| - r and plane margin z - z_plane (m)."""
    p = np.asarray(p)
    c, r = np.asarray(scene["sphere_center"]), scene["sphere_radius"]
    k_goal = min(len(p) - 1, int(round(scene["goal_time"] / scene["plant_dt"])))
    clearance = np.linalg.norm(p - c, axis=1) - r
    plane = p[:, 2] - scene["plane_z"]
    return {"goal_error_m": float(np.linalg.norm(p[k_goal] - np.asarray(scene["goal"]))),
            "final_goal_error_m": float(np.linalg.norm(p[-1] - np.asarray(scene["goal"]))),
            "min_clearance_m": float(clearance.min()), "min_plane_margin_m": float(plane.min())}


def step_stats(ms) -> dict:
    ms = np.asarray(ms, dtype=float)
    return {"step_ms_median": float(np.median(ms)), "step_ms_p99": float(np.percentile(ms, 99)),
            "step_ms_max": float(ms.max()), "steps": int(len(ms))}


def _import_solvers():
    global crocoddyl, mim_solvers
    # crocoddyl first: crocoddyl 3.2.1's wheel ships libcrocoddyl.so without a
    # RUNPATH, and mim_solvers' extension finds it only once crocoddyl has loaded it.
    import crocoddyl as _crocoddyl
    import mim_solvers as _mim_solvers

    crocoddyl, mim_solvers = _crocoddyl, _mim_solvers


def sphere_residual_class():
    """``ResidualModelSphereDistance``: r = |p_WF(q) - c| (m), nr = 1, q-dependent only."""
    import pinocchio as pin

    class ResidualDataSphereDistance(crocoddyl.ResidualDataAbstract):
        def __init__(self, model, collector):
            crocoddyl.ResidualDataAbstract.__init__(self, model, collector)
            self.pinocchio = collector.pinocchio

    class ResidualModelSphereDistance(crocoddyl.ResidualModelAbstract):
        def __init__(self, state, frame_id: int, center, nu: int):
            crocoddyl.ResidualModelAbstract.__init__(self, state, 1, nu, True, False, False)
            self.frame_id, self.center = frame_id, np.asarray(center, dtype=float)
            self.pin_model = state.pinocchio

        def calc(self, data, x, u=None):
            t0 = time.perf_counter()
            # Placements of the joints are up to date after the action model's calc
            # (updateGlobalPlacements), as for Crocoddyl's frame residuals.
            pin.updateFramePlacement(self.pin_model, data.pinocchio, self.frame_id)
            data.r[0] = np.linalg.norm(data.pinocchio.oMf[self.frame_id].translation - self.center)
            PYTHON_RESIDUAL_S[0] += time.perf_counter() - t0

        def calcDiff(self, data, x, u=None):
            t0 = time.perf_counter()
            # Joint Jacobians are up to date after calcDiff's ABA derivatives, as for ResidualModelFrameTranslation.
            d = data.pinocchio.oMf[self.frame_id].translation - self.center
            n = d / max(np.linalg.norm(d), 1e-12)
            J = pin.getFrameJacobian(self.pin_model, data.pinocchio, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
            Rx = data.Rx  # (eigenpy gives the 1 x nx matrix as a 1-d view)
            Rx[..., : self.pin_model.nv] = n @ J[:3]
            PYTHON_RESIDUAL_S[0] += time.perf_counter() - t0

        def createData(self, collector):
            return ResidualDataSphereDistance(self, collector)

    return ResidualModelSphereDistance


def scaled_control_residual_class():
    """``ResidualModelScaledControl``: r = u / tau_max (nr = nu, u-dependent only), so that the
    torque rows are of the order of one, as the metre-sized plane and sphere rows: CSQP's ADMM
    has one step size rho for every row, and does not equilibrate them (OSQP does)."""

    class ResidualModelScaledControl(crocoddyl.ResidualModelAbstract):
        def __init__(self, state, scale, nu: int):
            crocoddyl.ResidualModelAbstract.__init__(self, state, nu, nu, False, False, True)
            self.inv = 1.0 / np.asarray(scale, dtype=float)

        def calc(self, data, x, u=None):
            t0 = time.perf_counter()
            if u is not None:
                data.r[:] = self.inv * u
            PYTHON_RESIDUAL_S[0] += time.perf_counter() - t0

        def calcDiff(self, data, x, u=None):
            pass  # Ru is constant: written when the data is created

        def createData(self, collector):
            data = crocoddyl.ResidualDataAbstract(self, collector)
            data.Ru[:, :] = np.diag(self.inv)
            return data

    return ResidualModelScaledControl


def build_problem(scene, model, x0):
    """The crocoddyl.ShootingProblem of the module docstring."""
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    nu, nx = actuation.nu, state.nx
    fid = model.getFrameId(scene["frame"])
    goal = np.asarray(scene["goal"], dtype=float)
    x_ref = np.asarray(scene["x_ref"], dtype=float)
    tau = np.asarray(scene["torque_limits"], dtype=float)
    margin = scene["margin"]
    Sphere, ScaledControl = sphere_residual_class(), scaled_control_residual_class()
    big = np.inf  # "no bound" on a component

    def costs(terminal: bool):
        cm = crocoddyl.CostModelSum(state, nu)
        w = scene["task_weight"] * (scene["terminal_weight"] if terminal else 1.0)
        cm.addCost("tool", crocoddyl.CostModelResidual(
            state, crocoddyl.ResidualModelFrameTranslation(state, fid, goal, nu)), w)
        qv = np.asarray(scene["P_diag"] if terminal else scene["Q_diag"], dtype=float)
        cm.addCost("state", crocoddyl.CostModelResidual(
            state, crocoddyl.ActivationModelWeightedQuad(qv), crocoddyl.ResidualModelState(state, x_ref, nu)), 1.0)
        if not terminal:
            cm.addCost("control", crocoddyl.CostModelResidual(
                state, crocoddyl.ActivationModelWeightedQuad(np.asarray(scene["R_diag"], dtype=float)),
                crocoddyl.ResidualModelControlGrav(state, nu)), 1.0)
        return cm

    kinds = scene.get("constraints", ("torque", "plane", "sphere"))

    def constraints(k: int, terminal: bool):
        cm = crocoddyl.ConstraintModelManager(state, nu)
        if not terminal and "torque" in kinds:
            if scene.get("scale_torque_rows", True):
                cm.addConstraint("torque", crocoddyl.ConstraintModelResidual(
                    state, ScaledControl(state, tau, nu), -np.ones(nu), np.ones(nu)))
            else:
                cm.addConstraint("torque", crocoddyl.ConstraintModelResidual(
                    state, crocoddyl.ResidualModelControl(state, nu), -tau, tau))
        if k > 0 and "plane" in kinds:  # (knot 0 is the measured state)
            cm.addConstraint("plane", crocoddyl.ConstraintModelResidual(
                state, crocoddyl.ResidualModelFrameTranslation(state, fid, np.zeros(3), nu),
                np.array([-big, -big, scene["plane_z"] + margin]), np.array([big, big, big])))
        if k > 0 and "sphere" in kinds:
            cm.addConstraint("sphere", crocoddyl.ConstraintModelResidual(
                state, Sphere(state, fid, scene["sphere_center"], nu),
                np.array([scene["sphere_radius"] + margin]), np.array([big])))
        return cm

    N, dt = scene["N"], scene["dt"]
    running = []
    for k in range(N):
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(False), constraints(k, False))
        running.append(crocoddyl.IntegratedActionModelEuler(dam, dt))
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(True), constraints(N, True))
    terminal = crocoddyl.IntegratedActionModelEuler(dam, 0.0)
    problem = crocoddyl.ShootingProblem(np.asarray(x0, dtype=float), running, terminal)
    problem.nthreads = 1  # one thread, as armstack
    return problem, fid, nx, nu


def run(scene) -> dict:
    """One closed-loop run of ``scene`` from ``scene["x0"]`` (module docstring)."""
    import pinocchio as pin

    model = load_model(scene["urdf"])
    data = model.createData()
    x = np.asarray(scene["x0"], dtype=float)
    problem, fid, nx, nu = build_problem(scene, model, x)
    solver = mim_solvers.SolverCSQP(problem)
    solver.max_qp_iters = scene["max_qp_iters"]
    solver.eps_abs = scene["eps_abs"]
    solver.eps_rel = scene["eps_rel"]
    solver.termination_tolerance = scene["termination_tolerance"]
    solver.with_callbacks = False
    for name, value in scene.get("csqp_options", {}).items():  # further SolverCSQP settings, by attribute name
        if not hasattr(solver, name):
            raise ValueError(f"csqp_options: SolverCSQP has no setting {name!r}")
        setattr(solver, name, value)
    N = scene["N"]
    # The first guess: the start held, with the holding torques.
    g0 = pin.computeGeneralizedGravity(model, data, x[: model.nq])
    xs, us = [x.copy() for _ in range(N + 1)], [g0.copy() for _ in range(N)]
    substeps = int(round(scene["dt"] / scene["plant_dt"]))
    steps = int(round(scene["duration"] / scene["dt"]))
    ms, qp_iters, sqp_iters, xs_plant = [], [], [], [x.copy()]
    tau = np.asarray(scene["torque_limits"], dtype=float)
    py_ms = []
    for _ in range(steps):
        PYTHON_RESIDUAL_S[0] = 0.0
        t0 = time.perf_counter()
        problem.x0 = x
        xs[0] = x
        solver.solve(xs, us, scene["sqp_iterations"], False, 1e-9)
        # (np.array of the whole list: an element of the temporary list solver.us would dangle)
        xs_sol, us_sol = np.array(solver.xs), np.array(solver.us)
        u = np.clip(us_sol[0], -tau, tau)
        # warm start of the next step: the solution shifted by one knot
        xs = list(np.vstack((xs_sol[1:], xs_sol[-1:])))
        us = list(np.vstack((us_sol[1:], us_sol[-1:])))
        ms.append(1e3 * (time.perf_counter() - t0))
        py_ms.append(1e3 * PYTHON_RESIDUAL_S[0])
        qp_iters.append(int(solver.qp_iters))
        sqp_iters.append(int(solver.iter))
        for _ in range(substeps):
            x = plant_step(pin, model, data, x, u, scene["plant_dt"], 1)
            xs_plant.append(x)
    xs_plant = np.array(xs_plant)
    p = tool_positions(pin, model, data, fid, xs_plant[:, : model.nq])
    out = {"controller": f"mim_solvers.SolverCSQP ({scene['sqp_iterations']} SQP it/step)",
           "plant": "pinocchio ABA, semi-implicit Euler at plant_dt, ZOH at dt (crocoddyl venv)",
           **step_stats(ms), "qp_iterations_median": float(np.median(qp_iters)),
           "qp_iterations_max": int(max(qp_iters)), "sqp_iterations_median": float(np.median(sqp_iters)),
           "python_residuals_ms_median": float(np.median(py_ms)),
           "torque_rows": "u / tau_max (Python residual)" if scene.get("scale_torque_rows", True)
           else "ResidualModelControl (C++)", **scene_metrics(p, scene),
           "versions": {"crocoddyl": crocoddyl.__version__, "pinocchio": pin.__version__,
                        "mim_solvers": getattr(mim_solvers, "__version__", "0.3.0")}}
    if scene.get("trace"):
        out["trace"] = {"p": p[:: substeps].tolist(), "qp_iterations": qp_iters, "step_ms": ms,
                        "python_residuals_ms": py_ms}
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scene", nargs="?", help="a scene (JSON file) to run once")
    parser.add_argument("--serve", action="store_true", help="read scenes (JSON lines) from stdin, answer each")
    parser.add_argument("--repeats", type=cli.count(1, cli.MAX_REPEATS), default=1,
                        help="SCENE: runs (the last one's result, with every run's step-time median)")
    args = parser.parse_args(argv)
    if not args.serve and not args.scene:
        parser.error("give a SCENE file or --serve")
    _import_solvers()
    if not args.serve:
        scene = json.load(open(args.scene))
        results = [run(scene) for _ in range(args.repeats)]
        print(json.dumps({**results[-1], "round_medians_ms": [r["step_ms_median"] for r in results]}))
        return
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            print(json.dumps(run(json.loads(line))), flush=True)
        except Exception as exc:  # the orchestrator reports it; the server goes on
            print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), flush=True)


if __name__ == "__main__":
    main()
