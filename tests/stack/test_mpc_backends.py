"""stack.mpc backends: the condensed dense QP (DAQP) and the sparse OSQP QP
solve the same problem -- the same u_0 along closed-loop runs (LTI and LTV,
with and without active torque bounds, with soft or hard joint limits), the
same fallback, the same errors for bad input, and the memory of a run (the
DAQP working set) kept in ``MPCMemory`` as OSQP's is."""

import numpy as np
import pytest

from armstack import models
from armstack.models import ShapeError, UnknownNameError
from armstack.models.errors import ParameterError
from armstack.stack.qp import OSQPOptions, auto_backend
from armstack.stack.mpc import MPC, MPCMemory

TOL = 1e-6  # on u_0 (N m)
# LTV about the shifted previous plan: that plan's torques lie exactly on their
# bounds, a degenerate active set on which OSQP's polishing often fails; its
# unpolished solution (eps 1e-7) is then up to 2e-4 N m off (UR5 from 1.5 rad,
# the step after the first: objectives equal to 3e-8 relative), the dense
# QP's exact (and never of a higher objective, asserted below).
TOL_PREVIOUS = 3e-4
STATES = 200  # per configuration, along closed-loop runs
EPISODES = 4


@pytest.fixture(scope="module")
def ur5(ur5_regulation):
    """The UR5 of the shared regulation problem (tests/conftest.py)."""
    return ur5_regulation["arm"]


@pytest.fixture(scope="module")
def pendulum():
    return models.load_arm("double_pendulum")


def _problem(arm, *, N=10, **kw):
    dyn = arm.discretize(0.01)
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[100 * np.ones(arm.nq), np.ones(arm.nv)])
    return dict(dynamics=dyn, N=N, Q=Q, R=0.01 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, **kw)


def _pair(arm, **kw):
    spec = _problem(arm, **kw)
    dyn = spec.pop("dynamics")
    return MPC(dyn, backend="osqp", **spec), MPC(dyn, backend="dense", **spec)


def _reference(mpc, steps):
    """A moving reference window source: each joint 0.2 sin(2 t) rad about the goal posture."""
    nq = mpc.nx // 2
    t = np.arange(steps + mpc.N + 1) * mpc.dyn.dt
    q = mpc.x_goal[:nq] + 0.2 * np.sin(2 * t)[:, None]
    v = np.gradient(q, mpc.dyn.dt, axis=0)
    return np.c_[q, v], np.tile(mpc.u_goal, (steps + mpc.N, 1))


def _closed_loop_agreement(osqp_mpc, dense_mpc, rng, *, scale, tracking=False):
    """Both backends at the same STATES states of closed loops driven by the
    OSQP torque from seeded starts: each on its own run (memory and
    workspace), or, LTV about the previous plan, the dense step taking the
    OSQP run's memory (its plan: the same linearisation, so the same QP).
    Returns (max |u_osqp - u_dense|, steps with a torque bound active)."""
    nq = osqp_mpc.nx // 2
    steps = STATES // EPISODES
    previous = osqp_mpc.mode == "ltv" and osqp_mpc.linearize_about == "previous"
    worst, active = 0.0, 0
    for _ in range(EPISODES):
        osqp_mpc.reset()
        dense_mpc.reset()
        x = osqp_mpc.x_goal + np.r_[scale * rng.uniform(-1, 1, nq), 0.2 * scale * rng.uniform(-1, 1, nq)]
        xs, us = _reference(osqp_mpc, steps) if tracking else (None, None)
        for k in range(steps):
            window = () if xs is None else (xs[k : k + osqp_mpc.N + 1], us[k : k + osqp_mpc.N])
            if previous:
                m = osqp_mpc.memory
                plan = MPCMemory(solved=m.solved, rho=0.0, z=m.z, y=np.zeros(dense_mpc.n_con), xbar=m.xbar,
                                 ubar=m.ubar)
                ub, ib, _ = dense_mpc.update(plan, x, *window)
            else:
                ub, ib = dense_mpc.control(x, *window)
            ua, ia = osqp_mpc.control(x, *window)
            assert ia.status == ib.status == "solved", (k, x, ia, ib)
            assert not ia.fallback and not ib.fallback
            assert ib.backend == "dense" and ia.backend == "osqp"
            worst = max(worst, float(np.abs(ua - ub).max()))
            active += ia.bound_active
            if previous:  # the exact solution is never worse than OSQP's (to its feasibility tolerance)
                assert ib.objective <= ia.objective + 1e-7 * (1 + abs(ia.objective)), (k, ia, ib)
            else:
                assert ia.bound_active == ib.bound_active, (k, x, ua, ub)
                assert ia.active_torque_rows == ib.active_torque_rows, (k, ia, ib)
                np.testing.assert_allclose(ib.objective, ia.objective, rtol=1e-6, atol=1e-8)
            x = osqp_mpc.dyn.step(x, ua)
    return worst, active


