"""The layered stack of the seed's closing section, as one Drake diagram:

    iLQR (plans once) -> MPC (100 Hz, tracks the plan, outputs a desired state
    and a feedforward torque) -> joint PD (1 kHz, closes the loop) -> plant

The PD's desired state is the MPC's predicted state at the current time
(the first two knots of its last prediction, interpolated over the sample:
``MPCController``), its feedforward the MPC's torque, held over the sample.
The task is an end-effector reach (default UR5, --ee-offset from the start).
The same plan is also run with the MPC driving the plant directly, for
comparison.  Writes the layered run's replay to --html, a plot to --plot and
metrics (end-effector error, tracking error, torque use, torque ripple,
compute time per step of each layer, the QP solver's iterations per MPC step) to --json.

The MPCs' QP backend is --mpc-backend (default "auto": the dense QP at this
size).  On OSQP (--mpc-backend osqp) both MPCs run at a fixed step size rho
(``TRACKER_OSQP``) and the report compares their OSQP iterations.  With OSQP's
adaptive rho, carried from step to step (``--adaptive-rho``), the layered
MPC needs more iterations than the MPC alone (median 175 vs 100 on the
default reach): the measured state at each sample lies farther from the
MPC's prediction (1.4x, median), and on such warm starts rho drifts to
~2e-3 (8e-3 alone), and OSQP adapts it again only when its estimate is off
by 5x.  (With the PD chasing a setpoint held one sample ahead the state lay
~15x farther off, rho drifted to ~1.3e-3 and a step took 400-600 iterations.)
"""

from __future__ import annotations

import argparse

import numpy as np

from armstack.experiments import catalogue, cli
from armstack.experiments.report import add_task_arguments, finish_task, plot_runs, task_outputs
from armstack.experiments.tasks import load_arm_or_exit, with_plan_reference
from armstack.stack import PID, gains_for_bandwidth, reach_problem, solve_ilqr
from armstack.systems import PIDController, build_closed_loop, simulate

# OSQP's step size for both MPCs: where its own adaptation settles on the
# first steps of a run (6e-3 to 8e-3 for these weights on UR5, Panda and
# Kinova), held fixed.
TRACKER_OSQP = {"rho": 6e-3, "adaptive_rho": False}
LOG_PERIOD = 0.001  # s: the PD's period, so the logs see every torque it applies


