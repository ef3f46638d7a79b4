"""LQR against Drake's own implementations, and the LQR block in closed loop
on the Drake plant."""

import numpy as np
import pytest

from armstack import models
from armstack.stack.lqr import Stabiliser, dlqr, lqr
from armstack.systems.controllers import LQRController
from armstack.systems.diagram import build_closed_loop, simulate
from armstack.systems.plant import make_arm_plant

pytestmark = pytest.mark.drake


def rel(a, b):
    return np.max(np.abs(a - b)) / max(1e-300, np.max(np.abs(b)))


@pytest.mark.parametrize("name", ["double_pendulum", "ur5", "panda"])
def test_gains_equal_drake_regulators(arms, name):
    from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator, LinearQuadraticRegulator

    arm = arms[name]
    nx = arm.nq + arm.nv
    Q = np.diag(np.r_[10.0 * np.ones(arm.nq), np.ones(arm.nv)])
    R = 0.1 * np.eye(arm.nu)
    st = Stabiliser(arm.discretize(0.01), *arm.equilibrium(arm.reference_q), Q, R)
    K_drake, S_drake = DiscreteTimeLinearQuadraticRegulator(st.A, st.B, Q, R)
    K, S = dlqr(st.A, st.B, Q, R)
    assert rel(K, K_drake) < 1e-8 and rel(S, S_drake) < 1e-8
    np.testing.assert_allclose(st.K, K)
    A_c, B_c = st.dynamics.continuous_derivatives(st.x_goal, st.u_goal)
    K_drake, S_drake = LinearQuadraticRegulator(A_c, B_c, Q, R)
    K, S = lqr(A_c, B_c, Q, R)
    assert rel(K, K_drake) < 1e-8 and rel(S, S_drake) < 1e-8
    assert K.shape == (arm.nu, nx)


@pytest.mark.parametrize("name", models.registered_names())
def test_linearisation_equals_drake_linearize(arms, name):
    from pydrake.systems.primitives import Linearize

    arm = arms[name]
    plant = make_arm_plant(arm)
    context = plant.CreateDefaultContext()
    x_g, u_g = arm.equilibrium(arm.reference_q)
    plant.SetPositionsAndVelocities(context, x_g)
    plant.get_actuation_input_port().FixValue(context, u_g)
    lin = Linearize(
        plant,
        context,
        input_port_index=plant.get_actuation_input_port().get_index(),
        output_port_index=plant.get_state_output_port().get_index(),
    )
    A, B = arm.discretize(0.01).continuous_derivatives(x_g, u_g)
    np.testing.assert_allclose(A, lin.A(), rtol=1e-6, atol=1e-6 * np.max(np.abs(lin.A())))
    np.testing.assert_allclose(B, lin.B(), rtol=1e-6, atol=1e-6 * np.max(np.abs(lin.B())))


def test_block_output_without_simulator(arms):
    arm = arms["ur5"]
    st = Stabiliser(arm.discretize(0.01), *arm.equilibrium(arm.reference_q))
    block = LQRController(st)
    assert block.num_input_ports() == 1 and block.get_input_port(0).get_name() == "state"
    context = block.CreateDefaultContext()
    np.testing.assert_allclose(block.get_output_port(0).Eval(context), st.u_goal)  # held before the first sample
    x = st.x_goal + 0.01
    block.get_input_port(0).FixValue(context, x)
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_allclose(block.get_output_port(0).Eval(context), st.control(x))


def test_block_short_path_equals_the_stabilisers_control(arms, rng):
    """The block's sample (Stabiliser.control's arithmetic on the port value) gives
    control(x) to the bit, saturated or not; a non-finite state goes through
    control(x), which names it; a Stabiliser whose control is overridden is called."""
    from armstack.models.errors import NonFiniteError

    arm = arms["ur5"]
    st = Stabiliser(arm.discretize(0.01), *arm.equilibrium(arm.reference_q))
    block = LQRController(st)
    assert block._fast
    for scale in (0.01, 100.0):  # inside the torque limits, then saturating
        x = st.x_goal + scale * rng.standard_normal(st.x_goal.size)
        context = block.CreateDefaultContext()
        block.get_input_port(0).FixValue(context, x)
        context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
        np.testing.assert_array_equal(block.get_output_port(0).Eval(context), st.control(x))
    assert np.any((st.control(x) == st.u_upper) | (st.control(x) == st.u_lower))
    x[3] = np.nan
    block.get_input_port(0).FixValue(context, x)
    with pytest.raises(NonFiniteError, match="x"):
        block.EvalUniquePeriodicDiscreteUpdate(context)

    class Halved(Stabiliser):
        def control(self, x, *, clip=True):
            return 0.5 * super().control(x, clip=clip)

    halved = Halved(arm.discretize(0.01), *arm.equilibrium(arm.reference_q))
    block = LQRController(halved)
    assert not block._fast
    x = st.x_goal + 0.01
    context = block.CreateDefaultContext()
    block.get_input_port(0).FixValue(context, x)
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_array_equal(block.get_output_port(0).Eval(context), halved.control(x))


@pytest.mark.parametrize(
    "name, q_goal",
    [("ur5", None), ("panda", None), ("double_pendulum", [0.0, 0.0])],
)
def test_lqr_converges_on_plant(arms, rng, name, q_goal):
    arm = arms[name]
    q_goal = arm.reference_q if q_goal is None else np.array(q_goal)
    Q = np.diag(np.r_[100.0 * np.ones(arm.nq), np.ones(arm.nv)])
    st = Stabiliser(arm.discretize(0.005), *arm.equilibrium(q_goal), Q, 0.01 * np.eye(arm.nu))
    x0 = st.x_goal + np.r_[0.05 * rng.standard_normal(arm.nq), np.zeros(arm.nv)]
    trace = simulate(build_closed_loop(arm, LQRController(st)), x0=x0, duration=3.0)
    err = np.max(np.abs(trace.x[-1] - st.x_goal))
    assert err < 1e-4, f"{name}: final state error {err:.2e}"
    assert np.all(np.abs(trace.u) <= arm.torque_limits + 1e-9)
