"""scripts/shelf.py (Panda in the shipped shelf, shortened): Drake's clearance
per pair kind in the JSON, the straight-path PD and LQR runs collide, both
MPCs reach the goal with Drake's clearance within 2 mm of the margin and no
self-contact; a miss exits 1 and says so; a bad scene file or a missing goal
is a usage error (exit 2)."""

import base64
import json
import re
from pathlib import Path

import pytest
from task_runs import task_run
from script_runs import run_python

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.drake, pytest.mark.slow]

QP, NMPC = "LTV-QP MPC (hard clearance rows)", "nonlinear MPC (augmented Lagrangian)"
STRAIGHT = ("PD + gravity (straight path)", "clipped LQR (straight path)")


def run_shelf(*args, timeout=600):
    return run_python([str(ROOT / "scripts" / "shelf.py"), *args], timeout=timeout, cwd=ROOT)


def test_shelf_mpcs_reach_into_the_compartment_where_the_straight_path_collides(tmp_path_factory):
    out = task_run(tmp_path_factory, "shelf.py")  # the README's run (test_readme.py) and the replay test's
    paths = out.paths
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads(paths["json"].read_text())
    runs = summary["runs"]
    assert summary["robot"] == "panda" and summary["scene"] == "shelf" and summary["reached"] is True
    assert summary["collision_pairs"]["scene"] > 0 and summary["collision_pairs"]["self"] > 0
    assert summary["straight_path_coal_min_clearance_m"]["scene"] < 0
    margin = summary["margin_m"]
    assert margin == 0.02
    for label in (*STRAIGHT, QP, NMPC):
        drake = runs[label]["drake_clearance"]
        for kind in ("scene", "self"):  # Drake-measured, per kind, with the worst pair named
            assert drake[kind]["pairs"] > 0 and drake[kind]["pair"] and drake[kind]["min_m"] is not None, (label, kind)
            assert runs[label]["drake_min_clearance_m"][kind] == drake[kind]["min_m"]
            assert runs[label]["coal_min_clearance_m"][kind] is not None
    for label in STRAIGHT:
        assert runs[label]["drake_min_clearance_m"]["scene"] < 0, (label, runs[label])
        assert "shelf" in runs[label]["drake_clearance"]["scene"]["pair"]
    assert summary["straight_paths_collided"] is True
    for label in (QP, NMPC):
        m = runs[label]
        assert m["drake_min_clearance_m"]["scene"] >= margin - 0.002, (label, m)
        assert m["drake_min_clearance_m"]["self"] > 0, (label, m)
        assert m["final_error_rad"] < 0.01 and m["torque_limits_respected"], (label, m)
        assert m["compute_ms_median"] > 0 and m["compute_ms_p99"] >= m["compute_ms_median"], (label, m)
    assert runs[QP]["fallbacks"] == 0 and summary["mpc"]["horizon"] == 20
    assert "goal reached" in out.stdout and "| LTV-QP MPC (hard clearance rows) |" in out.stdout
    # the plant draws the shelf's obstacles in the replay
    blobs = [base64.b64decode(b) for b in re.findall(r"base64,([A-Za-z0-9+/=]+)", paths["html"].read_text())]
    for name in ("table_top", "shelf_board_low", "shelf_board_high", "shelf_back"):
        assert any(f"/drake/visualizer/{name}".encode() in b for b in blobs), f"{name}: not drawn in the replay"
    assert paths["plot"].stat().st_size > 0


def test_shelf_miss_exits_1_and_says_so(tmp_path):
    # 0.3 s is far too short for the 2.6 s guide: the MPCs are nowhere near the goal
    out = run_shelf("--duration", "0.3", "--json", str(tmp_path / "s.json"), "--html", "", "--plot", "")
    assert out.returncode == 1, out.stdout + out.stderr
    assert "goal missed" in out.stdout and "Traceback" not in out.stderr
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["reached"] is False and not any(summary["mpc_reached"].values())


@pytest.mark.parametrize("args, match", [
    (["--scene", "no_such_scene"], "--scene 'no_such_scene': unknown scene"),
    (["--scene", "{bad}"], "expected type 'fixed'"),
    (["--robot", "ur5"], "--goal: 'ur5' in scene 'shelf' has no task postures"),
    (["--goal", "0,0,0"], "--goal: expected 7 joint positions"),
    (["--goal", "0,nan"], "argument --goal: expected comma-separated finite numbers"),
    (["--goal", "0,-0.785,0,-2.356,0,1.571,0.785", "--start", "0,-0.1427,0,-2.2308,0,2.8822,0.7853"],
     "--start: the posture is -0.03"),
])
def test_shelf_usage_errors_exit_2(tmp_path, args, match):
    if args[-1] == "{bad}":
        bad = tmp_path / "bad.urdf"
        bad.write_text('<robot name="bad"><link name="world"/><link name="x"><collision><geometry><box size="1 2"/>'
                       '</geometry></collision></link><joint name="j" type="revolute"><parent link="world"/>'
                       '<child link="x"/></joint></robot>')
        args = [args[0], str(bad)]
    out = run_shelf(*args, "--json", str(tmp_path / "s.json"), "--html", "", "--plot", "", timeout=300)
    assert out.returncode == 2, out.stdout + out.stderr
    assert match in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "s.json").exists()
