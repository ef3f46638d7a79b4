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
import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from armstack import models
from armstack.experiments import catalogue, cli
from armstack.experiments.catalogue import ARM, MOTION, PENDULUM, SWING, UPRIGHT, Entry
from armstack.experiments.report import add_output_arguments, finish_task, save_figure, task_outputs
from armstack.experiments.tasks import load_arm_or_exit
from armstack.models.files import atomic_write_text
from armstack.stack import metrics
from armstack.stack import MPC, reach_problem, solve_ilqr, state_goal_problem, swingup_problem
from armstack.systems import MPCController, PlantScenario, build_closed_loop, simulate
from armstack.models.progress import progress_bar

DT_PLAN = ARM.mpc_dt  # s: step of the iLQR plans and the MPC (100 Hz)
README = Path(__file__).resolve().parents[1] / "README.md"
DOCS = README.parent / "docs"
README_BEGIN, README_END = "<!-- compare.py --readme: begin -->", "<!-- compare.py --readme: end -->"
TASKS = ("hold_pulse", "joint_reach", "ee_reach", "sine_tracking", "pendulum")


def readme_block(text: str) -> str:
    """The tables between the README markers."""
    return text[text.index(README_BEGIN) + len(README_BEGIN) : text.index(README_END)].strip()


def update_readme(table: str, path=README) -> None:
    """Replace the tables between the README markers by ``table``."""
    text = Path(path).read_text()
    i, j = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    atomic_write_text(path, text[:i] + "\n" + table.strip() + "\n" + text[j:])


def _figures(trace, arm, block, *, q_ref, band, success) -> dict:
    nq = arm.nq
    q = trace.x[:, :nq]
    q_ref = np.broadcast_to(q_ref, q.shape)
    m = metrics.summary(trace.t, q, q_ref, trace.u_cmd, trace.torque_limits, band=band)
    times = 1e3 * trace.compute_time[block.get_name()]
    m.update(
        rms_tracking_error_rad=float(np.sqrt(np.mean((q - q_ref) ** 2))),
        torque_violations=int(np.sum(np.abs(trace.u_cmd) > trace.torque_limits * (1 + 1e-9))),
        compute_ms_median=float(np.median(times)) if len(times) else float("nan"),
        compute_ms_p99=float(np.percentile(times, 99)) if len(times) else float("nan"),
        success=bool(success(trace)),
    )
    return m


def _runs(arm, blocks, *, x0, duration, figures, scenario=PlantScenario()) -> dict:
    """Each block's closed loop (built once, run once) from x0; figures(trace, block) per name."""
    out = {}
    for name, (block, reference) in blocks.items():
        loop = build_closed_loop(arm, block, scenario=scenario, reference=reference, log_period=0.001)
        out[name] = figures(simulate(loop, x0=x0, duration=duration), block)
    return out


def task_hold_pulse(arm, rng):
    x_goal, _ = arm.equilibrium(arm.reference_q)
    pulsed = PlantScenario(disturbances=(catalogue.torque_pulse(arm, 0.3),))
    blocks = catalogue.blocks_for(arm, x_goal, ARM)  # TVLQR without a plan: it holds x_goal
    ok = lambda t: np.max(np.abs(t.x[-1, : arm.nq] - x_goal[: arm.nq])) < 1e-3  # noqa: E731
    return _runs(arm, blocks, x0=x_goal, duration=2.0, scenario=pulsed, figures=lambda tr, block: _figures(
        tr, arm, block, q_ref=x_goal[: arm.nq], band=1e-3, success=ok))


def task_joint_reach(arm, rng):
    q0 = arm.reference_q
    q_goal = np.clip(q0 + 0.8 * rng.uniform(-1, 1, arm.nq), arm.position_lower, arm.position_upper)
    x0, x_goal = np.r_[q0, np.zeros(arm.nv)], np.r_[q_goal, np.zeros(arm.nv)]
    plan = solve_ilqr(state_goal_problem(arm.discretize(DT_PLAN), x0, x_goal, N=100))
    blocks = catalogue.blocks_for(arm, x_goal, ARM, plan=(plan.xs, plan.us))
    ok = lambda t: np.max(np.abs(t.x[-1, : arm.nq] - q_goal)) < 1e-2  # noqa: E731
    return _runs(arm, blocks, x0=x0, duration=2.0, figures=lambda tr, block: _figures(
        tr, arm, block, q_ref=q_goal, band=1e-2, success=ok))


