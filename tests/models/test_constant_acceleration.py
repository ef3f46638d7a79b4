"""The constant-acceleration step (``models.ArmDynamicsConstantAcceleration``):
its closed form, the exact Jacobians and trajectory passes it shares with
semi-implicit Euler through a linear correction, and what it is for: the
positions a 10 ms step predicts under a zero-order-held torque, against a
fine integration of the same arm."""

import numpy as np
import pytest
from finite_differences import central_jacobian
from scipy.integrate import solve_ivp

from armstack import models
from armstack.models.arm_dynamics import ArmDynamicsConstantAcceleration, ArmDynamicsEuler
from armstack.stack import NonlinearMPC

ARMS = ("ur5", "panda")


def _state(arm, rng):
    x = np.r_[arm.reference_q + 0.3 * rng.standard_normal(arm.nq), rng.standard_normal(arm.nv)]
    return x, 0.3 * arm.torque_limits * rng.uniform(-1, 1, arm.nu)


@pytest.mark.parametrize("name", ARMS)
def test_the_step_holds_the_acceleration_over_dt(arms, rng, name):
    arm = arms[name]
    dyn, sie = arm.discretize(0.01, "constant_acceleration"), arm.discretize(0.01)
    assert type(dyn) is ArmDynamicsConstantAcceleration and isinstance(dyn, ArmDynamicsEuler)
    assert dyn.integrator == "constant_acceleration" and "constant_acceleration" in models.INTEGRATORS
    x, u = _state(arm, rng)
    n, dt = arm.nq, 0.01
    a = arm.forward_dynamics(x[:n], x[n:], u)
    x1 = dyn.step(x, u)
    np.testing.assert_allclose(x1[n:], x[n:] + dt * a, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x1[:n], x[:n] + dt * x[n:] + 0.5 * dt * dt * a, rtol=1e-12, atol=1e-12)
    # semi-implicit Euler's position leads by dt²/2 a; the velocities are the same
    np.testing.assert_allclose(sie.step(x, u)[:n] - x1[:n], 0.5 * dt * dt * a, rtol=1e-9, atol=1e-13)


@pytest.mark.parametrize("name", ARMS)
def test_jacobians_and_trajectory_passes_are_the_steps_derivatives(arms, rng, name):
    arm = arms[name]
    dyn = arm.discretize(0.01, "constant_acceleration")
    x, u = _state(arm, rng)
    fx, fu = dyn.derivatives(x, u)
    np.testing.assert_allclose(fx, central_jacobian(lambda x_: dyn.step(x_, u), x), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(fu, central_jacobian(lambda u_: dyn.step(x, u_), u), rtol=1e-6, atol=1e-8)
    N = 6
    us = 0.2 * arm.torque_limits * rng.uniform(-1, 1, (N, arm.nu))
    xs = dyn.rollout(x, us)
    fxs, fus, nxt = dyn.linearize_along(xs, us)
    fxs2, fus2 = dyn.derivatives_along(xs, us)
    for k in range(N):
        fxk, fuk = dyn.derivatives(xs[k], us[k])
        np.testing.assert_allclose(fxs[k], fxk, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fus2[k], fuk, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(nxt[k], xs[k + 1], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(fxs, fxs2)
    # the generic policy rollout and linearisation (the compiled ones integrate semi-implicit Euler)
    traj = dyn.trajectory(N, (arm.ee_frame,), gravity=True)
    Ks = np.zeros((N, arm.nu, dyn.nx))
    assert dyn.rollout_policy(x, us, np.tile(x, (N + 1, 1)), Ks, dyn.u_lower, dyn.u_upper, traj)
    np.testing.assert_allclose(traj.xs, xs, rtol=1e-12, atol=1e-12)
    dyn.linearize(traj)
    np.testing.assert_allclose(traj.fxs, fxs, rtol=1e-12, atol=1e-12)


def test_a_held_torque_is_predicted_an_order_closer_than_by_semi_implicit_euler(arms, rng):
    """Ten 10 ms steps of a held torque against DOP853 on the continuous arm:
    the constant-acceleration step's position error is O(dt²) globally, at
    most a tenth of semi-implicit Euler's (which leads by dt²/2 a each step)."""
    arm = arms["ur5"]
    n, dt = arm.nq, 0.01
    for _ in range(3):
        x0, u = _state(arm, rng)
        errors = {}
        for integ in ("semi_implicit_euler", "constant_acceleration"):
            dyn = arm.discretize(dt, integ)
            x, err = x0, 0.0
            for _ in range(10):  # each step from the exact state: the one-step prediction an MPC makes
                exact = solve_ivp(lambda _, z: np.r_[z[n:], arm.forward_dynamics(z[:n], z[n:], u)], (0, dt), x,
                                  method="DOP853", rtol=1e-11, atol=1e-11).y[:, -1]
                err = max(err, float(np.abs(dyn.step(x, u)[:n] - exact[:n]).max()))
                x = exact
            errors[integ] = err
        assert errors["constant_acceleration"] < 0.1 * errors["semi_implicit_euler"], errors


def test_nonlinear_mpc_runs_on_it_through_the_generic_passes(arms):
    arm = arms["ur5"]
    dyn = arm.discretize(0.01, "constant_acceleration")
    x_goal = np.r_[arm.reference_q + 0.2, np.zeros(arm.nv)]
    _, u_goal = arm.equilibrium(x_goal[: arm.nq])
    nmpc = NonlinearMPC(dyn, N=10, Q=np.diag([1e3] * arm.nq + [1.0] * arm.nv), R=1e-3 * np.eye(arm.nu),
                        x_goal=x_goal, u_goal=u_goal, iterations=3)
    x = np.r_[arm.reference_q, np.zeros(arm.nv)]
    for _ in range(60):
        u, _ = nmpc.control(x)
        x = dyn.step(x, u)
    assert np.abs(x[: arm.nq] - x_goal[: arm.nq]).max() < 0.05
