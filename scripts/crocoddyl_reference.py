"""Solve a problem spec with Crocoddyl (reference solver for benchmarks).

Runs in a separate environment with ``crocoddyl==3.2.1 pin==4.0.0
libpinocchio==4.0.0`` (Crocoddyl 3.2.1 gives wrong answers with newer
Pinocchio); ``scripts/bench_ilqr.py`` creates it and calls this file there.
Builds exactly the problem of the spec (see problems/README.md):
DifferentialActionModelFreeFwdDynamics inside IntegratedActionModelEuler,
CostModelResidual with (weighted) quadratic activations, SolverBoxFDDP.

    python scripts/crocoddyl_reference.py SPEC [--repeats 10] [--evaluate sol.npz] [--save ref.npz]

Prints one JSON object: solver, iterations, cost, median wall_time_s,
goal_error, and with --evaluate, the cost Crocoddyl assigns to a given
trajectory (xs, us) of another solver.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

# Imported in main(): this file runs in Crocoddyl's own environment, and
# --help works without it.
crocoddyl = example_robot_data = pin = None


def _import_reference_stack():
    global crocoddyl, example_robot_data, pin
    import crocoddyl as _crocoddyl
    import example_robot_data as _erd
    import pinocchio as _pin

    crocoddyl, example_robot_data, pin = _crocoddyl, _erd, _pin


def build(spec):
    robot = example_robot_data.load(spec["robot"]["name"])
    model = robot.model
    locked = spec["robot"].get("locked_joints") or []
    if locked:
        q_ref = pin.neutral(model)
        ids = []
        for j in locked:
            jid = model.getJointId(j["name"])
            ids.append(jid)
            q_ref[model.joints[jid].idx_q] = j["value"]
        model = pin.buildReducedModel(model, ids, q_ref)
    model.gravity.linear = np.array(spec["robot"].get("gravity", [0, 0, -9.81]))
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    nu = actuation.nu

    def costs(terms):
        cm = crocoddyl.CostModelSum(state, nu)
        for t in terms:
            kind = t["type"]
            if kind == "state":
                res = crocoddyl.ResidualModelState(state, np.array(t["reference"]), nu)
            elif kind == "control":
                res = crocoddyl.ResidualModelControl(state, np.array(t.get("reference") or np.zeros(nu)))
            elif kind == "control_gravity":
                res = crocoddyl.ResidualModelControlGrav(state, nu)
            elif kind == "frame_translation":
                res = crocoddyl.ResidualModelFrameTranslation(state, model.getFrameId(t["frame"]),
                                                              np.array(t["target"]), nu)
            else:
                raise ValueError(f"unknown cost type {kind!r}")
            a = t.get("activation_weights")
            act = crocoddyl.ActivationModelQuad(res.nr) if a is None else \
                crocoddyl.ActivationModelWeightedQuad(np.array(a, dtype=float))
            cm.addCost(t.get("name", kind), crocoddyl.CostModelResidual(state, act, res), float(t.get("weight", 1.0)))
        return cm

    dt, N = spec["dynamics"]["dt"], spec["dynamics"]["N"]
    lo, hi = np.array(spec["control_bounds"]["lower"]), np.array(spec["control_bounds"]["upper"])

    def iam(cm, step):
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, cm)
        m = crocoddyl.IntegratedActionModelEuler(dam, step)
        m.u_lb, m.u_ub = lo, hi
        return m

    running = iam(costs(spec["cost"]["running"]), dt)
    terminal = iam(costs(spec["cost"]["terminal"]), 0.0)
    x0 = np.array(spec["x0"])
    problem = crocoddyl.ShootingProblem(x0, [running] * N, terminal)
    return problem, model, state


def initial_guess(spec, problem, model):
    N = problem.T
    x0 = problem.x0
    guess = str(spec.get("initial_guess", {}).get("us", "zeros")).strip().lower()
    if guess.startswith("gravity"):
        g = pin.computeGeneralizedGravity(model, model.createData(), x0[: model.nq])
        us = [g.copy() for _ in range(N)]
    else:
        us = [np.zeros(problem.runningModels[0].nu) for _ in range(N)]
    xs = problem.rollout(us)
    return list(xs), us


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--evaluate", default="", help=".npz with xs, us to evaluate Crocoddyl's cost of")
    parser.add_argument("--save", default="", help="write Crocoddyl's xs, us to this .npz")
    args = parser.parse_args(argv)
    _import_reference_stack()
    spec = json.load(open(args.spec))
    s = spec.get("solver_settings", {})
    problem, model, _ = build(spec)
    times, solver = [], None
    for _ in range(args.repeats):
        xs0, us0 = initial_guess(spec, problem, model)
        solver = crocoddyl.SolverBoxFDDP(problem)
        logger = crocoddyl.CallbackLogger()
        solver.setCallbacks([logger])
        solver.th_stop = s.get("th_stop", 1e-9)
        t0 = time.perf_counter()
        # The initial guess is a rollout, hence feasible (as in the README reference runs).
        solver.solve(xs0, us0, s.get("maxiter", 100), True, s.get("reg_init", 1e-9))
        times.append(time.perf_counter() - t0)
    xs, us = np.array(solver.xs), np.array(solver.us)
    goal = spec.get("goal", {})
    if goal.get("type") == "frame_translation":
        d = model.createData()
        pin.framesForwardKinematics(model, d, xs[-1][: model.nq])
        err = float(np.linalg.norm(d.oMf[model.getFrameId(goal["frame"])].translation - np.array(goal["target"])))
    else:
        err = float(np.linalg.norm(xs[-1] - np.array(goal.get("target", np.zeros(len(xs[-1]))))))
    out = {
        "solver": "crocoddyl.SolverBoxFDDP",
        "crocoddyl": crocoddyl.__version__,
        "pinocchio": pin.__version__,
        "iterations": int(solver.iter),
        "cost": float(solver.cost),
        "wall_time_s": float(np.median(times)),
        "goal_error": err,
        "max_abs_u": float(np.max(np.abs(us))),
        # Expected decrease of the first full step: equal backward passes give equal values.
        "first_stop": float(logger.stops[0]) if len(logger.stops) else None,
    }
    if args.evaluate:
        sol = np.load(args.evaluate)
        out["evaluated_cost"] = float(problem.calc(list(sol["xs"]), list(sol["us"])))
    if args.save:
        np.savez(args.save, xs=xs, us=us)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
