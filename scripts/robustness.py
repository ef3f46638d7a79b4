"""Robustness campaigns: Monte-Carlo closed loops under faults, on Dask.

For each task (hold: UR5 holds its pose; balance: double pendulum upright,
0.3 N·m) and controller (PD, LQR, iLQR+TVLQR, MPC), --runs closed loops per
fault level (0 = none .. 1 = severe: measurement noise, sensor dropout,
actuator delay, plant friction, unmodelled payload, a torque pulse, all
scaled together; see ``experiments.campaign.scenario_at``), each with a randomised
initial state and its own seed.  The runs of a cell share one closed loop, built
once per worker process; each run gets a fresh Context with its own seed.

The runs go to a Dask distributed cluster: an embedded local one by default
(--workers processes on this machine, scheduler on 127.0.0.1), or the one at
--scheduler ADDRESS.  Results are identical, run by run, to --serial.

Writes a table (markdown --md, JSON --json) of success rate, worst error,
torque-limit violations at the plant and the fault level at which each
controller starts failing, and a plot of success vs fault level (--plot).
--readme regenerates the README's robustness table (between its markers),
docs/robustness.png and docs/robustness.json (every run, with its spec) at
the committed options (every option at its default; --workers, --serial and
--scheduler only change where the runs go, not their results).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from armstack.experiments import cli
from armstack.experiments.campaign import CONTROLLERS, TASKS, campaign_specs, run_campaign
from armstack.experiments.report import add_output_arguments, finish_task, save_figure, task_outputs
from armstack.errors import SchedulerError
from armstack.models.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
README, DOCS = ROOT / "README.md", ROOT / "docs"
README_BEGIN, README_END = "<!-- robustness.py --readme: begin -->", "<!-- robustness.py --readme: end -->"
#: Options that say where the runs go, not what they compute.
PLACEMENT = ("scheduler", "scheduler_timeout", "workers", "serial", "no_progress", "md", "json", "plot", "readme")


def readme_text(text: str) -> str:
    """The table between the README's robustness markers."""
    return text[text.index(README_BEGIN) + len(README_BEGIN) : text.index(README_END)].strip()


def update_readme(table: str, path=README) -> None:
    """Replace the table between the README's robustness markers by ``table``."""
    text = Path(path).read_text()
    i, j = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    atomic_write_text(path, text[:i] + "\n" + table.strip() + "\n" + text[j:])


def summarise(results, levels):
    table = {}
    for r in results:
        key = (r["task"], r["controller"])
        table.setdefault(key, []).append(r)
    out = {}
    for (task, name), rows in table.items():
        per_level = {}
        for lv in levels:
            rs = [r for r in rows if r["level"] == lv]
            per_level[f"{lv:g}"] = float(np.mean([r["success"] for r in rs])) if rs else None
        failing = [lv for lv in levels if per_level[f"{lv:g}"] is not None and per_level[f"{lv:g}"] < 1.0]
        out[f"{task} / {name}"] = {
            "task": task, "controller": name,
            "success_rate": float(np.mean([r["success"] for r in rows])),
            "success_by_level": per_level,
            "worst_error_rad": float(max(r["worst_error_rad"] for r in rows)),
            "plant_torque_violations": int(sum(r["plant_torque_violations"] for r in rows)),
            "commanded_torque_violations": int(sum(r["commanded_torque_violations"] for r in rows)),
            "blow_ups": int(sum(bool(r["blew_up"]) for r in rows)),
            "first_failing_level": float(min(failing)) if failing else None,
        }
    return out


