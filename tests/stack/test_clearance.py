"""stack.clearance: signed-distance rows between the arm's collision geometry and
a scene in a ConstraintSet -- their Jacobians against finite differences, the
screened pairs' rows inactive and bounded, both QP backends keeping the
closed loop clear of an obstacle its straight path runs into (the same u as
each other), the nonlinear MPC too, and typed errors for bad descriptions."""

import numpy as np
import pytest

from armstack.models.errors import ParameterError, SpecError, UnknownNameError
from armstack.models.scene import Box, Scene, Sphere
from armstack.stack import MPC, Clearance, ConstraintSet, NonlinearMPC, VelocityBounds

from tests.conftest import _arm

MARGIN = 0.02  # m
DT, N = 0.02, 20


@pytest.fixture(scope="module")
def panda():
    return _arm("panda")


def _ball_scene(arm, radius=0.035):
    """Start at the reference posture, goal shoulder and elbow bent: a ball on
    the hand's straight path halfway."""
    q0 = arm.reference_q.copy()
    qg = q0.copy()
    qg[1] += 0.5
    qg[3] += 0.4
    centre = 0.5 * (arm.frame_position(q0) + arm.frame_position(qg)) + np.array([0.0, 0.0, -0.01])
    return q0, qg, Scene((Sphere(radius=radius, position=tuple(centre), name="ball"),
                          Box(size=(1.0, 1.0, 0.04), position=(0.4, 0.0, -0.05), name="table")))


def test_rows_match_finite_differences_and_screened_rows_are_inactive(panda, rng):
    q0, _, scene = _ball_scene(panda)
    c = Clearance(scene, margin=MARGIN, activation=0.15)
    cs = ConstraintSet(panda, [c, VelocityBounds()])
    nx = panda.nq + panda.nv
    xs = np.array([np.r_[q0 + 0.3 * rng.standard_normal(panda.nq), np.zeros(panda.nv)] for _ in range(6)])
    g, G = cs.linearize(xs)
    rows = cs.collision_rows
    assert len(rows) == cs.m - 2 * panda.nv and np.all(cs.pattern[rows, : panda.nq])
    phi = MARGIN - g[:, rows]
    # screened pairs (not measured): a zero gradient and a lower bound beyond
    # the activation distance; every pair within it is measured
    screened = np.all(G[:, rows] == 0.0, axis=2)
    assert screened.any() and (~screened).any()
    assert np.all(phi[screened] > c.activation)
    h = 1e-6
    for k in range(len(xs)):
        fd = np.zeros((cs.m, nx))
        for i in range(panda.nq):
            xp, xm = xs[k].copy(), xs[k].copy()
            xp[i] += h
            xm[i] -= h
            fd[:, i] = (cs.evaluate(xp)[0] - cs.evaluate(xm)[0]) / (2 * h)
        # pairs well inside the activation distance (their witness points move smoothly)
        inside = rows[phi[k] < c.activation - 1e-3]
        np.testing.assert_allclose(G[k, inside], fd[inside], atol=1e-6)
    # the clearance is the collision pairs' smallest distance, named by worst_pair
    name, dist = cs.worst_pair(g)
    assert name.startswith("collision: ") and dist == pytest.approx(phi.min(), abs=1e-12)
    np.testing.assert_allclose(cs.clearance(xs), phi.min(axis=1), atol=1e-12)


def _closed_loop(arm, mpc, q0, steps):
    dyn = mpc.dyn
    x = np.r_[q0, np.zeros(arm.nv)]
    xs, infos = [x], []
    for _ in range(steps):
        u, info = mpc.control(x)
        infos.append(info)
        x = dyn.step(x, u)
        xs.append(x)
    return np.array(xs), infos


def _mpc(arm, cs, qg, backend):
    x_g, u_g = arm.equilibrium(qg)
    Q = np.diag(np.r_[100.0 * np.ones(arm.nq), np.ones(arm.nv)])
    return MPC(arm.discretize(DT), N=N, Q=Q, R=0.01 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, mode="ltv",
               linearize_about="previous", constraints=cs, backend=backend)


