"""The condensed (dense, DAQP) MPC QP: condensing against a brute-force
construction, and solutions against OSQP on the sparse states-and-controls QP
of ``stack.mpc`` (same cost, bounds and soft limits), against finite-horizon
LQR where no bound is active, and its failure statuses."""

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from armstack.models.errors import LimitError, ShapeError
from armstack.stack.qp import DenseQP, auto_backend, bound_activity, condense
from armstack.stack.lqr import dlqr, finite_horizon

N = 20
TOL_U = 1e-6  # N·m: the dense u_0 against OSQP's at eps 1e-9 with polishing
# polish_refine_iter: the default 3 refinement steps leave the polished u_0 up to 1e-6 N·m off here.
OSQP_TIGHT = dict(verbose=False, eps_abs=1e-9, eps_rel=1e-9, polishing=True, polish_refine_iter=50,
                  max_iter=200000)


# ------------------------------------------------------------------ problems
@pytest.fixture(scope="module")
def ur5(ur5_regulation):
    """The UR5 LTI problem (the shared regulation problem, tests/conftest.py):
    Q = diag(100 I, I), R = 0.01 I, P from the DARE, torque bounds about the
    gravity torque at the reference posture."""
    s = ur5_regulation
    arm, dyn, x_g, u_g, Q, R = s["arm"], s["dyn"], s["x_g"], s["u_g"], s["Q"], s["R"]
    A, B = dyn.derivatives(x_g, u_g)
    _, P = dlqr(A, B, Q, R)
    return dict(arm=arm, dyn=dyn, x_g=x_g, u_g=u_g, A=A, B=B, Q=Q, R=R, P=P,
                u_lo=dyn.u_lower - u_g, u_hi=dyn.u_upper - u_g)


def ltv_window(p, rng, scale=0.3):
    """A linearisation window about a perturbed posture: (As, Bs, cs, xbar, ubar)."""
    arm, dyn = p["arm"], p["dyn"]
    q = p["x_g"][: arm.nq] + scale * rng.uniform(-1, 1, arm.nq)
    xbar = np.tile(np.r_[q, np.zeros(arm.nv)], (N + 1, 1))
    xbar[:, arm.nq:] = 0.2 * rng.uniform(-1, 1, arm.nv)
    ubar = np.tile(arm.gravity(q), (N, 1))
    As, Bs = dyn.derivatives_along(xbar, ubar)
    cs = np.array([dyn.step(xbar[k], ubar[k]) for k in range(N)]) - xbar[1:]
    return As, Bs, cs, xbar, ubar


