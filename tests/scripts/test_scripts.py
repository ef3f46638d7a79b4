"""Every script runs (short settings) and prints what it promises."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from task_runs import task_run
from script_runs import run_python

from armstack.problems import SPEC_DIR

ROOT = Path(__file__).resolve().parents[2]


def run_script(name, *args, timeout=300):
    out = run_python([str(ROOT / "scripts" / name), *args], timeout=timeout, cwd=ROOT)
    return out


def test_demo_writes_summary(tmp_path):
    path = tmp_path / "demo.json"
    out = run_script("demo.py", "--robot", "panda", "--json", str(path), "--repeats", "10")
    assert out.returncode == 0, out.stderr
    summary = json.loads(path.read_text())
    assert summary["nq"] == 7 and summary["ee_frame"] == "panda_hand_tcp"
    assert len(summary["gravity_torque_at_reference_Nm"]) == 7
    assert f"wrote {path}" in out.stdout


def test_demo_rejects_unknown_robot(tmp_path):
    path = tmp_path / "demo.json"
    out = run_script("demo.py", "--robot", "ur55", "--json", str(path))
    assert out.returncode == 2
    assert "unknown arm 'ur55'" in out.stderr
    assert "Traceback" not in out.stderr
    assert not path.exists()


def test_bench_models_prints_ratios():
    out = run_script("bench_models.py", "--robots", "ur5", "--horizon", "5", "--rounds", "2", "--inner", "20")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    ratios = result["arms"]["ur5"]["ratios"]
    for key in ("derivatives_over_raw_computeABADerivatives", "derivatives_along_over_raw_computeABADerivatives"):
        assert ratios[key] > 0
    # The verdict: each targeted ratio with its target, met or missed, also said on stderr.
    v = result["verdict"]
    assert [(c["ratio"], c["target"]) for c in v["checks"]] == [
        ("ur5: derivatives_over_raw_computeABADerivatives", "<= 1.5"),
        ("ur5: derivatives_along_over_raw_computeABADerivatives", "<= 1.2")]
    assert all(c["met"] == (c["value"] <= float(c["target"][3:])) for c in v["checks"])
    assert v["all_met"] == (v["missed"] == 0) and "bench_models verdict:" in out.stderr


@pytest.mark.parametrize("bad", [["--horizon", "0"], ["--robots", "nope"]])
def test_bench_models_rejects_bad_arguments(bad):
    out = run_script("bench_models.py", *bad)
    assert out.returncode == 2 and "Traceback" not in out.stderr


@pytest.mark.drake
def test_hold_pins_its_key_numbers(tmp_path_factory):
    out = task_run(tmp_path_factory, "hold.py", "--duration", "1.5", "--pulse-start", "0.6")  # the replay test's too
    paths = {"json": out.paths["json"], "png": out.paths["plot"]}
    assert out.returncode == 0, out.stderr
    runs = json.loads(paths["json"].read_text())["runs"]
    pulse, pd, pid = runs.values()
    assert pulse["final_error_rad"] < 1e-3
    assert pulse["peak_deviation_during_pulse_rad"] > 1e-2
    assert pd["steady_state_error_rad"] > 5e-3  # PD sags under the unmodelled payload
    assert pid["final_error_rad"] < 0.1 * pd["final_error_rad"]  # the integral removes most of it
    assert paths["png"].stat().st_size > 10_000


@pytest.mark.drake
def test_reach_pins_its_key_numbers(tmp_path):
    path = tmp_path / "reach.json"
    out = run_script("reach.py", "--robot", "panda", "--duration", "2", "--html", "", "--plot", "", "--json", str(path))
    assert out.returncode == 0, out.stderr
    m = json.loads(path.read_text())["metrics"]
    assert m["final_error_rad"] < 1e-3
    assert m["settling_time_s"] < 1.5
    assert m["max_u_over_limit"] <= 1.0 + 1e-9


@pytest.mark.drake
@pytest.mark.parametrize("script", ["hold.py", "reach.py"])
def test_task_rejects_unwritable_output_before_running(tmp_path, script):
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = run_script(script, "--json", str(blocker / "x.json"), "--html", "", "--plot", "")
    assert out.returncode != 0
    assert "is a file, not a directory" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.drake
def test_bench_systems_prints_ratio():
    out = run_script("bench_systems.py", "--duration", "0.2", "--repeats", "1")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["ratio_armstack_over_drake_cpp"] > 0 and result["ratio_armstack_cxx_over_drake_cpp"] > 0
    assert max(result["final_error_rad"].values()) < 0.1 and set(result["final_error_rad"]) == {
        "armstack", "armstack_cxx", "python_floor", "drake_cpp"}
    # The floor replays the PD block's torques: the same trajectory, to the bit.
    assert result["final_error_rad"]["python_floor"] == result["final_error_rad"]["armstack"]
    assert all(np.isfinite(result[k]) for k in ("per_step_overhead_python_floor_us", "pd_law_per_sample_us"))
    python_block, cxx_block = result["verdict"]["checks"]
    assert python_block["target"] == "<= 1.5" and python_block["met"] == (result["ratio_armstack_over_drake_cpp"] <= 1.5)
    assert cxx_block["target"] == "<= 1.5" and cxx_block["met"] == (result["ratio_armstack_cxx_over_drake_cpp"] <= 1.5)
    assert "bench_systems verdict:" in out.stderr


def _replay_paths(html: str) -> set:
    """The Meshcat paths a StaticHtml replay sets objects at (its msgpack commands)."""
    import base64
    import re

    import msgpack

    paths = set()
    for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html):
        try:
            cmd = msgpack.unpackb(base64.b64decode(blob), strict_map_key=False)
        except Exception:  # noqa: BLE001 - not a command blob (the viewer's own assets)
            continue
        if isinstance(cmd, dict) and cmd.get("type") == "set_object":
            paths.add(cmd.get("path"))
    return paths


@pytest.mark.drake
def test_balance_pins_its_key_numbers(tmp_path):
    path = tmp_path / "balance.json"
    out = run_script("balance.py", "--grid", "3", "--half-width", "1.2", "--duration", "3", "--robots", "ur5",
                     "--html", str(tmp_path / "b.html"),
                     "--plot", str(tmp_path / "b.png"), "--json", str(path), "--no-progress")
    assert out.returncode == 0, out.stderr
    assert "v = 0 slice" in out.stdout
    result = json.loads(path.read_text())
    dp = result["double_pendulum"]
    # At 1.2 rad the corners (0.3 N·m) cannot be held; the centre can.
    assert 0 < dp["fraction_stabilised"] < 1
    ok = np.array(dp["ok"])
    assert ok[4], "the start nearest upright should be stabilised"
    assert len(ok) == len(dp["starts"]) == len(dp["max_excursion_rad"]) == len(dp["max_u_over_limit"]) == 9
    # Stabilised: stayed in the neighbourhood with torques checked against the limits.
    assert all(e <= dp["neighbourhood_rad"] for e, k in zip(dp["max_excursion_rad"], ok) if k)
    assert all(r <= 1 + 1e-9 for r in dp["max_u_over_limit"])
    # The sublevel-set estimate, on the v = 0 slice: every start below the level
    # is stabilised, and it is the largest such level.
    assert dp["sublevel_slice"].startswith("v = 0")
    S = np.asarray(dp["S"])
    value = lambda q: float(np.r_[q, 0, 0] @ S @ np.r_[q, 0, 0])  # noqa: E731
    np.testing.assert_allclose([value(q) for q in dp["starts"]], dp["cost_to_go"], rtol=1e-12)
    assert min(value(q) for q in dp["failed_starts"]) == pytest.approx(dp["sublevel_level"])
    assert all(value(q) >= dp["sublevel_level"] for q in dp["failed_starts"])
    assert 0 < dp["fraction_inside_sublevel_set"] <= dp["fraction_stabilised"]
    # No start reaches the limit inside the unsaturated level: a subset of the estimate.
    assert dp["unsaturated_level"] <= dp["sublevel_level"]
    assert all(r < 1 - 1e-6 for v, r in zip(dp["cost_to_go"], dp["max_u_over_limit"]) if v < dp["unsaturated_level"])
    runs = result["arm_pulse"]["ur5"]["runs"]
    lqr, pd, mpc = runs["LQR"], runs["PD + g(q)"], runs["MPC (100 Hz)"]
    assert lqr["final_error_rad"] < 1e-3 and pd["final_error_rad"] < 1e-3 and mpc["final_error_rad"] < 1e-3
    assert mpc["max_u_over_limit"] <= 1.0 + 1e-9
    assert lqr["peak_deviation_rad"] < pd["peak_deviation_rad"]
    assert (tmp_path / "b.png").stat().st_size > 10_000
    html = (tmp_path / "b.html").read_text()
    assert "<script" in html and len(html) > 1_000_000  # viewer + embedded scene and animation
    assert "/goal/sphere" in _replay_paths(html), "the replay has no goal marker"


def test_balance_checks_the_torques_on_the_trace_not_the_clipping():
    """A run that ends upright within the neighbourhood but whose logged
    torques exceed the limits (commanded or applied) is not stabilised."""
    from types import SimpleNamespace

    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import balance
    finally:
        sys.path.pop(0)
    t = np.linspace(0, 1, 11)
    x = np.zeros((11, 4))
    x[0, :2] = 0.2
    limits = np.array([0.3, 0.3])
    u = np.full((11, 2), 0.1)
    good = SimpleNamespace(t=t, x=x, u_cmd=u, u=u, torque_limits=limits)
    assert balance.judge_start(good, 2.0)["ok"]
    over = u.copy()
    over[3, 1] = -0.31
    for trace in (SimpleNamespace(t=t, x=x, u_cmd=over, u=u, torque_limits=limits),
                  SimpleNamespace(t=t, x=x, u_cmd=u, u=over, torque_limits=limits)):
        judged = balance.judge_start(trace, 2.0)
        assert not judged["ok"] and judged["max_u_over_limit"] == pytest.approx(0.31 / 0.3)
    far = x.copy()
    far[5, 0] = 2.5  # swung out of the neighbourhood and back
    assert not balance.judge_start(SimpleNamespace(t=t, x=far, u_cmd=u, u=u, torque_limits=limits), 2.0)["ok"]


PROBLEMS = SPEC_DIR


def test_solve_prints_the_promised_json():
    out = run_script("solve.py", str(PROBLEMS / "ur5_reach.json"), "--solver", "ilqr", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    for key in ("solver", "converged", "iterations", "cost", "wall_time_s", "max_u_over_limit", "goal_error",
                "reached", "criterion", "compile_s", "process_s"):
        assert key in report
    assert "max_abs_u_over_limit" not in report  # one name, a ratio, as every task reports it
    assert report["converged"] and abs(report["cost"] - 0.245723) / 0.245723 < 1e-3
    # max |u_i| / limit_i, a ratio (an excess would be 0 here): the plan uses about half the UR5's torque.
    assert 0.3 < report["max_u_over_limit"] <= 1.0, report["max_u_over_limit"]
    assert report["reached"] and report["goal_error"] < 1e-2


def test_solve_reports_a_missed_goal_apart_from_convergence():
    out = run_script("solve.py", str(PROBLEMS / "ur5_reach.json"), "--json", "--goal-tol", "1e-9")
    # A missed goal exits 1, as every task does; the JSON report is printed all the same.
    assert out.returncode == 1 and "Traceback" not in out.stderr, out.stderr
    report = json.loads(out.stdout)
    assert report["converged"] and not report["reached"], report
    assert "1e-09" in report["criterion"]
    out = run_script("solve.py", str(PROBLEMS / "ur5_reach.json"), "--goal-tol", "1e-9")
    assert out.returncode == 1 and "goal missed" in out.stdout, out.stdout + out.stderr


@pytest.mark.parametrize("args, match", [(["/nonexistent.json"], "problem spec not found"),
                                         ([str(PROBLEMS / "ur5_reach.json"), "--maxiter", "0"], "--maxiter")])
def test_solve_rejects_bad_input(args, match):
    out = run_script("solve.py", *args)
    assert out.returncode == 2 and match in out.stderr and "Traceback" not in out.stderr


def _diverging_spec(tmp_path, name):
    """A shipped spec with dt = 2 s (the double pendulum) or 5 s (the ur5):
    the initial rollout blows up to inf/NaN."""
    spec = json.loads((PROBLEMS / f"{name}.json").read_text())
    spec["dynamics"]["dt"] = {"pendulum_swingup": 2.0, "ur5_reach": 5.0}[name]
    path = tmp_path / f"{name}_diverging.json"
    path.write_text(json.dumps(spec))
    return path


@pytest.mark.parametrize("name", ["pendulum_swingup", "ur5_reach"])  # a state goal and a frame goal
def test_solve_of_a_diverging_rollout_fails_with_a_json_result(tmp_path, name):
    path = _diverging_spec(tmp_path, name)
    out = run_script("solve.py", str(path), "--json")
    assert out.returncode == 1, out.stderr
    assert "Traceback" not in out.stderr and "NaN" not in out.stdout and "Infinity" not in out.stdout
    report = json.loads(out.stdout)
    assert report["converged"] is False and report["goal_error"] is None and report["cost"] is None
    assert report["finite_trajectory"] is False
    assert report["reason"] == "no finite trajectory: initial rollout has a non-finite cost"
    # The summary line says the same, with the same status.
    out = run_script("solve.py", str(path))
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert "did not converge (no finite trajectory" in out.stdout and "goal error n/a" in out.stdout


@pytest.mark.drake
@pytest.mark.slow
def test_swingup_pins_its_key_numbers(tmp_path_factory):
    """The full default swing-up: planned, tracked, caught; the open-loop run on
    the heavier plant misses, the feedback run arrives (the replay test's run too)."""
    out = task_run(tmp_path_factory, "swingup.py", "--no-progress")
    path = out.paths["json"]
    assert out.returncode == 0, out.stderr
    r = json.loads(path.read_text())
    assert r["plan"]["converged"] and r["plan"]["reached"] and r["plan"]["max_u_over_limit"] <= 1.0 + 1e-9  # of the planned (90 %) bounds
    assert r["reached"] and "upright" in r["criterion"]
    nominal, open_loop, feedback = r["runs"].values()
    assert nominal["reached"] and feedback["reached"]
    # The open loop is judged at the plan's end, not after holding its last torque.
    assert not open_loop["reached"] and open_loop["final_time_s"] == pytest.approx(3.0, abs=0.02)
    assert open_loop["final_angle_error_rad"] > 0.05
    for run in r["runs"].values():
        assert run["max_applied_u_over_limit"] <= 1.0 + 1e-9
    assert r["static_holding_torque_joint1_Nm"] > r["torque_limits_Nm"][0]
    assert out.paths["html"].stat().st_size > 1_000_000


@pytest.mark.drake
def test_acrobot_swings_up_with_the_elbow_alone(tmp_path_factory):
    """The acrobot task with a short hold: the iLQR plan (elbow torque only,
    within 90 % of 20 N·m) ends upright, TVLQR + the LQR catch bring the Drake
    plant upright within the limit; replay and plot written."""
    out = task_run(tmp_path_factory, "acrobot.py", "--hold", "0.5", "--no-progress")  # the replay test's run too
    path = out.paths["json"]
    assert out.returncode == 0, out.stderr
    r = json.loads(path.read_text())
    assert r["actuated_joints"] == ["elbow"] and r["torque_limits_Nm"] == [20.0]
    assert r["plan"]["converged"] and r["plan"]["reached"] and r["plan"]["max_u_over_limit"] <= 1.0 + 1e-9
    assert r["reached"] and r["run"]["reached"] and "upright" in r["criterion"]
    assert r["run"]["final_angle_error_rad"] < 0.05 and r["run"]["max_applied_u_over_limit"] <= 1.0 + 1e-9
    assert r["run"]["final_time_s"] == pytest.approx(3.5, abs=0.02)
    # The RK4 plan starts from the compiled Euler plan: 34 iterations, not 161 from rest (17 s).
    guess = r["plan"]["initial_guess"]
    assert guess["plan"] == "semi_implicit_euler" and r["plan"]["iterations"] < 60, r["plan"]
    assert r["plan"]["wall_time_s"] + guess["wall_time_s"] < 10.0, r["plan"]  # about 2 s; 17 s from rest
    assert out.paths["html"].stat().st_size > 1_000_000 and out.paths["plot"].stat().st_size > 10_000
    assert "goal reached" in out.stdout


@pytest.mark.drake
def test_reach_ilqr_pins_its_key_numbers(tmp_path):
    path = tmp_path / "r.json"
    out = run_script("reach.py", "--planner", "ilqr", "--duration", "0.6", "--html", "", "--plot", "",
                     "--json", str(path))
    assert out.returncode == 0, out.stderr
    r = json.loads(path.read_text())
    assert r["plan"]["converged"] and r["ee_error_on_plant_m"] < 5e-3 and r["max_u_over_limit"] <= 1.0


def test_bench_ilqr_without_crocoddyl():
    out = run_script("bench_ilqr.py", str(PROBLEMS / "ur5_reach.json"), "--repeats", "1",
                     "--crocoddyl-python", sys.executable.replace("python", "python-missing"))
    assert out.returncode == 2 and "does not exist" in out.stderr
    out = run_script("bench_ilqr.py", str(PROBLEMS / "ur5_reach.json"), "--repeats", "1", "--min-time", "0")
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)["problems"]["ur5_reach"]["armstack_ilqr"]
    assert r["converged"] and r["wall_time_s"] > 0
    # Without Crocoddyl's environment it says how to make it, and its verdict says it has no target.
    if not (ROOT / ".venv-crocoddyl").exists():
        assert "make crocoddyl-venv" in out.stderr and "make crocoddyl-venv" in json.loads(out.stdout)["crocoddyl_missing"]
    assert json.loads(out.stdout)["verdict"]["all_met"] is None and "bench_ilqr verdict" in out.stderr



