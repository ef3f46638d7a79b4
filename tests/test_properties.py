"""Property tests (hypothesis, derandomised): finite inputs give finite
outputs, and every controller's torque stays inside the limits."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armstack import models
from armstack.stack.lqr import Stabiliser
from armstack.stack.mpc import MPC
from armstack.stack.pid import PID, gains_for_bandwidth

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
ARMS = {name: models.load_arm(name) for name in ("ur5", "panda", "double_pendulum")}


def vectors(n, bound):
    return st.lists(st.floats(-bound, bound, allow_nan=False, allow_infinity=False), min_size=n, max_size=n).map(np.array)


@st.composite
def arm_state(draw):
    name = draw(st.sampled_from(sorted(ARMS)))
    arm = ARMS[name]
    q = arm.reference_q + draw(vectors(arm.nq, 3.0))
    v = draw(vectors(arm.nv, 10.0))
    tau = draw(vectors(arm.nu, 1.0)) * arm.torque_limits
    return arm, q, v, tau


@SETTINGS
@given(arm_state())
def test_dynamics_finite_in_finite_out(sample):
    arm, q, v, tau = sample
    for value in (arm.gravity(q), arm.mass_matrix(q), arm.bias(q, v), arm.forward_dynamics(q, v, tau),
                  arm.inverse_dynamics(q, v, tau), *arm.frame_position(q, jacobian=True), *arm.forward_dynamics_derivatives(q, v, tau)):
        assert np.all(np.isfinite(value))
    dyn = arm.discretize(0.01)
    x = np.r_[q, v]
    fx, fu = dyn.derivatives(x, tau)
    assert np.all(np.isfinite(dyn.step(x, tau))) and np.all(np.isfinite(fx)) and np.all(np.isfinite(fu))


@SETTINGS
@given(arm_state())
def test_pid_output_within_limits(sample):
    arm, q, v, _ = sample
    kp, ki, kd = gains_for_bandwidth(arm, omega=30.0, ki_ratio=0.3)
    pid = PID.for_arm(arm, 0.001, kp=kp, ki=ki, kd=kd)
    state = pid.initial_state()
    x_ref = np.r_[arm.reference_q, np.zeros(arm.nv)]
    for _ in range(3):
        u, state = pid.update(state, np.r_[q, v], x_ref)
        assert np.all(np.abs(u) <= arm.torque_limits)


def _goal(arm):
    return arm.equilibrium(arm.reference_q if arm.name != "double_pendulum" else np.zeros(2))


STABILISERS = {name: Stabiliser(arm.discretize(0.01), *_goal(arm)) for name, arm in ARMS.items()}


@SETTINGS
@given(arm_state())
def test_lqr_output_within_limits(sample):
    arm, q, v, _ = sample
    u = STABILISERS[arm.name].control(np.r_[q, v])
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= arm.torque_limits)


MPCS = {}


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(arm_state())
def test_mpc_output_within_limits(sample):
    arm, q, v, _ = sample
    if arm.name not in MPCS:
        x_g, u_g = _goal(arm)
        MPCS[arm.name] = MPC(arm.discretize(0.01), N=10, Q=np.eye(arm.nq + arm.nv), R=0.01 * np.eye(arm.nu),
                             x_goal=x_g, u_goal=u_g)
    u, info = MPCS[arm.name].control(np.r_[q, v])
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= arm.torque_limits), info
