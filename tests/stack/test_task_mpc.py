"""Task-space objectives of the linear MPC (``stack.task``): the Gauss-Newton
terms against finite differences of the frame residual cost, the two QP
backends against each other, closed loops on the discrete model that reach a
point (and an orientation) and track a moving target without any IK."""

import numpy as np
import pinocchio as pin
import pytest

from armstack.models.errors import ShapeError
from armstack.models.rotations import log3, log3_along
from armstack.stack.horizon import RecedingHorizon
from armstack.stack.mpc import MPC
from armstack.stack.qp.daqp_qp import DenseQP
from armstack.stack.task import FrameTarget, TaskTerms, rotation_of
from tests.conftest import _arm

N = 20


def _rot_z(a):
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _setup(name, dt=0.01):
    """(arm, dyn, x_g, u_g, Q, R, p0, R0): the regularisation of every test -- small Q on
    q about the reference posture, some on v, small R -- and the tool's pose there."""
    arm = _arm(name)
    x_g, u_g = arm.equilibrium(arm.reference_q)
    nq = arm.nq
    Q = np.diag(np.r_[1e-2 * np.ones(nq), np.ones(nq)])
    R = 1e-3 * np.eye(arm.nu)
    p0, R0 = arm.frame_position(arm.reference_q, rotation=True)
    return arm, arm.discretize(dt), x_g, u_g, Q, R, p0, R0


def _task_mpc(name, target, *, dt=0.01, backend="dense", **kw):
    arm, dyn, x_g, u_g, Q, R, _, _ = _setup(name, dt)
    return MPC(dyn, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", linearize_about="previous",
               backend=backend, task=target, **kw)


