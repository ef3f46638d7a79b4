"""Compare PD, PID, LQR, iLQR (+TVLQR tracking) and MPC on the same tasks.

Every run is a closed loop on the Drake plant (same start, same torque limits,
controllers at their usual rates: PD/PID/LQR/TVLQR at 1 kHz except where the
plan sets 100 Hz, MPC at 100 Hz):

    hold_pulse      hold the reference posture through a torque pulse
    joint_reach     reach a joint-space goal (a large step)
    ee_reach        move the end effector --ee-offset (iLQR plans; the
                    others go to the plan's final joint posture)
    sine_tracking   track q_ref(t) = q0 + 0.3 sin(2 t) on joints 1 and 2
    pendulum        double pendulum, 0.3 N·m limits: balance from 0.3 rad
                    (PD, PID, LQR, MPC) and swing-up from hanging (iLQR, MPC)

Figures per run: settling time, overshoot, steady-state error, RMS tracking
error, effort sum u² dt, max |u|/limit, saturated fraction, commanded-torque
violations, compute time per control step (median, p99), success.  Writes a
markdown table to --md, all numbers to --json and bar charts to --plot.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from armstack import models
from armstack.stack import metrics
from armstack.stack.ilqr import solve
from armstack.stack.lqr import Stabiliser, tvlqr
from armstack.stack.mpc import MPC
from armstack.stack.pid import PID, gains_for_bandwidth
from armstack.stack.problem import reach_problem, state_goal_problem, swingup_problem
from armstack.systems import cli
from armstack.systems.controllers import LQRController, MPCController, PIDController, TrackingController
from armstack.systems.diagram import build_closed_loop, simulate
from armstack.systems.files import atomic_write_text
from armstack.systems.report import save_figure, task_outputs, update_index, write_json
from armstack.systems.scenario import PlantScenario, TorquePulse
from armstack.systems.tasks import load_arm_or_exit

DT_PLAN = 0.01
CONTROLLERS = ("PD", "PID", "LQR", "iLQR+TVLQR", "MPC")


def _weights(arm, qw=1e3, vw=1.0):
    return np.diag(np.r_[qw * np.ones(arm.nq), vw * np.ones(arm.nv)])


def _plan_policy(arm, dyn, xs, us):
    """TVLQR along the plan (xs, us) at the plan's dt."""
    Q = _weights(arm)
    return tvlqr(dyn, xs, us, Q * dyn.dt, 1e-3 * np.eye(arm.nu) * dyn.dt, 10 * Q)


def _goal_controllers(arm, x_goal, *, pid_ratio=0.3, omega=30.0):
    """PD, PID, LQR and MPC blocks regulating to x_goal, each with the reference it needs."""
    x_g, u_g = arm.equilibrium(x_goal[: arm.nq])
    kp, ki, kd = gains_for_bandwidth(arm, x_g[: arm.nq], omega=omega, ki_ratio=pid_ratio)
    Q = _weights(arm)
    R = 1e-3 * np.eye(arm.nu)
    return {
        "PD": (PIDController(PID.for_arm(arm, 0.001, kp=kp, kd=kd)), x_g),
        "PID": (PIDController(PID.for_arm(arm, 0.001, kp=kp, ki=ki, kd=kd)), x_g),
        "LQR": (LQRController(Stabiliser(arm.discretize(0.001), x_g, u_g, Q, R)), None),
        "MPC": (MPCController(MPC(arm.discretize(DT_PLAN), N=20, Q=Q, R=R, x_goal=x_g, u_goal=u_g)), None),
    }


def _figures(trace, arm, block, *, q_ref, band, success) -> dict:
    nq = arm.nq
    q = trace.x[:, :nq]
    q_ref = np.broadcast_to(q_ref, q.shape)
    m = metrics.summary(trace.t, q, q_ref, trace.u_cmd, trace.torque_limits, band=band)
    times = 1e3 * np.asarray(block.compute_times)
    m.update(
        rms_tracking_error_rad=float(np.sqrt(np.mean((q - q_ref) ** 2))),
        torque_violations=int(np.sum(np.abs(trace.u_cmd) > trace.torque_limits * (1 + 1e-9))),
        compute_ms_median=float(np.median(times)) if len(times) else float("nan"),
        compute_ms_p99=float(np.percentile(times, 99)) if len(times) else float("nan"),
        success=bool(success(trace)),
    )
    return m