def test_bench_ilqr_reports_a_crocoddyl_that_fails_and_still_times_armstack(tmp_path):
    """A Crocoddyl environment whose solver process dies at start (a stand-in python that
    prints an error and exits 1): the spec's result names the error, armstack's solves are
    timed, and no ratio is made up."""
    fake = tmp_path / "python"
    fake.write_text("#!/bin/sh\necho 'ImportError: no module named crocoddyl' >&2\nexit 1\n")
    fake.chmod(0o755)
    out = run_script("bench_ilqr.py", str(PROBLEMS / "ur5_reach.json"), "--repeats", "2", "--min-time", "0",
                     "--crocoddyl-python", str(fake))
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)["problems"]["ur5_reach"]
    assert r["crocoddyl_error"] == ["ImportError: no module named crocoddyl"]
    assert "ratio_wall_time_armstack_over_crocoddyl" not in r and r["armstack_ilqr"]["solves"] == 2

@pytest.mark.drake
def test_reach_mpc_beats_clipped_lqr(tmp_path):
    path = tmp_path / "r.json"
    out = run_script("reach.py", "--controller", "mpc", "--robot", "panda", "--offset", "1.0", "--duration", "1.5",
                     "--html", "", "--plot", "", "--json", str(path))
    assert out.returncode == 0, out.stderr
    r = json.loads(path.read_text())
    assert r["unclipped_lqr_max_u_over_limit_at_start"] > 2  # unconstrained LQR asks for more than the limits
    mpc, lqr = r["runs"]["MPC (hard torque bounds)"], r["runs"]["clipped LQR"]
    assert mpc["max_u_over_limit"] <= 1.0 + 1e-9 and mpc["fallback_steps"] == 0
    assert mpc["final_error_rad"] < 1e-3
    assert mpc["overshoot_percent"] < lqr["overshoot_percent"]


