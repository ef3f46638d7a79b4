"""tests/script_runs.py: a script forked from the tests' server runs as ``python script.py``
does in a fresh interpreter -- the same exit status, stdout, stderr and files."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import script_runs
from numba_caches import cache_without
from script_runs import run_python

ROOT = Path(__file__).resolve().parents[1]

PROBE = textwrap.dedent("""\
    import atexit, json, os, sys
    atexit.register(lambda: print("atexit ran"))
    print(json.dumps({"argv": sys.argv[1:], "cwd": os.getcwd(), "path0": sys.path[0], "name": __name__,
                      "stdin": sys.stdin.read(), "env": os.environ.get("ARMSTACK_PROBE")}))
    print("to stderr", file=sys.stderr)
    mode = sys.argv[1]
    if mode == "raise":
        raise RuntimeError("boom")
    if mode == "exit":
        sys.exit(3)
    if mode == "message":
        sys.exit("a message")
    if mode == "sleep":
        import time
        time.sleep(60)
""")


def _both(argv, cwd, timeout=120):
    forked = run_python(argv, cwd=cwd, timeout=timeout)
    fresh = subprocess.run([sys.executable, *map(str, argv)], capture_output=True, text=True, cwd=cwd, timeout=timeout)
    return forked, fresh


@pytest.mark.parametrize("mode", ["return", "raise", "exit", "message"])
def test_a_forked_run_is_a_fresh_run(mode, tmp_path):
    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    (tmp_path / "elsewhere").mkdir()
    forked, fresh = _both([script, mode, "x y"], cwd=tmp_path / "elsewhere")
    assert forked.returncode == fresh.returncode == {"return": 0, "raise": 1, "exit": 3, "message": 1}[mode]
    assert forked.stdout == fresh.stdout
    report = json.loads(forked.stdout.splitlines()[0])
    assert report == {"argv": [mode, "x y"], "cwd": str(tmp_path / "elsewhere"), "path0": str(tmp_path),
                      "name": "__main__", "stdin": "", "env": None}
    assert forked.stdout.endswith("atexit ran\n")
    if mode == "raise":  # the traceback's frames differ (the fork runs the script through runpy); the error does not
        assert forked.stderr.startswith("to stderr\nTraceback (most recent call last):\n")
        assert forked.stderr.endswith("RuntimeError: boom\n") and fresh.stderr.endswith("RuntimeError: boom\n")
    else:
        assert forked.stderr == fresh.stderr


def test_a_task_script_forked_and_fresh_prints_and_writes_the_same(tmp_path):
    runs = []
    for how in ("forked", "fresh"):
        out = tmp_path / f"{how}.json"
        argv = [ROOT / "scripts" / "hold.py", "--duration", "1.5", "--pulse-start", "0.6", "--html", "", "--plot", "", "--json", out]
        run = run_python(argv, cwd=ROOT) if how == "forked" else subprocess.run(
            [sys.executable, *map(str, argv)], capture_output=True, text=True, cwd=ROOT, timeout=300)
        assert run.returncode == 0, run.stderr
        report = json.loads(out.read_text())
        runs.append((run.stdout.replace(str(out), "OUT"), run.stderr,
                     {k: v for k, v in report.items() if "time" not in k and "outputs" not in k}))
    assert runs[0] == runs[1]


def test_usage_errors_are_the_same_forked_and_fresh(tmp_path):
    forked, fresh = _both([ROOT / "scripts" / "reach.py", "--robot", "nope", "--json", tmp_path / "x.json"], tmp_path)
    assert forked.returncode == fresh.returncode == 2
    assert (forked.stdout, forked.stderr) == (fresh.stdout, fresh.stderr)
    assert "unknown arm 'nope'" in forked.stderr and not list(tmp_path.iterdir())


def test_a_run_past_its_timeout_is_killed_and_raises(tmp_path):
    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    with pytest.raises(subprocess.TimeoutExpired):
        run_python([script, "sleep"], cwd=tmp_path, timeout=1)
    assert run_python([script, "return"], cwd=tmp_path).returncode == 0  # the server serves on


def test_a_changed_environment_runs_a_real_subprocess(tmp_path, monkeypatch):
    if os.environ.get(script_runs.ALWAYS_SUBPROCESS) == "1":
        pytest.skip(f"{script_runs.ALWAYS_SUBPROCESS}=1: every run is a fresh interpreter")
    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    run_python([script, "return"], cwd=tmp_path)  # the server is up
    forks = []
    monkeypatch.setattr(script_runs._server, "run", lambda *a: forks.append(a))
    monkeypatch.setenv("ARMSTACK_PROBE", "set")
    out = run_python([script, "return"], cwd=tmp_path)
    assert json.loads(out.stdout.splitlines()[0])["env"] == "set" and not forks
    monkeypatch.delenv("ARMSTACK_PROBE")
    run_python([script, "return"], cwd=tmp_path)
    assert len(forks) == 1


@pytest.mark.slow
def test_a_server_whose_cache_lacks_a_kernel_compiles_it_and_starts_again(tmp_path, monkeypatch):
    """Its forks are then processes started after the cache was filled: they
    report no compile time and print no compile notice."""
    cache_without(tmp_path / "numba", "_ilqr_kernels.cost_sum")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    server = script_runs._Server()
    try:
        log = Path(server.log.name).read_text()
        assert log.count("compiling the numba kernels") == 1, log
        out = server.run([ROOT / "scripts" / "solve.py", ROOT / "problems" / "ur5_reach.json", "--json"], ROOT, 600)
    finally:
        server.stop()
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["compile_s"] == 0.0 and "compiling" not in out.stderr, out.stderr
