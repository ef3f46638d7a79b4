"""World positions of every frame and body of an arm, against Pinocchio's own algorithms."""

import numpy as np
import pinocchio as pin
import pytest

from armstack import models
from armstack.models.errors import ShapeError

ARM_NAMES = models.registered_names()


def _random_q(arm, rng):
    return arm.reference_q + 0.3 * rng.standard_normal(arm.nq)


@pytest.mark.parametrize("name", ARM_NAMES)
def test_every_frame_in_one_pass_equals_one_frame_at_a_time(arms, rng, name):
    arm = arms[name]
    q = _random_q(arm, rng)
    p_WF = arm.frame_position(q, arm.frame_names)
    assert p_WF.shape == (len(arm.frame_names), 3), f"{name}: shape {p_WF.shape}"
    expected = np.array([arm.frame_position(q, f) for f in arm.frame_names])
    np.testing.assert_allclose(p_WF, expected, rtol=0, atol=1e-12, err_msg=f"{name} at q={q.round(3).tolist()}")
    np.testing.assert_array_equal(arm.frame_position(q), arm.frame_position(q, arm.ee_frame))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_several_frames_in_one_pass_equal_one_frame_at_a_time(arms, rng, name):
    arm = arms[name]
    q = _random_q(arm, rng)
    frames = arm.frame_names[1::3]
    P, J = arm.frame_position(q, frames, jacobian=True)
    assert P.shape == (len(frames), 3) and J.shape == (len(frames), 3, arm.nv)
    np.testing.assert_array_equal(arm.frame_position(q, frames), P)
    P6, J6, R = arm.frame_position(q, frames, jacobian=True, rotation=True)
    assert J6.shape == (len(frames), 6, arm.nv) and R.shape == (len(frames), 3, 3)
    np.testing.assert_array_equal(P6, P)
    np.testing.assert_array_equal(J6[:, :3], J)
    _, R0 = arm.frame_position(q, frames, rotation=True)
    np.testing.assert_allclose(R0, R, atol=1e-14)
    for i, f in enumerate(frames):
        p, j = arm.frame_position(q, f, jacobian=True)
        np.testing.assert_allclose(P[i], p, atol=1e-12, err_msg=f"{name} {f}")
        np.testing.assert_allclose(J[i], j, atol=1e-12, err_msg=f"{name} {f}")
        p6, j6, r = arm.frame_position(q, f, jacobian=True, rotation=True)
        np.testing.assert_allclose(p6, p, atol=1e-12, err_msg=f"{name} {f}")
        np.testing.assert_allclose(j6, J6[i], atol=1e-12, err_msg=f"{name} {f}")
        np.testing.assert_allclose(r, R[i], atol=1e-12, err_msg=f"{name} {f}")
        np.testing.assert_array_equal(arm.frame_position(q, f, rotation=True)[1], R0[i])
    # The Jacobian is the derivative of the positions (central differences).
    h, i = 1e-6, len(frames) - 1
    fd = np.stack([(arm.frame_position(q + h * e, frames)[i] - arm.frame_position(q - h * e, frames)[i])
                   / (2 * h) for e in np.eye(arm.nv)], axis=1)
    np.testing.assert_allclose(J[i], fd, atol=1e-7)
    with pytest.raises(models.UnknownNameError, match="no_such_frame"):
        arm.frame_position(q, ["no_such_frame"])


@pytest.mark.parametrize("name", ARM_NAMES + ["acrobot"])
def test_frames_along_a_trajectory_equal_pinocchio_knot_by_knot(arms, rng, name):
    """The compiled kernel (positions and translational Jacobians of many
    frames at many knots) against Pinocchio's frame Jacobians."""
    arm = arms[name] if name in arms else models.load_arm(name)
    qs = arm.reference_q + 0.4 * rng.standard_normal((5, arm.nq))
    frames = arm.frame_names[1:]
    P, J = arm.frames_along(qs, frames, jacobian=True)
    assert P.shape == (5, len(frames), 3) and J.shape == (5, len(frames), 3, arm.nv)
    for k, q in enumerate(qs):
        for j, f in enumerate(frames):
            p, jac = arm.frame_position(q, f, jacobian=True)
            np.testing.assert_allclose(P[k, j], p, atol=1e-12, err_msg=f"{name} {f} knot {k}")
            np.testing.assert_allclose(J[k, j], jac, atol=1e-12, err_msg=f"{name} {f} knot {k}")
    np.testing.assert_array_equal(arm.frames_along(qs, frames), P)


def test_frames_along_refuses_bad_postures(arms):
    arm = arms["ur5"]
    with pytest.raises(ShapeError, match=r"qs: expected shape \(K, 6\)"):
        arm.frames_along(np.zeros((3, 5)), ["tool0"])
    with pytest.raises(models.NonFiniteError, match="nan"):
        arm.frames_along(np.full((2, 6), np.nan), ["tool0"])


@pytest.mark.parametrize("name", ARM_NAMES)
def test_body_origins_and_coms_match_pinocchio(arms, rng, name):
    arm = arms[name]
    model, data = arm.model, arm.model.createData()
    q = _random_q(arm, rng)
    p_WJ, p_WC = arm.body_origins_and_coms(q)
    assert p_WJ.shape == p_WC.shape == (arm.nv, 3), f"{name}: shapes {p_WJ.shape}, {p_WC.shape}"
    pin.forwardKinematics(model, data, q)
    for i in range(1, model.njoints):
        at = f"{name}, joint {model.names[i]!r}, q={q.round(3).tolist()}"
        np.testing.assert_allclose(p_WJ[i - 1], data.oMi[i].translation, atol=1e-12, err_msg=at)
        np.testing.assert_allclose(p_WC[i - 1], data.oMi[i].act(model.inertias[i].lever), atol=1e-12, err_msg=at)
    # The mass-weighted mean of the bodies' centres of mass is the centre of mass
    # of everything that moves, Pinocchio's centerOfMass (which leaves out the
    # links welded to the world).
    masses = np.array([model.inertias[i].mass for i in range(1, model.njoints)])
    np.testing.assert_allclose(masses @ p_WC / masses.sum(), pin.centerOfMass(model, data, q), atol=1e-12,
                               err_msg=f"{name}: centre of mass at q={q.round(3).tolist()}")


def test_positions_do_not_alias_pinocchio_data(arms, rng):
    arm = arms["ur5"]
    q1, q2 = _random_q(arm, rng), _random_q(arm, rng)
    first = [arm.frame_position(q1, arm.frame_names), *arm.body_origins_and_coms(q1)]
    kept = [a.copy() for a in first]
    arm.frame_position(q2, arm.frame_names)
    arm.body_origins_and_coms(q2)
    for a, k in zip(first, kept):
        np.testing.assert_array_equal(a, k)


def test_positions_check_q(arms):
    arm = arms["ur5"]
    for method in (lambda q: arm.frame_position(q, arm.frame_names), arm.body_origins_and_coms):
        with pytest.raises(ShapeError, match=r"q: expected \(6,\)"):
            method(np.zeros(5))
