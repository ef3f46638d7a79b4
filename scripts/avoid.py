"""Reach a goal past a sphere obstacle while staying above a table, on the Drake plant.

The arm (UR5 by default, --robot panda) starts at its reference posture and
reaches the goal posture q_goal = q0 + --turn rad on its first (base) joint:
its end effector sweeps an arc around the base.  A sphere (--radius m) sits
on that arc, centred where the end effector is halfway (joint 1 at q0 +
--turn / 2), so the straight joint-space path runs through it.  A table
plane lies --table-gap m below the end effector's start height; the end
effector and the origins of the last two joints must stay --table-margin m
above it.  Constraints (``stack.constraints``): clearance >= --margin from the
sphere for points along every link (``arm_points``: 3 per link), the
table's half-space, and the URDF's joint velocity limits.

Side by side, from the same start, on the same plant:

- PD + gravity compensation (1 kHz) and clipped LQR (1 kHz): the straight
  path; their clearance goes negative when they pass through the sphere;
- nonlinear MPC (``stack.nmpc.NonlinearMPC`` in the ``MPCController`` block):
  box-iLQR on the full dynamics, --iterations per solve, dt = --dt, horizon
  --horizon, solving every --substeps block samples and using the plan's
  feedback gains in between, the constraints as penalties;
- LTV-QP MPC with the constraints as QP rows (``stack.mpc.MPC(...,
  constraints=)``): the same weights, dt and horizon, LTV about the shifted
  previous plan, the clearance, table and velocity rows hard and linearised
  along that plan (the first step about the start held), solving at every
  model step (--dt) on --qp-backend (default "auto": the dense QP here).

Per run: minimum clearance (m; the signed distance of the arm's points to
the sphere, negative inside), worst violation of any constraint (m or
rad/s), time to goal (the first time after which every joint stays within
--band of q_goal), max |u|/limit, and compute per step (median, p99, ms; the
nonlinear MPC's over its solving samples), and for the MPC blocks the
samples that fell back (clipped LQR: an infeasible or unsolved QP).

Reached when the nonlinear MPC run ends within --band of the goal, keeps the
clearance >= --margin - --tolerance and the table >= its margin -
--tolerance throughout, with |u| <= limit; otherwise "goal missed", exit 1.

Writes the nonlinear MPC's replay (obstacle and table drawn) to --html, the
plot (clearance over time against the margin, table distance) to --plot and
the metrics to --json.
"""

from __future__ import annotations

import argparse

import numpy as np

from armstack.experiments import catalogue, cli
from armstack.experiments.report import add_task_arguments, finish_task, save_figure, task_outputs, torque_ok
from armstack.experiments.tasks import load_arm_or_exit, time_to_goal
from armstack.stack import MPC, ConstraintSet, HalfSpace, NonlinearMPC, Sphere, SphereClearance, VelocityBounds
from armstack.systems import MPCController, build_closed_loop, simulate

LOG_PERIOD = 0.002  # s: every run is logged at 500 Hz, so clearances compare sample for sample
#: The nonlinear MPC's weights: Q = diag(100 on q, 1 on v), R = 0.01 I (gentler than the
#: catalogue's MOTION, whose R = 1e-3 asks for torques far beyond the limits).
NMPC_WEIGHTS = catalogue.Weights(q=100.0, v=1.0, r=0.01)


def scene(arm, args):
    """(q0, q_goal, sphere, table height (m), constraint descriptions)."""
    q0 = arm.reference_q.copy()
    turn = np.zeros(arm.nq)
    turn[0] = args.turn
    q_goal = np.clip(q0 + turn, arm.position_lower, arm.position_upper)
    center = arm.frame_position(0.5 * (q0 + q_goal))
    sphere = Sphere(tuple(center), args.radius, "obstacle")
    table_z = float(arm.frame_position(q0)[2]) - args.table_gap
    table_points = (arm.ee_frame, arm.joint_names[-1], arm.joint_names[-2])
    constraints = [
        SphereClearance([sphere], margin=args.margin, name="clearance"),
        HalfSpace((0.0, 0.0, -1.0), -(table_z + args.table_margin), points=table_points, name="table"),
        VelocityBounds(name="velocity"),
    ]
    return q0, q_goal, sphere, table_z, constraints


