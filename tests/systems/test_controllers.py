"""The PID block in Drake: tested without a simulator (FixValue / Eval), then
in closed loops on the Drake plant."""

import numpy as np
import pytest

from armstack import models
from armstack.stack.pid import PID, gains_for_bandwidth
from armstack.systems.controllers import PIDController
from armstack.systems.diagram import build_closed_loop, simulate
from armstack.systems.scenario import PlantScenario, TorquePulse
from armstack.systems.plant import make_arm_plant

pytestmark = pytest.mark.drake


def discrete_update(block, context):
    """Run the block's periodic update once and store the result."""
    values = block.EvalUniquePeriodicDiscreteUpdate(context)
    context.SetDiscreteState(values)


def test_block_ports_and_zero_order_hold(arms):
    arm = arms["ur5"]
    pid = PID.for_arm(arm, 0.002, kp=50.0, kd=5.0)
    block = PIDController(pid)
    assert [block.get_input_port(i).get_name() for i in range(block.num_input_ports())] == ["state", "desired_state"]
    assert block.get_output_port(0).get_name() == "torque"
    context = block.CreateDefaultContext()
    x = np.r_[arm.reference_q, np.zeros(6)]
    x_ref = x + np.r_[0.1 * np.ones(6), np.zeros(6)]
    block.get_input_port(0).FixValue(context, x)
    block.get_input_port(1).FixValue(context, x_ref)
    # Before the first sample the held torque is the initial one (zero) ...
    np.testing.assert_array_equal(block.get_output_port(0).Eval(context), np.zeros(6))
    discrete_update(block, context)
    expected, _ = pid.update(pid.initial_state(), x, x_ref)
    np.testing.assert_allclose(block.get_output_port(0).Eval(context), expected)
    # ... and changing the input does not change the output until the next sample.
    block.get_input_port(0).FixValue(context, x_ref)
    np.testing.assert_allclose(block.get_output_port(0).Eval(context), expected)
    assert block.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == 0.002


def test_block_keeps_integral_in_context(arms):
    arm = arms["double_pendulum"]
    pid = PID.for_arm(arm, 0.01, kp=0.0, ki=1.0, kd=0.0, gravity_compensation=False, anti_windup="none")
    block = PIDController(pid)
    context = block.CreateDefaultContext()
    block.get_input_port(0).FixValue(context, np.zeros(4))
    block.get_input_port(1).FixValue(context, [0.5, -0.5, 0, 0])
    for _ in range(4):
        discrete_update(block, context)
    np.testing.assert_allclose(block.get_output_port(0).Eval(context), [4 * 0.5 * 0.01, -4 * 0.5 * 0.01])
    # A fresh context starts from zero: nothing is kept in the block itself.
    fresh = block.CreateDefaultContext()
    block.get_input_port(0).FixValue(fresh, np.zeros(4))
    block.get_input_port(1).FixValue(fresh, [0.5, -0.5, 0, 0])
    discrete_update(block, fresh)
    np.testing.assert_allclose(block.get_output_port(0).Eval(fresh), [0.005, -0.005])