def _run(arm, block, *, x0, duration, reference=None, scenario=PlantScenario()):
    loop = build_closed_loop(arm, block, scenario=scenario, reference=reference, log_period=0.001)
    return simulate(loop, x0=x0, duration=duration)


def task_hold_pulse(arm, rng):
    x_goal, u_goal = arm.equilibrium(arm.reference_q)
    signs = np.where(np.arange(arm.nv) % 2 == 0, 1.0, -1.0)
    pulse = TorquePulse(0.5, 0.1, tuple(0.3 * arm.torque_limits * signs))
    blocks = _goal_controllers(arm, x_goal)
    # TVLQR about a trivial plan: stay put.
    N = 200
    hold = _plan_policy(arm, arm.discretize(DT_PLAN), np.tile(x_goal, (N + 1, 1)), np.tile(u_goal, (N, 1)))
    blocks["iLQR+TVLQR"] = (TrackingController(hold, period=0.001), None)
    out = {}
    for name, (block, ref) in blocks.items():
        tr = _run(arm, block, x0=x_goal, reference=ref, duration=2.0, scenario=PlantScenario(disturbances=(pulse,)))
        out[name] = _figures(tr, arm, block, q_ref=x_goal[: arm.nq], band=1e-3,
                             success=lambda t: np.max(np.abs(t.x[-1, : arm.nq] - x_goal[: arm.nq])) < 1e-3)
    return out


def task_joint_reach(arm, rng):
    q0 = arm.reference_q
    q_goal = np.clip(q0 + 0.8 * rng.uniform(-1, 1, arm.nq), arm.position_lower, arm.position_upper)
    x0, x_goal = np.r_[q0, np.zeros(arm.nv)], np.r_[q_goal, np.zeros(arm.nv)]
    blocks = _goal_controllers(arm, x_goal)
    dyn = arm.discretize(DT_PLAN)
    plan = solve(state_goal_problem(dyn, x0, x_goal, N=100))
    blocks["iLQR+TVLQR"] = (TrackingController(_plan_policy(arm, dyn, plan.xs, plan.us)), None)
    out = {}
    for name, (block, ref) in blocks.items():
        tr = _run(arm, block, x0=x0, reference=ref, duration=2.0)
        out[name] = _figures(tr, arm, block, q_ref=q_goal, band=1e-2,
                             success=lambda t: np.max(np.abs(t.x[-1, : arm.nq] - q_goal)) < 1e-2)
    return out


def task_ee_reach(arm, rng, offset):
    target = arm.frame_position(arm.reference_q) + np.asarray(offset)
    dyn = arm.discretize(DT_PLAN)
    problem = reach_problem(dyn, target, N=100)
    plan = solve(problem)
    x0 = problem.x0
    x_goal = np.r_[plan.xs[-1, : arm.nq], np.zeros(arm.nv)]
    blocks = _goal_controllers(arm, x_goal)
    blocks["iLQR+TVLQR"] = (TrackingController(_plan_policy(arm, dyn, plan.xs, plan.us)), None)
    Q = _weights(arm)
    blocks["MPC"] = (MPCController(MPC(dyn, N=20, Q=Q, R=1e-3 * np.eye(arm.nu), P=10 * Q, mode="ltv"),
                                   reference=(plan.xs, plan.us)), None)
    out = {}
    ee_ok = lambda t: np.linalg.norm(arm.frame_position(t.x[-1, : arm.nq]) - target) < 5e-3  # noqa: E731
    for name, (block, ref) in blocks.items():
        tr = _run(arm, block, x0=x0, reference=ref, duration=1.5)
        out[name] = _figures(tr, arm, block, q_ref=x_goal[: arm.nq], band=1e-2, success=ee_ok)
        out[name]["ee_error_m"] = float(np.linalg.norm(arm.frame_position(tr.x[-1, : arm.nq]) - target))
    return out


