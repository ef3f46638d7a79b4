"""The closed-loop task scripts give the same metrics with either MPC backend
(``--mpc-backend osqp`` or ``dense``; seeded runs, short settings)."""

import json
from pathlib import Path

import pytest
from script_runs import run_python

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.drake

TOL = 1e-6  # rad (and the other metrics, relative to max(1, |value|))
# Timings, solver iterations, the backend's name and layered.py's OSQP report (OSQP only) differ by design.
NOT_COMPARED = ("time", "_ms", "iterations", "backend", "layered_over_alone", "outputs", "mpc_osqp")


def run_script(name, *args, timeout=600):
    return run_python([str(ROOT / "scripts" / name), *args], timeout=timeout, cwd=ROOT)


def _leaves(obj, path=""):
    if isinstance(obj, dict):
        for key, value in obj.items():
            yield from _leaves(value, f"{path}/{key}")
    elif isinstance(obj, list):
        for i, value in enumerate(obj):
            yield from _leaves(value, f"{path}[{i}]")
    else:
        yield path, obj


def _metrics(path):
    return {k: v for k, v in _leaves(json.loads(path.read_text())) if not any(s in k for s in NOT_COMPARED)}


def _assert_same_metrics(a, b):
    assert a.keys() == b.keys()
    for key, x in a.items():
        y = b[key]
        if isinstance(x, float) and isinstance(y, (int, float)):
            assert abs(x - y) <= TOL * max(1.0, abs(x)), f"{key}: osqp {x!r}, dense {y!r}"
        else:
            assert x == y, f"{key}: osqp {x!r}, dense {y!r}"


@pytest.mark.parametrize("script, args", [
    ("reach.py", ["--controller", "mpc", "--robot", "ur5", "--offset", "1.0", "--duration", "0.8"]),
    ("layered.py", ["--duration", "0.3", "--hold", "0.1"]),
])
def test_closed_loop_metrics_are_the_same_with_either_backend(tmp_path, script, args):
    runs = {}
    for backend in ("osqp", "dense"):
        path = tmp_path / f"{backend}.json"
        out = run_script(script, *args, "--html", "", "--plot", "", "--json", str(path), "--mpc-backend", backend)
        assert out.returncode in (0, 1), out.stderr  # 1: the task missed its goal (judged the same below)
        runs[backend] = (out.returncode, path)
        assert json.loads(path.read_text())["mpc_backend"] == backend
    assert runs["osqp"][0] == runs["dense"][0]
    _assert_same_metrics(_metrics(runs["osqp"][1]), _metrics(runs["dense"][1]))


def test_mpc_backend_option_is_checked():
    out = run_script("reach.py", "--controller", "mpc", "--mpc-backend", "qpoases")
    assert out.returncode == 2 and "--mpc-backend" in out.stderr and "Traceback" not in out.stderr
