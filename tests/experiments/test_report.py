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
