"""``SphereClearance(between_knots=dt)``: rows that keep the chord a point
travels over a step clear of the sphere, sqrt(rho² + (dt/2)² |pdot|²) <=
|p - c|.  Their values against finite-difference point velocities, their
derivatives in q and v against central differences, the compiled point
velocities and their q-derivatives against Pinocchio's
(``getFrameVelocityDerivatives``), bad input refused, and what they are for:
an MPC whose tool passes a sphere at ~4 m/s cuts between knots without
them, and keeps its margin on the plant with them."""

import numpy as np
import pinocchio as pin
import pytest
from finite_differences import central_jacobian

from armstack import models
from armstack.models.errors import ParameterError
from armstack.stack import MPC, ArmPoint, ConstraintSet, FrameTarget, HalfSpace, Sphere, SphereClearance

CENTER, RADIUS, MARGIN = (0.4, 0.2, 0.3), 0.05, 0.02


def _set(arm, points, dt=0.01):
    return ConstraintSet(arm, [SphereClearance([Sphere(CENTER, RADIUS)], points=points, margin=MARGIN,
                                               between_knots=dt)])


POINTS = {"ur5": ("tool0", ArmPoint("wrist_2_link", offset=(0.01, 0.02, 0.0)),
                  ArmPoint("shoulder_link", toward="elbow_joint", s=0.4, offset=(0.0, 0.05, 0.01))),
          "panda": ("panda_hand", ArmPoint("panda_link5", offset=(0.02, 0.0, 0.03)))}


@pytest.mark.parametrize("name", sorted(POINTS))
def test_rows_are_the_chord_condition_with_exact_derivatives(arms, rng, name):
    arm = arms[name]
    pts = POINTS[name]
    cs = _set(arm, pts)
    n, npt = arm.nq, len(pts)
    assert cs.m == 2 * npt and all(s.endswith("between knots") for s in cs.names[npt:])
    assert cs.pattern[npt:].all() and not cs.pattern[:npt, n:].any()
    xs = np.c_[arm.reference_q + 0.3 * rng.standard_normal((4, n)), 2.0 * rng.standard_normal((4, n))]
    g, G = cs.linearize(xs)
    for k, x in enumerate(xs):
        np.testing.assert_allclose(G[k], central_jacobian(lambda x_: cs.evaluate(x_)[0], x), rtol=1e-6, atol=1e-7)
        h = 1e-7
        P = cs.point_positions(x[:n])
        Pd = (cs.point_positions(x[:n] + h * x[n:]) - cs.point_positions(x[:n] - h * x[n:])) / (2 * h)
        rho = RADIUS + MARGIN
        expected = np.sqrt(rho**2 + 0.005**2 * np.sum(Pd**2, axis=1)) - np.linalg.norm(P - CENTER, axis=1)
        np.testing.assert_allclose(g[k, npt:], expected, atol=1e-9)
        np.testing.assert_allclose(g[k, :npt], rho - np.linalg.norm(P - CENTER, axis=1), atol=1e-12)
    # at rest the chord row is the knot row
    rest = np.c_[xs[:, :n], np.zeros((4, n))]
    np.testing.assert_allclose(cs.evaluate(rest)[:, npt:], cs.evaluate(rest)[:, :npt], atol=1e-15)
    # the reported clearance is the knots' distance
    np.testing.assert_allclose(cs.clearance(xs), MARGIN - g[:, :npt].max(axis=1), atol=1e-12)


