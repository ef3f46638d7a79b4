"""Torque-limited model-predictive control on OSQP.

At every control step, with the measured state x, solve over N steps

    minimise    sum_{k<N} (dx_k - rx_k)' Q (dx_k - rx_k) + (du_k - ru_k)' R (du_k - ru_k)
                + (dx_N - rx_N)' P (dx_N - rx_N) + rho sum |s|² + rho1 sum s
    subject to  dx_0 = x - xbar_0
                dx_{k+1} = A_k dx_k + B_k du_k + c_k,       c_k = f(xbar_k, ubar_k) - xbar_{k+1}
                u_lower - ubar_k <= du_k <= u_upper - ubar_k                (hard torque bounds)
                x_lower - xbar_k - s_k <= dx_k <= x_upper - xbar_k + s_k,  s_k >= 0
                                                             (optional joint limits, soft)

in deviations dx = x - xbar, du = u - ubar from a linearisation trajectory
(xbar, ubar) -- the goal equilibrium, once (``mode="lti"``), or, at every step
(``mode="ltv"``), the reference window or the shifted previous solution
(``linearize_about``) -- with (A_k, B_k) the exact Jacobians of the discrete
model; (rx, ru) is the reference expressed in the same deviations.  Apply
u = ubar_0 + du_0, shift, repeat.

The QP is built once with a fixed sparsity pattern.  Decision vector:

    z = [dx_0 .. dx_N | du_0 .. du_{N-1} | s_1 .. s_N]     ((N+1) nx + N nu (+ N nx))

Constraint rows: (N+1) nx equalities (initial state, dynamics), N nu torque
bounds, then with joint limits 2 N nx soft-limit rows and N nx slack bounds.
``P`` is upper triangular CSC.  Each step only updates OSQP's vectors
(q, l, u) -- or just l, u, whose initial-state rows alone change while the
linearisation and the reference stay put -- and, in LTV, the values of A
through one precomputed map from the (A_k, B_k) blocks to CSC positions; it
warm-starts OSQP from the shifted previous solution.

An LTV linearisation costs one derivative pass (``linearize_along`` of the
dynamics: the Jacobians and the next states f(xbar_k, ubar_k) that give the
defects c_k, without a separate ``step``; an arm's come from the ABA
derivatives' accelerations, equal to ``step``'s to rounding).  The workspace
remembers the linearisation its solver holds: a window equal to it (a
constant reference, regulation) sends no matrix at all -- OSQP unscales,
re-equilibrates and refactorises on every matrix update, so skipping an
identical one changes the solution only at the rounding level -- and a
window moved by one knot (tracking) takes N-1 of its N Jacobians from the
previous step.  The steps call OSQP's compiled solver directly (its Python
``solve`` builds a result object of every info field).

What a run carries from one step to the next -- the previous primal and
dual solution, the linearisation trajectory, OSQP's step size rho (adaptive
rho changes it) and whether the last step was solved -- is an ``MPCMemory``,
and the OSQP solver an ``MPCWorkspace``; the ``MPC`` holds the problem
(model, weights, bounds, QP pattern), which never changes after it is built.
``MPC.update(memory, x, ...) -> (u, info, memory)`` is the step as a function
of the memory; ``MPC.control(x, ...)`` is a convenience that runs one run at a
time on a default memory and workspace of the object's (``reset`` starts it
afresh) -- the Drake block never uses them.  A workspace
follows the memory it last produced; handed any other memory (another run's,
an earlier one, a copy) it is set up again from the problem and loaded with
that memory's rho and dual solution, so a run never sees another's solver
state.

If OSQP does not report ``solved`` (infeasible, iteration limit, NaN), or
rejects a step's data (``update`` of a bound pair with l > u -- which is what a
state with |x| >= 1e30, OSQP's infinity, produces -- or of non-finite numbers,
in which case OSQP would keep, and solve, the previous step's problem), the
output falls back to clipped LQR, u = clip(ubar_0 - K (x - xbar_0)) with K the
infinite-horizon gain of the first stage, and the step's ``MPCInfo`` says so
(``fallback=True``, ``status`` names the reason).  The torque is always
clipped into its bounds.

Bounds are checked when the controller is built: torque bounds (the
dynamics' ``u_lower``/``u_upper``) and state limits (``x_lower``/``x_upper``)
are numbers with lower <= upper, where -inf as a lower or +inf as an upper
bound means "no bound on that side" (e.g. unlimited joint velocities, or a
linear model without torque limits); NaN and infinities on the wrong side are
refused with a ``LimitError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from armstack.models.errors import ShapeError, SolverError
from armstack.stack._checks import (expect_bounds, expect_option, expect_positive, expect_positive_int,
                                    expect_vector)
from armstack.stack.lqr import check_weight, dlqr

MODES = ("lti", "ltv")
LINEARIZE_ABOUT = ("reference", "previous")
# OSQP's infinity: bounds beyond it are clipped to it (osqp.OSQP.update, OSQP_INFTY).
OSQP_INFTY = 1e30
_OSQP_ERRORS = tuple(e for e in (getattr(osqp, "OSQPException", None),) if e is not None)


def _bad_vectors(q, l, u, row_name=lambda i: f"row {i}"):  # noqa: E741
    """Why OSQP would refuse the vectors q, l, u (any may be None), or None.

    OSQP clips l to >= -OSQP_INFTY and u to <= OSQP_INFTY, then requires
    l <= u row by row; a NaN bound or cost entry is refused here as well (OSQP
    would take it and iterate on NaN).
    """
    if q is not None and not np.all(np.isfinite(q)):
        i = int(np.argmax(~np.isfinite(q)))
        return f"non-finite cost vector entry q[{i}] = {float(q[i])!r}"
    for name, v in (("l", l), ("u", u)):
        if v is not None and np.any(np.isnan(v)):
            i = int(np.argmax(np.isnan(v)))
            return f"NaN bound {name}[{i}] ({row_name(i)})"
    if l is not None and u is not None:
        lc, uc = np.maximum(l, -OSQP_INFTY), np.minimum(u, OSQP_INFTY)
        crossed = lc > uc
        if crossed.any():
            i = int(np.argmax(crossed))
            li, ui = float(l[i]), float(u[i])
            if li == ui:
                detail = f"l[{i}] = u[{i}] = {li:.6g} lies beyond OSQP's infinity {OSQP_INFTY:g}"
            elif li <= ui:
                detail = (f"l[{i}] = {li:.6g}, u[{i}] = {ui:.6g}: clipped to OSQP's infinity "
                          f"{OSQP_INFTY:g}, u falls below l")
            else:
                detail = f"l[{i}] = {li:.6g} > u[{i}] = {ui:.6g}"
            return f"{detail} ({row_name(i)})"
    return None


@dataclass(frozen=True)
class MPCInfo:
    """Diagnostics of one MPC step.

    Attributes:
        status: OSQP status string ("solved", "primal infeasible", ...), or
            "update rejected: ..." naming the data OSQP would not take (the QP
            was then not solved).
        iterations: OSQP iterations.
        solve_time_s: OSQP solve + polish time (s), as OSQP measures it.
        fallback: True when the output is the clipped-LQR fallback.
        bound_active: some torque is at its bound.
        objective: QP objective (nan on failure).
        polish_time_s: the polishing part of ``solve_time_s`` (s).
        update_time_s: OSQP's time in this step's data updates (s; its
            ``update_time``, measured outside ``solve_time``): the vectors,
            and in LTV the matrix's re-equilibration and refactorisation.
    """

    status: str
    iterations: int
    solve_time_s: float
    fallback: bool
    bound_active: bool
    objective: float
    polish_time_s: float = 0.0
    update_time_s: float = 0.0


class MPC:
    """Receding-horizon controller with hard torque bounds.

    Args:
        dynamics: a ``DiscreteDynamics`` (its ``u_lower``/``u_upper`` are the bounds).
        N: horizon (steps).
        Q: [nx, nx] PSD, R: [nu, nu] PD stage weights; P: [nx, nx] terminal
            weight (default: the LQR cost-to-go S at the goal).
        x_goal: [nx] goal / linearisation state of the LTI mode.
        u_goal: [nu] torque at the goal (default 0); for an arm both come from
            ``x_goal, u_goal = arm.equilibrium(q_goal)`` (u_goal = g(q_goal)).
        mode: "lti" (linearise once at the goal) or "ltv" (every step).
        linearize_about: LTV only: "reference" (the reference window) or
            "previous" (the shifted previous solution).
        x_lower, x_upper: [nx] optional state limits (joint positions and
            velocities); soft with slack penalties rho (quadratic) and rho1 (L1)
            unless ``soft_limits=False``.  -inf / +inf entries mean no limit.
        osqp_settings: overrides of the OSQP settings.

    Raises:
        ShapeError: wrong sizes.  LimitError: a NaN bound, +inf as a lower or
            -inf as an upper bound, or lower > upper (torque bounds of
            ``dynamics`` or state limits), naming the entry.  WeightError,
            NotStabilizableError, SolverError: from the weights and the LQR
            terminal cost, or OSQP refusing the QP at setup.
    """

    def __init__(self, dynamics, *, N: int, Q, R, P=None, x_goal=None, u_goal=None, mode: str = "lti",
                 linearize_about: str = "reference", x_lower=None, x_upper=None, soft_limits: bool = True,
                 rho: float = 1e4, rho1: float = 1e3, osqp_settings: dict | None = None):
        self.dyn = dynamics
        nx, nu = dynamics.nx, dynamics.nu
        self.nx, self.nu = nx, nu
        self.N = expect_positive_int(N, "N")
        self.mode = expect_option(mode, MODES, "mode")
        self.linearize_about = expect_option(linearize_about, LINEARIZE_ABOUT, "linearize_about")
        self.Q = check_weight(Q, nx, "Q", definite=False)
        self.R = check_weight(R, nu, "R", definite=True)
        self.u_lower, self.u_upper = expect_bounds(dynamics.u_lower, dynamics.u_upper, nu, ("u_lower", "u_upper"))
        self.x_goal = np.zeros(nx) if x_goal is None else expect_vector(x_goal, nx, "x_goal")
        self.u_goal = np.zeros(nu) if u_goal is None else expect_vector(u_goal, nu, "u_goal")
        self.has_limits = x_lower is not None or x_upper is not None
        x_lower = np.full(nx, -np.inf) if x_lower is None else x_lower
        x_upper = np.full(nx, np.inf) if x_upper is None else x_upper
        self.x_lower, self.x_upper = expect_bounds(x_lower, x_upper, nx, ("x_lower", "x_upper"))
        A, B = dynamics.derivatives(self.x_goal, self.u_goal)
        self._A0, self._B0 = A, B
        if P is None:
            self._K_goal, P = dlqr(A, B, self.Q, self.R)
        else:
            self._K_goal = None
        self.P = check_weight(P, nx, "P", definite=False)
        self.soft = bool(soft_limits)
        self.rho = expect_positive(rho, "rho")
        self.rho1 = expect_positive(rho1, "rho1", allow_zero=True)
        settings = dict(verbose=False, eps_abs=1e-7, eps_rel=1e-7, polishing=True, warm_starting=True,
                        max_iter=20000)
        settings.update(osqp_settings or {})
        self._settings = settings
        self._build()
        self._memory = self.initial_memory()

    # ------------------------------------------------------------- building
    def _build(self):
        N, nx, nu = self.N, self.nx, self.nu
        self.nX, self.nU = (N + 1) * nx, N * nu
        self.nS = N * nx if (self.has_limits and self.soft) else 0
        nz = self.nX + self.nU + self.nS
        self.nz = nz
        # Cost.
        blocks = [sp.kron(sp.eye(N), self.Q), self.P, sp.kron(sp.eye(N), self.R)]
        if self.nS:
            blocks.append(self.rho * sp.eye(self.nS))
        self._Pmat = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
        # Constraints, by blocks (as OSQP's MPC example).  Every entry of the
        # (A_k, B_k) blocks is structural (built from ones), so that the
        # pattern stays fixed whatever values the Jacobians take; their values
        # are written in place through the CSC positions found below.
        #   rows (N+1) nx:  I dx_0 = x - xbar_0;  A_k dx_k + B_k du_k - dx_{k+1} = -c_k
        #   rows N nu:      du_k within the torque bounds
        #   with limits:    dx_k + s_k >= .., dx_k - s_k <= .. (2 N nx rows), s >= 0 (N nx)
        #                   (hard limits: one block of N nx rows on dx_k)
        Ax = (sp.kron(sp.diags(np.r_[1.0, -np.ones(N)]), sp.eye(nx))
              + sp.kron(sp.eye(N + 1, k=-1), np.ones((nx, nx))))
        Bu = sp.kron(sp.vstack([sp.csr_matrix((1, N)), sp.eye(N)]), np.ones((nx, nu)))
        rows = [sp.hstack([Ax, Bu, sp.csr_matrix((self.nX, self.nS))]),
                sp.hstack([sp.csr_matrix((self.nU, self.nX)), sp.eye(self.nU), sp.csr_matrix((self.nU, self.nS))])]
        n_eq = self.nX
        self._row_u = n_eq
        self._row_x = n_eq + self.nU
        if self.has_limits:
            Xk = sp.hstack([sp.csr_matrix((N * nx, nx)), sp.eye(N * nx), sp.csr_matrix((N * nx, self.nU))])
            if self.nS:
                S = sp.eye(self.nS)
                rows += [sp.hstack([Xk, S]), sp.hstack([Xk, -S]),
                         sp.hstack([sp.csr_matrix((self.nS, self.nX + self.nU)), S])]
            else:
                rows.append(Xk)
        self._Amat = sp.vstack(rows, format="csc")
        self._Amat.sort_indices()
        self.n_con = self._Amat.shape[0]
        # CSC data positions of the entries of A_k [N, nx*nx] and B_k [N, nx*nu]
        # (row-major within each block): the in-place map of the LTV update.
        # The CSC entries sorted by (column, row) have the keys col * n_con + row.
        cols = np.repeat(np.arange(nz), np.diff(self._Amat.indptr))
        keys = cols * self.n_con + self._Amat.indices
        row = nx + np.arange(N)[:, None, None] * nx + np.arange(nx)[None, :, None]  # [N, nx, 1]
        col_A = np.arange(N)[:, None, None] * nx + np.arange(nx)[None, None, :]  # [N, 1, nx]
        col_B = self.nX + np.arange(N)[:, None, None] * nu + np.arange(nu)[None, None, :]  # [N, 1, nu]
        self._A_pos = np.searchsorted(keys, col_A * self.n_con + row).reshape(N, nx * nx)
        self._B_pos = np.searchsorted(keys, col_B * self.n_con + row).reshape(N, nx * nu)
        self._AB_pos = np.concatenate((self._A_pos, self._B_pos), axis=1)  # [N, nx (nx + nu)]: one index
        self._shift_idx = self._shift_index()
        # Torque-bound test of _at_bound: finite bounds and their 1e-6 relative bands.
        # u <= b is u < nextafter(b, inf); a side without a bound compares with an infinity and is never at it.
        has_lo, has_hi = np.isfinite(self.u_lower), np.isfinite(self.u_upper)
        lo = np.where(has_lo, self.u_lower, 0.0)
        hi = np.where(has_hi, self.u_upper, 0.0)
        self._lo_band = np.where(has_lo, np.nextafter(lo + 1e-6 * (1 + np.abs(lo)), np.inf), -np.inf)
        self._hi_band = np.where(has_hi, np.nextafter(hi - 1e-6 * (1 + np.abs(hi)), -np.inf), np.inf)
        self._linearize_along = getattr(self.dyn, "linearize_along", None)
        # Initial linearisation: the goal, for every stage.  The template
        # matrix keeps the goal's (A, B) blocks; every workspace copies it.
        self._xbar0 = np.tile(self.x_goal, (N + 1, 1))
        self._ubar0 = np.tile(self.u_goal, (N, 1))
        As, Bs = np.broadcast_to(self._A0, (N, nx, nx)), np.broadcast_to(self._B0, (N, nx, nu))
        self._set_AB(self._Amat.data, As, Bs)
        # The LTI linearisation (the goal, no defects), as the LTV ones are kept.
        self._goal_lin = _Linearisation(self._xbar0, self._ubar0, None, None, np.zeros((N, nx)))
        self._q_zero = self._cost_vector(np.zeros((N + 1, nx)), np.zeros((N, nu)))
        self._setup_vectors = self._vectors(self.x_goal, self._xbar0, self._ubar0, np.zeros((N, nx)),
                                            self._xbar0, self._ubar0)
        bad = _bad_vectors(*self._setup_vectors, row_name=self._row_name)
        if bad is None:
            try:
                self._workspace = self.make_workspace()
            except (*_OSQP_ERRORS, ValueError) as exc:  # OSQP's data validation, with an exit code
                bad = f"OSQP setup failed ({type(exc).__name__} {exc})"
        if bad is not None:
            raise SolverError(f"MPC: OSQP refused the QP at the goal x_goal = {self.x_goal.tolist()}: {bad}")
        self._rho0 = float(self._workspace.solver._solver.get_settings().rho)
        # Sizes of the packed memory: [solved, rho | z | y | xbar | ubar].
        self.memory_size = 2 + nz + self.n_con + self.nX + self.nU

    def make_workspace(self) -> MPCWorkspace:
        """A new OSQP workspace for this problem, set up at the goal (a cold start)."""
        return MPCWorkspace(self)

    def initial_memory(self) -> MPCMemory:
        """The memory of a run before its first step: nothing solved, OSQP's
        initial rho, linearised at the goal."""
        return MPCMemory(solved=False, rho=self._rho0, z=np.zeros(self.nz), y=np.zeros(self.n_con),
                         xbar=self._xbar0, ubar=self._ubar0)

    def pack_memory(self, memory: MPCMemory) -> np.ndarray:
        """``memory`` as one vector [memory_size], for a Drake discrete state."""
        return np.concatenate(([float(memory.solved), memory.rho], memory.z, memory.y, memory.xbar.ravel(),
                               memory.ubar.ravel()))

    def unpack_memory(self, v) -> MPCMemory:
        """The ``MPCMemory`` packed in ``v`` [memory_size] (see ``pack_memory``)."""
        v = np.array(v, dtype=float)
        if v.shape != (self.memory_size,):
            raise ShapeError(f"memory: expected ({self.memory_size},), got {v.shape}")
        a = 2
        z, a = v[a : a + self.nz], a + self.nz
        y, a = v[a : a + self.n_con], a + self.n_con
        xbar, a = v[a : a + self.nX].reshape(self.N + 1, self.nx), a + self.nX
        ubar = v[a : a + self.nU].reshape(self.N, self.nu)
        return MPCMemory(solved=bool(v[0] > 0.5), rho=float(v[1]), z=z, y=y, xbar=xbar, ubar=ubar)

    def reset(self) -> None:
        """Start ``control`` afresh (a new run: no previous solution)."""
        self._memory = self.initial_memory()

    @property
    def memory(self) -> MPCMemory:
        """The memory of ``control`` 's run."""
        return self._memory

    def _set_AB(self, data, As, Bs):
        """Write A_k [N, nx, nx] and B_k [N, nx, nu] into CSC data of the constraint matrix."""
        N = self.N
        data[self._AB_pos] = np.concatenate((np.reshape(As, (N, -1)), np.reshape(Bs, (N, -1))), axis=1)

    def _shift_index(self) -> np.ndarray:
        """[nz] positions such that ``z[idx]`` is z advanced by one stage,
        each block's last stage repeated (the warm start)."""
        N, nx, nu = self.N, self.nx, self.nu
        blocks = [np.arange(self.nX).reshape(N + 1, nx), self.nX + np.arange(self.nU).reshape(N, nu)]
        if self.nS:
            blocks.append(self.nX + self.nU + np.arange(self.nS).reshape(N, nx))
        return np.concatenate([np.vstack((b[1:], b[-1:])).ravel() for b in blocks])

    def _derivatives_along(self, xs, us):
        """(fxs [K, nx, nx], fus [K, nx, nu], f(xs, us) [K, nx]) at the K knots (xs [K, nx], us [K, nu])."""
        if self._linearize_along is not None:
            return self._linearize_along(xs, us)
        fxs, fus = self.dyn.derivatives_along(xs, us)
        return fxs, fus, np.array([self.dyn.step(xk, uk) for xk, uk in zip(xs, us)])

    def _linearise(self, ws, xbar, ubar):
        """The LTV linearisation about (xbar [N+1, nx], ubar [N, nu]) and its
        matrix in ``ws``'s solver: (``_Linearisation``, None) or (.., why OSQP
        did not take the matrix).

        The one the solver already holds is returned as it is (no update);
        the Jacobians of knots that equal the next knot of that one (a window
        moved by one knot) are taken from it, the others computed.
        """
        old = ws.lin
        if old is not None and np.array_equal(xbar, old.xbar) and np.array_equal(ubar, old.ubar):
            return old, None
        N = self.N
        xbar, ubar = np.array(xbar, dtype=float), np.array(ubar, dtype=float)  # kept (memory, workspace)
        if old is None or N == 1:
            kept = np.zeros(N, dtype=bool)
        elif np.array_equal(xbar[: N - 1], old.xbar[1:N]) and np.array_equal(ubar[: N - 1], old.ubar[1:]):
            kept = None  # moved by one knot (the common case of tracking)
        else:
            kept = np.zeros(N, dtype=bool)
            kept[: N - 1] = (xbar[: N - 1] == old.xbar[1:N]).all(axis=1) & (ubar[: N - 1] == old.ubar[1:]).all(axis=1)
        if kept is None:
            ab, nxt = self._ab_along(xbar[N - 1 : N], ubar[N - 1 :])
            ab, nxt = np.concatenate((old.ab[1:], ab)), np.concatenate((old.nxt[1:], nxt))
        elif not kept.any():
            ab, nxt = self._ab_along(xbar[:N], ubar)
        else:
            ab, nxt = np.empty_like(old.ab), np.empty_like(old.nxt)
            ab[kept], nxt[kept] = old.ab[1:][kept[: N - 1]], old.nxt[1:][kept[: N - 1]]
            ab[~kept], nxt[~kept] = self._ab_along(xbar[:N][~kept], ubar[~kept])
        lin = _Linearisation(xbar, ubar, ab, nxt, nxt - xbar[1:])
        ws.A_data[self._AB_pos] = ab
        rejected = ws.update(Ax=ws.A_data)
        ws.lin = lin if rejected is None else None
        return lin, rejected

    def _ab_along(self, xs, us):
        """([K, nx (nx + nu)] the rows [A_k | B_k] flattened (the values at
        ``_AB_pos``), [K, nx] f(xs_k, us_k)) at the K knots xs [K, nx], us [K, nu]."""
        fxs, fus, nxt = self._derivatives_along(xs, us)
        K = len(us)
        return np.concatenate((fxs.reshape(K, -1), fus.reshape(K, -1)), axis=1), nxt

    def _load_vectors(self, ws, x, lin, xs_ref, us_ref):
        """Send this step's q, l, u to ``ws``'s solver; None, or why OSQP did not take them.

        When the linearisation is the one of the vectors the solver holds and
        the reference is theirs too, only the initial-state rows of l and u
        change (a q equal to the one held would only be scaled again to the
        same numbers): those rows are validated and l, u sent.
        """
        nx = self.nx
        vec = ws.vectors
        d = x - lin.xbar[0]
        if (vec is not None and vec.lin is lin and (vec.xs_ref is xs_ref or np.array_equal(vec.xs_ref, xs_ref))
                and (vec.us_ref is us_ref or np.array_equal(vec.us_ref, us_ref))):
            if not np.all(np.abs(d) <= OSQP_INFTY):  # NaN, or beyond OSQP's infinity: name the row
                l, u = vec.l.copy(), vec.u.copy()
                l[:nx] = u[:nx] = d
                ws.vectors = None
                return _bad_vectors(None, l, u, row_name=self._row_name)
            vec.l[:nx] = vec.u[:nx] = d
            rejected = ws.send(l=vec.l, u=vec.u)
        else:
            ws.vectors = None
            q, l, u = self._vectors(x, lin.xbar, lin.ubar, lin.c, xs_ref, us_ref)
            # As osqp.OSQP.update: bounds clipped to OSQP's infinity, then
            # l <= u (which a NaN fails) -- _bad_vectors says which row fails.
            lc, uc = np.maximum(l, -OSQP_INFTY), np.minimum(u, OSQP_INFTY)
            if not (np.isfinite(q).all() and (lc <= uc).all()):
                return _bad_vectors(q, l, u, row_name=self._row_name)
            l, u = lc, uc
            rejected = ws.send(q=q, l=l, u=u)
            vec = _Vectors(lin, xs_ref if xs_ref is self._xbar0 else np.array(xs_ref),
                           us_ref if us_ref is self._ubar0 else np.array(us_ref), l, u)
        ws.vectors = vec if rejected is None else None
        return rejected

    def _cost_vector(self, rx, ru):
        """q [nz] for the reference (rx [N+1, nx], ru [N, nu]) in deviations."""
        N = self.N
        return np.concatenate(((-(rx[:N] @ self.Q)).ravel(), -(self.P @ rx[N]), (-(ru @ self.R)).ravel(),
                               self.rho1 * np.ones(self.nS)))

    def _vectors(self, x, xbar, ubar, c, xs_ref, us_ref):
        """q, l, u for measured x, linearisation (xbar, ubar, defects c) and
        reference (xs_ref [N+1], us_ref [N])."""
        N, nx, nu = self.N, self.nx, self.nu
        if (xs_ref is xbar or np.array_equal(xs_ref, xbar)) and (us_ref is ubar or np.array_equal(us_ref, ubar)):
            q = self._q_zero  # rx = 0, ru = 0 (LTV about the reference): the same numbers every step
        else:
            q = self._cost_vector(xs_ref - xbar, us_ref - ubar)
        l = np.empty(self.n_con)
        u = np.empty(self.n_con)
        l[:nx] = u[:nx] = x - xbar[0]
        l[nx : (N + 1) * nx] = u[nx : (N + 1) * nx] = -c.ravel()
        a, b = self._row_u, self._row_u + N * nu
        l[a:b] = (self.u_lower - ubar).ravel()
        u[a:b] = (self.u_upper - ubar).ravel()
        if self.has_limits:
            a = self._row_x
            lo = (self.x_lower - xbar[1:]).ravel()
            hi = (self.x_upper - xbar[1:]).ravel()
            if self.nS:
                l[a : a + N * nx], u[a : a + N * nx] = lo, np.inf  # dx + s >= lo
                a += N * nx
                l[a : a + N * nx], u[a : a + N * nx] = -np.inf, hi  # dx - s <= hi
                a += N * nx
                l[a : a + self.nS], u[a : a + self.nS] = 0.0, np.inf
            else:
                l[a : a + N * nx], u[a : a + N * nx] = lo, hi
        return q, l, u

    # ---------------------------------------------------------------- control
    def control(self, x, xs_ref=None, us_ref=None) -> tuple[np.ndarray, MPCInfo]:
        """One MPC step of this object's own run (see ``update``; ``reset`` starts a new run).

        Args:
            x: [nx] measured state.
            xs_ref: [N+1, nx] reference window (default the goal).
            us_ref: [N, nu] reference torques (default ``u_goal``).

        Returns:
            (u [nu] within the bounds, ``MPCInfo``).
        """
        u, info, self._memory = self.update(self._memory, x, xs_ref, us_ref, workspace=self._workspace)
        return u, info

    def update(self, memory: MPCMemory, x, xs_ref=None, us_ref=None, *,
               workspace: MPCWorkspace | None = None) -> tuple[np.ndarray, MPCInfo, MPCMemory]:
        """One MPC step from ``memory``: the step as a function of a run's memory.

        Args:
            memory: the run's ``MPCMemory`` (``initial_memory()`` for its first step).
            x: [nx] measured state.
            xs_ref: [N+1, nx] reference window (default the goal).
            us_ref: [N, nu] reference torques (default ``u_goal``).
            workspace: the run's ``MPCWorkspace`` (``make_workspace()``); by
                default a new one.  A workspace that did not produce
                ``memory`` is set up again and loaded from it.

        Returns:
            (u [nu] within the bounds, ``MPCInfo``, the memory after the step).
            Unless OSQP took the step's data and reported ``solved``, u is the
            clipped-LQR fallback and ``info.fallback`` is True.
        """
        N, nx, nu = self.N, self.nx, self.nu
        x = expect_vector(x, nx, "x")
        xs_ref = self._xbar0 if xs_ref is None else np.asarray(xs_ref, dtype=float)
        us_ref = self._ubar0 if us_ref is None else np.asarray(us_ref, dtype=float)
        if xs_ref.shape != (N + 1, nx) or us_ref.shape != (N, nu):
            raise ShapeError(f"reference: expected xs_ref ({N + 1}, {nx}) and us_ref ({N}, {nu}), "
                             f"got {xs_ref.shape} and {us_ref.shape}")
        ws = self.make_workspace() if workspace is None else workspace
        ws.follow(memory)
        ws.memory = _STEPPING  # until this step stores its memory: a step that raises leaves it to be set up again
        if self.mode == "lti":
            lin, rejected = self._goal_lin, None
        else:
            if self.linearize_about == "previous" and memory.solved:
                xbar, ubar = self._shifted_previous(memory)
            else:
                xbar, ubar = xs_ref, us_ref
            lin, rejected = self._linearise(ws, xbar, ubar)
        xbar, ubar = lin.xbar, lin.ubar
        if rejected is None:
            rejected = self._load_vectors(ws, x, lin, xs_ref, us_ref)
        solver = ws.osqp
        if rejected is not None:
            # OSQP kept (part of) an earlier problem: never solve or report it.
            # The next step sends every vector again.
            ws.vectors = None
            status, ok, info = f"update rejected: {rejected}", False, None
        else:
            if memory.solved:
                solver.warm_start(memory.z[self._shift_idx], None)  # a refused warm start only costs iterations
            solver.solve()  # osqp.OSQP.solve without its result object
            info = solver.info
            status = info.status
            z = solver.solution.x if status == "solved" else None
            ok = z is not None and bool(np.isfinite(z).all())
        rho = memory.rho
        if info is not None and info.rho_updates:
            rho = float(solver.get_settings().rho)
        if ok:
            u_cmd = ubar[0] + z[self.nX : self.nX + nu]
            new = MPCMemory(solved=True, rho=rho, z=z, y=solver.solution.y, xbar=xbar, ubar=ubar)
        else:
            u_cmd = self._fallback(x, xbar[0], ubar[0])
            new = MPCMemory(solved=False, rho=rho, z=memory.z, y=memory.y, xbar=xbar, ubar=ubar)
        ws.memory = new
        u_cmd = np.minimum(np.maximum(u_cmd, self.u_lower), self.u_upper)
        if info is None:
            info = MPCInfo(status=status, iterations=0, solve_time_s=0.0, fallback=True,
                           bound_active=self._at_bound(u_cmd), objective=float("nan"))
        else:
            # OSQP's solve time excludes solution polishing; report both together.
            polish = float(info.polish_time)
            info = MPCInfo(status=status, iterations=int(info.iter), solve_time_s=float(info.solve_time) + polish,
                           fallback=not ok, bound_active=self._at_bound(u_cmd),
                           objective=float(info.obj_val) if ok else float("nan"), polish_time_s=polish,
                           update_time_s=float(info.update_time))
        return u_cmd, info, new

    def _at_bound(self, u) -> bool:
        """Some torque is at a (finite) bound, within 1e-6 relative."""
        return bool((u < self._lo_band).any() or (u > self._hi_band).any())

    def _row_name(self, i: int) -> str:
        """What constraint row i of the QP is, for messages."""
        N, nx, nu = self.N, self.nx, self.nu
        if i < nx:
            return f"row {i}: initial state x[{i}]"
        if i < (N + 1) * nx:
            k, j = divmod(i - nx, nx)
            return f"row {i}: dynamics of step {k}, state {j}"
        if i < self._row_x:
            k, j = divmod(i - self._row_u, nu)
            return f"row {i}: torque bound of step {k}, joint {j}"
        return f"row {i}: state limit"

    def _fallback(self, x, xbar0, ubar0):
        """Clipped LQR about the first stage."""
        if self._K_goal is None or self.mode == "ltv":
            try:
                A, B = self.dyn.derivatives(xbar0, ubar0)
                K, _ = dlqr(A, B, self.Q, self.R)
            except (ValueError, RuntimeError):
                K = np.zeros((self.nu, self.nx))
        else:
            K = self._K_goal
        with np.errstate(over="ignore", invalid="ignore"):
            u = ubar0 - K @ (x - xbar0)
        # A state far beyond any model (|x| near the float limit) can overflow to
        # inf - inf; such a torque is undefined, so it falls back to ubar0.
        u = np.where(np.isnan(u), ubar0, u)
        return np.clip(u, self.u_lower, self.u_upper)

    def _shifted_previous(self, memory):
        """The previous solution (xbar + dx, ubar + du) advanced by one step."""
        N, nx, nu = self.N, self.nx, self.nu
        X = memory.xbar + memory.z[: self.nX].reshape(N + 1, nx)
        U = memory.ubar + memory.z[self.nX : self.nX + self.nU].reshape(N, nu)
        return np.vstack((X[1:], X[-1:])), np.clip(np.vstack((U[1:], U[-1:])), self.u_lower, self.u_upper)

    def predicted_state(self, k: int = 1, memory: MPCMemory | None = None) -> np.ndarray:
        """x_k [nx] of the plan in ``memory`` (default ``control`` 's run): the
        last solved plan, or the linearisation point when the last step was not solved."""
        memory = self._memory if memory is None else memory
        k = min(k, self.N)
        if not memory.solved:
            return memory.xbar[k].copy()
        return memory.xbar[k] + memory.z[k * self.nx : (k + 1) * self.nx]