def sparse_osqp(As, Bs, cs, Q, R, P, x0, u_lo, u_hi, x_lo=None, x_hi=None, *, soft=True, rho=1e4, rho1=1e3,
                rx=None, ru=None):
    """The QP of ``stack.mpc`` in its sparse layout, solved by OSQP at eps 1e-9 with polishing
    (at eps 1e-12 when polishing fails).

    Decision vector z = [dx_0 .. dx_N | du_0 .. du_{N-1} | s_1 .. s_N] (slacks with soft
    limits).  Returns (du [N, nu], dx [N+1, nx], OSQP result).
    """
    Nh, nx, nu = Bs.shape
    nX, nU = (Nh + 1) * nx, Nh * nu
    limits = x_lo is not None
    nS = Nh * nx if (limits and soft) else 0
    rx = np.zeros((Nh + 1, nx)) if rx is None else rx
    ru = np.zeros((Nh, nu)) if ru is None else ru
    blocks = [sp.kron(sp.eye(Nh), Q), P, sp.kron(sp.eye(Nh), R)] + ([rho * sp.eye(nS)] if nS else [])
    Pm = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
    q = np.concatenate([(-(rx[:Nh] @ Q)).ravel(), -(P @ rx[Nh]), (-(ru @ R)).ravel(), rho1 * np.ones(nS)])
    Ax = sp.lil_matrix((nX, nX))
    Bu = sp.lil_matrix((nX, nU))
    for i in range(nx):
        Ax[i, i] = 1.0
    for k in range(Nh):
        r = slice((k + 1) * nx, (k + 2) * nx)
        Ax[r, k * nx:(k + 1) * nx] = As[k]
        Ax[r, (k + 1) * nx:(k + 2) * nx] = -np.eye(nx)
        Bu[r, k * nu:(k + 1) * nu] = Bs[k]
    rows = [sp.hstack([Ax, Bu, sp.csr_matrix((nX, nS))]),
            sp.hstack([sp.csr_matrix((nU, nX)), sp.eye(nU), sp.csr_matrix((nU, nS))])]
    lo = [np.r_[x0, -cs.ravel()], np.broadcast_to(u_lo, (Nh, nu)).ravel()]
    hi = [np.r_[x0, -cs.ravel()], np.broadcast_to(u_hi, (Nh, nu)).ravel()]
    if limits:
        xl = np.broadcast_to(x_lo, (Nh, nx)).ravel()
        xh = np.broadcast_to(x_hi, (Nh, nx)).ravel()
        Xk = sp.hstack([sp.csr_matrix((Nh * nx, nx)), sp.eye(Nh * nx), sp.csr_matrix((Nh * nx, nU))])
        if nS:
            S = sp.eye(nS)
            rows += [sp.hstack([Xk, S]), sp.hstack([Xk, -S]), sp.hstack([sp.csr_matrix((nS, nX + nU)), S])]
            lo += [xl, -np.inf * np.ones(nS), np.zeros(nS)]
            hi += [np.inf * np.ones(nS), xh, np.inf * np.ones(nS)]
        else:
            rows.append(Xk)
            lo.append(xl)
            hi.append(xh)
    Am, lo, hi = sp.vstack(rows, format="csc"), np.concatenate(lo), np.concatenate(hi)
    solver = osqp.OSQP()
    solver.setup(Pm, q, Am, lo, hi, **OSQP_TIGHT)
    res = solver.solve(raise_error=False)
    if res.info.status_polish != 1:
        # Unpolished, ADMM's u_0 is only within ~1e-6 N·m at eps 1e-9: take it to 1e-12.
        solver = osqp.OSQP()
        tighter = {**OSQP_TIGHT, "eps_abs": 1e-12, "eps_rel": 1e-12, "max_iter": 10**6}
        solver.setup(Pm, q, Am, lo, hi, **tighter)
        res = solver.solve(raise_error=False)
    du = res.x[nX:nX + nU].reshape(Nh, nu) if res.x is not None else None
    dx = res.x[:nX].reshape(Nh + 1, nx) if res.x is not None else None
    return du, dx, res


def states(p, rng, n):
    """n states about the goal: half small (no bound active), half large (torque bounds active)."""
    arm = p["arm"]
    scale = np.where(np.arange(n) % 2 == 0, 0.02, 1.2)[:, None]
    dq = scale * rng.uniform(-1, 1, (n, arm.nq))
    dv = scale * rng.uniform(-1, 1, (n, arm.nv))
    return np.hstack([dq, dv])


def brute_force(As, Bs, cs, Q, R, P, x0, rx, ru):
    """Su, H, g, xf by their definitions: products of the A_k, dense block matrices."""
    Nh, nx, nu = Bs.shape
    Su = np.zeros((Nh * nx, Nh * nu))
    for k in range(1, Nh + 1):
        for j in range(k):
            M = Bs[j]
            for m in range(j + 1, k):
                M = As[m] @ M
            Su[(k - 1) * nx:k * nx, j * nu:(j + 1) * nu] = M
    xf = [x0]
    for k in range(Nh):
        xf.append(As[k] @ xf[-1] + cs[k])
    xf = np.array(xf)
    Qb = sp.block_diag([Q] * (Nh - 1) + [P]).toarray()
    Rb = np.kron(np.eye(Nh), R)
    H = Su.T @ Qb @ Su + Rb
    g = Su.T @ Qb @ (xf[1:] - rx[1:]).ravel() - Rb @ ru.ravel()
    return Su, H, g, xf


