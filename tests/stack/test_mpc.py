"""stack.mpc: equality with finite-horizon LQR when no bound is active, hard
bounds, soft joint limits, LTV tracking, and the fallback on solver failure."""

import numpy as np
import pytest

from armstack import models
from armstack.models import ShapeError, UnknownNameError
from armstack.stack.lqr import finite_horizon
from armstack.stack.mpc import MPC


@pytest.fixture(scope="module")
def ur5_mpc(ur5_regulation):
    """The shared UR5 regulation problem (tests/conftest.py) as (arm, dyn, x_g, u_g, Q, R)."""
    s = ur5_regulation
    return s["arm"], s["dyn"], s["x_g"], s["u_g"], s["Q"], s["R"]


def test_inactive_bounds_give_finite_horizon_lqr(ur5_mpc, rng):
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    mpc = MPC(dyn, N=15, Q=Q, R=R, x_goal=x_g, u_goal=u_g)
    A, B = dyn.derivatives(x_g, u_g)
    Ks, _ = finite_horizon(A, B, Q, R, mpc.P, N=15)
    for _ in range(5):
        x = x_g + np.r_[0.002 * rng.standard_normal(6), 0.002 * rng.standard_normal(6)]
        u, info = mpc.control(x)
        assert info.status == "solved" and not info.fallback and not info.bound_active
        u_lqr = u_g - Ks[0] @ (x - x_g)
        assert np.linalg.norm(u - u_lqr) <= 1e-4 * np.linalg.norm(u_lqr - u_g), (u, u_lqr)


def test_output_never_leaves_the_torque_bounds(ur5_mpc, rng):
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    mpc = MPC(dyn, N=10, Q=1e3 * Q, R=R, x_goal=x_g, u_goal=u_g)
    active = 0
    for _ in range(40):
        x = x_g + np.r_[1.0 * rng.standard_normal(6), 2.0 * rng.standard_normal(6)]
        u, info = mpc.control(x)
        assert np.all(u <= arm.torque_limits) and np.all(u >= -arm.torque_limits), (x, u)
        active += info.bound_active
    assert active > 20, "large errors should drive the torques to their bounds"


