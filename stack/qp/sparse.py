"""The sparse backend: the horizon QP in states and controls on OSQP, built once.

Decision vector (``stack.horizon.DecisionLayout``):

    z = [dx_0 .. dx_N | du_0 .. du_{N-1} | s_1 .. s_N | t_1 .. t_N]

Constraint rows, a list of named blocks (``OSQPBackend.row_blocks``; a new
kind of constraint is one more block): initial_state (nx) and dynamics (N nx)
equalities, torque (N nu) bounds, then with joint limits state_lower and
state_upper (N nx each, soft) and slack (N nx, s >= 0) -- or one block state
(N nx) of hard limits; with constraint rows, constraints (N m) and, with soft
ones, constraint_slack (N m_soft, t >= 0).  ``P`` is upper triangular CSC.
Each step only updates OSQP's vectors (q, l, u) -- or just l, u -- and, in
LTV, the values of A through one precomputed map from the (A_k, B_k) blocks
to CSC positions; it warm-starts OSQP from the shifted previous solution.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from armstack.models.errors import SolverError
from armstack.stack.qp.base import (OSQP_INFTY, MPCMemory, StepResult, bad_vectors, bound_activity,
                                    register_backend, same_memory)
from armstack.stack.qp.options import OSQPOptions, options_of
from armstack.stack.qp.rowblocks import RowBlock, osqp_constraint_blocks, task_pattern

__all__ = ["OSQPBackend", "OSQPWorkspace"]

_OSQP_ERRORS = tuple(e for e in (getattr(osqp, "OSQPException", None),) if e is not None)


def _compiled(solver):
    """osqp.OSQP's compiled solver object: the steps update, warm-start and solve it
    directly (its Python ``solve`` builds a result object of every info field).
    The one place a private attribute of osqp is read."""
    return solver._solver


class OSQPWorkspace:
    """The OSQP solver of one run: scratch, rebuilt from an ``MPCMemory``
    whenever it did not produce that memory itself.

    Attributes:
        solver: the ``osqp.OSQP`` object, set up with the backend's QP.
        osqp: its compiled solver, which the steps update, warm-start and solve directly.
        A_data: [nnz] values of its constraint matrix (the LTV steps write their Jacobians here).
        lin: the LTV linearisation whose matrix the solver holds, or None (the goal's, as set up).
        vectors: the l, u the solver holds, with the linearisation and reference they were made for, or None.
        memory: the ``MPCMemory`` this solver's state belongs to (None: set up, never solved).
        G_loaded: the constraint rows' G [N, m, nx] whose values the matrix holds (None: the template's).
        dirty: A_data holds values the solver has not been sent.
        rows_cache: (P, G, h) the last linearisation of the constraint rows (reused knot by knot).
    """

    def __init__(self, backend: "OSQPBackend"):
        self.backend = backend
        self.setup()

    def setup(self) -> None:
        """Set the solver up afresh from the backend's QP (a cold start)."""
        b = self.backend
        self.A_data = b.A.data.copy()
        A = sp.csc_matrix((self.A_data, b.A.indices, b.A.indptr), shape=b.A.shape)
        q, l, u = b.setup_vectors  # noqa: E741
        self.solver = osqp.OSQP()
        self.solver.setup(b.P, q, A, l, u, **b.settings)
        self.osqp = _compiled(self.solver)
        self.lin = None
        self.vectors = None
        self.memory = None
        self.G_loaded = None
        self.dirty = False
        self.rows_cache = None

    def follow(self, memory: MPCMemory) -> None:
        """Make the solver's state that of the run whose memory is ``memory``.

        Nothing to do when this workspace produced ``memory`` (or an equal
        one), or is fresh and ``memory`` has nothing solved at OSQP's initial
        rho.  Otherwise the solver is set up again from the problem and given
        the memory's rho and dual solution (the primal one is each step's
        warm start).
        """
        mine = self.memory
        if mine is memory or (isinstance(mine, MPCMemory) and same_memory(mine, memory)):
            return
        rho0 = self.backend.rho0
        if mine is None and not memory.solved and memory.rho == rho0:
            return
        if mine is not None:
            self.setup()
        if memory.rho != rho0:
            self.solver.update_settings(rho=memory.rho)
        if memory.solved:
            self.solver.warm_start(y=memory.y)
        self.memory = memory

    def constraint_matrix(self) -> sp.csc_matrix:
        """The constraint matrix with the values this workspace holds (a copy)."""
        A = self.backend.A
        return sp.csc_matrix((self.A_data.copy(), A.indices, A.indptr), shape=A.shape)

    def update(self, **data) -> str | None:
        """Validate ``q, l, u, Ax`` and ``send`` them; None if OSQP took the data, else why not.

        osqp 1.x's ``update`` returns None and only prints OSQP's exit flag,
        keeping the previous data: the data are therefore validated here first,
        as OSQP validates them (bounds clipped to +-OSQP_INFTY, then l <= u),
        and a raised error or a non-zero returned exit flag is also a refusal.
        """
        q, l, u = data.get("q"), data.get("l"), data.get("u")  # noqa: E741
        bad = bad_vectors(q, l, u, row_name=self.backend.row_name)
        if bad is None and "Ax" in data and not np.all(np.isfinite(data["Ax"])):
            i = int(np.argmax(~np.isfinite(data["Ax"])))
            bad = f"non-finite dynamics Jacobian entry {float(data['Ax'][i])!r} (A data position {i})"
        if bad is not None:
            return bad
        return self.send(q=q, l=None if l is None else np.maximum(l, -OSQP_INFTY),
                         u=None if u is None else np.minimum(u, OSQP_INFTY), Ax=data.get("Ax"))

    def send(self, *, q=None, l=None, u=None, Ax=None, Px=None) -> str | None:  # noqa: E741
        """Hand validated data to OSQP (l, u already within +-OSQP_INFTY; Ax, Px
        the whole value vectors of A, P); None, or why OSQP did not take them."""
        try:
            code = 0
            if q is not None or l is not None or u is not None:
                code = self.osqp.update_data_vec(q, l, u)
            if not code and (Ax is not None or Px is not None):
                code = self.osqp.update_data_mat(Px, None, Ax, None)
        except (*_OSQP_ERRORS, ValueError, TypeError) as exc:
            return f"OSQP update raised {type(exc).__name__}: {exc}"
        if code not in (None, 0):
            return f"OSQP update returned exit flag {code!r}"
        return None


