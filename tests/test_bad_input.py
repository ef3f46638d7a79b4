"""Bad input across the public API: every foreseeable mistake gets a typed
exception whose message names the bad value and what was expected; scripts
exit with a usage error, no traceback and no output file."""

import argparse
import importlib.util
import inspect
import json
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from script_runs import run_python

from armstack import models
from armstack.models import (LimitError, NonFiniteError, NotStabilizableError, ShapeError, SpecError, UnknownNameError,
                    URDFError, WeightError)
from armstack.models.errors import ArmstackError, OutputPathError
from armstack.stack.costs import FrameTranslationCost, StateCost
from armstack.stack import solve_ilqr
from armstack.stack.lqr import Stabiliser, dlqr, finite_horizon, lqr
from armstack.stack.mpc import MPC
from armstack.stack.pid import PID
from armstack.problems import spec_path
from armstack.stack.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
SPEC = spec_path("ur5_reach")
UR5 = models.load_arm("ur5")
DYN = UR5.discretize(0.01)


def _weak_pendulum():
    return models.load_arm("double_pendulum", torque_limits=[0.1, 0.1])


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
    ("frame typo", lambda: UR5.frame_position(np.zeros(6), "tool", jacobian=True), UnknownNameError, "unknown frame 'tool'"),
    ("dt zero", lambda: UR5.discretize(0.0), ValueError, "dt: expected a finite number > 0, got 0.0"),
    ("dt nan", lambda: UR5.discretize(float("nan")), ValueError, "dt: expected"),
    ("unknown integrator", lambda: UR5.discretize(0.01, "euler"), UnknownNameError, "'semi_implicit_euler', 'constant_acceleration', 'rk4'"),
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
    ("goal beyond torque", lambda: Stabiliser(_weak_pendulum().discretize(0.01), *_weak_pendulum().equilibrium([1.5, 0.0])),
     LimitError, "joint 'joint1'"),
    ("PID negative kd", lambda: PID(2, 0.01, kp=1.0, kd=[-1, 0]), ValueError, r"kd\[0\]: expected >= 0, got -1.0"),
    ("PID unknown anti-windup", lambda: PID(2, 0.01, kp=1.0, anti_windup="reset"), UnknownNameError, "'reset'"),
    ("MPC bad horizon", lambda: MPC(DYN, N=-3, Q=np.eye(12), R=np.eye(6)), ValueError, "N: expected an integer >= 1, got -3"),
    ("MPC unknown mode", lambda: MPC(DYN, N=5, Q=np.eye(12), R=np.eye(6), mode="fast"), UnknownNameError, "mode"),
    ("cost reference length", lambda: StateCost(12, np.zeros(5)), ShapeError, r"reference: expected \(12,\), got \(5,\)"),
    ("cost unknown frame", lambda: FrameTranslationCost(UR5, "hand", [0, 0, 0]), UnknownNameError, "unknown frame 'hand'"),
    ("iLQR us_init shape", lambda: solve_ilqr(load_problem(SPEC), us_init=np.zeros((3, 6))), ShapeError, "us_init: expected"),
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
    from armstack.systems.controllers import LQRController, PIDController
    from armstack.systems.diagram import build_closed_loop, simulate
    from armstack.systems.files import check_writable
    from armstack.systems.scenario import PlantScenario, TorquePulse

    block = PIDController(PID.for_arm(UR5, 0.001, kp=1.0, kd=0.1))
    with pytest.raises(ParameterError, match="controller 'pid' needs a reference"):
        build_closed_loop(UR5, block)
    with pytest.raises(ShapeError, match=r"reference: expected \(12,\), got \(6,\)"):
        build_closed_loop(UR5, block, reference=np.zeros(6))
    with pytest.raises(ParameterError, match="reference: controller 'lqr' has no desired_state input"):
        build_closed_loop(UR5, LQRController(Stabiliser(DYN, *UR5.equilibrium(UR5.reference_q))), reference=np.zeros(12))
    with pytest.raises(ParameterError, match=r"period: expected the PID's own period pid.dt = 0.001 s"):
        PIDController(PID.for_arm(UR5, 0.001, kp=1.0, kd=0.1), period=0.002)
    block = PIDController(PID.for_arm(UR5, 0.001, kp=1.0, kd=0.1))
    with pytest.raises(ShapeError, match=r"TorquePulse.tau: expected \(6,\)"):
        build_closed_loop(UR5, block, reference=np.zeros(12),
                          scenario=PlantScenario(disturbances=(TorquePulse(0.1, 0.1, (1.0,)),)))
    with pytest.raises(ParameterError, match=r"payload: expected \(mass > 0 kg, \[3\] finite offset m\), got \(-1.0"):
        PlantScenario(payload=(-1.0, (0.0, 0.0, 0.0)))
    loop = build_closed_loop(UR5, PIDController(PID.for_arm(UR5, 0.001, kp=1.0, kd=0.1)), reference=np.zeros(12))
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
    ("robustness.py", ["--levels", "2.0"], "--levels: expected a finite number in [0, 1], got 2.0"),
    ("compare.py", ["--tasks", "dance"], "unknown task 'dance'"),
]


