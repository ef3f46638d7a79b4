"""Reach from above a table into a shelf compartment, between its boards, on the Drake plant.

The arm (Panda by default; --robot any arm with collision geometry) starts
at --start and reaches --goal (joint vectors, rad, comma-separated) in a
scene (--scene: a shipped scene name or any URDF / SDF scene file,
``models.scene_files.load_scene``).  Panda in the shipped "shelf" defaults
to ``SHELF_START_Q`` (hand above the table) and ``SHELF_GOAL_Q`` (hand in
the middle compartment), in "table_post" to ``POST_START_Q`` /
``POST_GOAL_Q``; any other arm or scene needs --goal (--start defaults to
the arm's reference posture).  Both postures must be within the joint
limits and --margin clear of the scene (coal), or it is a usage error.

The scene is welded into the plant (``PlantScenario(scene=...)``, a discrete
plant with a 1 ms step and contact), with the arm's collision geometry
(convex hulls), so an arm driven into a board hits it.  Side by side, from
the same start:

- PD + gravity compensation and clipped LQR (1 kHz, the catalogue's): the
  straight joint path, which runs into the shelf;
- the LTV-QP MPC (``stack.MPC``, mode "ltv", linearised about the shifted
  previous plan, --qp-backend) with one hard row per collision pair
  (``stack.Clearance(scene, margin, self_collision=True, activation)``):
  signed distance >= --margin to every obstacle and between the arm's links;
- the nonlinear MPC (``stack.NonlinearMPC``, box-iLQR, --iterations per
  solve, solving every --substeps block samples) with the same
  ``ConstraintSet``, its rows held by an augmented Lagrangian (multipliers in
  its memory, a line-search filter and repair iterations: ``stack.nmpc``).

Both MPCs use dt = --dt, horizon --horizon, Q = diag(100 on q, 1 on v),
R = 0.01 I, and track a guide: the joint path from the start to an approach
posture and on into the goal (minimum-jerk segments, peak joint speed
--guide-speed rad/s).  The approach posture has the end effector --approach m
back from its goal pose, horizontally along the hand's approach axis (the
same orientation; damped least-squares IK from the goal).  At the default
0.05 m the guide itself cuts into the upper board (coal -0.006 m): the
clearance rows bind and the MPCs leave the guide to keep the margin.  --approach 0
drops the guide: the MPCs then regulate straight to the goal, and in the
shelf they stall against the upper board (a local minimum of the
joint-space cost under the clearance rows).  Where the IK does not converge
(an approach pose out of reach) there is no guide either, and the first
printed line says so.  Measurements: docs/shelf.md.

The clearance that counts is Drake's: ``Trace.clearance``
(``systems.clearance.measure_clearance``: SceneGraph's signed distance of
every pair of the controller's collision model at every logged sample), per
pair kind, arm-scene and self; the controller's coal distances along the
same run are reported beside it.

Reached when both MPC runs end within --band rad of the goal on every joint,
keep Drake's arm-scene clearance >= --margin - --tolerance throughout, never
touch themselves (Drake's self clearance > 0) and keep |u| <= limit;
otherwise "goal missed", exit 1.  The straight-path runs are expected to
collide (Drake clearance < 0); the summary says whether they did.

Writes the LTV-QP MPC's replay (the scene drawn from the plant) to --html,
the clearance over time per pair kind against the margin to --plot, and
the metrics (per run: Drake's and coal's clearance per kind, the worst
pairs, goal error, max |u|/limit, compute per step median / p99) to --json.
"""

from __future__ import annotations

import argparse

import numpy as np

from armstack.errors import ArmstackError
from armstack.experiments import catalogue, cli
from armstack.experiments.report import add_task_arguments, finish_task, save_figure, task_outputs, torque_ok
from armstack.experiments.tasks import load_arm_or_exit, time_to_goal
from armstack.models import CollisionModel, scene_files
from armstack.stack import MPC, Clearance, ConstraintSet, NonlinearMPC
from armstack.systems import MPCController, PlantScenario, build_closed_loop, simulate

