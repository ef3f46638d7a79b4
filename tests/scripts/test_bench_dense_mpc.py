"""scripts/bench_dense_mpc.py runs (short settings) and prints the promised JSON."""

import json
from pathlib import Path

import pytest
from script_runs import run_python

ROOT = Path(__file__).resolve().parents[2]


def run_script(*args, timeout=600):
    return run_python([str(ROOT / "scripts" / "bench_dense_mpc.py"), *args], timeout=timeout, cwd=ROOT)


def test_bench_dense_mpc_prints_ratios_against_raw_calls():
    out = run_script("--robots", "ur5", "--horizons", "5", "--steps", "5")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)  # OSQP's C-level prints do not reach stdout
    results = report["results"]
    assert [(r["horizon"], r["mode"]) for r in results] == [(5, "lti"), (5, "ltv")]
    for r in results:
        assert r["dense"]["failures"] == 0
        assert r["dense"]["step_ms"]["median"] > 0 and r["osqp_step_ms"]["median"] > 0
        assert set(r["ratios_median"]) == {"daqp_stateless", "daqp_model", "osqp_step", "osqp_solve"}
        # The raw calls solved the same QPs as the dense step.
        assert r["daqp_stateless_du0_vs_dense"] < 1e-6 and r["daqp_model_du0_vs_dense"] < 1e-6
    assert "linearise_ms" in results[1]["dense"]
    assert report["verdict"]["checks"] == [] and "no target stated" in report["verdict"]["note"]


def test_bench_dense_mpc_crossover_names_the_faster_backend():
    out = run_script("--crossover", "--robots", "ur5", "--horizons", "5", "--modes", "lti", "--steps", "5")
    assert out.returncode == 0, out.stderr
    results = json.loads(out.stdout)["results"]
    assert [r["state_rows"] for r in results] == [0, 5 * 12]
    assert all(r["faster"] in ("dense", "osqp") for r in results)


@pytest.mark.parametrize("bad", [["--horizons", "0"], ["--robots", "nope"], ["--steps", "nan"]])
def test_bench_dense_mpc_rejects_bad_arguments(bad):
    out = run_script(*bad)
    assert out.returncode == 2 and "Traceback" not in out.stderr
