"""Double-pendulum swing-up: iLQR plans it, time-varying LQR executes it on the
Drake plant, the LQR stabiliser catches it upright.

The torque limit (--torque-limit, 0.3 N·m) is below the static holding torque
(0.75 N·m at joint 1), so the plan must pump energy.  iLQR (box-constrained)
plans hanging -> upright over --horizon knots of --dt (0.01 s); the plan is
executed on the continuous Drake MultibodyPlant by a tracking block at the
plan's rate (100 Hz),
u = u_k - K_k (x - x_k) with TVLQR gains along the plan, which hands over to
the LQR stabiliser about upright inside its basin.  The plan keeps
--plan-margin (90 %) of the limit, so the feedback has torque left to correct
with.  The task is reached when the nominal run and the feedback run on the
mismatched plant end within 0.05 rad of upright with |v| < 0.1 rad/s, torques
within limits throughout; otherwise the last line says "goal missed" and the
exit status is 1.  The plan's "converged" (iLQR stopped at a stationary
point) is reported apart from whether the plan itself ends upright.

The seed's open-loop lesson is run on a plant whose second link is 10 %
heavier than the controller's model: the plan's torques alone (open loop,
stopped and judged at the plan's end) miss the top; with its feedback gains
the same plan still arrives.

Writes the replay of the nominal run to --html, a plot (iLQR cost per
iteration, q and torques vs limits for each run) to --plot, metrics to --json.
With --tracker mpc, a linear time-varying MPC (hard torque bounds,
linearised along a moving window of the plan) replaces TVLQR and the catch.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from armstack import models
from armstack.errors import ParameterError
from armstack.experiments import catalogue, cli
from armstack.experiments.report import (JOINT_STYLES, add_task_arguments, finish_task, save_figure, task_outputs,
                                         torque_ok, zoom_window)
from armstack.experiments.tasks import check_holding_torque, link_tip, run_loop
from armstack.stack import solve_ilqr, swingup_problem
from armstack.systems import PlantScenario, TrackingController, build_closed_loop, simulate
from armstack.models.progress import progress_bar

UPRIGHT_TOL_Q, UPRIGHT_TOL_V = 0.05, 0.1


CRITERION = (f"upright: |q_i| < {UPRIGHT_TOL_Q} rad and |v_i| < {UPRIGHT_TOL_V} rad/s at the end, "
             "|u| <= limit throughout, for the nominal run and the feedback run on the mismatched plant")


def upright(xf) -> bool:
    """Whether the state xf [4] is within the upright band."""
    nq = len(xf) // 2
    return bool(np.all(np.abs(xf[:nq]) < UPRIGHT_TOL_Q) and np.all(np.abs(xf[nq:]) < UPRIGHT_TOL_V))


def outcome(trace) -> dict:
    """Final-state figures of a run, judged at its last sample."""
    xf, limits = trace.x[-1], trace.torque_limits
    nq = len(xf) // 2
    ratio = float(np.max(np.abs(trace.u_cmd) / limits))
    return {
        "final_time_s": float(trace.t[-1]),
        "final_state": xf,
        "final_angle_error_rad": float(np.max(np.abs(xf[:nq]))),
        "final_speed_rad_s": float(np.max(np.abs(xf[nq:]))),
        "reached": upright(xf) and torque_ok(ratio),
        "max_u_over_limit": ratio,
        "max_applied_u_over_limit": float(np.max(np.abs(trace.u) / limits)),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "swingup", robot=None, seed=False)
    parser.add_argument("--torque-limit", type=cli.positive_float(at_most=cli.MAX_TORQUE_NM), default=0.3, help="|u_i| limit (N·m)")
    cli.add_swingup_plan_arguments(parser)
    # A mismatch, not another robot: up to ten times the modelled mass.
    parser.add_argument("--heavier", type=cli.positive_float(10), default=1.1,
                        help="mass factor of link2 in the mismatched plant, in (0, 10]")
    parser.add_argument("--tracker", choices=("tvlqr", "mpc"), default="tvlqr",
                        help="tvlqr: time-varying LQR + LQR catch; mpc: LTV MPC (OSQP) over a moving window of the plan")
    parser.add_argument("--mpc-horizon", type=cli.count(1, 1000), default=20,
                        help="mpc tracker horizon (steps)")
    parser.add_argument("--mpc-backend", choices=("osqp", "dense", "auto"), default="auto",
                        help="mpc tracker QP backend (osqp: sparse OSQP; dense: condensed QP on DAQP; auto: by size)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    outputs = task_outputs(parser, args, variant=("double_pendulum", args.tracker))
    arm = models.load_arm("double_pendulum", torque_limits=[args.torque_limit] * 2)
    check_holding_torque(parser, arm, np.zeros(arm.nq), goal="the upright goal")
    heavy = models.with_scaled_link(arm, "link2", args.heavier)
    dyn = arm.discretize(args.dt)
    dt = dyn.dt
    # The stabiliser about upright needs no plan: designed first, so that a
    # --dt too coarse for it is a usage error before the plan is paid for.
    try:
        catch = catalogue.stabiliser(dyn, np.zeros(2), catalogue.UPRIGHT)
    except ParameterError as exc:
        parser.error(f"--dt {args.dt:g}: {exc}")

    # 1. Plan, within a margin of the limits so that the feedback has authority left.
    problem = swingup_problem(dyn, N=args.horizon)
    problem = replace(problem, u_lower=args.plan_margin * dyn.u_lower, u_upper=args.plan_margin * dyn.u_upper)
    bar = progress_bar(args.maxiter, "iLQR swing-up", enabled=not args.no_progress, leave=False)
    plan = solve_ilqr(problem, maxiter=args.maxiter,
                      callback=lambda it, rec: (bar.update(1), bar.set_postfix(cost=f"{rec['cost']:.4g}")))
    bar.close()
    T = problem.N * dt

    # 2. Feedback: TVLQR along the plan, LQR stabiliser upright.
    policy = catalogue.tvlqr_policy(dyn, plan.xs, plan.us, catalogue.SWING)
    open_loop = replace(policy, Ks=np.zeros_like(policy.Ks))
    duration = T + args.hold
    x0 = problem.x0

    def tracker():
        if args.tracker == "mpc":
            return catalogue.mpc_tracker(dyn, (plan.xs, plan.us), catalogue.UPRIGHT, N=args.mpc_horizon,
                                         backend=args.mpc_backend)
        return TrackingController(policy, catch=catch, catch_level=50.0)

    name = "MPC tracking" if args.tracker == "mpc" else "TVLQR + LQR catch"
    runs, results = {}, {}
    t0 = time.perf_counter()
    runs[f"feedback ({name})"], loop = run_loop(arm, tracker(), x0=x0, duration=duration, html=outputs.get("html"),
                                                progress=not args.no_progress,
                                                goal=link_tip(arm, np.zeros(arm.nq)))  # upright
    mismatched = PlantScenario(plant_arm=heavy)
    # The open-loop run stops at the plan's end and is judged there: past it
    # there is no plan to apply (holding its last torque would only spin the
    # pendulum up).
    for label, ctrl, length in [
        (f"open loop (plan ends at {T:g} s), link2 x{args.heavier:g}", TrackingController(open_loop), T),
        (f"feedback ({name}), link2 x{args.heavier:g}", tracker(), duration),
    ]:
        runs[label] = simulate(build_closed_loop(arm, ctrl, scenario=mismatched), x0=x0, duration=length,
                               progress=not args.no_progress)
    sim_wall = time.perf_counter() - t0
    for label, tr in runs.items():
        results[label] = outcome(tr)

    summary = {
        "task": "swingup",
        "robot": arm.name,
        "tracker": args.tracker,
        "mpc_backend": args.mpc_backend if args.tracker == "mpc" else None,
        "torque_limits_Nm": arm.torque_limits,
        "static_holding_torque_joint1_Nm": float(abs(arm.gravity([np.pi / 2, 0.0])[0])),
        "plan": {
            "solver": "ilqr",
            "horizon": problem.N,
            "planned_torque_limit_Nm": problem.u_upper,
            "converged": plan.converged,
            "reason": plan.reason,
            "iterations": plan.iterations,
            "cost": plan.cost,
            "wall_time_s": plan.wall_time_s,
            "goal_error": problem.goal_error(plan.xs),
            "reached": upright(plan.xs[-1]) and torque_ok(problem.max_u_over_limit(plan.us)),
            "max_u_over_limit": problem.max_u_over_limit(plan.us),
        },
        "runs": results,
        "open_loop_vs_feedback_final_error_rad": {
            "open_loop": results[f"open loop (plan ends at {T:g} s), link2 x{args.heavier:g}"][
                "final_angle_error_rad"],
            "feedback": results[f"feedback ({name}), link2 x{args.heavier:g}"]["final_angle_error_rad"],
        },
        "simulation_wall_time_s": sim_wall,
        "outputs": outputs,
    }
    p = summary["plan"]
    lines = [f"iLQR plan: solver {'converged' if p['converged'] else 'did NOT converge'} in {p['iterations']} "
             f"iterations, cost {p['cost']:.4f}, {p['wall_time_s']:.2f} s; the plan "
             f"{'ends upright' if p['reached'] else 'MISSES upright'} (|x_N - upright| {p['goal_error']:.3f})"]
    lines += [f"{label:44s} {'upright' if r['reached'] else 'missed '} at t = {r['final_time_s']:.2f} s: "
              f"|q| {r['final_angle_error_rad']:.3f} rad, |v| {r['final_speed_rad_s']:.3f} rad/s, "
              f"max |u|/limit {r['max_u_over_limit']:.2f}" for label, r in results.items()]
    feedback = [r for label, r in results.items() if not label.startswith("open loop")]
    return finish_task(outputs, summary, reached=all(r["reached"] for r in feedback), criterion=CRITERION,
                       lines=lines, plot=lambda path: _plot(path, plan, runs, dt, T))


# What each phase of the iLQR solve is (stack/ilqr.py, ``history[i]["phase"]``).
PHASE_LABELS = {
    "unconstrained": "without the bounds",
    "box": "box-DDP",
    "restart": "from the initial guess, classical rules",
}
PHASE_COLOURS = {"unconstrained": "tab:green", "box": "tab:blue", "restart": "tab:orange"}


def draw_cost_history(ax, history) -> None:
    """The iLQR cost per iteration on ``ax``, one colour per solver phase.

    Each phase (``ILQRResult.history[i]["phase"]``) is drawn in its own
    colour and shaded, and the legend names it; where a phase starts afresh
    (the box phase from the best iterate inside the bounds, the restart from
    the initial guess) a dotted line marks the iteration, so the cost's jump
    there reads as a restart, not as divergence.
    """
    its = np.array([h["iteration"] for h in history], dtype=float)
    costs = np.array([h["cost"] for h in history], dtype=float)
    phases = [h.get("phase", "box") for h in history]
    starts = [k for k in range(len(phases)) if k == 0 or phases[k] != phases[k - 1]]
    for j, k in enumerate(starts):
        end = starts[j + 1] if j + 1 < len(starts) else len(phases)
        phase = phases[k]
        colour = PHASE_COLOURS.get(phase, "tab:grey")
        span = slice(k, end)
        ax.plot(its[span], costs[span], color=colour, marker="o", ms=3,
                markevery=max(1, (end - k) // 8), label=f"{phase}: {PHASE_LABELS.get(phase, phase)}")
        if len(starts) > 1:
            ax.axvspan(its[k] - 0.5, its[end - 1] + 0.5, color=colour, alpha=0.08, lw=0)
        if k:
            ax.axvline(its[k] - 0.5, color=colour, ls=":", lw=1.0)
            ax.annotate(f"{phase} at {its[k]:.0f}", xy=(its[k] - 0.5, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(3, -3), textcoords="offset points", ha="left", va="top", fontsize=7, color=colour)
    finite = costs[np.isfinite(costs) & (costs > 0)]
    if len(finite) and finite.max() / finite.min() >= 10:  # log only across a decade or more
        ax.set_yscale("log")
    ax.set_xlabel("iLQR iteration")
    ax.set_ylabel("cost")
    ax.grid(alpha=0.3)
    # Lower left: under the first phase's plateau, where a solve that converges has no points.
    ax.legend(fontsize=6, loc="lower left", title="solver phase" if len(starts) > 1 else None, title_fontsize=6)


def _plot(path, plan, runs, dt, T):
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, len(runs), figsize=(5.5 * len(runs), 9.5), squeeze=False)
    # The time axis ends where the last run's action does (plus a margin), not
    # after seconds of holding still; the hold is summarised in the titles.
    zoom = zoom_window(runs, share=0.9)
    for col, (label, tr) in enumerate(runs.items()):
        ax_c, ax_q, ax_u = axes[:, col]
        if col == 0:
            draw_cost_history(ax_c, plan.history)
            ax_c.set_title(f"plan: {plan.iterations} iterations, cost {plan.cost:.4g}", fontsize=10)
        else:
            ax_c.axis("off")
        every = max(1, len(tr.t) // 15)
        for i, style in enumerate(JOINT_STYLES[:2]):
            ax_q.plot(tr.t, tr.x[:, i], label=f"q{i + 1}", ms=4, markevery=every, **style)
            ax_u.plot(tr.t, tr.u_cmd[:, i] / tr.torque_limits[i], label=f"u{i + 1}", ms=4, markevery=every, **style)
        t_plan = np.arange(len(plan.xs)) * dt
        ax_q.plot(t_plan, plan.xs[:, 0], color="k", ls=(0, (3, 2)), lw=0.9, label="iLQR plan")
        ax_q.plot(t_plan, plan.xs[:, 1], color="k", ls=(0, (3, 2)), lw=0.9)
        end = min(max(zoom, T + 0.1), float(tr.t[-1])) if zoom is not None else float(tr.t[-1])
        for ax in (ax_q, ax_u):
            ax.axvline(T, color="grey", lw=0.8, ls=":", label="plan ends")
            ax.grid(alpha=0.3)
            ax.set_xlim(0, end)
        xf = tr.x[-1]
        ax_q.set_title("\n".join(textwrap.wrap(f"{label}: ends at |q| {np.max(np.abs(xf[:2])):.3f} rad, "
                                               f"t = {tr.t[-1]:g} s", 52)), fontsize=10)
        ax_q.set_ylabel("q (rad); 0 = upright")
        ax_u.axhline(1, color="k", ls="--", lw=0.8, label="±limit")
        ax_u.axhline(-1, color="k", ls="--", lw=0.8)
        ax_u.set_ylabel("u / limit")
        ax_u.set_xlabel(f"t (s), first {end:.2g} s of {tr.t[-1]:g} s" if end < tr.t[-1] else "t (s)")
        ax_q.legend(fontsize=7, loc="best")
        ax_u.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=4)
    fig.tight_layout()
    save_figure(path, fig, dpi=80)


if __name__ == "__main__":
    main()