class _Vectors:
    """The q-free part of what a workspace's solver holds: l, u [n_con]
    (clipped to OSQP's infinity) made for ``lin`` and the reference (xs_ref,
    us_ref); a step that keeps all three rewrites only the initial-state rows."""

    __slots__ = ("lin", "xs_ref", "us_ref", "l", "u")

    def __init__(self, lin, xs_ref, us_ref, l, u):  # noqa: E741
        self.lin, self.xs_ref, self.us_ref, self.l, self.u = lin, xs_ref, us_ref, l, u


class OSQPBackend:
    """The sparse QP of a ``HorizonProblem`` on OSQP (module docstring).

    Args:
        problem: the ``stack.horizon.HorizonProblem`` (mode "lti" or "ltv").
        options: option records; the ``OSQPOptions`` among them (default ``OSQP_DEFAULTS``).

    Attributes:
        P: [nz, nz] the cost matrix (upper triangular CSC); A: [n_con, nz] the constraint
            matrix template (the goal's Jacobians and rows); setup_vectors: (q, l, u) at the goal.
        row_blocks: the ``RowBlock`` list of the constraint rows; n_con: their number.
        settings: the OSQP settings dict.  rho0: OSQP's initial rho.

    Raises:
        SolverError: OSQP refused the QP at the goal.
    """

    name = "osqp"

    def __init__(self, problem, options=()):
        self.problem = pb = problem
        self.options = options_of(options, OSQPOptions)
        self.settings = self.options.settings()
        lay = pb.layout
        N, nx, nu = pb.N, pb.nx, pb.nu
        self.N, self.nx, self.nu = N, nx, nu
        self.P, self.A, self.row_blocks = osqp_constraint_blocks(pb)
        if pb.task is not None:
            # CSC positions of the upper entries (iu, ju) of every knot's state weight
            # [N+1, n], and their values without the task (Q, and P at knot N).
            self.P.sort_indices()
            iu, ju = np.nonzero(np.triu(task_pattern(pb)))
            self.P_rc = (iu, ju)
            Pcols = np.repeat(np.arange(lay.nz), np.diff(self.P.indptr))
            pkeys = Pcols * lay.nz + self.P.indices
            k = np.arange(N + 1)[:, None] * nx
            self.P_pos = np.searchsorted(pkeys, (k + ju[None, :]) * lay.nz + k + iu[None, :])
            self.P_base = np.vstack([np.broadcast_to(pb.Q[iu, ju], (N, len(iu))), pb.P[iu, ju][None, :]])
            self.P.data[self.P_pos] = self.P_base
        self.rows = {b.name: slice(b.start, b.start + b.size) for b in self.row_blocks}
        self.n_con = self.A.shape[0]
        n_con = self.n_con
        # CSC data positions of the entries of A_k [N, nx*nx] and B_k [N, nx*nu]
        # (row-major within each block): the in-place map of the LTV update.
        # The CSC entries sorted by (column, row) have the keys col * n_con + row.
        cols = np.repeat(np.arange(lay.nz), np.diff(self.A.indptr))
        keys = cols * n_con + self.A.indices
        row = self.rows["dynamics"].start + np.arange(N)[:, None, None] * nx + np.arange(nx)[None, :, None]
        col_A = np.arange(N)[:, None, None] * nx + np.arange(nx)[None, None, :]  # [N, 1, nx]
        col_B = lay.nX + np.arange(N)[:, None, None] * nu + np.arange(nu)[None, None, :]  # [N, 1, nu]
        A_pos = np.searchsorted(keys, col_A * n_con + row).reshape(N, nx * nx)
        B_pos = np.searchsorted(keys, col_B * n_con + row).reshape(N, nx * nu)
        self.AB_pos = np.concatenate((A_pos, B_pos), axis=1)  # [N, nx (nx + nu)]: one index
        if lay.n_c:
            # CSC positions of G_k's structural entries [N, n_pattern] (pattern row-major).
            pr, pc = np.nonzero(pb.constraints.pattern)
            self.G_rc = (pr, pc)
            row = self.rows["constraints"].start + np.arange(N)[:, None] * lay.n_c + pr[None, :]
            col = nx + np.arange(N)[:, None] * nx + pc[None, :]
            self.G_pos = np.searchsorted(keys, col * n_con + row)
        # The template matrix keeps the goal's (A, B) blocks; every workspace copies it.
        As, Bs = np.broadcast_to(pb.A0, (N, nx, nx)), np.broadcast_to(pb.B0, (N, nx, nu))
        self.A.data[self.AB_pos] = np.concatenate((np.reshape(As, (N, -1)), np.reshape(Bs, (N, -1))), axis=1)
        if lay.n_c:  # the template holds the rows linearised at the goal
            G, _ = pb.constraints.rows(pb.xbar0[1:])
            self.A.data[self.G_pos] = G[:, self.G_rc[0], self.G_rc[1]]
        # The goal's bounds in deviations (the activity counts of MPCInfo).
        self._du_lo0, self._du_hi0 = pb.u_lower - pb.u_goal, pb.u_upper - pb.u_goal
        self._dx_lo0, self._dx_hi0 = pb.x_lower - pb.x_goal, pb.x_upper - pb.x_goal
        self._q_zero = self._cost_vector(np.zeros((N + 1, nx)), np.zeros((N, nu)))
        self.setup_vectors = self._vectors(pb.x_goal, pb.xbar0, pb.ubar0, np.zeros((N, nx)), pb.xbar0, pb.ubar0)
        bad = bad_vectors(*self.setup_vectors, row_name=self.row_name)
        if bad is None:
            try:
                self.default_workspace = self.make_workspace()
            except (*_OSQP_ERRORS, ValueError) as exc:  # OSQP's data validation, with an exit code
                bad = f"OSQP setup failed ({type(exc).__name__} {exc})"
        if bad is not None:
            raise SolverError(f"MPC: OSQP refused the QP at the goal x_goal = {pb.x_goal.tolist()}: {bad}")
        self.rho0 = float(self.default_workspace.osqp.get_settings().rho)

    def make_workspace(self) -> OSQPWorkspace:
        """A new OSQP workspace, set up at the goal (a cold start)."""
        return OSQPWorkspace(self)

    # ------------------------------------------------------------ vectors
    def _cost_vector(self, rx, ru):
        """q [nz] for the reference (rx [N+1, nx], ru [N, nu]) in deviations."""
        pb, N = self.problem, self.N
        lay = pb.layout
        return np.concatenate(((-(rx[:N] @ pb.Q)).ravel(), -(pb.P @ rx[N]), (-(ru @ pb.R)).ravel(),
                               pb.rho1 * np.ones(lay.nS + lay.nT + lay.nA)))

    def _vectors(self, x, xbar, ubar, c, xs_ref, us_ref, hc=None):
        """q, l, u for measured x, linearisation (xbar, ubar, defects c) and
        reference (xs_ref [N+1], us_ref [N])."""
        pb = self.problem
        if (xs_ref is xbar or np.array_equal(xs_ref, xbar)) and (us_ref is ubar or np.array_equal(us_ref, ubar)):
            q = self._q_zero  # rx = 0, ru = 0 (LTV about the reference): the same numbers every step
        else:
            q = self._cost_vector(xs_ref - xbar, us_ref - ubar)
        l = np.empty(self.n_con)  # noqa: E741
        u = np.empty(self.n_con)
        rows = self.rows
        l[rows["initial_state"]] = u[rows["initial_state"]] = x - xbar[0]
        l[rows["dynamics"]] = u[rows["dynamics"]] = -c.ravel()
        l[rows["torque"]] = (pb.u_lower - ubar).ravel()
        u[rows["torque"]] = (pb.u_upper - ubar).ravel()
        if pb.has_limits:
            lo = (pb.x_lower - xbar[1:]).ravel()
            hi = (pb.x_upper - xbar[1:]).ravel()
            if pb.layout.nS:
                l[rows["state_lower"]], u[rows["state_lower"]] = lo, np.inf  # dx + s >= lo
                l[rows["state_upper"]], u[rows["state_upper"]] = -np.inf, hi  # dx - s <= hi
                l[rows["slack"]], u[rows["slack"]] = 0.0, np.inf
            else:
                l[rows["state"]], u[rows["state"]] = lo, hi
        if pb.layout.n_c:
            l[rows["constraints"]] = -np.inf
            u[rows["constraints"]] = np.inf if hc is None else hc.ravel()
            if pb.layout.nT:
                l[rows["constraint_slack"]], u[rows["constraint_slack"]] = 0.0, np.inf
        if pb.acceleration is not None:
            lo, hi = (b.ravel() for b in pb.acceleration.bounds(xbar))
            if pb.layout.nA:
                l[rows["acceleration_lower"]], u[rows["acceleration_lower"]] = lo, np.inf
                l[rows["acceleration_upper"]], u[rows["acceleration_upper"]] = -np.inf, hi
                l[rows["acceleration_slack"]], u[rows["acceleration_slack"]] = 0.0, np.inf
            else:
                l[rows["acceleration"]], u[rows["acceleration"]] = lo, hi
        return q, l, u

    def _load_vectors(self, ws, x, lin, xs_ref, us_ref, hc=None):
        """Send this step's q, l, u to ``ws``'s solver; None, or why OSQP did not take them.

        When the linearisation is the one of the vectors the solver holds and
        the reference is theirs too, only the initial-state rows of l and u
        change: those rows are validated and l, u sent.
        """
        nx, pb = self.nx, self.problem
        vec = ws.vectors
        d = x - lin.xbar[0]
        if (vec is not None and vec.lin is lin and (vec.xs_ref is xs_ref or np.array_equal(vec.xs_ref, xs_ref))
                and (vec.us_ref is us_ref or np.array_equal(vec.us_ref, us_ref))):
            bad_h = hc is not None and (np.isnan(hc).any() or (hc <= -OSQP_INFTY).any())
            if bad_h or not np.all(np.abs(d) <= OSQP_INFTY):  # NaN, or beyond OSQP's infinity: name the row
                l, u = vec.l.copy(), vec.u.copy()  # noqa: E741
                l[:nx] = u[:nx] = d
                if hc is not None:
                    u[self.rows["constraints"]] = hc.ravel()
                ws.vectors = None
                return bad_vectors(None, l, u, row_name=self.row_name)
            vec.l[:nx] = vec.u[:nx] = d
            if hc is not None:
                vec.u[self.rows["constraints"]] = np.minimum(hc.ravel(), OSQP_INFTY)
            rejected = ws.send(l=vec.l, u=vec.u)
        else:
            ws.vectors = None
            q, l, u = self._vectors(x, lin.xbar, lin.ubar, lin.c, xs_ref, us_ref, hc)  # noqa: E741
            # As osqp.OSQP.update: bounds clipped to OSQP's infinity, then
            # l <= u (which a NaN fails) -- bad_vectors says which row fails.
            lc, uc = np.maximum(l, -OSQP_INFTY), np.minimum(u, OSQP_INFTY)
            if not (np.isfinite(q).all() and (lc <= uc).all()):
                return bad_vectors(q, l, u, row_name=self.row_name)
            l, u = lc, uc  # noqa: E741
            rejected = ws.send(q=q, l=l, u=u)
            vec = _Vectors(lin, xs_ref if xs_ref is pb.xbar0 else np.array(xs_ref),
                           us_ref if us_ref is pb.ubar0 else np.array(us_ref), l, u)
        ws.vectors = vec if rejected is None else None
        return rejected

    # --------------------------------------------------------------- steps
    def load_dynamics(self, ws, lin) -> str | None:
        """Write the LTV Jacobians of ``lin`` into ``ws``'s matrix and send it (with constraint
        rows: once, with the step's rows); None, or why OSQP refused it."""
        ws.A_data[self.AB_pos] = lin.ab
        if self.problem.layout.n_c:  # sent once with this step's constraint rows (``_load_constraint_matrix``)
            ws.lin, ws.dirty = lin, True
            return None
        rejected = ws.update(Ax=ws.A_data)
        ws.lin = lin if rejected is None else None
        return rejected

    def _load_constraint_matrix(self, ws, rows, rejected):
        """Write this step's G values (and the LTV Jacobians) into the OSQP
        matrix and send it once; the step's rejection reason, or None."""
        if rejected is None and rows is not None:
            G = rows[0]
            if not (ws.G_loaded is G or (ws.G_loaded is not None and np.array_equal(ws.G_loaded, G))):
                ws.A_data[self.G_pos] = G[:, self.G_rc[0], self.G_rc[1]]
                ws.G_loaded, ws.dirty = G, True
        if rejected is not None:
            # the matrix waits: what the solver holds is no longer known
            ws.lin = ws.G_loaded = None
            ws.dirty = True
            return rejected
        if ws.dirty:
            rejected = ws.update(Ax=ws.A_data)
            if rejected is not None:
                ws.lin = ws.G_loaded = None
            else:
                ws.dirty = False
        return rejected

    def _load_task(self, ws, lin, xs_ref, us_ref, cost) -> str | None:
        """Send the step's task terms (``stack.task.TaskCost``): the knots' state weights
        Q_k + dQ_k into P's values, and q with the linear terms dq; None, or why not."""
        nX = self.problem.layout.nX
        xbar, ubar = lin.xbar, lin.ubar
        if (xs_ref is xbar or np.array_equal(xs_ref, xbar)) and (us_ref is ubar or np.array_equal(us_ref, ubar)):
            q = self._q_zero.copy()
        else:
            q = self._cost_vector(xs_ref - xbar, us_ref - ubar)
        q[:nX] += cost.dq.ravel()
        Px = self.P.data.copy()
        Px[self.P_pos] = self.P_base + cost.dQ[:, self.P_rc[0], self.P_rc[1]]
        if not (np.isfinite(q).all() and np.isfinite(Px).all()):
            return "non-finite task-space cost terms"
        return ws.send(q=q, Px=Px)

    def solve_step(self, ws, memory, x, lin, xs_ref, us_ref, rejected, rows=None, cost=None) -> StepResult:
        """Load and solve one step on OSQP (``rejected``: why the step's data cannot be used, or None;
        ``cost``: the step's ``stack.task.TaskCost``, or None)."""
        if self.problem.layout.n_c:
            rejected = self._load_constraint_matrix(ws, rows, rejected)
        if rejected is None:
            rejected = self._load_vectors(ws, x, lin, xs_ref, us_ref, None if rows is None else rows[1])
        if rejected is None and cost is not None:
            rejected = self._load_task(ws, lin, xs_ref, us_ref, cost)
        solver = ws.osqp
        if rejected is not None:
            # OSQP kept (part of) an earlier problem: never solve or report it.
            # The next step sends every vector again.
            ws.vectors = None
            return StepResult(status=f"update rejected: {rejected}", ok=False, rho=memory.rho)
        if memory.solved:
            solver.warm_start(memory.z[self.problem.layout.shift_idx], None)  # a refused warm start costs iterations
        solver.solve()  # osqp.OSQP.solve without its result object
        info = solver.info
        status = info.status
        z = solver.solution.x if status == "solved" else None
        ok = z is not None and bool(np.isfinite(z).all())
        rho = memory.rho
        if info.rho_updates:
            rho = float(solver.get_settings().rho)
        # OSQP's solve time excludes solution polishing; reported together.
        polish = float(info.polish_time)
        return StepResult(status=status, ok=ok, z=z, y=solver.solution.y if ok else None, rho=rho,
                          solve_time=float(info.solve_time) + polish, polish_time=polish,
                          update_time=float(info.update_time), iterations=int(info.iter),
                          objective=float(info.obj_val),
                          active=self._active_rows(z, lin.xbar, lin.ubar) if ok else (0, 0))

    def _active_rows(self, z, xbar, ubar) -> tuple[int, int]:
        """(torque rows, state-limit rows) of the plan z at (or beyond) their bounds, as the dense QP
        counts them (``bound_activity`` on the deviations)."""
        pb = self.problem
        N, nx, nu, lay = self.N, self.nx, self.nu, pb.layout
        du = z[lay.nX : lay.nX + lay.nU].reshape(N, nu)
        if pb.mode == "lti":
            n_u = np.count_nonzero(bound_activity(du, self._du_lo0, self._du_hi0))
        else:
            n_u = np.count_nonzero(bound_activity(du, pb.u_lower - ubar, pb.u_upper - ubar))
        if not pb.has_limits:
            return int(n_u), 0
        dx = z[nx : lay.nX].reshape(N, nx)
        if pb.mode == "lti":
            n_x = np.count_nonzero(bound_activity(dx, self._dx_lo0, self._dx_hi0))
        else:
            n_x = np.count_nonzero(bound_activity(dx, pb.x_lower - xbar[1:], pb.x_upper - xbar[1:]))
        return int(n_u), int(n_x)

    def row_name(self, i: int) -> str:
        """What constraint row i of the QP is, for messages."""
        nx, nu = self.nx, self.nu
        if i < nx:  # the initial-state rows come first
            return f"row {i}: initial state x[{i}]"
        for block in self.row_blocks:
            if block.start <= i < block.start + block.size:
                break
        else:
            return f"row {i}"
        r = i - block.start
        if block.name == "dynamics":
            k, j = divmod(r, nx)
            return f"row {i}: dynamics of step {k}, state {j}"
        if block.name == "torque":
            k, j = divmod(r, nu)
            return f"row {i}: torque bound of step {k}, joint {j}"
        if block.name.startswith("state"):
            k, j = divmod(r, nx)
            return f"row {i}: state limit of knot {k + 1}, state {j}"
        if block.name == "constraints":
            k, j = divmod(r, self.problem.layout.n_c)
            return f"row {i}: constraint {self.problem.constraints.names[j]!r} at knot {k + 1}"
        if block.name in ("acceleration", "acceleration_lower", "acceleration_upper"):
            k, j = divmod(r, self.problem.acceleration.nv)
            return f"row {i}: {self.problem.acceleration.spec.name} bound of step {k}, joint {j}"
        return f"row {i}: {block.name.replace('_', ' ')}"


register_backend("osqp", OSQPBackend)

# (RowBlock re-exported: MPC.row_blocks' records)
__all__ += ["RowBlock"]
