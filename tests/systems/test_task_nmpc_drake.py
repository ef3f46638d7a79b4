"""The MPC block running a NonlinearMPC with a task-space objective: its target
port, sampled as the controller's own step, and a closed loop on the Drake
plant that follows the target fed through that port."""

import numpy as np
import pytest

from armstack.stack.nmpc import NonlinearMPC
from armstack.stack.task import FrameTarget
from armstack.systems.controllers import MPCController
from armstack.systems.diagram import build_closed_loop, simulate

pytestmark = pytest.mark.drake


def _task_nmpc(arm, target):
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[1e-2 * np.ones(arm.nq), np.ones(arm.nv)])
    return NonlinearMPC(arm.discretize(0.02), N=20, Q=Q, R=1e-3 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g,
                        task=target)


def test_target_port_feeds_the_step(arms):
    arm = arms["ur5"]
    p0, R0 = arm.frame_position(arm.reference_q, rotation=True)
    nmpc = _task_nmpc(arm, FrameTarget(arm.ee_frame, position=p0, rotation=R0))
    block = MPCController(nmpc)
    port = block.get_target_input_port()
    assert port.get_name() == "target" and port.size() == 12
    x = np.r_[arm.reference_q, np.zeros(arm.nv)]
    target = np.r_[p0 + [0.05, 0.0, 0.02], R0.ravel()]
    context = block.CreateDefaultContext()
    block.get_state_input_port().FixValue(context, x)
    port.FixValue(context, target)
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
    u_block = block.get_torque_output_port().Eval(context)
    u, _, _ = nmpc.update(nmpc.initial_memory(), x, target=target)
    u_own, _, _ = nmpc.update(nmpc.initial_memory(), x)
    np.testing.assert_allclose(u_block, u, atol=1e-12)
    assert not np.allclose(u, u_own)  # the port's target, not the FrameTarget's own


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
