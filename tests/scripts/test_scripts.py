"""Every script runs (short settings) and prints what it promises."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run_script(name, *args, timeout=300):
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / name), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )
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


@pytest.mark.parametrize("bad", [["--horizon", "0"], ["--robots", "nope"]])
def test_bench_models_rejects_bad_arguments(bad):
    out = run_script("bench_models.py", *bad)
    assert out.returncode == 2 and "Traceback" not in out.stderr
