"""solve.py keeps compilation out of the solve time and says when it compiles:
in a process whose numba cache is empty the kernels compile once (one line on
stderr, compile_s > 0), and the next process loads them (compile_s = 0)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from armstack.problems import SPEC_DIR

ROOT = Path(__file__).resolve().parents[2]


def solve_json(env):
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "solve.py"), str(SPEC_DIR / "ur5_reach.json"),
                          "--json"], capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout), out.stderr


def test_solve_reports_solve_compile_and_process_time():
    report, _ = solve_json(dict(os.environ))
    assert report["converged"]
    assert report["wall_time_s"] > 0 and report["compile_s"] >= 0
    assert report["process_s"] >= report["wall_time_s"]


@pytest.mark.slow
def test_first_process_compiles_once_and_says_so(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    first, err = solve_json(env)
    assert first["compile_s"] > 0 and first["converged"]
    assert err.count("compiling the numba kernels") == 1, err
    assert first["process_s"] >= first["compile_s"]
    second, err = solve_json(env)
    assert second["compile_s"] == 0.0 and "compiling" not in err, err
    assert second["iterations"] == first["iterations"] and second["cost"] == first["cost"]