def torque_ripple(u, limits, window: int) -> float:
    """RMS of the torque's deviation from its moving mean over ``window``
    samples (one MPC period), relative to the limits: the torque that varies
    faster than the MPC's rate.

    Args:
        u: [T, nu] torques (N·m) at a fixed logging step.
        limits: [nu] torque limits (N·m).
        window: samples in one MPC period (>= 1).
    """
    kernel = np.ones(window) / window
    mean = np.column_stack([np.convolve(u[:, j], kernel, mode="valid") for j in range(u.shape[1])])
    centre = u[window // 2 : window // 2 + len(mean)]
    return float(np.sqrt(np.mean(((centre - mean) / limits) ** 2)))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "layered")
    parser.add_argument("--ee-offset", type=cli.finite_float(at_most=cli.MAX_LENGTH), nargs=3, default=(-0.2, 0.2, 0.2),
                        help="goal offset (m)")
    parser.add_argument("--duration", type=cli.duration(), default=1.0, help="plan duration (s)")
    parser.add_argument("--hold", type=cli.duration(allow_zero=True), default=0.5,
                        help="seconds simulated after the plan")
    parser.add_argument("--horizon", type=cli.count(1, 1000), default=20, help="MPC horizon (steps of 0.01 s)")
    parser.add_argument("--pd-omega", type=cli.positive_float(at_most=cli.MAX_RATE), default=40.0,
                        help="inner PD bandwidth (rad/s)")
    parser.add_argument("--adaptive-rho", action="store_true",
                        help="OSQP's adaptive rho, carried from step to step (the MPC's default), "
                             "instead of TRACKER_OSQP's fixed rho")
    parser.add_argument("--mpc-backend", choices=("osqp", "dense", "auto"), default="auto",
                        help="the MPCs' QP backend (osqp: sparse OSQP; dense: condensed QP on DAQP; auto: by size)")
    args = parser.parse_args(argv)
    arm = load_arm_or_exit(parser, args.robot)
    outputs = task_outputs(parser, args, variant="ilqr_mpc_pd")
    target = arm.frame_position(arm.reference_q) + np.asarray(args.ee_offset)
    dyn = arm.discretize(0.01)
    dt = dyn.dt
    problem = reach_problem(dyn, target, N=max(10, int(round(args.duration / dt))))
    plan = solve_ilqr(problem)

    def mpc_block():  # one block per diagram
        return catalogue.mpc_tracker(dyn, (plan.xs, plan.us), catalogue.MOTION, N=args.horizon,
                                     osqp_settings=None if args.adaptive_rho else TRACKER_OSQP,
                                     backend=args.mpc_backend)

    kp, _, kd = gains_for_bandwidth(arm, omega=args.pd_omega)
    duration = problem.N * dt + args.hold
    layers = {}
    meshcat = None
    if "html" in outputs:
        from armstack.systems import add_goal_marker, camera_pose, frame_camera, make_meshcat

        meshcat = make_meshcat()
        frame_camera(meshcat, arm)
        p_WC, p_WT = camera_pose(arm)  # the end-effector goal the plan reaches for, sized to the view
        add_goal_marker(meshcat, target, radius=0.03 * float(np.linalg.norm(p_WC - p_WT)))
    outer = mpc_block()
    backend = outer.mpc.backend  # the one --mpc-backend picked
    inner = PIDController(PID(arm.nv, 0.001, kp=kp, kd=kd, u_max=arm.torque_limits), feedforward=True, name="joint_pd")
    loop = build_closed_loop(arm, inner, outer=outer, meshcat=meshcat, log_period=LOG_PERIOD)
    layers["iLQR -> MPC 100 Hz -> PD 1 kHz"] = (simulate(loop, x0=problem.x0, duration=duration,
                                                          html=outputs.get("html")), {"mpc": outer, "pd": inner})
    direct = mpc_block()
    layers["iLQR -> MPC 100 Hz (direct torque)"] = (
        simulate(build_closed_loop(arm, direct, log_period=LOG_PERIOD), x0=problem.x0, duration=duration), {"mpc": direct})

    results, traces = {}, {}
    for label, (tr, blocks) in layers.items():
        traces[label] = with_plan_reference(tr, plan.xs, dt)
        plan_q = traces[label].x_ref[:, : arm.nq]
        results[label] = {
            "ee_error_m": float(np.linalg.norm(arm.frame_position(tr.x[-1, : arm.nq]) - target)),
            "tracking_rms_rad": float(np.sqrt(np.mean((tr.x[:, : arm.nq] - plan_q) ** 2))),
            "max_u_over_limit": float(np.max(np.abs(tr.u_cmd) / tr.torque_limits)),
            "torque_ripple_over_limit": torque_ripple(tr.u_cmd, tr.torque_limits, int(round(dt / LOG_PERIOD))),
            "compute_ms_per_step": {
                name: {"median": 1e3 * float(np.median(times)), "p99": 1e3 * float(np.percentile(times, 99)),
                       "steps": len(times)}
                for name, times in ((name, tr.compute_time[b.get_name()]) for name, b in blocks.items())},
        }
        # (OSQP: ADMM iterations; dense: DAQP's working-set changes)
        iterations = tr.diagnostics[blocks["mpc"].get_name()][:, 1]
        results[label][f"{backend}_iterations_per_mpc_step"] = {"median": float(np.median(iterations)),
                                                                 "mean": float(np.mean(iterations)),
                                                                 "max": float(np.max(iterations))}
    layered, alone = (results[label][f"{backend}_iterations_per_mpc_step"]["median"] for label in layers)
    summary = {"task": "layered", "robot": arm.name, "ee_target_m": target,
               "plan": {"converged": plan.converged, "iterations": plan.iterations, "cost": plan.cost,
                        "wall_time_s": plan.wall_time_s},
               "runs": results, "outputs": outputs, "mpc_backend": backend}
    if backend == "osqp":  # the OSQP report: its fixed rho against its adaptive one
        summary["mpc_osqp"] = {"settings": "adaptive rho" if args.adaptive_rho else TRACKER_OSQP,
                               "iterations_median_layered": layered, "iterations_median_mpc_alone": alone,
                               "layered_over_alone": layered / alone}
    title = f"{arm.name}: layered stack (iLQR -> MPC -> PD) vs MPC alone: tracking error against the iLQR plan"
    lines = [f"{label:38s} ee error {1e3 * r['ee_error_m']:.2f} mm, tracking RMS {r['tracking_rms_rad']:.4f} rad, "
             f"max |u|/limit {r['max_u_over_limit']:.2f}, ripple {r['torque_ripple_over_limit']:.1e}"
             for label, r in results.items()]
    if backend == "osqp":
        lines.append(f"OSQP iterations per MPC step (median): layered {layered:.0f}, MPC alone {alone:.0f} "
                     f"({layered / alone:.2f}x)")
    reached = all(r["ee_error_m"] < 5e-3 and r["max_u_over_limit"] <= 1.0 + 1e-9 for r in results.values())
    criterion = "both runs: end effector within 5 mm of the target, |u| <= limit throughout"
    return finish_task(outputs, summary, reached=reached, criterion=criterion, lines=lines, plot=lambda path: plot_runs(
        path, traces, joint_names=arm.joint_names, title=title, positions="error"))


if __name__ == "__main__":
    main()
