"""Reach a goal on the Drake plant.

Default (--planner none --controller pd): joint-space reach with joint-level PD + gravity
compensation.  The goal is the arm's reference posture moved by a seeded
offset on every joint (--offset rad at most); the PD block (1 kHz, zero-order
hold) sees it as a step in its desired state, so large offsets saturate the
torques at the arm's limits.

--controller mpc (with --planner none): a fast joint-space reach (--offset rad, goal weight high)
where unconstrained LQR would command several times the torque limits: the
torque-limited MPC (100 Hz, hard bounds; the QP backend by --mpc-backend) and clipped LQR run side by
side from the same start; the JSON and plot compare them.

--planner ilqr: end-effector reach.  iLQR plans a --duration-long motion of
the end effector to its start position plus --ee-offset (m) within the torque
limits (costs as in problems/ur5_reach.json), and a 100 Hz tracking
block executes it with TVLQR feedback along the plan; --controller is then
not used (giving --controller mpc with it is refused).

Reached when the final joint error is below --band (PD; MPC run of
--controller mpc) or the end effector ends within 5 mm of its target
(--planner ilqr), with |u| <= limit throughout; otherwise the last line says
"goal missed" and the exit status is 1.

Writes the replay to --html, the plot (q vs reference, torques vs limits) to
--plot and the metrics to --json.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from armstack.experiments import catalogue, cli
from armstack.experiments.report import add_task_arguments, finish_task, plot_runs, task_outputs, torque_ok
from armstack.experiments.tasks import load_arm_or_exit, run_loop, trace_metrics, with_plan_reference
from armstack.stack import reach_problem, solve_ilqr
from armstack.systems import MPCController

DT = 0.01  # s: step of the MPC and of the iLQR plan (100 Hz)
EE_TOL = 5e-3  # m: end-effector goal tolerance of --planner ilqr


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "reach")
    parser.add_argument("--duration", type=cli.duration(), default=3.0, help="simulated seconds")
    parser.add_argument("--offset", type=cli.length(allow_zero=True), default=0.5,
                        help="largest joint offset of the goal (rad)")
    parser.add_argument("--omega", type=cli.positive_float(at_most=cli.MAX_RATE), default=15.0, help="PD bandwidth (rad/s)")
    parser.add_argument("--zeta", type=cli.positive_float(at_most=100.0), default=1.0, help="PD damping ratio")
    parser.add_argument("--period", type=cli.step(), default=0.001, help="controller period (s)")
    parser.add_argument("--band", type=cli.length(), default=0.01, help="settling band (rad)")
    parser.add_argument("--planner", choices=("none", "ilqr"), default="none",
                        help="none: joint-space reach by --controller; ilqr: plan an end-effector reach "
                             "and track it with TVLQR")
    parser.add_argument("--controller", choices=("pd", "mpc"), default="pd",
                        help="with --planner none: pd, joint-space PD + gravity; mpc, MPC vs clipped LQR")
    parser.add_argument("--horizon", type=cli.count(1, 1000), default=20, help=f"mpc: horizon (steps of {DT:g} s)")
    parser.add_argument("--mpc-backend", choices=("osqp", "dense", "auto"), default="auto",
                        help="mpc: QP backend (osqp: sparse OSQP; dense: condensed QP on DAQP; auto: by size)")
    parser.add_argument("--ee-offset", type=cli.finite_float(at_most=cli.MAX_LENGTH), nargs=3, default=(-0.2, 0.2, 0.2),
                        help="ilqr: end-effector goal relative to its start (m)")
    args = parser.parse_args(argv)
    if args.planner == "ilqr" and args.controller != "pd":
        parser.error(f"--planner ilqr tracks its plan with TVLQR; --controller {args.controller!r} "
                     "applies only with --planner none")
    arm = load_arm_or_exit(parser, args.robot)
    outputs = task_outputs(parser, args, variant="ilqr" if args.planner == "ilqr" else args.controller)

    if args.planner == "ilqr":
        return ilqr_reach(arm, args, outputs)
    if args.controller == "mpc":
        return mpc_reach(arm, args, outputs)
    rng = np.random.default_rng(args.seed)
    q0 = arm.reference_q.copy()
    q_goal = q0 + args.offset * rng.uniform(-1, 1, arm.nq)
    q_goal = np.clip(q_goal, arm.position_lower, arm.position_upper)
    x0 = np.concatenate((q0, np.zeros(arm.nv)))
    x_goal = np.concatenate((q_goal, np.zeros(arm.nv)))
    pd = catalogue.pid_block(arm, q_goal, omega=args.omega, zeta=args.zeta, period=args.period)
    trace, _ = run_loop(arm, pd, x0=x0, reference=x_goal, duration=args.duration, html=outputs.get("html"),
                        goal=arm.frame_position(q_goal))
    m = trace_metrics(trace, arm, band=args.band, q0=q0)
    summary = {
        "task": "reach",
        "controller": "PD + gravity compensation",
        "robot": arm.name,
        "seed": args.seed,
        "q0": q0,
        "q_goal": q_goal,
        "controller_period_s": args.period,
        "gains": {"kp": pd.pid.kp, "kd": pd.pid.kd},
        "metrics": m,
        "outputs": outputs,
    }
    title = f"{arm.name}: joint-space reach (PD block at {1 / args.period:g} Hz on the Drake plant)"
    reached = m["final_error_rad"] < args.band and torque_ok(m["max_u_over_limit"])
    criterion = f"final joint error < {args.band:g} rad (--band), |u| <= limit throughout"
    line = (f"{arm.name} reach: settling time {m['settling_time_s']:.3f} s (band {args.band} rad), "
            f"overshoot {m['overshoot_percent']:.1f} %, final error {m['final_error_rad']:.2e} rad, "
            f"max |u|/limit {m['max_u_over_limit']:.2f}, saturated {100 * m['saturated_fraction']:.1f} %")
    return finish_task(outputs, summary, reached=reached, criterion=criterion, lines=[line], plot=lambda path: plot_runs(
        path, {"PD + g(q) reach": trace}, joint_names=arm.joint_names, title=title))


def mpc_reach(arm, args, outputs) -> dict:
    """MPC vs clipped LQR on the same fast joint-space reach."""
    rng = np.random.default_rng(args.seed)
    q0 = arm.reference_q.copy()
    q_goal = np.clip(q0 + args.offset * rng.uniform(-1, 1, arm.nq), arm.position_lower, arm.position_upper)
    x0 = np.r_[q0, np.zeros(arm.nv)]
    x_goal, _ = arm.equilibrium(q_goal)
    tuning = replace(catalogue.ARM, lqr_dt=DT, mpc_dt=DT, mpc_horizon=args.horizon,  # both at 100 Hz
                     mpc_backend=args.mpc_backend)
    mpc, lqr = (e.block for e in catalogue.blocks_for(arm, x_goal, tuning, names=("MPC", "LQR")).values())
    unclipped = float(np.max(np.abs(lqr.stabiliser.control(x0, clip=False)) / lqr.stabiliser.u_upper))
    blocks = {"MPC (hard torque bounds)": mpc, "clipped LQR": lqr}
    runs, results = {}, {}
    for label, block in blocks.items():
        trace, _ = run_loop(arm, block, x0=x0, duration=args.duration,
                            html=outputs.get("html") if label.startswith("MPC") else None,
                            goal=arm.frame_position(q_goal))
        trace = replace(trace, x_ref=np.tile(x_goal, (len(trace.t), 1)))
        runs[label] = trace
        results[label] = trace_metrics(trace, arm, band=args.band, q0=q0)
        if isinstance(block, MPCController):  # its diagnostics, one row per sample
            diag = dict(zip(MPCController.DIAGNOSTICS, trace.diagnostics[block.get_name()].T))
            solve_ms = 1e3 * diag["solve_time_s"]
            results[label].update(
                osqp_solve_ms_median=float(np.median(solve_ms)), osqp_solve_ms_p99=float(np.percentile(solve_ms, 99)),
                fallback_steps=int(np.sum(diag["fallback"])),
                bound_active_fraction=float(np.mean(diag["bound_active"])))
    summary = {"task": "reach", "controller": "mpc vs clipped lqr", "robot": arm.name, "seed": args.seed,
               "q0": q0, "q_goal": q_goal, "horizon": args.horizon, "dt": DT, "mpc_backend": mpc.mpc.backend,
               "unclipped_lqr_max_u_over_limit_at_start": unclipped, "runs": results, "outputs": outputs}
    lines = [f"{arm.name}: unconstrained LQR would command {unclipped:.1f}x the torque limit at the start"]
    lines += [f"{label:32s} settling {m['settling_time_s']:.3f} s, overshoot {m['overshoot_percent']:.1f} %, "
              f"final error {m['final_error_rad']:.1e} rad, max |u|/limit {m['max_u_over_limit']:.2f}"
              for label, m in results.items()]
    title = f"{arm.name}: fast reach, torque-limited MPC vs clipped LQR\n(100 Hz, Drake plant)"
    m = results["MPC (hard torque bounds)"]
    reached = m["final_error_rad"] < args.band and torque_ok(m["max_u_over_limit"])
    criterion = f"MPC run: final joint error < {args.band:g} rad (--band), |u| <= limit throughout"
    return finish_task(outputs, summary, reached=reached, criterion=criterion, lines=lines, plot=lambda path: plot_runs(
        path, runs, joint_names=arm.joint_names, title=title))


def ilqr_reach(arm, args, outputs) -> dict:
    """Plan an end-effector reach with iLQR, track it with TVLQR on the plant."""
    q0 = arm.reference_q.copy()
    p_start = arm.frame_position(q0)
    target = p_start + np.asarray(args.ee_offset)
    dyn = arm.discretize(DT)
    dt = dyn.dt
    N = max(10, int(round(args.duration / dt)))
    problem = reach_problem(dyn, target, q0=q0, N=N)
    plan = solve_ilqr(problem)
    tracker = catalogue.tvlqr_tracker(dyn, plan.xs, plan.us, catalogue.Weights(q=1e3, v=10.0, r=1e-2))
    hold = 0.5
    trace, _ = run_loop(arm, tracker, x0=problem.x0, duration=N * dt + hold, html=outputs.get("html"),
                        goal=target)
    p_final = arm.frame_position(trace.x[-1, : arm.nq])
    trace = with_plan_reference(trace, plan.xs, dt)  # the plan as the reference of plot and metrics
    m = trace_metrics(trace, arm, band=args.band, q0=q0)
    summary = {
        "task": "reach",
        "planner": "ilqr",
        "robot": arm.name,
        "ee_frame": arm.ee_frame,
        "ee_start_m": p_start,
        "ee_target_m": target,
        "plan": {"converged": plan.converged, "reason": plan.reason, "iterations": plan.iterations,
                 "cost": plan.cost, "wall_time_s": plan.wall_time_s, "goal_error_m": problem.goal_error(plan.xs),
                 "max_u_over_limit": problem.max_u_over_limit(plan.us)},
        "ee_error_on_plant_m": float(np.linalg.norm(p_final - target)),
        "final_speed_rad_s": float(np.max(np.abs(trace.x[-1, arm.nq :]))),
        "max_u_over_limit": m["max_u_over_limit"],
        "tracking_rms_rad": float(np.sqrt(np.mean((trace.x[:, : arm.nq] - trace.x_ref[:, : arm.nq]) ** 2))),
        "metrics": m,
        "outputs": outputs,
    }
    line = (f"{arm.name} iLQR reach: solver {'converged' if plan.converged else 'did NOT converge'} in "
            f"{plan.iterations} iterations ({plan.wall_time_s:.2f} s); end-effector error on the plant "
            f"{1e3 * summary['ee_error_on_plant_m']:.1f} mm, max |u|/limit {m['max_u_over_limit']:.2f}")
    title = f"{arm.name}: end-effector reach,\niLQR plan + TVLQR tracking on the Drake plant"
    reached = summary["ee_error_on_plant_m"] < EE_TOL and torque_ok(m["max_u_over_limit"])
    criterion = f"end effector within {1e3 * EE_TOL:g} mm of its target at the end, |u| <= limit throughout"
    return finish_task(outputs, summary, reached=reached, criterion=criterion, lines=[line], plot=lambda path: plot_runs(
        path, {"iLQR plan tracked by TVLQR": trace}, joint_names=arm.joint_names, title=title))


if __name__ == "__main__":
    main()
