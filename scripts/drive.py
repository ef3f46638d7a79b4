"""The seed's mobile-robot example: a unicycle driven to a goal, by the
proportional drive-to-goal controller, by iLQR (planned, tracked with TVLQR)
and by MPC (OSQP, linear time-varying about its previous solution), all with
|v| <= --v-max and |omega| <= --omega-max, on a Drake plant LeafSystem.

From --starts seeded start poses (plus one facing exactly away from the
goal), each controller drives to --goal; writes a replay of the first start
(one box per controller) to --html, the paths of all runs to --plot and the
metrics (final distance, time to arrive, max |v|, |omega|) to --json.
Reached when every controller ends within 0.05 m of the goal from every
start, within the speed limits; otherwise the last line says "goal missed"
and the exit status is 1.
"""

from __future__ import annotations

import argparse

import numpy as np

from armstack.experiments import cli
from armstack.experiments.report import add_output_arguments, finish_task, save_figure, task_outputs
from armstack.models import Unicycle
from armstack.stack import MPC, DriveToGoal, solve_ilqr, tvlqr, unicycle_problem
from armstack.systems import DriveController, MPCController, TrackingController, simulate_unicycle, write_unicycle_replay


ARRIVE_M = 0.05  # m: distance at which the unicycle has arrived


class GoalMPC(MPCController):
    """MPC regulating to a fixed goal pose, relinearised about its previous solution."""

    def __init__(self, mpc, goal):
        super().__init__(mpc, period=mpc.dyn.dt, name="mpc")
        self._xs_ref = np.tile(goal, (mpc.N + 1, 1))
        self._us_ref = np.zeros((mpc.N, 2))

    def reference_window(self, t):
        return self._xs_ref, self._us_ref


def controllers(unicycle, x0, goal, args):
    drive = DriveToGoal(tuple(goal[:2]), k_r=1.0, k_theta=3.0, v_max=args.v_max, omega_max=args.omega_max)
    problem = unicycle_problem(unicycle, x0, goal, N=int(round(args.duration * 0.8 / unicycle.dt)))
    plan = solve_ilqr(problem)
    policy = tvlqr(unicycle, plan.xs, plan.us, np.diag([10.0, 10.0, 1.0]) * unicycle.dt, 0.1 * np.eye(2) * unicycle.dt,
                   np.diag([100.0, 100.0, 1.0]))
    mpc = MPC(unicycle, N=40, Q=np.diag([10.0, 10.0, 0.01]), R=0.1 * np.eye(2), P=np.diag([1e3, 1e3, 1.0]),
              mode="ltv", linearize_about="previous", x_goal=goal)
    return {"proportional": DriveController(drive, period=unicycle.dt),
            "iLQR + TVLQR": TrackingController(policy), "MPC": GoalMPC(mpc, goal)}, plan


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    parser.add_argument("--goal", type=cli.finite_float(at_most=cli.MAX_LENGTH), nargs=3, default=(1.5, 1.0, 0.0),
                        help="goal pose x y theta (m, m, rad)")
    parser.add_argument("--starts", type=cli.count(0, 1000), default=4,
                        help="seeded random start poses besides the one facing away from the goal")
    parser.add_argument("--duration", type=cli.duration(), default=8.0,
                        help="simulated seconds per run")
    parser.add_argument("--v-max", type=cli.positive_float(at_most=cli.MAX_RATE), default=1.0, help="speed limit (m/s)")
    parser.add_argument("--omega-max", type=cli.positive_float(at_most=cli.MAX_RATE), default=2.0, help="turn-rate limit (rad/s)")
    add_output_arguments(parser)
    parser.add_argument("--seed", type=cli.seed, default=0, help="seed of the random start poses")
    args = parser.parse_args(argv)
    outputs = task_outputs(parser, args, variant=("unicycle", "all"))
    unicycle = Unicycle(0.05, v_max=args.v_max, omega_max=args.omega_max)
    goal = np.asarray(args.goal, dtype=float)
    rng = np.random.default_rng(args.seed)
    # One start facing exactly away from the goal, then seeded random ones.
    away = np.arctan2(-goal[1], -goal[0])
    starts = [np.array([0.0, 0.0, away])] + [np.r_[rng.uniform(-1.5, 1.5, 2), rng.uniform(-np.pi, np.pi)]
                                              for _ in range(args.starts)]
    results, first_runs, paths = [], {}, {}
    for i, x0 in enumerate(starts):
        blocks, plan = controllers(unicycle, x0, goal, args)
        for name, block in blocks.items():
            tr = simulate_unicycle(block, x0=x0, duration=args.duration, unicycle=unicycle)
            dist = np.hypot(*(tr.x[:, :2] - goal[:2]).T)
            arrived = np.nonzero(dist < ARRIVE_M)[0]
            results.append({"start": x0, "controller": name, "final_distance_m": float(dist[-1]),
                            "time_to_arrive_s": float(tr.t[arrived[0]]) if len(arrived) else None,
                            "max_abs_v": float(np.max(np.abs(tr.u[:, 0]))),
                            "max_abs_omega": float(np.max(np.abs(tr.u[:, 1]))),
                            "within_limits": bool(np.all(np.abs(tr.u_cmd) <= unicycle.u_upper + 1e-9))})
            paths.setdefault(name, []).append(tr.x[:, :2])
            if i == 0:
                first_runs[name] = tr
    summary = {"task": "drive", "goal": goal, "v_max": args.v_max, "omega_max": args.omega_max,
               "runs": results, "outputs": outputs}
    if "html" in outputs:
        write_unicycle_replay(outputs["html"], first_runs, goal)
    lines = []
    for name in paths:
        rs = [r for r in results if r["controller"] == name]
        lines.append(f"{name:14s} worst final distance {max(r['final_distance_m'] for r in rs):.4f} m over "
                     f"{len(rs)} starts, limits respected: {all(r['within_limits'] for r in rs)}")
    reached = all(r["final_distance_m"] < ARRIVE_M and r["within_limits"] for r in results)
    criterion = f"every controller from every start ends within {ARRIVE_M:g} m of the goal, within |v|, |omega| limits"
    return finish_task(outputs, summary, reached=reached, criterion=criterion, lines=lines,
                       plot=lambda path: _plot(path, paths, starts, goal))


def _plot(path, paths, starts, goal):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 6))
    styles = [dict(color="tab:blue", ls="-"), dict(color="tab:orange", ls="--"), dict(color="tab:green", ls=":")]
    for (name, ps), style in zip(paths.items(), styles):
        for j, p in enumerate(ps):
            ax.plot(p[:, 0], p[:, 1], lw=1.8, label=name if j == 0 else None, **style)
    for x0 in starts:
        ax.arrow(x0[0], x0[1], 0.15 * np.cos(x0[2]), 0.15 * np.sin(x0[2]), head_width=0.05, color="k")
    ax.plot(goal[0], goal[1], "r*", ms=15, label="goal")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("unicycle drive-to-goal:\npaths of the three controllers from the same starts", fontsize=10)
    save_figure(path, fig, dpi=80)


if __name__ == "__main__":
    main()