@pytest.mark.drake
@pytest.mark.slow
def test_swingup_with_mpc_tracker(tmp_path):
    path = tmp_path / "s.json"
    out = run_script("swingup.py", "--tracker", "mpc", "--html", "", "--plot", "", "--json", str(path),
                     "--no-progress", timeout=600)
    assert out.returncode == 0, out.stderr
    r = json.loads(path.read_text())
    nominal, open_loop, feedback = r["runs"].values()
    assert nominal["reached"] and feedback["reached"] and not open_loop["reached"]
    assert nominal["max_u_over_limit"] <= 1.0 + 1e-9


def test_bench_mpc_prints_ratios():
    # (the constraints and scene sections: tests/scripts/test_bench_mpc.py)
    out = run_script("bench_mpc.py", "--horizon", "5", "--steps", "5", "--no-scene", "--no-constraints")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    results = report["results"]
    assert [r["mode"] for r in results] == ["lti", "ltv"]
    assert all(r["overhead_ratio_median"] > 1 for r in results)
    # Constant window (regulation) in "results", moving window (tracking) in "tracking"; OSQP's
    # update time is reported next to its solve and polish times.
    assert [(r["mode"], r["window"]) for r in results + report["tracking"]] == [
        ("lti", "constant"), ("ltv", "constant"), ("lti", "moving"), ("ltv", "moving")]
    assert all(set(r["osqp_ms"]) == {"solve", "polish", "update", "total"} for r in results + report["tracking"])