def test_ltv_about_constant_reference_equals_lti(ur5_mpc, rng):
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    lti = MPC(dyn, N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g)
    ltv = MPC(dyn, N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv")
    x = x_g + np.r_[0.05 * rng.standard_normal(6), np.zeros(6)]
    xs_ref, us_ref = np.tile(x_g, (11, 1)), np.tile(u_g, (10, 1))
    u1, _ = lti.control(x)
    u2, _ = ltv.control(x, xs_ref, us_ref)
    np.testing.assert_allclose(u1, u2, rtol=1e-5, atol=1e-6)


def test_ltv_tracking_follows_a_moving_reference():
    """Double integrator-like joint: track a ramp of the first pendulum joint."""
    arm = models.load_arm("double_pendulum")
    dyn = arm.discretize(0.01)
    T, N = 150, 20
    t = np.arange(T + N + 1) * 0.01
    xs_ref = np.zeros((T + N + 1, 4))
    xs_ref[:, 0] = 0.2 * np.sin(2 * t)
    xs_ref[:, 2] = 0.4 * np.cos(2 * t)
    us_ref = np.array([arm.inverse_dynamics(xs_ref[k, :2], xs_ref[k, 2:], (xs_ref[k + 1, 2:] - xs_ref[k, 2:]) / 0.01)
                       for k in range(T + N)])
    mpc = MPC(dyn, N=N, Q=np.diag([100, 100, 1, 1.0]), R=0.01 * np.eye(2), mode="ltv")
    x = xs_ref[0].copy()
    errs = []
    for k in range(T):
        u, info = mpc.control(x, xs_ref[k : k + N + 1], us_ref[k : k + N])
        assert info.status == "solved"
        x = dyn.step(x, u)
        errs.append(abs(x[0] - xs_ref[k + 1, 0]))
    assert max(errs) < 5e-3, max(errs)


def test_soft_joint_limits_keep_the_prediction_inside(ur5_mpc):
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    lo = np.r_[arm.reference_q - 0.05, -np.inf * np.ones(6)]
    hi = np.r_[arm.reference_q + 0.05, np.inf * np.ones(6)]
    goal, u_goal = arm.equilibrium(x_g[:6] + np.r_[0.3, np.zeros(5)])  # beyond the upper limit of joint 1
    mpc = MPC(dyn, N=20, Q=Q, R=R, x_goal=goal, u_goal=u_goal, x_lower=lo, x_upper=hi)
    x = x_g.copy()
    for _ in range(150):
        u, info = mpc.control(x)
        assert info.status == "solved"
        x = dyn.step(x, u)
    assert x[0] <= hi[0] + 5e-3, f"joint 1 at {x[0]:.4f}, limit {hi[0]:.4f}"
    assert x[0] > hi[0] - 0.02, "it should sit at the limit, as close to the goal as allowed"


def test_infeasible_problem_falls_back_to_clipped_lqr(ur5_mpc):
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    lo = np.r_[arm.reference_q - 0.01, -np.inf * np.ones(6)]
    hi = np.r_[arm.reference_q + 0.01, np.inf * np.ones(6)]
    mpc = MPC(dyn, N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g, x_lower=lo, x_upper=hi, soft_limits=False)
    x = x_g + np.r_[1.0, np.zeros(11)]  # far outside a hard limit: no feasible plan
    u, info = mpc.control(x)
    assert info.fallback and info.status != "solved"
    assert "infeasible" in info.status
    np.testing.assert_allclose(u, np.clip(u_g - mpc._K_goal @ (x - x_g), -arm.torque_limits, arm.torque_limits))
    # Iteration limit: also flagged, never an out-of-bound torque.
    tight = MPC(dyn, N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g, backend="osqp", osqp_settings={"max_iter": 1, "polishing": False})
    u, info = tight.control(x_g + np.r_[2.0 * np.ones(6), np.zeros(6)])
    assert info.fallback and np.all(np.abs(u) <= arm.torque_limits)


def test_bad_arguments(ur5_mpc):
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    with pytest.raises(UnknownNameError, match="mode: unknown value 'nmpc'"):
        MPC(dyn, N=5, Q=Q, R=R, mode="nmpc")
    with pytest.raises(ValueError, match="N: expected an integer >= 1, got 0"):
        MPC(dyn, N=0, Q=Q, R=R)
    with pytest.raises(ShapeError, match=r"Q: expected \(12, 12\)"):
        MPC(dyn, N=5, Q=np.eye(3), R=R)
    mpc = MPC(dyn, N=5, Q=Q, R=R, x_goal=x_g, u_goal=u_g)
    with pytest.raises(ShapeError, match="reference: expected xs_ref"):
        mpc.control(x_g, np.zeros((3, 12)), np.zeros((5, 6)))


def test_ltv_about_the_shifted_previous_solution_converges(ur5_mpc):
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    mpc = MPC(dyn, N=15, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", linearize_about="previous")
    x = x_g + np.r_[0.4 * np.ones(6), np.zeros(6)]
    xs_ref, us_ref = np.tile(x_g, (16, 1)), np.tile(u_g, (15, 1))
    for _ in range(200):
        u, info = mpc.control(x, xs_ref, us_ref)
        assert info.status == "solved" and np.all(np.abs(u) <= arm.torque_limits)
        x = dyn.step(x, u)
    assert np.max(np.abs(x - x_g)) < 1e-4


# ------------------------------------------------- limits and rejected data
@pytest.mark.parametrize("mode", ["lti", "ltv"])
def test_state_beyond_osqp_infinity_takes_the_fallback(ur5_mpc, mode):
    """|x| >= 1e31: OSQP clips the bounds to its infinity 1e30 and rejects the
    update (l > u), keeping the previous problem.  The step must not report
    that stale problem's solution as solved."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    mpc = MPC(dyn, N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode=mode, backend="osqp")
    ref = {} if mode == "lti" else {"xs_ref": np.tile(x_g, (11, 1)), "us_ref": np.tile(u_g, (10, 1))}
    x_near = x_g + np.r_[0.01 * np.ones(6), np.zeros(6)]
    u_before, info = mpc.control(x_near, **ref)
    assert info.status == "solved"
    x_far = x_g.copy()
    x_far[0] = 1e31
    u, info = mpc.control(x_far, **ref)
    assert info.fallback and info.status != "solved", info
    assert info.status.startswith("update rejected") and "1e+31" in info.status and "initial state" in info.status
    assert info.iterations == 0 and np.isnan(info.objective)
    assert np.all(np.abs(u) <= arm.torque_limits), u
    assert not np.allclose(u, u_before), "the previous step's plan was returned"
    lim = arm.torque_limits
    np.testing.assert_allclose(u, np.clip(u_g - mpc._K_goal @ (x_far - x_g), -lim, lim))  # clipped LQR
    # The next ordinary step is solved afresh, the same as from a clean start.
    u_again, info = mpc.control(x_near, **ref)
    assert info.status == "solved" and not info.fallback
    np.testing.assert_allclose(u_again, u_before, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("mode", ["lti", "ltv"])
def test_an_update_osqp_refuses_is_never_reported_solved(ur5_mpc, mode):
    """However OSQP signals a refused update (a non-zero exit flag, an
    exception) of its vectors or, in LTV, of its matrix, the step falls back
    instead of solving the previous data."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    x = x_g + np.r_[0.01 * np.ones(6), np.zeros(6)]
    windows = [(), ()] if mode == "lti" else [(np.tile(x_g, (11, 1)), np.tile(u_g, (10, 1))),
                                              (np.tile(x, (11, 1)), np.tile(u_g, (10, 1)))]  # the window moves
    for refuse, said in ((lambda *data: 1, "exit flag 1"), (_raise_value_error, "ValueError")):
        mpc = MPC(dyn, N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode=mode, backend="osqp")
        mpc.control(x, *windows[0])
        ws = mpc._workspace
        ws.osqp = _Refusing(ws.osqp, refuse)
        u, info = mpc.control(x, *windows[1])
        assert info.fallback and info.status.startswith("update rejected") and said in info.status, info
        assert info.iterations == 0 and ws.vectors is None and ws.lin is None
        if mode == "lti":  # clipped LQR about the goal
            np.testing.assert_allclose(u, np.clip(u_g - mpc._K_goal @ (x - x_g), -arm.torque_limits,
                                                  arm.torque_limits))
        else:  # clipped LQR about the first knot of the window
            xs, us = windows[1]
            np.testing.assert_array_equal(u, mpc._fallback(x, xs[0], us[0]))


class _Refusing:
    """An OSQP solver whose data updates return ``refuse(*data)`` instead."""

    def __init__(self, solver, refuse):
        self._solver, self._refuse = solver, refuse

    def update_data_vec(self, *data):
        return self._refuse(*data)

    def update_data_mat(self, *data):
        return self._refuse(*data)

    def __getattr__(self, name):
        return getattr(self._solver, name)


def _raise_value_error(*data):
    raise ValueError("7")


def test_limits_are_checked_when_built(ur5_mpc):
    from armstack.models import LimitError
    from armstack.models.linear import LinearDynamics

    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    lo = np.r_[arm.reference_q - 0.1, -np.inf * np.ones(6)]
    hi = np.r_[arm.reference_q + 0.1, np.inf * np.ones(6)]
    bad = lo.copy()
    bad[3] = np.nan
    with pytest.raises(LimitError, match=r"x_lower\[3\]: expected a number \(or -inf for no lower bound\), got nan"):
        MPC(dyn, N=5, Q=Q, R=R, x_goal=x_g, u_goal=u_g, x_lower=bad, x_upper=hi)
    bad = hi.copy()
    bad[0] = lo[0] - 1.0
    with pytest.raises(LimitError, match=rf"x_lower\[0\] = {float(lo[0])!r} > x_upper\[0\] = {float(bad[0])!r}"):
        MPC(dyn, N=5, Q=Q, R=R, x_goal=x_g, u_goal=u_g, x_lower=lo, x_upper=bad)
    bad = lo.copy()
    bad[7] = np.inf
    with pytest.raises(LimitError, match=r"x_lower\[7\]: .* got inf"):
        MPC(dyn, N=5, Q=Q, R=R, x_goal=x_g, u_goal=u_g, x_lower=bad, x_upper=hi)
    with pytest.raises(ShapeError, match=r"x_upper: expected \(12,\), got \(6,\)"):
        MPC(dyn, N=5, Q=Q, R=R, x_goal=x_g, u_goal=u_g, x_lower=lo, x_upper=hi[:6])
    # Torque bounds come from the dynamics.
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]])
    with pytest.raises(LimitError, match=r"u_upper\[0\]: expected a number \(or inf for no upper bound\), got nan"):
        MPC(LinearDynamics(A, B, 0.1, [-1.0], [np.nan]), N=5, Q=np.eye(2), R=np.eye(1))
    with pytest.raises(LimitError, match=r"u_lower\[0\] = 2.0 > u_upper\[0\] = 1.0"):
        MPC(LinearDynamics(A, B, 0.1, [2.0], [1.0]), N=5, Q=np.eye(2), R=np.eye(1))
    with pytest.raises(LimitError, match=r"u_upper\[0\]: .* got -inf"):
        MPC(LinearDynamics(A, B, 0.1, [-np.inf], [-np.inf]), N=5, Q=np.eye(2), R=np.eye(1))


