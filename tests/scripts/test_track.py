"""scripts/track.py (shortened): both MPCs follow the circling target within
10 mm RMS and keep Drake's clearance to the sphere within 2 mm of the margin,
the PD baseline on the IK reference runs into the sphere or tracks worse (UR5,
and Panda); the replay animates the target and draws the obstacle; a circle
out of reach is a miss (exit 1)."""

import base64
import json
import re
from pathlib import Path

import pytest
from task_runs import task_run
from script_runs import run_python

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.drake, pytest.mark.slow]

PD = "PD + gravity on the IK reference"
QP = "LTV-QP MPC (task cost, clearance rows)"
NMPC = "nonlinear MPC (task cost, clearance rows as augmented Lagrangian)"


def run_track(*args, timeout=600):
    return run_python([str(ROOT / "scripts" / "track.py"), *args], timeout=timeout, cwd=ROOT)


def _assert_tracked(summary):
    runs, margin = summary["runs"], summary["margin_m"]
    assert margin == 0.02 and summary["settle_s"] == 1.0 and summary["rms_limit_mm"] == 10.0
    assert summary["obstacle"]["placement_depth_m"] == 0.03  # the first turn's IK path goes 3 cm into it
    assert summary["obstacle"]["ik_path_min_clearance_m"] <= -0.03 + 1e-4
    assert summary["obstacle"]["ik_tool_point_clearance_m"] > 0.1  # the forearm meets it, not the tool
    assert summary["ik_reference"]["max_error_m"] < 1e-6
    for label in (PD, QP, NMPC):
        m = runs[label]
        for key in ("tracking_rms_mm", "tracking_max_mm", "lag_ms", "max_u_over_limit", "compute_ms_median",
                    "compute_ms_p99"):
            assert isinstance(m[key], float), (label, key, m)
        assert m["drake_clearance"]["scene"]["pairs"] > 0 and "obstacle" in m["drake_clearance"]["scene"]["pair"]
        assert m["drake_min_clearance_m"]["scene"] == m["drake_clearance"]["scene"]["min_m"]
    for label in (QP, NMPC):
        m = runs[label]
        assert m["tracking_rms_mm"] <= 10.0, (label, m)
        assert m["drake_min_clearance_m"]["scene"] >= margin - 0.002, (label, m)
        assert m["drake_min_clearance_m"]["self"] > 0 and m["torque_limits_respected"], (label, m)
        assert abs(m["lag_ms"]) < 20, (label, m)
    assert runs[QP]["fallbacks"] == 0
    pd = runs[PD]
    assert pd["drake_min_clearance_m"]["scene"] < 0 or all(pd["tracking_rms_mm"] > runs[k]["tracking_rms_mm"]
                                                          for k in (QP, NMPC)), pd
    assert summary["baseline_worse"]["collided"] == pd["collided"]
    assert summary["reached"] is True and all(summary["mpc_reached"].values())


def test_track_mpcs_follow_the_target_past_the_sphere_where_the_pd_baseline_hits_it(tmp_path_factory):
    out = task_run(tmp_path_factory, "track.py", "--duration", "2.5")  # the replay test's run too
    paths = out.paths
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads(paths["json"].read_text())
    assert summary["robot"] == "ur5" and summary["circle"]["radius_m"] == 0.15
    assert summary["circle"]["frequency_hz"] == 0.25
    _assert_tracked(summary)
    assert "goal reached" in out.stdout and f"| {QP} |" in out.stdout and "collided" in out.stdout
    # the replay: the plant draws the obstacle, the target is animated along its circle
    html = paths["html"].read_text()
    blobs = [base64.b64decode(b) for b in re.findall(r"base64,([A-Za-z0-9+/=]+)", html)]
    assert any(b"/drake/visualizer/obstacle" in b for b in blobs), "the obstacle is not drawn in the replay"
    assert any(b"/scene/target_circle" in b for b in blobs)
    animation = next(b for b in blobs if b"\xa4type\xadset_animation" in b[:32])
    assert b"/scene/target" in animation, "the target is not animated"
    assert paths["plot"].stat().st_size > 0


def test_track_panda(tmp_path):
    out = run_track("--robot", "panda", "--duration", "2.5", "--json", str(tmp_path / "t.json"), "--html", "",
                    "--plot", "")
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads((tmp_path / "t.json").read_text())
    assert summary["robot"] == "panda"
    _assert_tracked(summary)


def test_track_out_of_reach_exits_1_and_says_so(tmp_path):
    out = run_track("--radius", "0.6", "--duration", "1.5", "--json", str(tmp_path / "t.json"), "--html", "",
                    "--plot", "")
    assert out.returncode == 1, out.stdout + out.stderr
    assert "goal missed" in out.stdout and "out of reach" in out.stdout and "Traceback" not in out.stderr
    summary = json.loads((tmp_path / "t.json").read_text())
    assert summary["reached"] is False and not any(summary["mpc_reached"].values())


def test_track_rejects_a_settling_time_past_the_run(tmp_path):
    out = run_track("--duration", "1", "--settle", "2", "--json", str(tmp_path / "t.json"), "--html", "",
                    "--plot", "")
    assert out.returncode == 2 and "--settle 2: expected a time before --duration 1 s" in out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "t.json").exists()