def markdown(summary, levels) -> str:
    head = "| task / controller | success | " + " | ".join(f"level {lv:g}" for lv in levels) + \
        " | worst error (rad) | plant torque violations | starts failing at |"
    lines = [head, "|---" * (len(levels) + 5) + "|"]
    for key, s in summary.items():
        by = " | ".join("–" if v is None else f"{v:.0%}" for v in s["success_by_level"].values())
        fail = "–" if s["first_failing_level"] is None else f"{s['first_failing_level']:g}"
        worst = "blew up" if not np.isfinite(s["worst_error_rad"]) else f"{s['worst_error_rad']:.3g}"
        lines.append(f"| {key} | {s['success_rate']:.0%} | {by} | {worst} | {s['plant_torque_violations']} | {fail} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS), help="campaign tasks")
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=list(CONTROLLERS),
                        help="controllers to compare")
    parser.add_argument("--levels", type=cli.fraction(), nargs="+", default=[0.0, 0.25, 0.5, 0.75, 1.0],
                        help="fault levels, each in [0, 1]")
    parser.add_argument("--runs", type=cli.count(1, 10_000), default=4, help="runs per (task, controller, level)")
    parser.add_argument("--duration", type=cli.duration(), default=2.0,
                        help="simulated seconds per run")
    parser.add_argument("--seed", type=cli.seed, default=0, help="base seed of the runs")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address; none: an embedded local cluster")
    parser.add_argument("--scheduler-timeout", type=cli.positive_float(at_most=cli.MAX_SECONDS_WAIT), default=5.0,
                        help="seconds to wait for --scheduler to answer")
    parser.add_argument("--workers", type=cli.count(1, 256), default=2, help="local cluster worker processes")
    parser.add_argument("--serial", action="store_true", help="run in this process, without Dask")
    add_output_arguments(parser, ("md", "json", "plot"))
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--readme", action="store_true",
                        help="regenerate the README's robustness table, docs/robustness.png and docs/robustness.json "
                             "at the committed options")
    args = parser.parse_args(argv)
    if args.readme:
        defaults = vars(parser.parse_args([]))
        changed = [k for k, v in vars(args).items() if k not in PLACEMENT and v != defaults[k]]
        if changed:
            parser.error("--readme regenerates the committed table: expected the defaults of "
                         + ", ".join("--" + k.replace("_", "-") for k in changed))
        given = [f"--{k}" for k in ("md", "plot", "json") if getattr(args, k) != "auto"]
        if given:
            parser.error(f"--readme writes docs/robustness.png and docs/robustness.json; {', '.join(given)} "
                         "cannot be given with it")
        args.md, args.plot = "", os.path.relpath(DOCS / "robustness.png")
        args.json = os.path.relpath(DOCS / "robustness.json")
    outputs = task_outputs(parser, args, variant="campaign")
    levels = sorted(set(args.levels))
    specs = campaign_specs(args.tasks, args.controllers, levels, args.runs, args.seed, args.duration)
    try:
        results = run_campaign(specs, scheduler=args.scheduler, workers=args.workers, serial=args.serial,
                               progress=not args.no_progress, timeout=args.scheduler_timeout)
    except SchedulerError as exc:
        parser.error(f"--scheduler: {exc}")
    summary = summarise(results, levels)
    table = markdown(summary, levels)
    lowest = f"{levels[0]:g}"
    failed = [key for key, s in summary.items() if s["success_by_level"][lowest] != 1.0]
    criterion = (f"every controller succeeds in every run at the lowest fault level ({lowest}); higher levels "
                 "are measured, not required" + (f"; failed: {', '.join(failed)}" if failed else ""))
    if args.readme:
        update_readme(table)
        print(f"wrote README robustness table: {README}")
    finish_task(outputs, {"task": "robustness", "levels": levels, "summary": summary, "runs": results},
                reached=not failed, criterion=criterion, lines=[table],
                table="# Robustness campaign\n\n" + table, plot=lambda path: _plot(path, summary, levels))
    return {"summary": summary, "runs": results}


def robustness_figure(summary, levels):
    """Success rate (%) against fault level, one panel per task, one line per
    controller; returns the matplotlib figure.

    The y axis is [0, 100] %, shared by the panels; rates are drawn as they
    are, straight segments between the levels (no smoothing, so no line passes
    100 % or 0).  Lines that coincide stay apart by a small shift along the
    level axis (colour, dash and marker differ too), and markers on 0 and
    100 % are drawn whole (not clipped by the axes).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({s["task"] for s in summary.values()})
    fig, axes = plt.subplots(1, len(tasks), figsize=(6 * len(tasks), 4), squeeze=False, sharey=True)
    styles = [("tab:blue", "-", "o"), ("tab:orange", "--", "s"), ("tab:green", ":", "^"), ("tab:red", "-.", "v")]
    levels = np.asarray(levels, dtype=float)
    step = float(np.min(np.diff(levels))) if len(levels) > 1 else 1.0
    for ax, task in zip(axes[0], tasks):
        rows = [s for s in summary.values() if s["task"] == task]
        for j, s in enumerate(rows):
            c, ls, mk = styles[j % len(styles)]
            shift = 0.06 * step * (j - (len(rows) - 1) / 2)
            ys = [np.nan if s["success_by_level"][f"{lv:g}"] is None else 100.0 * s["success_by_level"][f"{lv:g}"]
                  for lv in levels]
            ax.plot(levels + shift, np.clip(ys, 0.0, 100.0), color=c, ls=ls, marker=mk, ms=6, clip_on=False,
                    label=s["controller"])
        ax.set_title(task)
        ax.set_xlabel("fault level (lines shifted sideways to stay apart)")
        ax.set_ylim(0.0, 100.0)
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
    axes[0, 0].set_ylabel("success rate (%)")
    fig.tight_layout()
    return fig


def _plot(path, summary, levels):
    save_figure(path, robustness_figure(summary, levels), dpi=80)


if __name__ == "__main__":
    main()
