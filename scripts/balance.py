"""Balance with LQR on the Drake plant: the double pendulum upright, and arms
holding a pose against a torque pulse (LQR vs PD vs MPC).

1. Region of attraction: the double pendulum (torque limits on) is balanced
   upright (q = 0) by the LQR stabiliser (100 Hz, u = u_g - K (x - x_g), u_g =
   g(q_g) = 0 upright; the block clips at --torque-limit) from a grid of
   initial angles (--grid x --grid points over +-(--half-width) rad, seeded
   jitter of a quarter step, v = 0).  A start counts as stabilised only when
   after --duration seconds |q| < 0.05 rad and |v| < 0.1 rad/s, both angles
   stayed within --neighbourhood rad of upright all the way (a start that
   swings through a full turn and comes back by luck does not count), and
   the torques it ran on, commanded and applied at the plant, were checked
   against the limits (max |u_i| / limit_i <= 1 in the logged trace, rather
   than trusting the clipping).
   Two numbers are reported: the sampled fraction stabilised, and the classic
   estimate, the largest sublevel set {x : x' S x < c} of the LQR cost-to-go
   (S from the discrete Riccati equation) in which every sampled start is
   stabilised: c = the smallest cost-to-go of a failed start.  The sublevel
   set is taken on the v = 0 slice, where the starts lie: the ellipse
   {q : [q, 0]' S [q, 0] < c} in the (q1, q2) plane, reported as the share
   of the grid's starts inside it and drawn as a contour over the grid; the
   grid says nothing about starts with v != 0.  The largest level within
   which no start even reached the torque limit (the linear, unsaturated
   region) is reported and drawn beside it.
2. Disturbance rejection: each of --robots (default UR5 and Panda) holds its
   reference posture under the LQR stabiliser, the PD + gravity block and the
   torque-limited MPC, and the same torque pulse hits each; peak deviation,
   recovery and torque use are compared.

Writes the replay of the stabilised start of largest cost-to-go to --html,
the plot to --plot, the metrics to --json (every start with its outcome).
--readme regenerates the README's balance numbers, docs/balance.png and
docs/balance.json at the default options.  Reached when every arm run of
part 2 ends within 1e-3 rad of its pose with |u| <= limit (the region of
attraction is a measurement, not a goal); otherwise the last line says "goal
missed" and the exit status is 1.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from armstack import models
from armstack.experiments import catalogue, cli
from armstack.experiments.report import (add_task_arguments, finish_task, jsonable, save_figure, task_outputs,
                                         torque_ok, transient_end)
from armstack.experiments.sweeps import run
from armstack.experiments.tasks import link_tip, load_arm_or_exit, run_loop
from armstack.models.files import atomic_write_text
from armstack.stack import metrics
from armstack.systems import LQRController, PlantScenario, build_closed_loop
from armstack.models.progress import progress_bar

#: LQR weights of the balance: the pendulum's, with R = I.
BALANCE = catalogue.Weights(q=10.0, v=1.0, r=1.0)


ROOT = Path(__file__).resolve().parents[1]
README, DOCS = ROOT / "README.md", ROOT / "docs"
README_BEGIN, README_END = "<!-- balance.py --readme: begin -->", "<!-- balance.py --readme: end -->"
UPRIGHT_TOL_Q, UPRIGHT_TOL_V = 0.05, 0.1  # rad, rad/s: the final band of a stabilised start
HOLD_TOL = 1e-3  # rad: final joint error of an arm after the pulse
#: Lines that stay apart where they overlap: colour, dash and marker differ.
LINE_STYLES = [dict(color="tab:blue", ls="-", marker="o", ms=4), dict(color="tab:orange", ls="--", marker="s", ms=4),
               dict(color="tab:green", ls=":", marker="^", ms=4), dict(color="tab:red", ls="-.", marker="v", ms=4)]


def grid_starts(half_width: float, n: int, rng) -> np.ndarray:
    """[n², 2] rad: an n x n grid over [-half_width, half_width]², each point
    jittered by up to a quarter of the grid step (``rng``, uniform)."""
    axis = np.linspace(-half_width, half_width, n)
    step = axis[1] - axis[0] if n > 1 else half_width
    return np.array([(a, b) for a in axis for b in axis]) + rng.uniform(-0.25, 0.25, (n * n, 2)) * step


def judge_start(trace, neighbourhood: float) -> dict:
    """The outcome of one balance run from rest.

    Returns {"ok": stabilised, "max_excursion_rad": the largest |q_i(t)|,
    "max_u_over_limit": the largest |u_i| / limit_i of the commanded and the
    applied torques, "final_state": [4]}.  ``ok``: the final state in the
    upright band, the excursion within ``neighbourhood`` and the torque
    ratio <= 1 (checked on the trace, not assumed from the clipping)."""
    xf = trace.x[-1]
    excursion = float(np.max(np.abs(trace.x[:, :2])))
    ratio = max(metrics.max_torque_ratio(trace.u_cmd, trace.torque_limits),
                metrics.max_torque_ratio(trace.u, trace.torque_limits))
    ok = bool(np.all(np.abs(xf[:2]) < UPRIGHT_TOL_Q) and np.all(np.abs(xf[2:]) < UPRIGHT_TOL_V)
              and excursion <= neighbourhood and torque_ok(ratio))
    return {"ok": ok, "max_excursion_rad": excursion, "max_u_over_limit": float(ratio), "final_state": xf}


def region_of_attraction(arm, stabiliser, starts, *, duration, neighbourhood, progress=True) -> list[dict]:
    """``judge_start`` of a run from each of ``starts`` [n, 2] rad (v = 0).

    One loop, built once, runs every start in a fresh Context, so the
    outcome of a start does not depend on the others."""
    loop = build_closed_loop(arm, LQRController(stabiliser, timing=False))  # (no compute times: none reported)
    results = []
    with progress_bar(len(starts), "region of attraction", enabled=progress, leave=False) as bar:
        for q0 in starts:
            results.append(judge_start(run(loop, x0=np.r_[q0, 0.0, 0.0], duration=duration), neighbourhood))
            bar.update(1)
    return results


def sublevel_estimate(stabiliser, starts, ok):
    """The largest level c with every sampled start of cost-to-go below c in ``ok``.

    The cost-to-go is taken on the v = 0 slice: V(q) = [q, 0]' S [q, 0].

    Returns (c, values [n]): c is the smallest V over the starts not in
    ``ok`` (inf when there are none), values the V of every start."""
    values = np.array([stabiliser.cost_to_go(np.r_[q0, 0.0, 0.0]) for q0 in starts])
    ok = np.asarray(ok, dtype=bool)
    return (float(values[~ok].min()) if (~ok).any() else float("inf")), values


def readme_block(dp: dict) -> str:
    """The README's balance paragraph, from the JSON summary's ``double_pendulum``."""
    level, lin = dp["sublevel_level"], dp["unsaturated_level"]
    est = (f"the largest sublevel set of the LQR cost-to-go in which every sampled start is stabilised, "
           f"x'Sx < {level:.4g} on the v = 0 slice, holds **{100 * dp['fraction_inside_sublevel_set']:.1f} %** "
           "of the starts" if level is not None else
           "no sampled start failed, so the grid does not bound the sublevel-set estimate")
    lin_s = (f"; within x'Sx < {lin:.4g} ({100 * dp['fraction_inside_unsaturated_set']:.1f} % of the starts) "
             "no start even reaches the torque limit" if lin is not None else "")
    return (f"`python scripts/balance.py` (seed {dp['seed']}, {dp['grid']} x {dp['grid']} jittered starts, "
            f"|q0| <= {dp['half_width_rad']:g} rad, v0 = 0, limits {dp['torque_limits_Nm'][0]:g} N·m, "
            f"{dp['duration_s']:g} s each): **{100 * dp['fraction_stabilised']:.1f} %** of the "
            f"{dp['samples']} starts are stabilised (ending upright with both angles within "
            f"{dp['neighbourhood_rad']:g} rad of upright throughout and the torques within the limits); "
            f"{est}{lin_s}.  {dp['saturated_stabilised']} of the {dp['stabilised']} stabilised starts "
            "ride the torque limit on the way.")


def make_parser() -> argparse.ArgumentParser:
    """The command line of the task (its defaults are the README's committed options)."""
    parser = argparse.ArgumentParser(prog="balance.py", description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "balance", robot=None)
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda"], help="arms for the LQR vs PD vs MPC pulse test")
    parser.add_argument("--grid", type=cli.count(1, 100), default=15,
                        help="grid points per angle for the region of attraction")
    # Angles wrap at pi: a wider grid covers the same postures twice.
    parser.add_argument("--half-width", type=cli.positive_float(np.pi), default=1.2,
                        help="grid half-width (rad, at most pi)")
    parser.add_argument("--duration", type=cli.duration(), default=4.0,
                        help="simulated seconds per balance run")
    parser.add_argument("--torque-limit", type=cli.positive_float(at_most=cli.MAX_TORQUE_NM), default=0.3,
                        help="double-pendulum torque limit (N·m); 0.3 is below the largest static "
                             "holding torque (0.75 N·m), so saturation bounds the region of attraction")
    parser.add_argument("--neighbourhood", type=cli.length(), default=2.0,
                        help="a stabilised start keeps both angles within this many rad of upright throughout")
    parser.add_argument("--pulse", type=cli.fraction(), default=0.3,
                        help="arm pulse as a fraction (0..1) of its torque limits")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--readme", action="store_true",
                        help="regenerate the README's balance paragraph (between its markers), docs/balance.png and "
                             "docs/balance.json at the committed options (every option at its default)")
    return parser


