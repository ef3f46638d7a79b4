"""scripts/avoid.py (short settings): the straight paths pass through the
sphere, the nonlinear MPC and the LTV-QP MPC with constraint rows go around
it within the margin (UR5, and Panda), and the replay holds the obstacle and
the table."""

import base64
import json
import re
from pathlib import Path

import pytest
from task_runs import task_run
from script_runs import run_python

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.drake


def run_avoid(*args, timeout=600):
    return run_python([str(ROOT / "scripts" / "avoid.py"), *args], timeout=timeout, cwd=ROOT)


def test_avoid_goes_around_the_sphere_where_the_straight_path_collides(tmp_path_factory):
    out = task_run(tmp_path_factory, "avoid.py")  # the README's run (test_readme.py) and the replay test's
    paths = out.paths
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads(paths["json"].read_text())
    runs = summary["runs"]
    assert summary["straight_path_min_clearance_m"] == pytest.approx(-0.08, abs=1e-3)  # through the centre
    for label in ("PD + gravity (straight path)", "clipped LQR (straight path)"):
        assert runs[label]["min_clearance_m"] < 0, (label, runs[label])
    nmpc = runs["nonlinear MPC (iLQR, 1 it/solve)"]
    assert nmpc["min_clearance_m"] > 0.05 - 0.005 and nmpc["torque_limits_respected"]
    assert nmpc["worst_violation_by_kind"]["half_space"] <= 0.005
    assert nmpc["final_error_rad"] < 0.01 and nmpc["time_to_goal_s"] > 0
    assert nmpc["compute_ms_median"] > 0 and nmpc["compute_ms_p99"] >= nmpc["compute_ms_median"]
    qp = runs["LTV-QP MPC with constraint rows"]
    _assert_qp_went_around(qp, summary)
    assert summary["reached"] is True and "goal reached" in out.stdout
    # the obstacle and the table are drawn in the replay's scene
    html = paths["html"].read_text()
    blobs = [base64.b64decode(b) for b in re.findall(r"base64,([A-Za-z0-9+/=]+)", html)]
    assert any(b"/scene/obstacle" in b for b in blobs) and any(b"/scene/table" in b for b in blobs)
    assert paths["plot"].stat().st_size > 0


def _assert_qp_went_around(qp, summary):
    """The LTV-QP MPC's hard rows, linearised along its plan, hold on the plant to a few mm."""
    assert qp["min_clearance_m"] > 0.05 - 0.005, qp
    assert qp["worst_violation_by_kind"]["half_space"] <= 0.005, qp
    assert qp["worst_violation_by_kind"]["velocity"] <= 0.05, qp  # rad/s: the plant between samples
    assert qp["torque_limits_respected"] and qp["final_error_rad"] < 0.01 and qp["fallbacks"] == 0, qp
    assert qp["compute_ms_median"] > 0 and qp["samples"] > 0
    assert summary["ltv_qp"]["backend"] == "dense" and summary["ltv_qp"]["rows"] == 25 * summary["constraint_rows"]


def test_avoid_panda_qp_and_nonlinear_mpc_go_around(tmp_path):
    out = run_avoid("--robot", "panda", "--duration", "2.0", "--json", str(tmp_path / "a.json"), "--html", "",
                    "--plot", "")
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads((tmp_path / "a.json").read_text())
    runs = summary["runs"]
    assert runs["clipped LQR (straight path)"]["min_clearance_m"] < 0
    _assert_qp_went_around(runs["LTV-QP MPC with constraint rows"], summary)
    assert runs["nonlinear MPC (iLQR, 1 it/solve)"]["min_clearance_m"] > 0.045


def test_avoid_rejects_a_bad_radius(tmp_path):
    out = run_avoid("--radius", "-1", "--json", str(tmp_path / "a.json"), "--html", "", "--plot", "")
    assert out.returncode == 2 and "--radius" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "a.json").exists()
