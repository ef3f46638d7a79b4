"""Balance with LQR on the Drake plant: the double pendulum upright, and arms
holding a pose against a torque pulse (LQR vs PD vs MPC).

1. Region of attraction: the double pendulum (torque limits on) is balanced
   upright (q = 0) by the LQR stabiliser (100 Hz, u = u_g - K (x - x_g), u_g =
   g(q_g) = 0 upright; |u| <= --torque-limit) from a grid of initial angles
   (seeded jitter, v = 0).  A start counts as stabilised only when after
   --duration seconds |q| < 0.05 rad and |v| < 0.1 rad/s, and both angles
   stayed within --neighbourhood rad of upright all the way (a start that
   swings through a full turn and comes back by luck does not count).
   Two numbers are reported: the sampled fraction stabilised, and the classic
   estimate, the largest sublevel set {x : x' S x < c} of the LQR cost-to-go
   (S from the Riccati equation) in which every sampled start is stabilised
   (c = the smallest cost-to-go of a failed start); the plot draws that
   level set as a contour over the grid.
2. Disturbance rejection: each of --robots (default UR5 and Panda) holds its
   reference posture under the LQR stabiliser, the PD + gravity block and the
   torque-limited MPC, and the same torque pulse hits each; peak deviation,
   recovery and torque use are compared.

Writes the replay of the stabilised start farthest from upright to --html,
the plot to --plot, the metrics to --json.  Reached when every arm run of
part 2 ends within 1e-3 rad of its pose with |u| <= limit (the region of
attraction is a measurement, not a goal); otherwise the last line says "goal
missed" and the exit status is 1.
"""

from __future__ import annotations

import argparse

import numpy as np
from tqdm import tqdm

from armstack import models
from armstack.experiments import catalogue, cli
from armstack.experiments.report import add_task_arguments, finish_task, save_figure, task_outputs, torque_ok
from armstack.experiments.sweeps import run
from armstack.experiments.tasks import load_arm_or_exit, run_loop
from armstack.stack import metrics
from armstack.systems.controllers import LQRController
from armstack.systems.diagram import build_closed_loop
from armstack.systems.scenario import PlantScenario

#: LQR weights of the balance: the pendulum's, with R = I.
BALANCE = catalogue.Weights(q=10.0, v=1.0, r=1.0)


UPRIGHT_TOL_Q, UPRIGHT_TOL_V = 0.05, 0.1  # rad, rad/s: the final band of a stabilised start
HOLD_TOL = 1e-3  # rad: final joint error of an arm after the pulse
#: Lines that stay apart where they overlap: colour, dash and marker differ.
LINE_STYLES = [dict(color="tab:blue", ls="-", marker="o", ms=4), dict(color="tab:orange", ls="--", marker="s", ms=4),
               dict(color="tab:green", ls=":", marker="^", ms=4), dict(color="tab:red", ls="-.", marker="v", ms=4)]


def region_of_attraction(arm, stabiliser, *, half_width, n, duration, rng, neighbourhood, progress=True):
    """Simulate from an n x n jittered grid of angles.

    A start is stabilised when it ends in the upright band and every angle
    stayed within ``neighbourhood`` rad of upright throughout.  One loop,
    built once, runs every start in a fresh Context.

    Returns:
        (starts [n², 2] rad, ok [n²] bool, max_excursion [n²] rad: the
        largest |q_i(t)| of each run).
    """
    loop = build_closed_loop(arm, LQRController(stabiliser))
    axis = np.linspace(-half_width, half_width, n)
    step = axis[1] - axis[0] if n > 1 else half_width
    starts = np.array([(a, b) for a in axis for b in axis]) + rng.uniform(-0.25, 0.25, (n * n, 2)) * step
    ok = np.zeros(len(starts), dtype=bool)
    excursion = np.zeros(len(starts))
    for i, q0 in enumerate(tqdm(starts, desc="region of attraction", disable=None if progress else True, leave=False)):
        x = run(loop, x0=np.r_[q0, 0.0, 0.0], duration=duration).x
        xf = x[-1]
        excursion[i] = float(np.max(np.abs(x[:, :2])))
        ok[i] = (np.all(np.abs(xf[:2]) < UPRIGHT_TOL_Q) and np.all(np.abs(xf[2:]) < UPRIGHT_TOL_V)
                 and excursion[i] <= neighbourhood)
    return starts, ok, excursion