def draw_scene(meshcat, sphere, table_z, arm) -> None:
    """The obstacle (translucent red sphere) and the table top (a thin grey box
    under the arc the end effector sweeps) in the Meshcat scene, so the replay shows them
    (and frames them: ``add_scene_points``)."""
    from pydrake.geometry import Box, Rgba
    from pydrake.geometry import Sphere as DrakeSphere
    from pydrake.math import RigidTransform

    from armstack.systems import add_scene_points

    meshcat.SetObject("/scene/obstacle", DrakeSphere(sphere.radius), Rgba(0.85, 0.15, 0.1, 0.6))
    meshcat.SetTransform("/scene/obstacle", RigidTransform(np.asarray(sphere.center, dtype=float)))
    c = np.asarray(sphere.center, dtype=float)
    size = 2.0 * max(0.3, float(np.linalg.norm(c[:2])))
    meshcat.SetObject("/scene/table", Box(size, size, 0.02), Rgba(0.6, 0.6, 0.6, 0.5))
    meshcat.SetTransform("/scene/table", RigidTransform([c[0], c[1], table_z - 0.01]))
    corners = np.array([[sx, sy, 0.0] for sx in (-1, 1) for sy in (-1, 1)]) * (size / 2)
    add_scene_points(meshcat, np.vstack([c + sphere.radius * np.vstack([np.eye(3), -np.eye(3)]),
                                         corners + [c[0], c[1], table_z]]))


def run_metrics(trace, cs, name, q_goal, args, *, solving=None) -> dict:
    g = cs.evaluate(trace.x)
    kinds = {kind: np.flatnonzero(np.isin(cs.group, [i for i, k in enumerate(cs.kinds) if k == kind]))
             for kind in set(cs.kinds)}
    worst = {kind: float(g[:, rows].max()) for kind, rows in kinds.items()}
    clearance = cs.clearance(trace.x)
    ms = 1e3 * np.asarray(trace.compute_time.get(name, []))
    if solving is not None and len(solving) == len(ms):
        ms = ms[solving]
    nq = len(q_goal)
    ratio = float(np.max(np.abs(trace.u_cmd) / trace.torque_limits))
    diag = trace.diagnostics.get(name)
    return {
        "min_clearance_m": float(clearance.min()),
        "clearance_margin_m": args.margin,
        "worst_violation": float(g.max()),
        "worst_violation_by_kind": worst,
        "time_to_goal_s": time_to_goal(trace.t, trace.x[:, :nq], q_goal, args.band),
        "final_error_rad": float(np.max(np.abs(trace.x[-1, :nq] - q_goal))),
        "max_u_over_limit": ratio,
        "torque_limits_respected": torque_ok(ratio),
        "compute_ms_median": float(np.median(ms)) if len(ms) else float("nan"),
        "compute_ms_p99": float(np.percentile(ms, 99)) if len(ms) else float("nan"),
        "samples": int(len(ms)),
        "fallbacks": int(np.nansum(diag[:, 3])) if diag is not None else None,
    }