def test_mpc_keeps_the_closed_loop_clear_of_the_ball_and_the_backends_agree(panda):
    q0, qg, scene = _ball_scene(panda)
    cs = ConstraintSet(panda, [Clearance(scene, margin=MARGIN)])
    assert cs.clearance(np.r_[q0, np.zeros(panda.nv)]).min() > MARGIN
    straight = np.array([np.r_[q0 + s * (qg - q0), np.zeros(panda.nv)] for s in np.linspace(0, 1, 51)])
    assert cs.clearance(straight).min() < 0.0  # the straight path runs into the ball
    mpc = _mpc(panda, cs, qg, "auto")
    assert mpc.backend == "dense"
    xs, infos = _closed_loop(panda, mpc, q0, 80)
    assert not any(i.fallback for i in infos)
    # linearised rows on a discrete model: within 2 mm of the margin throughout
    assert cs.clearance(xs).min() >= MARGIN - 2e-3
    assert np.abs(xs[-1, : panda.nq] - qg).max() < 0.05
    assert any(i.active_pairs for i in infos) and all(i.worst_pair for i in infos)
    closest = min(infos, key=lambda i: i.worst_pair_distance_m)
    assert "ball" in closest.worst_pair and closest.worst_pair_distance_m >= MARGIN - 2e-3
    # OSQP solves the same QPs: the same torques at the steps where rows are
    # active (its ADMM needs thousands of iterations on the fingers' nearly
    # parallel rows, so it is compared step by step, not run in closed loop)
    osqp = _mpc(panda, cs, qg, "osqp")
    active = [k for k, i in enumerate(infos) if i.active_pairs][:3]
    for k in active:
        u_osqp, info = osqp.control(xs[k])
        osqp.reset()
        mpc.reset()
        u_dense, _ = mpc.control(xs[k])
        assert info.status == "solved", info.status
        # ADMM's accuracy there (its polish fails on the degenerate active set):
        # within 0.1 % of the largest torque
        np.testing.assert_allclose(u_osqp, u_dense, atol=1e-3 * np.abs(u_dense).max())


def test_nonlinear_mpc_keeps_clear_of_the_ball(panda):
    q0, qg, scene = _ball_scene(panda)
    cs = ConstraintSet(panda, [Clearance(scene, margin=MARGIN)])
    x_g, u_g = panda.equilibrium(qg)
    Q = np.diag(np.r_[100.0 * np.ones(panda.nq), np.ones(panda.nv)])
    nmpc = NonlinearMPC(panda.discretize(DT), N=N, Q=Q, R=0.01 * np.eye(panda.nu), x_goal=x_g, u_goal=u_g,
                        constraints=cs, iterations=1)
    xs, infos = _closed_loop(panda, nmpc, q0, 80)
    assert cs.clearance(xs).min() >= MARGIN - 5e-3
    assert np.abs(xs[-1, : panda.nq] - qg).max() < 0.05
    solved = [i for i in infos if i.status == "solved"]
    assert solved and all(i.worst_pair.startswith("collision: ") for i in solved)


def test_self_collision_rows_alone(panda):
    cs = ConstraintSet(panda, [Clearance(None, self_margin=0.005)])
    kinds = set(cs.collision_kinds)
    assert kinds == {"self"}
    x = np.r_[panda.reference_q, np.zeros(panda.nv)]
    assert cs.clearance(x).min() > 0.005  # the reference posture is free of self-collision


@pytest.mark.parametrize("kw, error", [
    (dict(activation=0.01, margin=0.02), ParameterError),
    (dict(margin=-0.01), ParameterError),
    (dict(margin=float("nan")), ParameterError),
    (dict(activation=1e3), ParameterError),
    (dict(approximation="boxes"), UnknownNameError),
    (dict(scene="shelf"), TypeError),
    (dict(scene=None, self_collision=False), SpecError),
])
def test_bad_descriptions_are_refused(panda, kw, error):
    kw = {"scene": Scene((Sphere(radius=0.1, position=(0.5, 0.5, 0.5)),)), **kw}
    with pytest.raises(error):
        ConstraintSet(panda, [Clearance(**kw)])


@pytest.mark.parametrize("backend", ["dense", "osqp"])
def test_soft_rows_take_a_start_inside_the_margin(panda, backend):
    """From a start 1.6 cm from the ball with a 10 cm margin the hard rows at the
    first knots cannot hold; soft rows are solved with slack and push the arm out."""
    q0, qg, scene = _ball_scene(panda, radius=0.045)
    cs = ConstraintSet(panda, [Clearance(scene, margin=0.1, activation=0.2, hard=False)])
    x0 = np.r_[q0, np.zeros(panda.nv)]
    assert cs.clearance(x0).min() < 0.02
    assert not cs.hard.any()
    # 8 steps: both backends are out of the margin by the third (OSQP takes up to its
    # 20000 iterations a step on these rows: a longer loop adds minutes, not a check)
    xs, infos = _closed_loop(panda, _mpc(panda, cs, qg, backend), q0, 8)
    info = infos[0]  # the step from x0
    assert info.status == "solved" and not info.fallback
    assert info.constraint_slack > 1e-3  # the rows at the first knots use their slack
    # pushed out: from 1.6 cm to within 5 mm of the 10 cm margin from the third step on
    assert cs.clearance(xs[-6:]).min() > 0.1 - 5e-3