@pytest.mark.parametrize("name", models.registered_names())
def test_gravity_compensation_matches_drake_inverse_dynamics(arms, rng, name):
    from pydrake.systems.controllers import InverseDynamics

    arm = arms[name]
    plant = make_arm_plant(arm)
    inv = InverseDynamics(plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation)
    inv_context = inv.CreateDefaultContext()
    block = PIDController(PID.for_arm(arm, 0.001, kp=0.0, kd=0.0, u_max=np.full(arm.nv, np.inf)))
    context = block.CreateDefaultContext()
    for _ in range(3):
        x = np.r_[arm.reference_q + 0.3 * rng.standard_normal(arm.nq), rng.standard_normal(arm.nv)]
        inv.get_input_port_estimated_state().FixValue(inv_context, x)
        block.get_input_port(0).FixValue(context, x)
        block.get_input_port(1).FixValue(context, x)
        discrete_update(block, context)
        drake_g = inv.get_output_port_generalized_force().Eval(inv_context)
        np.testing.assert_allclose(block.get_output_port(0).Eval(context), drake_g, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_pd_gravity_holds_pose(arms, rng, name):
    arm = arms[name]
    kp, _, kd = gains_for_bandwidth(arm, omega=30.0)
    block = PIDController(PID.for_arm(arm, 0.001, kp=kp, kd=kd))
    x_ref = np.r_[arm.reference_q, np.zeros(arm.nv)]
    x0 = x_ref + np.r_[0.05 * rng.standard_normal(arm.nq), np.zeros(arm.nv)]
    pulse = TorquePulse(0.3, 0.05, tuple(0.2 * arm.torque_limits))
    trace = simulate(build_closed_loop(arm, block, reference=x_ref, scenario=PlantScenario(disturbances=(pulse,))),
                     x0=x0, duration=1.5)
    err = np.abs(trace.x[:, : arm.nq] - x_ref[: arm.nq])
    assert err[trace.t > 0.3].max() > 1e-2, "the pulse should knock the arm away"
    assert err[-1].max() < 1e-3, f"{name}: final error {err[-1].max():.2e} rad"
    assert np.all(np.abs(trace.u) <= arm.torque_limits + 1e-9)


def test_pid_removes_payload_error_on_plant(arms):
    arm = arms["ur5"]
    kp, ki, kd = gains_for_bandwidth(arm, omega=30.0, ki_ratio=0.3)
    x_ref = np.r_[arm.reference_q, np.zeros(6)]
    finals = {}
    for label, gains in {"pd": dict(kp=kp, kd=kd), "pid": dict(kp=kp, ki=ki, kd=kd)}.items():
        block = PIDController(PID.for_arm(arm, 0.001, **gains))
        loop = build_closed_loop(arm, block, reference=x_ref, scenario=PlantScenario(payload=(2.0, (0, 0, 0))))
        trace = simulate(loop, x0=x_ref, duration=2.0)
        finals[label] = np.abs(trace.x[-1, :6] - x_ref[:6]).max()
    assert finals["pd"] > 5e-3, f"PD should sag under the unmodelled payload, error {finals['pd']:.2e}"
    assert finals["pid"] < 1e-4, f"PID leaves {finals['pid']:.2e} rad"


def test_anti_windup_on_plant_shortens_recovery():
    """Double pendulum, upright, a joint step that saturates both joints: the
    plain integrator winds up and the arm falls over; with anti-windup it
    recovers and settles within the run."""
    arm = models.load_arm("double_pendulum", torque_limits=[0.7, 0.3])
    x_goal = np.array([0.8, -0.4, 0, 0])
    kp, ki, kd = gains_for_bandwidth(arm, x_goal[:2], omega=20.0, ki_ratio=0.5)
    settle, duration = {}, 5.0
    for scheme in ("none", "clamp", "back_calculation"):
        block = PIDController(PID.for_arm(arm, 0.002, kp=kp, ki=ki, kd=kd, anti_windup=scheme))
        trace = simulate(build_closed_loop(arm, block, reference=x_goal), x0=np.zeros(4), duration=duration)
        err = np.abs(trace.x[:, :2] - x_goal[:2]).max(axis=1)
        outside = np.nonzero(err > 0.01)[0]
        settle[scheme] = trace.t[outside[-1] + 1] if outside[-1] + 1 < len(trace.t) else np.inf
        assert np.any(np.abs(trace.u_cmd) >= arm.torque_limits - 1e-9), "the step should saturate"
    assert settle["clamp"] < 0.8 * min(settle["none"], duration), f"settling times {settle}"
    assert settle["back_calculation"] < 0.8 * min(settle["none"], duration), f"settling times {settle}"


def test_commanded_torque_is_piecewise_constant(arms):
    arm = arms["double_pendulum"]
    block = PIDController(PID.for_arm(arm, 0.01, kp=5.0, kd=1.0))
    loop = build_closed_loop(arm, block, reference=np.zeros(4), log_period=0.001)
    trace = simulate(loop, x0=np.array([0.3, 0.0, 0.0, 0.0]), duration=0.1)
    # Samples at 1 kHz, controller at 100 Hz: the torque changes only every 10 samples.
    changes = np.nonzero(np.any(np.diff(trace.u_cmd, axis=0) != 0, axis=1))[0] + 1
    assert len(changes) > 3
    assert np.all(np.diff(changes) % 10 == 0), f"torque changed at samples {changes}"


def _pd_loop(arm, *, fast: bool, timing: bool = True, name: str = "pd"):
    kp, _, kd = gains_for_bandwidth(arm, omega=30.0)
    block = PIDController(PID.for_arm(arm, 0.001, kp=kp, kd=kd), timing=timing, name=name)
    assert block._pd_fast
    block._pd_fast = fast  # False: the generic path through PID.update
    x_ref = np.r_[arm.reference_q, np.zeros(arm.nv)]
    return build_closed_loop(arm, block, reference=x_ref, scenario=PlantScenario(time_step=0.001))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_pd_short_path_equals_pid_update(arms, rng, name):
    """The PD block's short sample path gives PID.update's torques and memory, to the bit."""
    arm = arms[name]
    x0 = np.r_[arm.reference_q + 0.1 * rng.standard_normal(arm.nq), 0.2 * rng.standard_normal(arm.nv)]
    runs = []
    for fast in (True, False):
        loop = _pd_loop(arm, fast=fast)
        runs.append((simulate(loop, x0=x0, duration=0.3), loop))
    (a, _), (b, _) = runs
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u_cmd, b.u_cmd)
    # One sample from a Context's defaults: the same torque and memory.
    blocks = [PIDController(PID.for_arm(arm, 0.001, kp=50.0, kd=5.0)) for _ in range(2)]
    blocks[1]._pd_fast = False
    out = []
    for block in blocks:
        context = block.CreateDefaultContext()
        block.get_input_port(0).FixValue(context, x0)
        block.get_input_port(1).FixValue(context, np.r_[arm.reference_q, np.zeros(arm.nv)])
        discrete_update(block, context)
        out.append([context.get_discrete_state(i).get_value().copy() for i in range(2)])
    for fast_value, slow_value in zip(*out):
        np.testing.assert_array_equal(fast_value, slow_value)


