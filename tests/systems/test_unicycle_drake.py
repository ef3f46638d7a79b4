"""The unicycle plant LeafSystem and closed loops of the three controllers."""

import numpy as np
import pytest
from script_runs import run_python

from armstack.models import Unicycle
from armstack.stack.drive import DriveToGoal
from armstack.systems.unicycle import DriveController, UnicyclePlant, simulate_unicycle, write_unicycle_replay

pytestmark = pytest.mark.drake


def test_plant_derivatives_are_the_unicycle_kinematics():
    plant = UnicyclePlant()
    context = plant.CreateDefaultContext()
    context.SetContinuousState([0.2, -0.1, 0.7])
    plant.get_input_port().FixValue(context, [0.5, -1.2])
    xdot = plant.EvalTimeDerivatives(context).CopyToVector()
    np.testing.assert_allclose(xdot, [0.5 * np.cos(0.7), 0.5 * np.sin(0.7), -1.2])


def test_drive_block_reaches_goal_on_the_plant(tmp_path):
    uni = Unicycle(0.05)
    trace = simulate_unicycle(DriveController(DriveToGoal((1.0, 1.0)), period=0.05),
                              x0=[0.0, 0.0, -np.pi], duration=8.0, unicycle=uni)
    assert np.hypot(*(trace.x[-1, :2] - [1.0, 1.0])) < 0.02
    assert np.all(np.abs(trace.u) <= uni.u_upper + 1e-12)
    path = write_unicycle_replay(tmp_path / "drive.html", {"p": trace}, [1.0, 1.0, 0.0])
    assert path.stat().st_size > 100_000


def test_drive_script(tmp_path):
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out = run_python([root / "scripts" / "drive.py", "--starts", "1", "--html", "", "--plot", tmp_path / "d.png",
                      "--json", tmp_path / "d.json"], timeout=300)
    assert out.returncode == 0, out.stderr
    runs = json.loads((tmp_path / "d.json").read_text())["runs"]
    assert {r["controller"] for r in runs} == {"proportional", "iLQR + TVLQR", "MPC"}
    assert all(r["final_distance_m"] < 0.02 and r["within_limits"] for r in runs)