@pytest.mark.parametrize("orientation", [False, True])
def test_gauss_newton_terms_match_finite_differences(rng, orientation):
    arm, _, x_g, _, _, _, p0, R0 = _setup("ur5")
    nq = arm.nq
    ft = FrameTarget(arm.ee_frame, position=p0 + [0.05, -0.02, 0.03],
                     rotation=R0 @ _rot_z(0.4) if orientation else None, weight=3.0, orientation_weight=2.0,
                     terminal_weight=5.0)
    terms = TaskTerms(arm, ft, N, 2 * nq)
    goals = terms.resolve()
    xs = x_g + np.r_[0.2 * rng.standard_normal(nq), np.zeros(nq)] + 0.02 * rng.standard_normal((N + 1, 2 * nq))
    cost = terms.gauss_newton(xs[1:], xs, goals)  # linearised about the states themselves
    assert cost.cost == pytest.approx(terms.cost(xs, goals), rel=1e-12)
    for k in (1, N // 2, N):
        # the gradient of the true cost: central differences, step as Crocoddyl's
        h = np.sqrt(2 * np.finfo(float).eps) * max(1.0, np.abs(xs[k, :nq]).max())
        fd = np.empty(nq)
        for i in range(nq):
            xp, xm = xs.copy(), xs.copy()
            xp[k, i] += h
            xm[k, i] -= h
            fd[i] = (terms.cost(xp, goals) - terms.cost(xm, goals)) / (2 * h)
        assert np.allclose(cost.dq[k, :nq], fd, atol=h ** (2 / 3), rtol=1e-5), (k, cost.dq[k, :nq], fd)
        assert not cost.dq[k, nq:].any() and not cost.dQ[k, nq:].any()
        # the Gauss-Newton Hessian J' W J from the finite-difference Jacobian of the residual
        q = xs[k, :nq]
        (r, J), = terms.residuals(q[None], goals, np.array([k]))
        Jfd = np.empty_like(J[0])
        for i in range(nq):
            e = np.zeros(nq)
            e[i] = h
            (rp, _), = terms.residuals((q + e)[None], goals, np.array([k]), jacobian=False)
            (rm, _), = terms.residuals((q - e)[None], goals, np.array([k]), jacobian=False)
            Jfd[:, i] = (rp[0] - rm[0]) / (2 * h)
        assert np.allclose(J[0], Jfd, atol=h ** (2 / 3)), (k, J[0] - Jfd)
        w = np.r_[[3.0] * 3, [2.0] * 3 if orientation else []] * (5.0 if k == N else 1.0)
        assert np.allclose(cost.dQ[k, :nq, :nq], Jfd.T @ (w[:, None] * Jfd), atol=1e-5 * (1 + w.max()))
    assert not cost.dQ[0].any() and not cost.dq[0].any()  # knot 0 is the measured state


def test_linearisation_about_a_prediction_apart_from_xbar(rng):
    """The linear terms carry r + J (qbar - qhat): the QP's deviations are from xbar."""
    arm, _, x_g, _, _, _, p0, _ = _setup("ur5")
    nq = arm.nq
    terms = TaskTerms(arm, FrameTarget(arm.ee_frame, position=p0 + 0.05), N, 2 * nq)
    goals = terms.resolve()
    xh = x_g + 0.1 * rng.standard_normal((N, 2 * nq))
    xbar = x_g + 0.1 * rng.standard_normal((N + 1, 2 * nq))
    at_h = terms.gauss_newton(xh, np.vstack((x_g, xh)), goals)
    apart = terms.gauss_newton(xh, xbar, goals)
    dq_expected = at_h.dq[1:] + np.einsum("kij,kj->ki", at_h.dQ[1:], xbar[1:] - xh)
    assert np.allclose(apart.dQ, at_h.dQ) and np.allclose(apart.dq[1:], dq_expected)


def test_dense_stage_weights_equal_to_the_fixed_ones_give_the_same_step(ur5_regulation, rng):
    """DenseQP.update(stage=) with Q at every knot and no linear terms is the fixed-Q step."""
    pb = ur5_regulation
    dyn, x_g, u_g = pb["dyn"], pb["x_g"], pb["u_g"]
    A, B = dyn.derivatives(x_g, u_g)
    nx = len(x_g)
    kw = dict(N=N, Q=pb["Q"], R=pb["R"], P=pb["Q"], A=A, B=B, u_lower=dyn.u_lower - u_g,
              u_upper=dyn.u_upper - u_g)
    fixed, staged = DenseQP(**kw), DenseQP(**kw)
    x0 = 0.3 * rng.standard_normal(nx)
    fixed.update(x0)
    staged.update(x0, stage=(np.tile(pb["Q"], (N, 1, 1)), pb["Q"].copy(), np.zeros((N + 1, nx))))
    a, b = fixed.solve(), staged.solve()
    assert a.solved and b.solved
    assert np.allclose(a.du, b.du, atol=1e-10) and a.objective == pytest.approx(b.objective, rel=1e-10)


def test_dense_and_osqp_agree_on_task_space_steps(rng):
    arm, _, x_g, _, _, _, p0, R0 = _setup("ur5")
    ft = FrameTarget(arm.ee_frame, position=p0 + [0.02, -0.02, 0.02], rotation=R0 @ _rot_z(0.05), weight=1e3,
                     orientation_weight=10.0)
    dense, osqp = _task_mpc("ur5", ft, backend="dense"), _task_mpc("ur5", ft, backend="osqp")
    x = x_g + np.r_[0.02 * rng.standard_normal(arm.nq), np.zeros(arm.nv)]
    for _ in range(5):
        ud, di = dense.control(x)
        uo, oi = osqp.control(x)
        assert di.status == oi.status == "solved" and not di.bound_active
        assert np.abs(ud - uo).max() < 1e-6, (ud, uo)
        assert di.objective == pytest.approx(oi.objective, rel=1e-6, abs=1e-6)
        x = dense.dyn.step(x, ud)


def _closed_loop(mpc, x, steps, target=None):
    arm = mpc.dyn.arm
    u_max = 0.0
    for _ in range(steps):
        u, info = mpc.control(x, target=target)
        assert not info.fallback, info.status
        assert np.all(u >= mpc.u_lower) and np.all(u <= mpc.u_upper)
        u_max = max(u_max, float(np.max(np.abs(u) / arm.torque_limits)))
        x = mpc.dyn.step(x, u)
    return x, u_max


@pytest.mark.parametrize("name", ["ur5", "panda"])
@pytest.mark.parametrize("orientation", [False, True])
def test_closed_loop_reaches_a_point_without_ik(name, orientation):
    arm, _, x_g, _, _, _, p0, R0 = _setup(name)
    p_t = p0 + np.array([0.1, -0.1, 0.1])
    R_t = R0 @ _rot_z(0.3) if orientation else None
    mpc = _task_mpc(name, FrameTarget(arm.ee_frame, position=p_t, rotation=R_t, weight=1e4,
                                      orientation_weight=1e3, terminal_weight=10.0))
    x, u_max = _closed_loop(mpc, x_g.copy(), 200)
    p, R = arm.frame_position(x[: arm.nq], rotation=True)
    assert np.linalg.norm(p - p_t) < 2e-3, (name, p, p_t)
    if orientation:
        assert np.linalg.norm(log3(R_t.T @ R)) < 0.01, (name, log3(R_t.T @ R))
    assert u_max == pytest.approx(1.0)  # the torque bounds were used (and held)


@pytest.mark.parametrize("name, dt", [("ur5", 0.01), ("ur5", 0.02), ("panda", 0.02)])
def test_closed_loop_tracks_a_moving_target(name, dt):
    """A circle of 0.15 m radius at 0.25 Hz, the window of its points given each step."""
    arm, dyn, x_g, _, _, _, p0, _ = _setup(name, dt)
    mpc = _task_mpc(name, FrameTarget(arm.ee_frame, position=p0, weight=1e4, terminal_weight=10.0), dt=dt)

    def circle(t):
        a = 2 * np.pi * 0.25 * np.asarray(t)
        return p0 + 0.15 * np.stack([np.zeros_like(a), np.cos(a) - 1.0, np.sin(a)], -1)

    x, errors = x_g.copy(), []
    for k in range(int(round(6.0 / dt))):
        t = k * dt
        u, info = mpc.control(x, target=circle(t + dt * np.arange(N + 1)))
        assert not info.fallback, info.status
        x = dyn.step(x, u)
        errors.append(np.linalg.norm(arm.frame_position(x[: arm.nq]) - circle(t + dt)))
    steady = np.array(errors[int(round(2.0 / dt)):])
    rms = float(np.sqrt(np.mean(steady**2)))
    print(f"{name} dt {dt}: RMS tracking error {1e3 * rms:.3f} mm (max {1e3 * steady.max():.3f} mm)")
    assert rms < 10e-3, (name, dt, rms)


def test_targets_change_per_step_and_are_checked():
    arm, _, x_g, _, _, _, p0, R0 = _setup("ur5")
    mpc = _task_mpc("ur5", FrameTarget(arm.ee_frame, position=p0, rotation=R0))
    assert isinstance(mpc, RecedingHorizon) and mpc.task_size == 12
    assert _task_mpc("ur5", FrameTarget(arm.ee_frame, position=p0)).task_size == 3
    u_same, _ = mpc.control(x_g)
    mpc.reset()
    u_moved, info = mpc.control(x_g, target=p0 + [0.05, 0, 0])
    assert info.task_position_error == pytest.approx(0.05) and not np.allclose(u_same, u_moved)
    quat = pin.Quaternion(R0 @ _rot_z(0.2))
    pose7 = np.r_[p0, quat.w, quat.x, quat.y, quat.z]
    pose12 = np.r_[p0, (R0 @ _rot_z(0.2)).ravel()]
    got7, got12 = mpc.task.resolve(pose7), mpc.task.resolve(pose12)
    assert np.allclose(got7[0][1], got12[0][1]) and np.allclose(got7[0][0], p0)
    assert np.allclose(rotation_of(pose7[3:], "q"), R0 @ _rot_z(0.2))
    with pytest.raises(ShapeError, match="expected a position"):
        mpc.control(x_g, target=np.zeros(5))
    with pytest.raises(ValueError, match="no task-space objective"):
        MPC(mpc.dyn, N=5, Q=mpc.Q, R=mpc.R, x_goal=x_g, u_goal=mpc.u_goal).control(x_g, target=p0)
    with pytest.raises(ValueError, match="without one"):
        _task_mpc("ur5", FrameTarget(arm.ee_frame, position=p0)).control(x_g, target=pose12)
    with pytest.raises(ValueError, match="neither"):
        FrameTarget(arm.ee_frame)
    with pytest.raises(ShapeError, match="window"):
        _task_mpc("ur5", FrameTarget(arm.ee_frame, position=np.zeros((3, 3))))


def test_lti_mode_takes_the_task_terms_too():
    """LTI: the dynamics stay linearised at the goal; the task terms follow the plan
    (the dense QP refactorises with the step's weights)."""
    arm, _, x_g, _, _, _, p0, _ = _setup("ur5")
    p_t = p0 + np.array([0.03, -0.03, 0.03])
    mpc = _task_mpc("ur5", FrameTarget(arm.ee_frame, position=p_t, weight=1e4, terminal_weight=10.0))
    lti = MPC(mpc.dyn, N=N, Q=mpc.Q, R=mpc.R, x_goal=x_g, u_goal=mpc.u_goal, mode="lti",
              task=mpc.task.targets)
    x, _ = _closed_loop(lti, x_g.copy(), 200)
    assert np.linalg.norm(arm.frame_position(x[: arm.nq]) - p_t) < 5e-3


def test_several_targets_and_an_orientation_only_one():
    """A tuple of FrameTargets: the tool's position and the wrist's orientation; both backends."""
    arm, _, x_g, _, _, _, p0, _ = _setup("ur5")
    wrist = "wrist_3_link"
    _, R_w = arm.frame_position(arm.reference_q, wrist, rotation=True)
    targets = (FrameTarget(arm.ee_frame, position=p0 + [0.02, 0.0, 0.01], weight=1e3),
               FrameTarget(wrist, rotation=R_w @ _rot_z(0.05), orientation_weight=10.0))
    dense = _task_mpc("ur5", targets, backend="dense")
    osqp = _task_mpc("ur5", targets, backend="osqp", osqp_settings=dict(eps_abs=1e-9, eps_rel=1e-9))
    assert dense.task_size == 3
    ud, di = dense.control(x_g)
    uo, oi = osqp.control(x_g)
    assert di.status == oi.status == "solved" and np.abs(ud - uo).max() < 1e-6
    assert np.isfinite(di.task_cost) and di.task_position_error == pytest.approx(np.linalg.norm([0.02, 0.0, 0.01]))
    resolved = dense.task.resolve((p0, np.r_[p0, (R_w @ _rot_z(0.1)).ravel()]))
    assert np.allclose(resolved[0][0], p0) and resolved[1][0] is None
    assert np.allclose(resolved[1][1], R_w @ _rot_z(0.1))
    with pytest.raises(ShapeError, match="one per FrameTarget"):
        dense.control(x_g, target=(p0,))


def test_batched_log3_and_its_jacobian_match_pinocchio(rng):
    angles = np.r_[0.0, 1e-6, 1e-3, 0.5, 2.0, 3.0, np.pi - 1e-4, np.pi]
    axes = rng.standard_normal((len(angles), 3))
    Rs = np.array([pin.exp3(a * ax / np.linalg.norm(ax)) for a, ax in zip(angles, axes)])
    w, J = log3_along(Rs)
    for k, R in enumerate(Rs):
        assert np.allclose(w[k], pin.log3(R), atol=1e-10), (angles[k], w[k], pin.log3(R))
        if angles[k] < np.pi:  # (at pi log3 is not differentiable; both give a value)
            assert np.allclose(J[k], pin.Jlog3(R), atol=1e-8), (angles[k], J[k] - pin.Jlog3(R))
