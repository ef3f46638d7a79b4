"""Outputs of scripted tasks: argument plumbing, atomic JSON, plots.

Every task writes ``out/NAME.html`` (Meshcat replay), ``out/NAME.png`` (plot)
and ``out/NAME.json`` (metrics) by default; each path can be changed or turned
off, and every path is checked for writability before anything runs.

Nothing here loads pydrake: matplotlib is imported when a plot is drawn, and
traces are read through their fields (``systems.diagram.Trace``).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from armstack.experiments import cli
from armstack.models.errors import OutputPathError
from armstack.models.files import atomic_write, atomic_write_text, check_writable


def add_task_arguments(parser: argparse.ArgumentParser, name: str, *, robot: str | None = "ur5") -> None:
    """The options every task shares: --robot (unless robot is None), --html,
    --plot, --json, --seed."""
    if robot is not None:
        parser.add_argument("--robot", default=robot, help=f"arm to use (default {robot})")
    parser.add_argument("--html", default=f"out/{name}.html", help="Meshcat replay path ('' for none)")
    parser.add_argument("--plot", default=f"out/{name}.png", help="plot path ('' for none)")
    parser.add_argument("--json", default=f"out/{name}.json", help="metrics path ('' for none)")
    parser.add_argument("--seed", type=cli.seed, default=0, help="seed of every random choice (integer >= 0)")


def task_outputs(parser: argparse.ArgumentParser, args) -> dict:
    """The requested outputs {"html"|"plot"|"json"|"md": path} (those of the
    task's options that are set), each checked for writability up front; a
    bad path is a usage error (exit 2, no traceback)."""
    outputs = {k: getattr(args, k) for k in ("html", "plot", "json", "md") if getattr(args, k, "")}
    for path in outputs.values():
        try:
            check_writable(path)
        except OutputPathError as exc:
            parser.error(str(exc))
    return outputs


def jsonable(obj):
    """``obj`` with numpy arrays, scalars and tuples turned into plain JSON
    values (lists, floats, ints, bools), dict keys into strings, and
    non-finite floats into None (JSON null)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path, obj) -> Path:
    """Atomically write ``obj`` as JSON (numpy converted; inf/NaN -> null)."""
    return atomic_write_text(path, json.dumps(jsonable(obj), indent=2))


def save_figure(path, fig, *, dpi: int = 80) -> Path:
    """Write a matplotlib figure as PNG atomically, then close it."""
    import matplotlib.pyplot as plt

    try:
        return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=dpi))
    finally:
        plt.close(fig)


def plot_runs(path, runs: dict, *, joint_names, title: str, positions: str = "absolute") -> Path:
    """Joint positions vs reference and torques vs limits, one column per run.

    Args:
        path: PNG path.
        runs: label -> ``systems.diagram.Trace``; torques are drawn as a
            fraction of each trace's ``torque_limits`` (the plant's).
        joint_names: [n] labels.
        title: figure title.
        positions: "absolute" plots q and q_ref; "error" plots q - q_ref
            (mrad), for tasks that hold a pose.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(joint_names)
    fig, axes = plt.subplots(2, len(runs), figsize=(5.5 * len(runs), 7), squeeze=False, sharex="col")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for col, (label, tr) in enumerate(runs.items()):
        ax_q, ax_u = axes[0, col], axes[1, col]
        for i in range(n):
            c = colors[i % len(colors)]
            if positions == "error":
                ax_q.plot(tr.t, 1e3 * (tr.x[:, i] - tr.x_ref[:, i]), color=c, label=joint_names[i])
            else:
                ax_q.plot(tr.t, tr.x[:, i], color=c, label=joint_names[i])
                if np.isfinite(tr.x_ref[:, i]).any():
                    ax_q.plot(tr.t, tr.x_ref[:, i], color=c, ls="--", lw=0.8)
            ax_u.plot(tr.t, tr.u_cmd[:, i] / tr.torque_limits[i], color=c)
        ax_u.axhline(1.0, color="k", ls="--", lw=0.8)
        ax_u.axhline(-1.0, color="k", ls="--", lw=0.8)
        ax_q.set_title(label)
        ax_q.set_ylabel("q - q_ref (mrad)" if positions == "error" else "q (rad); dashed: reference")
        ax_u.set_ylabel("u / torque limit; dashed: ±limit")
        ax_u.set_xlabel("t (s)")
        ax_q.grid(alpha=0.3)
        ax_u.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    fig.tight_layout()

    return save_figure(path, fig, dpi=90)


def update_index(paths) -> Path | None:
    """Rewrite ``index.html`` in the folder of ``paths`` (the outputs of the
    run that just finished) linking every replay, plot, table and metrics file
    there, newest first, plots shown as thumbnails."""
    import html
    import time

    paths = [Path(p) for p in paths if p]
    if not paths:
        return None
    folder = paths[0].parent
    files = sorted((p for p in folder.iterdir() if p.suffix in (".html", ".png", ".json", ".md")
                    and p.name != "index.html" and not p.name.startswith(".")),
                   key=lambda p: p.stat().st_mtime, reverse=True)
    rows = []
    for p in files:
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(p.stat().st_mtime))
        name = html.escape(p.name)
        thumb = f'<br><a href="{name}"><img src="{name}" width="360"></a>' if p.suffix == ".png" else ""
        kind = {".html": "replay", ".png": "plot", ".json": "metrics", ".md": "table"}[p.suffix]
        rows.append(f'<li><a href="{name}">{name}</a> <small>({kind}, {when})</small>{thumb}</li>')
    page = ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>armstack outputs</title></head><body>"
            "<h1>armstack outputs</h1><p>Replays open offline (self-contained Meshcat HTML).</p><ul>"
            + "\n".join(rows) + "</ul></body></html>\n")
    return atomic_write_text(folder / "index.html", page)


def finish_task(outputs: dict, summary: dict, *, plot=None, lines=(), table: str | None = None) -> dict:
    """The end of every task: write the plot (``plot(path)``), the JSON
    summary and the markdown ``table`` where requested, print the result
    lines, refresh ``index.html`` and print where everything went.  Returns
    ``summary``."""
    if plot is not None and "plot" in outputs:
        plot(outputs["plot"])
    if "json" in outputs:
        write_json(outputs["json"], summary)
    if table is not None and "md" in outputs:
        atomic_write_text(outputs["md"], table)
    for line in lines:
        print(line)
    update_index(outputs.values())
    for kind, path in outputs.items():
        print(f"wrote {kind}: {path}")
    return summary
