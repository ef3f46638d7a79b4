"""Underactuated arms: nu < nv, tau = B u, through the model, its derivatives,
the compiled rollouts, PID, LQR, iLQR and MPC (Drake's acrobot: elbow only)."""

import numpy as np
import pytest
from finite_differences import central_jacobian

from armstack import models
from armstack.models import ActuationError, UnknownNameError
from armstack.models.loading import bundled_path

UP = np.array([np.pi, 0.0])  # the acrobot upright (q = 0 hangs down)


@pytest.fixture(scope="module")
def acrobot():
    return models.load_arm("acrobot")


def central(f, x):
    return central_jacobian(f, x, rel_step=1e-6)


def test_acrobot_loads_as_shipped_with_its_transmission(acrobot):
    """Drake's Acrobot.urdf (an undeclared "world" parent, one transmission on
    the elbow) loads as a 2-dof arm with one actuator."""
    assert (acrobot.nq, acrobot.nv, acrobot.nu) == (2, 2, 1)
    assert acrobot.joint_names == ("shoulder", "elbow") and acrobot.actuated_joints == ("elbow",)
    np.testing.assert_array_equal(acrobot.actuation_matrix, [[0.0], [1.0]])
    assert acrobot.torque_limits.shape == (1,)
    np.testing.assert_array_equal(acrobot.damping, [0.1, 0.1])
    # The same file by path (no torque limits in it: they must be given).
    by_path = models.load_arm(bundled_path("acrobot"), torque_limits=5.0)
    assert by_path.actuated_joints == ("elbow",) and by_path.torque_limits.tolist() == [5.0]


def test_actuated_joints_override_and_all():
    arm = models.load_arm("double_pendulum", actuated_joints=["joint2"])
    assert arm.nu == 1 and arm.actuated_joints == ("joint2",) and arm.torque_limits.shape == (1,)
    assert models.load_arm("acrobot", actuated_joints="all", torque_limits=20.0).nu == 2


@pytest.mark.parametrize("bad, match", [
    (["elbo"], r"actuated_joints: 'elbo' is not a movable joint of 'acrobot'; movable joints: shoulder, elbow"),
    (["elbow", "elbow"], r"names a joint twice"),
    ([], r"expected at least one"),
])
def test_bad_actuated_joint_names(bad, match):
    with pytest.raises(UnknownNameError, match=match):
        models.load_arm("acrobot", actuated_joints=bad)


def test_torque_limits_are_per_actuated_joint():
    with pytest.raises(models.LimitError, match=r"expected 1 values \(one per actuated joint: elbow\)"):
        models.load_arm("acrobot", torque_limits=[1.0, 2.0])


def test_equilibrium_needs_gravity_in_the_actuated_range(acrobot):
    x_g, u_g = acrobot.equilibrium(UP)
    np.testing.assert_array_equal(x_g, [np.pi, 0, 0, 0])
    assert u_g.shape == (1,) and abs(u_g[0]) < 1e-12
    with pytest.raises(ActuationError, match=r"gravity loads the unactuated joints 'shoulder' \(.* N·m\).*\['elbow'\]"):
        acrobot.equilibrium([np.pi / 2, 0.0])
    # Shoulder upright, elbow bent: gravity loads the shoulder too.
    with pytest.raises(ActuationError, match="'shoulder'"):
        acrobot.equilibrium([np.pi, 0.5])