# ------------------------------------------------------------ condensing
def test_condensed_matrices_equal_brute_force(rng):
    Nh, nx, nu = 7, 5, 3
    As = np.eye(nx) + 0.3 * rng.standard_normal((Nh, nx, nx))
    Bs = rng.standard_normal((Nh, nx, nu))
    cs = rng.standard_normal((Nh, nx))
    L = rng.standard_normal((nx, nx))
    Q, P = L @ L.T, 2 * np.eye(nx) + 0.1 * (L + L.T) @ (L + L.T)
    M = rng.standard_normal((nu, nu))
    R = M @ M.T + 0.5 * np.eye(nu)
    x0, rx, ru = rng.standard_normal(nx), rng.standard_normal((Nh + 1, nx)), rng.standard_normal((Nh, nu))
    c = condense(As, Bs, Q, R, P, x0=x0, cs=cs, rx=rx, ru=ru)
    Su, H, g, xf = brute_force(As, Bs, cs, Q, R, P, x0, rx, ru)
    scale = np.abs(H).max()
    assert np.allclose(c.Su, Su, rtol=0, atol=1e-12 * np.abs(Su).max()), "Su differs from the A_k products"
    assert np.allclose(c.H, H, rtol=0, atol=1e-12 * scale), "H differs from Su' Qb Su + Rb"
    assert np.array_equal(c.H, c.H.T)
    assert np.allclose(c.g, g, rtol=0, atol=1e-12 * np.abs(g).max()), \
        "g differs from Su' Qb (xf - rX) - Rb rU"
    assert np.allclose(c.xf, xf, rtol=0, atol=1e-12 * np.abs(xf).max())


def test_unconstrained_solution_is_minus_H_inverse_g(rng):
    """The Riccati factor DAQP is given represents H and g: with no bound, U = -H^-1 g."""
    Nh, nx, nu = 6, 4, 2
    As = np.eye(nx) + 0.2 * rng.standard_normal((Nh, nx, nx))
    Bs = rng.standard_normal((Nh, nx, nu))
    cs = rng.standard_normal((Nh, nx))
    Q, R, P = np.diag(rng.uniform(0.5, 2, nx)), np.diag(rng.uniform(0.1, 1, nu)), 3 * np.eye(nx)
    x0, rx, ru = rng.standard_normal(nx), rng.standard_normal((Nh + 1, nx)), rng.standard_normal((Nh, nu))
    qp = DenseQP(N=Nh, Q=Q, R=R, P=P, A=As, B=Bs, u_lower=np.full(nu, -np.inf), u_upper=np.full(nu, np.inf),
                 mode="ltv")
    assert qp.update(x0, rx=rx, ru=ru, cs=cs, As=As, Bs=Bs) is None
    sol = qp.solve()
    Su, H, g, xf = brute_force(As, Bs, cs, Q, R, P, x0, rx, ru)
    U = -np.linalg.solve(H, g)
    assert sol.status == "solved"
    assert np.allclose(sol.du.ravel(), U, rtol=1e-9, atol=1e-9)
    assert np.allclose(sol.dx[1:].ravel(), Su @ U + xf[1:].ravel(), rtol=1e-9, atol=1e-9)
    const = sum(0.5 * xf[k] @ W @ xf[k] - rx[k] @ W @ xf[k]
                for k, W in enumerate([Q] * Nh + [P]))
    assert sol.objective == pytest.approx(0.5 * U @ H @ U + g @ U + const, rel=1e-9)


# ------------------------------------------------------- against OSQP
class _Tally:
    """The dense solution of each state against OSQP's: u0 within TOL_U, the
    same objective; the worst u0 error and how many states had active bounds."""

    def __init__(self):
        self.worst, self.active, self.free = 0.0, 0, 0

    def check(self, sol, du, res, where: str) -> None:
        assert res.info.status == "solved" and sol.status == "solved", (where, res.info.status, sol.status)
        err = float(np.abs(sol.du[0] - du[0]).max())
        assert err <= TOL_U, f"{where}: dense u0 {sol.du[0]} vs OSQP {du[0]} ({err:.2e})"
        assert sol.objective == pytest.approx(res.info.obj_val, rel=1e-7, abs=1e-7)
        self.worst = max(self.worst, err)
        busy = bool(np.any(sol.u_active) or np.any(sol.x_active))
        self.active += busy
        self.free += not busy


def _compare_lti(p, rng, n, x_lo=None, x_hi=None, soft=True):
    qp = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_lo"], u_upper=p["u_hi"],
                 x_lower=x_lo, x_upper=x_hi, soft=soft)
    As = np.broadcast_to(p["A"], (N, *p["A"].shape))
    Bs = np.broadcast_to(p["B"], (N, *p["B"].shape))
    cs = np.zeros((N, p["A"].shape[0]))
    tally = _Tally()
    for x0 in states(p, rng, n):
        assert qp.update(x0) is None
        sol = qp.solve()
        du, dx, res = sparse_osqp(As, Bs, cs, p["Q"], p["R"], p["P"], x0, p["u_lo"], p["u_hi"], x_lo, x_hi,
                                  soft=soft)
        tally.check(sol, du, res, f"x0 = {x0.tolist()}")
    return tally.worst, tally.active, tally.free


