"""Fault blocks (their seeds in the Context), blow-up handling."""

import re

import numpy as np
import pytest

from armstack import models
from armstack.models.errors import ParameterError, SimulationError
from armstack.stack.pid import PID
from armstack.systems.controllers import PIDController
from armstack.systems.diagram import build_closed_loop, simulate
from armstack.systems.faults import MeasurementNoise, SampleAndHold
from armstack.systems.scenario import PlantScenario, TorquePulse

pytestmark = pytest.mark.drake


def test_measurement_noise_is_seeded_and_has_the_stated_spread():
    block = MeasurementNoise(3, [0.1, 0.2, 0.0], seed=5, period=0.01)
    samples = np.array([block.noise(0.01 * k) for k in range(4000)])
    np.testing.assert_allclose(samples.std(axis=0), [0.1, 0.2, 0.0], rtol=0.05, atol=1e-12)
    np.testing.assert_array_equal(block.noise(0.123), MeasurementNoise(3, [0.1, 0.2, 0.0], 5, 0.01).noise(0.123))
    assert not np.array_equal(block.noise(0.5), MeasurementNoise(3, [0.1, 0.2, 0.0], 6, 0.01).noise(0.5))
    # Within one period the noise is held.
    np.testing.assert_array_equal(block.noise(0.0201), block.noise(0.0299))


def test_noise_seed_lives_in_the_context():
    block = MeasurementNoise(2, 0.1, seed=5, period=0.01)
    default, other = block.CreateDefaultContext(), block.CreateDefaultContext()
    block.set_seed(other, 6)
    for context in (default, other):
        block.get_input_port(0).FixValue(context, np.zeros(2))
    for t in (0.0, 0.013, 0.5):
        default.SetTime(t)
        other.SetTime(t)
        np.testing.assert_array_equal(block.get_output_port(0).Eval(default), block.noise(t))
        np.testing.assert_array_equal(block.get_output_port(0).Eval(other), block.noise(t, seed=6))
    assert not np.array_equal(block.noise(0.5), block.noise(0.5, seed=6))
    with pytest.raises(ValueError, match="seed: expected an integer >= 0, got -1"):
        block.set_seed(other, -1)


def test_dropout_seed_lives_in_the_context():
    """A block seeded in its Context drops the samples of a block made with that seed."""
    def dropped(block, context):
        return [_step(block, context, 0.01 * k, [float(k)])[0] for k in range(100)]

    reseeded = SampleAndHold(1, 0.01, dropout_probability=0.5, seed=3)
    context = reseeded.CreateDefaultContext()
    reseeded.set_seed(context, 4)
    made = SampleAndHold(1, 0.01, dropout_probability=0.5, seed=4)
    assert dropped(reseeded, context) == dropped(made, made.CreateDefaultContext())
    assert dropped(reseeded, reseeded.CreateDefaultContext()) != dropped(made, made.CreateDefaultContext())


def _step(block, context, t, u):
    context.SetTime(t)
    block.get_input_port(0).FixValue(context, u)
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
    return block.get_output_port(0).Eval(context).copy()


def test_actuator_delay_outputs_the_sample_d_periods_ago():
    block = SampleAndHold(2, 0.01, delay_steps=3)
    context = block.CreateDefaultContext()
    outs = [_step(block, context, 0.01 * k, [k, -k]) for k in range(8)]
    np.testing.assert_array_equal([o[0] for o in outs], [0, 0, 0, 0, 1, 2, 3, 4])


def test_sensor_dropout_holds_the_last_sample():
    block = SampleAndHold(1, 0.01, dropout_probability=0.5, seed=3)
    context = block.CreateDefaultContext()
    outs = np.array([_step(block, context, 0.01 * k, [float(k)])[0] for k in range(200)])
    held = np.sum(np.diff(outs) == 0)
    assert 60 < held < 140, f"{held} of 199 samples held at p = 0.5"
    assert np.all(np.diff(outs) >= 0)  # a held value is an earlier sample, never invented


