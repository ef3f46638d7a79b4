"""Constraint rows of ``stack.constraints``: their linearisation against
finite differences, the URDF's velocity limits as the default, typed errors,
and the penalty cost terms of ``stack.costs`` built on them."""

import numpy as np
import pytest

from armstack import models
from armstack.models.errors import (LimitError, NonFiniteError, ParameterError, ShapeError, SpecError,
                                    UnknownNameError)
from armstack.stack.constraints import (ArmPoint, ConstraintSet, HalfSpace, Sphere, SphereClearance, VelocityBounds,
                                        arm_points)
from armstack.stack.costs import ConstraintPenalty, CostSum, Derivatives, Knots, TrackingCost


def _state(arm, rng, spread=0.4):
    return np.r_[arm.reference_q + spread * rng.uniform(-1, 1, arm.nq), rng.uniform(-1, 1, arm.nv)]


def _central_fd(f, x):
    """Central differences of f [m] at x [nx] (step sqrt(2 eps) max(1, |x|)), [m, nx]."""
    h = np.sqrt(2 * np.finfo(float).eps) * max(1.0, float(np.max(np.abs(x))))
    cols = []
    for i in range(len(x)):
        e = np.zeros(len(x))
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.array(cols).T


def test_linearised_clearance_equals_the_true_distance_to_first_order(ur5, rng):
    sphere = Sphere(ur5.frame_position(ur5.reference_q + [0.6, 0, 0, 0, 0, 0]), 0.08)
    cs = ConstraintSet(ur5, [SphereClearance([sphere], margin=0.05)])
    for _ in range(5):
        x = _state(ur5, rng)
        g, G = cs.linearize(x)
        fd = _central_fd(lambda y: cs.evaluate(y)[0], x)
        tol = (np.sqrt(2 * np.finfo(float).eps)) ** (2 / 3)
        assert np.allclose(G[0], fd, atol=tol), f"clearance Jacobian at x = {x} differs from finite differences"
        # first order: the error of the linear model shrinks as |dx|^2
        d = rng.standard_normal(ur5.nq + ur5.nv)
        errs = [np.abs(cs.evaluate(x + eps * d)[0] - g[0] - eps * G[0] @ d).max() for eps in (1e-2, 1e-3)]
        assert errs[1] < 0.02 * errs[0] + 1e-12, f"linearisation error {errs} not second order"
    # signed distance: the margin subtracted back gives |p - c| - r
    q = ur5.reference_q
    p = cs.point_positions(q)
    true = np.min(np.linalg.norm(p - sphere.center, axis=1) - sphere.radius)
    assert cs.clearance(np.r_[q, np.zeros(6)])[0] == pytest.approx(true)


def test_half_space_rows_match_finite_differences_with_an_offset_point(ur5, rng):
    points = (ur5.ee_frame, ArmPoint("wrist_3_joint", offset=(0.05, -0.02, 0.1)),
              ArmPoint("elbow_joint", toward="wrist_1_joint", s=0.5))
    cs = ConstraintSet(ur5, [HalfSpace((0.3, 0.0, -1.0), -0.05, points=points)])
    assert cs.m == 3 and cs.needs_rotation
    for _ in range(5):
        x = _state(ur5, rng)
        G, h = cs.rows(x)
        fd = _central_fd(lambda y: cs.evaluate(y)[0], x)
        assert np.allclose(G[0], fd, atol=1e-6), f"half-space rows at x = {x}"
        assert np.allclose(h[0], -cs.evaluate(x)[0])
        assert not G[0][:, ur5.nq:].any(), "half-space rows depend on q only"
    # the value is the signed distance n'p - d of the unit normal
    n = np.array([0.3, 0.0, -1.0]) / np.linalg.norm([0.3, 0.0, -1.0])
    q = ur5.reference_q
    g = cs.evaluate(np.r_[q, np.zeros(6)])[0, 0]
    assert g == pytest.approx(n @ ur5.frame_position(q) + 0.05 / np.linalg.norm([0.3, 0.0, -1.0]))