@dataclass(frozen=True, eq=False)
class MPCMemory:
    """What one run of an ``MPC`` carries from one step to the next.

    Attributes:
        solved: the last step was solved: ``z`` and ``y`` are its solution
            (False before the first step and after a fallback).
        rho: OSQP's ADMM step size after the last solve (adaptive rho changes it).
        z: [nz] primal solution of the last solved step, in the layout of the
            decision vector (deviations from ``xbar``, ``ubar``).
        y: [n_con] its dual solution (one multiplier per constraint row).
        xbar: [N+1, nx], ubar: [N, nu]: the last step's linearisation trajectory.
    """

    solved: bool
    rho: float
    z: np.ndarray
    y: np.ndarray
    xbar: np.ndarray
    ubar: np.ndarray


class MPCWorkspace:
    """The OSQP solver of one run of an ``MPC``: scratch, rebuilt from an
    ``MPCMemory`` whenever it did not produce that memory itself.

    Attributes:
        solver: the ``osqp.OSQP`` object, set up with the MPC's QP.
        osqp: its compiled solver (``solver._solver``), which the steps
            update, warm-start and solve directly.
        A_data: [nnz] values of its constraint matrix (the LTV steps write
            their Jacobians here).
        lin: the LTV linearisation whose matrix the solver holds, or None
            (the goal's, as set up).
        vectors: the q, l, u the solver holds, with the linearisation and
            reference they were made for, or None.
        memory: the ``MPCMemory`` this solver's state belongs to (None: set up, never solved).
    """

    def __init__(self, mpc: MPC):
        self._mpc = mpc
        self._setup()

    def _setup(self):
        mpc = self._mpc
        self.A_data = mpc._Amat.data.copy()
        A = sp.csc_matrix((self.A_data, mpc._Amat.indices, mpc._Amat.indptr), shape=mpc._Amat.shape)
        self.solver = osqp.OSQP()
        self.solver.setup(mpc._Pmat, *mpc._setup_vectors[:1], A, *mpc._setup_vectors[1:], **mpc._settings)
        self.osqp = self.solver._solver
        self.lin = None
        self.vectors = None
        self.memory = None

    def follow(self, memory: MPCMemory) -> None:
        """Make the solver's state that of the run whose memory is ``memory``.

        Nothing to do when this workspace produced ``memory`` (or an equal
        one), or is fresh and ``memory`` has nothing solved at OSQP's initial
        rho.  Otherwise the solver is set up again from the problem and given
        the memory's rho and dual solution (the primal one is each step's
        warm start).
        """
        mine = self.memory
        if mine is memory or (isinstance(mine, MPCMemory) and _same_memory(mine, memory)):
            return
        if mine is None and not memory.solved and memory.rho == self._mpc._rho0:
            return
        if mine is not None:
            self._setup()
        if memory.rho != self._mpc._rho0:
            self.solver.update_settings(rho=memory.rho)
        if memory.solved:
            self.solver.warm_start(y=memory.y)
        self.memory = memory

    def constraint_matrix(self) -> sp.csc_matrix:
        """The constraint matrix with the values this workspace holds (a copy)."""
        A = self._mpc._Amat
        return sp.csc_matrix((self.A_data.copy(), A.indices, A.indptr), shape=A.shape)

    def update(self, **data) -> str | None:
        """Validate ``q, l, u, Ax`` and ``send`` them; None if OSQP took the data, else why not.

        osqp 1.x's ``update`` returns None and only prints OSQP's exit flag
        ("ERROR in osqp_update_data_vec: Problem data validation."), keeping
        the previous data: the data are therefore validated here first, as
        OSQP validates them (bounds clipped to +-OSQP_INFTY, then l <= u),
        and a raised error or a non-zero returned exit flag is also a refusal.
        """
        q, l, u = data.get("q"), data.get("l"), data.get("u")  # noqa: E741
        bad = _bad_vectors(q, l, u, row_name=self._mpc._row_name)
        if bad is None and "Ax" in data and not np.all(np.isfinite(data["Ax"])):
            i = int(np.argmax(~np.isfinite(data["Ax"])))
            bad = f"non-finite dynamics Jacobian entry {float(data['Ax'][i])!r} (A data position {i})"
        if bad is not None:
            return bad
        return self.send(q=q, l=None if l is None else np.maximum(l, -OSQP_INFTY),
                         u=None if u is None else np.minimum(u, OSQP_INFTY), Ax=data.get("Ax"))

    def send(self, *, q=None, l=None, u=None, Ax=None) -> str | None:  # noqa: E741
        """Hand validated data to OSQP (l, u already within +-OSQP_INFTY; Ax
        the whole [nnz] value vector); None, or why OSQP did not take them
        (a raised error or a non-zero exit flag)."""
        try:
            code = 0
            if q is not None or l is not None or u is not None:
                code = self.osqp.update_data_vec(q, l, u)
            if not code and Ax is not None:
                code = self.osqp.update_data_mat(None, None, Ax, None)
        except (*_OSQP_ERRORS, ValueError, TypeError) as exc:
            return f"OSQP update raised {type(exc).__name__}: {exc}"
        if code not in (None, 0):
            return f"OSQP update returned exit flag {code!r}"
        return None