CASES = [
    # (arm, MPC options, start scale (rad), tracking)
    ("ur5", dict(mode="lti"), 1.5, False),
    ("ur5", dict(mode="lti"), 0.05, False),
    ("ur5", dict(mode="ltv"), 1.5, True),
    ("ur5", dict(mode="ltv", linearize_about="previous"), 1.5, False),
    ("pendulum", dict(mode="lti", N=20), 3.0, False),
    ("pendulum", dict(mode="lti", N=20), 0.02, False),
    ("pendulum", dict(mode="ltv", N=20), 3.0, True),
    ("pendulum", dict(mode="ltv", N=20, linearize_about="previous"), 3.0, False),
]


@pytest.mark.parametrize("arm_name, options, scale, tracking", CASES,
                         ids=[f"{a}-{o.get('mode')}-{o.get('linearize_about', 'ref')}-{s}" for a, o, s, _ in CASES])
def test_backends_agree_on_u0_along_closed_loops(request, rng, arm_name, options, scale, tracking):
    arm = request.getfixturevalue(arm_name)
    osqp_mpc, dense_mpc = _pair(arm, **options)
    worst, active = _closed_loop_agreement(osqp_mpc, dense_mpc, rng, scale=scale, tracking=tracking)
    tol = TOL_PREVIOUS if options.get("linearize_about") == "previous" else TOL
    assert worst <= tol, f"{arm_name} {options}: max |u0 osqp - u0 dense| = {worst:.3g} over {STATES} states"
    if scale >= 1.0:
        assert 10 <= active < STATES, f"{arm_name} {options}: bounds active at {active} of {STATES} states"
    else:
        assert active == 0, f"{arm_name} {options}: bounds active at {active} of {STATES} states"