def test_precomputed_frames_give_the_same_rows(ur5, rng):
    cs = ConstraintSet(ur5, [VelocityBounds(), HalfSpace((0, 0, -1), 0.0),
                             SphereClearance([((0.4, 0.3, 0.3), 0.1)])])
    assert not cs.needs_rotation
    xs = np.array([_state(ur5, rng) for _ in range(4)])
    Pf = np.array([[ur5.frame_position(x[:6], f) for f in cs.frames] for x in xs])
    Jf = np.array([[ur5.frame_position(x[:6], f, jacobian=True)[1] for f in cs.frames] for x in xs])
    g, G = cs.linearize(xs)
    g2, G2 = cs.linearize(xs, Pf, Jf)
    assert np.allclose(g, g2, atol=1e-12) and np.allclose(G, G2, atol=1e-12)
    assert np.allclose(cs.evaluate(xs, Pf), g, atol=1e-12)


def _reference_rows(cs, xs, frame_p=None, frame_J=None, jacobians=True):
    """(g [K, m], G [K, m, nx] or None) of ``cs`` at xs [K, nx] in plain numpy:
    the frames frame by frame from Pinocchio (or ``frame_p``/``frame_J``), the
    points p = A p_frames (+ R offset), then each kind of row."""
    arm, nq, K = cs.arm, cs.nq, len(xs)
    g = np.empty((K, cs.m))
    G = np.zeros((K, cs.m, cs.nx)) if jacobians else None
    r, i, sgn = cs._vel_rows, cs._vel_joint, cs._vel_sign
    g[:, r] = sgn * xs[:, nq + i] - cs._vel_limit
    if jacobians:
        G[:, r, nq + i] = sgn
    if not (len(cs._hs_rows) or len(cs._cl_rows)):
        return g, G
    if cs.needs_rotation:
        Pf, Jf, Ro, JRo = cs._frame_kinematics(xs, jacobians)
    elif frame_p is not None and (frame_J is not None or not jacobians):
        Pf, Jf, Ro, JRo = np.asarray(frame_p), frame_J, 0.0, 0.0
    else:
        kin = [[arm.frame_position(x[:nq], f, jacobian=True) for f in cs.frames] for x in xs]
        Pf = np.array([[p for p, _ in row] for row in kin])
        Jf, Ro, JRo = np.array([[J for _, J in row] for row in kin]), 0.0, 0.0
    P = np.matmul(cs._A, Pf) + Ro
    if jacobians:
        JP = np.matmul(cs._A, Jf.reshape(K, Jf.shape[1], -1)).reshape(K, -1, 3, cs.nv) + JRo
    r, j = cs._hs_rows, cs._hs_point
    g[:, r] = np.einsum("ri,kri->kr", cs._hs_normal, P[:, j]) - cs._hs_d
    if jacobians:
        G[:, r, :nq] = np.einsum("ri,krij->krj", cs._hs_normal, JP[:, j])
    r, j = cs._cl_rows, cs._cl_point
    diff = P[:, j] - cs._cl_center
    dist = np.linalg.norm(diff, axis=2)
    g[:, r] = cs._cl_reach - dist
    if jacobians:
        unit = np.where(dist[..., None] > 0, diff / np.where(dist > 0, dist, 1.0)[..., None], [0.0, 0.0, 1.0])
        G[:, r, :nq] = -np.matmul(unit[:, :, None, :], JP[:, j])[:, :, 0, :]
    return g, G


def _scene(arm, offset: bool):
    """Velocity bounds, a half-space on two or three points, two spheres beside
    the arm's default points (with an offset point on the last joint's frame:
    the rows that need the frames' rotations)."""
    joints = arm.joint_names
    points = [arm.ee_frame, ArmPoint(joints[1], toward=joints[2], s=0.5)]
    if offset:
        points.append(ArmPoint(joints[-1], offset=(0.05, -0.02, 0.1)))
    q = arm.reference_q
    spheres = [Sphere(arm.frame_position(q + 0.3), 0.08), (arm.frame_position(q - 0.2, joints[3]) + 0.05, 0.05)]
    return ConstraintSet(arm, [VelocityBounds(fraction=0.5), HalfSpace((0.2, 0.0, -1.0), -0.1, points=points),
                               SphereClearance(spheres, points=tuple(arm_points(arm)) + tuple(points[1:]),
                                               margin=0.03)])