def task_ee_reach(arm, rng, offset):
    target = arm.frame_position(arm.reference_q) + np.asarray(offset)
    dyn = arm.discretize(DT_PLAN)
    problem = reach_problem(dyn, target, N=100)
    plan = solve_ilqr(problem)
    x_goal = np.r_[plan.xs[-1, : arm.nq], np.zeros(arm.nv)]  # the regulators go to the plan's end
    blocks = catalogue.blocks_for(arm, x_goal, ARM, plan=(plan.xs, plan.us))
    blocks["MPC"] = Entry(catalogue.mpc_tracker(dyn, (plan.xs, plan.us), MOTION), None)  # MPC tracks the plan

    def figures(tr, block):
        ee_error = float(np.linalg.norm(arm.frame_position(tr.x[-1, : arm.nq]) - target))
        m = _figures(tr, arm, block, q_ref=x_goal[: arm.nq], band=1e-2, success=lambda _: ee_error < 5e-3)
        return {**m, "ee_error_m": ee_error}

    return _runs(arm, blocks, x0=problem.x0, duration=1.5, figures=figures)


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
    # TVLQR needs a plan of the model (x_(k+1) = f(x_k, u_k)): the sampled sine with the
    # semi-implicit Euler step's velocities (backward differences of q, from q(-dt)) and
    # the torques of its accelerations (forward differences of those velocities).
    q_prev = arm.reference_q + np.sin(-2 * dt) * amp
    v_plan = np.diff(np.vstack((q_prev, q_ref)), axis=0) / dt
    a_plan = np.diff(v_plan, axis=0) / dt
    plan = (np.c_[q_ref, v_plan], np.array([arm.inverse_dynamics(q, v, a)
                                            for q, v, a in zip(q_ref, v_plan, a_plan)]))
    blocks = {
        "PD": Entry(catalogue.pid_block(arm, omega=ARM.omega), reference),
        "PID": Entry(catalogue.pid_block(arm, omega=ARM.omega, ki_ratio=ARM.ki_ratio), reference),
        "LQR": Entry(catalogue.tvlqr_tracker(dyn, *plan, MOTION), None),  # with inverse-dynamics feedforward
        "MPC": Entry(catalogue.mpc_tracker(dyn, (xs, us), MOTION), None),
    }

    def figures(tr, block):
        k = np.minimum(np.round(tr.t / dt).astype(int), len(t) - 1)
        return _figures(tr, arm, block, q_ref=q_ref[k], band=1e-2,
                        success=lambda tr_: np.sqrt(np.mean((tr_.x[:, : arm.nq] - q_ref[k]) ** 2)) < 0.01)

    out = _runs(arm, blocks, x0=xs[0], duration=T, figures=figures)
    out["LQR"]["note"] = "time-varying LQR about the reference, inverse-dynamics feedforward"
    return out