def test_forward_dynamics_applies_the_actuation_matrix(acrobot, rng):
    q, v = rng.standard_normal(2), rng.standard_normal(2)
    u = rng.uniform(-5, 5, 1)
    a = acrobot.forward_dynamics(q, v, u)
    M = acrobot.mass_matrix(q)
    np.testing.assert_allclose(M @ a + acrobot.bias(q, v) + acrobot.damping * v, [0.0, u[0]], atol=1e-10)
    da_dq, da_dv, da_du = acrobot.forward_dynamics_derivatives(q, v, u)
    assert da_du.shape == (2, 1)
    np.testing.assert_allclose(da_dq, central(lambda q_: acrobot.forward_dynamics(q_, v, u), q), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(da_dv, central(lambda v_: acrobot.forward_dynamics(q, v_, u), v), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(da_du, central(lambda u_: acrobot.forward_dynamics(q, v, u_), u), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("integrator", ["semi_implicit_euler", "rk4"])
def test_discrete_jacobians_match_finite_differences(acrobot, rng, integrator):
    """nu < nv: fx [4, 4], fu [4, 1] of the discrete map, and the continuous
    (A, B), against central differences (damping included)."""
    dyn = acrobot.discretize(0.01, integrator)
    for _ in range(3):
        x = np.r_[rng.uniform(-np.pi, np.pi, 2), rng.standard_normal(2)]
        u = rng.uniform(-10, 10, 1)
        fx, fu = dyn.derivatives(x, u)
        assert fx.shape == (4, 4) and fu.shape == (4, 1)
        h = np.sqrt(2 * np.finfo(float).eps)
        tol = h ** (1 / 3) * 1e-2
        np.testing.assert_allclose(fx, central(lambda x_: dyn.step(x_, u), x), rtol=tol, atol=tol)
        np.testing.assert_allclose(fu, central(lambda u_: dyn.step(x, u_), u), rtol=tol, atol=tol)
        A, B = dyn.continuous_derivatives(x, u)
        F = lambda x_, u_: np.r_[x_[2:], acrobot.forward_dynamics(x_[:2], x_[2:], u_)]  # noqa: E731
        np.testing.assert_allclose(A, central(lambda x_: F(x_, u), x), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(B, central(lambda u_: F(x, u_), u), rtol=1e-6, atol=1e-6)


def test_compiled_rollouts_and_linearisation_apply_the_actuation(acrobot, rng):
    """The compiled rollout (``_rbd_kernels``), the Pinocchio-per-knot rollout
    and the single-step map agree on the acrobot; so do the fused
    linearisation and the single-knot Jacobians."""
    dyn = acrobot.discretize(0.01)
    N = 15
    x0 = np.r_[0.3, -0.2, 0.5, 0.1]
    us_ff = rng.uniform(-5, 5, (N, 1))
    xs_ref = 0.1 * rng.standard_normal((N + 1, 4))
    Ks = rng.standard_normal((N, 1, 4))
    lo, hi = dyn.u_lower * 0.5, dyn.u_upper * 0.5
    xs, us = np.empty((N + 1, 4)), np.empty((N, 1))
    xs[0] = x0
    for k in range(N):
        us[k] = np.clip(us_ff[k] + Ks[k] @ (xs[k] - xs_ref[k]), lo, hi)
        xs[k + 1] = dyn.step(xs[k], us[k])
    for fused in (dyn.rollout_policy, dyn._rollout_policy_pinocchio):
        traj = dyn.trajectory(N, frames=("lower_link",), gravity=True)
        assert fused(x0, us_ff, xs_ref, Ks, lo, hi, traj)
        np.testing.assert_allclose(traj.xs, xs, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(traj.us, us, rtol=1e-11, atol=1e-11)
        dyn.linearize(traj)
        for k in range(N):
            fx, fu = dyn.derivatives(traj.xs[k], traj.us[k])
            np.testing.assert_allclose(traj.fxs[k], fx, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(traj.fus[k], fu, rtol=1e-12, atol=1e-12)
    fxs, fus, nxt = dyn.linearize_along(xs, us)
    np.testing.assert_allclose(nxt, xs[1:], rtol=1e-10, atol=1e-10)
    assert fus.shape == (N, 4, 1)


def test_pid_drives_the_actuated_joints_only(acrobot):
    from armstack.stack.pid import PID, gains_for_bandwidth

    pid = PID.for_arm(acrobot, 0.01, kp=10.0, kd=1.0, ki=0.5)
    assert pid.nu == 1 and pid.n == 2 and pid.state_size == 4
    kp, _, kd = gains_for_bandwidth(acrobot)
    assert kp.shape == kd.shape == (1,)
    x = np.array([0.4, 0.2, 0.3, -0.1])
    # A set-point the elbow alone can hold: the shoulder angle at which gravity leaves it
    # unloaded ((1.0, 0.5) is refused: gravity loads the shoulder).
    import scipy.optimize

    from armstack.models import ActuationError

    with pytest.raises(ActuationError, match="'shoulder'"):
        pid.update(pid.initial_state(), x, np.array([1.0, 0.5, 0.0, 0.0]))
    q1 = scipy.optimize.brentq(lambda q: acrobot.gravity([q, 0.5])[0], -0.8, 0.0)
    x_ref = np.array([q1, 0.5, 0.0, 0.0])
    u, state = pid.update(pid.initial_state(), x, x_ref)
    g = acrobot.gravity(x[:2])
    e, d = 0.5 - 0.2, 0.0 - (-0.1)
    np.testing.assert_allclose(u, [g[1] + 10 * e + 1.0 * d + 0.5 * e * 0.01])
    # The shoulder's error does not enter the elbow's torque.
    u2, _ = pid.update(pid.initial_state(), x, np.r_[-3.0, 0.5, 5.0, 0.0])
    np.testing.assert_allclose(u2, u)
    with pytest.raises(ValueError, match="joints: expected increasing distinct joint indices"):
        PID(2, 0.01, kp=1.0, joints=[1, 1])


def test_lqr_and_mpc_balance_the_acrobot_on_its_model(acrobot):
    """LQR about upright from the dynamics' (A, B) [4, 4], [4, 1]; the MPC is
    built from the same dynamics (nu = 1) and, with bounds that do not bind
    and the LQR cost-to-go as terminal weight, moves exactly as the LQR does;
    both bring a perturbed acrobot back up.  (The dense backend: OSQP at its
    eps 1e-7 needs ~6e4 iterations on this QP, whose terminal weight S reaches
    5e5 against R = 1, and stops at its 2e4 limit.)"""
    from armstack.stack.lqr import Stabiliser
    from armstack.stack.mpc import MPC

    dyn = acrobot.discretize(0.01)
    x_g, u_g = acrobot.equilibrium(UP)
    Q, R = np.diag([10.0, 10.0, 1.0, 1.0]), np.eye(1)
    st = Stabiliser(dyn, x_g, u_g, Q, R)
    assert st.K.shape == (1, 4) and np.max(np.abs(st.closed_loop_eigenvalues())) < 1
    mpc = MPC(dyn, N=30, Q=Q, R=R, x_goal=x_g, u_goal=u_g, backend="dense")
    x0 = x_g + np.array([0.05, -0.05, 0.0, 0.0])
    u_mpc, info = mpc.control(x0)
    assert u_mpc.shape == (1,) and info.status == "solved"
    assert abs(st.control(x0)[0]) < acrobot.torque_limits[0]  # the bounds do not bind
    np.testing.assert_allclose(u_mpc, st.control(x0), rtol=1e-8)
    x = x0.copy()
    for _ in range(400):
        x = dyn.step(x, st.control(x))
    assert np.max(np.abs(x - x_g)) < 1e-3, f"LQR ends at {x}"
    mpc.reset()
    x = x0.copy()
    for _ in range(400):
        u, info = mpc.control(x)
        assert info.status == "solved" and not info.fallback, info
        x = dyn.step(x, u)
    assert np.max(np.abs(x - x_g)) < 1e-3, f"MPC ends at {x}"


def test_ilqr_swings_it_up_with_the_elbow(acrobot):
    """iLQR on the acrobot (nu = 1) from hanging to upright in 3 s within 90 %
    of the elbow's 20 N·m: it converges, the bounds hold, the plan ends upright."""
    from dataclasses import replace

    from armstack.stack.ilqr import solve
    from armstack.stack.problem import swingup_problem

    dyn = acrobot.discretize(0.01)
    problem = swingup_problem(dyn, N=300, q_goal=UP, x0=np.zeros(4))
    problem = replace(problem, u_lower=0.9 * dyn.u_lower, u_upper=0.9 * dyn.u_upper)
    res = solve(problem, maxiter=500)
    assert res.us.shape == (300, 1) and np.all(np.abs(res.us) <= 0.9 * acrobot.torque_limits + 1e-9)
    assert res.converged, res.reason
    assert np.max(np.abs(res.xs[-1] - np.r_[UP, 0, 0])) < 0.02, res.xs[-1]


def test_gravity_regularisation_needs_full_actuation(acrobot):
    from armstack.models.errors import SpecError
    from armstack.stack.costs import ControlGravityCost

    with pytest.raises(SpecError, match=r"control_gravity: r = u - g\(q\) needs a fully actuated arm"):
        ControlGravityCost(acrobot)
