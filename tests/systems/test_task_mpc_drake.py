"""The MPC block with a task-space objective, for the LTV-QP MPC and the
NonlinearMPC: its target port, sampled as the controller's own step, and
closed loops on the Drake plant that reach a point (given, or fed through the
port) and follow a moving one."""

import numpy as np
import pytest

from armstack.stack.mpc import MPC
from armstack.stack.nmpc import NonlinearMPC
from armstack.stack.task import FrameTarget
from armstack.systems.controllers import MPCController
from armstack.systems.diagram import build_closed_loop, simulate

pytestmark = pytest.mark.drake


def _task_mpc(arm, target):
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[1e-2 * np.ones(arm.nq), np.ones(arm.nv)])
    return MPC(arm.discretize(0.01), N=20, Q=Q, R=1e-3 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, mode="ltv",
               linearize_about="previous", task=target)


def _task_nmpc(arm, target):
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[1e-2 * np.ones(arm.nq), np.ones(arm.nv)])
    return NonlinearMPC(arm.discretize(0.02), N=20, Q=Q, R=1e-3 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g,
                        task=target)


@pytest.mark.parametrize("make", [_task_mpc, _task_nmpc], ids=["ltv_qp", "nmpc"])
def test_target_port_feeds_the_step(arms, make):
    arm = arms["ur5"]
    p0, R0 = arm.frame_position(arm.reference_q, rotation=True)
    mpc = make(arm, FrameTarget(arm.ee_frame, position=p0, rotation=R0))
    block = MPCController(mpc)
    port = block.get_target_input_port()
    assert port.get_name() == "target" and port.size() == 12
    x = np.r_[arm.reference_q, np.zeros(arm.nv)]
    target = np.r_[p0 + [0.05, 0.0, 0.02], R0.ravel()]
    context = block.CreateDefaultContext()
    block.get_state_input_port().FixValue(context, x)
    port.FixValue(context, target)
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
    u_block = block.get_torque_output_port().Eval(context)
    u, _, _ = mpc.update(mpc.initial_memory(), x, target=target)
    np.testing.assert_allclose(u_block, u, atol=1e-12)
    if make is _task_nmpc:
        u_own, _, _ = mpc.update(mpc.initial_memory(), x)
        assert not np.allclose(u, u_own)  # the port's target, not the FrameTarget's own
    else:
        with pytest.raises(ValueError, match="no target input port"):
            MPCController(MPC(mpc.dyn, N=5, Q=mpc.Q, R=mpc.R, x_goal=mpc.x_goal,
                              u_goal=mpc.u_goal)).get_target_input_port()


def test_task_mpc_reaches_a_point_on_the_plant(arms):
    arm = arms["ur5"]
    p_t = arm.frame_position(arm.reference_q) + np.array([0.1, -0.1, 0.1])
    block = MPCController(_task_mpc(arm, FrameTarget(arm.ee_frame, position=p_t, weight=1e4, terminal_weight=10.0)))
    trace = simulate(build_closed_loop(arm, block), x0=np.r_[arm.reference_q, np.zeros(arm.nv)], duration=2.0)
    error = np.linalg.norm(arm.frame_position(trace.x[-1, : arm.nq]) - p_t)
    assert error < 2e-3, error
    assert np.all(np.abs(trace.u_cmd) <= arm.torque_limits + 1e-9)


def test_nmpc_block_reaches_the_point_fed_through_its_port(arms):
    arm = arms["ur5"]
    p0 = arm.frame_position(arm.reference_q)
    p_t = p0 + np.array([0.1, -0.1, 0.1])
    block = MPCController(_task_nmpc(arm, FrameTarget(arm.ee_frame, position=p0, weight=1e4, terminal_weight=10.0)),
                          name="nmpc")
    loop = build_closed_loop(arm, block)
    context = loop.diagram.CreateDefaultContext()
    block.get_target_input_port().FixValue(block.GetMyMutableContextFromRoot(context), p_t)
    trace = simulate(loop, x0=np.r_[arm.reference_q, np.zeros(arm.nv)], duration=1.5, context=context)
    error = np.linalg.norm(arm.frame_position(trace.x[-1, : arm.nq]) - p_t)
    assert error < 3e-3, error
    assert np.all(np.abs(trace.u_cmd) <= arm.torque_limits + 1e-9)


def test_a_preview_feeds_a_window_of_targets_and_is_logged(arms):
    """``TrajectoryPreview`` of a moving point into a ``target_window`` port: the
    window is the trajectory at the MPC's knots, the step gets it as [N+1, 3], and
    ``build_closed_loop(target=)`` logs what the port received (``Trace.target``)."""
    from pydrake.trajectories import PiecewisePolynomial

    from armstack.models.errors import ParameterError, ShapeError
    from armstack.systems.targets import TrajectoryPreview

    arm = arms["ur5"]
    p0 = arm.frame_position(arm.reference_q)
    ts = np.linspace(0.0, 2.0, 201)
    points = p0 + np.c_[np.zeros_like(ts), 0.05 * ts, np.zeros_like(ts)]  # 5 cm/s along y
    path = PiecewisePolynomial.FirstOrderHold(ts, points.T)
    mpc = _task_mpc(arm, FrameTarget(arm.ee_frame, position=p0, weight=1e4, terminal_weight=10.0))
    preview = TrajectoryPreview(path, mpc.N, mpc.dyn.dt)
    window = preview.window(0.5)
    assert window.shape == (mpc.N + 1, 3)
    np.testing.assert_allclose(window[:, 1] - p0[1], 0.05 * (0.5 + mpc.dyn.dt * np.arange(mpc.N + 1)), atol=1e-12)
    block = MPCController(mpc, target_window=True)
    assert block.get_target_input_port().size() == 3 * (mpc.N + 1)
    context = block.CreateDefaultContext()
    x = np.r_[arm.reference_q, np.zeros(arm.nv)]
    block.get_state_input_port().FixValue(context, x)
    block.get_target_input_port().FixValue(context, window.ravel())
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
    u, _, _ = mpc.update(mpc.initial_memory(), x, target=window)
    np.testing.assert_allclose(block.get_torque_output_port().Eval(context), u, atol=1e-12)
    with pytest.raises(ParameterError, match="target_window: expected an MPC with one position target"):
        MPCController(_task_mpc(arm, FrameTarget(arm.ee_frame, position=p0, rotation=np.eye(3))), target_window=True)

    loop = build_closed_loop(arm, MPCController(mpc, target_window=True), log_period=0.01,
                             target=TrajectoryPreview(path, mpc.N, mpc.dyn.dt))
    trace = simulate(loop, x0=x, duration=1.0)
    np.testing.assert_allclose(trace.target[:, :3], p0 + np.c_[0 * trace.t, 0.05 * trace.t, 0 * trace.t], atol=1e-12)
    error = np.linalg.norm(arm.frame_position(trace.x[-1, : arm.nq]) - (p0 + [0, 0.05, 0]))
    assert error < 2e-3, error
    with pytest.raises(ShapeError, match="target: expected an output of size 63"):
        build_closed_loop(arm, MPCController(mpc, target_window=True), target=TrajectoryPreview(path, 3, 0.01))
