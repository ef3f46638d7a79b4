"""Reach a joint-space goal with joint-level PD + gravity compensation on the
Drake plant.

The goal is the arm's reference posture moved by a seeded offset on every
joint (--offset rad at most); the PD block (1 kHz, zero-order hold) sees the
goal as a step in its desired state, so large offsets saturate the torques at
the arm's limits.  Writes the replay to --html, the plot (q vs goal, torques vs
limits) to --plot and the metrics to --json.
"""

from __future__ import annotations

import argparse

import numpy as np

from stack.pid import PID, gains_for_bandwidth
from systems.controllers import PIDController
from systems.report import add_task_arguments, plot_runs, task_outputs, write_json
from systems.tasks import load_arm_or_exit, run_loop, trace_metrics


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_task_arguments(parser, "reach")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds")
    parser.add_argument("--offset", type=float, default=0.5, help="largest joint offset of the goal (rad)")
    parser.add_argument("--omega", type=float, default=15.0, help="PD bandwidth (rad/s)")
    parser.add_argument("--zeta", type=float, default=1.0, help="PD damping ratio")
    parser.add_argument("--period", type=float, default=0.001, help="controller period (s)")
    parser.add_argument("--band", type=float, default=0.01, help="settling band (rad)")
    args = parser.parse_args(argv)
    if min(args.duration, args.period, args.omega, args.zeta, args.band) <= 0 or args.offset < 0:
        parser.error("--duration, --period, --omega, --zeta, --band must be > 0 and --offset >= 0")
    arm = load_arm_or_exit(parser, args.robot)
    outputs = task_outputs(parser, args)

    rng = np.random.default_rng(args.seed)
    q0 = arm.reference_q.copy()
    q_goal = q0 + args.offset * rng.uniform(-1, 1, arm.nq)
    q_goal = np.clip(q_goal, arm.position_lower, arm.position_upper)
    x0 = np.concatenate((q0, np.zeros(arm.nv)))
    x_goal = np.concatenate((q_goal, np.zeros(arm.nv)))
    kp, _, kd = gains_for_bandwidth(arm, q_goal, omega=args.omega, zeta=args.zeta)
    pd = PID.for_arm(arm, args.period, kp=kp, kd=kd)
    trace, _ = run_loop(arm, PIDController(pd), x0=x0, x_ref=x_goal, duration=args.duration,
                        html=outputs.get("html"))
    m = trace_metrics(trace, arm, band=args.band, q0=q0)
    summary = {
        "task": "reach",
        "controller": "PD + gravity compensation",
        "robot": arm.name,
        "seed": args.seed,
        "q0": q0,
        "q_goal": q_goal,
        "controller_period_s": args.period,
        "gains": {"kp": kp, "kd": kd},
        "metrics": m,
        "outputs": outputs,
    }
    if "plot" in outputs:
        plot_runs(outputs["plot"], {"PD + g(q) reach": trace}, joint_names=arm.joint_names,
                  torque_limits=arm.torque_limits,
                  title=f"{arm.name}: joint-space reach (PD block at {1 / args.period:g} Hz on the Drake plant)")
    if "json" in outputs:
        write_json(outputs["json"], summary)
    print(f"{arm.name} reach: settling time {m['settling_time_s']:.3f} s (band {args.band} rad), "
          f"overshoot {m['overshoot_percent']:.1f} %, final error {m['final_error_rad']:.2e} rad, "
          f"max |u|/limit {m['max_u_over_limit']:.2f}, saturated {100 * m['saturated_fraction']:.1f} %")
    for kind, path in outputs.items():
        print(f"wrote {kind}: {path}")
    return summary


if __name__ == "__main__":
    main()
