"""The MPC block: ports and diagnostics without a simulator, and closed loops
on the Drake plant that converge within the torque limits."""

import numpy as np
import pytest

from armstack.stack.mpc import MPC
from armstack.systems.controllers import MPCController
from armstack.systems.diagram import build_closed_loop, simulate

pytestmark = pytest.mark.drake


def make(arm, q_goal, N=15):
    x_g, u_g = arm.equilibrium(q_goal)
    Q = np.diag(np.r_[1e3 * np.ones(arm.nq), np.ones(arm.nv)])
    return MPC(arm.discretize(0.01), N=N, Q=Q, R=1e-3 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g)


def test_block_ports_and_diagnostics(arms):
    arm = arms["ur5"]
    mpc = make(arm, arm.reference_q)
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


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_mpc_reaches_within_limits_on_plant(arms, rng, name):
    arm = arms[name]
    q_goal = arm.reference_q + 0.8 * rng.uniform(-1, 1, arm.nq)
    q_goal = np.clip(q_goal, arm.position_lower, arm.position_upper)
    block = MPCController(make(arm, q_goal))
    trace = simulate(build_closed_loop(arm, block), x0=np.r_[arm.reference_q, np.zeros(arm.nv)], duration=2.0)
    assert np.max(np.abs(trace.x[-1, : arm.nq] - q_goal)) < 1e-3
    assert np.all(np.abs(trace.u_cmd) <= arm.torque_limits + 1e-9), "MPC must never command beyond the limits"
    diagnostics = trace.diagnostics["mpc"]  # one row per sample: 2 s at 100 Hz
    assert diagnostics.shape == (200, 5) and trace.compute_time["mpc"].shape == (200,)
    solved, _, _, fallback, bound_active = diagnostics.T
    assert np.any(bound_active == 1), "the reach should use the full torque"
    assert np.all(solved == 1) and not np.any(fallback)