@pytest.mark.slow
@pytest.mark.parametrize("soft, x_lo, x_hi, n", [
    pytest.param(True, (-0.3, -0.8), (0.4, 0.8), 30, marks=pytest.mark.slow, id="soft"),
    pytest.param(False, (-1.5, -3.0), (1.5, 3.0), 40, id="hard")])
def test_lti_joint_limits_equal_osqp(ur5, rng, soft, x_lo, x_hi, n):
    """Joint position and velocity limits about the goal, tight enough to bind (soft and hard)."""
    nq = ur5["arm"].nq
    x_lo = np.r_[x_lo[0] * np.ones(nq), x_lo[1] * np.ones(nq)]
    x_hi = np.r_[x_hi[0] * np.ones(nq), x_hi[1] * np.ones(nq)]
    worst, active, free = _compare_lti(ur5, rng, n, x_lo, x_hi, soft=soft)
    assert active >= 10


def _compare_ltv(p, rng, n, pos_limit=None):
    """n states, a new linearisation window every 20; optional soft position
    limits |q - q_g| <= pos_limit (deviation bounds shifted per window)."""
    nq = p["arm"].nq
    As, Bs, cs, xbar, ubar = ltv_window(p, rng)
    if pos_limit is None:
        lim_lo = lim_hi = None
    else:
        lim_lo = np.r_[-pos_limit * np.ones(nq), np.full(nq, -np.inf)] + p["x_g"]
        lim_hi = np.r_[pos_limit * np.ones(nq), np.full(nq, np.inf)] + p["x_g"]
    qp = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=As, B=Bs, u_lower=p["u_lo"], u_upper=p["u_hi"],
                 mode="ltv", x_lower=None if lim_lo is None else lim_lo - p["x_g"],
                 x_upper=None if lim_hi is None else lim_hi - p["x_g"])
    tally = _Tally()
    for i, x0 in enumerate(states(p, rng, n)):
        if i % 20 == 0:
            As, Bs, cs, xbar, ubar = ltv_window(p, rng)
        u_lo, u_hi = p["dyn"].u_lower - ubar, p["dyn"].u_upper - ubar
        x_lo = None if lim_lo is None else lim_lo - xbar[1:]
        x_hi = None if lim_hi is None else lim_hi - xbar[1:]
        rx = p["x_g"] - xbar
        assert qp.update(x0, rx=rx, u_lower=u_lo, u_upper=u_hi, x_lower=x_lo, x_upper=x_hi, As=As, Bs=Bs,
                         cs=cs) is None
        sol = qp.solve()
        du, dx, res = sparse_osqp(As, Bs, cs, p["Q"], p["R"], p["P"], x0, u_lo, u_hi, x_lo, x_hi, rx=rx)
        tally.check(sol, du, res, f"state {i}, x0 = {x0.tolist()}")
    return tally.worst, tally.active, tally.free


@pytest.mark.parametrize("mode", ["lti", pytest.param("ltv", marks=pytest.mark.slow)])
def test_u0_equals_osqp_on_200_states(ur5, rng, mode):
    worst, active, free = (_compare_lti if mode == "lti" else _compare_ltv)(ur5, rng, 200)
    assert active >= 50 and free >= 50, f"{active} states with active bounds, {free} without"


@pytest.mark.slow
def test_ltv_soft_position_limits_equal_osqp(ur5, rng):
    worst, active, free = _compare_ltv(ur5, rng, 30, pos_limit=0.5)
    assert active >= 10


def test_dense_equals_stack_mpc_osqp_backend(ur5, rng):
    """Today's ``stack.mpc.MPC`` (OSQP, tight eps) and the dense QP give the same torque."""
    from armstack.stack.mpc import MPC

    p = ur5
    arm = p["arm"]
    x_lo = np.r_[arm.position_lower, -arm.velocity_limits]
    x_hi = np.r_[arm.position_upper, arm.velocity_limits]
    mpc = MPC(p["dyn"], N=N, Q=p["Q"], R=p["R"], P=p["P"], x_goal=p["x_g"], u_goal=p["u_g"],
              x_lower=x_lo, x_upper=x_hi, backend="osqp", osqp_settings=dict(eps_abs=1e-9, eps_rel=1e-9))
    qp = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_lo"], u_upper=p["u_hi"],
                 x_lower=x_lo - p["x_g"], x_upper=x_hi - p["x_g"])
    for dx0 in states(p, rng, 20):
        x = p["x_g"] + dx0
        u_osqp, info = mpc.control(x)
        qp.update(x - p["x_g"])
        sol = qp.solve()
        u_dense = np.clip(p["u_g"] + sol.du[0], p["dyn"].u_lower, p["dyn"].u_upper)
        assert info.status == "solved" and sol.status == "solved"
        assert np.abs(u_dense - u_osqp).max() <= TOL_U, (x.tolist(), u_dense, u_osqp)