def test_scenario_rejects_bad_fault_values():
    with pytest.raises(ValueError, match=r"dropout_probability: expected in \[0, 1\), got 1.5"):
        PlantScenario(dropout_probability=1.5)
    with pytest.raises(ValueError, match="delay_steps: expected an integer >= 0, got -1"):
        PlantScenario(delay_steps=-1)
    with pytest.raises(ValueError, match="noise_std: expected finite values >= 0"):
        PlantScenario(noise_std=-0.1)


def test_friction_in_the_plant_slows_a_free_swing(double_pendulum):
    arm = double_pendulum
    speeds = {}
    for f in (0.0, 0.05):
        block = PIDController(PID.for_arm(arm, 0.01, kp=0.0, kd=0.0, gravity_compensation=False))
        trace = simulate(build_closed_loop(arm, block, reference=np.zeros(4), scenario=PlantScenario(friction=f)),
                         x0=np.array([0.5, 0.0, 0.0, 0.0]), duration=1.0)
        speeds[f] = np.max(np.abs(trace.x[:, 2:]))
    assert speeds[0.05] < 0.9 * speeds[0.0]


def test_blown_up_simulation_names_time_controller_and_state():
    arm = models.load_arm("double_pendulum", torque_limits=[1e6, 1e6])
    block = PIDController(PID(2, 0.01, kp=1e5, kd=1e4, u_max=[1e6, 1e6]), name="wild_pid")
    with pytest.raises(SimulationError, match=r"ran away at t = [0-9.]+ s under controller 'wild_pid': .*"
                                              r"last plausible state \(t = [0-9.]+ s\) \["):
        simulate(build_closed_loop(arm, block, reference=np.zeros(4)), x0=np.array([0.1, 0, 0, 0]), duration=5.0)


def test_steady_load_gives_pd_its_static_error(double_pendulum):
    """PD without integral under a steady load settles at e = tau / Kp."""
    arm = double_pendulum
    from armstack.stack.pid import gains_for_bandwidth

    kp, _, kd = gains_for_bandwidth(arm, [0.0, 0.0], omega=20.0)
    block = PIDController(PID.for_arm(arm, 0.001, kp=kp, kd=kd))
    from armstack.systems.scenario import TorquePulse

    load = TorquePulse.steady([0.02, -0.01])
    trace = simulate(build_closed_loop(arm, block, reference=np.zeros(4), scenario=PlantScenario(disturbances=(load,))),
                     x0=np.zeros(4), duration=3.0)
    # At rest, with exact gravity compensation: K_p (0 - q) + tau_load = 0.
    np.testing.assert_allclose(trace.x[-1, :2] * kp, [0.02, -0.01], rtol=1e-3)


# ------------------------------- bad pulses and time steps never reach Drake
# Drake aborts the process on these (a failed C++ condition: SystemExit, which
# `except Exception` does not catch), or ignored them (a negative duration).
@pytest.mark.parametrize("kwargs, match", [
    ({"start": float("nan")}, "TorquePulse.start: expected a finite time >= 0 (s), got nan"),
    ({"start": -0.1}, "TorquePulse.start: expected a finite time >= 0 (s), got -0.1"),
    ({"start": float("inf")}, "TorquePulse.start: expected a finite time >= 0 (s), got inf"),
    ({"duration": -0.5}, "TorquePulse.duration: expected a time > 0 (s; inf for no end), got -0.5"),
    ({"duration": 0.0}, "TorquePulse.duration: expected a time > 0 (s; inf for no end), got 0.0"),
    ({"duration": float("nan")}, "TorquePulse.duration: expected a time > 0 (s; inf for no end), got nan"),
    ({"start": "soon"}, "TorquePulse.start: expected a number of seconds, got 'soon'"),
])
def test_torque_pulse_checks_its_times(kwargs, match):
    from armstack.models.errors import ParameterError
    from armstack.systems.diagram import TorquePulse

    fields = {"start": 0.1, "duration": 0.1, "tau": (1.0, 2.0)} | kwargs
    with pytest.raises(ParameterError, match=re.escape(match)):
        TorquePulse(**fields)