def plot(path, runs, cs, table_z, args, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_c, ax_t) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    table_rows = np.flatnonzero(np.isin(cs.group, [i for i, k in enumerate(cs.kinds) if k == "half_space"]))
    for label, tr in runs.items():
        ax_c.plot(tr.t, cs.clearance(tr.x), label=label)
        # the table rows are g = (table_z + table_margin) - z: height above the table is table_margin - g
        ax_t.plot(tr.t, args.table_margin - cs.evaluate(tr.x)[:, table_rows].max(axis=1), label=label)
    for ax, margin in ((ax_c, args.margin), (ax_t, args.table_margin)):
        ax.axhline(margin, color="k", ls="--", lw=0.8, label="margin")
        ax.axhline(0.0, color="r", ls=":", lw=0.8)
        ax.grid(alpha=0.3)
    ax_c.set_ylabel("clearance to the sphere (m)")
    ax_t.set_ylabel("lowest tool point above the table (m)")
    ax_t.set_xlabel("t (s)")
    ax_c.legend(fontsize=8, loc="best")
    ax_c.set_title(title)
    fig.tight_layout()
    return save_figure(path, fig, dpi=90)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "avoid")
    parser.add_argument("--duration", type=cli.duration(), default=3.0, help="simulated seconds")
    parser.add_argument("--turn", type=cli.finite_float(at_most=2 * np.pi), default=1.2, help="goal: joint 1 turned by this (rad)")
    parser.add_argument("--radius", type=cli.length(), default=0.08, help="sphere radius (m)")
    parser.add_argument("--margin", type=cli.length(allow_zero=True), default=0.05, help="clearance margin (m)")
    parser.add_argument("--table-gap", type=cli.length(), default=0.1,
                        help="table this far below the end effector's start (m)")
    parser.add_argument("--table-margin", type=cli.length(allow_zero=True), default=0.02,
                        help="tool points stay this far above the table (m)")
    parser.add_argument("--dt", type=cli.step(), default=0.02, help="nonlinear MPC model step (s)")
    parser.add_argument("--horizon", type=cli.count(1, 1000), default=25, help="nonlinear MPC horizon (steps of --dt)")
    parser.add_argument("--iterations", type=cli.count(1, cli.MAX_ITERATIONS), default=1, help="iLQR iterations per solve")
    parser.add_argument("--substeps", type=cli.count(1, 1000), default=2,
                        help="block samples per model step (feedback between solves)")
    parser.add_argument("--qp-backend", choices=("osqp", "dense", "auto"), default="auto",
                        help="the LTV-QP MPC's QP backend (stack.mpc)")
    parser.add_argument("--band", type=cli.length(), default=0.01, help="goal band (rad)")
    parser.add_argument("--tolerance", type=cli.length(allow_zero=True), default=0.005,
                        help="allowed shortfall of clearance and table margins on the plant (m)")
    args = parser.parse_args(argv)
    arm = load_arm_or_exit(parser, args.robot)
    outputs = task_outputs(parser, args)

    q0, q_goal, sphere, table_z, constraints = scene(arm, args)
    cs = ConstraintSet(arm, constraints)
    x0 = np.r_[q0, np.zeros(arm.nv)]
    x_goal, u_goal = arm.equilibrium(q_goal)
    straight = np.array([np.r_[q0 + s * (q_goal - q0), np.zeros(arm.nv)] for s in np.linspace(0, 1, 201)])

    blocks = {label: entry for label, entry in zip(
        ("PD + gravity (straight path)", "clipped LQR (straight path)"),
        catalogue.blocks_for(arm, x_goal, names=("PD", "LQR")).values())}
    dyn = arm.discretize(args.dt)
    nmpc = NonlinearMPC(dyn, N=args.horizon, Q=NMPC_WEIGHTS.Q(arm), R=NMPC_WEIGHTS.R(arm), x_goal=x_goal,
                        u_goal=u_goal, constraints=cs, iterations=args.iterations, substeps=args.substeps)
    nmpc_label = f"nonlinear MPC (iLQR, {args.iterations} it/solve)"
    blocks[nmpc_label] = catalogue.Entry(MPCController(nmpc, period=args.dt / args.substeps, name="nmpc"), None)
    qp_label = "LTV-QP MPC with constraint rows"
    qp = MPC(dyn, N=args.horizon, Q=NMPC_WEIGHTS.Q(arm), R=NMPC_WEIGHTS.R(arm), x_goal=x_goal, u_goal=u_goal,
             mode="ltv", linearize_about="previous", constraints=cs, backend=args.qp_backend)
    blocks[qp_label] = catalogue.Entry(MPCController(qp, name="ltv_qp"), None)

    runs, results = {}, {}
    for label, (block, reference) in blocks.items():
        meshcat = None
        record = label == nmpc_label and "html" in outputs
        if record:
            from armstack.systems import frame_camera, make_meshcat

            meshcat = make_meshcat()
            frame_camera(meshcat, arm)
            draw_scene(meshcat, sphere, table_z, arm)
        loop = build_closed_loop(arm, block, reference=reference, meshcat=meshcat, log_period=LOG_PERIOD)
        trace = simulate(loop, x0=x0, duration=args.duration, html=outputs["html"] if record else None)
        runs[label] = trace
        solving = None
        name = block.get_name()
        if name in trace.diagnostics and label != qp_label:
            solving = trace.diagnostics[name][:, 1] > 0  # samples that ran iLQR iterations (the QP solves at every one)
        results[label] = run_metrics(trace, cs, name, q_goal, args, solving=solving)

    summary = {"task": "avoid", "robot": arm.name, "q0": q0, "q_goal": q_goal,
               "sphere": {"center_m": sphere.center, "radius_m": sphere.radius}, "table_z_m": table_z,
               "margins_m": {"clearance": args.margin, "table": args.table_margin},
               "straight_path_min_clearance_m": float(cs.clearance(straight).min()),
               "constraint_rows": cs.m, "arm_points": len(cs.point_labels),
               "nmpc": {"dt": args.dt, "horizon": args.horizon, "iterations": args.iterations,
                        "substeps": args.substeps, "weights": NMPC_WEIGHTS.__dict__},
               "ltv_qp": {"dt": args.dt, "horizon": args.horizon, "backend": qp.backend,
                          "rows": cs.m * args.horizon},
               "runs": results, "outputs": outputs}
    lines = [f"{arm.name}: sphere r = {sphere.radius:g} m at {np.round(sphere.center, 3).tolist()}, table at "
             f"z = {table_z:.3f} m; the straight joint path's clearance is "
             f"{summary['straight_path_min_clearance_m']:+.3f} m (margin {args.margin:g} m)"]
    for label, m in results.items():
        w = m["worst_violation_by_kind"]
        lines.append(f"{label:36s} min clearance {m['min_clearance_m']:+.3f} m, worst violation: clearance "
                     f"{w['clearance']:+.3f} m, table {w['half_space']:+.3f} m, velocity {w['velocity']:+.2f} rad/s; "
                     f"time to goal {m['time_to_goal_s']:.2f} s, max |u|/limit "
                     f"{m['max_u_over_limit']:.2f}, compute {m['compute_ms_median']:.3f} ms median / "
                     f"{m['compute_ms_p99']:.3f} ms p99"
                     + (f", {m['fallbacks']} fallbacks" if m["fallbacks"] is not None else ""))
    m = results[nmpc_label]
    table_ok = m["worst_violation_by_kind"]["half_space"] <= args.tolerance
    reached = bool(m["final_error_rad"] < args.band and m["min_clearance_m"] >= args.margin - args.tolerance
                   and table_ok and m["torque_limits_respected"])
    criterion = (f"nonlinear MPC run: final joint error < {args.band:g} rad, clearance >= {args.margin:g} - "
                 f"{args.tolerance:g} m and table margin kept within {args.tolerance:g} m throughout, "
                 "|u| <= limit")
    title = f"{arm.name}: reach past a sphere above a table (Drake plant)"
    return finish_task(outputs, summary, reached=reached, criterion=criterion, lines=lines,
                       plot=lambda path: plot(path, runs, cs, table_z, args, title))


if __name__ == "__main__":
    main()
