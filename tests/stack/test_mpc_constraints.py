"""stack.mpc with ``constraints=`` (stack.constraints rows in the QP): inactive
rows change nothing, hard rows hold at the prediction's knots, the two
backends agree with rows active, infeasible hard sets fall back alike, and on
the Drake plant the velocity bounds hold and the block keeps its memory in
the Context."""

import numpy as np
import pytest

from armstack import models
from armstack.stack.constraints import ConstraintSet, HalfSpace, Sphere, SphereClearance, VelocityBounds
from armstack.stack.mpc import MPC, MPCMemory

TOL_SAME = 1e-9  # inactive constraints: u_0 as without them (N m)
TOL = 1e-6  # the two backends on u_0 (N m)
# LTV about the shifted previous plan: OSQP's polishing fails on its
# degenerate active sets (tests/stack/test_mpc_backends.py), leaving it up to
# ~2e-5 N m off the dense QP's exact solution.
TOL_PREVIOUS = 1e-4
VMAX = 0.5  # rad/s: the velocity bound the closed loops below run into
CONFIGS = [("lti", "reference"), ("ltv", "reference"), ("ltv", "previous")]


@pytest.fixture(scope="module")
def ur5(ur5_regulation):
    """The UR5 of the shared regulation problem (tests/conftest.py)."""
    return ur5_regulation["arm"]


def _spec(arm, N=10, **kw):
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[100 * np.ones(arm.nq), np.ones(arm.nv)])
    return dict(N=N, Q=Q, R=0.01 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, **kw)


def _far(arm):
    """Every kind of row, none of them ever near its bound."""
    return ConstraintSet(arm, [VelocityBounds(limits=100.0 * np.ones(arm.nv)), HalfSpace((0, 0, -1), 10.0),
                               SphereClearance([Sphere((5, 5, 5), 0.1), Sphere((-5, 5, 5), 0.1)])])


def _near(arm, hard=True):
    """Velocity bounds the regulation runs into, a table 2 cm below the end
    effector's goal height and a sphere 10 cm beside it."""
    p = arm.frame_position(arm.reference_q)
    return ConstraintSet(arm, [VelocityBounds(limits=VMAX * np.ones(arm.nv), hard=hard),
                               HalfSpace((0, 0, -1), -(p[2] - 0.02), hard=hard, name="table"),
                               SphereClearance([Sphere(p + [0.1, 0.0, 0.0], 0.03)], hard=hard)])


