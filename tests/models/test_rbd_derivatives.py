"""The compiled ABA derivatives (``models._rbd_derivatives``) against
Pinocchio's ``computeABADerivatives`` on every shipped arm and the problem
specs' arms, with armature; through the discretised arm (``derivatives_along``,
``linearize_along``) with the URDF damping and an actuation matrix; and the
fallback to Pinocchio where the compiled kernels do not take the model."""

import numpy as np
import pinocchio as pin
import pytest

from armstack import models
from armstack.models import _rbd_derivatives
from armstack.models._rbd_kernels import RigidBodyArrays

ARMS = models.registered_names() + ["kinova", "talos_arm", "acrobot"]


def _compiled(rb, qs, vs, taus):
    K, n = qs.shape
    out = np.empty((K, n)), np.empty((K, n, n)), np.empty((K, n, n)), np.empty((K, n, n))
    args = (rb.parent, rb.R_place, rb.p_place, rb.axis, rb.kind, rb.inertia, rb.armature, rb.gravity,
            _rbd_derivatives.subtree_sizes(rb.parent), qs, vs, taus)
    ok = _rbd_derivatives.aba_derivatives_along(*args, False, *out)
    # given the accelerations (a rollout's), the same derivatives without a second ABA
    given = out[0].copy(), np.empty_like(out[1]), np.empty_like(out[2]), np.empty_like(out[3])
    assert _rbd_derivatives.aba_derivatives_along(*args, True, *given) == ok
    for a, b in zip(out, given):
        np.testing.assert_array_equal(a, b)
    return ok, out


def _pinocchio(model, q, v, tau):
    data = model.createData()
    pin.computeABADerivatives(model, data, q, v, tau)
    Minv = np.triu(data.Minv) + np.triu(data.Minv, 1).T
    return data.ddq.copy(), data.ddq_dq.copy(), data.ddq_dv.copy(), Minv


def _assert_matches(model, rb, rng, K=4):
    n = model.nv
    qs = pin.neutral(model) + 0.6 * rng.standard_normal((K, n))
    vs, taus = 2.0 * rng.standard_normal((K, n)), 5.0 * rng.standard_normal((K, n))
    ok, (qdd, dq, dv, Minv) = _compiled(rb, qs, vs, taus)
    assert ok
    for k in range(K):
        ref = _pinocchio(model, qs[k], vs[k], taus[k])
        for got, want, what in zip((qdd[k], dq[k], dv[k], Minv[k]), ref, ("qdd", "dqdd/dq", "dqdd/dv", "Minv")):
            scale = max(1.0, float(np.abs(want).max()))
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * scale, err_msg=f"{model.name} {what}")


@pytest.mark.parametrize("name", ARMS)
def test_compiled_aba_derivatives_equal_pinocchios(rng, name):
    arm = models.load_arm(name)
    rb = arm.compiled.rigid_body
    assert rb is not None, f"{name}: the compiled kernels should take every shipped arm"
    _assert_matches(arm.model, rb, rng)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_with_armature(rng, name):
    model = pin.Model(models.load_arm(name).model)
    model.armature = rng.uniform(0.01, 0.5, model.nv)
    rb = RigidBodyArrays.of(model)
    assert rb.armature[1:].min() > 0
    _assert_matches(model, rb, rng)


