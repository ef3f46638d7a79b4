"""scripts/bench_mpc.py: per-backend step times against the raw solver calls (short settings)."""

import json
from pathlib import Path

import pytest
from script_runs import run_python

ROOT = Path(__file__).resolve().parents[2]


def run_script(*args, timeout=600):
    return run_python([str(ROOT / "scripts" / "bench_mpc.py"), *args], timeout=timeout, cwd=ROOT)


def test_bench_mpc_quick_grid_reports_every_backend_against_raw_calls():
    out = run_script("--quick", "--horizons", "5", "--steps", "6")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)  # OSQP's C-level prints go to stderr
    grid = report["grid"]
    cells = [(r["mode"], r["window"], r["backend"]) for r in grid]
    assert cells == [(m, w, b) for w in ("constant", "moving") for m in ("lti", "ltv")
                     for b in ("osqp", "dense", "auto")]
    assert {r["robot"] for r in grid} == {"ur5"} and {r["horizon"] for r in grid} == {5}
    for r in grid:
        assert r["fallbacks"] == 0 and r["step_ms"]["median"] > 0 and r["solver_ms"]["median"] > 0
        assert r["step_ms"]["p99"] >= r["step_ms"]["median"]
        if r["backend"] == "dense":
            assert set(r["raw_ms"]) == {"daqp_ldp", "daqp_model", "daqp_stateless", "osqp", "osqp_own"}
            assert set(r["ratio_to_raw"]) == set(r["raw_ms"])
            assert "condense_ms" in r
            # The replays solved the same QPs as the dense step.
            assert max(r["raw_du0_vs_dense"].values()) < 1e-6, r["raw_du0_vs_dense"]
        if r["backend"] == "auto":
            assert r["resolved_backend"] == "dense" and r["auto_vs_slower"] > 0
    assert set(report["load"]) == {"before", "after"}
    # The OSQP runs of the first cell keep the layout of the older report.
    assert [(r["mode"], r["window"]) for r in report["results"] + report["tracking"]] == [
        ("lti", "constant"), ("ltv", "constant"), ("lti", "moving"), ("ltv", "moving")]
    assert all(set(r["osqp_ms"]) == {"solve", "polish", "update", "total"} for r in report["results"])
    # The constraints section: torque-only, constrained (each backend) and nonlinear MPC steps.
    c = report["constraints"]
    assert c["robot"] == "ur5" and c["horizon"] == 5 and c["rows"] == 5 * c["rows_per_knot"] > 0
    assert set(c["runs"]) == {"torque_only/osqp", "constrained/osqp", "torque_only/dense", "constrained/dense",
                              "nmpc_torque_only", "nmpc"}
    for name, r in c["runs"].items():
        assert r["step_ms"]["median"] > 0 and r["solver_ms"]["median"] > 0, name
    assert c["runs"]["constrained/dense"]["steps_with_active_constraint_rows"] > 0
    assert c["runs"]["constrained/dense"]["fallbacks"] == 0
    assert set(c["ratios"]) == {f"{k} ({b})" for b in ("osqp", "dense") for k in (
        "constrained/torque_only", "nmpc/constrained", "nmpc_torque_only/torque_only")}
    assert c["targets"] == {"constrained/torque_only": 1.5, "nmpc/ltv": 2.0}
    # The verdict: each targeted ratio with its target, met or missed.
    checks = {r["ratio"]: r for r in report["verdict"]["checks"]}
    assert set(checks) == set(c["ratios"])
    for name, r in checks.items():
        assert r["value"] == c["ratios"][name] and r["met"] == (r["value"] <= float(r["target"][3:])), r
    assert "bench_mpc verdict:" in out.stderr


@pytest.mark.parametrize("bad", [["--horizons", "0"], ["--robots", "nope"], ["--backends", "qpoases"],
                                 ["--repeats", "0"], ["--velocity-fraction", "2"],
                                 ["--sections", "nope"]])
def test_bench_mpc_rejects_bad_arguments(bad):
    out = run_script(*bad)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr


def test_bench_mpc_scene_section_alone_reports_steps_distances_and_pairs():
    out = run_script("--sections", "scene", "--robots", "panda", "--scene-horizon", "5", "--steps", "4",
                     "--scene-sweep-steps", "3", "--repeats", "1")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["grid"] == [] and "constraints" not in report
    s = report["scene"]
    assert s["horizon"] == 5 and s["steps"] == 4 and list(s["robots"]) == ["panda"]
    r = s["robots"]["panda"]
    assert r["scene"] == "shelf" and r["guided"] and r["n_pairs"]["hull"] > 0 and r["n_pairs"]["spheres"] > 0
    assert set(r["runs"]) == {f"{k}/{a}" for k in ("ltv", "nmpc") for a in ("hull", "spheres")}
    for name, run in r["runs"].items():
        assert run["step_ms"]["p99"] >= run["step_ms"]["median"] > 0, name
        assert run["distance_ms"]["median"] > 0 and 0 < run["distance_share"] < 1 and "rest_ms" in run, name
        assert run["queries_median"] >= 1 and run["pair_knots_median"] >= run["pairs_measured_median"], name
        assert run["n_pairs"] == r["n_pairs"][name.split("/")[1]] and len(run["first_step_ms"]) == 1, name
    assert r["runs"]["ltv/hull"]["backend"] in ("osqp", "dense") and "active_pairs" in r["runs"]["ltv/hull"]
    assert set(r["ratios"]) == {"nmpc/ltv (hull)", "nmpc/ltv (spheres)"}
    # The sweep: every variant in both approximations, self-collision adding pairs.
    sweep = {(row["variant"], row["approximation"]): row for row in r["sweep"]}
    assert {v for v, _ in sweep} >= {"no scene, self", "all obstacles", "all obstacles, self"}
    for a in ("hull", "spheres"):
        assert sweep[("all obstacles, self", a)]["n_pairs"] == r["n_pairs"][a]
        assert sweep[("all obstacles, self", a)]["n_pairs"] > sweep[("all obstacles", a)]["n_pairs"]
    # The verdict: the scene's four checks (no timing asserted, only the bookkeeping).
    checks = report["verdict"]["checks"]
    assert [c["target"] for c in checks] == ["<= 3", "<= 1.5", "<= 2", "<= 2"]
    assert checks[0]["value"] == r["runs"]["ltv/hull"]["step_ms"]["median"]
    assert "bench_mpc verdict:" in out.stderr
