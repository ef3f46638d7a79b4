"""scripts/bench_csqp.py on tiny settings: armstack's side (pin plant, Drake plant) and, where
Crocoddyl's environment has mim_solvers, the CSQP side in the same run."""

import json
import os
import subprocess
from pathlib import Path

import pytest
from script_runs import run_python

ROOT = Path(__file__).resolve().parents[2]
#: Crocoddyl's environment (``make crocoddyl-venv``); ARMSTACK_CROCODDYL_PYTHON overrides it (a worktree
#: without its own copy).
CROCODDYL_PYTHON = Path(os.environ.get("ARMSTACK_CROCODDYL_PYTHON", ROOT / ".venv-crocoddyl" / "bin" / "python"))
TINY = ["--duration", "0.1", "--goal-time", "0.1", "--horizon", "5", "--repeats", "1"]


def run_bench(*args, timeout=600):
    return run_python([str(ROOT / "scripts" / "bench_csqp.py"), *TINY, *args], timeout=timeout, cwd=ROOT)


def _check_armstack_side(results, margin=0.02):
    for name in ("ltv_qp", "nmpc"):
        r = results[name]
        assert r["steps"] == 10 and 0 < r["step_ms_median"] <= r["step_ms_p99"], (name, r)
        assert r["fallbacks"] == 0, (name, r)
        # the hard rows keep the tool out of the sphere and above the plane (within the plant's
        # departure from the model: a few mm at this speed; the benchmark's verdict judges the margin)
        assert r["min_clearance_m"] > margin / 2 and r["min_plane_margin_m"] > margin / 2, (name, r)
        assert "pin" in r["plant"] or "pinocchio" in r["plant"], r["plant"]
    assert "task FrameTarget" in results["nmpc"]["controller"]


def test_bench_csqp_armstack_side_alone():
    out = run_bench("--no-csqp", "--no-drake")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    _check_armstack_side(report["results"])
    assert "csqp" not in report["results"] and "make crocoddyl-venv" in report["csqp_missing"]
    assert "ltv_qp_drake_plant" not in report["results"]  # --no-drake
    assert set(report) >= {"load_average_before", "load_average_after", "scene", "verdict"}
    # Without CSQP no ratio and no goal-error row: only the clearance rows, each with its target.
    names = [c["ratio"] for c in report["verdict"]["checks"]]
    assert names and not any("csqp" in n for n in names), names
    assert "bench_csqp verdict:" in out.stderr


@pytest.mark.drake
def test_bench_csqp_drake_plant_run():
    out = run_bench("--no-csqp")
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)["results"]["ltv_qp_drake_plant"]
    assert "Drake" in r["plant"] and r["steps"] >= 10 and r["step_ms_median"] > 0, r
    assert r["min_clearance_m"] > 0.01 and r["min_plane_margin_m"] > 0.01, r


def _mim_solvers_missing() -> str:
    if not CROCODDYL_PYTHON.exists():
        return f"Crocoddyl's environment not found ({CROCODDYL_PYTHON}): make crocoddyl-venv"
    probe = subprocess.run([str(CROCODDYL_PYTHON), "-c", "import crocoddyl, mim_solvers"],
                           capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:
        return f"mim_solvers does not import in {CROCODDYL_PYTHON} (make crocoddyl-venv installs mim-solvers==0.3.0)"
    return ""


def test_bench_csqp_with_the_csqp_side():
    why = _mim_solvers_missing()
    if why:
        pytest.skip(why)
    out = run_bench("--no-drake", "--crocoddyl-python", str(CROCODDYL_PYTHON))
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert "csqp_missing" not in report, report.get("csqp_missing")
    results = report["results"]
    _check_armstack_side(results)
    c = results["csqp"]
    assert c["steps"] == 10 and c["sqp_iterations_median"] == 1 and c["qp_iterations_median"] >= 1, c
    assert c["versions"]["crocoddyl"] == "3.2.1" and c["versions"]["pinocchio"] == "4.0.0", c["versions"]
    assert c["min_clearance_m"] > 0.0 and c["min_plane_margin_m"] > 0.0, c
    # The same start and goal on both sides: after 0.1 s every controller has moved the tool
    # about the same way (goal errors within 5 cm of each other; the goal is 31 cm away).
    errors = [results[k]["goal_error_m"] for k in ("csqp", "ltv_qp")]
    assert max(errors) - min(errors) < 0.05, errors
    checks = {r["ratio"]: r for r in report["verdict"]["checks"]}
    assert checks["ltv_qp step median / csqp"]["value"] == pytest.approx(report["ratio_step_median_ltv_qp_over_csqp"])
    assert "nmpc step median / csqp" in checks