# ------------------------------------------------------- against LQR
@pytest.mark.parametrize("mode", ["lti", "ltv"])
def test_no_bound_active_u0_equals_finite_horizon_lqr(ur5, rng, mode):
    p = ur5
    if mode == "lti":
        As = np.broadcast_to(p["A"], (N, *p["A"].shape))
        Bs = np.broadcast_to(p["B"], (N, *p["B"].shape))
    else:
        As, Bs, _, _, _ = ltv_window(p, rng)
    Ks, _ = finite_horizon(As, Bs, p["Q"], p["R"], p["P"])
    qp = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=As, B=Bs, u_lower=p["u_lo"], u_upper=p["u_hi"],
                 mode=mode)
    for x0 in 1e-3 * rng.uniform(-1, 1, (20, p["A"].shape[0])):
        qp.update(x0)
        sol = qp.solve()
        assert sol.status == "solved" and not sol.u_active.any()
        assert np.allclose(sol.du[0], -Ks[0] @ x0, rtol=1e-8, atol=1e-10), \
            (x0.tolist(), sol.du[0], -Ks[0] @ x0)


# ------------------------------------------------------------ failures
def test_infeasible_hard_state_bounds_are_reported_never_solved(ur5):
    p = ur5
    nq = p["arm"].nq
    x_lo = np.r_[np.full(nq, -np.inf), -0.1 * np.ones(nq)]
    x_hi = np.r_[np.full(nq, np.inf), 0.1 * np.ones(nq)]
    qp = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_lo"], u_upper=p["u_hi"],
                 x_lower=x_lo, x_upper=x_hi, soft=False)
    # 3 rad/s at every joint: the torque bounds cannot bring it within 0.1 rad/s in one step.
    x0 = np.r_[np.zeros(nq), 3.0 * np.ones(nq)]
    qp.update(x0)
    sol = qp.solve()
    assert sol.status == "primal infeasible" and not sol.solved
    assert np.isnan(sol.objective) and not sol.du.any()
    # The same state with soft limits is solved, violating them.
    soft = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_lo"],
                   u_upper=p["u_hi"], x_lower=x_lo, x_upper=x_hi, soft=True)
    soft.update(x0)
    s = soft.solve()
    assert s.status == "solved" and s.slack.max() > 1.0
    # After the failure, a feasible state is solved again.
    qp.update(np.zeros(2 * nq))
    assert qp.solve().status == "solved"


def test_iteration_limit_is_reported(ur5):
    p = ur5
    qp = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_lo"], u_upper=p["u_hi"],
                 max_iter=2)
    nq = p["arm"].nq
    # Saturates many torques: more than 2 working-set changes.
    qp.update(np.r_[1.2 * np.ones(nq), np.zeros(nq)])
    sol = qp.solve()
    assert sol.status == "maximum iterations reached" and not sol.solved
    assert np.isnan(sol.objective)


def test_bad_step_data_are_rejected_not_solved(ur5):
    p = ur5
    qp = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_lo"], u_upper=p["u_hi"],
                 mode="ltv")
    nx = p["A"].shape[0]
    x0 = np.zeros(nx)
    x0[3] = np.nan
    why = qp.update(x0)
    assert why == "non-finite x0[3] = nan"
    assert qp.solve().status == "update rejected: non-finite x0[3] = nan"
    bounded = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_lo"],
                      u_upper=p["u_hi"], x_lower=-np.ones(nx), x_upper=np.ones(nx))
    why = bounded.update(np.full(nx, 1e33))
    assert why.startswith("bounds [")
    assert "lie beyond DAQP's infinity 1e+30 (row 120: state bound of knot 1" in why
    u_lo = np.tile(p["u_lo"], (N, 1))
    u_lo[4, 2] = p["u_hi"][2] + 1
    assert qp.update(np.zeros(nx), u_lower=u_lo).startswith("u_lower[4, 2] = ")
    As = np.broadcast_to(p["A"], (N, nx, nx)).copy()
    As[2, 1, 1] = np.inf
    assert qp.update(np.zeros(nx), As=As) == "non-finite dynamics entry As[2, 1, 1] = inf"
    sol = qp.solve()
    assert sol.status.startswith("update rejected: non-finite dynamics") and not sol.solved
    # Nothing was loaded: a solve without a new update is refused too.
    assert qp.update(np.zeros(nx)) is None and qp.solve().solved
    assert qp.solve().status == "update rejected: no update since the last solve"