def _start(arm, cs, rng, scale=0.3):
    """A seeded start at rest, 1 cm or more inside every constraint."""
    x_g, _ = arm.equilibrium(arm.reference_q)
    while True:
        x = x_g + np.r_[scale * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
        if cs.evaluate(x).max() < -0.01:
            return x


def _plan_rows(mpc, memory, x):
    """(G, h, dx): the constraint rows of the step that produced ``memory``,
    recomputed from the constraint set (LTV: along the linearisation
    trajectory), and the plan's state deviations at knots 1..N."""
    N, nx = mpc.N, mpc.nx
    G, h = mpc.constraints.rows(memory.xbar[1:])
    return G, h, memory.z[nx : mpc.nX].reshape(N, nx)


@pytest.mark.parametrize("backend", ["osqp", "dense"])
@pytest.mark.parametrize("mode, about", CONFIGS)
def test_inactive_constraints_give_todays_mpc(ur5, rng, backend, mode, about):
    dyn = ur5.discretize(0.01)
    spec = _spec(ur5, mode=mode, linearize_about=about, backend=backend)
    plain, constrained = MPC(dyn, **spec), MPC(dyn, constraints=_far(ur5), **spec)
    ws = constrained.make_workspace()
    for _ in range(2):
        plain.reset()
        constrained.reset()
        x = _start(ur5, _far(ur5), rng, scale=0.8)
        for k in range(25):
            before = plain.memory
            ua, ia = plain.control(x)
            if about == "previous":  # the same linearisation (plain's plan): the same QP but for the rows
                ub, ib, _ = constrained.update(_memory_for(constrained, before), x, workspace=ws)
            else:
                ub, ib = constrained.control(x)
            assert not ia.fallback and not ib.fallback, (ia.status, ib.status)
            # OSQP about the previous plan: that plan's torques lie on their
            # bounds, a degenerate active set on which OSQP's polishing (from
            # two different warm starts) lands within its tolerance only, as
            # tests/stack/test_mpc_backends.py documents; DAQP is exact there too.
            tol = TOL_PREVIOUS if (backend == "osqp" and about == "previous") else TOL_SAME
            np.testing.assert_allclose(ub, ua, rtol=0, atol=tol, err_msg=f"{backend} {mode} {about} step {k}")
            assert ib.active_constraint_rows == 0 and ib.active_constraint_kinds == () and ib.constraint_slack == 0
            assert ib.worst_violation < -1.0 and ib.worst_linearised_violation < -1.0
            assert np.isnan(ia.worst_violation) and ia.active_constraint_rows == 0
            x = dyn.step(x, ua)


@pytest.mark.parametrize("backend", ["osqp", "dense"])
@pytest.mark.parametrize("mode", ["lti", "ltv"])
def test_hard_constraints_hold_at_the_prediction_knots(ur5, rng, backend, mode):
    dyn = ur5.discretize(0.01)
    cs = _near(ur5)
    mpc = MPC(dyn, constraints=cs, **_spec(ur5, mode=mode, backend=backend))
    active_steps, kinds = 0, set()
    for _ in range(2):
        mpc.reset()
        x = _start(ur5, cs, rng)
        for k in range(30):
            before = mpc.memory
            u, info = mpc.control(x)
            if info.fallback:  # (OSQP's iteration limit, now and then: nothing to check)
                assert backend == "osqp" and info.status != "solved"
                x = dyn.step(x, u)
                continue
            m = mpc.memory
            dx = m.z[mpc.nx : mpc.nX].reshape(mpc.N, mpc.nx)
            if mode == "ltv":
                G, h, _ = _plan_rows(mpc, m, x)
            else:  # linearised about the previous plan shifted, or x held before the first plan
                if before.solved:
                    X = before.xbar + before.z[: mpc.nX].reshape(mpc.N + 1, mpc.nx)
                    P = np.vstack((X[2:], X[-1:]))
                else:
                    P = np.tile(x, (mpc.N, 1))
                G, g_neg = cs.rows(P)
                h = g_neg + np.einsum("kmi,ki->km", G, P - m.xbar[1:])
            slack = np.einsum("kmi,ki->km", G, dx) - h
            assert slack.max() <= 1e-6, f"{backend} {mode} step {k}: a hard row violated by {slack.max():.3g}"
            assert info.worst_linearised_violation == pytest.approx(slack.max(), abs=1e-9)
            assert info.constraint_slack == 0.0  # hard rows have no slack
            active_steps += info.active_constraint_rows > 0
            kinds.update(info.active_constraint_kinds)
            x = dyn.step(x, u)
    assert active_steps >= 20 and "velocity" in kinds, (active_steps, kinds)


@pytest.mark.parametrize("hard", [True, False])
@pytest.mark.parametrize("mode, about", CONFIGS)
def test_backends_agree_with_constraints_active(ur5, rng, mode, about, hard):
    """Both backends at the states of closed loops driven by the dense torque;
    LTV about the previous plan, the OSQP step takes the dense run's memory
    (the same linearisation, the same QP)."""
    dyn = ur5.discretize(0.01)
    cs = _near(ur5, hard=hard)
    spec = _spec(ur5, mode=mode, linearize_about=about, constraints=cs)
    a, b = MPC(dyn, backend="osqp", **spec), MPC(dyn, backend="dense", **spec)
    previous = about == "previous"
    worst, compared, active, osqp_unsolved = 0.0, 0, 0, 0
    for _ in range(2):
        a.reset()
        b.reset()
        x = _start(ur5, cs, rng)
        for k in range(30):
            m_prev = b.memory
            ub, ib = b.control(x)
            if previous:
                ua, ia, _ = a.update(_memory_for(a, m_prev), x)
            else:
                ua, ia = a.control(x)
            assert not ib.fallback, ib.status
            if ia.fallback:
                osqp_unsolved += 1  # OSQP's iteration limit on a degenerate step (documented)
            else:
                worst = max(worst, float(np.max(np.abs(ua - ub))))
                compared += 1
            active += ib.active_constraint_rows > 0
            x = dyn.step(x, ub)
    tol = TOL_PREVIOUS if previous else TOL
    assert worst <= tol, f"{mode} {about} hard={hard}: max |u_osqp - u_dense| = {worst:.3g}"
    assert compared >= 50 and osqp_unsolved <= 10 and active >= 30, (compared, osqp_unsolved, active)


def _memory_for(mpc, memory):
    """Another run's plan (the same layout of z) as a memory of ``mpc``: its
    initial rho, no dual solution (a workspace is set up again from it)."""
    return MPCMemory(solved=memory.solved, rho=mpc.initial_memory().rho, z=memory.z, y=np.zeros(mpc.n_con),
                     xbar=memory.xbar, ubar=memory.ubar)


@pytest.mark.parametrize("mode", ["lti", "ltv"])
def test_infeasible_hard_set_falls_back_identically(ur5, mode):
    x_g, u_g = ur5.equilibrium(ur5.reference_q)
    p = ur5.frame_position(ur5.reference_q)
    # The end effector must stay 5 cm above where it is at rest: no torque lifts it that far in 10 ms.
    cs = ConstraintSet(ur5, [HalfSpace((0, 0, -1), -(p[2] + 0.05), name="table")])
    dyn = ur5.discretize(0.01)
    spec = _spec(ur5, mode=mode, constraints=cs)
    a, b = MPC(dyn, backend="osqp", **spec), MPC(dyn, backend="dense", **spec)
    ua, ia = a.control(x_g)
    ub, ib = b.control(x_g)
    assert ia.fallback and ib.fallback
    # OSQP may call its certificate "primal infeasible inaccurate"; the action is the same
    assert ia.status.startswith("primal infeasible") and ib.status == "primal infeasible", (ia.status, ib.status)
    np.testing.assert_array_equal(ua, ub)
    lim = ur5.torque_limits
    np.testing.assert_allclose(ub, np.clip(u_g - b._K_goal @ (x_g - x_g), -lim, lim))
    assert np.isnan(ia.objective) and np.isnan(ib.objective) and np.isnan(ib.worst_violation)
    assert not a.memory.solved and not b.memory.solved
    # Made soft, the same set is solved by both (its slack reported).
    soft = ConstraintSet(ur5, [HalfSpace((0, 0, -1), -(p[2] + 0.05), hard=False, weight=1e4, name="table")])
    spec = _spec(ur5, mode=mode, constraints=soft)
    ua, ia = MPC(dyn, backend="osqp", **spec).control(x_g)
    ub, ib = MPC(dyn, backend="dense", **spec).control(x_g)
    assert not ia.fallback and not ib.fallback, (ia.status, ib.status)
    assert ib.constraint_slack > 0.01 and ia.constraint_slack == pytest.approx(ib.constraint_slack, rel=1e-4)
    assert ib.active_constraint_kinds == ("half_space",)
    np.testing.assert_allclose(ua, ub, atol=1e-4)


@pytest.mark.parametrize("backend", ["osqp", "dense"])
def test_memory_with_constraints_packs_and_a_workspace_follows_it(ur5, rng, backend):
    dyn = ur5.discretize(0.01)
    cs = _near(ur5, hard=False)
    mpc = MPC(dyn, constraints=cs, **_spec(ur5, mode="ltv", linearize_about="previous", backend=backend))
    x = _start(ur5, cs, rng)
    memory = mpc.initial_memory()
    for _ in range(5):
        u, info, memory = mpc.update(memory, x)
        x = dyn.step(x, u)
    assert mpc.nz == mpc.nX + mpc.nU + mpc.N * cs.m  # every row soft: one slack each
    again = mpc.unpack_memory(mpc.pack_memory(memory))
    u1, i1, _ = mpc.update(memory, x, workspace=mpc.make_workspace())
    u2, i2, _ = mpc.update(again, x, workspace=mpc.make_workspace())
    np.testing.assert_allclose(u1, u2, atol=1e-9)
    assert i1.active_constraint_rows == i2.active_constraint_rows


def test_constraints_are_checked(ur5):
    dyn = ur5.discretize(0.01)
    mpc = MPC(dyn, constraints=[VelocityBounds()], **_spec(ur5))  # descriptions are made a ConstraintSet
    assert mpc.constraints.m == 12 and mpc.constraints.hard.all()
    pendulum = models.load_arm("double_pendulum")
    with pytest.raises(models.ShapeError, match="constraints: expected a ConstraintSet on 12 states"):
        MPC(dyn, constraints=ConstraintSet(pendulum, [VelocityBounds(limits=(1.0, 1.0))]), **_spec(ur5))
    assert MPC(dyn, constraints=ConstraintSet(ur5, []), **_spec(ur5)).constraints is None


# ---------------------------------------------------------------- on the Drake plant
def _drake_loop(arm, mpc):
    pytest.importorskip("pydrake")
    from armstack.systems.controllers import MPCController
    from armstack.systems.diagram import build_closed_loop

    return build_closed_loop(arm, MPCController(mpc))


@pytest.mark.drake
@pytest.mark.parametrize("backend, about", [("osqp", "reference"), ("dense", "reference"), ("dense", "previous")])
def test_velocity_bounds_hold_on_the_plant(ur5, backend, about):
    """A reach turning the base (whose gravity torque does not change, so the
    linearisation along the goal predicts well) and the wrist, LTV.  (About the previous plan, whose velocities sit exactly on
    the bound -- a degenerate active set -- OSQP runs into its iteration
    limit on every other step here, as it does with torques on their bounds;
    the dense QP holds the bound there too.)"""
    from armstack.systems.diagram import simulate

    x_g, u_g = ur5.equilibrium(ur5.reference_q + np.r_[1.0, 0.0, 0.0, 0.0, 0.0, 0.8])
    spec = _spec(ur5, N=15, mode="ltv", linearize_about=about, backend=backend)
    spec.update(x_goal=x_g, u_goal=u_g)
    dyn = ur5.discretize(0.01)
    x0 = np.r_[ur5.reference_q, np.zeros(6)]
    free = simulate(_drake_loop(ur5, MPC(dyn, **spec)), x0=x0, duration=2.5)
    cs = ConstraintSet(ur5, [VelocityBounds(limits=VMAX * np.ones(6))])
    bounded = simulate(_drake_loop(ur5, MPC(dyn, constraints=cs, **spec)), x0=x0, duration=2.5)
    assert np.abs(free.x[:, 6:]).max() > 2 * VMAX, "the unconstrained MPC must exceed the bound"
    # The plant (not the model) integrates between the 10 ms samples: the bound holds to 1 %.
    v_max = np.abs(bounded.x[:, 6:]).max()
    assert v_max <= 1.01 * VMAX, f"{backend}: max |v| = {v_max:.4f} rad/s against the bound {VMAX}"
    assert v_max > 0.98 * VMAX  # the bound was what limited the reach
    assert np.all(bounded.diagnostics["mpc"][:, 0] == 1) and not bounded.diagnostics["mpc"][:, 3].any()
    assert np.max(np.abs(bounded.x[-1, :6] - x_g[:6])) < 1e-2


@pytest.mark.drake
@pytest.mark.parametrize("backend", ["osqp", "dense"])
def test_block_with_constraints_run_twice_equals_a_fresh_block(ur5, backend):
    from armstack.systems.diagram import simulate

    dyn = ur5.discretize(0.01)
    cs = _near(ur5)
    spec = _spec(ur5, mode="lti", backend=backend, constraints=cs)
    x0 = np.r_[ur5.reference_q + np.r_[0.2, -0.1, 0.1, 0.0, 0.1, 0.0], np.zeros(6)]
    assert cs.evaluate(x0).max() < 0
    loop = _drake_loop(ur5, MPC(dyn, **spec))
    first = simulate(loop, x0=x0, duration=0.3)
    second = simulate(loop, x0=x0, duration=0.3)
    fresh = simulate(_drake_loop(ur5, MPC(dyn, **spec)), x0=x0, duration=0.3)
    for run in (second, fresh):
        np.testing.assert_array_equal(run.u_cmd, first.u_cmd)
        np.testing.assert_array_equal(run.x, first.x)
    assert np.abs(first.x[:, 6:]).max() > 0.9 * VMAX  # the bound was in play


@pytest.mark.parametrize("soft", [False, True])
def test_dense_knot_rows_equal_the_same_rows_as_state_bounds(ur5, rng, soft):
    """DenseQP knot rows G = e_j (one state entry), h = its bound are the
    QP's state bounds on that entry (soft: weight rho, the state rows')."""
    from armstack.stack.qp import DenseQP, KnotRows

    N, nx = 8, 12
    A, B = ur5.discretize(0.01).derivatives(*ur5.equilibrium(ur5.reference_q))
    Q, R = np.diag(np.r_[100 * np.ones(6), np.ones(6)]), 0.01 * np.eye(6)
    lim = ur5.torque_limits
    hi = np.full(nx, np.inf)
    hi[6:] = 0.3  # joint velocities <= 0.3 rad/s
    common = dict(N=N, Q=Q, R=R, P=Q, A=A, B=B, u_lower=-lim, u_upper=lim, soft=soft, rho=1e4, rho1=1e3)
    bounds = DenseQP(x_upper=hi, **common)
    G = np.zeros((N, 6, nx))
    G[:, np.arange(6), 6 + np.arange(6)] = 1.0
    rows = DenseQP(knot_rows=[KnotRows("velocity", 6, np.full(6, soft), np.full(6, 1e4))], **common)
    for _ in range(5):
        x0 = np.r_[0.3 * rng.uniform(-1, 1, 6), np.zeros(6)]
        assert bounds.update(x0) is None and rows.update(x0, knot=(G, np.full((N, 6), 0.3))) is None
        a, b = bounds.solve(), rows.solve()
        assert a.solved and b.solved
        np.testing.assert_allclose(b.du, a.du, atol=1e-8)
        np.testing.assert_allclose(b.objective, a.objective, rtol=1e-9)
        np.testing.assert_allclose(b.knot_slack, a.slack[:, 6:], atol=1e-9)
        assert (b.knot_values <= 1e-9).all() or soft


@pytest.mark.parametrize("hard", [True, False])
@pytest.mark.parametrize("mode, about", CONFIGS)
def test_dense_row_screening_changes_no_step(ur5, rng, mode, about, hard):
    """The dense backend's row screening (``dense_settings["screen"]``, on by
    default) against every row given to DAQP (None): the same torques, plans
    and constraint reports along closed loops with rows active."""
    dyn = ur5.discretize(0.01)
    cs = _near(ur5, hard=hard)
    kw = _spec(ur5, mode=mode, backend="dense", constraints=cs, linearize_about=about)
    screened, full = MPC(dyn, **kw), MPC(dyn, dense_settings={"screen": None}, **kw)
    active = 0
    for _ in range(2):
        screened.reset()
        full.reset()
        x = _start(ur5, cs, rng)
        for _ in range(25):
            ua, ia = screened.control(x)
            ub, ib = full.control(x)
            assert not ia.fallback and not ib.fallback
            np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-9)
            np.testing.assert_allclose(screened.memory.z, full.memory.z, rtol=0, atol=1e-9)
            assert ia.active_constraint_rows == ib.active_constraint_rows
            assert ia.active_constraint_kinds == ib.active_constraint_kinds
            active += ia.active_constraint_rows > 0
            x = dyn.step(x, ua)
    assert active > 5