#: The plant's step (s): a discrete plant, so contact with the scene stays cheap and stable.
PLANT_STEP = 1e-3
#: Every run is logged (and its clearance measured by Drake) at 200 Hz.
LOG_PERIOD = 0.005
#: The MPCs' weights: Q = diag(100 on q, 1 on v), R = 0.01 I (as scripts/avoid.py's).
WEIGHTS = catalogue.Weights(q=100.0, v=1.0, r=0.01)
#: (start, goal) of the arms and scenes that have task postures (``models.scene_files``).
POSTURES = {("panda", "shelf"): (scene_files.SHELF_START_Q, scene_files.SHELF_GOAL_Q),
            ("panda", "table_post"): (scene_files.POST_START_Q, scene_files.POST_GOAL_Q)}
STRAIGHT = ("PD + gravity (straight path)", "clipped LQR (straight path)")
QP_LABEL = "LTV-QP MPC (hard clearance rows)"
NMPC_LABEL = "nonlinear MPC (augmented Lagrangian)"
KIND_TITLES = {"scene": "arm-scene", "self": "self"}


def postures(parser, arm, args, model) -> tuple[np.ndarray, np.ndarray]:
    """(q_start, q_goal) [nq] from the options or the task postures; usage
    errors for a missing goal, a wrong length, a posture beyond the joint
    limits or closer than --margin to collision (``model``, a ``CollisionModel``)."""
    default = POSTURES.get((args.robot, args.scene))
    if args.goal is None and default is None:
        parser.error(f"--goal: {args.robot!r} in scene {args.scene!r} has no task postures (only "
                     f"{', '.join(f'{r} in {s}' for r, s in POSTURES)} do); expected --goal Q1,...,Q{arm.nq} (rad)")
    q_start = args.start if args.start is not None else (default[0] if default else arm.reference_q)
    q_goal = args.goal if args.goal is not None else default[1]
    out = []
    for option, q in (("--start", q_start), ("--goal", q_goal)):
        q = np.asarray(q, dtype=float)
        if q.shape != (arm.nq,):
            parser.error(f"{option}: expected {arm.nq} joint positions for {arm.name}, got {len(q)}")
        outside = (q < arm.position_lower - 1e-9) | (q > arm.position_upper + 1e-9)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            parser.error(f"{option}: joint {i + 1} at {q[i]:g} rad is outside its limits "
                         f"[{arm.position_lower[i]:g}, {arm.position_upper[i]:g}]")
        d = model.distances(q)
        j = int(np.argmin(d.phi))
        if d.phi[j] < args.margin:
            parser.error(f"{option}: the posture is {d.phi[j]:.3f} m from collision ({model.pairs[j].name}); expected "
                         f"at least --margin {args.margin:g} m")
        out.append(q)
    return out[0], out[1]


def approach_posture(arm, q_goal, distance: float, *, iterations: int = 200, tol: float = 1e-8):
    """The posture with the end effector ``distance`` (m) back from its pose at
    ``q_goal``, horizontally along the hand's approach axis (its z axis; the
    axis itself when it points straight up or down), same orientation:
    damped least-squares IK from ``q_goal`` within the joint limits.

    Returns:
        q [nq], or None when the IK does not get within ``tol`` (m and rad).
    """
    import pinocchio as pin

    p_goal, R_goal = arm.frame_position(q_goal, rotation=True)
    axis = R_goal[:, 2].copy()
    horizontal = np.r_[axis[:2], 0.0]
    back = horizontal / np.linalg.norm(horizontal) if np.linalg.norm(horizontal) > 0.1 else axis
    p_target = p_goal - distance * back
    q = np.asarray(q_goal, dtype=float).copy()
    for _ in range(iterations):
        p, J, R = arm.frame_position(q, jacobian=True, rotation=True)
        e = np.r_[p_target - p, pin.log3(R_goal @ R.T)]
        if np.linalg.norm(e) < tol:
            return q
        q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e), arm.position_lower, arm.position_upper)
    return None