def main(argv=None) -> dict:
    parser = make_parser()
    args = parser.parse_args(argv)
    if args.readme:
        defaults = vars(parser.parse_args([]))
        changed = [k for k, v in vars(args).items() if k not in ("readme", "no_progress", "html", "plot", "json")
                   and v != defaults[k]]
        if changed:
            parser.error(f"--readme regenerates the committed figures: expected every option at its default, "
                         f"got {', '.join('--' + k.replace('_', '-') for k in changed)}")
        given = [f"--{k}" for k in ("html", "plot", "json") if getattr(args, k) != "auto"]
        if given:
            parser.error(f"--readme writes docs/balance.png and docs/balance.json (no replay); {', '.join(given)} "
                         "cannot be given with it")
        args.html, args.plot, args.json = "", os.path.relpath(DOCS / "balance.png"), os.path.relpath(
            DOCS / "balance.json")
    for name in args.robots:
        load_arm_or_exit(parser, name)
    outputs = task_outputs(parser, args, variant="lqr")
    rng = np.random.default_rng(args.seed)

    # 1. Double pendulum region of attraction.
    dp = models.load_arm("double_pendulum", torque_limits=[args.torque_limit] * 2)
    st = catalogue.stabiliser(dp.discretize(0.01), np.zeros(2), BALANCE)  # upright, at 100 Hz
    starts = grid_starts(args.half_width, args.grid, rng)
    runs = region_of_attraction(dp, st, starts, duration=args.duration, neighbourhood=args.neighbourhood,
                                progress=not args.no_progress)
    ok = np.array([r["ok"] for r in runs])
    excursion = np.array([r["max_excursion_rad"] for r in runs])
    ratio = np.array([r["max_u_over_limit"] for r in runs])
    level, values = sublevel_estimate(st, starts, ok)
    unsaturated = ok & (ratio < 1.0 - 1e-6)  # never at the limit: the linear region of the clipped LQR
    lin_level, _ = sublevel_estimate(st, starts, unsaturated)
    inside, lin_inside = values < level, values < lin_level
    # Replay: the stabilised start farthest from upright (in cost-to-go).
    demo_q0 = starts[ok][np.argmax(values[ok])] if ok.any() else np.array([0.1, -0.1])
    dp_trace, _ = run_loop(dp, LQRController(st), x0=np.r_[demo_q0, 0, 0], duration=args.duration,
                           html=outputs.get("html"), goal=link_tip(dp, np.zeros(2)))  # upright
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
            "duration_s": args.duration,
            "seed": args.seed,
            "fraction_stabilised": float(ok.mean()),
            "stabilised": int(ok.sum()),
            "saturated_stabilised": int((ok & ~unsaturated).sum()),
            "S": st.S,
            "sublevel_slice": "v = 0: V(q) = [q, 0]' S [q, 0]",
            "sublevel_level": level,
            "fraction_inside_sublevel_set": float(inside.mean()),
            "unsaturated_level": lin_level,
            "fraction_inside_unsaturated_set": float(lin_inside.mean()),
            "starts": starts,
            "ok": ok,
            "cost_to_go": values,
            "max_excursion_rad": excursion,
            "max_u_over_limit": ratio,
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
             "  sublevel-set estimate: no sampled start failed; the grid does not bound it",
             f"  (sublevel sets on the v = 0 slice; no start reaches the torque limit inside x'Sx < {lin_level:.4g}, "
             f"{100 * lin_inside.mean():.1f} % of the starts)"]
    lines += [f"{name:6s} {label:10s}: peak deviation {r['peak_deviation_rad']:.3f} rad, "
              f"final error {r['final_error_rad']:.1e} rad, max |u|/limit {r['max_u_over_limit']:.2f}"
              for name, res in summary["arm_pulse"].items() for label, r in res["runs"].items()]
    reached = all(r["final_error_rad"] < HOLD_TOL and torque_ok(r["max_u_over_limit"])
                  for res in summary["arm_pulse"].values() for r in res["runs"].values())
    criterion = (f"every arm run ends within {HOLD_TOL:g} rad of its pose after the pulse, |u| <= limit "
                 "throughout (the region of attraction is measured, not required)")
    if args.readme:
        update_readme(readme_block(jsonable(summary["double_pendulum"])))
        print(f"wrote README balance paragraph: {README}")
    return finish_task(outputs, summary, reached=reached, criterion=criterion, lines=lines,
                       plot=lambda path: _plot(path, starts, ok, pulse_results, summary, st, args.pulse))


