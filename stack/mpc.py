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
``P`` is upper triangular CSC.  Each step only calls ``update(q=, l=, u=)``
(LTI) or also ``Ax=`` through a precomputed map from the (A_k, B_k) blocks to
CSC positions (LTV), and warm-starts OSQP from the shifted previous solution.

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
    """

    status: str
    iterations: int
    solve_time_s: float
    fallback: bool
    bound_active: bool
    objective: float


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
        # Initial linearisation: the goal, for every stage.  The template
        # matrix keeps the goal's (A, B) blocks; every workspace copies it.
        self._xbar0 = np.tile(self.x_goal, (N + 1, 1))
        self._ubar0 = np.tile(self.u_goal, (N, 1))
        As, Bs = np.broadcast_to(self._A0, (N, nx, nx)), np.broadcast_to(self._B0, (N, nx, nu))
        self._set_AB(self._Amat.data, As, Bs)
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
        data[self._A_pos] = np.reshape(As, (self.N, -1))
        data[self._B_pos] = np.reshape(Bs, (self.N, -1))

    def _vectors(self, x, xbar, ubar, c, xs_ref, us_ref):
        """q, l, u for measured x, linearisation (xbar, ubar, defects c) and
        reference (xs_ref [N+1], us_ref [N])."""
        N, nx, nu = self.N, self.nx, self.nu
        rx = xs_ref - xbar
        ru = us_ref - ubar
        q = np.concatenate(((-(rx[:N] @ self.Q)).ravel(), -(self.P @ rx[N]), (-(ru @ self.R)).ravel(),
                            self.rho1 * np.ones(self.nS)))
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
        regulate = xs_ref is None and us_ref is None
        xs_ref = self._xbar0 if xs_ref is None else np.asarray(xs_ref, dtype=float)
        us_ref = self._ubar0 if us_ref is None else np.asarray(us_ref, dtype=float)
        if xs_ref.shape != (N + 1, nx) or us_ref.shape != (N, nu):
            raise ShapeError(f"reference: expected xs_ref ({N + 1}, {nx}) and us_ref ({N}, {nu}), "
                             f"got {xs_ref.shape} and {us_ref.shape}")
        ws = self.make_workspace() if workspace is None else workspace
        ws.follow(memory)
        ws.memory = _STEPPING  # until this step stores its memory: a step that raises leaves it to be set up again
        rejected = None  # why OSQP did not take this step's data, if it did not
        if self.mode == "lti":
            xbar, ubar, c = self._xbar0, self._ubar0, None
        else:
            if self.linearize_about == "previous" and memory.solved:
                xbar, ubar = self._shifted_previous(memory)
            else:
                xbar, ubar = np.array(xs_ref), np.array(us_ref)  # kept in the memory: a copy
            fxs, fus = self.dyn.derivatives_along(xbar, ubar)
            nxt = np.array([self.dyn.step(xk, uk) for xk, uk in zip(xbar[:N], ubar)])
            c = nxt - xbar[1:]
            self._set_AB(ws.A_data, fxs, fus)
            rejected = ws.update(Ax=ws.A_data)
        if rejected is None and self.mode == "lti" and regulate:
            # Regulating to the goal: only the initial-state rows change.
            if ws.lti_vectors is None:
                q, l, u = self._setup_vectors
                vectors = (q, l.copy(), u.copy())
                rejected = ws.update(q=q)
                ws.lti_vectors = vectors if rejected is None else None
            if rejected is None:
                _, l, u = ws.lti_vectors
                l[:nx] = u[:nx] = x - xbar[0]
                rejected = ws.update(l=l, u=u)
        elif rejected is None:
            q, l, u = self._vectors(x, xbar, ubar, np.zeros((N, nx)) if c is None else c, xs_ref, us_ref)
            ws.lti_vectors = None
            rejected = ws.update(q=q, l=l, u=u)
        if rejected is not None:
            # OSQP kept (part of) an earlier problem: never solve or report it.
            # The next step sends every vector again.
            ws.lti_vectors = None
            res, status, ok = None, f"update rejected: {rejected}", False
        else:
            if memory.solved:
                ws.solver.warm_start(x=self._shift(memory.z))  # a refused warm start only costs iterations
            res = ws.solver.solve(raise_error=False)
            status = res.info.status
            ok = status == "solved" and res.x is not None and np.all(np.isfinite(res.x))
        rho = memory.rho
        if res is not None and res.info.rho_updates:
            rho = float(ws.solver._solver.get_settings().rho)
        if ok:
            du0 = res.x[self.nX : self.nX + nu]
            u_cmd = ubar[0] + du0
            new = MPCMemory(solved=True, rho=rho, z=np.array(res.x), y=np.array(res.y), xbar=xbar, ubar=ubar)
        else:
            u_cmd = self._fallback(x, xbar[0], ubar[0])
            new = MPCMemory(solved=False, rho=rho, z=memory.z, y=memory.y, xbar=xbar, ubar=ubar)
        ws.memory = new
        u_cmd = np.clip(u_cmd, self.u_lower, self.u_upper)
        active = self._at_bound(u_cmd)
        if res is None:
            iterations, solver_time, objective = 0, 0.0, float("nan")
        else:
            iterations = int(res.info.iter)
            # OSQP's solve time excludes solution polishing; report both together.
            solver_time = float(res.info.solve_time) + float(getattr(res.info, "polish_time", 0.0) or 0.0)
            objective = float(res.info.obj_val) if ok else float("nan")
        info = MPCInfo(status=status, iterations=iterations, solve_time_s=solver_time, fallback=not ok,
                       bound_active=active, objective=objective)
        return u_cmd, info, new

    def _at_bound(self, u) -> bool:
        """Some torque is at a (finite) bound, within 1e-6 relative."""
        has_lo, has_hi = np.isfinite(self.u_lower), np.isfinite(self.u_upper)
        lo, hi = np.where(has_lo, self.u_lower, 0.0), np.where(has_hi, self.u_upper, 0.0)
        at_lo = has_lo & (u <= lo + 1e-6 * (1 + np.abs(lo)))
        at_hi = has_hi & (u >= hi - 1e-6 * (1 + np.abs(hi)))
        return bool(np.any(at_lo) or np.any(at_hi))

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

    def _shift(self, z):
        """Warm start: the previous solution advanced by one step."""
        N, nx, nu = self.N, self.nx, self.nu
        X = z[: self.nX].reshape(N + 1, nx)
        U = z[self.nX : self.nX + self.nU].reshape(N, nu)
        parts = [np.vstack((X[1:], X[-1:])).ravel(), np.vstack((U[1:], U[-1:])).ravel()]
        if self.nS:
            S = z[self.nX + self.nU :].reshape(N, nx)
            parts.append(np.vstack((S[1:], S[-1:])).ravel())
        return np.concatenate(parts)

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
        A_data: [nnz] values of its constraint matrix (the LTV steps write
            their Jacobians here).
        lti_vectors: the (q, l, u) loaded for LTI regulation, or None.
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
        self.lti_vectors = None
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
        """``OSQP.update(**data)``; None if OSQP took the data, else why not.

        osqp 1.x's ``update`` returns None and only prints OSQP's exit flag
        ("ERROR in osqp_update_data_vec: Problem data validation."), keeping
        the previous data: the data are therefore validated here first, as
        OSQP validates them (bounds clipped to +-OSQP_INFTY, then l <= u),
        and a raised error or a non-zero returned exit flag is also a refusal.
        """
        bad = _bad_vectors(data.get("q"), data.get("l"), data.get("u"), row_name=self._mpc._row_name)
        if bad is None and "Ax" in data and not np.all(np.isfinite(data["Ax"])):
            i = int(np.argmax(~np.isfinite(data["Ax"])))
            bad = f"non-finite dynamics Jacobian entry {float(data['Ax'][i])!r} (A data position {i})"
        if bad is not None:
            return bad
        try:
            code = self.solver.update(**data)
        except (*_OSQP_ERRORS, ValueError, TypeError) as exc:
            return f"OSQP update raised {type(exc).__name__}: {exc}"
        if code not in (None, 0):
            return f"OSQP update returned exit flag {code!r}"
        return None


_STEPPING = object()  # MPCWorkspace.memory during a step (it follows no memory)


def _same_memory(a: MPCMemory, b: MPCMemory) -> bool:
    return (a.solved == b.solved and a.rho == b.rho and np.array_equal(a.z, b.z) and np.array_equal(a.y, b.y)
            and np.array_equal(a.xbar, b.xbar) and np.array_equal(a.ubar, b.ubar))
