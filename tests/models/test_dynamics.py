"""Pinocchio dynamics of every registered arm: identities and analytic
derivatives against central finite differences."""

import numpy as np
import pytest

from armstack import models
ARM_NAMES = models.registered_names()
EPS = np.finfo(float).eps


def random_state(arm, rng):
    q = arm.reference_q + 0.3 * rng.standard_normal(arm.nq)
    v = rng.standard_normal(arm.nv)
    tau = 0.3 * arm.torque_limits * rng.uniform(-1, 1, arm.nu)
    return q, v, tau


def central_jacobian(f, x, h=None):
    """Central differences, step h = sqrt(2 eps) max(1, |x|)-ish per column."""
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        hi = (2 * EPS) ** (1 / 3) * max(1.0, abs(x[i])) if h is None else h
        e = np.zeros_like(x)
        e[i] = hi
        cols.append((f(x + e) - f(x - e)) / (2 * hi))
    return np.stack(cols, axis=-1)


def assert_rel_close(J, J_fd, tol, what):
    err = np.linalg.norm(J - J_fd) / max(1.0, np.linalg.norm(J_fd))
    assert err <= tol, f"{what}: relative error {err:.2e} > {tol:.0e}"


@pytest.mark.parametrize("name", ARM_NAMES)
def test_manipulator_equation_identities(arms, rng, name):
    arm = arms[name]
    q, v, tau = random_state(arm, rng)
    M = arm.mass_matrix(q)
    np.testing.assert_array_equal(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0), f"M(q) of {name} not positive definite"
    a = arm.forward_dynamics(q, v, tau)
    np.testing.assert_allclose(M @ a + arm.bias(q, v), tau, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(arm.inverse_dynamics(q, v, a), tau, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(arm.bias(q, np.zeros(arm.nv)), arm.gravity(q), atol=1e-12)
    # Holding torque: zero acceleration at rest under g(q).
    np.testing.assert_allclose(arm.forward_dynamics(q, np.zeros(arm.nv), arm.gravity(q)), 0, atol=1e-8)


@pytest.mark.parametrize("name", ARM_NAMES)
def test_aba_derivatives_match_finite_differences(arms, rng, name):
    arm = arms[name]
    q, v, tau = random_state(arm, rng)
    da_dq, da_dv, da_dtau = arm.forward_dynamics_derivatives(q, v, tau)
    fd_q = central_jacobian(lambda q_: arm.forward_dynamics(q_, v, tau), q)
    fd_v = central_jacobian(lambda v_: arm.forward_dynamics(q, v_, tau), v)
    fd_t = central_jacobian(lambda t_: arm.forward_dynamics(q, v, t_), tau)
    assert_rel_close(da_dq, fd_q, 1e-6, f"{name} da/dq")
    assert_rel_close(da_dv, fd_v, 1e-6, f"{name} da/dv")
    assert_rel_close(da_dtau, fd_t, 1e-6, f"{name} da/dtau")
    np.testing.assert_allclose(da_dtau, np.linalg.inv(arm.mass_matrix(q)), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("integrator", models.INTEGRATORS)
@pytest.mark.parametrize("name", ARM_NAMES)
def test_discrete_derivatives_match_finite_differences(arms, rng, name, integrator):
    arm = arms[name]
    dyn = arm.discretize(0.01, integrator)
    q, v, tau = random_state(arm, rng)
    x = np.concatenate((q, v))
    fx, fu = dyn.derivatives(x, tau)
    assert fx.shape == (dyn.nx, dyn.nx) and fu.shape == (dyn.nx, dyn.nu)
    assert_rel_close(fx, central_jacobian(lambda x_: dyn.step(x_, tau), x), 1e-6, f"{name} {integrator} fx")
    assert_rel_close(fu, central_jacobian(lambda u_: dyn.step(x, u_), tau), 1e-6, f"{name} {integrator} fu")


def test_semi_implicit_euler_is_the_stated_update(arms, rng):
    arm = arms["ur5"]
    dyn = arm.discretize(0.02)
    q, v, tau = random_state(arm, rng)
    a = arm.forward_dynamics(q, v, tau)
    v_next = v + 0.02 * a
    np.testing.assert_allclose(dyn.step(np.r_[q, v], tau), np.r_[q + 0.02 * v_next, v_next], atol=1e-14)


def test_rk4_is_fourth_order_accurate(arms, rng):
    """RK4 against a tight adaptive reference (scipy DOP853) over 0.2 s."""
    from scipy.integrate import solve_ivp

    arm = arms["double_pendulum"]
    x0 = np.array([0.4, -0.3, 0.2, 0.1])
    u = np.array([0.1, -0.05])

    def F(_, x):
        return np.r_[x[2:], arm.forward_dynamics(x[:2], x[2:], u)]

    ref = solve_ivp(F, (0, 0.2), x0, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    errs = []
    for dt in (0.02, 0.01):
        xs = arm.discretize(dt, "rk4").rollout(x0, np.tile(u, (round(0.2 / dt), 1)))
        errs.append(np.linalg.norm(xs[-1] - ref))
    order = np.log2(errs[0] / errs[1])
    assert 3.5 < order < 4.5, f"RK4 convergence order {order:.2f} (errors {errs})"


@pytest.mark.parametrize("integrator", models.INTEGRATORS)
def test_derivatives_along_equals_per_knot(arms, rng, integrator):
    arm = arms["panda"]
    dyn = arm.discretize(0.01, integrator)
    N = 7
    us = arm.gravity(arm.reference_q) + rng.standard_normal((N, arm.nu))
    xs = dyn.rollout(np.r_[arm.reference_q, np.zeros(arm.nv)], us)
    assert xs.shape == (N + 1, dyn.nx)
    fxs, fus = dyn.derivatives_along(xs, us)
    assert fxs.shape == (N, dyn.nx, dyn.nx) and fus.shape == (N, dyn.nx, dyn.nu)
    for k in range(N):
        fx, fu = dyn.derivatives(xs[k], us[k])
        np.testing.assert_allclose(fxs[k], fx, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fus[k], fu, rtol=1e-12, atol=1e-12)
    # xs of length N are accepted too.
    fxs_n, _ = dyn.derivatives_along(xs[:N], us)
    np.testing.assert_array_equal(fxs_n, fxs)


@pytest.mark.parametrize("name", ARM_NAMES)
def test_frame_jacobian_matches_finite_differences(arms, rng, name):
    arm = arms[name]
    q, _, _ = random_state(arm, rng)
    J = arm.frame_jacobian(q)
    fd = central_jacobian(lambda q_: arm.frame_position(q_), q)
    assert_rel_close(J[:3], fd, 1e-6, f"{name} translational Jacobian of {arm.ee_frame}")


def test_returned_arrays_do_not_alias_pinocchio_data(arms, rng):
    arm = arms["ur5"]
    q1, v, tau = random_state(arm, rng)
    q2, _, _ = random_state(arm, rng)
    for method, args1, args2 in [
        (arm.gravity, (q1,), (q2,)),
        (arm.mass_matrix, (q1,), (q2,)),
        (arm.bias, (q1, v), (q2, v)),
        (arm.forward_dynamics, (q1, v, tau), (q2, v, tau)),
        (arm.inverse_dynamics, (q1, v, tau), (q2, v, tau)),
        (arm.frame_position, (q1,), (q2,)),
        (arm.frame_jacobian, (q1,), (q2,)),
    ]:
        first = method(*args1)
        kept = first.copy()
        method(*args2)
        np.testing.assert_array_equal(first, kept, err_msg=f"{method.__name__} aliases data")
    d1 = arm.forward_dynamics_derivatives(q1, v, tau)
    kept = [d.copy() for d in d1]
    arm.forward_dynamics_derivatives(q2, v, tau)
    for d, k in zip(d1, kept):
        np.testing.assert_array_equal(d, k)
    dyn = arm.discretize(0.01)
    fx1, fu1 = dyn.derivatives(np.r_[q1, v], tau)
    kept = fx1.copy(), fu1.copy()
    dyn.derivatives(np.r_[q2, v], tau)
    np.testing.assert_array_equal(fx1, kept[0])
    np.testing.assert_array_equal(fu1, kept[1])


def test_discrete_dynamics_protocol(arms):
    dyn = arms["ur5"].discretize(0.01)
    assert isinstance(dyn, models.DiscreteDynamics)
    assert (dyn.nx, dyn.nu, dyn.dt) == (12, 6, 0.01)
    np.testing.assert_array_equal(dyn.u_upper, arms["ur5"].torque_limits)
    np.testing.assert_array_equal(dyn.u_lower, -arms["ur5"].torque_limits)