def sublevel_estimate(stabiliser, starts, ok):
    """The largest level c with every sampled start of cost-to-go below c stabilised.

    Returns (c, values [n]): c is the smallest x' S x over the failed starts
    (inf when none failed), values the cost-to-go of every start (v = 0)."""
    values = np.array([stabiliser.cost_to_go(np.r_[q0, 0.0, 0.0]) for q0 in starts])
    return (float(values[~ok].min()) if (~ok).any() else float("inf")), values


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "balance", robot=None)
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda"], help="arms for the LQR vs PD vs MPC pulse test")
    parser.add_argument("--grid", type=cli.int_range(1), default=15,
                        help="grid points per angle for the region of attraction")
    # Angles wrap at pi: a wider grid covers the same postures twice.
    parser.add_argument("--half-width", type=cli.positive_float(np.pi), default=1.2,
                        help="grid half-width (rad, at most pi)")
    parser.add_argument("--duration", type=cli.positive_float(), default=4.0,
                        help="simulated seconds per balance run")
    parser.add_argument("--torque-limit", type=cli.positive_float(), default=0.3,
                        help="double-pendulum torque limit (N·m); 0.3 is below the largest static "
                             "holding torque (0.75 N·m), so saturation bounds the region of attraction")
    parser.add_argument("--neighbourhood", type=cli.positive_float(), default=2.0,
                        help="a stabilised start keeps both angles within this many rad of upright throughout")
    parser.add_argument("--pulse", type=cli.fraction(), default=0.3,
                        help="arm pulse as a fraction (0..1) of its torque limits")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    for name in args.robots:
        load_arm_or_exit(parser, name)
    outputs = task_outputs(parser, args, variant="lqr")
    rng = np.random.default_rng(args.seed)

    # 1. Double pendulum region of attraction.
    dp = models.load_arm("double_pendulum", torque_limits=[args.torque_limit] * 2)
    st = catalogue.stabiliser(dp.discretize(0.01), np.zeros(2), BALANCE)  # upright, at 100 Hz
    starts, ok, excursion = region_of_attraction(dp, st, half_width=args.half_width, n=args.grid,
                                                 duration=args.duration, rng=rng, neighbourhood=args.neighbourhood,
                                                 progress=not args.no_progress)
    level, values = sublevel_estimate(st, starts, ok)
    inside = values < level
    # Replay: the stabilised start farthest from upright.
    demo_q0 = starts[ok][np.argmax(np.linalg.norm(starts[ok], axis=1))] if ok.any() else np.array([0.1, -0.1])
    dp_trace, _ = run_loop(dp, LQRController(st), x0=np.r_[demo_q0, 0, 0], duration=args.duration,
                           html=outputs.get("html"))

    # 2. Arms: LQR vs PD against the same torque pulse.
    pulse_results = {name: arm_pulse(load_arm_or_exit(parser, name), args.pulse) for name in args.robots}

    summary = {
        "task": "balance",
        "seed": args.seed,
        "double_pendulum": {
            "torque_limits_Nm": dp.torque_limits,
            "K": st.K,
            "controller_period_s": st.dt,
            "grid": args.grid,
            "half_width_rad": args.half_width,
            "samples": len(starts),
            "neighbourhood_rad": args.neighbourhood,
            "fraction_stabilised": float(ok.mean()),
            "S": st.S,
            "sublevel_level": level,
            "fraction_inside_sublevel_set": float(inside.mean()),
            "max_excursion_rad": excursion,
            "stabilised_starts": starts[ok],
            "failed_starts": starts[~ok],
            "replay_start_q": demo_q0,
            "replay_final_state": dp_trace.x[-1],
            "replay_max_u_over_limit": float(np.max(np.abs(dp_trace.u_cmd) / dp_trace.torque_limits)),
        },
        "arm_pulse": {
            name: {
                "pulse": r["pulse"],
                "runs": {k: {kk: vv for kk, vv in v.items() if kk != "trace"} for k, v in r["runs"].items()},
            }
            for name, r in pulse_results.items()
        },
        "outputs": outputs,
    }
    lines = [f"double pendulum upright: {100 * ok.mean():.1f} % of {len(starts)} starts stabilised "
             f"(|q0| <= {args.half_width} rad, staying within {args.neighbourhood:g} rad, "
             f"limits {dp.torque_limits.tolist()} N·m)",
             f"  sublevel-set estimate: x'Sx < {level:.4g} holds {100 * inside.mean():.1f} % of the starts, "
             "all stabilised" if np.isfinite(level) else
             "  sublevel-set estimate: no sampled start failed; the grid does not bound it"]
    lines += [f"{name:6s} {label:10s}: peak deviation {r['peak_deviation_rad']:.3f} rad, "
              f"final error {r['final_error_rad']:.1e} rad, max |u|/limit {r['max_u_over_limit']:.2f}"
              for name, res in summary["arm_pulse"].items() for label, r in res["runs"].items()]
    reached = all(r["final_error_rad"] < HOLD_TOL and torque_ok(r["max_u_over_limit"])
                  for res in summary["arm_pulse"].values() for r in res["runs"].values())
    criterion = (f"every arm run ends within {HOLD_TOL:g} rad of its pose after the pulse, |u| <= limit "
                 "throughout (the region of attraction is measured, not required)")
    return finish_task(outputs, summary, reached=reached, criterion=criterion, lines=lines,
                       plot=lambda path: _plot(path, starts, ok, pulse_results, summary, st))


