"""The receding-horizon cost terms: the frame orientation cost and the
augmented-Lagrangian constraint term against finite differences, and their
compiled evaluation (``stack.cost_packing``, ``stack._cost_kernels``) equal to
the terms' own, values and derivatives."""

import numpy as np
import pytest

from armstack.stack.constraints import ConstraintSet, HalfSpace, Sphere, SphereClearance, VelocityBounds
from armstack.stack.costs import (ConstraintPenalty, CostSum, Derivatives, FrameRotationCost, FrameTranslationCost,
                                  Knots, TrackingCost)
from armstack.stack.ilqr import make_workspace
from armstack.stack.problem import Problem


@pytest.fixture(scope="module")
def ur5(ur5_regulation):
    return ur5_regulation["arm"]


def _constraints(arm):
    q0 = arm.reference_q
    sphere = Sphere(arm.frame_position(q0 + np.array([0.3, 0, 0, 0, 0, 0])), 0.08)
    return ConstraintSet(arm, [VelocityBounds(fraction=0.3), HalfSpace((0, 0, -1), -0.3), SphereClearance([sphere])])


def _fd_gradient(f, x, h=1e-6):
    g = np.zeros_like(x)
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = h
        g[i] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def _states(arm, rng, n):
    return np.array([np.r_[arm.reference_q + rng.normal(0, 0.4, arm.nq), rng.normal(0, 1.0, arm.nv)]
                     for _ in range(n)])


def test_frame_rotation_cost_derivatives_match_finite_differences(ur5, rng):
    R = ur5.frame_position(ur5.reference_q + 0.3, rotation=True)[1]
    term = FrameRotationCost(ur5, ur5.ee_frame, R, weight=3.0, activation_weights=[1.0, 2.0, 0.5])
    xs = _states(ur5, rng, 4)
    d = Derivatives.zeros(4, 12, 6)
    term.add_derivatives(d, xs, None)
    for k, x in enumerate(xs):
        value = lambda z: float(term.values(z[None], None)[0])  # noqa: E731
        assert np.allclose(d.lx[k], _fd_gradient(value, x), rtol=1e-5, atol=1e-6)
        # the Gauss-Newton Hessian is J'WJ of the residual's Jacobian, itself checked by differences
        J = np.array([_fd_gradient(lambda z: term.residuals(z[None])[0][i], x) for i in range(3)])
        W = 3.0 * np.diag([1.0, 2.0, 0.5])
        assert np.allclose(d.lxx[k], J.T @ W @ J, rtol=1e-5, atol=1e-5)
    # zero at the target orientation
    x_at = np.r_[ur5.reference_q + 0.3, np.zeros(6)]
    assert term.values(x_at[None], None)[0] == pytest.approx(0.0, abs=1e-20)


def test_augmented_lagrangian_term_matches_finite_differences_and_the_hinge(ur5, rng):
    cs = _constraints(ur5)
    xs = _states(ur5, rng, 5)
    g = cs.evaluate(xs)
    assert (g > 0).any() and (g < 0).any(), "the states need active and inactive rows"
    mu = 1e3 * (1.0 + rng.uniform(size=cs.m))
    lam = rng.uniform(0, 100, (5, cs.m))
    term = ConstraintPenalty(cs, mu, lambdas=lam)
    d = Derivatives.zeros(5, 12, 6)
    term.add_derivatives(d, xs, None)
    for k, x in enumerate(xs):
        one = ConstraintPenalty(cs, mu, lambdas=lam[k:k + 1])
        value = lambda z: float(one.values(z[None], None)[0])  # noqa: E731
        assert np.allclose(d.lx[k], _fd_gradient(value, x, 1e-7), rtol=1e-4, atol=1e-3)
        c = np.maximum(mu * g[k] + lam[k], 0.0)
        assert value(x) == pytest.approx(0.5 * np.sum((c**2 - lam[k] ** 2) / mu))
    # lambda = 0 is the squared hinge
    hinge = ConstraintPenalty(cs, mu)
    zero = ConstraintPenalty(cs, mu, lambdas=np.zeros((5, cs.m)))
    assert np.allclose(hinge.values(xs, None), zero.values(xs, None))
    assert np.allclose(hinge.values(xs, None), 0.5 * (np.maximum(g, 0) ** 2 * mu).sum(axis=1))


def test_compiled_receding_horizon_terms_equal_the_terms(ur5, rng):
    """Tracking (full weights), a frame path, the AL constraint term and an orientation
    cost (the rest) through the solver's evaluation equal the terms' own."""
    N, dyn = 12, ur5.discretize(0.02)
    cs = _constraints(ur5)
    x0 = np.r_[ur5.reference_q, 0.5 * np.ones(6)]
    A = rng.normal(size=(12, 12))
    Q, R = A @ A.T, np.diag(rng.uniform(0.01, 0.1, 6))
    xref, uref = _states(ur5, rng, N + 1), rng.normal(0, 5, (N, 6))
    path = ur5.frame_position(ur5.reference_q) + rng.normal(0, 0.05, (N + 1, 3))
    lam = rng.uniform(0, 1e3, (N + 1, cs.m))
    mu = np.full(cs.m, 1e5)
    R_target = ur5.frame_position(ur5.reference_q + 0.2, rotation=True)[1]
    running = CostSum([TrackingCost(Q, xref[:N]), TrackingCost(R, uref, "control"),
                       FrameTranslationCost(ur5, ur5.ee_frame, path[:N], 50.0),
                       ConstraintPenalty(cs, mu, lambdas=lam[:N]), FrameRotationCost(ur5, ur5.ee_frame, R_target, 5.0)])
    terminal = CostSum([TrackingCost(3 * Q, xref[N:]), FrameTranslationCost(ur5, ur5.ee_frame, path[N:], 80.0),
                        ConstraintPenalty(cs, mu, lambdas=lam[N:])])
    problem = Problem(dyn, x0, N, running, terminal, dyn.u_lower, dyn.u_upper, np.zeros((N, 6)), arm=ur5)
    ev = make_workspace(problem)
    assert ev.packed is None and ev.split is not None
    assert [len(s.rest.terms) for s in ev.split] == [1, 0]  # only the orientation cost is not compiled
    us = np.clip(ur5.equilibrium(ur5.reference_q)[1] + rng.normal(0, 3, (N, 6)), dyn.u_lower, dyn.u_upper)
    J = ev.rollout(us, ev.trial.xs, np.zeros((N, 6, 12)), problem.u_lower, problem.u_upper, ev.cur)
    assert cs.evaluate(ev.cur.xs).max() > 0
    expected = (running.values_at(Knots.from_trajectory(ev.cur, False)).sum()
                + terminal.values_at(Knots.from_trajectory(ev.cur, True)).sum())
    assert J == pytest.approx(expected, rel=1e-12)
    ev.linearize(ev.cur)
    dr, dT = Derivatives.zeros(N, 12, 6), Derivatives.zeros(1, 12, 6)
    running.add_derivatives_at(dr, Knots.from_trajectory(ev.cur, False))
    terminal.add_derivatives_at(dT, Knots.from_trajectory(ev.cur, True))
    for field in ("lx", "lu", "lxx", "luu", "lux"):
        for a, b in ((ev.dr, dr), (ev.dT, dT)):
            x, y = getattr(a, field), getattr(b, field)
            assert np.allclose(x, y, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(y).max())), field