@dataclass(frozen=True, eq=False)
class _Linearisation:
    """A linearisation trajectory (xbar [N+1, nx], ubar [N, nu]) with its
    Jacobians ab [N, nx (nx + nu)] (row k: A_k and B_k flattened, the
    constraint-matrix values at ``MPC._AB_pos``), next states
    nxt_k = f(xbar_k, ubar_k) [N, nx] and defects c = nxt - xbar[1:] [N, nx]
    (LTI: the goal, no Jacobians kept, no defects).  Never modified."""

    xbar: np.ndarray
    ubar: np.ndarray
    ab: np.ndarray | None
    nxt: np.ndarray | None
    c: np.ndarray


class _Vectors:
    """The q-free part of what a workspace's solver holds: l, u [n_con]
    (clipped to OSQP's infinity) made for ``lin`` and the reference (xs_ref,
    us_ref); a step that keeps all three rewrites only the initial-state rows."""

    __slots__ = ("lin", "xs_ref", "us_ref", "l", "u")

    def __init__(self, lin, xs_ref, us_ref, l, u):  # noqa: E741
        self.lin, self.xs_ref, self.us_ref, self.l, self.u = lin, xs_ref, us_ref, l, u


_STEPPING = object()  # MPCWorkspace.memory during a step (it follows no memory)


def _same_memory(a: MPCMemory, b: MPCMemory) -> bool:
    return (a.solved == b.solved and a.rho == b.rho and np.array_equal(a.z, b.z) and np.array_equal(a.y, b.y)
            and np.array_equal(a.xbar, b.xbar) and np.array_equal(a.ubar, b.ubar))