def test_torque_pulse_checks_its_torque(double_pendulum):
    from armstack.models.errors import NonFiniteError, ShapeError
    from armstack.systems.diagram import TorquePulse

    with pytest.raises(NonFiniteError, match=r"TorquePulse.tau: expected finite values, got nan at index 1"):
        TorquePulse(0.1, 0.1, (1.0, float("nan")))
    with pytest.raises(ShapeError, match=r"TorquePulse.tau: expected a non-empty sequence .* got shape \(0,\)"):
        TorquePulse(0.1, 0.1, ())
    with pytest.raises(ShapeError, match=r"TorquePulse.tau: expected a non-empty sequence .* got shape \(2, 1\)"):
        TorquePulse(0.1, 0.1, ((1.0,), (2.0,)))
    pulse = TorquePulse(np.float64(0.5), 1, np.array([1, -2]))
    assert pulse == TorquePulse(0.5, 1.0, (1.0, -2.0)) and type(pulse.tau[0]) is float
    # The plant's nv is known once it is wired.
    arm = double_pendulum
    block = PIDController(PID.for_arm(arm, 0.01, kp=1.0, kd=0.1))
    with pytest.raises(ShapeError, match=r"TorquePulse.tau: expected \(2,\), got \(3,\)"):
        build_closed_loop(arm, block, reference=np.zeros(4),
                          scenario=PlantScenario(disturbances=[TorquePulse(0.1, 0.1, (1.0, 2.0, 3.0))]))


def test_pulse_without_end_is_a_steady_load():
    from armstack.systems.diagram import TorquePulse, pulses_trajectory

    forever = pulses_trajectory([TorquePulse(0.2, float("inf"), (1.0, -1.0))], 2)
    steady = pulses_trajectory([TorquePulse.steady((1.0, -1.0), start=0.2)], 2)
    for t in (0.0, 0.1, 0.2, 5.0, 1e6):
        np.testing.assert_array_equal(forever.value(t).ravel(), steady.value(t).ravel())
    np.testing.assert_array_equal(forever.value(7.0).ravel(), [1.0, -1.0])
    # Edges closer than Drake's minimum break spacing (2.2e-16 s) are rounded
    # to the nanosecond instead of failing in the binding; a 1e-17 s pulse vanishes.
    tiny = pulses_trajectory([TorquePulse(0.1, 1e-17, (1.0, 1.0)), TorquePulse(0.3, 0.2, (1.0, 2.0))], 2)
    for t, tau in ((0.1, [0.0, 0.0]), (0.35, [1.0, 2.0]), (0.5, [0.0, 0.0])):
        np.testing.assert_array_equal(tiny.value(t).ravel(), tau)


@pytest.mark.parametrize("time_step", [-1e-3, float("nan"), float("inf"), "0.001"])
def test_time_step_is_checked_before_drake(time_step, double_pendulum):
    from pydrake.systems.framework import DiagramBuilder

    from armstack.models.errors import ParameterError
    from armstack.systems.plant import add_arm_plant, make_arm_plant

    arm = double_pendulum
    match = re.escape(f"time_step: expected a finite number >= 0 (0 for a continuous plant), got {time_step!r}")
    with pytest.raises(ParameterError, match=match):
        PlantScenario(time_step=time_step)
    with pytest.raises(ParameterError, match=match):
        add_arm_plant(DiagramBuilder(), arm, time_step=time_step)
    with pytest.raises(ParameterError, match=match):
        make_arm_plant(arm, time_step=time_step)


def test_scenario_checks_its_disturbances_and_period():
    from armstack.models.errors import ParameterError

    with pytest.raises(TypeError, match=r"disturbances: expected TorquePulse entries, got \(0.1, 0.1, \(1.0, 2.0\)\)"):
        PlantScenario(disturbances=((0.1, 0.1, (1.0, 2.0)),))
    with pytest.raises(ParameterError, match=r"noise_period: expected a finite period > 0 \(s\), got inf"):
        PlantScenario(noise_period=float("inf"))
    with pytest.raises(ParameterError, match=r"noise_seed: expected an integer, got 1.5"):
        PlantScenario(noise_seed=1.5)
    with pytest.raises(ParameterError, match=r"friction: expected finite values >= 0 .*got nan"):
        PlantScenario(friction=float("nan"))


