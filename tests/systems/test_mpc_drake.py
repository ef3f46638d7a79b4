"""The MPC block: ports and diagnostics without a simulator, and closed loops
on the Drake plant that converge within the torque limits."""

import numpy as np
import pytest

from armstack.stack.mpc import MPC
from armstack.systems.controllers import MPCController
from armstack.systems.diagram import build_closed_loop, simulate

pytestmark = pytest.mark.drake


def make(arm, q_goal, N=15, backend="osqp"):
    x_g, u_g = arm.equilibrium(q_goal)
    Q = np.diag(np.r_[1e3 * np.ones(arm.nq), np.ones(arm.nv)])
    return MPC(arm.discretize(0.01), N=N, Q=Q, R=1e-3 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, backend=backend)


@pytest.mark.parametrize("backend", ["osqp", "dense"])
def test_block_ports_and_diagnostics(arms, backend):
    arm = arms["ur5"]
    mpc = make(arm, arm.reference_q, backend=backend)
    block = MPCController(mpc)
    names = [block.get_output_port(i).get_name() for i in range(block.num_output_ports())]
    assert names == ["torque", "compute_time", "diagnostics", "desired_state"]
    assert block.get_diagnostics_output_port().get_name() == "diagnostics"
    context = block.CreateDefaultContext()
    assert np.all(np.isnan(block.get_diagnostics_output_port().Eval(context))), "no sample yet"
    x = np.r_[arm.reference_q + 0.5, np.zeros(6)]
    block.get_state_input_port().FixValue(context, x)
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
    u = block.get_torque_output_port().Eval(context)
    assert block.get_compute_time_output_port().Eval(context)[0] > 0
    solved, iters, solve_time, fallback, active = block.get_diagnostics_output_port().Eval(context)
    assert solved == 1 and iters > 0 and solve_time > 0 and fallback == 0 and active == 1
    assert np.all(np.abs(u) <= arm.torque_limits)


@pytest.mark.parametrize("backend", ["osqp", "dense"])
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_mpc_reaches_within_limits_on_plant(arms, rng, name, backend):
    arm = arms[name]
    q_goal = arm.reference_q + 0.8 * rng.uniform(-1, 1, arm.nq)
    q_goal = np.clip(q_goal, arm.position_lower, arm.position_upper)
    block = MPCController(make(arm, q_goal, backend=backend))
    trace = simulate(build_closed_loop(arm, block), x0=np.r_[arm.reference_q, np.zeros(arm.nv)], duration=2.0)
    assert np.max(np.abs(trace.x[-1, : arm.nq] - q_goal)) < 1e-3
    assert np.all(np.abs(trace.u_cmd) <= arm.torque_limits + 1e-9), "MPC must never command beyond the limits"
    diagnostics = trace.diagnostics["mpc"]  # one row per sample: 2 s at 100 Hz
    assert diagnostics.shape == (200, 5) and trace.compute_time["mpc"].shape == (200,)
    solved, _, _, fallback, bound_active = diagnostics.T
    assert np.any(bound_active == 1), "the reach should use the full torque"
    assert np.all(solved == 1) and not np.any(fallback)


def test_backends_give_the_same_closed_loop_on_the_plant(arms):
    arm = arms["ur5"]
    q_goal = arm.reference_q + 0.5
    traces = [simulate(build_closed_loop(arm, MPCController(make(arm, q_goal, backend=b))),
                       x0=np.r_[arm.reference_q, np.zeros(arm.nv)], duration=1.0) for b in ("osqp", "dense")]
    np.testing.assert_allclose(traces[1].x, traces[0].x, rtol=0, atol=1e-6)
    np.testing.assert_allclose(traces[1].u_cmd, traces[0].u_cmd, rtol=0, atol=1e-5)


def _sample(block, context, t, x):
    """The block's periodic update at time t (s) with measured state x [nx], stored."""
    context.SetTime(t)
    block.get_state_input_port().FixValue(context, x)
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))


def _desired_at(block, context, t):
    context.SetTime(t)
    return block.get_desired_state_output_port().Eval(context)


