"""Acrobot swing-up: iLQR plans it with the elbow torque alone, time-varying
LQR executes it on the Drake plant, the LQR stabiliser catches it upright.

The arm is Drake's own examples/acrobot/Acrobot.urdf, as shipped (armstack
carries a copy): two links, the shoulder passive, the elbow driven (its
<transmission>), viscous damping 0.1 N·m·s/rad on both joints (honoured by
the model and the plant alike).  x = [q_shoulder, q_elbow, v_shoulder,
v_elbow], u = [tau_elbow] (nu = 1 < nv = 2); q = 0 hangs down, upright is
q = (pi, 0).

iLQR (box-constrained) plans hanging -> upright over --horizon knots of --dt
(0.01 s) within --plan-margin (90 %) of the elbow's --torque-limit (20 N·m),
on the RK4 discretisation (--integrator): the semi-implicit Euler plan is
not one the continuous acrobot can follow with the elbow alone (tracked by
the same TVLQR it arrives about 0.1 rad off upright at dt = 0.01 s, still
0.02 rad at dt = 0.002 s), while the RK4 plan is followed to about 1e-6 rad;
the RK4 plan starts from the Euler plan of the same problem (compiled
kernels, a fraction of a second), which takes it to the same optimum in a
fifth of the iterations it needs from rest (about 2 s instead of 17 s);
the plan is executed on the continuous Drake MultibodyPlant by a tracking
block at the plan's rate, u = u_k - K_k (x - x_k) with TVLQR gains along the
plan, which hands over to the LQR stabiliser about upright inside its basin
(the cost-to-go level on which the LQR law reaches the planned torque bound,
``catch_level``).
The task is reached when the run ends within 0.05 rad of upright with
|v| < 0.1 rad/s after --hold seconds, and the elbow torque stayed within its
limit throughout; otherwise the last line says "goal missed" and the exit
status is 1.  The plan's "converged" (iLQR stopped at a stationary point) is
reported apart from whether the plan itself ends upright.

Writes the replay to --html, a plot (iLQR cost per iteration, q against the
plan, the elbow torque against its limit) to --plot, metrics to --json.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from armstack import models
from armstack.errors import ParameterError
from armstack.experiments import catalogue, cli
from armstack.experiments.report import add_task_arguments, finish_task, save_figure, task_outputs, torque_ok
from armstack.experiments.tasks import check_holding_torque, link_tip, run_loop
from armstack.stack import solve_ilqr, swingup_problem
from armstack.systems import TrackingController
from armstack.models.progress import progress_bar

UPRIGHT_Q = np.array([np.pi, 0.0])
UPRIGHT_TOL_Q, UPRIGHT_TOL_V = 0.05, 0.1

CRITERION = (f"upright: |q - (pi, 0)| < {UPRIGHT_TOL_Q} rad and |v| < {UPRIGHT_TOL_V} rad/s at the end, "
             "|u_elbow| <= limit throughout, on the Drake plant")

#: The acrobot about upright (Q on [q; v], R on the elbow torque).
UPRIGHT = catalogue.Weights(q=10.0, v=1.0, r=0.1)
#: The acrobot tracking its swing-up plan.
SWING = catalogue.Weights(q=100.0, v=10.0, r=0.1)


def upright_error(xf) -> tuple[float, float]:
    """(max |q - upright| rad, max |v| rad/s) of a state xf [4], angles wrapped."""
    dq = np.angle(np.exp(1j * (xf[:2] - UPRIGHT_Q)))
    return float(np.max(np.abs(dq))), float(np.max(np.abs(xf[2:])))


def upright(xf) -> bool:
    dq, v = upright_error(xf)
    return dq < UPRIGHT_TOL_Q and v < UPRIGHT_TOL_V


def catch_level(st, u_max: float) -> float:
    """The stabiliser's basin level: the largest L such that u = u_g - K dx
    stays within |u| <= u_max on the whole ellipsoid dx' S dx <= L, i.e.
    L = (u_max - |u_g|)^2 / (K S^-1 K') (one input), so the catch never saturates."""
    K = st.K[0]
    return float((u_max - abs(st.u_goal[0])) ** 2 / (K @ np.linalg.solve(st.S, K)))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "acrobot", robot=None, seed=False)
    parser.add_argument("--torque-limit", type=cli.positive_float(at_most=cli.MAX_TORQUE_NM), default=20.0,
                        help="|u_elbow| limit (N·m)")
    cli.add_swingup_plan_arguments(parser)
    parser.add_argument("--integrator", choices=models.INTEGRATORS, default="rk4",
                        help="discretisation of the plan, the tracker and the stabiliser")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    outputs = task_outputs(parser, args, variant=("tvlqr", args.integrator))
    arm = models.load_arm("acrobot", torque_limits=[args.torque_limit])
    check_holding_torque(parser, arm, UPRIGHT_Q, goal="the upright goal")
    dyn = arm.discretize(args.dt, args.integrator)
    dt = dyn.dt
    # The stabiliser about upright needs no plan: designed first, so that a
    # --dt too coarse for it is a usage error before the plan is paid for.
    try:
        catch = catalogue.stabiliser(dyn, UPRIGHT_Q, UPRIGHT)
    except ParameterError as exc:
        parser.error(f"--dt {args.dt:g}: {exc}")

    # 1. Plan hanging -> upright with the elbow alone, within a margin of its limit.
    x0 = np.zeros(arm.nq + arm.nv)
    problem = swingup_problem(dyn, N=args.horizon, q_goal=UPRIGHT_Q, x0=x0)
    problem = replace(problem, u_lower=args.plan_margin * dyn.u_lower, u_upper=args.plan_margin * dyn.u_upper,
                      name="acrobot_swingup")
    bar = progress_bar(args.maxiter, "iLQR swing-up", enabled=not args.no_progress, leave=False)

    def progress(it, rec):
        bar.update(1)
        bar.set_postfix(cost=f"{rec['cost']:.4g}")

    guess = None
    if args.integrator != "semi_implicit_euler":
        # The compiled semi-implicit Euler plan (same knots, same bounds) is the initial guess: from it
        # the RK4 iLQR, whose derivatives go through Pinocchio knot by knot, needs a fifth of the
        # iterations it needs from rest, to the same optimum (docs: 34 vs 161 at the defaults).
        euler = replace(problem, dynamics=arm.discretize(args.dt, "semi_implicit_euler"))
        guess = solve_ilqr(euler, maxiter=args.maxiter, callback=progress)
        bar.reset()
    plan = solve_ilqr(problem, None if guess is None else guess.us, maxiter=args.maxiter, callback=progress)
    bar.close()
    T = problem.N * dt

    # 2. Feedback: TVLQR along the plan, handing over to LQR about upright.
    policy = catalogue.tvlqr_policy(dyn, plan.xs, plan.us, SWING)
    level = catch_level(catch, args.plan_margin * arm.torque_limits[0])
    tracker = TrackingController(policy, catch=catch, catch_level=level)
    trace, _ = run_loop(arm, tracker, x0=x0, duration=T + args.hold, html=outputs.get("html"),
                        progress=not args.no_progress, goal=link_tip(arm, UPRIGHT_Q))

    xf = trace.x[-1]
    dq, v = upright_error(xf)
    ratio = float(np.max(np.abs(trace.u_cmd) / trace.torque_limits))
    plan_ratio = problem.max_u_over_limit(plan.us)
    plan_dq, plan_v = upright_error(plan.xs[-1])
    run = {
        "final_time_s": float(trace.t[-1]),
        "final_state": xf,
        "final_angle_error_rad": dq,
        "final_speed_rad_s": v,
        "max_u_over_limit": ratio,
        "max_applied_u_over_limit": float(np.max(np.abs(trace.u) / trace.torque_limits)),
        "max_abs_u_Nm": float(np.max(np.abs(trace.u_cmd))),
        "reached": upright(xf) and torque_ok(ratio),
    }
    summary = {
        "task": "acrobot",
        "robot": arm.name,
        "actuated_joints": list(arm.actuated_joints),
        "torque_limits_Nm": arm.torque_limits,
        "damping_Nms_per_rad": arm.damping,
        "plan": {
            "solver": "ilqr",
            "horizon": problem.N,
            "dt_s": dt,
            "integrator": args.integrator,
            "planned_torque_limit_Nm": problem.u_upper,
            "converged": plan.converged,
            "reason": plan.reason,
            "iterations": plan.iterations,
            "cost": plan.cost,
            "wall_time_s": plan.wall_time_s,
            "initial_guess": {"plan": "zero torque"} if guess is None else {
                "plan": "semi_implicit_euler", "iterations": guess.iterations, "cost": guess.cost,
                "wall_time_s": guess.wall_time_s},
            "goal_error": problem.goal_error(plan.xs),
            "final_angle_error_rad": plan_dq,
            "final_speed_rad_s": plan_v,
            "max_abs_u_Nm": float(np.max(np.abs(plan.us))),
            "max_u_over_limit": plan_ratio,
            "reached": plan_dq < UPRIGHT_TOL_Q and plan_v < UPRIGHT_TOL_V and torque_ok(plan_ratio),
        },
        "catch_level": level,
        "run": run,
        "outputs": outputs,
    }
    p = summary["plan"]
    lines = [
        f"iLQR plan (elbow only, |u| <= {problem.u_upper[0]:.3g} N·m): solver "
        f"{'converged' if p['converged'] else 'did NOT converge'} in {p['iterations']} iterations, cost "
        f"{p['cost']:.4f}, {p['wall_time_s']:.2f} s{_guess_note(guess)}; the plan {'ends upright' if p['reached'] else 'MISSES upright'} "
        f"(|q - up| {plan_dq:.4f} rad, |v| {plan_v:.4f} rad/s, max |u| {p['max_abs_u_Nm']:.2f} N·m)",
        f"Drake plant, TVLQR + LQR catch: {'upright' if run['reached'] else 'missed'} at t = "
        f"{run['final_time_s']:.2f} s: |q - up| {dq:.4f} rad, |v| {v:.4f} rad/s, max |u|/limit {ratio:.2f}",
    ]
    return finish_task(outputs, summary, reached=run["reached"], criterion=CRITERION, lines=lines,
                       plot=lambda path: _plot(path, plan, trace, dt, T, arm))