def task_sine_tracking(arm, rng):
    T, dyn = 3.0, arm.discretize(DT_PLAN)
    dt = dyn.dt
    t = np.arange(0, T + 0.5 + dt, dt)
    amp = np.zeros(arm.nq)
    amp[:2] = 0.3
    q_ref = arm.reference_q + np.outer(np.sin(2 * t), amp)
    v_ref = np.outer(2 * np.cos(2 * t), amp)
    a_ref = np.outer(-4 * np.sin(2 * t), amp)
    xs = np.c_[q_ref, v_ref]
    us = np.array([arm.inverse_dynamics(q, v, a) for q, v, a in zip(q_ref, v_ref, a_ref)])[:-1]
    reference = (xs, dt)  # knots at t = k dt, linearly interpolated
    kp, ki, kd = gains_for_bandwidth(arm, omega=30.0, ki_ratio=0.3)
    Q = _weights(arm)
    blocks = {
        "PD": (PIDController(PID.for_arm(arm, 0.001, kp=kp, kd=kd)), reference),
        "PID": (PIDController(PID.for_arm(arm, 0.001, kp=kp, ki=ki, kd=kd)), reference),
        "LQR": (TrackingController(tvlqr(dyn, xs, us, Q * dt, 1e-3 * np.eye(arm.nu) * dt, 10 * Q)), None),
        "MPC": (MPCController(MPC(dyn, N=20, Q=Q, R=1e-3 * np.eye(arm.nu), P=10 * Q, mode="ltv"),
                              reference=(xs, us)), None),
    }
    out = {}
    for name, (block, ref) in blocks.items():
        tr = _run(arm, block, x0=xs[0], reference=ref, duration=T)
        k = np.minimum(np.round(tr.t / dt).astype(int), len(t) - 1)
        fig = _figures(tr, arm, block, q_ref=q_ref[k], band=1e-2,
                       success=lambda tr_: np.sqrt(np.mean((tr_.x[:, : arm.nq] - q_ref[k]) ** 2)) < 0.01)
        out[name] = fig
    out["LQR"]["note"] = "time-varying LQR about the reference, inverse-dynamics feedforward"
    return out


def task_pendulum(progress):
    arm = models.load_arm("double_pendulum", torque_limits=[0.3, 0.3])
    dyn = arm.discretize(DT_PLAN)
    upright, u_up = arm.equilibrium(np.zeros(2))
    Q, R = np.diag([10.0, 10.0, 1.0, 1.0]), 0.1 * np.eye(2)
    kp, ki, kd = gains_for_bandwidth(arm, [0.0, 0.0], omega=15.0, ki_ratio=0.3)
    blocks = {
        "PD": (PIDController(PID.for_arm(arm, 0.001, kp=kp, kd=kd)), upright),
        "PID": (PIDController(PID.for_arm(arm, 0.001, kp=kp, ki=ki, kd=kd)), upright),
        "LQR": (LQRController(Stabiliser(dyn, upright, u_up, Q, R)), None),
        # Regulates to upright about u = 0 (the pendulum's gravity torque there is ~6e-6 N·m).
        "MPC": (MPCController(MPC(dyn, N=30, Q=Q, R=R, x_goal=upright)), None),
    }
    up_ok = lambda t: np.all(np.abs(t.x[-1, :2]) < 0.05) and np.all(np.abs(t.x[-1, 2:]) < 0.1)  # noqa: E731
    out = {}
    x0 = np.array([0.3, -0.3, 0.0, 0.0])
    for name, (block, ref) in blocks.items():
        tr = _run(arm, block, x0=x0, reference=ref, duration=4.0)
        out[f"balance: {name}"] = _figures(tr, arm, block, q_ref=np.zeros(2), band=0.05, success=up_ok)
    # Plan within 0.27 N·m (90 % of the limit), leaving the feedback room.
    problem = replace(swingup_problem(dyn, N=300), u_lower=np.full(2, -0.27), u_upper=np.full(2, 0.27))
    plan = solve(problem)
    policy = tvlqr(dyn, plan.xs, plan.us, 10 * Q * dyn.dt, R * dyn.dt, 100 * Q)
    swing = {
        "iLQR+TVLQR": TrackingController(policy, catch=Stabiliser(dyn, upright, u_up, Q, R), catch_level=50.0),
        "MPC": MPCController(MPC(dyn, N=20, Q=Q, R=R, P=10 * Q, mode="ltv"), reference=(plan.xs, plan.us)),
    }
    for name, block in swing.items():
        tr = _run(arm, block, x0=problem.x0, duration=5.0)
        out[f"swing-up: {name}"] = _figures(tr, arm, block, q_ref=np.zeros(2), band=0.05, success=up_ok)
    return out


