"""The plant scenario and the closed-loop builder's one way in: a scenario
for the simulated world, a reference only for a block that needs one."""

import numpy as np
import pytest

from armstack import models
from armstack.models.errors import ParameterError, ShapeError
from armstack.stack.lqr import Stabiliser
from armstack.stack.pid import PID
from armstack.systems.controllers import LQRController, PIDController
from armstack.systems.diagram import build_closed_loop, reference_source, simulate
from armstack.systems.scenario import PlantScenario, TorquePulse

pytestmark = pytest.mark.drake


def _pd(arm, dt=0.01):
    return PIDController(PID.for_arm(arm, dt, kp=5.0, kd=1.0))


def _names(loop):
    return {s.get_name() for s in loop.diagram.GetSystems()}


def test_scenario_is_frozen_and_compares_by_value():
    a = PlantScenario(friction=np.array([0.1, 0.2]), noise_std=np.zeros(4), payload=(1, np.zeros(3)),
                      disturbances=[TorquePulse(0.1, 0.1, (1.0, 2.0))], delay_steps=2.0)
    b = PlantScenario(friction=(0.1, 0.2), noise_std=(0.0,) * 4, payload=(1.0, (0.0, 0.0, 0.0)),
                      disturbances=(TorquePulse(0.1, 0.1, (1.0, 2.0)),), delay_steps=2)
    assert a == b and hash(a) == hash(b)
    assert a.friction == (0.1, 0.2) and a.payload == (1.0, (0.0, 0.0, 0.0)) and type(a.delay_steps) is int
    with pytest.raises(AttributeError):
        a.time_step = 0.001
    with pytest.raises(ParameterError, match=r"payload: expected \(mass > 0 kg, \[3\] finite offset m\), got \(2.0, \(0, 0\)\)"):
        PlantScenario(payload=(2.0, (0, 0)))
    with pytest.raises(TypeError, match="plant_arm: expected a models.Arm"):
        PlantScenario(plant_arm="ur5")


def test_blocks_say_whether_they_need_a_reference(double_pendulum):
    arm = double_pendulum
    lqr = LQRController(Stabiliser(arm.discretize(0.01), *arm.equilibrium([0.0, 0.0])))
    assert _pd(arm).needs_reference and not lqr.needs_reference
    assert "reference" in _names(build_closed_loop(arm, _pd(arm), reference=np.zeros(4)))
    assert "reference" not in _names(build_closed_loop(arm, lqr))
    with pytest.raises(ParameterError, match="controller 'pid' needs a reference"):
        build_closed_loop(arm, _pd(arm))
    with pytest.raises(ParameterError, match="reference: controller 'lqr' has no desired_state input"):
        build_closed_loop(arm, lqr, reference=np.zeros(4))


def test_reference_as_knots_is_linearly_interpolated_and_held():
    xs = np.array([[0.0, 0.0], [1.0, -2.0], [3.0, 0.0]])
    source = reference_source((xs, 0.5), 2)
    context = source.CreateDefaultContext()
    for t, expected in ((0.0, xs[0]), (0.25, [0.5, -1.0]), (0.75, [2.0, -1.0]), (1.0, xs[2]), (9.0, xs[2])):
        context.SetTime(t)
        np.testing.assert_allclose(source.get_output_port().Eval(context), expected, err_msg=f"t = {t}")
    constant = reference_source(([[1.0, 2.0]], 0.1), 2)
    context = constant.CreateDefaultContext()
    context.SetTime(3.0)
    np.testing.assert_array_equal(constant.get_output_port().Eval(context), [1.0, 2.0])
    with pytest.raises(ShapeError, match=r"reference xs: expected knots of shape \(M\+1, 2\), got \(3, 3\)"):
        reference_source((np.zeros((3, 3)), 0.1), 2)
    with pytest.raises(ParameterError, match="reference dt: expected a finite number > 0, got 0.0"):
        reference_source((xs, 0.0), 2)
    with pytest.raises(ShapeError, match=r"reference: expected \(2,\), got \(3,\)"):
        reference_source(np.zeros(3), 2)