def test_unbounded_torque_means_no_bound(rng):
    """-inf/inf torque bounds (a linear model without limits) are "no bound":
    the MPC then equals finite-horizon LQR however large the state."""
    from armstack.models.linear import LinearDynamics

    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]])
    dyn = LinearDynamics(A, B, 0.1)
    mpc = MPC(dyn, N=20, Q=np.eye(2), R=np.eye(1))
    Ks, _ = finite_horizon(A, B, np.eye(2), np.eye(1), mpc.P, N=20)
    x = 100.0 * rng.standard_normal(2)
    u, info = mpc.control(x)
    assert info.status == "solved" and not info.bound_active
    np.testing.assert_allclose(u, -Ks[0] @ x, rtol=1e-5)


def test_a_qp_osqp_would_refuse_at_setup_is_an_error():
    """Hard limits 1e31 away from the goal cross once OSQP clips them to its
    infinity: the controller is not built, instead of failing every step."""
    from armstack.models import SolverError
    from armstack.models.linear import LinearDynamics

    dyn = LinearDynamics([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], 0.1, [-1.0], [1.0])
    with pytest.raises(SolverError, match=r"OSQP refused the QP at the goal x_goal = \[1e\+31, 0.0\]: .*state limit"):
        MPC(dyn, backend="osqp", N=5, Q=np.eye(2), R=np.eye(1), x_goal=[1e31, 0.0], x_lower=[-1.0, -np.inf], x_upper=[1.0, np.inf],
            soft_limits=False)


