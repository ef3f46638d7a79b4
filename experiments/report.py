"""Outputs of scripted tasks: argument plumbing, atomic JSON, plots.

Every task writes ``out/TASK_ROBOT_VARIANT.html`` (Meshcat replay), ``.png``
(plot) and ``.json`` (metrics) by default, with the options that differ from
their defaults appended (``out/reach_panda_mpc_offset1.0.json``); each path can be changed or turned
off, every path is checked for writability before anything runs, and two
outputs of one run may not share a path.  Every task ends in ``finish_task``,
which states its success criterion, records ``reached`` beside the solvers'
``converged`` and exits with status 1 when the goal was missed.

Nothing here loads pydrake: matplotlib is imported when a plot is drawn, and
traces are read through their fields (``systems.diagram.Trace``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
from pathlib import Path

import numpy as np

from armstack.experiments import cli
from armstack.errors import OutputPathError
from armstack.models.files import atomic_write, atomic_write_text, check_writable


#: Marks an ``index.html`` as written by armstack; any other index is left alone.
INDEX_MARK = '<meta name="generator" content="armstack">'

_EXT = {"html": "html", "plot": "png", "json": "json", "md": "md"}
_WHAT = {"html": "Meshcat replay", "plot": "plot", "json": "metrics", "md": "markdown table"}


def add_output_arguments(parser: argparse.ArgumentParser, kinds=("html", "plot", "json")) -> None:
    """--html/--plot/--json/--md (those in ``kinds``).  The default 'auto' is
    ``out/TASK_ROBOT_VARIANT[_OPTIONS].EXT`` (see ``task_outputs``); '' writes none."""
    for kind in kinds:
        parser.add_argument(f"--{kind}", default="auto",
                            help=f"{_WHAT[kind]} path; 'auto': out/TASK_ROBOT_VARIANT.{_EXT[kind]} "
                                 "(options not at their defaults appended), '' for none")


def add_task_arguments(parser: argparse.ArgumentParser, name: str, *, robot: str | None = "ur5",
                       kinds=("html", "plot", "json"), seed: bool = True) -> None:
    """The options every task shares: --robot (unless robot is None), the
    output paths (``add_output_arguments``) and --seed (unless ``seed`` is
    False: a task without random choices takes none)."""
    if robot is not None:
        parser.add_argument("--robot", default=robot, help="arm to use (example-robot-data name or URDF path)")
    add_output_arguments(parser, kinds)
    if seed:
        parser.add_argument("--seed", type=cli.seed, default=0, help="seed of every random choice (integer >= 0)")


class Outputs(dict):
    """{"html"|"plot"|"json"|"md": path} of one run, with the run's ``task``
    name and its ``options`` (the parsed arguments other than the paths)."""

    task: str = ""
    options: dict = {}


def output_stem(task: str, *parts) -> str:
    """``task_part1_part2`` with empty parts left out and path separators and
    spaces replaced: ``output_stem("reach", "panda", "mpc") == "reach_panda_mpc"``."""
    clean = [str(p).replace("/", "-").replace(" ", "-").replace("+", "") for p in parts if p]
    return "_".join([task, *clean])


#: Options that do not change what a run computes, so never enter its output name.
NOT_IN_NAME = frozenset({"robot", "no_progress", "progress", "readme", "scheduler", "scheduler_timeout",
                         "workers", "serial"})
#: Longest output stem spelled out; a longer one ends in a hash of its options instead.
_MAX_STEM = 120


def _option_part(key: str, value) -> str:
    """One option in an output name: ``offset1.0``, ``torque-limit6``, ``robots-ur5,panda``, ``heavier``."""
    name = key.replace("_", "-")
    if value is True:
        return name
    if isinstance(value, (list, tuple)):
        value = ",".join(str(v) for v in value)
    return f"{name}{value}"


def _same(value, default) -> bool:
    """Whether a parsed option equals its default (a string default of a
    number read as one; a list and a tuple with the same items are the same)."""
    if isinstance(default, str) and isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            return float(default) == value
        except ValueError:
            return False
    if isinstance(value, (list, tuple)) and isinstance(default, (list, tuple)):
        return list(value) == list(default)
    return value == default


def run_parts(parser: argparse.ArgumentParser, args, variant=()) -> list[str]:
    """The parts an output name takes from the options of the run that differ
    from the parser's defaults (``parser.get_default``; in the order the
    options were declared): the output paths, the options in ``NOT_IN_NAME``
    and options whose value is already one of the ``variant`` parts are left
    out.  Empty for a run at the defaults, so the default runs keep their names."""
    skip = set(NOT_IN_NAME) | set(_EXT)
    named = {str(v) for v in variant}
    parts = []
    for key, value in vars(args).items():
        if key in skip or _same(value, parser.get_default(key)) or value in (None, False) or str(value) in named:
            continue
        parts.append(_option_part(key, value))
    return parts


def task_outputs(parser: argparse.ArgumentParser, args, *, task: str | None = None, variant=()) -> Outputs:
    """The requested outputs (those of the task's options that are set).

    'auto' becomes ``out/TASK_ROBOT_VARIANT_OPTIONS.EXT``: the task, the arm
    (an ``args.robot`` given as a URDF path contributes its file stem), the
    ``variant`` parts (controller, planner, ...) and the options that differ
    from their defaults (``run_parts``: ``reach.py --robot panda --controller
    mpc --offset 1.0`` writes ``out/reach_panda_mpc_offset1.0.*``), so no
    variant of a task overwrites another's or the default run's outputs, and
    the index lists each.  Every path is checked for writability up
    front; two outputs on one path, or an output on an ``index.html``, are
    usage errors (exit 2, no traceback, nothing written).
    """
    task = task or Path(parser.prog).stem
    robot = getattr(args, "robot", None)
    if robot:
        robot = Path(robot).stem if robot.endswith(".urdf") else robot
    variant = (variant,) if isinstance(variant, str) else tuple(variant)
    stem = output_stem(task, robot, *variant)
    parts = run_parts(parser, args, variant)
    if parts:
        stem = output_stem(stem, *parts)
        if len(stem) > _MAX_STEM:
            import hashlib

            digest = hashlib.sha1(" ".join(parts).encode()).hexdigest()[:10]
            stem = output_stem(task, robot, *variant, f"opts{digest}")
    outputs = Outputs()
    for kind in ("html", "plot", "json", "md"):
        path = getattr(args, kind, "")
        if path == "auto":
            path = f"out/{stem}.{_EXT[kind]}"
        if path:
            outputs[kind] = path
    seen = {}
    for kind, path in outputs.items():
        if Path(path).name == "index.html":
            parser.error(f"--{kind} {path!r}: index.html is the output folder's index; expected another name")
        key = Path(path).resolve()
        if key in seen:
            parser.error(f"--{seen[key]} and --{kind} both write {path!r}; expected different paths")
        seen[key] = kind
        try:
            check_writable(path)
        except OutputPathError as exc:
            parser.error(str(exc))
    outputs.task = task
    outputs.options = {k: v for k, v in vars(args).items() if k not in _EXT}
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


#: Line styles of the joints: colour, dash and marker all differ, so lines
#: that overlap stay apart (and read in grey scale).
JOINT_STYLES = [dict(color=c, ls=ls, marker=m) for c, ls, m in zip(
    ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive"],
    ["-", "--", "-.", ":", "-", "--", "-.", ":"], ["o", "s", "^", "v", "D", "P", "X", "*"])]


def transient_end(t, signals, *, tol: float = 0.02) -> float:
    """The last time (s) any column of ``signals`` [T, n] is more than ``tol``
    of its own range away from its final value: where the action ends.

    Columns that never move (range 0) are ignored; returns t[0] when nothing
    moves."""
    t, signals = np.asarray(t, dtype=float), np.asarray(signals, dtype=float)
    signals = np.where(np.isfinite(signals), signals, 0.0)
    span = np.ptp(signals, axis=0)
    moving = span > 0
    if not moving.any():
        return float(t[0])
    away = np.abs(signals[:, moving] - signals[-1, moving]) > tol * span[moving]
    rows = np.nonzero(away.any(axis=1))[0]
    return float(t[rows[-1]]) if len(rows) else float(t[0])


def zoom_window(runs: dict, *, positions: str = "absolute", share: float = 0.6) -> float | None:
    """The end (s) of the time window that shows every run's transient, or
    None when the transient fills more than ``share`` of the run (then the
    full run is the right view).

    The transient of a run ends where its joint positions (or errors) and
    its torques (as a fraction of the limits) have all come within 2 % of
    their range of their final values (``transient_end``); the window goes
    10 % past the latest one plus 5 % of the run."""
    ends, T = [], max(float(tr.t[-1]) for tr in runs.values())
    for tr in runs.values():
        n = tr.u_cmd.shape[1]
        q = tr.x[:, :n] - (tr.x_ref[:, :n] if positions == "error" else 0.0)
        ends.append(max(transient_end(tr.t, q), transient_end(tr.t, tr.u_cmd / tr.torque_limits)))
    end = min(T, 1.1 * max(ends) + 0.05 * T)
    return end if end < share * T else None


def plot_runs(path, runs: dict, *, joint_names, title: str, positions: str = "absolute",
              zoom: float | str | None = "auto", compare=None) -> Path:
    """``runs_figure`` written as a PNG to ``path``; returns the path."""
    fig = runs_figure(runs, joint_names=joint_names, title=title, positions=positions, zoom=zoom, compare=compare)
    return save_figure(path, fig, dpi=90)


def _legend_columns(labels, width_in: float, fontsize: float = 8) -> int:
    """How many legend entries of ``labels`` fit side by side in ``width_in``
    inches: each takes its text (about 0.55 em per character) plus the line
    handle and the gaps (about 3.5 em)."""
    em = fontsize / 72.0
    entry = (0.55 * max(len(str(lb)) for lb in labels) + 3.5) * em
    return max(1, min(len(labels), int(0.95 * width_in / entry)))


def runs_figure(runs: dict, *, joint_names, title: str, positions: str = "absolute",
                zoom: float | str | None = "auto", compare=None):
    """Joint positions vs reference and torques vs limits, one column per run.

    Where the action ends early (``zoom_window``), positions and torques are
    drawn over the transient only, and a third row shows the positions over
    the full run, with the zoomed window shaded.  Runs side by side are
    compared: they share one zoomed window (``zoom_window`` of all the runs),
    each row its x axis across the columns, and the runs of each ``compare``
    group their y axes, row by row.  The joints'
    legend, under the panels, wraps into as many rows as the figure's width
    needs, so it is never cut off.

    Args:
        runs: label -> ``systems.diagram.Trace``; torques are drawn as a
            fraction of each trace's ``torque_limits`` (the plant's).
        joint_names: [n] labels.
        title: figure title (wrapped to the figure's width).
        positions: "absolute" plots q and q_ref; "error" plots q - q_ref
            (mrad), for tasks that hold a pose.
        zoom: end (s) of the zoomed window of every run, "auto"
            (``zoom_window`` of all the runs) or None (the full runs only).
        compare: groups of run labels whose panels share y axes (e.g. the
            two runs of one scenario); default one group of every run.

    Returns:
        The matplotlib ``Figure``.
    """
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(joint_names)
    if zoom == "auto":
        zoom = zoom_window(runs, positions=positions)
    zooms = dict.fromkeys(runs, zoom)
    rows = 3 if zoom is not None else 2
    width = 5.5 * len(runs)
    ncol = _legend_columns(joint_names, width)
    legend_rows = -(-n // ncol)
    legend_in = 0.15 + 0.2 * legend_rows  # the legend's height under the panels (in)
    height = 3.4 * rows + 0.6 + legend_in
    fig, axes = plt.subplots(rows, len(runs), figsize=(width, height), squeeze=False,
                             gridspec_kw={"height_ratios": [3, 3, 2][:rows]}, sharex="row")
    labels = list(runs)
    for group in ([labels] if compare is None else compare):
        cols = [labels.index(label) for label in group]
        for row in range(rows):
            for col in cols[1:]:
                axes[row, col].sharey(axes[row, cols[0]])

    def q_of(tr, i):
        return 1e3 * (tr.x[:, i] - tr.x_ref[:, i]) if positions == "error" else tr.x[:, i]

    for col, (label, tr) in enumerate(runs.items()):
        ax_q, ax_u = axes[0, col], axes[1, col]
        zoom = zooms[label]
        every = max(1, len(tr.t) // 12) if zoom is None else max(1, int(np.sum(tr.t <= zoom)) // 12)
        for i in range(n):
            style = dict(JOINT_STYLES[i % len(JOINT_STYLES)], ms=4, markevery=every, lw=1.2)
            ax_q.plot(tr.t, q_of(tr, i), label=joint_names[i], **style)
            if positions != "error" and np.isfinite(tr.x_ref[:, i]).any():
                ax_q.plot(tr.t, tr.x_ref[:, i], color=style["color"], ls=(0, (2, 2)), lw=0.7)
            ax_u.plot(tr.t, tr.u_cmd[:, i] / tr.torque_limits[i], label=joint_names[i], **style)
        ax_u.axhline(1.0, color="k", ls="--", lw=0.8)
        ax_u.axhline(-1.0, color="k", ls="--", lw=0.8)
        ax_q.set_title("\n".join(textwrap.wrap(label, 48)), fontsize=10)
        ax_q.set_ylabel("q - q_ref (mrad)" if positions == "error" else "q (rad); thin dashed: reference")
        ax_u.set_ylabel("u / torque limit; dashed: ±limit")
        for ax in (ax_q, ax_u):
            ax.grid(alpha=0.3)
            if zoom is not None:
                ax.set_xlim(float(tr.t[0]), zoom)
                ax.set_xlabel(f"t (s), the transient (first {zoom:.2g} s)")
            else:
                ax.set_xlabel("t (s)")
        if rows == 3 and zoom is None:
            axes[2, col].axis("off")  # its top rows show the full run already
        if zoom is not None:
            ax_f = axes[2, col]
            for i in range(n):
                ax_f.plot(tr.t, q_of(tr, i), color=JOINT_STYLES[i % len(JOINT_STYLES)]["color"],
                          ls=JOINT_STYLES[i % len(JOINT_STYLES)]["ls"], lw=1.0)
            ax_f.axvspan(float(tr.t[0]), zoom, color="grey", alpha=0.15, label="zoomed above")
            ax_f.set_xlim(float(tr.t[0]), float(tr.t[-1]))
            ax_f.set_xlabel("t (s), the full run")
            ax_f.set_ylabel("mrad" if positions == "error" else "q (rad)")
            ax_f.grid(alpha=0.3)
            ax_f.legend(fontsize=7, loc="best")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    chars = int(width * 11)  # about 11 characters of a 12 pt title per inch
    fig.suptitle("\n".join(line for part in title.split("\n") for line in textwrap.wrap(part, chars)), fontsize=12)
    fig.tight_layout(rect=(0, legend_in / height, 1, 1))
    return fig


def _run_of(path: Path):
    """(task, options, written) of a metrics file written by ``finish_task``, or None."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("task"), str):
        return None
    return data["task"], data.get("options") or {}, data.get("reached")


def update_index(paths) -> Path | None:
    """Rewrite ``index.html`` in the folder of ``paths`` (the outputs of the
    run that just finished): the runs there grouped by task, newest first,
    each with its options, its outcome and links to its replay, plot, table
    and metrics (plots as thumbnails), then any other files.

    An ``index.html`` that armstack did not write (no ``INDEX_MARK``) is
    never replaced: returns None and says so.  Runs that finish at once
    take turns (a lock file, ``.index.lock``, beside the index), so every
    run is listed."""
    paths = [Path(p) for p in paths if p]
    if not paths:
        return None
    with _index_lock(paths[0].parent):
        return _write_index(paths[0].parent)


@contextlib.contextmanager
def _index_lock(folder: Path):
    """Hold an exclusive ``flock`` on ``folder/.index.lock`` within the block.

    Runs that finish at once list the folder and replace ``index.html`` one
    after the other, so the last to write has seen every run written before
    it (without it, a run that listed the folder early could replace the
    index after a later run's, dropping that run's entry).  Where the lock
    cannot be taken (no ``fcntl``, a folder that cannot hold the lock file),
    the index is written without it."""
    try:
        import fcntl
    except ImportError:  # not a POSIX system
        yield
        return
    try:
        fd = os.open(folder / ".index.lock", os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _write_index(folder: Path) -> Path | None:
    """The body of ``update_index``, run under ``_index_lock``."""
    import html
    import time

    index = folder / "index.html"
    if index.exists():
        try:
            ours = INDEX_MARK in index.read_text(errors="replace")
        except OSError:
            ours = False
        if not ours:
            print(f"left {index} alone: it was not written by armstack")
            return None
    files = [p for p in folder.iterdir() if p.suffix in (".html", ".png", ".json", ".md")
             and p.name != "index.html" and not p.name.startswith(".")]
    by_stem = {}
    for p in files:
        by_stem.setdefault(p.stem, []).append(p)
    tasks, other = {}, []
    for stem, group in by_stem.items():
        meta = next((r for r in (_run_of(p) for p in group if p.suffix == ".json") if r), None)
        newest = max(p.stat().st_mtime for p in group)
        if meta is None:
            other += group
            continue
        tasks.setdefault(meta[0], []).append((newest, stem, meta, sorted(group, key=lambda p: p.suffix)))
    kinds = {".html": "replay", ".png": "plot", ".json": "metrics", ".md": "table"}

    def when(t):
        return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t))

    body = []
    for task, runs in sorted(tasks.items(), key=lambda kv: -max(r[0] for r in kv[1])):
        body.append(f"<h2>{html.escape(task)}</h2><ul>")
        for newest, stem, (_, options, reached), group in sorted(runs, key=lambda r: -r[0]):
            opts = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in options.items()
                            if v not in (None, False, "") and k != "no_progress")
            outcome = {True: "reached", False: "missed"}.get(reached, "")
            links = " · ".join(f'<a href="{html.escape(p.name)}">{kinds[p.suffix]}</a>' for p in group)
            thumbs = "".join(f'<br><a href="{html.escape(p.name)}"><img src="{html.escape(p.name)}" width="360"></a>'
                             for p in group if p.suffix == ".png")
            body.append(f"<li><b>{html.escape(stem)}</b> <small>({when(newest)}{', ' + outcome if outcome else ''})"
                        f"</small> {links}<br><code>{html.escape(opts)}</code>{thumbs}</li>")
        body.append("</ul>")
    if other:
        body.append("<h2>other files</h2><ul>")
        for p in sorted(other, key=lambda p: -p.stat().st_mtime):
            body.append(f'<li><a href="{html.escape(p.name)}">{html.escape(p.name)}</a> '
                        f'<small>({when(p.stat().st_mtime)})</small></li>')
        body.append("</ul>")
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'>{INDEX_MARK}<title>armstack outputs</title></head>"
            "<body><h1>armstack outputs</h1><p>Runs grouped by task, newest first.  Replays open offline "
            "(self-contained Meshcat HTML).</p>" + "\n".join(body) + "</body></html>\n")
    return atomic_write_text(index, page)


