"""Solve a problem spec with Crocoddyl (reference solver for benchmarks).

Runs in a separate environment with ``crocoddyl==3.2.1 pin==4.0.0
libpinocchio==4.0.0`` (Crocoddyl 3.2.1 gives wrong answers with newer
Pinocchio); ``scripts/bench_ilqr.py`` creates it and calls this file there.
Builds exactly the problem of the spec (see problems/README.md):
DifferentialActionModelFreeFwdDynamics inside IntegratedActionModelEuler,
CostModelResidual with (weighted) quadratic activations, SolverBoxFDDP
(single thread). The model is built from the spec's ``robot.urdf`` when given
(checked, as armstack does, to be the URDF of example-robot-data's loader
``robot.name`` or a copy of it with the same file name), with
continuous joints read as unbounded revolute joints (q = angle, nq == nv, as
armstack loads them), else taken from the loader; no armature.

    python scripts/crocoddyl_reference.py SPEC [--repeats 10] [--evaluate sol.npz] [--save ref.npz] [--serve]

Prints one JSON object: solver, converged, iterations, cost, median wall_time_s,
goal_error, and with --evaluate, the cost Crocoddyl assigns to a given
trajectory (xs, us) of another solver.  With --serve the solves are taken on
request, for a benchmark that interleaves them with another solver's (both then
meet the same load on the machine): the problem built, it prints ``ready``,
then for each line ``solve`` read on stdin one solve and its wall time
(``{"wall_time_s": t}``), until ``done`` (or the end of stdin), after which it
prints the JSON object of the solves it ran (--repeats is then not used).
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

# Imported in main(): this file runs in Crocoddyl's own environment, and
# --help works without it.
crocoddyl = example_robot_data = pin = None


def _import_reference_stack():
    global crocoddyl, example_robot_data, pin
    import crocoddyl as _crocoddyl
    import example_robot_data as _erd
    import pinocchio as _pin

    crocoddyl, example_robot_data, pin = _crocoddyl, _erd, _pin


# A URDF limit this large means "unbounded" (armstack's models/urdf.py writes
# continuous joints as revolute joints with it).
UNBOUNDED = 1e9


def _loader_urdf(name):
    """(robots folder, URDF path inside it) of example-robot-data's loader ``name``."""
    from example_robot_data.robots_loader import ROBOTS, getModelPath

    if name not in ROBOTS:
        raise ValueError(f"robot.name {name!r} is not an example-robot-data robot")
    loader = ROBOTS[name]
    if not loader.urdf_filename:
        raise ValueError(f"robot.name {name!r}: example-robot-data loads it from an SDF file, not a URDF")
    sub = str(Path(loader.path) / loader.urdf_subpath / loader.urdf_filename)
    return Path(getModelPath(sub)).resolve(), sub


def _urdf_path(robot, spec_dir):
    """The file the spec's ``robot.urdf`` names (absolute, or relative to the
    spec file's folder, else to example-robot-data's robots folder, as
    armstack resolves it), checked to be the URDF that the loader
    ``robot.name`` reads or a copy of it: the same file name, armstack's rule."""
    robots, loader_sub = _loader_urdf(robot["name"])
    rel = Path(robot["urdf"])
    if rel.is_absolute():
        candidates = [rel]
    else:
        candidates = ([Path(spec_dir) / rel] if spec_dir is not None else []) + [robots / rel]
    path = next((c.resolve() for c in candidates if c.is_file()), None)
    if path is None:
        raise ValueError(f"robot.urdf {robot['urdf']!r} not found (looked at "
                         f"{', '.join(repr(str(c)) for c in candidates)})")
    if path.name != Path(loader_sub).name:
        raise ValueError(f"robot.urdf {robot['urdf']!r} is not the URDF of example_robot_data.load("
                         f"{robot['name']!r}) ({loader_sub!r}) or a copy of it")
    return path