def _guess_note(guess) -> str:
    return "" if guess is None else (f" from the semi-implicit Euler plan ({guess.iterations} iterations, "
                                     f"{guess.wall_time_s:.2f} s)")


def _plot(path, plan, trace, dt, T, arm):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_c, ax_q, ax_u) = plt.subplots(3, 1, figsize=(7, 9))
    ax_c.semilogy([h["cost"] for h in plan.history])
    ax_c.set_xlabel("iLQR iteration")
    ax_c.set_ylabel("cost")
    ax_c.set_title(f"plan: {plan.iterations} iterations, cost {plan.cost:.3f}")
    t_plan = np.arange(len(plan.xs)) * dt
    for i, name in enumerate(arm.joint_names):
        ax_q.plot(trace.t, trace.x[:, i], label=f"{name} (Drake plant)")
        ax_q.plot(t_plan, plan.xs[:, i], "k--", lw=0.8, label="plan" if i == 0 else None)
    ax_q.axhline(np.pi, color="grey", lw=0.6)
    ax_q.axvline(T, color="grey", lw=0.6)
    ax_q.set_ylabel("q (rad); upright = (pi, 0)")
    ax_q.legend(fontsize=7)
    ax_u.plot(trace.t, trace.u_cmd[:, 0], label="elbow torque (commanded)")
    ax_u.plot(t_plan[:-1], plan.us[:, 0], "k--", lw=0.8, label="plan")
    for s in (1, -1):
        ax_u.axhline(s * arm.torque_limits[0], color="k", ls=":", lw=0.8)
    ax_u.set_ylabel("u (N·m)")
    ax_u.set_xlabel("t (s)")
    ax_u.legend(fontsize=7)
    fig.tight_layout()
    save_figure(path, fig, dpi=80)


if __name__ == "__main__":
    main()