@pytest.mark.parametrize("robot", ["ur5", "panda"])
@pytest.mark.parametrize("offset", [False, True])
def test_compiled_rows_equal_the_numpy_reference(robot, offset, rng):
    arm = models.load_arm(robot)
    cs = _scene(arm, offset)
    assert cs.needs_rotation == offset and cs.m > 2 * arm.nv
    for K in (1, 7):
        xs = np.array([_state(arm, rng, spread=0.8) for _ in range(K)])
        g, G = cs.linearize(xs)
        g_ref, G_ref = _reference_rows(cs, xs)
        assert np.abs(g - g_ref).max() <= 1e-12 and np.abs(G - G_ref).max() <= 1e-12, f"{robot}, K = {K}"
        assert np.abs(cs.evaluate(xs) - g_ref).max() <= 1e-12
        assert not G[:, ~cs.pattern].any(), "G is zero off its pattern"
    # one state [nx] gives one knot
    g1, G1 = cs.linearize(xs[0])
    assert g1.shape == (1, cs.m) and np.array_equal(g1[0], g[0]) and np.array_equal(G1[0], G[0])


def test_compiled_rows_from_given_frames_and_at_a_sphere_centre(rng):
    """Frames passed in (a non-contiguous view too) give the reference's rows;
    a point exactly at a sphere's centre takes the +z direction."""
    for robot in ("ur5", "panda"):
        arm = models.load_arm(robot)
        probe = _scene(arm, offset=False)
        xs = np.array([_state(arm, rng, spread=0.8) for _ in range(5)])
        Pf, Jf = arm.frames_along(xs[:, : arm.nq], probe.frames, jacobian=True)
        at = probe.frames.index(arm.ee_frame)
        centre = Pf[2, at]  # the end effector's origin at knot 2, bit for bit
        cs = ConstraintSet(arm, list(probe.descriptions)
                           + [SphereClearance([(centre, 0.02)], points=(arm.ee_frame,), margin=0.01, name="at")])
        assert cs.frames == probe.frames
        Pf_view = np.ascontiguousarray(Pf.transpose(1, 0, 2)).transpose(1, 0, 2)  # same values, other strides
        assert not Pf_view.flags.c_contiguous
        g, G = cs.linearize(xs, Pf_view, Jf)
        g_ref, G_ref = _reference_rows(cs, xs, Pf, Jf)
        assert np.abs(g - g_ref).max() <= 1e-12 and np.abs(G - G_ref).max() <= 1e-12, robot
        assert np.abs(cs.evaluate(xs, Pf_view) - g_ref).max() <= 1e-12
        assert np.abs(cs.linearize(xs)[1] - G_ref).max() <= 1e-12, "own kinematics = the given frames"
        row = cs.names.index(f"at: {arm.ee_frame} / sphere 0")
        assert g[2, row] == 0.03  # r + margin - 0
        assert np.array_equal(G[2, row, : arm.nq], -Jf[2, at, 2]) and not G[2, row, arm.nq:].any()
        with pytest.raises(ShapeError, match="frame_J"):
            cs.linearize(xs, Pf, Jf[:, :, :2])
        with pytest.raises(ShapeError, match="frame_p"):
            cs.evaluate(xs, Pf[:4])


def test_velocity_rows_alone(ur5, rng):
    cs = ConstraintSet(ur5, [VelocityBounds(limits=[1.0, 2.0, np.inf, 1.5, 3.0, 0.5])])
    xs = np.array([_state(ur5, rng) for _ in range(3)])
    g, G = cs.linearize(xs)
    g_ref, G_ref = _reference_rows(cs, xs)
    assert cs.m == 10 and np.array_equal(g, g_ref) and np.array_equal(G, G_ref)