def _one_sample(block, x, x_ref):
    context = block.CreateDefaultContext()
    block.get_input_port(0).FixValue(context, x)
    block.get_input_port(1).FixValue(context, x_ref)
    discrete_update(block, context)
    return [context.get_discrete_state(i).get_value().copy() for i in range(2)]


@pytest.mark.parametrize("gravity", ["arm", "none", "other"])
def test_pd_short_path_takes_an_arms_gravity_or_none(arms, rng, gravity):
    """A PD whose gravity is the arm's own or none samples through the short path;
    another gravity callable through PID.update; each as PID.update does, to the bit."""
    arm = arms["ur5"]
    pid = PID.for_arm(arm, 0.001, kp=50.0, kd=5.0, gravity_compensation=gravity != "none")
    if gravity == "other":
        pid.gravity = lambda q: 0.5 * arm.gravity(q)
    block, reference = PIDController(pid), PIDController(pid)
    assert block._pd_fast == (gravity != "other")
    reference._pd_fast = False
    x = np.r_[arm.reference_q + 0.1 * rng.standard_normal(arm.nq), rng.standard_normal(arm.nv)]
    x_ref = np.r_[arm.reference_q, np.zeros(arm.nv)]
    u_held, memory = _one_sample(block, x, x_ref)
    for fast_value, slow_value in zip((u_held, memory), _one_sample(reference, x, x_ref)):
        np.testing.assert_array_equal(fast_value, slow_value)
    u, _ = pid.update(pid.initial_state(), x, x_ref)
    np.testing.assert_array_equal(u_held, u)
    assert np.abs(u).max() > 1.0  # a torque that is not merely the initial zero


def test_pd_short_path_names_a_non_finite_input(arms):
    from armstack.models.errors import NonFiniteError

    arm = arms["ur5"]
    block = PIDController(PID.for_arm(arm, 0.001, kp=50.0, kd=5.0))
    context = block.CreateDefaultContext()
    x = np.r_[arm.reference_q, np.zeros(arm.nv)]
    block.get_input_port(1).FixValue(context, x)
    x = x.copy()
    x[2] = np.nan
    block.get_input_port(0).FixValue(context, x)
    with pytest.raises(NonFiniteError, match="x"):
        discrete_update(block, context)


def test_block_without_timing_has_no_compute_time(arms):
    arm = arms["ur5"]
    loop = _pd_loop(arm, fast=True, timing=False)
    assert [p.get_name() for p in (loop.controller.get_output_port(i) for i in range(loop.controller.num_output_ports()))] == ["torque"]
    with pytest.raises(ValueError, match="timing=False"):
        loop.controller.get_compute_time_output_port()
    x0 = np.r_[arm.reference_q + 0.05, np.zeros(arm.nv)]
    trace = simulate(loop, x0=x0, duration=0.1)
    assert trace.compute_time == {}
    timed = simulate(_pd_loop(arm, fast=True), x0=x0, duration=0.1)
    np.testing.assert_array_equal(trace.x, timed.x)
    np.testing.assert_array_equal(trace.u_cmd, timed.u_cmd)
    assert timed.compute_time["pd"].shape == (100,)