@pytest.mark.parametrize("name", [n for n in models.registered_names()])
def test_compiled_point_velocities_match_pinocchio(arms, rng, name):
    arm = arms[name]
    if arm.compiled.rigid_body is None or arm.nq != arm.nv:
        pytest.skip(f"{name}: a joint the compiled kinematics do not take")
    fid = arm.frame_id(arm.ee_frame)
    plan = arm.compiled.plan((fid,))
    q = arm.reference_q + 0.3 * rng.standard_normal(arm.nq)
    v = rng.standard_normal(arm.nv)
    P, J, Pd, dPd = arm.compiled.point_velocities_along(q[None].copy(), v[None].copy(), plan)
    m, d = arm.model, arm.model.createData()
    pin.computeForwardKinematicsDerivatives(m, d, q, v, np.zeros(arm.nv))
    pin.updateFramePlacements(m, d)
    dv_dq, _ = pin.getFrameVelocityDerivatives(m, d, fid, pin.LOCAL)
    R, vL = d.oMf[fid].rotation, pin.getFrameVelocity(m, d, fid, pin.LOCAL).linear
    J6 = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
    np.testing.assert_allclose(P[0, 0], d.oMf[fid].translation, atol=1e-12)
    np.testing.assert_allclose(J[0, 0], J6[:3], atol=1e-12)
    np.testing.assert_allclose(Pd[0, 0], R @ vL, atol=1e-12)
    # d(R vL)/dq = R dvL/dq - [R vL]x J_w
    np.testing.assert_allclose(dPd[0, 0], R @ dv_dq[:3] - pin.skew(R @ vL) @ J6[3:], atol=1e-10)


@pytest.mark.parametrize("bad", [-0.01, 1.5, float("nan"), float("inf"), "x"])
def test_a_bad_step_is_refused_naming_it(arms, bad):
    with pytest.raises((ParameterError, TypeError), match="between_knots"):
        _set(arms["ur5"], ("tool0",), dt=bad)


def _closed_loop(arm, between_knots: float) -> tuple[float, float]:
    """The CSQP benchmark's scene (scripts/bench_csqp.py defaults): the LTV-QP
    MPC on the constant-acceleration model, 2 s on a 1 ms semi-implicit Euler
    Pinocchio plant; (min sphere clearance, min plane margin) on the plant (m)."""
    dt, n = 0.01, arm.nq
    q0 = arm.reference_q.copy()
    p0 = arm.frame_position(q0)
    goal = p0 + np.array([-0.05, 0.30, -0.05])
    center = p0 + 0.5 * (goal - p0) + np.array([0.01, 0.0, 0.0])
    plane = goal[2] - 0.03
    cs = ConstraintSet(arm, [
        HalfSpace((0.0, 0.0, -1.0), -(plane + MARGIN), points=("tool0",)),
        SphereClearance([Sphere(tuple(center), RADIUS)], points=("tool0",), margin=MARGIN, between_knots=between_knots),
    ])
    x0 = np.r_[q0, np.zeros(n)]
    _, u_ref = arm.equilibrium(q0)
    Q = np.diag([1e-2] * n + [1.0] * n)
    mpc = MPC(arm.discretize(dt, "constant_acceleration"), N=20, Q=Q, R=1e-3 * np.eye(n), P=Q, x_goal=x0,
              u_goal=u_ref, mode="ltv", linearize_about="previous", constraints=cs,
              task=FrameTarget("tool0", position=goal, terminal_weight=10.0))
    model, data = arm.model, arm.model.createData()
    fid = model.getFrameId("tool0")
    x, clear, above = x0, np.inf, np.inf
    for _ in range(200):
        u, info = mpc.control(x)
        assert info.status == "solved", info.status
        for _ in range(10):
            x = x.copy()
            x[n:] += 0.001 * pin.aba(model, data, x[:n], x[n:], u)
            x[:n] += 0.001 * x[n:]
            pin.framesForwardKinematics(model, data, x[:n])
            p = data.oMf[fid].translation
            clear, above = min(clear, np.linalg.norm(p - center) - RADIUS), min(above, p[2] - plane)
    assert np.linalg.norm(p - goal) < 1e-3
    return clear, above


def test_an_mpc_keeps_its_margin_between_knots_only_with_the_chord_rows(arms):
    arm = arms["ur5"]
    knots_only = _closed_loop(arm, 0.0)
    chords = _closed_loop(arm, 0.01)
    assert knots_only[0] < MARGIN - 1.5e-3, knots_only  # the tool cuts the sphere between knots
    assert chords[0] >= MARGIN - 1e-3 and chords[1] >= MARGIN - 1e-3, chords