@pytest.mark.drake
def test_readme_example_runs(tmp_path):
    text = (ROOT / "README.md").read_text()
    start = text.index("## Using the blocks in your own Drake diagram")
    block = text[text.index("```python", start) + len("```python") : text.index("```", text.index("```python", start) + 9)]
    # Run as a user would, outside the checkout: only the installed armstack is importable.
    out = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr


@pytest.mark.drake
def test_compare_writes_table_and_numbers(tmp_path):
    out = run_script("compare.py", "--tasks", "hold_pulse", "joint_reach", "--md", str(tmp_path / "c.md"),
                     "--json", str(tmp_path / "c.json"), "--plot", str(tmp_path / "c.png"), "--no-progress")
    assert out.returncode == 0, out.stderr
    results = json.loads((tmp_path / "c.json").read_text())["results"]
    hold = results["hold_pulse (ur5)"]
    assert set(hold) == {"PD", "PID", "LQR", "MPC", "iLQR+TVLQR"}
    assert all(r["success"] and r["torque_violations"] == 0 for r in hold.values())
    assert "| controller |" in (tmp_path / "c.md").read_text()
    assert (tmp_path / "index.html").exists()


@pytest.mark.drake
def test_layered_stack_reaches(tmp_path_factory):
    out = task_run(tmp_path_factory, "layered.py", "--duration", "0.6", "--mpc-backend", "osqp")  # the replay test's too
    path = out.paths["json"]
    assert out.returncode == 0, out.stderr
    report = json.loads(path.read_text())
    runs = report["runs"]
    layered = runs["iLQR -> MPC 100 Hz -> PD 1 kHz"]
    assert layered["ee_error_m"] < 5e-3 and layered["max_u_over_limit"] <= 1.0
    assert layered["compute_ms_per_step"]["pd"]["steps"] > 5 * layered["compute_ms_per_step"]["mpc"]["steps"]
    # The MPC under the PD needs about the OSQP iterations of the MPC alone.
    osqp = report["mpc_osqp"]
    assert osqp["iterations_median_layered"] == layered["osqp_iterations_per_mpc_step"]["median"]
    assert osqp["layered_over_alone"] <= 1.5, osqp
    assert "OSQP iterations per MPC step (median): layered" in out.stdout