def test_shape_and_pattern_errors(ur5):
    p = ur5
    nq = p["arm"].nq
    qp = DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_lo"], u_upper=p["u_hi"],
                 x_lower=np.r_[-np.ones(nq), np.full(nq, -np.inf)],
                 x_upper=np.r_[np.ones(nq), np.full(nq, np.inf)])
    with pytest.raises(ShapeError, match="x0: expected"):
        qp.update(np.zeros(3))
    with pytest.raises(ShapeError, match="rx: expected"):
        qp.update(np.zeros(2 * nq), rx=np.zeros((N, 2 * nq)))
    with pytest.raises(LimitError,
                       match=r"x_lower/x_upper\[0, 6\] = \[-1.0, 1.0\]: a bound on an entry that had none"):
        qp.update(np.zeros(2 * nq), x_lower=-np.ones(2 * nq), x_upper=np.ones(2 * nq))
    with pytest.raises(ValueError, match="mode='ltv' only"):
        qp.update(np.zeros(2 * nq), As=p["A"])
    with pytest.raises(LimitError, match="u_lower"):
        DenseQP(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_hi"] + 1,
                u_upper=p["u_hi"])


# ------------------------------------------------------------ warm start
def test_warm_start_from_multipliers_reproduces_the_solution(ur5):
    p = ur5
    nq = p["arm"].nq
    kw = dict(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=p["A"], B=p["B"], u_lower=p["u_lo"], u_upper=p["u_hi"])
    x0 = np.r_[1.0 * np.ones(nq), -0.5 * np.ones(nq)]
    a = DenseQP(**kw)
    a.update(x0)
    cold = a.solve()
    assert cold.iterations > 3 and cold.u_active.any()
    b = DenseQP(**kw)
    b.warm_start(cold.lam)
    b.update(x0)
    warm = b.solve()
    assert warm.iterations < cold.iterations
    assert np.allclose(warm.du, cold.du, rtol=0, atol=1e-9)
    a.update(x0)  # a keeps its own working set
    assert a.solve().iterations <= 1
    a.reset()
    a.update(x0)
    assert a.solve().iterations == cold.iterations


def test_bound_activity():
    act = bound_activity([[-1.0, 0.0, 1.0 - 1e-8, 5.0]], [-1.0, -1.0, -np.inf, -np.inf],
                         [1.0, 1.0, 1.0, np.inf])
    assert act.tolist() == [[-1, 0, 1, 0]]


def test_auto_backend_is_dense_where_measured_faster_and_osqp_beyond():
    for robot_nu, nx, horizons in ((6, 12, (10, 20, 40, 80, 120, 240)), (7, 14, (10, 20, 40, 80, 120))):
        for Nh in horizons:
            for rows in (0, Nh * nx):
                assert auto_backend(N=Nh, nu=robot_nu, n_state_rows=rows) == "dense", (Nh, robot_nu, rows)
    assert auto_backend(N=240, nu=7) == "osqp"  # Panda LTV: 65 ms dense against 75 ms OSQP, near the crossover
    assert auto_backend(N=200, nu=6, n_state_rows=200 * 12 * 3) == "osqp"  # beyond the largest row matrix
    with pytest.raises(ValueError, match="n_state_rows"):
        auto_backend(N=10, nu=6, n_state_rows=-1)