def guide(arm, waypoints, dt: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """(xs [M+1, nx], us [M, nu]) at ``dt``: minimum-jerk joint segments between
    the ``waypoints`` [W, nq], each as long as its largest joint move needs
    at a peak speed of ``speed`` rad/s (at least 0.3 s), at rest at every
    waypoint; us the holding torques g(q) (``arm.equilibrium``)."""
    qs = [np.asarray(waypoints[0], dtype=float)[None]]
    for qa, qb in zip(waypoints[:-1], waypoints[1:]):
        T = max(0.3, 1.875 * float(np.abs(qb - qa).max()) / speed)  # min-jerk peak speed 1.875 |dq| / T
        s = np.linspace(0.0, 1.0, max(2, int(np.ceil(T / dt))) + 1)[1:]
        qs.append(qa + (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None] * (qb - qa))
    qs = np.vstack(qs)
    vs = np.gradient(qs, dt, axis=0)
    vs[0] = vs[-1] = 0.0
    us = np.array([arm.equilibrium(q)[1] for q in qs[:-1]])
    return np.hstack([qs, vs]), us


def coal_clearance(model, xs) -> dict:
    """{kind: [T] the smallest coal distance (m) of the pairs of that kind} along xs [T, nx]
    (``model``: the ``CollisionModel``, every pair measured, none screened)."""
    phi, _, _ = model.distances_along(np.ascontiguousarray(np.asarray(xs)[:, : model.arm.nq]))
    kinds = np.asarray(model.kinds)
    return {kind: (phi[:, kinds == kind].min(axis=1) if np.any(kinds == kind) else np.full(len(xs), np.inf))
            for kind in KIND_TITLES}


def run_metrics(trace, model, name: str, q_goal, args, *, solving=None) -> dict:
    """One run's numbers: Drake's clearance per kind (the criterion), coal's, goal, torque, compute."""
    drake = trace.clearance.summary()
    coal = coal_clearance(model, trace.x)
    nq = len(q_goal)
    ms = 1e3 * np.asarray(trace.compute_time.get(name, []))
    if solving is not None and len(solving) == len(ms):
        ms = ms[solving]
    ratio = float(np.max(np.abs(trace.u_cmd) / trace.torque_limits))
    diag = trace.diagnostics.get(name)
    scene_min, self_min = drake["scene"]["min_m"], drake["self"]["min_m"]
    return {
        "drake_clearance": drake,
        "drake_min_clearance_m": {"scene": scene_min, "self": self_min},
        "coal_min_clearance_m": {kind: float(c.min()) for kind, c in coal.items()},
        "collided": bool((scene_min is not None and scene_min < 0) or (self_min is not None and self_min < 0)),
        "margin_kept": bool(scene_min is None or scene_min >= args.margin - args.tolerance),
        "final_error_rad": float(np.max(np.abs(trace.x[-1, :nq] - q_goal))),
        "time_to_goal_s": time_to_goal(trace.t, trace.x[:, :nq], q_goal, args.band),
        "max_u_over_limit": ratio,
        "torque_limits_respected": torque_ok(ratio),
        "compute_ms_median": float(np.median(ms)) if len(ms) else float("nan"),
        "compute_ms_p99": float(np.percentile(ms, 99)) if len(ms) else float("nan"),
        "samples": int(len(ms)),
        "fallbacks": int(np.nansum(diag[:, 3])) if diag is not None else None,
    }


def plot(path, runs, args, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for ax, (kind, what) in zip(axes, KIND_TITLES.items()):
        for label, tr in runs.items():
            ax.plot(tr.clearance.t, tr.clearance.of_kind(kind), label=label)
        ax.axhline(args.margin, color="k", ls="--", lw=0.8, label=f"margin {args.margin:g} m")
        ax.axhline(0.0, color="r", ls=":", lw=0.8)
        ax.set_ylabel(f"{what} clearance, Drake (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    return save_figure(path, fig, dpi=90)


def _fmt(value, spec="+.4f") -> str:
    return "-" if value is None or not np.isfinite(value) else format(value, spec)


def table(results: dict) -> list[str]:
    """The runs as a markdown table (Drake's clearance first: the number that counts)."""
    lines = ["| run | Drake arm-scene (m) | Drake self (m) | coal arm-scene (m) | coal self (m) | worst pair (Drake) | "
             "final error (rad) | time to goal (s) | max u/lim | step ms (med) | step ms (p99) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, m in results.items():
        d, c = m["drake_min_clearance_m"], m["coal_min_clearance_m"]
        lines.append(f"| {label} | {_fmt(d['scene'])} | {_fmt(d['self'])} | {_fmt(c['scene'])} | {_fmt(c['self'])} | "
                     f"{m['drake_clearance']['scene']['pair']} | {m['final_error_rad']:.4f} | "
                     f"{_fmt(m['time_to_goal_s'], '.2f')} | {m['max_u_over_limit']:.2f} | "
                     f"{_fmt(m['compute_ms_median'], '.3f')} | {_fmt(m['compute_ms_p99'], '.3f')} |")
    return lines


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "shelf", robot="panda", seed=False)
    parser.add_argument("--scene", default="shelf",
                        help=f"scene: a shipped one ({', '.join(scene_files.SCENES)}) or a .urdf / .sdf file")
    parser.add_argument("--start", type=cli.vector, default=None,
                        help="start posture, comma-separated (rad); default the task posture or the reference")
    parser.add_argument("--goal", type=cli.vector, default=None,
                        help="goal posture, comma-separated (rad); needed where there is no task posture")
    parser.add_argument("--duration", type=cli.duration(), default=4.0, help="simulated seconds")
    parser.add_argument("--margin", type=cli.length(allow_zero=True), default=0.02,
                        help="clearance margin to the scene and between links (m)")
    parser.add_argument("--activation", type=cli.length(), default=0.1,
                        help="pairs farther apart than this (m) are left out of a solve")
    parser.add_argument("--approach", type=cli.length(allow_zero=True), default=0.05,
                        help="the guide's approach posture: the end effector this far back from its goal (m); "
                             "0: no guide")
    parser.add_argument("--guide-speed", type=cli.positive_float(at_most=10.0), default=2.0,
                        help="the guide's peak joint speed (rad/s)")
    parser.add_argument("--dt", type=cli.step(), default=0.02, help="the MPCs' model step (s)")
    parser.add_argument("--horizon", type=cli.count(1, 1000), default=20, help="the MPCs' horizon (steps of --dt)")
    parser.add_argument("--iterations", type=cli.count(1, cli.MAX_ITERATIONS), default=1,
                        help="nonlinear MPC: iLQR iterations per solve")
    parser.add_argument("--substeps", type=cli.count(1, 1000), default=2,
                        help="nonlinear MPC: block samples per model step (feedback between solves)")
    parser.add_argument("--qp-backend", choices=("osqp", "dense", "auto"), default="auto",
                        help="the LTV-QP MPC's QP backend (stack.mpc)")
    parser.add_argument("--band", type=cli.length(), default=0.01, help="goal band (rad)")
    parser.add_argument("--tolerance", type=cli.length(allow_zero=True), default=0.002,
                        help="allowed shortfall of Drake's clearance below the margin (m)")
    return parser


def task(parser, args):
    """(arm, scene, ConstraintSet, CollisionModel, q_start, q_goal) of the options, or a usage error."""
    arm = load_arm_or_exit(parser, args.robot)
    try:
        scene = scene_files.load_scene(args.scene)
    except ArmstackError as exc:
        parser.error(f"--scene {args.scene!r}: {exc}")
    if args.activation < args.margin:
        parser.error(f"--activation {args.activation:g}: expected a distance >= --margin {args.margin:g} m")
    try:
        cs = ConstraintSet(arm, [Clearance(scene, margin=args.margin, self_collision=True,
                                           activation=args.activation, name="clearance")])
    except ArmstackError as exc:
        parser.error(f"--robot {args.robot!r} in --scene {args.scene!r}: {exc}")
    model = CollisionModel(arm, scene, self_collision=True)  # the Clearance rows' pairs, measured for reports
    q0, q_goal = postures(parser, arm, args, model)
    return arm, scene, cs, model, q0, q_goal


def controllers(arm, cs, q_goal, reference, args) -> dict:
    """{label: catalogue.Entry}: PD and clipped LQR to the goal, the LTV-QP MPC and the
    nonlinear MPC on ``cs`` tracking ``reference`` (or regulating to the goal)."""
    x_goal, u_goal = arm.equilibrium(q_goal)
    blocks = dict(zip(STRAIGHT, catalogue.blocks_for(arm, x_goal, names=("PD", "LQR")).values()))
    dyn = arm.discretize(args.dt)
    weights = dict(N=args.horizon, Q=WEIGHTS.Q(arm), R=WEIGHTS.R(arm), x_goal=x_goal, u_goal=u_goal, constraints=cs)
    qp = MPC(dyn, mode="ltv", linearize_about="previous", backend=args.qp_backend, **weights)
    blocks[QP_LABEL] = catalogue.Entry(MPCController(qp, name="ltv_qp", reference=reference), None)
    nmpc = NonlinearMPC(dyn, iterations=args.iterations, substeps=args.substeps, **weights)
    blocks[NMPC_LABEL] = catalogue.Entry(
        MPCController(nmpc, period=args.dt / args.substeps, name="nmpc", reference=reference), None)
    return blocks


def report(arm, scene, cs, model, q0, q_goal, q_approach, reference, results, args, outputs, qp_backend):
    """(summary, printed lines, {MPC label: reached}) of the runs' ``results``."""
    straight = np.array([np.r_[q0 + s * (q_goal - q0), np.zeros(arm.nv)] for s in np.linspace(0, 1, 201)])
    straight_min = {k: float(v.min()) for k, v in coal_clearance(model, straight).items()}
    guide_min = None if reference is None else {k: float(v.min()) for k, v in coal_clearance(model, reference[0]).items()}
    summary = {"task": "shelf", "robot": arm.name, "scene": scene.name, "obstacles": len(scene),
               "q_start": q0, "q_goal": q_goal, "q_approach": q_approach,
               "approach_m": args.approach if q_approach is not None else None,
               "margin_m": args.margin, "tolerance_m": args.tolerance, "plant_time_step_s": PLANT_STEP,
               "collision_pairs": {kind: int(np.sum(cs.collision_kinds == kind)) for kind in KIND_TITLES},
               "constraint_rows": cs.m, "straight_path_coal_min_clearance_m": straight_min,
               "guide_coal_min_clearance_m": guide_min,
               "guide_duration_s": None if reference is None else len(reference[1]) * args.dt,
               "mpc": {"dt": args.dt, "horizon": args.horizon, "weights": WEIGHTS.__dict__,
                       "activation_m": args.activation, "qp_backend": qp_backend,
                       "nmpc_iterations": args.iterations, "nmpc_substeps": args.substeps},
               "runs": results, "outputs": outputs,
               "straight_paths_collided": all(results[label]["collided"] for label in STRAIGHT)}
    guide_text = ("; no guide (the MPCs regulate to the goal)" if reference is None else
                  f"; guide via the approach posture {args.approach:g} m back ({summary['guide_duration_s']:.2f} s, "
                  f"coal clearance {guide_min['scene']:+.3f} m)")
    if args.approach > 0 and q_approach is None:
        guide_text = f"; no approach posture {args.approach:g} m back (IK failed): no guide"
    lines = [f"{arm.name} in {scene.name!r} ({len(scene)} obstacles; {summary['collision_pairs']['scene']} "
             f"arm-scene and {summary['collision_pairs']['self']} self pairs): the straight joint path's coal "
             f"clearance is {straight_min['scene']:+.3f} m; margin {args.margin:g} m, MPC dt {args.dt:g} s, "
             f"N = {args.horizon}, QP backend {qp_backend}{guide_text}", *table(results)]
    for label in (QP_LABEL, NMPC_LABEL):
        m = results[label]
        if not m["margin_kept"]:
            why = " (its clearance rows are penalties, not constraints)" if label == NMPC_LABEL else ""
            lines.append(f"{label}: Drake's arm-scene clearance {m['drake_min_clearance_m']['scene']:+.4f} m is "
                         f"below the margin {args.margin:g} - {args.tolerance:g} m{why}")
    for label in STRAIGHT:
        if not results[label]["collided"]:
            lines.append(f"{label}: did not collide (Drake clearance "
                         f"{results[label]['drake_min_clearance_m']['scene']:+.4f} m)")
    ok = {}
    for label in (QP_LABEL, NMPC_LABEL):
        m = results[label]
        self_min = m["drake_min_clearance_m"]["self"]
        ok[label] = bool(m["final_error_rad"] < args.band and m["margin_kept"] and (self_min is None or self_min > 0)
                         and m["torque_limits_respected"])
    summary["mpc_reached"] = ok
    return summary, lines, ok


def main(argv=None) -> dict:
    parser = make_parser()
    args = parser.parse_args(argv)
    arm, scene, cs, model, q0, q_goal = task(parser, args)
    outputs = task_outputs(parser, args)

    q_approach = approach_posture(arm, q_goal, args.approach) if args.approach > 0 else None
    reference = None if q_approach is None else guide(arm, np.array([q0, q_approach, q_goal]), args.dt,
                                                      args.guide_speed)
    blocks = controllers(arm, cs, q_goal, reference, args)
    scenario = PlantScenario(scene=scene, time_step=PLANT_STEP)
    x0 = np.r_[q0, np.zeros(arm.nv)]
    runs, results = {}, {}
    for label, (block, ref) in blocks.items():
        record = label == QP_LABEL and "html" in outputs
        meshcat = None
        if record:
            from armstack.systems import frame_camera, make_meshcat

            meshcat = make_meshcat()
            frame_camera(meshcat, arm)
        loop = build_closed_loop(arm, block, reference=ref, scenario=scenario, meshcat=meshcat,
                                 log_period=LOG_PERIOD)
        runs[label] = trace = simulate(loop, x0=x0, duration=args.duration, html=outputs["html"] if record else None)
        name = block.get_name()
        solving = trace.diagnostics[name][:, 1] > 0 if label == NMPC_LABEL else None  # samples that ran iLQR
        results[label] = run_metrics(trace, model, name, q_goal, args, solving=solving)

    summary, lines, ok = report(arm, scene, cs, model, q0, q_goal, q_approach, reference, results, args, outputs,
                                blocks[QP_LABEL].block.mpc.backend)
    criterion = (f"both MPC runs: final joint error < {args.band:g} rad, Drake's arm-scene clearance >= "
                 f"{args.margin:g} - {args.tolerance:g} m and self clearance > 0 throughout, |u| <= limit")
    title = f"{arm.name} into {scene.name!r}: Drake clearance per pair kind"
    return finish_task(outputs, summary, reached=all(ok.values()), criterion=criterion, lines=lines,
                       plot=lambda path: plot(path, runs, args, title))


if __name__ == "__main__":
    main()