@pytest.mark.parametrize("script", sorted(p.name for p in (ROOT / "scripts").glob("*.py")))
def test_every_script_explains_itself(script):
    out = run_script(script, "--help", timeout=120)
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout and len(out.stdout) > 200


@pytest.mark.drake
def test_robustness_campaign_serial_smoke(tmp_path):
    out = run_script("robustness.py", "--serial", "--tasks", "balance", "--controllers", "PD", "MPC", "--levels", "0",
                     "0.5", "--runs", "1", "--duration", "0.5", "--md", str(tmp_path / "r.md"), "--json",
                     str(tmp_path / "r.json"), "--plot", str(tmp_path / "r.png"), "--no-progress")
    assert out.returncode == 0, out.stderr
    r = json.loads((tmp_path / "r.json").read_text())
    assert len(r["runs"]) == 4 and all(run["plant_torque_violations"] == 0 for run in r["runs"])
    assert "| balance / MPC |" in (tmp_path / "r.md").read_text()


@pytest.mark.drake
def test_swingup_that_misses_says_so_and_exits_1(tmp_path):
    """0.018 N·m cannot lift the pendulum: iLQR may stop (converged) but the
    task missed, and says so on its last line with status 1."""
    path = tmp_path / "s.json"
    out = run_script("swingup.py", "--torque-limit", "0.018", "--horizon", "50", "--maxiter", "20", "--hold", "0.1",
                     "--html", "", "--plot", "", "--json", str(path), "--no-progress")
    assert out.returncode == 1, out.stderr
    last = out.stdout.strip().splitlines()[-1]
    assert last.startswith("goal missed:") and "0.05 rad" in last
    assert "Traceback" not in out.stderr
    r = json.loads(path.read_text())  # everything is still written
    assert r["reached"] is False and r["plan"]["reached"] is False and isinstance(r["plan"]["converged"], bool)
    assert all(not run["reached"] for run in r["runs"].values())