# ------------------------------------------------------------ row screening
def knot_problem(p, rng, m=30):
    """An LTV window with m random knot rows a knot (a third soft), their bounds
    set so that a perturbed start meets some of them: (kw, data, knot)."""
    from armstack.stack.qp import KnotRows

    As, Bs, cs, xbar, ubar = ltv_window(p, rng)
    nx = As.shape[1]
    soft = np.arange(m) % 3 == 0
    kw = dict(N=N, Q=p["Q"], R=p["R"], P=p["P"], A=As, B=Bs, mode="ltv", u_lower=p["u_lo"], u_upper=p["u_hi"],
              knot_rows=[KnotRows("random", m, soft, np.where(soft, 1e4, 1.0))])
    G = rng.standard_normal((N, m, nx))
    h = 1.0 + 2.0 * rng.uniform(size=(N, m))
    x0 = np.r_[0.4 * rng.uniform(-1, 1, nx // 2), 0.4 * rng.uniform(-1, 1, nx // 2)]
    return kw, dict(As=As, Bs=Bs, cs=cs), (x0, G, h)


@pytest.mark.parametrize("screen", [0.1, 0.0])
def test_screened_knot_rows_solve_the_whole_qp(ur5, rng, screen):
    """Screening changes which rows DAQP is given, never the answer: u, the
    objective and the multipliers equal those of the QP with every row
    (screen=None), with rows active; at screen 0 no row starts in the QP and
    every active one joins by the check at the solution (more solves)."""
    from armstack.stack.qp import DenseQP

    more_solves = active = 0
    for _ in range(6):
        kw, data, (x0, G, h) = knot_problem(ur5, rng)
        full, screened = DenseQP(screen=None, **kw), DenseQP(screen=screen, **kw)
        for qp in (full, screened):
            assert qp.update(x0, knot=(G, h), **data) is None
        a, b = full.solve(), screened.solve()
        assert a.solved and b.solved and a.qp_knot_rows == N * 30
        assert b.qp_knot_rows < a.qp_knot_rows
        np.testing.assert_allclose(b.du, a.du, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.objective, a.objective, rtol=1e-10)
        np.testing.assert_allclose(b.lam, a.lam, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(b.knot_values, a.knot_values, rtol=0, atol=1e-9)
        hard = ~np.broadcast_to(np.arange(30) % 3 == 0, (N, 30))
        assert (b.knot_values[hard] <= 1e-7).all()
        active += int(np.count_nonzero(np.abs(a.knot_values) < 1e-7))
        more_solves += b.solves > 1
    assert active > 10  # rows were in play
    if screen == 0.0:
        assert more_solves == 6


def test_screening_follows_the_warm_start_not_the_history(ur5, rng):
    """A screened QP that takes another's multipliers (``warm_start``) solves
    the next step as that QP does: the working rows are a function of the
    step's data and the warm start, not of what the QP solved before."""
    from armstack.stack.qp import DenseQP

    kw, data, (x0, G, h) = knot_problem(ur5, rng)
    a = DenseQP(**kw)
    steps = []
    for i in range(4):  # the window's rows move: the bounds and the start change a step
        steps.append((x0 * (1 - 0.2 * i), G, h * (1 + 0.1 * i)))
    sols = []
    for x, Gi, hi in steps:
        assert a.update(x, knot=(Gi, hi), **data) is None
        sols.append(a.solve())
    assert all(s.solved for s in sols)
    b = DenseQP(**kw)
    b.update(*steps[0][:1], knot=steps[0][1:], **data)
    b.solve()  # b's own history: one step, then the warm start of a's third
    b.warm_start(sols[2].lam)
    x, Gi, hi = steps[3]
    assert b.update(x, knot=(Gi, hi), **data) is None
    c = b.solve()
    np.testing.assert_allclose(c.du, sols[3].du, rtol=0, atol=1e-12)
    assert c.qp_knot_rows == sols[3].qp_knot_rows and c.iterations == sols[3].iterations


def test_screened_qp_through_growing_and_shrinking_working_rows(ur5, rng):
    """A run whose working rows grow past the slots, then stay few for long
    enough that the slots shrink, then grow again: every step equals the QP
    given every row."""
    from armstack.stack.qp import DenseQP

    kw, data, (x0, G, h) = knot_problem(ur5, rng)
    full, screened = DenseQP(screen=None, **kw), DenseQP(**kw)
    grown = set()
    for scale in [1.0, 1.0] + [0.02] * 25 + [1.0, 0.5]:
        for qp in (full, screened):
            assert qp.update(scale * x0, knot=(G, h), **data) is None
        a, b = full.solve(), screened.solve()
        assert a.solved and b.solved
        np.testing.assert_allclose(b.du, a.du, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.objective, a.objective, rtol=1e-10)
        grown.add(b.qp_knot_rows > 16)
    assert grown == {True, False}
