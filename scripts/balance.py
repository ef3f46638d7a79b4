"""Balance with LQR on the Drake plant: the double pendulum upright, and arms
holding a pose against a torque pulse (LQR vs PD).

1. Region of attraction: the double pendulum (torque limits on) is balanced
   upright (q = 0) by the LQR stabiliser (100 Hz, u = u_g - K (x - x_g), u_g =
   g(q_g) = 0 upright; |u| <= --torque-limit, 0.3 N·m by default) from a grid of
   initial angles (seeded jitter, v = 0).  A
   start counts as stabilised when after --duration seconds |q| < 0.05 rad and
   |v| < 0.1 rad/s.  Reports the fraction stabilised and plots the grid.
2. Disturbance rejection: each of --robots (default UR5 and Panda) holds its
   reference posture under the LQR stabiliser, the PD + gravity block and the
   torque-limited MPC, and the same torque pulse hits each; peak deviation,
   recovery and torque use are compared.

Writes the replay of one balance run to --html, the plot to --plot, the
metrics to --json.
"""

from __future__ import annotations

import argparse

import numpy as np
from tqdm import tqdm

from armstack import models
from armstack.experiments import catalogue, cli
from armstack.experiments.report import add_task_arguments, finish_task, save_figure, task_outputs
from armstack.experiments.sweeps import run
from armstack.experiments.tasks import load_arm_or_exit, run_loop
from armstack.stack import metrics
from armstack.systems.controllers import LQRController
from armstack.systems.diagram import build_closed_loop
from armstack.systems.scenario import PlantScenario

#: LQR weights of the balance: the pendulum's, with R = I.
BALANCE = catalogue.Weights(q=10.0, v=1.0, r=1.0)


def region_of_attraction(arm, stabiliser, *, half_width, n, duration, rng, progress=True):
    """Simulate from an n x n jittered grid of angles; returns (starts [n², 2], ok [n²]).

    One loop, built once, runs every start in a fresh Context."""
    loop = build_closed_loop(arm, LQRController(stabiliser))
    axis = np.linspace(-half_width, half_width, n)
    step = axis[1] - axis[0] if n > 1 else half_width
    starts = np.array([(a, b) for a in axis for b in axis]) + rng.uniform(-0.25, 0.25, (n * n, 2)) * step
    ok = np.zeros(len(starts), dtype=bool)
    for i, q0 in enumerate(tqdm(starts, desc="region of attraction", disable=None if progress else True, leave=False)):
        xf = run(loop, x0=np.r_[q0, 0.0, 0.0], duration=duration).x[-1]
        ok[i] = np.all(np.abs(xf[:2]) < 0.05) and np.all(np.abs(xf[2:]) < 0.1)
    return starts, ok


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_task_arguments(parser, "balance", robot=None)
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda"], help="arms for the LQR-vs-PD pulse test")
    parser.add_argument("--grid", type=cli.int_range(1), default=15,
                        help="grid points per angle for the region of attraction")
    # Angles wrap at pi: a wider grid covers the same postures twice.
    parser.add_argument("--half-width", type=cli.positive_float(np.pi), default=1.2,
                        help="grid half-width (rad, at most pi)")
    parser.add_argument("--duration", type=cli.positive_float(), default=4.0,
                        help="simulated seconds per balance run")
    parser.add_argument("--torque-limit", type=cli.positive_float(), default=0.3,
                        help="double-pendulum torque limit (N·m); the default 0.3 is below the largest static "
                             "holding torque (0.75 N·m), so saturation bounds the region of attraction")
    parser.add_argument("--pulse", type=cli.fraction(), default=0.3,
                        help="arm pulse as a fraction (0..1) of its torque limits")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    for name in args.robots:
        load_arm_or_exit(parser, name)
    outputs = task_outputs(parser, args)
    rng = np.random.default_rng(args.seed)

    # 1. Double pendulum region of attraction.
    dp = models.load_arm("double_pendulum", torque_limits=[args.torque_limit] * 2)
    st = catalogue.stabiliser(dp.discretize(0.01), np.zeros(2), BALANCE)  # upright, at 100 Hz
    starts, ok = region_of_attraction(dp, st, half_width=args.half_width, n=args.grid, duration=args.duration,
                                      rng=rng, progress=not args.no_progress)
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
            "fraction_stabilised": float(ok.mean()),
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
             f"(|q0| <= {args.half_width} rad, limits {dp.torque_limits.tolist()} N·m)"]
    lines += [f"{name:6s} {label:10s}: peak deviation {r['peak_deviation_rad']:.3f} rad, "
              f"final error {r['final_error_rad']:.1e} rad, max |u|/limit {r['max_u_over_limit']:.2f}"
              for name, res in summary["arm_pulse"].items() for label, r in res["runs"].items()]
    return finish_task(outputs, summary, lines=lines,
                       plot=lambda path: _plot(path, starts, ok, pulse_results, summary))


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


def _plot(path, starts, ok, pulse_results, summary):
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
    frac = summary["double_pendulum"]["fraction_stabilised"]
    ax0.set_title(f"double pendulum upright, LQR: {100 * frac:.0f} % stabilised")
    ax0.legend(loc="upper right", fontsize=8)
    for ax, (name, res) in zip(axes[1:], pulse_results.items()):
        nq, x_ref = res["nq"], res["x_ref"]
        for label, r in res["runs"].items():
            tr = r["trace"]
            ax.plot(tr.t, 1e3 * np.max(np.abs(tr.x[:, :nq] - x_ref[:nq]), axis=1), label=label)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("max joint deviation (mrad)")
        ax.set_title(f"{name}: torque pulse, LQR vs PD vs MPC")
        ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(path, fig, dpi=90)


if __name__ == "__main__":
    main()