def task_pendulum(progress):
    arm = models.load_arm("double_pendulum", torque_limits=[0.3, 0.3])
    dyn = arm.discretize(DT_PLAN)
    upright, u_upright = arm.equilibrium(np.zeros(2))
    blocks = catalogue.blocks_for(arm, upright, PENDULUM, names=("PD", "PID", "LQR"))
    # About the torque that holds upright (the pendulum's gravity torque there is ~6e-6 N·m).
    mpc = MPC(dyn, N=30, Q=UPRIGHT.Q(arm), R=UPRIGHT.R(arm), x_goal=upright, u_goal=u_upright)
    blocks["MPC"] = Entry(MPCController(mpc), None)
    up_ok = lambda t: np.all(np.abs(t.x[-1, :2]) < 0.05) and np.all(np.abs(t.x[-1, 2:]) < 0.1)  # noqa: E731

    def figures(tr, block):
        return _figures(tr, arm, block, q_ref=np.zeros(2), band=0.05, success=up_ok)

    balance = _runs(arm, blocks, x0=np.array([0.3, -0.3, 0.0, 0.0]), duration=4.0, figures=figures)
    # Plan within 0.27 N·m (90 % of the limit), leaving the feedback room.
    problem = replace(swingup_problem(dyn, N=300), u_lower=np.full(2, -0.27), u_upper=np.full(2, 0.27))
    plan = solve_ilqr(problem)
    catch = catalogue.stabiliser(dyn, np.zeros(2), UPRIGHT)
    swing = {
        "iLQR+TVLQR": Entry(catalogue.tvlqr_tracker(dyn, plan.xs, plan.us, SWING, catch=catch, catch_level=50.0),
                            None),
        "MPC": Entry(catalogue.mpc_tracker(dyn, (plan.xs, plan.us), UPRIGHT), None),
    }
    swingup = _runs(arm, swing, x0=problem.x0, duration=5.0, figures=figures)
    return {**{f"balance: {k}": v for k, v in balance.items()}, **{f"swing-up: {k}": v for k, v in swingup.items()}}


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
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    parser.add_argument("--robot", default="ur5", help="arm for the arm tasks (the pendulum task uses its own)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), help="tasks to run")
    parser.add_argument("--ee-offset", type=cli.finite_float(at_most=cli.MAX_LENGTH), nargs=3, default=(-0.2, 0.2, 0.2),
                        help="ee_reach: end-effector goal relative to its start (m)")
    add_output_arguments(parser, ("md", "json", "plot"))
    parser.add_argument("--seed", type=cli.seed, default=0, help="seed of the joint-reach goal")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--readme", action="store_true",
                        help="regenerate the README's tables (between its markers), docs/compare.png and "
                             "docs/compare.json (the numbers the tables show) at the committed options: every "
                             "task, ur5, seed 0, the default --ee-offset")
    args = parser.parse_args(argv)
    known = TASKS
    if args.readme:
        if (list(args.tasks) != list(TASKS) or args.robot != "ur5" or args.seed != 0
                or tuple(args.ee_offset) != (-0.2, 0.2, 0.2)):
            parser.error("--readme regenerates the committed tables: expected the default --tasks, --robot, "
                         "--seed and --ee-offset")
        given = [f"--{k}" for k in ("md", "plot", "json") if getattr(args, k) != "auto"]
        if given:
            parser.error(f"--readme writes docs/compare.png and docs/compare.json; {', '.join(given)} cannot be "
                         "given with it")
        args.plot, args.json = os.path.relpath(DOCS / "compare.png"), os.path.relpath(DOCS / "compare.json")
        args.md = ""
    for t in args.tasks:
        if t not in known:
            parser.error(f"unknown task {t!r}; expected some of {', '.join(known)}")
    arm = load_arm_or_exit(parser, args.robot)
    outputs = task_outputs(parser, args, variant="all")
    rng = np.random.default_rng(args.seed)
    runners = {
        "hold_pulse": lambda: task_hold_pulse(arm, rng),
        "joint_reach": lambda: task_joint_reach(arm, rng),
        "ee_reach": lambda: task_ee_reach(arm, rng, args.ee_offset),
        "sine_tracking": lambda: task_sine_tracking(arm, rng),
        "pendulum": lambda: task_pendulum(not args.no_progress),
    }
    results = {}
    bar = progress_bar(len(args.tasks), "compare", enabled=not args.no_progress)
    for task in args.tasks:
        label = f"{task} ({'double_pendulum' if task == 'pendulum' else arm.name})"
        results[label] = runners[task]()
        bar.update(1)
    bar.close()
    table = markdown(results)
    if args.readme:
        update_readme(table)
        print(f"wrote README tables: {README}")
    failed = [f"{task}: {name}" for task, runs in results.items() for name, m in runs.items() if not m["success"]]
    criterion = ("every controller meets its task's criterion (column ok)" if not failed else
                 "every controller meets its task's criterion (column ok); failed: " + ", ".join(failed))
    finish_task(outputs, {"task": "compare", "robot": arm.name, "seed": args.seed, "results": results},
                reached=not failed, criterion=criterion, lines=[table],
                table="# Controller comparison\n" + table, plot=lambda path: _plot(path, results))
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
            finite = [v for v in vals if v is not None and np.isfinite(v) and v > 0]
            # Log only where the values span a decade or more: a truncated log
            # axis makes 1.1e-3 look ten times 7e-4.
            if log and finite and max(finite) / min(finite) >= 10:
                ax.set_yscale("log")
            else:
                ax.set_ylim(bottom=0)
            if col == 0:
                ax.set_ylabel(label)
            if row == 0:
                ax.set_title(task, fontsize=9)
    fig.suptitle("green: success, red: failure")
    fig.tight_layout()
    save_figure(path, fig, dpi=80)


if __name__ == "__main__":
    main()