def arm_pulse(arm, pulse_fraction: float) -> dict:
    """LQR (1 kHz), PD + gravity (1 kHz) and torque-limited MPC (100 Hz) hold
    the arm's reference posture; the same pulse hits each.  Returns
    {"pulse": ..., "runs": {label: figures and trace}}."""
    x_ref, _ = arm.equilibrium(arm.reference_q)
    pulse = catalogue.torque_pulse(arm, pulse_fraction)
    blocks = catalogue.blocks_for(arm, x_ref, catalogue.ARM_HOLD, names=("LQR", "PD", "MPC"))
    labels = {"LQR": "LQR", "PD": "PD + g(q)", "MPC": "MPC (100 Hz)"}
    runs = {}
    for name, (block, ref) in blocks.items():
        loop = build_closed_loop(arm, block, scenario=PlantScenario(disturbances=(pulse,)), reference=ref,
                                 log_period=0.001)
        trace = run(loop, x0=x_ref, duration=2.0)
        dev = np.max(np.abs(trace.x[:, : arm.nq] - x_ref[: arm.nq]), axis=1)
        out = np.nonzero(dev > 1e-3)[0]
        recovered = len(out) and out[-1] + 1 < len(trace.t)
        runs[labels[name]] = {
            "trace": trace,
            "peak_deviation_rad": float(dev.max()),
            "recovery_time_s": float(trace.t[out[-1] + 1] - (pulse.start + pulse.duration)) if recovered else None,
            "final_error_rad": float(dev[-1]),
            "max_u_over_limit": metrics.max_torque_ratio(trace.u_cmd, trace.torque_limits),
            "saturated_fraction": metrics.saturated_fraction(trace.u_cmd, trace.torque_limits),
            "effort": metrics.effort(trace.t, trace.u_cmd),
        }
    return {"pulse": {"start_s": pulse.start, "duration_s": pulse.duration, "tau_Nm": pulse.tau}, "runs": runs,
            "x_ref": x_ref, "nq": arm.nq}


def _plot(path, starts, ok, pulse_results, summary, stabiliser):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 1 + len(pulse_results), figsize=(5.5 * (1 + len(pulse_results)), 5))
    ax0 = axes[0]
    ax0.scatter(*starts[ok].T, c="tab:green", s=25, label="stabilised")
    ax0.scatter(*starts[~ok].T, c="tab:red", marker="x", s=25, label="not stabilised")
    ax0.set_xlabel("q1(0) (rad)")
    ax0.set_ylabel("q2(0) (rad)")
    ax0.set_aspect("equal")
    dp = summary["double_pendulum"]
    level = dp["sublevel_level"]
    if np.isfinite(level):
        h = dp["half_width_rad"] * 1.1
        g = np.linspace(-h, h, 121)
        V = np.array([[stabiliser.cost_to_go(np.r_[a, b, 0.0, 0.0]) for a in g] for b in g])
        ax0.contour(g, g, V, levels=[level], colors="tab:blue", linewidths=1.5)
        ax0.plot([], [], color="tab:blue", label=f"x'Sx = {level:.3g} (every start inside stabilised)")
    ax0.set_title(f"double pendulum upright, LQR:\n{100 * dp['fraction_stabilised']:.0f} % of starts stabilised, "
                  f"{100 * dp['fraction_inside_sublevel_set']:.0f} % inside the level set", fontsize=10)
    ax0.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), fontsize=7, ncol=2)
    for ax, (name, res) in zip(axes[1:], pulse_results.items()):
        nq, x_ref = res["nq"], res["x_ref"]
        for (label, r), style in zip(res["runs"].items(), LINE_STYLES):
            tr = r["trace"]
            ax.plot(tr.t, 1e3 * np.max(np.abs(tr.x[:, :nq] - x_ref[:nq]), axis=1), label=label, markevery=0.1,
                    **style)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("max joint deviation (mrad)")
        ax.set_title(f"{name}: torque pulse, LQR vs PD vs MPC", fontsize=10)
        ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(path, fig, dpi=90)


if __name__ == "__main__":
    main()
