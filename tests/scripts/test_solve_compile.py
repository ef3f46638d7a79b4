"""solve.py keeps compilation out of the solve time and says when it compiles:
in a process whose numba cache lacks a kernel it compiles once (one line on
stderr, compile_s > 0), and the next process loads it (compile_s = 0)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from numba_caches import cache_without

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
    """One kernel of the solve (the cost sum) is not in the cache: the first
    process compiles it (and only it: the rest loads), the second loads it."""
    cache_without(tmp_path / "numba", "_ilqr_kernels.cost_sum")
    filled = set((tmp_path / "numba").rglob("*.nb[ic]"))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    first, err = solve_json(env)
    written = {p.name for p in set((tmp_path / "numba").rglob("*.nb[ic]")) - filled}
    assert written and all(name.startswith("_ilqr_kernels.cost_sum-") for name in written), written
    assert first["compile_s"] > 0 and first["converged"]
    assert err.count("compiling the numba kernels") == 1, err
    assert first["process_s"] >= first["compile_s"]
    second, err = solve_json(env)
    assert second["compile_s"] == 0.0 and "compiling" not in err, err
    assert second["iterations"] == first["iterations"] and second["cost"] == first["cost"]
