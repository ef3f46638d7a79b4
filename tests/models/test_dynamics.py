"""Pinocchio dynamics of every registered arm: identities and analytic
derivatives against central finite differences."""

import numpy as np
import pytest
from finite_differences import central_jacobian

from armstack import models
ARM_NAMES = models.registered_names()


def random_state(arm, rng):
    q = arm.reference_q + 0.3 * rng.standard_normal(arm.nq)
    v = rng.standard_normal(arm.nv)
    tau = 0.3 * arm.torque_limits * rng.uniform(-1, 1, arm.nu)
    return q, v, tau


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
    # M a + C v + g = B tau - D v: the URDF's joint damping D is honoured.
    Btau = arm.actuation_matrix @ tau
    np.testing.assert_allclose(M @ a + arm.bias(q, v) + arm.damping * v, Btau, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(arm.inverse_dynamics(q, v, a), Btau, rtol=1e-9, atol=1e-9)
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
    _, J = arm.frame_position(q, jacobian=True)
    fd = central_jacobian(lambda q_: arm.frame_position(q_), q)
    assert_rel_close(J, fd, 1e-6, f"{name} translational Jacobian of {arm.ee_frame}")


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
        (lambda q: arm.frame_position(q, jacobian=True)[1], (q1,), (q2,)),
        (lambda q: arm.frame_position(q, arm.frame_names[1::2], jacobian=True, rotation=True)[2], (q1,), (q2,)),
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


# --------------------------------------------------------------- trajectory passes
from armstack.models import _rbd_kernels  # noqa: E402
from armstack.models.arm_dynamics import (ArmDynamics, ArmDynamicsBase, ArmDynamicsEuler, ArmDynamicsRK4,  # noqa: E402
                                         EulerScratch)

SPEC_ARMS = ARM_NAMES + ["kinova", "talos_arm"]


@pytest.fixture(scope="module")
def spec_arms():
    return {name: models.load_arm(name) for name in SPEC_ARMS}


# talos_arm's URDF damping (1 N·m·s/rad on light wrist joints) decays at ~900 1/s:
# semi-implicit Euler needs dt < 2.2 ms (``models.discrete.check_damping_step``).
STABLE_DT = {"talos_arm": 0.001}


def policy_inputs(arm, dyn, rng, N):
    us_ff = arm.actuated_part(arm.gravity(arm.reference_q)) + 0.2 * arm.torque_limits * rng.uniform(-1, 1, (N, arm.nu))
    xs_ref = np.r_[arm.reference_q, np.zeros(arm.nv)] + 0.1 * rng.standard_normal((N + 1, dyn.nx))
    Ks = 0.5 * rng.standard_normal((N, arm.nu, dyn.nx))
    x0 = np.r_[arm.reference_q + 0.2 * rng.standard_normal(arm.nq), 0.5 * rng.standard_normal(arm.nv)]
    return x0, us_ff, xs_ref, Ks


@pytest.mark.parametrize("name", SPEC_ARMS)
def test_rigid_body_kernels_match_pinocchio(spec_arms, rng, name):
    """The compiled ABA, gravity torque and frame placement evaluate the same
    Pinocchio model as Pinocchio itself."""
    arm = spec_arms[name]
    rb = arm.compiled.rigid_body
    assert rb is not None, f"{name}: its joints are all 1-dof revolute/prismatic"
    nj = arm.model.njoints
    anchor = arm.compiled.anchor(arm.frame_id())
    joint, offset = anchor.joint, anchor.offset
    ws = [np.zeros(s) for s in ((nj, 6), (nj, 6), (nj, 6, 6), (nj, 6), (nj, 6), nj, nj, (nj, 6), (8, 3, 3))]
    for _ in range(5):
        q, v, tau = random_state(arm, rng)
        Rl, pl = np.zeros((nj, 3, 3)), np.zeros((nj, 3))
        _rbd_kernels.place_all(rb.kind, rb.axis, rb.R_place, rb.p_place, q, Rl, pl)
        qdd = np.zeros(arm.nv)
        _rbd_kernels.aba(rb.parent, rb.kind, rb.axis, rb.inertia, rb.armature, rb.gravity, Rl, pl, v,
                         arm.joint_torque(v, tau), qdd, *ws)
        a = arm.forward_dynamics(q, v, tau)
        np.testing.assert_allclose(qdd, a, rtol=1e-10, atol=1e-10 * np.max(np.abs(a)))
        g = np.zeros(arm.nv)
        _rbd_kernels.gravity_torque(rb.parent, rb.kind, rb.axis, rb.inertia, rb.gravity, Rl, pl, g,
                                    np.zeros((nj, 6)), np.zeros((nj, 6)))
        np.testing.assert_allclose(g, arm.gravity(q), rtol=1e-10, atol=1e-12)
        P = np.zeros((1, 1, 3))
        _rbd_kernels.frame_points(rb.parent, Rl, pl, np.array([joint]), offset[None], np.zeros((nj, 3, 3)),
                                  np.zeros((nj, 3)), P, 0)
        np.testing.assert_allclose(P[0, 0], arm.frame_position(q), rtol=0, atol=1e-13)


def test_unsupported_joints_keep_pinocchio():
    """A model with a joint the kernels do not handle (a free flyer) gets no arrays."""
    import pinocchio as pin

    assert _rbd_kernels.RigidBodyArrays.of(pin.buildSampleModelHumanoid()) is None
    assert _rbd_kernels.RigidBodyArrays.of(pin.buildSampleModelManipulator()) is not None


@pytest.mark.parametrize("name", ["double_pendulum", "ur5", "panda", "talos_arm"])
def test_rollout_policy_is_the_stated_rollout(spec_arms, rng, name):
    """Compiled rollout, Pinocchio-per-knot rollout and the single-knot API
    agree: states, clipped controls, frame positions, gravity torques."""
    arm = spec_arms[name]
    dyn = arm.discretize(STABLE_DT.get(name, 0.01))
    N = 12
    x0, us_ff, xs_ref, Ks = policy_inputs(arm, dyn, rng, N)
    lo, hi = dyn.u_lower * 0.15, dyn.u_upper * 0.15
    xs, us = np.empty((N + 1, dyn.nx)), np.empty((N, dyn.nu))
    xs[0] = x0
    for k in range(N):
        us[k] = np.clip(us_ff[k] + Ks[k] @ (xs[k] - xs_ref[k]), lo, hi)
        xs[k + 1] = dyn.step(xs[k], us[k])
    frames = (arm.ee_frame, arm.frame_names[-1]) if arm.frame_names[-1] != arm.ee_frame else (arm.ee_frame,)
    P = np.array([[arm.frame_position(x[: arm.nq], f) for x in xs] for f in frames])
    G = np.array([arm.gravity(x[: arm.nq]) for x in xs[:N]])
    for fused in (dyn.rollout_policy, dyn._rollout_policy_pinocchio):
        traj = dyn.trajectory(N, frames, gravity=True)
        assert fused(x0, us_ff, xs_ref, Ks, lo, hi, traj) and traj.finite and not traj.linearized
        np.testing.assert_allclose(traj.xs, xs, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(traj.us, us, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(traj.p, P, rtol=0, atol=1e-10)
        np.testing.assert_allclose(traj.g, G, rtol=1e-9, atol=1e-9)
    assert np.any(us == lo) or np.any(us == hi), "the bounds were exercised"


def test_rollout_policy_reports_a_diverging_rollout(spec_arms):
    arm = spec_arms["double_pendulum"]
    dyn = arm.discretize(5.0)
    N = 40
    traj = dyn.trajectory(N, (arm.ee_frame,), gravity=True)
    us = np.full((N, 2), 1e3)
    with np.errstate(over="ignore", invalid="ignore"):
        ok = dyn.rollout_policy(np.array([np.pi, 0, 0, 0]), us, np.zeros((N + 1, 4)), np.zeros((N, 2, 4)),
                                np.full(2, -np.inf), np.full(2, np.inf), traj)
    assert not ok and not traj.finite
    assert not np.all(np.isfinite(traj.xs[-1])), "the unfinished part of the rollout is not left finite"


@pytest.mark.parametrize("name", ["ur5", "talos_arm"])
def test_linearize_matches_the_single_knot_derivatives(spec_arms, rng, name):
    """fxs, fus from the fused pass equal ``derivatives``; the frame Jacobians
    (from the joint Jacobians and the rollout's frame positions) and dg/dq
    match central finite differences."""
    arm = spec_arms[name]
    dyn = arm.discretize(STABLE_DT.get(name, 0.01))
    N = 6
    x0, us_ff, xs_ref, Ks = policy_inputs(arm, dyn, rng, N)
    frames = (arm.ee_frame, arm.frame_names[3])
    traj = dyn.trajectory(N, frames, gravity=True)
    dyn.rollout_policy(x0, us_ff, xs_ref, Ks, dyn.u_lower, dyn.u_upper, traj)
    dyn.linearize(traj)
    assert traj.linearized
    plain = dyn.trajectory(N)  # nothing tracked: the linearisation's lean loop
    dyn.rollout_policy(x0, us_ff, xs_ref, Ks, dyn.u_lower, dyn.u_upper, plain)
    dyn.linearize(plain)
    np.testing.assert_array_equal(plain.fxs, traj.fxs)
    np.testing.assert_array_equal(plain.fus, traj.fus)
    nq = arm.nq
    for k in range(N + 1):
        q = traj.xs[k, :nq].copy()
        if k < N:
            fx, fu = dyn.derivatives(traj.xs[k], traj.us[k])
            np.testing.assert_allclose(traj.fxs[k], fx, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(traj.fus[k], fu, rtol=1e-12, atol=1e-12)
            assert_rel_close(traj.dg[k], central_jacobian(arm.gravity, q), 1e-6, f"{name} dg/dq at knot {k}")
        for j, f in enumerate(frames):
            fd = central_jacobian(lambda q_: arm.frame_position(q_, f), q)
            assert_rel_close(traj.J[j, k], fd, 1e-6, f"{name} d p_{f}/dq at knot {k}")


def test_arm_methods_for_costs_match_finite_differences(spec_arms, rng):
    arm = spec_arms["panda"]
    q, _, _ = random_state(arm, rng)
    g, dg = arm.gravity_and_derivative(q)
    np.testing.assert_allclose(g, arm.gravity(q), rtol=1e-12, atol=1e-12)
    assert_rel_close(dg, central_jacobian(arm.gravity, q), 1e-6, "panda dg/dq")
    p, J = arm.frame_position(q, "panda_link5", jacobian=True)
    np.testing.assert_allclose(p, arm.frame_position(q, "panda_link5"), atol=1e-14)
    assert_rel_close(J, central_jacobian(lambda q_: arm.frame_position(q_, "panda_link5"), q), 1e-6, "panda J")


def test_rk4_is_a_sibling_with_the_generic_trajectory_passes(spec_arms, rng):
    arm = spec_arms["panda"]
    dyn = arm.discretize(0.01, "rk4")
    assert type(dyn) is ArmDynamicsRK4 and isinstance(dyn, ArmDynamicsBase) and dyn.integrator == "rk4"
    assert not isinstance(dyn, ArmDynamicsEuler)
    assert type(ArmDynamics(arm, 0.01, "rk4")) is ArmDynamicsRK4
    assert type(ArmDynamics(arm, 0.01)) is ArmDynamicsEuler and "_step" not in vars(dyn)
    with pytest.raises(models.UnknownNameError, match="rk5"):
        ArmDynamics(arm, 0.01, "rk5")
    N = 5
    x0, us_ff, xs_ref, Ks = policy_inputs(arm, dyn, rng, N)
    traj = dyn.trajectory(N, (arm.ee_frame,), gravity=True)
    assert dyn.rollout_policy(x0, us_ff, xs_ref, Ks, dyn.u_lower, dyn.u_upper, traj)
    x = x0
    for k in range(N):
        u = np.clip(us_ff[k] + Ks[k] @ (x - xs_ref[k]), dyn.u_lower, dyn.u_upper)
        np.testing.assert_allclose(traj.us[k], u, rtol=1e-12, atol=1e-12)
        x = dyn.step(x, u)
        np.testing.assert_allclose(traj.xs[k + 1], x, rtol=1e-12, atol=1e-12)
    dyn.linearize(traj)
    fxs, fus = dyn.derivatives_along(traj.xs, traj.us)
    np.testing.assert_allclose(traj.fxs, fxs, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(traj.J[0, 2], arm.frame_position(traj.xs[2, : arm.nq], jacobian=True)[1], atol=1e-12)


def test_euler_trajectories_own_their_scratch(spec_arms):
    arm = spec_arms["ur5"]
    traj = arm.discretize(0.01).trajectory(4, (arm.ee_frame,), gravity=True)
    assert isinstance(traj.scratch, EulerScratch) and len(traj.scratch.q) == 5
    assert arm.discretize(0.01, "rk4").trajectory(4).scratch is None
    assert traj.scratch.frame_joint.tolist() == [arm.compiled.anchor(arm.frame_id()).joint]