@pytest.mark.parametrize("mode", ["lti", "ltv"])
@pytest.mark.parametrize("soft", [True, False])
def test_backends_agree_with_joint_limits(ur5, rng, mode, soft):
    """Joint position limits 0.3 rad about the goal and +-1 rad/s velocity
    limits, soft (exact L1 + quadratic slack) or hard, along closed loops
    driven by the dense torque.  OSQP runs into its iteration limit (20000)
    on a few of these states with soft limits (the dense QP solves them in a
    few working-set changes); it then falls back, and those states are
    counted, not compared."""
    x_g, _ = ur5.equilibrium(ur5.reference_q)
    lo = np.r_[ur5.reference_q - 0.3, -np.ones(6)]
    hi = np.r_[ur5.reference_q + 0.3, np.ones(6)]
    osqp_mpc, dense_mpc = _pair(ur5, mode=mode, x_lower=lo, x_upper=hi, soft_limits=soft)
    worst, state_active, osqp_unsolved = 0.0, 0, 0
    for _ in range(EPISODES):
        osqp_mpc.reset()
        dense_mpc.reset()
        x = x_g + np.r_[0.25 * rng.uniform(-1, 1, 6), np.zeros(6)]
        for _k in range(STATES // EPISODES):
            ua, ia = osqp_mpc.control(x)
            ub, ib = dense_mpc.control(x)
            assert ib.status == "solved", (x, ib)
            if ia.status != "solved":
                assert ia.status == "maximum iterations reached" and ia.fallback, ia
                osqp_unsolved += 1
            else:
                worst = max(worst, float(np.abs(ua - ub).max()))
                assert abs(ia.active_state_rows - ib.active_state_rows) <= 1, (ia, ib)
            state_active += ib.active_state_rows > 0
            x = dense_mpc.dyn.step(x, ub)
    assert worst <= TOL, f"{mode} soft={soft}: max |u0 osqp - u0 dense| = {worst:.3g}"
    assert state_active > 0, "no state limit was ever active: the test would not test the limits"
    assert osqp_unsolved <= STATES // 20, f"OSQP unsolved at {osqp_unsolved} of {STATES} states"


def test_soft_limits_violated_by_the_start_agree(ur5):
    """A start outside soft joint limits: the slack is in the plan of both."""
    x_g, _ = ur5.equilibrium(ur5.reference_q)
    lo = np.r_[ur5.reference_q - 0.05, -np.inf * np.ones(6)]
    hi = np.r_[ur5.reference_q + 0.05, np.inf * np.ones(6)]
    osqp_mpc, dense_mpc = _pair(ur5, x_lower=lo, x_upper=hi)
    x = x_g + np.r_[0.08, -0.08, np.zeros(10)]
    ua, ia = osqp_mpc.control(x)
    ub, ib = dense_mpc.control(x)
    assert ia.status == ib.status == "solved"
    np.testing.assert_allclose(ub, ua, rtol=0, atol=TOL)
    za, zb = osqp_mpc.memory.z, dense_mpc.memory.z
    assert za.shape == zb.shape == (osqp_mpc.nz,)
    np.testing.assert_allclose(zb, za, rtol=0, atol=1e-5)  # states, torques and slacks
    assert zb[osqp_mpc.nX + osqp_mpc.nU :].max() > 0.01  # the slack is used
    np.testing.assert_allclose(dense_mpc.predicted_state(3), osqp_mpc.predicted_state(3), atol=1e-6)


def test_infeasible_problem_falls_back_identically(ur5):
    x_g, u_g = ur5.equilibrium(ur5.reference_q)
    lo = np.r_[ur5.reference_q - 0.01, -np.inf * np.ones(6)]
    hi = np.r_[ur5.reference_q + 0.01, np.inf * np.ones(6)]
    osqp_mpc, dense_mpc = _pair(ur5, x_lower=lo, x_upper=hi, soft_limits=False)
    x = x_g + np.r_[1.0, np.zeros(11)]  # far outside a hard limit: no feasible plan
    ua, ia = osqp_mpc.control(x)
    ub, ib = dense_mpc.control(x)
    assert ia.fallback and ib.fallback
    assert "infeasible" in ia.status and "infeasible" in ib.status, (ia.status, ib.status)
    np.testing.assert_array_equal(ua, ub)
    lim = ur5.torque_limits
    np.testing.assert_allclose(ub, np.clip(u_g - dense_mpc._K_goal @ (x - x_g), -lim, lim))
    assert np.isnan(ia.objective) and np.isnan(ib.objective)
    assert not osqp_mpc.memory.solved and not dense_mpc.memory.solved


@pytest.mark.parametrize("mode", ["lti", "ltv"])
def test_iteration_limit_falls_back_identically(ur5, mode):
    osqp_mpc = MPC(**_problem(ur5, mode=mode, backend="osqp", osqp_settings={"max_iter": 1, "polishing": False}))
    dense_mpc = MPC(**_problem(ur5, mode=mode, backend="dense", dense_settings={"max_iter": 1}))
    x_g = osqp_mpc.x_goal
    x = x_g + np.r_[2.0 * np.ones(6), np.zeros(6)]  # many torque bounds active: many active-set changes
    ua, ia = osqp_mpc.control(x)
    ub, ib = dense_mpc.control(x)
    assert ia.fallback and ib.fallback
    assert ia.status == ib.status == "maximum iterations reached", (ia.status, ib.status)
    np.testing.assert_array_equal(ua, ub)
    assert np.all(np.abs(ub) <= ur5.torque_limits)
    # The next step of a problem solved within the limit recovers in both.
    near = x_g + np.r_[1e-3 * np.ones(6), np.zeros(6)]
    dense_ok = MPC(**_problem(ur5, mode=mode, backend="dense"))
    osqp_ok = MPC(**_problem(ur5, mode=mode, backend="osqp"))
    np.testing.assert_allclose(dense_ok.control(near)[0], osqp_ok.control(near)[0], atol=TOL)


@pytest.mark.parametrize("mode", ["lti", "ltv"])
def test_state_beyond_osqp_infinity_is_rejected_by_both(ur5, mode):
    """|x - xbar_0| >= 1e30 is refused by the MPC itself, so the dense QP
    (which has no initial-state row) falls back exactly as OSQP does."""
    osqp_mpc, dense_mpc = _pair(ur5, mode=mode)
    x_g = osqp_mpc.x_goal
    near = x_g + np.r_[0.01 * np.ones(6), np.zeros(6)]
    far = x_g.copy()
    far[0] = 1e31
    for mpc in (osqp_mpc, dense_mpc):
        mpc.control(near)
    (ua, ia), (ub, ib) = osqp_mpc.control(far), dense_mpc.control(far)
    assert ia.fallback and ib.fallback and ia.status == ib.status, (ia.status, ib.status)
    assert ib.status.startswith("update rejected") and "initial state" in ib.status and "1e+31" in ib.status
    assert ia.iterations == ib.iterations == 0
    np.testing.assert_array_equal(ua, ub)
    (ua, ia), (ub, ib) = osqp_mpc.control(near), dense_mpc.control(near)
    assert ia.status == ib.status == "solved"
    np.testing.assert_allclose(ub, ua, atol=TOL)


def test_a_nonfinite_reference_falls_back_in_both(ur5):
    osqp_mpc, dense_mpc = _pair(ur5, mode="lti")
    xs = np.tile(osqp_mpc.x_goal, (11, 1))
    xs[4, 2] = np.nan
    us = np.tile(osqp_mpc.u_goal, (10, 1))
    x = osqp_mpc.x_goal + 0.01
    (ua, ia), (ub, ib) = osqp_mpc.control(x, xs, us), dense_mpc.control(x, xs, us)
    assert ia.fallback and ib.fallback
    assert ia.status.startswith("update rejected") and ib.status.startswith("update rejected"), (ia, ib)
    np.testing.assert_array_equal(ua, ub)


def _raises(make):
    try:
        make()
    except Exception as exc:  # noqa: BLE001 -- the type and message are compared
        return type(exc), str(exc)
    return None


@pytest.mark.parametrize("bad", [
    dict(N=0), dict(Q=np.eye(3)), dict(R=-np.eye(6)), dict(mode="nmpc"), dict(linearize_about="next"),
    dict(x_lower=np.full(12, np.nan)), dict(rho=-1.0),
])
def test_bad_construction_is_rejected_identically(ur5, bad):
    spec = _problem(ur5)
    spec.update(bad)
    a = _raises(lambda: MPC(**spec, backend="osqp"))
    b = _raises(lambda: MPC(**spec, backend="dense"))
    assert a is not None and a == b, (a, b)


@pytest.mark.parametrize("call", [
    lambda mpc: mpc.control(np.zeros(5)),
    lambda mpc: mpc.control(np.full(12, np.nan)),
    lambda mpc: mpc.control(mpc.x_goal, np.zeros((3, 12)), np.zeros((10, 6))),
    lambda mpc: mpc.unpack_memory(np.zeros(3)),
])
def test_bad_step_input_is_rejected_identically(ur5, call):
    osqp_mpc, dense_mpc = _pair(ur5)
    a, b = _raises(lambda: call(osqp_mpc)), _raises(lambda: call(dense_mpc))
    assert a is not None and b is not None and a[0] is b[0], (a, b)
    if "memory" not in a[1]:  # the packed memories differ in size (the dual parts)
        assert a == b


def test_backend_options_are_checked(ur5):
    with pytest.raises(UnknownNameError, match="backend: unknown value 'qpoases'"):
        MPC(**_problem(ur5, backend="qpoases"))
    with pytest.raises(UnknownNameError, match="dense_settings key: unknown value 'eps'"):
        MPC(**_problem(ur5, backend="dense", dense_settings={"eps": 1e-9}))
    with pytest.raises(ValueError, match="max_iter"):
        MPC(**_problem(ur5, backend="dense", dense_settings={"max_iter": 0}))
    with pytest.raises(ValueError, match=r"dense_settings\['screen'\].*-0.5"):
        MPC(**_problem(ur5, backend="dense", dense_settings={"screen": -0.5}))


def test_auto_picks_by_the_measured_rule(ur5):
    spec = _problem(ur5)
    mpc = MPC(**spec, backend="auto")
    assert mpc.requested_backend == "auto" and mpc.backend == auto_backend(N=10, nu=6) == "dense"
    assert auto_backend(N=400, nu=6) == "osqp"
    lo = np.r_[ur5.reference_q - 1, -np.inf * np.ones(6)]
    limited = MPC(**spec, backend="auto", x_lower=lo)
    assert limited.n_state_rows == 10 * 6


@pytest.mark.parametrize("mode, about", [("lti", "reference"), ("ltv", "previous")])
def test_dense_memory_packs_and_a_workspace_follows_another_run(ur5, rng, mode, about):
    """The DAQP working set is the memory's: two runs interleaved on one
    workspace, or a run continued from its packed memory on a new workspace,
    give what fresh runs give (to rounding: DAQP's solution is exact)."""
    mpc = MPC(**_problem(ur5, mode=mode, linearize_about=about, backend="dense"))
    x_g, dyn = mpc.x_goal, mpc.dyn
    starts = [x_g + np.r_[1.5 * rng.uniform(-1, 1, 6), np.zeros(6)] for _ in range(2)]

    def fresh(x0, steps=15):
        m, ws, x, out = mpc.initial_memory(), mpc.make_workspace(), x0, []
        for _ in range(steps):
            u, info, m = mpc.update(m, x, workspace=ws)
            out.append((u, info.iterations))
            x = dyn.step(x, u)
        return out

    alone = [fresh(x0) for x0 in starts]
    ws = mpc.make_workspace()
    mems, xs = [mpc.initial_memory(), mpc.initial_memory()], list(starts)
    for k in range(15):
        for r in range(2):
            # Run r goes through a packed copy of its memory every other step.
            memory = mpc.unpack_memory(mpc.pack_memory(mems[r])) if k % 2 else mems[r]
            u, info, mems[r] = mpc.update(memory, xs[r], workspace=ws)
            np.testing.assert_allclose(u, alone[r][k][0], rtol=0, atol=1e-9, err_msg=f"run {r} step {k}")
            xs[r] = dyn.step(xs[r], u)
    m = mems[0]
    assert m.solved and m.y.shape == (mpc.n_con,) and m.z.shape == (mpc.nz,)
    assert mpc.memory_size == 2 + mpc.nz + mpc.n_con + mpc.nX + mpc.nU
    assert np.count_nonzero(m.y) <= mpc.n_con


def test_dense_ltv_reuses_the_jacobians_of_a_window_that_did_not_move(ur5):
    mpc = MPC(**_problem(ur5, mode="ltv", backend="dense"))
    xs, us = np.tile(mpc.x_goal, (11, 1)), np.tile(mpc.u_goal, (10, 1))
    x = mpc.x_goal + 0.01
    mpc.control(x, xs, us)
    ws = mpc._workspace
    loaded = ws.loaded
    assert loaded is not None and ws.lin is loaded
    mpc.control(x, xs.copy(), us.copy())
    assert ws.loaded is loaded  # the same linearisation: no new Jacobians sent
    mpc.control(x, xs + 1e-3, us)
    assert ws.loaded is not loaded and ws.loaded is ws.lin


def test_shape_error_names_for_dense_references(ur5):
    dense = MPC(**_problem(ur5, backend="dense"))
    with pytest.raises(ShapeError, match="reference: expected xs_ref"):
        dense.control(dense.x_goal, np.zeros((3, 12)), np.zeros((5, 6)))


@pytest.mark.parametrize("settings, match", [
    ({"eps_abs": -1}, r"osqp_settings\['eps_abs'\]: expected a number >= 0, got -1"),
    ({"alpha": 2.5}, r"osqp_settings\['alpha'\]: expected a number > 0 and < 2, got 2.5"),
    ({"rho": 0.0}, r"osqp_settings\['rho'\]: expected a number > 0, got 0.0"),
    ({"max_iter": 0}, r"osqp_settings\['max_iter'\]: expected an integer >= 1, got 0"),
    ({"polishing": "yes"}, r"osqp_settings\['polishing'\]: expected True or False, got 'yes'"),
    ({"time_limit": float("nan")}, r"osqp_settings\['time_limit'\]: expected a finite number, got nan"),
    ({"eps_abs": 0.0, "eps_rel": 0.0}, r"eps_abs.*eps_rel.*at least one > 0"),
])
def test_a_bad_osqp_setting_is_named_with_its_range(ur5, settings, match):
    """Refused when the MPC is built, naming the setting and its range (not blamed on the QP at the goal)."""
    with pytest.raises(ParameterError, match=match):
        MPC(**_problem(ur5, backend="osqp", osqp_settings=settings))
    with pytest.raises(ParameterError, match=match.replace(r"osqp_settings\['", r"OSQPOptions\.").replace(r"'\]", "")):
        OSQPOptions(**settings)