def _angle_coordinates(urdf_text):
    """The URDF with continuous joints written as revolute joints with limits
    of +-UNBOUNDED, as armstack loads them: q is the joint angle (nq == nv)
    instead of Pinocchio's (cos, sin) pair."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf_text)
    for j in root.iter("joint"):
        if j.get("type") == "continuous":
            j.set("type", "revolute")
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit", effort="0", velocity="0")
            lim.set("lower", f"{-UNBOUNDED:g}")
            lim.set("upper", f"{UNBOUNDED:g}")
    return ET.tostring(root, encoding="unicode")


def robot_model(spec, spec_dir=None):
    """The Pinocchio model of the spec's robot: built from ``robot.urdf`` when
    given (meshes are not needed for dynamics), else example-robot-data's
    loader ``robot.name``; locked joints removed; no armature (the loader
    reads rotor inertias from some SRDFs, e.g. Talos', which the spec format
    does not have); the spec's gravity."""
    robot = spec["robot"]
    if robot.get("urdf"):
        path = _urdf_path(robot, spec_dir)
        model = pin.buildModelFromXML(_angle_coordinates(path.read_text()))
    else:
        model = example_robot_data.load(robot["name"]).model
    locked = robot.get("locked_joints") or []
    if locked:
        q_ref = pin.neutral(model)
        ids = []
        for j in locked:
            if not model.existJointName(j["name"]):
                raise ValueError(f"locked joint {j['name']!r} is not a joint of {robot['name']!r}")
            jid = model.getJointId(j["name"])
            ids.append(jid)
            q_ref[model.joints[jid].idx_q] = j["value"]
        model = pin.buildReducedModel(model, ids, q_ref)
    if model.nq != model.nv:
        raise ValueError(f"robot {robot['name']!r}: nq = {model.nq} != nv = {model.nv} (continuous joints?); "
                         "give robot.urdf, whose continuous joints are read as angles")
    names = [model.names[i] for i in range(1, model.njoints)]
    if robot.get("joint_names") is not None and list(robot["joint_names"]) != names:
        raise ValueError(f"robot.joint_names {robot['joint_names']} do not match the model's {names}")
    model.armature = np.zeros(model.nv)
    model.gravity.linear = np.array(robot.get("gravity", [0, 0, -9.81]))
    return model


def build(spec, spec_dir=None):
    model = robot_model(spec, spec_dir)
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
                if not model.existFrame(t["frame"]):
                    raise ValueError(f"cost {t.get('name', kind)!r}: no frame {t['frame']!r} in the model")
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
    # Single thread, as armstack's solver (Crocoddyl's default is one thread per core).
    problem.nthreads = 1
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


def _check_save(parser, save: str) -> None:
    """Usage error (exit 2) before any solve when ``save`` cannot be written:
    a folder, an ancestor that is a file, a folder that is not writable.  (armstack's
    ``check_writable`` is not importable in Crocoddyl's environment.)"""
    import tempfile

    path = Path(save).expanduser().absolute()
    if path.is_dir():
        parser.error(f"--save {save!r} is a directory; expected a file name")
    ancestor = path.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        parser.error(f"--save {save!r} cannot be created: {str(ancestor)!r} is a file, not a directory")
    try:
        with tempfile.TemporaryFile(dir=ancestor):  # nameless where the OS allows it
            pass
    except OSError as exc:
        parser.error(f"--save {save!r} is not writable: {exc}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec")
    parser.add_argument("--repeats", type=cli.count(1, cli.MAX_REPEATS), default=10, help="solves (median wall time)")
    parser.add_argument("--evaluate", default="", help=".npz with xs, us to evaluate Crocoddyl's cost of")
    parser.add_argument("--save", default="", help="write Crocoddyl's xs, us to this .npz")
    parser.add_argument("--serve", action="store_true",
                        help="solve once per 'solve' line on stdin, printing each wall time, until 'done'")
    args = parser.parse_args(argv)
    if args.save:
        _check_save(parser, args.save)
    _import_reference_stack()
    spec = json.load(open(args.spec))
    s = spec.get("solver_settings", {})
    problem, model, _ = build(spec, Path(args.spec).resolve().parent)
    times = []

    def solve():
        xs0, us0 = initial_guess(spec, problem, model)
        solver = crocoddyl.SolverBoxFDDP(problem)
        logger = crocoddyl.CallbackLogger()
        solver.setCallbacks([logger])
        solver.th_stop = s.get("th_stop", 1e-9)
        t0 = time.perf_counter()
        # The initial guess is a rollout, hence feasible (as in the README reference runs).
        converged = solver.solve(xs0, us0, s.get("maxiter", 100), True, s.get("reg_init", 1e-9))
        times.append(time.perf_counter() - t0)
        return solver, logger, converged

    if args.serve:
        solver, logger, converged = solve()  # a first solve, untimed: warm, and a result even with no request
        times.clear()
        print("ready", flush=True)
        for line in sys.stdin:
            if line.strip() != "solve":
                break
            solver, logger, converged = solve()
            print(json.dumps({"wall_time_s": times[-1]}), flush=True)
        if not times:
            times.append(float("nan"))
    else:
        for _ in range(args.repeats):
            solver, logger, converged = solve()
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
        "converged": bool(converged),
        # Iterations run (backward passes), counted as armstack counts them:
        # solver.iter is the 0-based index of the last one when it converges.
        "iterations": len(logger.stops),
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
