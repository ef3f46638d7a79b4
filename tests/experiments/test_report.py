"""Task outputs: default names, collisions, the index, the finish path."""

import argparse
import json

import pytest

from armstack.experiments import report


def _parse(argv, *, robot="ur5"):
    parser = argparse.ArgumentParser(prog="reach.py")
    report.add_task_arguments(parser, "reach", robot=robot)
    return parser, parser.parse_args(argv)


def test_default_names_carry_task_robot_and_variant(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    parser, args = _parse(["--robot", "panda"])
    outputs = report.task_outputs(parser, args, variant="mpc")
    assert dict(outputs) == {"html": "out/reach_panda_mpc.html", "plot": "out/reach_panda_mpc.png",
                             "json": "out/reach_panda_mpc.json"}
    assert outputs.task == "reach" and outputs.options == {"robot": "panda", "seed": 0}


def test_two_outputs_on_one_path_are_a_usage_error(tmp_path, capsys):
    parser, args = _parse(["--html", str(tmp_path / "a"), "--json", str(tmp_path / "a"), "--plot", ""])
    with pytest.raises(SystemExit) as exc:
        report.task_outputs(parser, args)
    assert exc.value.code == 2 and "--html and --json both write" in capsys.readouterr().err


def test_a_foreign_index_is_never_replaced(tmp_path, capsys):
    mine = tmp_path / "index.html"
    mine.write_text("<html>my notes</html>")
    (tmp_path / "r.json").write_text("{}")
    assert report.update_index([tmp_path / "r.json"]) is None
    assert mine.read_text() == "<html>my notes</html>" and "left" in capsys.readouterr().out


def test_index_groups_runs_by_task_newest_first(tmp_path):
    import os

    for i, (stem, task) in enumerate([("reach_ur5_pd", "reach"), ("hold_ur5_pd", "hold"),
                                      ("reach_panda_mpc", "reach")]):
        path = tmp_path / f"{stem}.json"
        path.write_text(json.dumps({"task": task, "options": {"robot": stem.split("_")[1]}, "reached": True}))
        (tmp_path / f"{stem}.png").write_bytes(b"png")
        for p in (path, tmp_path / f"{stem}.png"):
            os.utime(p, (1000 + i, 1000 + i))
    page = report.update_index([tmp_path / "reach_ur5_pd.json"]).read_text()
    assert report.INDEX_MARK in page
    assert page.index("<h2>reach</h2>") < page.index("<h2>hold</h2>")  # reach holds the newest run
    assert page.index("reach_panda_mpc") < page.index("reach_ur5_pd")
    assert '<img src="hold_ur5_pd.png"' in page and "--robot panda" in page
    # Ours is replaced on the next run.
    assert report.update_index([tmp_path / "reach_ur5_pd.json"]) is not None


def test_finish_task_records_reached_and_exits_1_when_missed(tmp_path, capsys):
    outputs = {"json": str(tmp_path / "t.json")}
    with pytest.raises(SystemExit) as exc:
        report.finish_task(outputs, {"task": "t", "converged": True}, reached=False, criterion="error < 1 mm")
    assert exc.value.code == 1
    assert capsys.readouterr().out.strip().splitlines()[-1] == "goal missed: error < 1 mm"
    data = json.loads((tmp_path / "t.json").read_text())
    assert data["converged"] is True and data["reached"] is False and data["criterion"] == "error < 1 mm"
    summary = report.finish_task({}, {"task": "t"}, reached=True, criterion="error < 1 mm")
    assert summary["reached"] and capsys.readouterr().out.strip() == "goal reached: error < 1 mm"


def _trace(t, q, u, limits, q_ref=None):
    from types import SimpleNamespace

    import numpy as np

    q = np.asarray(q, dtype=float)
    x_ref = np.full((len(t), 2 * q.shape[1]), np.nan) if q_ref is None else np.c_[q_ref, np.zeros_like(q)]
    return SimpleNamespace(t=t, x=np.c_[q, np.zeros_like(q)], u_cmd=np.asarray(u, float), u=np.asarray(u, float),
                           x_ref=x_ref, torque_limits=np.asarray(limits, float))


def test_transient_end_is_where_the_signals_settle():
    import numpy as np

    t = np.linspace(0, 3, 301)
    q = np.where(t < 0.4, t / 0.4, 1.0)[:, None] * [1.0, -2.0]  # a ramp that ends at 0.4 s
    assert report.transient_end(t, q) == pytest.approx(0.39, abs=0.011)
    assert report.transient_end(t, np.ones((301, 2))) == 0.0  # nothing moves


def test_plots_zoom_on_a_short_transient_and_not_on_a_long_one(tmp_path):
    import numpy as np

    t = np.linspace(0, 3, 301)
    fast = np.where(t < 0.3, t / 0.3, 1.0)[:, None] * [1.0, 0.5]
    slow = np.minimum(t / 2.5, 1.0)[:, None] * [1.0, 0.5]
    u = np.zeros((301, 2))
    zoom = report.zoom_window({"a": _trace(t, fast, u, [1, 1])})
    assert zoom is not None and 0.3 < zoom < 0.6, zoom
    assert report.zoom_window({"a": _trace(t, slow, u, [1, 1])}) is None
    # The window covers the slowest run's transient.
    assert report.zoom_window({"a": _trace(t, fast, u, [1, 1]), "b": _trace(t, fast * (t < 1.0)[:, None], u,
                                                                            [1, 1])}) > 1.0
    path = report.plot_runs(tmp_path / "p.png", {"fast": _trace(t, fast, u, [1, 1], q_ref=np.ones((301, 2)))},
                            joint_names=["j1", "j2"], title="a title long enough to need wrapping " * 4)
    assert path.stat().st_size > 10_000


def _finish_one_run(folder, i, barrier, seed):
    """A run in a child process: wait for the others, write its metrics, refresh the index.

    The metrics and the index write are each delayed by a seeded random pause
    (at most 50 ms), which widens the window between listing the folder and
    replacing the index."""
    import random
    import time
    from pathlib import Path

    rng = random.Random(seed * 100 + i)
    write = report.atomic_write_text

    def slow_write(path, text):
        time.sleep(rng.uniform(0.0, 0.05))
        return write(path, text)

    report.atomic_write_text = slow_write
    folder = Path(folder)
    metrics = folder / f"reach_run{i}.json"
    barrier.wait(timeout=30)
    time.sleep(rng.uniform(0.0, 0.05))
    metrics.write_text(json.dumps({"task": "reach", "options": {"seed": i}, "reached": True}))
    report.update_index([metrics])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_runs_finishing_at_once_are_all_in_the_index(tmp_path, seed):
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    n = 8
    barrier = ctx.Barrier(n)
    procs = [ctx.Process(target=_finish_one_run, args=(str(tmp_path), i, barrier, seed)) for i in range(n)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
    assert [p.exitcode for p in procs] == [0] * n, f"seed {seed}: a run failed"
    page = (tmp_path / "index.html").read_text()
    missing = [i for i in range(n) if f"<b>reach_run{i}</b>" not in page]
    assert not missing, f"seed {seed}: {n} runs finished at once; the index lost runs {missing}"
    assert not [p.name for p in tmp_path.iterdir() if p.suffix == ".tmp"]


def _variant_parser():
    parser = argparse.ArgumentParser(prog="reach.py")
    report.add_task_arguments(parser, "reach")
    parser.add_argument("--controller", default="pd")
    parser.add_argument("--offset", type=float, default=0.3)
    parser.add_argument("--torque-limit", type=float, default=None)
    parser.add_argument("--heavier", action="store_true")
    parser.add_argument("--no-progress", action="store_true")
    return parser


@pytest.mark.parametrize("argv, stem", [
    ([], "reach_ur5_pd"),
    (["--no-progress", "--offset", "0.3"], "reach_ur5_pd"),  # at the defaults: the default name
    (["--robot", "panda", "--controller", "mpc", "--offset", "1.0"], "reach_panda_mpc_offset1.0"),
    (["--torque-limit", "6"], "reach_ur5_pd_torque-limit6.0"),
    (["--heavier", "--seed", "3"], "reach_ur5_pd_seed3_heavier"),
])
def test_options_that_change_the_run_enter_its_default_name(tmp_path, monkeypatch, argv, stem):
    monkeypatch.chdir(tmp_path)
    parser = _variant_parser()
    args = parser.parse_args(argv)
    outputs = report.task_outputs(parser, args, variant=args.controller)
    assert outputs["json"] == f"out/{stem}.json", f"{argv}: {outputs['json']}"


def test_a_variant_run_and_the_default_run_are_both_in_the_index(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    parser = _variant_parser()
    stems = []
    for argv in ([], ["--robot", "panda", "--controller", "mpc", "--offset", "1.0"], ["--offset", "1.0"]):
        args = parser.parse_args([*argv, "--html", "", "--plot", ""])
        outputs = report.task_outputs(parser, args, variant=args.controller)
        report.finish_task(outputs, {"task": "reach"}, reached=True, criterion="test")
        stems.append(outputs["json"][len("out/"):-len(".json")])
    assert len(set(stems)) == 3, stems
    page = (tmp_path / "out" / "index.html").read_text()
    assert all(f"<b>{stem}</b>" in page for stem in stems), (stems, page)


def test_an_nargs_option_given_at_its_default_keeps_the_default_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    parser = _variant_parser()
    parser.add_argument("--ee-offset", type=float, nargs=3, default=(-0.2, 0.2, 0.2))
    args = parser.parse_args(["--ee-offset", "-0.2", "0.2", "0.2"])
    assert report.task_outputs(parser, args, variant="pd")["json"] == "out/reach_ur5_pd.json"
    args = parser.parse_args(["--ee-offset", "-0.2", "0.2", "0.3"])
    assert report.task_outputs(parser, args, variant="pd")["json"] == "out/reach_ur5_pd_ee-offset-0.2,0.2,0.3.json"


# ------------------------------------------------------------------ figures
def _inside(inner, outer, tol=1.0):
    """Display-space box ``inner`` lies within ``outer`` (pixels, ``tol`` of slack)."""
    return (inner.x0 >= outer.x0 - tol and inner.y0 >= outer.y0 - tol
            and inner.x1 <= outer.x1 + tol and inner.y1 <= outer.y1 + tol)


def _seven_joint_runs(labels):
    import numpy as np

    t = np.linspace(0, 3, 301)
    scales = {label: 1.0 + 4.0 * k for k, label in enumerate(labels)}  # the runs differ in size ...
    ends = {label: 0.3 + 0.6 * k for k, label in enumerate(labels)}  # ... and in how long they move
    runs = {}
    for label in labels:
        q = scales[label] * np.minimum(t / ends[label], 1.0)[:, None] * np.linspace(0.2, 1.0, 7)
        runs[label] = _trace(t, q, np.zeros((301, 7)), np.ones(7), q_ref=np.zeros((301, 7)))
    return runs


@pytest.mark.parametrize("labels", [["single run"], ["MPC (hard torque bounds)", "clipped LQR"]])
def test_the_joint_legend_of_a_runs_figure_is_inside_the_figure(labels):
    import matplotlib.pyplot as plt

    names = [f"panda_joint{i + 1}" for i in range(7)]  # seven long labels under one 5.5 in column
    fig = report.runs_figure(_seven_joint_runs(labels), joint_names=names, title="t")
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        (legend,) = fig.legends
        assert [t.get_text() for t in legend.get_texts()] == names
        box, page = legend.get_window_extent(renderer), fig.bbox
        assert _inside(box, page), f"{labels}: legend {box} leaves the figure {page}"
        for ax in fig.axes:  # ... and below every panel, not over one
            assert box.y1 <= ax.get_tightbbox(renderer).y0 + 1.0, f"{labels}: legend {box} overlaps {ax.get_title()!r}"
    finally:
        plt.close(fig)


def test_runs_side_by_side_share_their_axes():
    import matplotlib.pyplot as plt

    runs = _seven_joint_runs(["a", "b", "c"])
    fig = report.runs_figure(runs, joint_names=[f"j{i}" for i in range(7)], title="t")
    try:
        axes = fig.axes
        rows = len(axes) // 3
        for row in range(rows):
            first, *others = axes[3 * row: 3 * row + 3]
            for ax in others:
                assert ax.get_xlim() == first.get_xlim(), f"row {row}: x {ax.get_xlim()} vs {first.get_xlim()}"
                assert ax.get_ylim() == first.get_ylim(), f"row {row}: y {ax.get_ylim()} vs {first.get_ylim()}"
    finally:
        plt.close(fig)
    # Groups: only the runs compared share their y axes.
    fig = report.runs_figure(runs, joint_names=[f"j{i}" for i in range(7)], title="t", compare=[["a"], ["b", "c"]])
    try:
        a, b, c = fig.axes[:3]
        assert b.get_ylim() == c.get_ylim() and a.get_ylim() != b.get_ylim(), (a.get_ylim(), b.get_ylim())
        assert a.get_xlim() == b.get_xlim() == c.get_xlim()
    finally:
        plt.close(fig)