def verdict(checks, *, note: str = "") -> dict:
    """A benchmark's verdict against its own targets, for its JSON (``verdict``).

    Args:
        checks: (name, ratio, target) triples; a ratio meets its target when
            it is finite and <= target.
        note: where the targets come from, or why there are none.

    Returns:
        {"checks": [{"ratio", "value", "target", "met"}], "met": n, "missed": n,
        "all_met": bool (None without targets), "note"}.
    """
    rows = [{"ratio": name, "value": float(value), "target": f"<= {target:g}",
             "met": bool(math.isfinite(value) and value <= target)} for name, value, target in checks]
    met = sum(r["met"] for r in rows)
    return {"checks": rows, "met": met, "missed": len(rows) - met, "all_met": (met == len(rows)) if rows else None,
            "note": note}


def print_verdict(v: dict, name: str, stream=None) -> None:
    """The verdict in lines on ``stream`` (stderr: a benchmark's stdout is its JSON), the summary last."""
    import sys

    stream = sys.stderr if stream is None else stream
    for r in v["checks"]:
        print(f"{name}: {r['ratio']} = {r['value']:.3g} (target {r['target']}): {'met' if r['met'] else 'MISSED'}",
              file=stream)
    if v["all_met"] is None:
        print(f"{name} verdict: no targets{': ' + v['note'] if v['note'] else ''}", file=stream, flush=True)
    else:
        print(f"{name} verdict: {v['met']} of {v['met'] + v['missed']} targets met"
              f"{'' if v['all_met'] else ', ' + str(v['missed']) + ' missed'}", file=stream, flush=True)


def torque_ok(max_u_over_limit: float, *, tol: float = 1e-9) -> bool:
    """Whether a max |u|/limit ratio respects the limits (finite and <= 1)."""
    return bool(np.isfinite(max_u_over_limit) and max_u_over_limit <= 1.0 + tol)


def finish_task(outputs: dict, summary: dict, *, reached: bool, criterion: str, plot=None, lines=(),
                table: str | None = None) -> dict:
    """The end of every task: record whether it ``reached`` its goal against
    the stated ``criterion`` (in the summary as ``reached`` and
    ``criterion``, beside any solver's ``converged``), write the plot
    (``plot(path)``), the JSON summary and the markdown ``table`` where
    requested, print the result lines, refresh ``index.html``, print where
    everything went and, last, whether the goal was met.

    Returns ``summary`` when the goal was reached; otherwise, once everything
    is written, exits with status 1 (usage errors exit 2, from argparse)."""
    summary["reached"] = bool(reached)
    summary["criterion"] = criterion
    if getattr(outputs, "options", None) is not None:
        summary.setdefault("options", outputs.options)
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
    print(f"{'goal reached' if reached else 'goal missed'}: {criterion}", flush=True)
    if not reached:
        raise SystemExit(1)
    return summary