def readme_text(text: str) -> str:
    """The balance paragraph between the README markers."""
    return text[text.index(README_BEGIN) + len(README_BEGIN) : text.index(README_END)].strip()


def update_readme(block: str, path=README) -> None:
    """Replace the paragraph between the README's balance markers by ``block``."""
    text = Path(path).read_text()
    i, j = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    atomic_write_text(path, text[:i] + "\n" + block.strip() + "\n" + text[j:])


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


def _plot(path, starts, ok, pulse_results, summary, stabiliser, pulse_fraction):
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
    h = dp["half_width_rad"] * 1.1
    g = np.linspace(-h, h, 121)
    V = np.array([[stabiliser.cost_to_go(np.r_[a, b, 0.0, 0.0]) for a in g] for b in g])  # the v = 0 slice
    for key, color, ls, text in (("sublevel_level", "tab:blue", "-", "every start inside stabilised"),
                                 ("unsaturated_level", "tab:purple", "--", "no start inside reaches the limit")):
        level = dp[key]
        if np.isfinite(level):
            ax0.contour(g, g, V, levels=[level], colors=color, linewidths=1.5, linestyles=ls)
            ax0.plot([], [], color=color, ls=ls, label=f"[q,0]'S[q,0] = {level:.3g}: {text}")
    ax0.plot(*dp["replay_start_q"], marker="*", ms=12, color="k", ls="none", label="replayed start")
    ax0.set_title(f"double pendulum upright, LQR ({dp['torque_limits_Nm'][0]:g} N·m):\n"
                  f"{100 * dp['fraction_stabilised']:.0f} % of starts stabilised, "
                  f"{100 * dp['fraction_inside_sublevel_set']:.0f} % inside the level set (v = 0 slice)", fontsize=10)
    ax0.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), fontsize=7, ncol=2)
    for ax, (name, res) in zip(axes[1:], pulse_results.items()):
        nq, x_ref = res["nq"], res["x_ref"]
        # Zoomed on the pulse and the recovery; the inset shows the full run.
        inset = ax.inset_axes([0.58, 0.5, 0.4, 0.36])
        ends = []
        for (label, r), style in zip(res["runs"].items(), LINE_STYLES):
            tr = r["trace"]
            dev = 1e3 * np.max(np.abs(tr.x[:, :nq] - x_ref[:nq]), axis=1)
            ax.plot(tr.t, dev, label=label, markevery=max(1, len(tr.t) // 60), **style)
            inset.plot(tr.t, dev, color=style["color"], ls=style["ls"], lw=0.8)
            ends.append(transient_end(tr.t, dev[:, None]))
        start = res["pulse"]["start_s"]
        ax.set_xlim(start - 0.05, min(tr.t[-1], max(ends) + 0.1))
        inset.axvspan(*ax.get_xlim(), color="grey", alpha=0.15)
        inset.set_title("full run", fontsize=7)
        inset.tick_params(labelsize=6)
        ax.set_xlabel("t (s), around the pulse")
        ax.set_ylabel("max joint deviation (mrad)")
        ax.set_title(f"{name}: torque pulse of {100 * pulse_fraction:.0f} % of the limits,\nLQR vs PD vs MPC",
                     fontsize=10)
        ax.legend(loc="upper left")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(path, fig, dpi=90)


if __name__ == "__main__":
    main()