@pytest.mark.drake
def test_task_that_reaches_says_so_and_exits_0(tmp_path_factory):
    out = task_run(tmp_path_factory, "reach.py", "--duration", "1.5")  # the replay test's run too
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1].startswith("goal reached: final joint error <")
    r = json.loads(out.paths["json"].read_text())
    assert r["reached"] is True and r["options"]["robot"] == "ur5"


@pytest.mark.parametrize("args, match", [
    (["--planner", "ilqr", "--controller", "mpc"], "--controller 'mpc' applies only with --planner none"),
    (["--html", "{d}/x.out", "--json", "{d}/x.out"], "--html and --json both write"),
    (["--plot", "{d}/index.html"], "index.html is the output folder's index"),
])
def test_reach_refuses_conflicting_options_before_writing(tmp_path, args, match):
    args = [a.format(d=tmp_path) for a in args]
    out = run_script("reach.py", *args, timeout=120)
    assert out.returncode == 2 and match in out.stderr and "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_help_shows_defaults_and_the_real_choices():
    out = run_script("reach.py", "--help", timeout=120)
    assert "(default: 0.5)" in out.stdout and "pd (default)" not in out.stdout
    assert "--planner {none,ilqr}" in out.stdout
    assert "LQR vs PD vs MPC" in run_script("balance.py", "--help", timeout=120).stdout


@pytest.mark.parametrize("script, args", [
    ("balance.py", ["--readme", "--grid", "3"]), ("balance.py", ["--readme", "--json", "x.json"]),
    ("compare.py", ["--readme", "--seed", "1"]), ("compare.py", ["--readme", "--plot", "x.png"]),
    ("robustness.py", ["--readme", "--runs", "1"]), ("robustness.py", ["--readme", "--md", "x.md"]),
])
def test_readme_regeneration_refuses_other_options(script, args):
    """--readme writes the committed figures at the committed options: any
    other option, or an output path of one's own, is a usage error before
    anything runs or is written."""
    readme = (ROOT / "README.md").read_text()
    out = run_script(script, *args, timeout=120)
    assert out.returncode == 2 and "--readme" in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert (ROOT / "README.md").read_text() == readme
