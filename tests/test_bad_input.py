"""Bad input across the public API: every foreseeable mistake gets a typed
exception whose message names the bad value and what was expected; scripts
exit with a usage error, no traceback and no output file."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armstack import models
from armstack.models import (LimitError, NonFiniteError, NotStabilizableError, ShapeError, SpecError, UnknownNameError,
                    URDFError, WeightError)
from armstack.models.errors import ArmstackError, OutputPathError
from armstack.stack.costs import FrameTranslationCost, StateCost
from armstack.stack.ilqr import solve
from armstack.stack.lqr import Stabiliser, dlqr, finite_horizon, lqr
from armstack.stack.mpc import MPC
from armstack.stack.pid import PID
from armstack.problems import spec_path
from armstack.stack.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
SPEC = spec_path("ur5_reach")
UR5 = models.load_arm("ur5")
DYN = UR5.discretize(0.01)


def spec_with(edit):
    s = json.loads(SPEC.read_text())
    edit(s)
    return s


CASES = [
    # models
    ("unknown arm", lambda: models.load_arm("ur6"), UnknownNameError, "unknown arm 'ur6'; known arms"),
    ("missing urdf", lambda: models.load_arm("/no/such.urdf"), URDFError, "not found"),
    ("bad locked joint", lambda: models.load_arm("panda", locked_joints={"finger": 0}), UnknownNameError, "'finger'"),
    ("nan locked value", lambda: models.load_arm("panda", locked_joints={"panda_finger_joint1": np.nan}),
     LimitError, "expected a finite value"),
    ("short torque limits", lambda: models.load_arm("ur5", torque_limits=[1, 2, 3]), LimitError, "expected 6 values"),
    ("negative torque limit", lambda: models.load_arm("ur5", torque_limits=[1, 1, 1, 1, 1, -2]), LimitError, "got -2.0"),
    ("unknown ee frame", lambda: models.load_arm("ur5", ee_frame="gripper"), UnknownNameError, "'gripper'"),
    ("q wrong length", lambda: UR5.gravity(np.zeros(7)), ShapeError, r"q: expected \(6,\), got \(7,\)"),
    ("q not numeric", lambda: UR5.mass_matrix(["a"] * 6), ShapeError, "q: expected"),
    ("v with inf", lambda: UR5.bias(np.zeros(6), [np.inf] + [0] * 5), NonFiniteError, "v: expected finite"),
    ("tau wrong length", lambda: UR5.forward_dynamics(np.zeros(6), np.zeros(6), np.zeros(2)), ShapeError, "tau"),
    ("frame typo", lambda: UR5.frame_jacobian(np.zeros(6), "tool"), UnknownNameError, "unknown frame 'tool'"),
    ("dt zero", lambda: UR5.discretize(0.0), ValueError, "dt: expected a finite number > 0, got 0.0"),
    ("dt nan", lambda: UR5.discretize(float("nan")), ValueError, "dt: expected"),
    ("unknown integrator", lambda: UR5.discretize(0.01, "euler"), UnknownNameError, "'semi_implicit_euler', 'rk4'"),
    ("x wrong shape", lambda: DYN.step(np.zeros(6), np.zeros(6)), ShapeError, r"x: expected \(12,\)"),
    ("u nan", lambda: DYN.derivatives(np.zeros(12), [np.nan] * 6), NonFiniteError, "u: expected finite"),
    ("us wrong width", lambda: DYN.rollout(np.zeros(12), np.zeros((4, 5))), ShapeError, "us: expected"),
    ("empty horizon", lambda: DYN.derivatives_along(np.zeros((1, 12)), np.zeros((0, 6))), ShapeError, "us: expected"),
    # stack
    ("Q not PSD", lambda: dlqr(np.eye(2), np.eye(2), -np.eye(2), np.eye(2)), WeightError, "Q: expected a positive semidefinite"),
    ("R singular", lambda: lqr(np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2))), WeightError, "R: expected a positive definite"),
    ("R not symmetric", lambda: dlqr(np.eye(2), np.eye(2), np.eye(2), [[1, 1], [0, 1]]), WeightError, "R: expected a symmetric"),
    ("not stabilisable", lambda: dlqr(np.diag([2.0, 0.5]), [[0.0], [1.0]], np.eye(2), np.eye(1)), NotStabilizableError, "lambda = 2"),
    ("finite horizon N=0", lambda: finite_horizon(np.eye(2), np.ones((2, 1)), np.eye(2), np.eye(1), np.eye(2), N=0),
     ValueError, "N: expected an integer >= 1"),
    ("goal beyond torque", lambda: Stabiliser(models.load_arm("double_pendulum", torque_limits=[0.1, 0.1]),
                                              [1.5, 0.0], dt=0.01), LimitError, "joint 'joint1'"),
    ("PID negative kd", lambda: PID(2, 0.01, kp=1.0, kd=[-1, 0]), ValueError, r"kd\[0\]: expected >= 0, got -1.0"),
    ("PID unknown anti-windup", lambda: PID(2, 0.01, kp=1.0, anti_windup="reset"), UnknownNameError, "'reset'"),
    ("MPC bad horizon", lambda: MPC(DYN, N=-3, Q=np.eye(12), R=np.eye(6)), ValueError, "N: expected an integer >= 1, got -3"),
    ("MPC unknown mode", lambda: MPC(DYN, N=5, Q=np.eye(12), R=np.eye(6), mode="fast"), UnknownNameError, "mode"),
    ("cost reference length", lambda: StateCost(12, np.zeros(5)), ShapeError, r"reference: expected \(12,\), got \(5,\)"),
    ("cost unknown frame", lambda: FrameTranslationCost(UR5, "hand", [0, 0, 0]), UnknownNameError, "unknown frame 'hand'"),
    ("iLQR us_init shape", lambda: solve(load_problem(SPEC), us_init=np.zeros((3, 6))), ShapeError, "us_init: expected"),
    # problem specs
    ("spec missing field", lambda: load_problem(spec_with(lambda s: s.pop("cost"))), SpecError, "missing field 'cost.running'"),
    ("spec unknown cost", lambda: load_problem(spec_with(lambda s: s["cost"]["terminal"][0].update(type="l1"))),
     SpecError, "unknown type 'l1'"),
    ("spec wrong x0 length", lambda: load_problem(spec_with(lambda s: s.update(x0=[0.0]))), SpecError, "x0: expected 12"),
    ("spec bounds nan", lambda: load_problem(spec_with(lambda s: s["control_bounds"].update(lower=[None] * 6))),
     SpecError, "control_bounds.lower"),
    ("spec unknown frame", lambda: load_problem(spec_with(lambda s: s["cost"]["running"][0].update(frame="wrist"))),
     SpecError, "unknown frame 'wrist'"),
    ("spec terminal control cost", lambda: load_problem(spec_with(lambda s: s["cost"]["terminal"].append(
        {"type": "control", "weight": 1.0}))), SpecError, "terminal cost"),
]


@pytest.mark.parametrize("label, call, exc, match", CASES, ids=[c[0] for c in CASES])
def test_bad_input_raises_typed_error(label, call, exc, match):
    with pytest.raises(exc, match=match) as info:
        call()
    assert isinstance(info.value, ArmstackError) or issubclass(exc, ValueError), label


def test_there_are_at_least_thirty_cases():
    assert len(CASES) + len(SCRIPT_CASES) + 2 >= 30


@pytest.mark.drake
def test_systems_bad_input(tmp_path):
    from armstack.systems.diagram import TorquePulse, build_closed_loop, simulate
    from armstack.systems.controllers import PIDController
    from armstack.systems.files import check_writable

    block = PIDController(PID.for_arm(UR5, 0.001, kp=1.0, kd=0.1))
    with pytest.raises(ValueError, match="needs x_ref or reference"):
        build_closed_loop(UR5, block)
    block = PIDController(PID.for_arm(UR5, 0.001, kp=1.0, kd=0.1))
    with pytest.raises(ShapeError, match=r"TorquePulse.tau: expected \(6,\)"):
        build_closed_loop(UR5, block, x_ref=np.zeros(12), disturbances=[TorquePulse(0.1, 0.1, (1.0,))])
    loop = build_closed_loop(UR5, PIDController(PID.for_arm(UR5, 0.001, kp=1.0, kd=0.1)), x_ref=np.zeros(12))
    with pytest.raises(ValueError, match="duration: expected a finite number > 0"):
        simulate(loop, x0=np.zeros(12), duration=-1.0)
    with pytest.raises(ValueError, match="html replay requested but the loop was built without meshcat"):
        simulate(loop, x0=np.zeros(12), duration=0.01, html=tmp_path / "x.html")
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputPathError, match="is a file, not a directory"):
        check_writable(tmp_path / "file" / "replay.html")


SCRIPT_CASES = [
    ("reach.py", ["--robot", "nope"], "unknown arm 'nope'"),
    ("hold.py", ["--duration", "-1"], "--duration"),
    ("swingup.py", ["--torque-limit", "0"], "--torque-limit"),
    ("solve.py", ["/no/spec.json"], "problem spec not found"),
    ("balance.py", ["--grid", "0"], "--grid"),
    ("robustness.py", ["--levels", "2.0"], "levels in [0, 1]"),
    ("compare.py", ["--tasks", "dance"], "unknown task 'dance'"),
]


@pytest.mark.parametrize("script, args, match", SCRIPT_CASES, ids=[c[0] for c in SCRIPT_CASES])
def test_scripts_reject_bad_arguments_cleanly(tmp_path, script, args, match):
    out_json = tmp_path / ("out.npz" if script == "solve.py" else "out.json")
    flag = "--save" if script == "solve.py" else "--json"
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args, flag, str(out_json)],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert match in proc.stderr and "Traceback" not in proc.stderr
    assert not out_json.exists() and not any(tmp_path.glob("**/*.tmp"))