@pytest.mark.parametrize("limits", [None, "soft", "hard"])
def test_constraint_matrix_layout_and_in_place_ltv_update(ur5_mpc, rng, limits):
    """The block layout of the QP's constraint matrix (dynamics rows, torque
    rows, soft-limit rows): every A_k, B_k entry is structural, and an LTV
    step writes the Jacobians of its window into their blocks in place."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    N, nx, nu = 4, 12, 6
    kw = {}
    if limits is not None:
        kw = dict(x_lower=np.r_[arm.reference_q - 1.0, -np.inf * np.ones(6)],
                  x_upper=np.r_[arm.reference_q + 1.0, np.inf * np.ones(6)], soft_limits=limits == "soft")
    mpc = MPC(dyn, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", **kw, backend="osqp")
    ws = mpc.make_workspace()
    nnz = ws.constraint_matrix().nnz
    xs = x_g + 0.1 * rng.standard_normal((N + 1, nx))
    us = np.tile(u_g, (N, 1)) + rng.standard_normal((N, nu))
    mpc.update(mpc.initial_memory(), xs[0], xs, us, workspace=ws)
    assert ws.constraint_matrix().nnz == nnz, "the sparsity pattern is fixed"
    M = ws.constraint_matrix().toarray()
    fxs, fus = dyn.derivatives_along(xs, us)
    nX = (N + 1) * nx
    expected = np.zeros_like(M)
    expected[:nx, :nx] = np.eye(nx)
    for k in range(N):
        r = nx + k * nx
        expected[r : r + nx, k * nx : (k + 1) * nx] = fxs[k]
        expected[r : r + nx, (k + 1) * nx : (k + 2) * nx] = -np.eye(nx)
        expected[r : r + nx, nX + k * nu : nX + (k + 1) * nu] = fus[k]
    expected[nX : nX + N * nu, nX : nX + N * nu] = np.eye(N * nu)
    r, nS = nX + N * nu, (N * nx if limits == "soft" else 0)
    if limits is not None:
        rows = [(1.0, 1.0), (1.0, -1.0)] if nS else [(1.0, 0.0)]
        for sx, ss in rows:
            expected[r : r + N * nx, nx:nX] = sx * np.eye(N * nx)
            if nS:
                expected[r : r + N * nx, nX + N * nu :] = ss * np.eye(nS)
            r += N * nx
        if nS:
            expected[r : r + nS, nX + N * nu :] = np.eye(nS)
            r += nS
    assert M.shape == (r, nX + N * nu + nS)
    np.testing.assert_array_equal(M, expected)
    assert nnz == (N + 1) * nx + N * (nx * nx + nx * nu) + N * nu + (5 * nS if nS else (N * nx if limits else 0))


# ------------------------------------------------------ memory and workspace
def _closed_loop(mpc, dyn, x, steps, xs_ref, us_ref, *, memory=None, workspace=None):
    """(us [steps, nu], iterations [steps], memory) of ``steps`` MPC steps on the model."""
    us, iters = [], []
    memory = mpc.initial_memory() if memory is None else memory
    workspace = mpc.make_workspace() if workspace is None else workspace
    for _ in range(steps):
        u, info, memory = mpc.update(memory, x, xs_ref, us_ref, workspace=workspace)
        us.append(u)
        iters.append(info.iterations)
        x = dyn.step(x, u)
    return np.array(us), np.array(iters), memory


def test_two_runs_interleaved_each_with_its_workspace_equal_fresh_runs(ur5_mpc):
    """The step is a function of the memory: two runs of one MPC, stepped
    alternately, each give what a fresh MPC gives, bit for bit."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    kw = dict(N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", linearize_about="previous")
    xs_ref, us_ref = np.tile(x_g, (11, 1)), np.tile(u_g, (10, 1))
    starts = [x_g + np.r_[0.3 * np.ones(6), np.zeros(6)], x_g + np.r_[-0.2 * np.ones(6), 0.5 * np.ones(6)]]
    fresh = [_closed_loop(MPC(dyn, **kw), dyn, x, 30, xs_ref, us_ref)[0] for x in starts]
    mpc = MPC(dyn, **kw)
    runs = [{"x": x, "memory": mpc.initial_memory(), "workspace": mpc.make_workspace(), "us": []} for x in starts]
    for _ in range(30):
        for run in runs:
            u, _, run["memory"] = mpc.update(run["memory"], run["x"], xs_ref, us_ref, workspace=run["workspace"])
            run["us"].append(u)
            run["x"] = dyn.step(run["x"], u)
    for run, expected in zip(runs, fresh):
        np.testing.assert_array_equal(np.array(run["us"]), expected)