def test_velocity_bounds_default_to_the_urdf_limits(ur5):
    cs = ConstraintSet(ur5, [VelocityBounds()])
    assert cs.m == 2 * ur5.nv
    limits = ur5.velocity_limits
    assert np.allclose(limits, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])  # ur5_robot.urdf <limit velocity=...>
    v = np.linspace(-4, 4, ur5.nv)
    g = cs.evaluate(np.r_[ur5.reference_q, v])[0]
    assert np.allclose(g[0::2], v - limits) and np.allclose(g[1::2], -v - limits)
    half = ConstraintSet(ur5, [VelocityBounds(fraction=0.5)])
    assert np.allclose(half.evaluate(np.r_[ur5.reference_q, v])[0][0::2], v - 0.5 * limits)
    assert np.all(cs.pattern[:, : ur5.nq] == 0) and cs.pattern[:, ur5.nq:].sum() == cs.m


def test_joints_without_a_velocity_limit_get_no_rows(double_pendulum):
    pendulum = double_pendulum
    assert not np.isfinite(pendulum.velocity_limits).any()
    assert ConstraintSet(pendulum, [VelocityBounds()]).m == 0
    assert ConstraintSet(pendulum, [VelocityBounds(limits=(5.0, np.inf))]).m == 2


def test_default_points_lie_on_the_links(ur5):
    points = arm_points(ur5)
    assert len(points) == 3 * 6  # six segments of UR5 longer than 1 cm, 3 points each
    cs = ConstraintSet(ur5, [SphereClearance([((0, 0, -5), 0.1)])])
    P = cs.point_positions(ur5.reference_q)
    assert np.allclose(P[-1], ur5.frame_position(ur5.reference_q))  # s = 1 on the last segment: the ee


@pytest.mark.parametrize("make, error, match", [
    (lambda a: [HalfSpace((0, 0, 1), 0.0, points=("no_such_frame",))], UnknownNameError, "no_such_frame"),
    (lambda a: [HalfSpace((0, 1), 0.0)], ShapeError, r"normal: expected \(3,\)"),
    (lambda a: [HalfSpace((0, 0, 0), 0.0)], SpecError, "non-zero"),
    (lambda a: [HalfSpace((0, 0, 1), float("nan"))], ParameterError, "nan"),
    (lambda a: [SphereClearance([((0, np.nan, 0), 0.1)])], NonFiniteError, "center"),
    (lambda a: [SphereClearance([((0, 0, 0), -0.1)])], ParameterError, "radius.*-0.1"),
    (lambda a: [SphereClearance([])], SpecError, "at least one Sphere"),
    (lambda a: [SphereClearance([((0, 0, 0), 0.1)], margin=-1)], ParameterError, "margin"),
    (lambda a: [VelocityBounds(limits=(1, 1, -1, 1, 1, 1))], LimitError, r"limits\[2\].*-1"),
    (lambda a: [VelocityBounds(limits=(1, 1))], ShapeError, r"expected \(6,\)"),
    (lambda a: [VelocityBounds(fraction=1.5)], ParameterError, "fraction"),
    (lambda a: [HalfSpace((0, 0, 1), 0.0, points=(ArmPoint("tool0", toward="elbow_joint", s=2.0),))],
     ParameterError, "s: expected a fraction"),
    (lambda a: ["table"], TypeError, "'table'"),
])
def test_bad_descriptions_raise_typed_errors_naming_the_value(ur5, make, error, match):
    with pytest.raises(error, match=match):
        ConstraintSet(ur5, make(ur5))


def test_bad_states_raise(ur5):
    cs = ConstraintSet(ur5, [VelocityBounds()])
    with pytest.raises(ShapeError, match=r"xs: expected \(K, 12\)"):
        cs.evaluate(np.zeros((3, 5)))
    with pytest.raises(NonFiniteError, match="knot 1"):
        cs.evaluate(np.vstack((np.zeros(12), np.full(12, np.nan))))


# ------------------------------------------------------------------ penalty costs
def _fd_cost(cost, xs, us, nx):
    """Central differences of the summed running cost with respect to each x_k."""
    h = 1e-6
    lx = np.zeros((len(us), nx))
    for k in range(len(us)):
        for i in range(nx):
            xp, xm = xs.copy(), xs.copy()
            xp[k, i] += h
            xm[k, i] -= h
            lx[k, i] = (cost.values(xp, us).sum() - cost.values(xm, us).sum()) / (2 * h)
    return lx