def test_reference_as_trajectory_equals_the_same_knots(double_pendulum):
    from pydrake.trajectories import PiecewisePolynomial

    arm = double_pendulum
    t = np.arange(11) * 0.05
    xs = np.c_[0.2 * np.sin(4 * t), 0.1 * t, 0.8 * np.cos(4 * t), 0.1 * np.ones_like(t)]
    traces = [simulate(build_closed_loop(arm, _pd(arm), reference=ref, log_period=0.01), x0=xs[0], duration=0.6)
              for ref in ((xs, 0.05), PiecewisePolynomial.FirstOrderHold(t, xs.T))]
    np.testing.assert_array_equal(traces[0].x, traces[1].x)
    np.testing.assert_array_equal(traces[0].x_ref, traces[1].x_ref)
    with pytest.raises(ShapeError, match=r"reference: expected a trajectory of shape \(4, 1\), got \(2, 1\)"):
        build_closed_loop(arm, _pd(arm), reference=PiecewisePolynomial.FirstOrderHold(t, xs[:, :2].T))


def test_faults_are_wired_only_when_the_scenario_asks(double_pendulum):
    arm = double_pendulum
    plain = _names(build_closed_loop(arm, _pd(arm), reference=np.zeros(4)))
    assert not plain & {"measurement_noise", "sensor_dropout", "actuator_delay", "disturbance"}
    faulty = PlantScenario(noise_std=1e-3, dropout_probability=0.1, delay_steps=1,
                           disturbances=(TorquePulse(0.1, 0.1, (0.1, 0.1)),), time_step=0.001)
    loop = build_closed_loop(arm, _pd(arm), reference=np.zeros(4), scenario=faulty)
    assert {"measurement_noise", "sensor_dropout", "actuator_delay", "disturbance"} <= _names(loop)
    assert loop.scenario is faulty and loop.plant.time_step() == 0.001


def test_plant_arm_comes_from_the_scenario_and_must_match_in_size():
    arm = models.load_arm("double_pendulum", torque_limits=[1.0, 1.0])
    weak = arm.with_torque_limits([0.2, 0.2])
    loop = build_closed_loop(arm, _pd(arm), reference=np.zeros(4), scenario=PlantScenario(plant_arm=weak))
    trace = simulate(loop, x0=np.array([0.5, 0.0, 0.0, 0.0]), duration=0.2)
    np.testing.assert_array_equal(trace.torque_limits, [0.2, 0.2])  # the plant's, not the controller's
    assert np.all(np.abs(trace.u) <= 0.2 + 1e-12) and np.max(np.abs(trace.u_cmd)) > 0.2
    with pytest.raises(ShapeError, match="scenario.plant_arm: expected an arm of nq = 2, nv = 2"):
        build_closed_loop(arm, _pd(arm), reference=np.zeros(4), scenario=PlantScenario(plant_arm=models.load_arm("ur5")))


@pytest.mark.parametrize("field, value, match", [
    ("noise_std", (1e-3,) * 3, r"scenario.noise_std: expected a scalar or \(4,\) \(the arm's nx\), got \(3,\)"),
    ("friction", (0.1, 0.1, 0.1), r"scenario.friction: expected a scalar or \(2,\) \(the arm's nv\), got \(3,\)"),
])
def test_scenario_vectors_of_the_wrong_length_are_shape_errors_at_build(double_pendulum, field, value, match):
    """A noise_std or friction vector is checked against the arm when the loop
    is built, naming the field and both lengths (not a numpy broadcast error)."""
    arm = double_pendulum
    with pytest.raises(ShapeError, match=match):
        build_closed_loop(arm, _pd(arm), reference=np.zeros(4), scenario=PlantScenario(**{field: value}))
    ok = {"noise_std": (1e-3,) * 4, "friction": (0.1, 0.1)}[field]
    build_closed_loop(arm, _pd(arm), reference=np.zeros(4), scenario=PlantScenario(**{field: ok}))


def test_pid_block_takes_its_period_from_the_pid(double_pendulum):
    arm = double_pendulum
    pid = PID.for_arm(arm, 0.002, kp=1.0, kd=0.1)
    assert PIDController(pid).period == 0.002 == PIDController(pid, period=0.002).period
    with pytest.raises(ParameterError, match=r"period: expected the PID's own period pid.dt = 0.002 s .*got 0.001"):
        PIDController(pid, period=0.001)