def test_control_after_reset_equals_a_fresh_mpc(ur5_mpc):
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    kw = dict(N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", linearize_about="previous")
    xs_ref, us_ref = np.tile(x_g, (11, 1)), np.tile(u_g, (10, 1))
    x0 = x_g + np.r_[0.3 * np.ones(6), np.zeros(6)]

    def run(mpc):
        x, us = x0.copy(), []
        for _ in range(20):
            u, _ = mpc.control(x, xs_ref, us_ref)
            us.append(u)
            x = dyn.step(x, u)
        return np.array(us)

    mpc = MPC(dyn, **kw)
    first = run(mpc)
    assert mpc.memory.solved
    mpc.reset()
    assert not mpc.memory.solved
    np.testing.assert_array_equal(run(mpc), first)
    np.testing.assert_array_equal(run(MPC(dyn, **kw)), first)


def test_memory_packs_into_one_vector_and_back(ur5_mpc):
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    mpc = MPC(dyn, N=5, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", linearize_about="previous")
    _, _, memory = _closed_loop(mpc, dyn, x_g + 0.1, 3, np.tile(x_g, (6, 1)), np.tile(u_g, (5, 1)))
    v = mpc.pack_memory(memory)
    assert v.shape == (mpc.memory_size,) == (2 + mpc.nz + mpc.n_con + 6 * 12 + 5 * 6,)
    back = mpc.unpack_memory(v)
    assert back.solved and back.rho == memory.rho
    for name in ("z", "y", "xbar", "ubar"):
        np.testing.assert_array_equal(getattr(back, name), getattr(memory, name), err_msg=name)
    with pytest.raises(ShapeError, match=rf"memory: expected \({mpc.memory_size},\), got \(3,\)"):
        mpc.unpack_memory(np.zeros(3))


def test_a_workspace_handed_another_runs_memory_is_set_up_from_it(ur5_mpc):
    """OSQP's adaptive rho is part of the memory.  A workspace that did not
    produce the memory it is given is set up again, with that memory's rho
    and dual solution: the run goes on as in its own workspace (to OSQP's
    tolerance), never from the other run's solver state."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    mpc = MPC(dyn, N=10, Q=1e3 * Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", linearize_about="previous",
              backend="osqp")
    xs_ref, us_ref = np.tile(x_g, (11, 1)), np.tile(u_g, (10, 1))
    x0 = x_g + np.r_[0.4 * np.ones(6), np.zeros(6)]
    us, _, memory = _closed_loop(mpc, dyn, x0, 40, xs_ref, us_ref)
    assert memory.rho != mpc.initial_memory().rho, "adaptive rho should have moved in this run"
    # Stop after 20 steps, continue in a workspace that served another run.
    half = _closed_loop(mpc, dyn, x0, 20, xs_ref, us_ref)[2]
    x = x0.copy()
    for u in us[:20]:
        x = dyn.step(x, u)
    other = mpc.make_workspace()
    _closed_loop(mpc, dyn, x_g - 0.3, 5, xs_ref, us_ref, workspace=other)
    other.follow(half)
    assert other.memory is half and other.solver._solver.get_settings().rho == half.rho
    rest, _, _ = _closed_loop(mpc, dyn, x, 20, xs_ref, us_ref, memory=half, workspace=other)
    np.testing.assert_allclose(rest, us[20:], rtol=0, atol=1e-4 * np.max(arm.torque_limits))


# ------------------------------------------- what a step sends to OSQP (LTV)
def _smooth_window_source(arm, dyn, x_g, u_g, M):
    """A moving reference (xs [M+1, nx], us [M, nu]) near x_g: a slow sine on every joint."""
    t = np.arange(M + 1) * dyn.dt
    xs = np.tile(x_g, (M + 1, 1))
    xs[:, : arm.nq] += 0.2 * np.sin(2 * t)[:, None]
    xs[:, arm.nq :] += 0.4 * np.cos(2 * t)[:, None]
    return xs, np.tile(u_g, (M, 1))


class _CountingDynamics:
    """Dynamics that count the knots ``linearize_along`` is asked for."""

    def __init__(self, dyn):
        self._dyn, self.knots = dyn, []

    def linearize_along(self, xs, us):
        self.knots.append(len(us))
        return self._dyn.linearize_along(xs, us)

    def __getattr__(self, name):
        return getattr(self._dyn, name)


def test_ltv_linearises_only_what_the_window_changed(ur5_mpc):
    """A constant window is linearised once (no matrix update afterwards); a
    window moved by one knot asks the model for that knot alone; a jump
    linearises the whole window again."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    N = 8
    counting = _CountingDynamics(dyn)
    mpc = MPC(counting, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv")
    xs, us = _smooth_window_source(arm, dyn, x_g, u_g, 40)
    x = xs[0].copy()
    for _ in range(3):  # constant window
        u, info = mpc.control(x, xs[: N + 1], us[:N])
        x = dyn.step(x, u)
    assert counting.knots == [N]
    held = mpc._workspace.lin
    for k in range(1, 4):  # moving window
        u, info = mpc.control(x, xs[k : k + N + 1], us[k : k + N])
        x = dyn.step(x, u)
    assert counting.knots == [N, 1, 1, 1] and mpc._workspace.lin is not held
    mpc.control(x, xs[20 : 20 + N + 1], us[20 : 20 + N])  # a jump
    assert counting.knots == [N, 1, 1, 1, N]


def test_ltv_matrix_and_defects_of_a_moved_window_are_those_of_the_window(ur5_mpc, rng):
    """After steps that reuse Jacobians (a window moved knot by knot), the
    constraint matrix OSQP holds is exactly the one built from the current
    window, and the dynamics rows of l = u are minus the defects
    f(xbar_k, ubar_k) - xbar_{k+1} (the model's step, to rounding)."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    N = 5
    mpc = MPC(dyn, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", backend="osqp")
    xs = x_g + 0.1 * rng.standard_normal((N + 4, 12))
    us = u_g + rng.standard_normal((N + 3, 6))
    ws = mpc.make_workspace()
    memory = mpc.initial_memory()
    for k in range(4):
        _, _, memory = mpc.update(memory, xs[k], xs[k : k + N + 1], us[k : k + N], workspace=ws)
    fresh = mpc.make_workspace()
    mpc.update(mpc.initial_memory(), xs[3], xs[3 : 3 + N + 1], us[3 : 3 + N], workspace=fresh)
    np.testing.assert_array_equal(ws.constraint_matrix().toarray(), fresh.constraint_matrix().toarray())
    fxs, fus = dyn.derivatives_along(xs[3 : 3 + N], us[3 : 3 + N])
    np.testing.assert_array_equal(ws.lin.ab, np.concatenate((fxs.reshape(N, -1), fus.reshape(N, -1)), axis=1))
    defects = np.array([dyn.step(xs[3 + k], us[3 + k]) - xs[4 + k] for k in range(N)])
    np.testing.assert_allclose(ws.lin.c, defects, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ws.vectors.l[12 : (N + 1) * 12], -ws.lin.c.ravel())


@pytest.mark.parametrize("mode", ["lti", "ltv"])
def test_sending_only_the_initial_state_rows_changes_nothing(ur5_mpc, mode):
    """A step that keeps its linearisation and reference sends only l and u
    with new initial-state rows; sending every vector again instead (a
    workspace that forgot them) gives the same torques, bit for bit, and so
    does regulating to the goal given as an explicit window (LTI)."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    N = 10
    window = (np.tile(x_g, (N + 1, 1)), np.tile(u_g, (N, 1)))
    x0 = x_g + np.r_[0.3 * np.ones(6), np.zeros(6)]

    def run(forget, explicit=True):
        mpc = MPC(dyn, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode=mode, backend="osqp")
        x, out = x0.copy(), []
        for _ in range(30):
            if forget:
                mpc._workspace.vectors = None
            u, _ = mpc.control(x, *(tuple(a.copy() for a in window) if explicit else ()))
            out.append(u)
            x = dyn.step(x, u)
        return np.array(out)

    kept = run(False)
    np.testing.assert_array_equal(run(True), kept)
    if mode == "lti":
        np.testing.assert_array_equal(run(False, explicit=False), kept)


def test_ltv_window_that_did_not_move_is_not_sent_again(ur5_mpc):
    """Skipping the matrix update of an unmoved window differs from sending
    it again (OSQP then re-equilibrates and refactorises the same matrix)
    only by rounding; OSQP's update and polish times are reported apart."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    N = 10
    window = (np.tile(x_g, (N + 1, 1)), np.tile(u_g, (N, 1)))
    x0 = x_g + np.r_[0.3 * np.ones(6), np.zeros(6)]

    def run(resend):
        mpc = MPC(dyn, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", backend="osqp")
        x, out, infos = x0.copy(), [], []
        for _ in range(30):
            if resend:
                mpc._workspace.lin = None
            u, info = mpc.control(x, *window)
            out.append(u)
            infos.append(info)
            x = dyn.step(x, u)
        return np.array(out), infos

    kept, infos = run(False)
    resent, infos_resent = run(True)
    np.testing.assert_allclose(kept, resent, rtol=0, atol=1e-9 * np.max(arm.torque_limits))
    assert [i.iterations for i in infos] == [i.iterations for i in infos_resent]
    for info in infos + infos_resent:
        assert info.update_time_s >= 0 and 0 <= info.polish_time_s <= info.solve_time_s


@pytest.mark.parametrize("limits, names", [
    (None, ["initial_state", "dynamics", "torque"]),
    ("soft", ["initial_state", "dynamics", "torque", "state_lower", "state_upper", "slack"]),
    ("hard", ["initial_state", "dynamics", "torque", "state"]),
])
def test_constraint_rows_are_a_list_of_named_blocks(ur5_mpc, limits, names):
    """The OSQP rows are stacked blocks (a new kind of constraint is one more
    block), covering every row once, in order."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    kw = {}
    if limits:
        kw = dict(x_lower=np.r_[arm.reference_q - 1, -np.inf * np.ones(6)], x_upper=np.r_[arm.reference_q + 1,
                  np.inf * np.ones(6)], soft_limits=limits == "soft")
    mpc = MPC(dyn, N=4, Q=Q, R=R, x_goal=x_g, u_goal=u_g, **kw, backend="osqp")
    assert [b.name for b in mpc.row_blocks] == names
    starts = np.cumsum([0] + [b.size for b in mpc.row_blocks])
    assert [b.start for b in mpc.row_blocks] == list(starts[:-1]) and starts[-1] == mpc.n_con
    sizes = {"initial_state": 12, "dynamics": 4 * 12, "torque": 4 * 6}
    assert all(b.size == sizes.get(b.name, 4 * 12) for b in mpc.row_blocks)
    assert "torque bound of step 1, joint 2" in mpc._row_name(mpc.row_blocks[2].start + 8)
    if limits:
        assert "state limit of knot 2, state 3" in mpc._row_name(mpc.row_blocks[3].start + 15)


@pytest.mark.parametrize("backend", ["osqp", "dense"])
def test_ltv_about_the_previous_plan_starts_from_the_measured_state(ur5_mpc, backend):
    """With no plan to shift (a run's first step), LTV about the previous plan
    linearises about the measured state held: the first knot's prediction is
    the model's own step from x (the step is affine in u at fixed x, so exactly),
    where a linearisation about the goal, 0.8 rad away, mispredicts it."""
    arm, dyn, x_g, u_g, Q, R = ur5_mpc
    x = x_g + np.r_[0.8 * np.ones(6), np.zeros(6)]
    errors = {}
    for about in ("previous", "reference"):
        mpc = MPC(dyn, N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", linearize_about=about, backend=backend)
        u, info = mpc.control(x)
        assert info.status == "solved" and not info.fallback
        errors[about] = float(np.abs(mpc.predicted_state(1) - dyn.step(x, u)).max())
    assert errors["previous"] < 1e-9, errors
    assert errors["reference"] > 1e-3, errors