# Every field has an upper bound too: values far beyond any run used to reach
# Drake (RuntimeError) or numpy (a 44.7 GiB delay line) before they were refused.
TOO_LARGE = [
    (lambda: PlantScenario(time_step=1e308), "time_step: expected a finite number in [0, 0.1] s (0 for a continuous "
                                             "plant), got 1e+308"),
    (lambda: PlantScenario(time_step=0.5), "time_step: expected a finite number in [0, 0.1] s"),
    (lambda: TorquePulse(1e308, 0.1, (1.0,)), "TorquePulse.start: expected a time in [0, 1e+06] s, got 1e+308"),
    (lambda: TorquePulse(0.0, 1e308, (1.0,)), "TorquePulse.duration: expected a time in (0, 1e+09] s (or inf for no "
                                              "end), got 1e+308"),
    (lambda: PlantScenario(delay_steps=10**9), "delay_steps: expected an integer in [0, 1000] (controller periods), "
                                               "got 1000000000"),
    (lambda: PlantScenario(noise_std=1e308), "noise_std: expected values in [0, 100] (rad, rad/s; a scalar or a "
                                             "vector), got 1e+308"),
    (lambda: PlantScenario(friction=(0.1, 1e308)), "friction: expected values in [0, 1000] (N·m·s/rad"),
    (lambda: PlantScenario(payload=(1e308, (0.0, 0.0, 0.0))), "payload: expected (mass in (0, 1000] kg, [3] offset "
                                                              "within ±10 m), got (1e+308"),
    (lambda: PlantScenario(payload=(1.0, (0.0, 0.0, 1e308))), "payload: expected (mass in (0, 1000] kg"),
    (lambda: PlantScenario(noise_period=1e308), "noise_period: expected a period in (0, 1] s, got 1e+308"),
    (lambda: PlantScenario(noise_seed=-1), "noise_seed: expected an integer in [0, 2**63 - 1], got -1"),
    (lambda: PlantScenario(noise_seed=2**64), "noise_seed: expected an integer in [0, 2**63 - 1], got 18446744073709551616"),
    (lambda: SampleAndHold(2, 0.01, delay_steps=10**9), "delay_steps: expected an integer in [0, 1000]"),
    (lambda: SampleAndHold(2, 1e308), "period: expected a period in (0, 1] s, got 1e+308"),
    (lambda: SampleAndHold(2, 0.01, dropout_probability=float("nan")), "dropout_probability: expected in [0, 1)"),
    (lambda: MeasurementNoise(2, 0.1, seed=2**64, period=0.01), "seed: expected an integer in [0, 2**63 - 1]"),
    (lambda: MeasurementNoise(2, 1e308, seed=0, period=0.01), "std: expected values in [0, 100]"),
    (lambda: MeasurementNoise(2, (0.1,) * 3, seed=0, period=0.01), "std: expected a scalar or (2,), got (3,)"),
    (lambda: MeasurementNoise(2, 0.1, seed=0, period=1e308), "period: expected a period in (0, 1] s, got 1e+308"),
]


@pytest.mark.parametrize("make, match", TOO_LARGE, ids=[m for _, m in TOO_LARGE])
def test_every_scenario_and_fault_field_has_a_range(make, match):
    with pytest.raises(ParameterError, match=re.escape(match)):
        make()


def test_the_largest_values_in_range_are_accepted():
    s = PlantScenario(time_step=0.1, delay_steps=1000, noise_std=100.0, friction=1e3, noise_period=1.0,
                      noise_seed=2**63 - 1, disturbances=(TorquePulse(1e6, 1e9, (1.0,)), TorquePulse.steady((1.0,)),
                                                          TorquePulse(0.0, float("inf"), (1.0,))))
    assert s.delay_steps == 1000 and s.noise_seed == 2**63 - 1