def test_constraint_penalty_gradient_matches_finite_differences(ur5, rng):
    cs = ConstraintSet(ur5, [VelocityBounds(limits=np.full(6, 0.5)), HalfSpace((0, 0, -1), -0.3),
                             SphereClearance([(ur5.frame_position(ur5.reference_q), 0.1)])])
    N, nx, nu = 3, 12, 6
    xs = np.array([_state(ur5, rng, 0.05) for _ in range(N + 1)])
    us = rng.standard_normal((N, nu))
    cost = CostSum([ConstraintPenalty(cs, np.full(cs.m, 10.0))], scale=0.5)
    g = cs.evaluate(xs[:N])
    assert (g > 0).any() and (g < 0).any(), "the test needs active and inactive rows"
    d = cost.derivatives(xs, us, nx, nu)
    assert np.allclose(d.lx, _fd_cost(cost, xs, us, nx), atol=1e-5)
    # Gauss-Newton Hessian: G' W_active G, symmetric PSD
    assert np.allclose(d.lxx, d.lxx.transpose(0, 2, 1))
    assert np.all(np.linalg.eigvalsh(d.lxx) > -1e-9)
    # reading the frames from knot quantities gives the same derivatives
    term = cost.terms[0]
    knots = Knots(xs[:N], us, {f: np.array([ur5.frame_position(x[:6], f) for x in xs[:N]]) for f in term.frames},
                  {f: np.array([ur5.frame_position(x[:6], f, jacobian=True)[1] for x in xs[:N]]) for f in term.frames})
    d2 = Derivatives.zeros(N, nx, nu)
    cost.add_derivatives_at(d2, knots)
    assert np.allclose(d2.lx, d.lx, atol=1e-10) and np.allclose(d2.lxx, d.lxx, atol=1e-10)
    assert np.allclose(cost.values_at(knots), cost.values(xs, us))


def test_tracking_cost_is_the_quadratic_form(rng):
    nx, N = 4, 5
    A = rng.standard_normal((nx, nx))
    W = A @ A.T
    refs = rng.standard_normal((N, nx))
    xs = rng.standard_normal((N + 1, nx))
    us = rng.standard_normal((N, 2))
    cost = CostSum([TrackingCost(W, refs)], scale=0.1)
    r = xs[:N] - refs
    assert np.allclose(cost.values(xs, us), 0.05 * np.einsum("ki,ij,kj->k", r, W, r))
    d = cost.derivatives(xs, us, nx, 2)
    assert np.allclose(d.lx, 0.1 * r @ W) and np.allclose(d.lxx, 0.1 * W)
    with pytest.raises(ShapeError, match="refs"):
        TrackingCost(W, np.zeros((N, 3)))


@pytest.mark.parametrize("extreme, unit", [((1e308, 1e308, 0.0), (1.0, 1.0, 0.0)), ((1e-200, 0.0, 0.0), (1.0, 0.0, 0.0)),
                                           ((0.0, -3e-320, 0.0), (0.0, -1.0, 0.0))])
def test_half_space_normals_at_the_ends_of_the_float_range_are_normalised(ur5, rng, extreme, unit):
    """n and d are scaled by the largest entry of n before the norm: (1e308, 1e308, 0) does not
    overflow into 0 <= 0, and (1e-200, 0, 0) is a normal, not zero."""
    x = _state(ur5, rng)
    ref = ConstraintSet(ur5, [HalfSpace(unit, 0.0)]).evaluate(x)
    got = ConstraintSet(ur5, [HalfSpace(extreme, 0.0)]).evaluate(x)
    assert np.all(np.isfinite(got)) and np.allclose(got, ref, rtol=1e-12, atol=1e-12), \
        f"HalfSpace({extreme}, 0) evaluates to {got}, expected {ref} as for HalfSpace({unit}, 0)"


def test_half_space_whose_distance_overflows_is_refused(ur5):
    with pytest.raises(SpecError, match=r"no finite normalised form"):
        ConstraintSet(ur5, [HalfSpace((1e-300, 0, 0), 1e300)])