@pytest.mark.parametrize("name", ["acrobot", "talos_arm", "ur5"])
def test_the_discretised_arm_uses_them_with_damping_and_actuation(rng, name):
    """derivatives_along (compiled, one call) against derivatives (Pinocchio,
    knot by knot): the joint torque B u - D v of an underactuated (acrobot) or
    damped (acrobot, talos_arm) arm, and the next states of linearize_along."""
    arm = models.load_arm(name)
    dyn = arm.discretize(0.001)
    K = 5
    xs = np.c_[arm.reference_q + 0.4 * rng.standard_normal((K + 1, arm.nq)), rng.standard_normal((K + 1, arm.nv))]
    us = 0.3 * arm.torque_limits * rng.uniform(-1, 1, (K, arm.nu))
    fxs, fus = dyn.derivatives_along(xs, us)
    _, _, nxt = dyn.linearize_along(xs, us)
    for k in range(K):
        fx, fu = dyn.derivatives(xs[k], us[k])
        np.testing.assert_allclose(fxs[k], fx, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(fus[k], fu, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(nxt[k], dyn.step(xs[k], us[k]), rtol=1e-12, atol=1e-12)


def test_a_model_the_kernels_do_not_take_falls_back_to_pinocchio(rng, monkeypatch):
    arm = models.load_arm("ur5")
    dyn = arm.discretize(0.01)
    xs = np.c_[arm.reference_q + 0.3 * rng.standard_normal((4, 6)), rng.standard_normal((4, 6))]
    us = rng.standard_normal((3, 6))
    compiled = dyn.derivatives_along(xs, us)
    monkeypatch.setattr(dyn, "_rb", None)
    fallback = dyn.derivatives_along(xs, us)
    for a, b in zip(compiled, fallback):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", ["ur5", "panda", "acrobot", "talos_arm"])
def test_the_fused_linearisation_in_compiled_calls_equals_pinocchios(rng, name, monkeypatch):
    """``linearize`` of a trajectory with tracked frames and gravity: the
    compiled calls (ABA derivatives, frame Jacobians, gravity derivatives)
    against the per-knot Pinocchio loop, and the gravity derivatives against
    ``computeGeneralizedGravityDerivatives``."""
    arm = models.load_arm(name)
    dyn = arm.discretize(0.001)
    N = 6
    frames = (arm.ee_frame, arm.joint_names[-1])
    trajs = [dyn.trajectory(N, frames, gravity=True) for _ in range(2)]
    x0 = np.r_[arm.reference_q + 0.3 * rng.standard_normal(arm.nq), rng.standard_normal(arm.nv)]
    us = 0.2 * arm.torque_limits * rng.uniform(-1, 1, (N, arm.nu))
    Ks = np.zeros((N, arm.nu, dyn.nx))
    for traj in trajs:
        assert dyn.rollout_policy(x0, us, np.tile(x0, (N + 1, 1)), Ks, dyn.u_lower, dyn.u_upper, traj)
    dyn.linearize(trajs[0])
    monkeypatch.setattr(dyn, "_rb", None)
    dyn.linearize(trajs[1])
    a, b = trajs
    assert a.linearized and b.linearized
    for name_, x, y in (("fxs", a.fxs, b.fxs), ("fus", a.fus, b.fus), ("J", a.J, b.J), ("dg", a.dg, b.dg)):
        np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-11, err_msg=name_)
    data = arm.model.createData()
    for k in range(N):
        np.testing.assert_allclose(a.dg[k], pin.computeGeneralizedGravityDerivatives(arm.model, data, a.xs[k, :arm.nq]),
                                   rtol=1e-10, atol=1e-11)


def test_the_fused_linearisation_takes_the_rollouts_accelerations_only_while_they_hold(rng):
    """After a compiled rollout the fused linearisation reuses its accelerations
    (no second ABA); where xs or us were changed since, it computes them again:
    both equal derivatives_along at the trajectory as it is."""
    arm = models.load_arm("panda")
    dyn = arm.discretize(0.01)
    N = 5
    traj = dyn.trajectory(N, (arm.ee_frame,), gravity=True)
    x0 = np.r_[arm.reference_q + 0.2 * rng.standard_normal(arm.nq), rng.standard_normal(arm.nv)]
    us = 0.2 * arm.torque_limits * rng.uniform(-1, 1, (N, arm.nu))
    assert dyn.rollout_policy(x0, us, np.tile(x0, (N + 1, 1)), np.zeros((N, arm.nu, dyn.nx)), dyn.u_lower,
                              dyn.u_upper, traj)
    assert traj.scratch.rolled[0]
    np.testing.assert_allclose(traj.scratch.qdd, [arm.forward_dynamics(x[:7], x[7:], u) for x, u in
                                                  zip(traj.xs[:N], traj.us)], rtol=1e-10, atol=1e-10)
    for change in (None, "xs", "us"):
        if change == "xs":
            traj.xs[2, 3] += 0.1
        if change == "us":
            traj.us[1, 0] += 1.0
        dyn.linearize(traj)
        fxs, fus = dyn.derivatives_along(traj.xs, traj.us)
        np.testing.assert_allclose(traj.fxs, fxs, rtol=1e-11, atol=1e-12, err_msg=str(change))
        np.testing.assert_allclose(traj.fus, fus, rtol=1e-11, atol=1e-12, err_msg=str(change))


@pytest.mark.parametrize("name", ["ur5", "kinova", "acrobot", "talos_arm"])
def test_the_one_call_linearisation_equals_the_three_calls_to_the_bit(rng, name):
    """On a rolled-out trajectory ``linearize`` takes one compiled call
    (``sie_linearize_along``: the derivatives at the rollout's accelerations, the
    step's Jacobians and the frames' from the same joint placements); with the
    rollout's record dropped, three (``aba_derivatives_along``,
    ``sie_jacobians_along``, ``frames_along``).  The same numbers, to the bit, for
    frames on a link and on the universe (a zero Jacobian), with damping and
    underactuation (acrobot, talos_arm)."""
    arm = models.load_arm(name)
    dyn = arm.discretize(0.001)
    N = 7
    frames = (arm.ee_frame, arm.model.frames[0].name)
    traj = dyn.trajectory(N, frames)
    x0 = np.r_[arm.reference_q + 0.3 * rng.standard_normal(arm.nq), rng.standard_normal(arm.nv)]
    us = 0.2 * arm.torque_limits * rng.uniform(-1, 1, (N, arm.nu))
    assert dyn.rollout_policy(x0, us, np.tile(x0, (N + 1, 1)), np.zeros((N, arm.nu, dyn.nx)), dyn.u_lower,
                              dyn.u_upper, traj)
    dyn.linearize(traj)
    one = traj.fxs.copy(), traj.fus.copy(), traj.J.copy()
    traj.scratch.rolled[0] = False
    dyn.linearize(traj)
    for what, a, b in zip(("fxs", "fus", "J"), one, (traj.fxs, traj.fus, traj.J)):
        np.testing.assert_array_equal(a, b, err_msg=what)
    assert np.all(one[2][1] == 0.0) and np.abs(one[2][0]).max() > 0.1
    fxs, fus = dyn.derivatives_along(traj.xs, traj.us)
    np.testing.assert_allclose(one[0], fxs, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(one[1], fus, rtol=1e-11, atol=1e-12)