@pytest.mark.parametrize("script, args, match", SCRIPT_CASES, ids=[c[0] for c in SCRIPT_CASES])
def test_scripts_reject_bad_arguments_cleanly(tmp_path, script, args, match):
    out_json = tmp_path / ("out.npz" if script == "solve.py" else "out.json")
    flag = "--save" if script == "solve.py" else "--json"
    proc = run_python([str(ROOT / "scripts" / script), *args, flag, str(out_json)], timeout=300, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert match in proc.stderr and "Traceback" not in proc.stderr
    assert not out_json.exists() and not any(tmp_path.glob("**/*.tmp"))


# ---------------------------------------------------------------------------
# Numeric command-line options of the scripts.  Every one is checked while
# argparse parses it (armstack.experiments.cli): NaN, infinities, non-numbers and
# out-of-range values are usage errors (exit 2) that name the option, with no
# traceback and nothing written.  An unreachable --scheduler fails within
# seconds; SIGTERM during an atomic write leaves no temporary file.
# ---------------------------------------------------------------------------

SCRIPTS = sorted(p.name for p in (ROOT / "scripts").glob("*.py"))
# Arguments every run of a script needs besides the one under test.
SCRIPT_POSITIONALS = {"crocoddyl_reference.py": ["spec.json"]}
# The options naming the files a script writes.
SCRIPT_OUTPUTS = {
    **{s: ["--html", "--plot", "--json"] for s in ("acrobot.py", "avoid.py", "balance.py", "drive.py", "hold.py", "layered.py",
                                                 "reach.py", "shelf.py", "swingup.py", "track.py")},
    "compare.py": ["--md", "--json", "--plot"],
    "robustness.py": ["--md", "--json", "--plot"],
    "demo.py": ["--json"],
    "solve.py": ["--save"],
    "crocoddyl_reference.py": ["--save"],
}
_LOADED_SCRIPTS = {}


def _script(name):
    """The module of scripts/NAME, imported once per session."""
    if name not in _LOADED_SCRIPTS:
        spec = importlib.util.spec_from_file_location(f"_script_{Path(name).stem}", ROOT / "scripts" / name)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        _LOADED_SCRIPTS[name] = module
    return _LOADED_SCRIPTS[name]


class _Parsed(Exception):
    pass


def _parser_of(name) -> argparse.ArgumentParser:
    """The ArgumentParser that scripts/NAME's main() builds (captured at parse_args)."""
    captured = []

    def capture(self, *args, **kwargs):
        captured.append(self)
        raise _Parsed

    original = argparse.ArgumentParser.parse_args
    argparse.ArgumentParser.parse_args = capture
    try:
        _script(name).main([])
    except _Parsed:
        pass
    finally:
        argparse.ArgumentParser.parse_args = original
    assert len(captured) == 1, f"{name}: main([]) built {len(captured)} parsers"
    return captured[0]


def _numeric_options(parser):
    """(option, nargs) of every option whose type= converts to a number."""
    return [(max(a.option_strings, key=len), a.nargs) for a in parser._actions
            if a.option_strings and (a.type in (int, float) or hasattr(a.type, "expected"))]


def _usage_error(name, args, tmp_path, monkeypatch, capsys) -> str:
    """Run scripts/NAME's main(args) in tmp_path; assert a usage error that wrote
    nothing, and return its stderr."""
    monkeypatch.chdir(tmp_path)
    outputs = [x for flag in SCRIPT_OUTPUTS.get(name, ()) for x in (flag, str(tmp_path / "out" / flag[2:]))]
    argv = [*SCRIPT_POSITIONALS.get(name, []), *outputs, *args]
    with pytest.raises(SystemExit) as info:
        _script(name).main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2, f"{name} {argv}: exit {info.value.code!r}, stderr {err!r}"
    assert not list(tmp_path.rglob("*")), f"{name} {argv} wrote {list(tmp_path.rglob('*'))}"
    return err


@pytest.mark.drake
@pytest.mark.parametrize("script", SCRIPTS)
def test_every_numeric_option_rejects_nan_at_parse_time(script, tmp_path, monkeypatch, capsys):
    """No bare type=float/int is left, and each numeric option turns NaN into
    a usage error that names it."""
    options = _numeric_options(_parser_of(script))
    bare = [a.option_strings for a in _parser_of(script)._actions if a.type in (int, float)]
    assert not bare, f"{script}: options {bare} use a bare int/float type; use armstack.experiments.cli"
    for option, nargs in options:
        values = ["nan"] * (nargs if isinstance(nargs, int) else 1)
        err = _usage_error(script, [option, *values], tmp_path, monkeypatch, capsys)
        assert f"argument {option}: expected " in err and ", got " in err, f"{script} {option} nan: {err!r}"


@pytest.mark.drake
@pytest.mark.parametrize("script", SCRIPTS)
def test_every_numeric_option_has_an_upper_bound(script, tmp_path, monkeypatch, capsys):
    """No numeric option is open-ended: 1e308 (or a 40-digit integer) is a
    usage error that names the option and its range, not an hour-long run,
    a Drake error or a MemoryError.  (-1e308 too, for a signed option.)"""
    parser = _parser_of(script)
    for action in parser._actions:
        if not (action.option_strings and hasattr(action.type, "expected")):
            continue
        option, kind = max(action.option_strings, key=len), action.type
        n = action.nargs if isinstance(action.nargs, int) else 1
        huge = ["1e308"] if kind.kind is float else ["9" * 40]
        signed = kind.lo is None or kind.lo < 0
        # -1e300 written so that argparse reads it as a negative number, not an option
        for value in [huge[0]] + (["-" + "9" * 300 + ".0"] if signed else []):
            err = _usage_error(script, [option, *[value] * n], tmp_path, monkeypatch, capsys)
            assert f"argument {option}: expected " in err and (" <= " in err or " in [" in err or " in (" in err), (
                f"{script} {option} {value}: {err!r}")


def test_every_script_has_a_numeric_option_checked():
    """The table above has a case for every script with a numeric option."""
    assert {c[0] for c in BAD_NUMBER_CASES} >= set(SCRIPTS)


BAD_NUMBER_CASES = [
    ("balance.py", ["--half-width=inf"], "--half-width: expected a finite number in (0, 3.14159], got inf"),
    ("balance.py", ["--half-width=4"], "--half-width: expected a finite number in (0, 3.14159], got 4.0"),
    ("balance.py", ["--pulse=1.5"], "--pulse: expected a finite number in [0, 1], got 1.5"),
    ("balance.py", ["--torque-limit=0"], "--torque-limit: expected a finite number > 0, got 0.0"),
    ("balance.py", ["--grid=-2"], "--grid: expected an integer >= 1, got -2"),
    ("bench_csqp.py", ["--sphere-at=1.5"], "--sphere-at: expected a finite number in [0, 1], got 1.5"),
    ("bench_csqp.py", ["--nmpc-violation=0"], "--nmpc-violation: expected a finite number > 0, got 0.0"),
    ("bench_ilqr.py", ["--repeats=0"], "--repeats: expected an integer >= 1, got 0"),
    ("bench_models.py", ["--inner=-3"], "--inner: expected an integer >= 1, got -3"),
    ("bench_models.py", ["--horizon=1e3"], "--horizon: expected an integer >= 1, got '1e3'"),
    ("bench_dense_mpc.py", ["--steps=0"], "--steps: expected an integer >= 2, got 0"),
    ("bench_mpc.py", ["--steps=0"], "--steps: expected an integer >= 1, got 0"),
    ("bench_mpc.py", ["--seed=-1"], "--seed: expected an integer >= 0, got -1"),
    ("bench_scene.py", ["--steps=1"], "--steps: expected an integer >= 2, got 1"),
    ("bench_systems.py", ["--time-step=-0.001"], "--time-step: expected a finite number >= 0, got -0.001"),
    ("bench_systems.py", ["--period=inf"], "--period: expected a finite number > 0, got inf"),
    ("bench_systems.py", ["--repeats=-5"], "--repeats: expected an integer >= 1, got -5"),
    ("compare.py", ["--ee-offset", "0", "inf", "0"], "--ee-offset: expected a finite number, got inf"),
    ("compare.py", ["--seed=-1"], "--seed: expected an integer >= 0, got -1"),
    ("crocoddyl_reference.py", ["--repeats=-5"], "--repeats: expected an integer >= 1, got -5"),
    ("csqp_reference.py", ["--repeats=0"], "--repeats: expected an integer >= 1, got 0"),
    ("demo.py", ["--repeats=-5"], "--repeats: expected an integer >= 1, got -5"),
    ("demo.py", ["--dt=0"], "--dt: expected a finite number > 0, got 0.0"),
    ("demo.py", ["--dt=1e999"], "--dt: expected a finite number > 0, got inf"),
    ("drive.py", ["--starts=-1"], "--starts: expected an integer >= 0, got -1"),
    ("drive.py", ["--v-max=-inf"], "--v-max: expected a finite number > 0, got -inf"),
    ("drive.py", ["--goal", "-1", "1", "inf"], "--goal: expected a finite number, got inf"),
    ("hold.py", ["--ki-ratio=2"], "--ki-ratio: expected a finite number in [0, 2), got 2.0"),
    ("hold.py", ["--pulse-start=0"], "--pulse-start: expected a finite number > 0, got 0.0"),
    ("hold.py", ["--payload=-1"], "--payload: expected a finite number > 0, got -1.0"),
    ("hold.py", ["--pulse=-0.1"], "--pulse: expected a finite number in [0, 1], got -0.1"),
    ("hold.py", ["--duration=3", "--pulse-start=2.95"], "--pulse-start + --pulse-duration: expected < --duration"),
    ("layered.py", ["--hold=-0.5"], "--hold: expected a finite number >= 0, got -0.5"),
    ("layered.py", ["--horizon=0"], "--horizon: expected an integer >= 1, got 0"),
    ("layered.py", ["--duration=inf"], "--duration: expected a finite number > 0, got inf"),
    ("reach.py", ["--offset=-0.1"], "--offset: expected a finite number >= 0, got -0.1"),
    ("reach.py", ["--zeta=0"], "--zeta: expected a finite number > 0, got 0.0"),
    ("reach.py", ["--horizon=2.5"], "--horizon: expected an integer >= 1, got '2.5'"),
    ("reach.py", ["--band=-inf"], "--band: expected a finite number > 0, got -inf"),
    ("robustness.py", ["--levels", "0", "1.5"], "--levels: expected a finite number in [0, 1], got 1.5"),
    ("robustness.py", ["--workers=0"], "--workers: expected an integer >= 1, got 0"),
    ("robustness.py", ["--runs=-1"], "--runs: expected an integer >= 1, got -1"),
    ("robustness.py", ["--scheduler-timeout=0"], "--scheduler-timeout: expected a finite number > 0, got 0.0"),
    ("solve.py", ["--maxiter=-1"], "--maxiter: expected an integer >= 1, got -1"),
    ("swingup.py", ["--plan-margin=0"], "--plan-margin: expected a finite number in (0, 1], got 0.0"),
    ("swingup.py", ["--plan-margin=1.01"], "--plan-margin: expected a finite number in (0, 1], got 1.01"),
    ("swingup.py", ["--heavier=11"], "--heavier: expected a finite number in (0, 10], got 11.0"),
    ("swingup.py", ["--horizon=9"], "--horizon: expected an integer >= 10, got 9"),
    ("swingup.py", ["--hold=inf"], "--hold: expected a finite number >= 0, got inf"),
    ("swingup.py", ["--dt=0"], "--dt: expected a finite number > 0, got 0.0"),
    ("swingup.py", ["--hold=1e308"], "--hold: expected a finite number >= 0 and <= 3600, got 1e+308"),
    ("acrobot.py", ["--hold=1e308"], "--hold: expected a finite number >= 0 and <= 3600, got 1e+308"),
    ("acrobot.py", ["--dt=1e308"], "--dt: expected a finite number > 0 and <= 1, got 1e+308"),
    # In range, but too coarse for the stabiliser about upright: said before planning.
    ("acrobot.py", ["--dt=1"], "--dt 1: dt: 1.0 s is too coarse for this LQR"),
    ("swingup.py", ["--dt=0.5"], "--dt 0.5: dt: 0.5 s is too coarse for this LQR"),
    ("acrobot.py", ["--torque-limit=0"], "--torque-limit: expected a finite number > 0, got 0.0"),
    ("acrobot.py", ["--plan-margin=1.01"], "--plan-margin: expected a finite number in (0, 1], got 1.01"),
    ("acrobot.py", ["--horizon=9"], "--horizon: expected an integer >= 10, got 9"),
    ("avoid.py", ["--radius=0"], "--radius: expected a finite number > 0, got 0.0"),
    ("avoid.py", ["--horizon=0"], "--horizon: expected an integer >= 1, got 0"),
    ("avoid.py", ["--margin=-0.01"], "--margin: expected a finite number >= 0, got -0.01"),
    ("shelf.py", ["--margin=-0.01"], "--margin: expected a finite number >= 0, got -0.01"),
    ("shelf.py", ["--activation=0"], "--activation: expected a finite number > 0, got 0.0"),
    ("shelf.py", ["--guide-speed=20"], "--guide-speed: expected a finite number > 0 and <= 10, got 20.0"),
    ("shelf.py", ["--goal=0,inf"], "--goal: expected comma-separated finite numbers, got '0,inf'"),
    ("track.py", ["--radius=0"], "--radius: expected a finite number > 0, got 0.0"),
    ("track.py", ["--frequency=6"], "--frequency: expected a finite number > 0 and <= 5, got 6.0"),
    ("track.py", ["--margin=-0.01"], "--margin: expected a finite number >= 0, got -0.01"),
    ("track.py", ["--depth=0"], "--depth: expected a finite number > 0, got 0.0"),
    ("track.py", ["--settle=2", "--duration=1"], "--settle 2: expected a time before --duration 1 s"),
    ("screenshot.py", ["a.html", "a.png", "--size", "10", "600"], "--size: expected an integer >= 64, got 10"),
    ("screenshot.py", ["a.html", "a.png", "--wait=inf"], "--wait: expected a finite number > 0, got inf"),
]


@pytest.mark.drake
@pytest.mark.parametrize("script, args, match", BAD_NUMBER_CASES,
                         ids=[f"{c[0]} {' '.join(c[1])}" for c in BAD_NUMBER_CASES])
def test_bad_numbers_are_usage_errors(script, args, match, tmp_path, monkeypatch, capsys):
    err = _usage_error(script, args, tmp_path, monkeypatch, capsys)
    assert match in err, f"{script} {args}: {err!r}"


# A torque limit below the goal's static holding torque is a usage error before
# anything is planned (it used to plan, then stop in the stabiliser's LimitError).
@pytest.mark.drake
def test_swingup_torque_limit_that_cannot_hold_upright_is_a_usage_error(tmp_path, monkeypatch, capsys):
    err = _usage_error("swingup.py", ["--torque-limit=1e-6"], tmp_path, monkeypatch, capsys)
    assert ("--torque-limit 1e-06: the upright goal needs a static holding torque of 5.692e-06 N·m at joint "
            "'joint1'; expected a limit >= 5.692e-06 N·m") in err, err


@pytest.mark.drake
def test_holding_torque_check_names_the_joint_and_the_smallest_limit(capsys):
    from armstack.experiments.tasks import check_holding_torque

    parser = argparse.ArgumentParser(prog="task")
    arm = models.load_arm("double_pendulum", torque_limits=[0.1, 0.1])
    check_holding_torque(parser, arm, np.zeros(2))  # upright: about 6e-6 N·m, held
    with pytest.raises(SystemExit) as info:
        check_holding_torque(parser, arm, [0.5, 0.0])
    g = abs(arm.equilibrium([0.5, 0.0])[1][0])
    assert info.value.code == 2
    assert f"--torque-limit 0.1: the goal needs a static holding torque of {g:.4g} N·m at joint 'joint1'" in (
        capsys.readouterr().err)


@pytest.mark.drake
def test_acrobot_with_a_tiny_torque_limit_is_an_honest_miss(tmp_path):
    """The acrobot's upright needs no holding torque: a limit of 1e-6 N·m is
    no usage error but a task that misses, exit 1, no traceback."""
    proc = run_python([ROOT / "scripts" / "acrobot.py", "--torque-limit", "1e-6", "--horizon", "20", "--maxiter", "3",
                       "--hold", "0.1", "--html", "", "--plot", "", "--json", "", "--no-progress"], timeout=300,
                      cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert proc.stdout.strip().splitlines()[-1].startswith("goal missed:") and "Traceback" not in proc.stderr


@pytest.mark.drake
@pytest.mark.parametrize("script", ["swingup.py", "acrobot.py"])
def test_tasks_without_random_choices_take_no_seed(script, tmp_path, monkeypatch, capsys):
    """--seed changed nothing on the swing-ups: it is no option of theirs."""
    err = _usage_error(script, ["--seed=1"], tmp_path, monkeypatch, capsys)
    assert "unrecognized arguments: --seed=1" in err, err


# One run per script as a real process: exit status 2, no traceback, nothing written.
BAD_NUMBER_RUNS = [
    ("balance.py", ["--duration=nan"], "--duration"),
    ("bench_csqp.py", ["--margin=nan"], "--margin"),
    ("bench_ilqr.py", ["--repeats=-5"], "--repeats"),
    ("bench_models.py", ["--rounds=0"], "--rounds"),
    ("bench_mpc.py", ["--horizon=nan"], "--horizon"),
    ("bench_systems.py", ["--duration=inf"], "--duration"),
    ("compare.py", ["--ee-offset", "0", "nan", "0"], "--ee-offset"),
    ("crocoddyl_reference.py", ["--repeats=nan"], "--repeats"),
    ("demo.py", ["--repeats=-5"], "--repeats"),
    ("drive.py", ["--omega-max=nan"], "--omega-max"),
    ("hold.py", ["--pulse=1.5"], "--pulse"),
    ("layered.py", ["--pd-omega=-inf"], "--pd-omega"),
    ("reach.py", ["--period=0"], "--period"),
    ("robustness.py", ["--duration=nan"], "--duration"),
    ("solve.py", ["--maxiter=nan"], "--maxiter"),
    ("swingup.py", ["--plan-margin=nan"], "--plan-margin"),
]


@pytest.mark.drake
@pytest.mark.parametrize("script, args, option", BAD_NUMBER_RUNS, ids=[c[0] for c in BAD_NUMBER_RUNS])
def test_bad_number_exits_2_without_traceback(script, args, option, tmp_path):
    outputs = [x for flag in SCRIPT_OUTPUTS.get(script, ()) for x in (flag, str(tmp_path / "out" / flag[2:]))]
    argv = [*SCRIPT_POSITIONALS.get(script, []), *outputs, *args]
    proc = run_python([str(ROOT / "scripts" / script), *argv], timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, f"{script} {argv}: exit {proc.returncode}, stderr {proc.stderr!r}"
    assert f"argument {option}: expected " in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not list(tmp_path.rglob("*")), f"{script} {argv} wrote {list(tmp_path.rglob('*'))}"


@pytest.mark.drake
def test_option_types_describe_their_range():
    from armstack.experiments import cli

    cases = [(cli.positive_float(), "0", "expected a finite number > 0, got 0.0"),
             (cli.finite_float(-1, 1, min_inclusive=False), "-1", "expected a finite number in (-1, 1], got -1.0"),
             (cli.finite_float(max=2, max_inclusive=False), "2", "expected a finite number < 2, got 2.0"),
             (cli.fraction(), "nan", "expected a finite number in [0, 1], got nan"),
             (cli.int_range(1, 5), "6", "expected an integer in [1, 5], got 6"),
             (cli.seed, "x", "expected an integer >= 0, got 'x'")]
    for kind, text, message in cases:
        with pytest.raises(argparse.ArgumentTypeError, match=re.escape(message)):
            kind(text)
    assert cli.fraction()("1") == 1.0 and cli.int_range(1, 5)("5") == 5 and cli.finite_float()("-1e308") == -1e308
    capped = [(cli.duration(), "1e308", "expected a finite number > 0 and <= 3600, got 1e+308"),
              (cli.step(), "2", "expected a finite number > 0 and <= 1, got 2.0"),
              (cli.count(1, 1000), "1001", "expected an integer >= 1 and <= 1000, got 1001"),
              (cli.finite_float(at_most=100), "-1e308", "expected a finite number in [-100, 100], got -1e+308"),
              (cli.seed, str(2**64), "expected an integer >= 0 and <= 9223372036854775807, got 18446744073709551616"),
              (cli.duration(), "-1", "expected a finite number > 0, got -1.0")]
    for kind, text, message in capped:
        with pytest.raises(argparse.ArgumentTypeError, match=re.escape(message)):
            kind(text)
    assert cli.duration()("3600") == 3600.0 and cli.count(1, 1000)("1000") == 1000


def _closed_port() -> int:
    """A port on 127.0.0.1 that nothing listens on (bound once, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.drake
def test_unreachable_scheduler_is_a_typed_error_within_seconds():
    from armstack.models.errors import SchedulerError
    from armstack.experiments.campaign import campaign_specs, run_campaign

    specs = campaign_specs(["balance"], ["PD"], [0.0], 1, seed=0, duration=0.1)
    address = f"tcp://127.0.0.1:{_closed_port()}"
    # Dask's own connect timeout is 30 s; the campaign waits 5 s by default (the
    # script's run, test_robustness_with_unreachable_scheduler_exits_2, waits for
    # that one), here 1 s.
    assert inspect.signature(run_campaign).parameters["timeout"].default == 5.0
    t0 = time.monotonic()
    with pytest.raises(SchedulerError, match=re.escape(f"Dask scheduler {address!r}: no answer within 1 s")):
        run_campaign(specs, scheduler=address, progress=False, timeout=1.0)
    elapsed = time.monotonic() - t0
    assert elapsed < 5, f"run_campaign(scheduler={address!r}, timeout=1.0) gave up after {elapsed:.1f} s"
    with pytest.raises(SchedulerError, match="'127.0.0.1': not a scheduler address"):
        run_campaign(specs, scheduler="127.0.0.1", progress=False)


@pytest.mark.drake
def test_robustness_with_unreachable_scheduler_exits_2(tmp_path):
    address = f"127.0.0.1:{_closed_port()}"
    outputs = [x for flag in SCRIPT_OUTPUTS["robustness.py"] for x in (flag, str(tmp_path / "out" / flag[2:]))]
    # 25 s: well under Dask's 30 s default connect timeout, which this run must not wait for.
    proc = run_python([ROOT / "scripts" / "robustness.py", "--scheduler", address, "--tasks", "balance",
                       "--controllers", "PD", "--runs", "1", *outputs], timeout=25, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert f"--scheduler: Dask scheduler {address!r}" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not list(tmp_path.rglob("*"))


# A child process that writes 64 MiB through atomic_write_text slowly (64 KiB
# every 10 ms), saying when the temporary file exists.
_SLOW_WRITE = r"""
import sys, time
from armstack.models import files

def slow(f, data):
    for i in range(0, len(data), 1 << 16):
        f.write(data[i:i + (1 << 16)])
        if i == 0:
            f.flush()
            print("writing", flush=True)
        time.sleep(0.01)

files._write_bytes = slow
files.atomic_write_text(sys.argv[1], "x" * (64 << 20))
print("done", flush=True)
"""


def test_sigterm_during_atomic_write_leaves_no_temporary_file(tmp_path):
    target = tmp_path / "out" / "replay.html"
    child = subprocess.Popen([sys.executable, "-c", _SLOW_WRITE, str(target)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        line = child.stdout.readline()
        assert line == "writing\n", (line, child.stderr.read() if child.poll() is not None else "")
        assert list(target.parent.glob(".replay.html.*.tmp")), "the write under test has no temporary file"
        child.send_signal(signal.SIGTERM)
        rest, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 128 + signal.SIGTERM, (child.returncode, err)
    assert "done" not in rest and "Traceback" not in err, err
    assert list(target.parent.iterdir()) == [], f"left behind: {list(target.parent.iterdir())}"


def test_atomic_write_restores_sigterm_and_keeps_a_programs_own_handler(tmp_path):
    from armstack.models.files import atomic_write

    previous = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        seen = []
        atomic_write(tmp_path / "a.bin", lambda f: seen.append(signal.getsignal(signal.SIGTERM)))
        assert seen[0] not in (signal.SIG_DFL, signal.SIG_IGN)  # SIGTERM raises during the write ...
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # ... and kills again afterwards

        def own(signum, frame):
            pass

        signal.signal(signal.SIGTERM, own)
        atomic_write(tmp_path / "b.bin", lambda f: seen.append(signal.getsignal(signal.SIGTERM)))
        assert seen[1] is own and signal.getsignal(signal.SIGTERM) is own
    finally:
        signal.signal(signal.SIGTERM, previous)


# ---------------------------------------------------------------------------
# Diverging solves, MPC bounds and rejected OSQP data, LQR weights that are
# PSD up to rounding or complex, torque pulses and plant time steps.  A solve
# whose rollout diverges still prints its JSON result (converged false,
# goal_error null, a reason) and exits 1; MPC refuses NaN or crossed bounds
# when built and never reports a problem OSQP would not take as solved; LQR
# accepts a Q negative only within rounding (-1e-3 ||Q||_2) and refuses
# complex input; a bad pulse or time step is refused before Drake, which
# would abort the process, sees it.
# ---------------------------------------------------------------------------
from armstack.models.errors import DTypeError, ParameterError  # noqa: E402

_CAREX3 = dict(
    A=np.array([[0, 1, 0, 0], [0, -1.89, 0.39, -5.53], [0, -0.034, -2.98, 2.43], [0.034, -0.0011, -0.99, -0.21]]),
    B=np.array([[0, 0], [0.36, -1.6], [-0.95, -0.032], [0.03, 0]]),
    Q=np.array([[2.313, 2.727, 0.688, 0.023], [2.727, 4.271, 1.148, 0.323], [0.688, 1.148, 0.313, 0.102],
                [0.023, 0.323, 0.102, 0.083]]),
    R=np.eye(2),
)


def _with(M, i, j, value):
    M = np.array(M, dtype=float)
    M[i, j] = value
    return M


def _mpc_limits(lower_edit=None, upper_edit=None):
    lo = np.r_[UR5.reference_q - 0.1, -np.inf * np.ones(6)]
    hi = np.r_[UR5.reference_q + 0.1, np.inf * np.ones(6)]
    for arr, edit in ((lo, lower_edit), (hi, upper_edit)):
        if edit is not None:
            arr[edit[0]] = edit[1]
    x_g, u_g = UR5.equilibrium(UR5.reference_q)
    return MPC(DYN, N=5, Q=np.eye(12), R=np.eye(6), x_goal=x_g, u_goal=u_g, x_lower=lo, x_upper=hi)


def _linear(u_lower, u_upper):
    from armstack.models.linear import LinearDynamics

    return LinearDynamics([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], 0.1, u_lower, u_upper)


NUMERIC_CASES = [
    # MPC bounds (-inf lower / +inf upper mean "no bound"; NaN and the wrong-side infinity do not)
    ("MPC x_lower nan", lambda: _mpc_limits(lower_edit=(2, np.nan)), LimitError,
     r"x_lower\[2\]: expected a number \(or -inf for no lower bound\), got nan"),
    ("MPC x_upper -inf", lambda: _mpc_limits(upper_edit=(8, -np.inf)), LimitError,
     r"x_upper\[8\]: expected a number \(or inf for no upper bound\), got -inf"),
    ("MPC x_lower > x_upper", lambda: _mpc_limits(lower_edit=(0, 5.0)), LimitError,
     r"x_lower\[0\] = 5.0 > x_upper\[0\] = "),
    ("MPC torque bound nan", lambda: MPC(_linear([np.nan], [1.0]), N=5, Q=np.eye(2), R=np.eye(1)), LimitError,
     r"u_lower\[0\]: expected a number \(or -inf for no lower bound\), got nan"),
    ("MPC torque lower > upper", lambda: MPC(_linear([3.0], [-3.0]), N=5, Q=np.eye(2), R=np.eye(1)), LimitError,
     r"u_lower\[0\] = 3.0 > u_upper\[0\] = -3.0"),
    # LQR weights and complex input
    ("LQR Q clearly indefinite", lambda: lqr(_CAREX3["A"], _CAREX3["B"], _with(_CAREX3["Q"], 3, 3, 0.033),
                                             _CAREX3["R"]),
     WeightError, r"Q: expected a positive semidefinite matrix, smallest eigenvalue -0.04\d* \(below the rounding"),
    ("LQR complex A", lambda: lqr(_CAREX3["A"] + 1j * np.eye(4), _CAREX3["B"], _CAREX3["Q"], _CAREX3["R"]),
     DTypeError, r"A: expected real numbers, got dtype complex128 with largest imaginary part 1.0 at index \(0, 0\)"),
    ("LQR complex B", lambda: dlqr(np.eye(2), np.array([[1.0], [2.0 + 0.5j]]), np.eye(2), np.eye(1)),
     DTypeError, r"B: expected real numbers, .* largest imaginary part 0.5 at index \(1, 0\)"),
    ("LQR complex Q, zero imaginary part", lambda: dlqr(np.eye(2), np.eye(2), np.eye(2).astype(complex), np.eye(2)),
     DTypeError, r"Q: expected real numbers, got dtype complex128 with largest imaginary part 0.0; pass Q.real"),
    ("LQR complex R", lambda: Stabiliser(DYN, *UR5.equilibrium(UR5.reference_q), R=np.eye(6) * (1 + 2j)),
     DTypeError, r"R: expected real numbers, got dtype complex128 with largest imaginary part 2.0"),
]


@pytest.mark.parametrize("label, call, exc, match", NUMERIC_CASES, ids=[c[0] for c in NUMERIC_CASES])
def test_numeric_bad_input_raises_typed_error(label, call, exc, match):
    with pytest.raises(exc, match=match) as info:
        call()
    assert isinstance(info.value, ArmstackError) and isinstance(info.value, ValueError), label


def test_lqr_accepts_q_psd_up_to_rounding():
    """CAREX example 3: Q printed with three decimals has an eigenvalue -5.1e-4;
    it is accepted (clipped onto the PSD cone) and gives a stabilising gain."""
    assert np.linalg.eigvalsh(_CAREX3["Q"])[0] < -5e-4
    K, _ = lqr(**_CAREX3)
    assert np.all(np.linalg.eigvals(_CAREX3["A"] - _CAREX3["B"] @ K).real < 0)


def test_mpc_rejected_update_takes_the_fallback():
    """A state with |x| >= 1e31 makes OSQP reject the update (its infinity is
    1e30); the step reports that and returns clipped LQR within the bounds,
    not the previous step's solution."""
    x_g, u_g = UR5.equilibrium(UR5.reference_q)
    mpc = MPC(DYN, N=5, Q=np.eye(12), R=np.eye(6), x_goal=x_g, u_goal=u_g, backend="osqp")
    assert mpc.control(x_g + 0.01)[1].status == "solved"
    x = x_g.copy()
    x[3] = -1e31
    u, info = mpc.control(x)
    assert info.fallback and info.status != "solved"
    assert re.search(r"update rejected: l\[3\] = u\[3\] = -1e\+31 lies beyond OSQP's infinity 1e\+30", info.status)
    assert np.all(np.abs(u) <= UR5.torque_limits)


@pytest.mark.parametrize("name", ["pendulum_swingup", "ur5_reach"])
def test_diverging_rollout_has_no_goal_error(name):
    """What iLQR returns for a rollout that blows up, and the goal error of it."""
    spec = json.loads(spec_path(name).read_text())
    spec["dynamics"]["dt"] = 5.0
    problem = load_problem(spec)
    with np.errstate(over="ignore", invalid="ignore"):
        result = solve_ilqr(problem, maxiter=3)
    assert not result.converged and result.iterations == 0
    assert result.reason == "initial rollout has a non-finite cost"
    assert not np.all(np.isfinite(result.xs)) and not np.isfinite(result.cost)
    assert np.isnan(problem.goal_error(result.xs))  # a frame goal used to raise NonFiniteError here
    assert np.isnan(problem.max_abs_u_over_limit(np.full((problem.N, problem.nu), np.nan)))


def test_solve_script_on_a_diverging_rollout_exits_1_with_json(tmp_path):
    spec = json.loads(spec_path("pendulum_swingup").read_text())
    spec["dynamics"]["dt"] = 2.0
    path = tmp_path / "diverging.json"
    path.write_text(json.dumps(spec))
    proc = run_python([str(ROOT / "scripts" / "solve.py"), str(path), "--json"], timeout=300, cwd=tmp_path)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    report = json.loads(proc.stdout)  # strict JSON: no NaN
    assert report["converged"] is False and report["goal_error"] is None
    assert "non-finite" in report["reason"]


@pytest.mark.drake
@pytest.mark.parametrize("label, make, match", [
    ("pulse start nan", lambda P: P(float("nan"), 0.1, (1.0,) * 6), r"TorquePulse.start: .* got nan"),
    ("pulse start negative", lambda P: P(-1.0, 0.1, (1.0,) * 6), r"TorquePulse.start: .* got -1.0"),
    ("pulse duration negative", lambda P: P(0.1, -0.2, (1.0,) * 6), r"TorquePulse.duration: .* got -0.2"),
    ("pulse duration nan", lambda P: P(0.1, float("nan"), (1.0,) * 6), r"TorquePulse.duration: .* got nan"),
])
def test_torque_pulse_bad_times(label, make, match):
    from armstack.systems.diagram import TorquePulse

    with pytest.raises(ParameterError, match=match):
        make(TorquePulse)


@pytest.mark.drake
def test_torque_pulse_bad_torque_and_plant_time_step():
    from armstack.systems.plant import make_arm_plant
    from armstack.systems.scenario import PlantScenario, TorquePulse

    with pytest.raises(NonFiniteError, match=r"TorquePulse.tau: expected finite values, got inf at index 2"):
        TorquePulse(0.1, 0.1, (0.0, 0.0, np.inf, 0.0, 0.0, 0.0))
    for bad in (-0.001, float("nan")):
        with pytest.raises(ParameterError, match=rf"time_step: expected a finite number >= 0 .*got {bad!r}"):
            PlantScenario(time_step=bad)
        with pytest.raises(ParameterError, match=rf"time_step: .*got {bad!r}"):
            make_arm_plant(UR5, time_step=bad)


# ------------------------------------------------ inertia checked at load (URDF)
_NO_INERTIA = '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>'
_UNIT_INERTIA = '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>'


def _two_link_urdf(tmp_path, link2, *, joint_type="revolute", link1=None):
    """base -j1-> l1 -j2-> l2, both joints of ``joint_type`` about x; ``link2`` is l2's
    <inertial> ('' for none)."""
    link1 = (f'<inertial><origin xyz="0 0 -0.3"/><mass value="1"/>{_UNIT_INERTIA}</inertial>'
             if link1 is None else link1)
    lim = '<limit lower="-1" upper="1" effort="10" velocity="2"/>'
    text = (f'<robot name="bad"><link name="base"/><link name="l1">{link1}</link><link name="l2">{link2}</link>'
            f'<joint name="j1" type="{joint_type}"><parent link="base"/><child link="l1"/><axis xyz="1 0 0"/>{lim}</joint>'
            f'<joint name="j2" type="{joint_type}"><parent link="l1"/><child link="l2"/><origin xyz="0 0 -0.3"/>'
            f'<axis xyz="1 0 0"/>{lim}</joint></robot>')
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    return path


INERTIA_CASES = [
    ("moving link without inertial", dict(link2=""), r"link 'l2' moves with joint 'j2' but carries no inertia"),
    ("moving link of zero mass", dict(link2=f'<inertial><mass value="0"/>{_NO_INERTIA}</inertial>'),
     r"link 'l2' moves with joint 'j2' but carries no inertia"),
    ("point mass on the joint axis",
     dict(link2=f'<inertial><origin xyz="0.2 0 0"/><mass value="1"/>{_NO_INERTIA}</inertial>'),
     r"link 'l2' moves with joint 'j2' but carries no inertia: its subtree's mass"),
    ("singular mass matrix", dict(joint_type="prismatic", link1="", link2=f'<inertial><mass value="1"/>{_UNIT_INERTIA}'
                                                                     "</inertial>"),
     r"M\(q\) is not positive definite .*joint 'j2' \(link 'l2'\)"),
    ("negative principal moment",
     dict(link2='<inertial><mass value="1"/><inertia ixx="-1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>'),
     r"link 'l2': its <inertia> is not physically valid.*one is negative"),
    ("triangle inequality",
     dict(link2='<inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="3" ixy="0" ixz="0" iyz="0"/></inertial>'),
     r"link 'l2': its <inertia> is not physically valid.*triangle inequality"),
    ("negative mass", dict(link2=f'<inertial><mass value="-2"/>{_UNIT_INERTIA}</inertial>'),
     r"link 'l2': expected a mass >= 0 kg, got -2.0"),
]


@pytest.mark.parametrize("label, urdf_parts, match", INERTIA_CASES, ids=[c[0] for c in INERTIA_CASES])
def test_bad_inertia_is_a_urdf_error_naming_the_link(label, urdf_parts, match, tmp_path):
    with pytest.raises(URDFError, match=match):
        models.load_arm(_two_link_urdf(tmp_path, **urdf_parts))


def test_bad_robot_names_and_urdfs_in_specs():
    for edit, match in [
        (lambda r: r.update(name="solo12"), r"robot 'solo12' has a floating base"),
        (lambda r: r.update(urdf="ur_description/urdf/ur10_robot.urdf"),
         r"robot.name 'ur5' and robot.urdf 'ur_description/urdf/ur10_robot.urdf' disagree"),
        (lambda r: r.update(urdf=17), r"robot.urdf: expected a path to a .urdf file, got 17"),
    ]:
        with pytest.raises(SpecError, match=match):
            load_problem(spec_with(lambda s: edit(s["robot"])))


# Probes in a loop; every file removal takes 10 ms, which widens the window
# a named probe file would be open to a signal in.
_PROBE_LOOP = """
import os
import sys
import time
from armstack.models.files import check_writable

_unlink = os.unlink


def slow_unlink(path, *args, **kwargs):
    time.sleep(0.01)
    return _unlink(path, *args, **kwargs)


os.unlink = slow_unlink

print("probing", flush=True)
while True:
    check_writable(sys.argv[1])
"""


@pytest.mark.parametrize("seed", [0, 1])
def test_sigterm_while_checking_an_output_path_leaves_no_probe_file(tmp_path, seed):
    import random

    rng = random.Random(seed)
    target = tmp_path / "out" / "reach_ur5_pd.json"
    target.parent.mkdir()
    for round_ in range(4):
        child = subprocess.Popen([sys.executable, "-c", _PROBE_LOOP, str(target)], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        try:
            line = child.stdout.readline()
            assert line == "probing\n", (line, child.stderr.read() if child.poll() is not None else "")
            time.sleep(rng.uniform(0.05, 0.3))
            child.send_signal(signal.SIGTERM)
            child.communicate(timeout=60)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        assert child.returncode == -signal.SIGTERM, (seed, round_, child.returncode)
        left = list(target.parent.iterdir())
        assert left == [], f"seed {seed}, round {round_}: SIGTERM while probing left {left}"


def test_a_named_probe_file_is_made_only_with_sigterm_held(tmp_path, monkeypatch):
    """``check_writable`` makes no named file where the OS can make a nameless one, and a
    named one (where it cannot) only while SIGINT and SIGTERM are held back."""
    import tempfile

    from armstack.models import files

    seen = []
    real = tempfile.mkstemp

    def mkstemp(*args, **kwargs):
        seen.append(signal.pthread_sigmask(signal.SIG_BLOCK, []))
        return real(*args, **kwargs)

    monkeypatch.setattr(files.tempfile, "mkstemp", mkstemp)
    files.check_writable(tmp_path / "a.json")
    assert all({signal.SIGINT, signal.SIGTERM} <= held for held in seen), seen
    monkeypatch.delattr(files.os, "O_TMPFILE", raising=False)  # as on an OS without it
    files.check_writable(tmp_path / "b.json")
    assert seen and all({signal.SIGINT, signal.SIGTERM} <= held for held in seen), seen
    assert list(tmp_path.iterdir()) == []


def _unwritable_outputs(tmp_path):
    """Output paths that cannot be created: under /proc, and under a regular file."""
    (tmp_path / "a_file").write_text("")
    return {"proc": lambda ext: f"/proc/armstack_x.{ext}", "under a file": lambda ext: str(tmp_path / "a_file" / f"x.{ext}")}


_OUTPUT_CASES = [(script, flag, where) for script, flags in sorted(SCRIPT_OUTPUTS.items()) for flag in flags
                 for where in ("proc", "under a file")]


@pytest.mark.drake
@pytest.mark.parametrize("script, flag, where", _OUTPUT_CASES, ids=[f"{s}{f}-{w}" for s, f, w in _OUTPUT_CASES])
def test_an_output_that_cannot_be_created_is_a_usage_error_before_the_run(tmp_path, monkeypatch, capsys,
                                                                         script, flag, where):
    """Every output of every script is checked before the run: exit 2, no traceback, nothing written."""
    bad = _unwritable_outputs(tmp_path)[where]({"--plot": "png", "--html": "html", "--md": "md"}.get(flag, "json"))
    monkeypatch.chdir(tmp_path)
    others = [x for f in SCRIPT_OUTPUTS[script] if f != flag for x in (f, str(tmp_path / "out" / f[2:]))]
    argv = [*SCRIPT_POSITIONALS.get(script, []), *others, flag, bad]
    before = sorted(tmp_path.rglob("*"))
    t0 = time.perf_counter()
    with pytest.raises(SystemExit) as info:
        _script(script).main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2, f"{script} {argv}: exit {info.value.code!r}, stderr {err!r}"
    assert "Traceback" not in err and bad in err, err
    assert sorted(tmp_path.rglob("*")) == before, f"{script} {argv} wrote files"
    assert time.perf_counter() - t0 < 30, f"{script} {argv}: the check came after the run"