def markdown(results) -> str:
    cols = [("success", "ok", "{}"), ("settling_time_s", "settle (s)", "{:.2f}"),
            ("overshoot_percent", "overshoot (%)", "{:.0f}"), ("steady_state_error_rad", "ss error (rad)", "{:.1e}"),
            ("rms_tracking_error_rad", "RMS err (rad)", "{:.1e}"), ("effort", "effort", "{:.3g}"),
            ("max_u_over_limit", "max u/lim", "{:.2f}"), ("saturated_fraction", "sat (%)", "{:.0%}"),
            ("torque_violations", "viol.", "{}"), ("compute_ms_median", "step ms (med)", "{:.3f}"),
            ("compute_ms_p99", "step ms (p99)", "{:.3f}")]
    lines = []
    for task, runs in results.items():
        lines.append(f"\n**{task}**\n")
        lines.append("| controller | " + " | ".join(c[1] for c in cols) + " |")
        lines.append("|---" * (len(cols) + 1) + "|")
        for name, m in runs.items():
            cells = []
            for key, _, fmt in cols:
                v = m.get(key)
                cells.append("–" if v is None or (isinstance(v, float) and not np.isfinite(v))
                             else ("yes" if v is True else "no" if v is False else fmt.format(v)))
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="ur5", help="arm for the arm tasks")
    parser.add_argument("--tasks", nargs="+", default=["hold_pulse", "joint_reach", "ee_reach", "sine_tracking",
                                                        "pendulum"], help="tasks to run")
    parser.add_argument("--ee-offset", type=cli.finite_float(), nargs=3, default=(-0.2, 0.2, 0.2),
                        help="ee_reach: end-effector goal relative to its start (m)")
    parser.add_argument("--md", default="out/compare.md", help="markdown table ('' for none)")
    parser.add_argument("--json", default="out/compare.json", help="metrics ('' for none)")
    parser.add_argument("--plot", default="out/compare.png", help="bar charts ('' for none)")
    parser.add_argument("--seed", type=cli.seed, default=0)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    known = ("hold_pulse", "joint_reach", "ee_reach", "sine_tracking", "pendulum")
    for t in args.tasks:
        if t not in known:
            parser.error(f"unknown task {t!r}; expected some of {', '.join(known)}")
    arm = load_arm_or_exit(parser, args.robot)
    outputs = task_outputs(parser, args)
    if args.md:
        from armstack.models.errors import OutputPathError
        from armstack.systems.files import check_writable

        try:
            check_writable(args.md)
        except OutputPathError as exc:
            parser.error(str(exc))
    rng = np.random.default_rng(args.seed)
    runners = {
        "hold_pulse": lambda: task_hold_pulse(arm, rng),
        "joint_reach": lambda: task_joint_reach(arm, rng),
        "ee_reach": lambda: task_ee_reach(arm, rng, args.ee_offset),
        "sine_tracking": lambda: task_sine_tracking(arm, rng),
        "pendulum": lambda: task_pendulum(not args.no_progress),
    }
    results = {}
    for task in tqdm(args.tasks, desc="compare", disable=True if args.no_progress else None):
        label = f"{task} ({'double_pendulum' if task == 'pendulum' else arm.name})"
        results[label] = runners[task]()
    table = markdown(results)
    if args.md:
        atomic_write_text(args.md, "# Controller comparison\n" + table)
    if "json" in outputs:
        write_json(outputs["json"], {"robot": arm.name, "seed": args.seed, "results": results})
    if "plot" in outputs:
        _plot(outputs["plot"], results)
    print(table)
    update_index([*outputs.values(), args.md])
    for kind, path in {**outputs, **({"md": args.md} if args.md else {})}.items():
        print(f"wrote {kind}: {path}")
    return results


def _plot(path, results):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [("rms_tracking_error_rad", "RMS error (rad)", True), ("max_u_over_limit", "max |u| / limit", False),
            ("compute_ms_median", "compute per step (ms)", True)]
    fig, axes = plt.subplots(len(keys), len(results), figsize=(3.6 * len(results), 8), squeeze=False)
    for col, (task, runs) in enumerate(results.items()):
        names = list(runs)
        for row, (key, label, log) in enumerate(keys):
            ax = axes[row, col]
            vals = [runs[n].get(key, np.nan) for n in names]
            colors = ["tab:green" if runs[n]["success"] else "tab:red" for n in names]
            ax.bar(range(len(names)), vals, color=colors)
            ax.set_xticks(range(len(names)))
            ax.set_xticklabels(names, rotation=60, ha="right", fontsize=7)
            if log:
                ax.set_yscale("log")
            if col == 0:
                ax.set_ylabel(label)
            if row == 0:
                ax.set_title(task, fontsize=9)
    fig.suptitle("green: success, red: failure")
    fig.tight_layout()
    save_figure(path, fig, dpi=80)


if __name__ == "__main__":
    main()