@pytest.mark.parametrize("backend", ["osqp", "dense"])
def test_desired_state_interpolates_the_predicted_knots(arms, backend):
    """Between samples desired_state is (1 - s) x̂_0 + s x̂_1, s = (t - t_k) / dt
    clamped to [0, 1]; at the next sample instant (the Context before that
    sample's update, as a faster block sampling at the same instant sees it)
    it is the previous prediction's x̂_1."""
    arm = arms["ur5"]
    mpc = make(arm, arm.reference_q, backend=backend)
    block = MPCController(mpc)
    dt = mpc.dyn.dt
    port = block.get_desired_state_output_port()
    assert not block.HasDirectFeedthrough(block.get_state_input_port().get_index(), port.get_index())
    context = block.CreateDefaultContext()
    for t in (0.0, 0.5 * dt, 3 * dt):  # before the first sample: both knots the goal
        np.testing.assert_array_equal(_desired_at(block, context, t), mpc.x_goal)
    x_a = np.r_[arm.reference_q + 0.3, np.zeros(arm.nv)]
    _sample(block, context, 0.0, x_a)
    t_k, x0, x1 = block.predicted_knots(context)
    memory = block.memory(context)
    assert t_k == 0.0 and memory.solved
    np.testing.assert_allclose(x0, x_a, atol=1e-9)  # the prediction starts from the measured state
    np.testing.assert_array_equal(x1, mpc.predicted_state(1, memory))
    assert np.max(np.abs(x1 - x0)) > 1e-3, "the prediction should move within one step"
    for s in (0.0, 0.1, 0.25, 0.5, 0.9):
        np.testing.assert_allclose(_desired_at(block, context, t_k + s * dt), (1 - s) * x0 + s * x1,
                                   rtol=0, atol=1e-12, err_msg=f"s = {s}")
    # At the next sample instant, before its update: the previous prediction's next knot.
    np.testing.assert_allclose(_desired_at(block, context, dt), x1, rtol=0, atol=1e-12)
    # That sample, from another measured state, moves the segment to [dt, 2 dt].
    x_b = x1 + np.r_[0.01 * np.ones(arm.nq), np.zeros(arm.nv)]
    _sample(block, context, dt, x_b)
    t_k, y0, y1 = block.predicted_knots(context)
    assert t_k == dt
    np.testing.assert_allclose(y0, x_b, atol=1e-9)
    np.testing.assert_allclose(_desired_at(block, context, dt), y0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(_desired_at(block, context, 1.4 * dt), 0.6 * y0 + 0.4 * y1, rtol=0, atol=1e-12)
    # The knots are per-run memory in the Context: a fresh Context starts from the goal again.
    np.testing.assert_array_equal(_desired_at(block, block.CreateDefaultContext(), 1.4 * dt), mpc.x_goal)


def test_desired_state_holds_the_next_knot_past_one_step(arms):
    """With a period longer than the model's step, the setpoint stops at x̂_1
    (the prediction's knot at t_k + dt) until the next sample."""
    arm = arms["ur5"]
    mpc = make(arm, arm.reference_q)
    block = MPCController(mpc, period=2 * mpc.dyn.dt)
    context = block.CreateDefaultContext()
    _sample(block, context, 0.0, np.r_[arm.reference_q + 0.3, np.zeros(arm.nv)])
    _, x0, x1 = block.predicted_knots(context)
    np.testing.assert_allclose(_desired_at(block, context, 0.5 * mpc.dyn.dt), 0.5 * (x0 + x1), rtol=0, atol=1e-12)
    for t in (mpc.dyn.dt, 1.5 * mpc.dyn.dt, 2 * mpc.dyn.dt):
        np.testing.assert_array_equal(_desired_at(block, context, t), x1)


def test_layered_pd_sees_the_previous_prediction_at_each_sample(arms):
    """In a simulated layered loop (MPC at 100 Hz above a PD at 1 kHz, both
    sampling at t = k dt), the MPC's desired_state at each MPC sample instant,
    before the updates there, is the previous sample's x̂_1, and between
    samples the interpolation of the current knots."""
    from pydrake.systems.analysis import Simulator

    from armstack.stack.pid import PID, gains_for_bandwidth
    from armstack.systems.controllers import PIDController

    arm = arms["ur5"]
    q_goal = arm.reference_q + 0.3
    mpc = make(arm, q_goal)
    outer = MPCController(mpc)
    kp, _, kd = gains_for_bandwidth(arm, omega=40.0)
    inner = PIDController(PID(arm.nv, 0.001, kp=kp, kd=kd, u_max=arm.torque_limits), feedforward=True, name="pd")
    loop = build_closed_loop(arm, inner, outer=outer)
    context = loop.diagram.CreateDefaultContext()
    loop.plant.SetPositionsAndVelocities(loop.plant.GetMyMutableContextFromRoot(context),
                                         np.r_[arm.reference_q, np.zeros(arm.nv)])
    simulator = Simulator(loop.diagram, context)
    simulator.Initialize()
    mpc_context = outer.GetMyContextFromRoot(context)
    port, dt = outer.get_desired_state_output_port(), mpc.dyn.dt
    previous = None
    for k in range(1, 6):
        simulator.AdvanceTo(k * dt)  # the updates at k dt have not run yet
        t_k, x0, x1 = outer.predicted_knots(mpc_context)
        assert t_k == pytest.approx((k - 1) * dt)
        np.testing.assert_allclose(port.Eval(mpc_context), x1, rtol=0, atol=1e-12, err_msg=f"sample {k}")
        if previous is not None:
            assert not np.allclose(x1, previous), "each sample stores a new prediction"
        previous = x1
        simulator.AdvanceTo(k * dt + 0.003)  # three PD samples into the new MPC sample
        t_k, x0, x1 = outer.predicted_knots(mpc_context)
        assert t_k == pytest.approx(k * dt)
        np.testing.assert_allclose(port.Eval(mpc_context), 0.7 * x0 + 0.3 * x1, rtol=0, atol=1e-9)
