"""The condensed horizon QP on DAQP, set up once and updated each step (``DenseQP``).

DAQP (a dual active-set method, exact solutions, warm-started from the
previous working set) solves the QP in its LDP form: with a factor H = G'G
from the backward Riccati recursion and v = G U, DAQP gets an identity
Hessian and rows a' G^-1 (the closed-loop response to v).  Rows: every
bounded torque entry, then the bounded state entries of knots 1..N (soft:
DAQP soft rows, a violation v costing rho/2 v^2 + rho1 v), then the difference
rows (``stack.qp.difference``), then the knot rows (``KnotRows``: G_k dx_k <= h_k,
screened, ``stack.qp.screening``).
DAQP's exit flags are reported in OSQP's words where OSQP has one; a step
whose data are refused reports "update rejected: <why>".  Derivation,
measurements and the choice of DAQP: docs/mpc.md.
"""

from __future__ import annotations

import math
import time

import daqp
import numpy as np

from armstack.models.checks import (check_weight, expect_array, expect_dynamics_stacks, expect_grid, expect_grid_bounds,
                                    expect_option, expect_positive, expect_positive_int, expect_real, expect_shape)
from armstack.models.errors import LimitError, ShapeError
from armstack.stack import _condensed_kernels as kernels
from armstack.stack.qp.base import ACTIVE_RTOL
from armstack.stack.qp.condense import DenseSolution, KnotRows
from armstack.stack.qp.difference import DifferenceRowsPart
from armstack.stack.qp.screening import ACTIVE, DAQP_INFINITY, LOWER, SCREEN_SLOTS, SOFT, RowScreening

__all__ = ["DAQP_INFINITY", "DenseQP", "MODES"]

MODES = ("lti", "ltv")
# DAQP exit flags (docs: "Exit flags"), in OSQP's words where OSQP has them.
_STATUS = {
    2: "solved",  # soft optimal: the optimum of the softened problem
    1: "solved",
    -1: "primal infeasible",
    -2: "cycling detected",
    -3: "unbounded",
    -4: "maximum iterations reached",
    -5: "non-convex",
    -6: "initial working set overdetermined",
    -7: "run time limit reached",
    -8: "unsupported problem",
}
# Exit flags after which a warm-started solve is retried once from an empty working set.
_RETRY_COLD = (-2, -6)


class DenseQP(RowScreening, DifferenceRowsPart):
    """The condensed MPC QP of a horizon, set up once and solved by DAQP at every step.

    Args:
        N: horizon (steps).
        Q: [nx, nx] PSD, R: [nu, nu] PD stage weights; P: [nx, nx] PSD terminal weight.
        A: [nx, nx] or [N, nx, nx], B: [nx, nu] or [N, nx, nu]: the dynamics
            (one pair for every step, or one per step).  ``mode="lti"`` keeps
            them; ``mode="ltv"`` takes new ones at each ``update``.
        u_lower, u_upper: [nu] or [N, nu] hard bounds on du_k (-inf / inf: none).
            The bounded entries (finite on either side) get a constraint row.
        x_lower, x_upper: optional [nx] or [N, nx] bounds on dx_1 .. dx_N
            (row k is knot k+1; -inf / inf: none); the bounded entries are
            fixed here.  Soft (slack penalty rho/2 s^2 + rho1 s) unless
            ``soft=False``.
        rho, rho1: quadratic and L1 slack weights (as ``stack.mpc.MPC``).
        max_iter: DAQP's iteration limit.
        primal_tol: DAQP's primal feasibility tolerance (in units of the
            normalised constraint rows).
        knot_rows: ``KnotRows`` blocks of rows G_k dx_k <= h_k on knots
            1..N (module docstring); their G and h come with every ``update``
            (until then every row is G = 0, h = +inf).
        diff_rows: a ``stack.qp.difference.DifferenceRows`` block of rows on
            D (dx_{k+1} - dx_k), k = 0..N-1, after the state-bound rows; their
            bounds come with every ``update`` (until then -inf, inf).
        screen: knot rows farther than this from their bound at the guess
            (state-space distance, module docstring) are left out of DAQP's
            QP until a solution violates them; None: every row always.

    Raises:
        ShapeError, WeightError, LimitError (NaN bounds, an infinity on the
        wrong side, lower > upper), UnknownNameError (mode), ValueError.
    """

    def __init__(self, *, N: int, Q, R, P, A, B, u_lower, u_upper, x_lower=None, x_upper=None,
                 mode: str = "lti", soft: bool = True, rho: float = 1e4, rho1: float = 1e3,
                 max_iter: int = 10000, primal_tol: float = 1e-8, knot_rows=(), screen: float | None = 0.1,
                 diff_rows=None):
        self.N = N = expect_positive_int(N, "N")
        self.mode = expect_option(mode, MODES, "mode")
        As, Bs = expect_dynamics_stacks(A, B, N)
        self.nx, self.nu = nx, nu = Bs.shape[1:]
        self.Q = check_weight(Q, nx, "Q", definite=False)
        self.R = check_weight(R, nu, "R", definite=True)
        self.P = check_weight(P, nx, "P", definite=False)
        self.soft = bool(soft)
        self.rho = expect_positive(rho, "rho")
        self.rho1 = expect_positive(rho1, "rho1", allow_zero=True)
        self.max_iter = expect_positive_int(max_iter, "max_iter")
        self.primal_tol = expect_positive(primal_tol, "primal_tol")
        self.u_lower, self.u_upper = expect_grid_bounds(u_lower, u_upper, N, nu, ("u_lower", "u_upper"))
        if x_lower is None and x_upper is None:
            self.x_lower, self.x_upper = np.full((N, nx), -np.inf), np.full((N, nx), np.inf)
        else:
            x_lower = np.full(nx, -np.inf) if x_lower is None else x_lower
            x_upper = np.full(nx, np.inf) if x_upper is None else x_upper
            self.x_lower, self.x_upper = expect_grid_bounds(x_lower, x_upper, N, nx, ("x_lower", "x_upper"))
        # Constraint rows: the bounded entries of the flattened [N*nu] torque and
        # [N*nx] state bounds, torque rows first.
        self._u_sel = np.flatnonzero(np.isfinite(self.u_lower) | np.isfinite(self.u_upper))
        self._x_sel = np.flatnonzero(np.isfinite(self.x_lower) | np.isfinite(self.x_upper))
        self._u_bounded = (np.isfinite(self.u_lower) | np.isfinite(self.u_upper)).reshape(-1)
        self._x_bounded = (np.isfinite(self.x_lower) | np.isfinite(self.x_upper)).reshape(-1)
        self._u_lo_f, self._u_hi_f = self.u_lower.reshape(-1), self.u_upper.reshape(-1)
        self._x_lo_f, self._x_hi_f = self.x_lower.reshape(-1), self.x_upper.reshape(-1)
        self.n_u_rows, self.n_x_rows = len(self._u_sel), len(self._x_sel)
        self._all_u_rows = self.n_u_rows == N * nu
        self.knot_rows = tuple(knot_rows)
        soft_k, weight_k = [], []
        for b in self.knot_rows:
            if not isinstance(b, KnotRows) or int(b.m) < 0:
                raise ValueError(f"knot_rows: expected KnotRows blocks, got {b!r}")
            sb = np.zeros(b.m, bool) if b.soft is None else np.asarray(b.soft, dtype=bool).reshape(-1)
            wb = np.ones(b.m) if b.weights is None else np.asarray(b.weights, dtype=float).reshape(-1)
            if sb.shape != (b.m,) or wb.shape != (b.m,):
                raise ShapeError(f"knot_rows {b.name!r}: soft, weights: expected ({b.m},), got {sb.shape}, {wb.shape}")
            if np.any(sb & ~(wb > 0)):
                raise ValueError(f"knot_rows {b.name!r}: weights of soft rows: expected > 0, got {wb[sb].tolist()!r}")
            soft_k.append(sb)
            weight_k.append(wb)
        self.n_knot = int(sum(b.m for b in self.knot_rows))  # knot rows per knot, every block
        self._knot_soft = np.concatenate(soft_k) if soft_k else np.zeros(0, bool)  # [n_knot]
        self._any_knot_soft = bool(self._knot_soft.any())
        self._knot_w = np.concatenate(weight_k) if weight_k else np.zeros(0)
        self.n_k_rows = N * self.n_knot
        self._diff_init(diff_rows)
        self.n_fixed_rows = self.n_u_rows + self.n_x_rows + self.n_d_rows
        self.n_rows = self.n_fixed_rows + self.n_k_rows
        self.n_vars = N * nu
        self._soft_rows = self.soft and self.n_x_rows > 0
        self._sense = np.zeros(self.n_rows, dtype=np.intc)
        if self.soft:
            self._sense[self.n_u_rows:self.n_u_rows + self.n_x_rows] = SOFT
        if self._diff_soft:
            self._sense[self.n_u_rows + self.n_x_rows:self.n_fixed_rows] = SOFT
        # DAQP rows of the knot rows: block-major, then knot, then row; the map
        # from the [N, n_knot] layout (blocks side by side) to DAQP's order.
        order, a = [], 0
        for b in self.knot_rows:
            order.append((np.arange(N)[:, None] * self.n_knot + a + np.arange(b.m)[None, :]).ravel())
            a += b.m
        self._knot_order = np.concatenate(order) if order else np.zeros(0, int)
        if len(self.knot_rows) <= 1:
            self._knot_order = slice(None)  # one block: knot-major already
        knot_soft_rows = np.broadcast_to(self._knot_soft, (N, self.n_knot)).ravel()[self._knot_order]
        self._sense[self.n_fixed_rows:][knot_soft_rows] = SOFT
        self._knot_G = np.zeros((N, self.n_knot, nx))
        self._knot_h = np.full((N, self.n_knot), np.inf)
        # Row screening (module docstring): DAQP holds the fixed rows and
        # ``_cap`` slots for the working knot rows ``_W`` (flat indices
        # k n_knot + j, ascending); ``_knot_pos`` places a flat row in the
        # knot part of the full row layout (that of ``lam``).
        self.screen = None if screen is None else expect_positive(screen, "screen", allow_zero=True)
        self._screening = self.screen is not None and self.n_k_rows > 0
        self._knot_pos = np.empty(self.n_k_rows, dtype=np.int64)
        self._knot_pos[np.arange(self.n_k_rows)[self._knot_order]] = np.arange(self.n_k_rows)
        self._cap0 = min(self.n_k_rows, SCREEN_SLOTS) if self._screening else self.n_k_rows
        self._cap = self._cap0
        self._sparse_steps = 0  # consecutive steps whose working rows filled at most a quarter of the slots
        self._W = np.zeros(0, dtype=np.int64)
        self._lam_full = None  # the warm start's multipliers (full layout), screening only
        self._no_lam = np.zeros(self.n_rows)
        self._no_warm = np.zeros(self.n_k_rows, dtype=bool)
        self._n_qp = self.n_fixed_rows + self._cap  # DAQP's rows
        # The row matrix of the LDP variables with knot rows: two buffers, the
        # one DAQP was last given and the one the next new matrix is written to
        # (no [rows, N nu] allocation a step).
        self._M_bufs = [np.zeros((self._n_qp, N * nu)), np.zeros((self._n_qp, N * nu))] if self.n_k_rows else []
        self._M_next = 1
        self._zeros_rx, self._zeros_ru = np.zeros((N + 1, nx)), np.zeros((N, nu))
        self._zeros_c = np.zeros((N, nx))
        # The stage weights the factor was made with: one Q ([1, nx, nx]) and P, or
        # the last ``update``'s per-knot weights; lx the linear state terms.
        self._Qs1 = np.ascontiguousarray(self.Q[None])
        self._Qs, self._PN, self._zeros_lx = self._Qs1, self.P, np.zeros((N + 1, nx))
        loaded = self._factor(As, Bs, self._Qs, self._PN)
        if isinstance(loaded, str):
            raise ValueError(f"DenseQP: the condensed QP of the given A, B cannot be set up: {loaded}")
        self._As, self._Bs, self._Ginv, self._Scl, self._M = loaded
        if self.n_k_rows:
            self._M_bufs[0][: self.n_fixed_rows] = self._M
            self._M = self._M_bufs[0]
        _, f, up, lo, _, _ = kernels.step_vectors(self._As, self._Bs, self._zeros_c, self._Qs, self.R, self._PN,
                                                   np.zeros(nx), self._zeros_rx, self._zeros_ru, self._zeros_lx,
                                                   self._Ginv,
                                                   self._u_lo_f, self._u_hi_f, self._u_sel, self._u_bounded,
                                                   self._x_lo_f, self._x_hi_f, self._x_sel, self._x_bounded,
                                                   False, np.inf)
        np.clip(up, -DAQP_INFINITY, DAQP_INFINITY, out=up)
        np.clip(lo, -DAQP_INFINITY, DAQP_INFINITY, out=lo)
        if self.n_d_rows:
            up = np.concatenate((up, np.full(self.n_d_rows, DAQP_INFINITY)))
            lo = np.concatenate((lo, np.full(self.n_d_rows, -DAQP_INFINITY)))
        if self.n_k_rows:
            up = np.concatenate((up, np.full(self._cap, DAQP_INFINITY)))
            lo = np.concatenate((lo, np.full(self._cap, -DAQP_INFINITY)))
        # Soft rows' quadratic weights (DAQP's rho = 1/w), in the full layout.
        self._has_soft = bool((self.soft and self.n_x_rows) or self._knot_soft.any() or self._diff_soft)
        self._rho_s = np.full(self.n_rows, 1.0 / self.rho)
        if self._diff_soft:
            self._rho_s[self.n_u_rows + self.n_x_rows:self.n_fixed_rows] = 1.0 / diff_rows.weight
        w_knot = np.broadcast_to(self._knot_w, (N, self.n_knot)).ravel()[self._knot_order]
        self._rho_s[self.n_fixed_rows:] = np.where(w_knot > 0, 1.0 / np.where(w_knot > 0, w_knot, 1.0), 1.0 / self.rho)
        self._full_sense = self._sense
        if self._screening:
            self._sense = self._slot_sense(self._W, None)
        self._setup_daqp(f, self._M, up, lo, self._sense.copy(), self._slot_rho(self._W))
        self._pending = self._pending_W = None
        self._rejected = "no update since the QP was set up"
        self._step = None
        self._condense_time = 0.0

    def _setup_daqp(self, f, M, up, lo, sense, rho_s) -> None:
        """A new DAQP model on these data (rows: the fixed rows, then the knot rows or slots)."""
        model = daqp.Model()
        flag, _ = model.setup(np.eye(self.n_vars), f, M, up, lo, sense)
        if flag < 0:
            raise ValueError(f"DenseQP: DAQP refused the QP at setup (exit flag {flag})")
        model.settings = {"iter_limit": self.max_iter, "primal_tol": self.primal_tol}
        if self._has_soft:
            self._soft_weights(model, rho_s)
        self._daqp, self._daqp_rows, self._f_last = model, len(up), f

    def _soft_weights(self, model, rho_s) -> None:
        """Give ``model`` its rows' soft weights: quadratic 1/rho_s, L1 rho1."""
        m = len(rho_s)
        model.soft_weights(rho_l=rho_s, rho_u=rho_s.copy(), w_l=np.full(m, self.rho1), w_u=np.full(m, self.rho1))

    # ------------------------------------------------------------ screening
    # ---------------------------------------------------------------- data
    def _factor(self, As, Bs, Qs, PN):
        """(As, Bs, Ginv, Scl, M) of new dynamics or stage weights (Qs [1 or N, nx, nx],
        terminal PN [nx, nx]), or why they cannot be used."""
        if not (math.isfinite(np.add.reduce(As, axis=None)) and math.isfinite(np.add.reduce(Bs, axis=None))):
            for name, arr in (("As", As), ("Bs", Bs)):
                bad = ~np.isfinite(arr)
                if bad.any():
                    idx = tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), arr.shape))
                    where = ", ".join(map(str, idx))
                    return f"non-finite dynamics entry {name}[{where}] = {float(arr[idx])!r}"
        Ginv, Scl, ok = kernels.factor(As, Bs, Qs, self.R, PN)
        if not ok:
            return ("the Riccati factorisation of the condensed Hessian failed "
                    "(R + B'SB not positive definite)")
        if self._all_u_rows:
            rows = [Ginv]
        else:
            rows = [Ginv[self._u_sel]]
        if self.n_x_rows:
            rows.append(Scl[self._x_sel])
        if self.n_d_rows:
            rows.append(self._diff_matrix(Scl))
        M = rows[0] if len(rows) == 1 else np.concatenate(rows)
        return As, Bs, Ginv, Scl, M

    def update(self, x0, *, rx=None, ru=None, u_lower=None, u_upper=None, x_lower=None, x_upper=None,
               As=None, Bs=None, cs=None, knot=None, knot_guess=None, stage=None, diff=None) -> str | None:
        """Load one step's data; the next ``solve`` solves it.

        Args:
            x0: [nx] initial state deviation.
            rx: [N+1, nx] state reference (deviations; default 0; rx_0 only
                shifts the objective).  ru: [N, nu] control reference (default 0).
            u_lower, u_upper: [nu] or [N, nu] torque bounds of this step
                (default: those given at construction).
            x_lower, x_upper: [nx] or [N, nx] state bounds of knots 1..N
                (default: those at construction); finite only where the
                construction's were.
            As: [N, nx, nx] (or [nx, nx]), Bs: [N, nx, nu] (or [nx, nu]):
                ``mode="ltv"`` only: new dynamics, factorised now (default:
                keep the loaded ones).
            cs: [N, nx] affine terms c_k (default 0).
            knot: (G [N, n_knot, nx], h [N, n_knot]) of the knot rows, the
                blocks side by side in ``knot_rows`` order (default: the
                last ones given); G_k dx_k <= h_k, h = +inf for a row that holds always.
            knot_guess: [N, nx] the guess of dx_1 .. dx_N the screening of the
                knot rows measures their distance at (default 0: the
                linearisation itself).
            stage: (Qs [N, nx, nx], PN [nx, nx], lx [N+1, nx]): this step's stage
                weights Q_k of knots 0..N-1, terminal weight and linear state
                terms lx_k' dx_k (time-varying costs, e.g. Gauss-Newton task
                terms; factorised now unless equal to the last ones); default:
                Q, P of the construction, no linear terms.
            diff: (lo [N, m], hi [N, m]) the bounds of the difference rows (default: the last given).

        Returns:
            None if the data were loaded, otherwise why not (non-finite
            numbers, crossed bounds, bounds beyond DAQP's infinity, a failed
            factorisation); the next ``solve`` then reports
            "update rejected: <why>" without solving.

        Raises:
            ShapeError: wrong sizes.  LimitError: a state bound on an entry
            that had none at construction.  ValueError: As/Bs in ``mode="lti"``.
        """
        t0 = time.perf_counter()
        N, nx, nu = self.N, self.nx, self.nu
        x0 = expect_array(x0, (nx,), "x0")
        rx = self._zeros_rx if rx is None else expect_array(rx, (N + 1, nx), "rx")
        ru = self._zeros_ru if ru is None else expect_array(ru, (N, nu), "ru")
        cs = self._zeros_c if cs is None else expect_array(cs, (N, nx), "cs")
        u_lo = self._u_lo_f if u_lower is None else expect_grid(u_lower, N, nu, "u_lower").reshape(-1)
        u_hi = self._u_hi_f if u_upper is None else expect_grid(u_upper, N, nu, "u_upper").reshape(-1)
        x_lo = self._x_lo_f if x_lower is None else expect_grid(x_lower, N, nx, "x_lower").reshape(-1)
        x_hi = self._x_hi_f if x_upper is None else expect_grid(x_upper, N, nx, "x_upper").reshape(-1)
        new_bounds = not (u_lower is None and u_upper is None and x_lower is None and x_upper is None)
        new_dynamics = As is not None or Bs is not None
        Qs, PN, lx = (self._Qs1, self.P, self._zeros_lx) if stage is None else stage
        if stage is not None:
            Qs = expect_array(Qs, (N, nx, nx), "Qs")
            PN, lx = expect_array(PN, (nx, nx), "PN"), expect_array(lx, (N + 1, nx), "lx")
        new_stage = not (Qs is self._Qs or np.array_equal(Qs, self._Qs)) or not (
            PN is self._PN or np.array_equal(PN, self._PN))
        if new_dynamics and self.mode != "ltv":
            raise ValueError("DenseQP.update: As/Bs are taken in mode='ltv' only "
                             "(mode='lti' is factorised once)")
        self._pending, self._pending_W, self._rejected = None, None, None
        rejected = loaded = None
        if new_dynamics or new_stage:
            A_new, B_new = self._As, self._Bs
            if new_dynamics:
                A_new, B_new = expect_dynamics_stacks(self._As if As is None else As,
                                                      self._Bs if Bs is None else Bs, N, nx=nx, nu=nu)
            # The same matrices again (LTV about a fixed reference): nothing to factorise.
            if new_stage or not (np.array_equal(A_new, self._As) and np.array_equal(B_new, self._Bs)):
                loaded = self._factor(A_new, B_new, Qs, PN)
                if isinstance(loaded, str):
                    rejected, loaded = loaded, None
        knot_G, knot_h = self._knot_G, self._knot_h
        if knot is not None:
            if not self.n_knot:
                raise ValueError("DenseQP.update: knot rows given to a QP built without knot_rows")
            knot_G = expect_array(knot[0], (N, self.n_knot, nx), "knot G")
            knot_h = expect_array(knot[1], (N, self.n_knot), "knot h")
        if rejected is None:
            As_, Bs_, Ginv = loaded[:3] if loaded else (self._As, self._Bs, self._Ginv)
            xf, f, up, lo, code, i = kernels.step_vectors(
                As_, Bs_, cs, Qs, self.R, PN, x0, rx, ru, lx, Ginv, u_lo, u_hi, self._u_sel,
                self._u_bounded, x_lo, x_hi, self._x_sel, self._x_bounded, new_bounds, DAQP_INFINITY)
            if code != kernels.OK:
                rejected = self._reason(code, i, x0, rx, ru, cs, u_lo, u_hi, x_lo, x_hi, lo, up)
            elif self.n_d_rows:
                d_lo, d_up, rejected = self._diff_bounds(xf, diff, DAQP_INFINITY)
                up, lo = np.concatenate((up, d_up)), np.concatenate((lo, d_lo))
        new_knot_M = False
        if rejected is None and self.n_k_rows:
            # G_k dx_k <= h_k with dx_{1..N} = Scl v + xf_{1..N}: rows G_k Scl_k, bounds h_k - G_k xf_k.
            new_knot_M = bool(loaded) or (knot is not None and not np.array_equal(knot_G, self._knot_G))
            k_up2, code, r = kernels.knot_bounds(knot_G, knot_h, xf, DAQP_INFINITY)  # [N, n_knot]
            if code == 1:
                rejected = "non-finite knot-row data (G or h)"
            elif code == 2:
                value = float(knot_h.flat[r] - knot_G.reshape(-1, nx)[r] @ xf[1 + r // self.n_knot])
                rejected = (f"knot-row bound {value:.6g} cannot be met or is not a number "
                            f"({self._row_name(self.n_fixed_rows + int(self._knot_pos[r]))})")
            elif not self._screening:
                k_up = k_up2.ravel()[self._knot_order]
                up = np.concatenate((up, np.minimum(k_up, DAQP_INFINITY)))
                lo = np.concatenate((lo, np.full(self.n_k_rows, -DAQP_INFINITY)))
        if rejected is not None:
            self._rejected = rejected
            self._condense_time = time.perf_counter() - t0
            return rejected
        # (DAQP's update cannot take empty arrays: without rows only f changes.)
        data = {"f": f, "bupper": up, "blower": lo} if self.n_rows else {"f": f}
        if loaded:
            self._As, self._Bs, self._Ginv, self._Scl, M_fixed = loaded
            self._Qs, self._PN = Qs, PN
            if not self.n_k_rows:
                self._M = M_fixed
                if self.n_rows:
                    data["A"] = self._M
        if self._screening:
            if knot_guess is not None:
                knot_guess = expect_array(knot_guess, (N, nx), "knot_guess")
            nf = self.n_fixed_rows
            W = self._working_rows(knot_G, knot_h, knot_guess, self._lam_full)
            new_rows = new_knot_M or not np.array_equal(W, self._W)
            up_all, lo_all, sense, new_rows = self._load_slots(W, knot_G, k_up2, M_fixed if loaded else self._M[:nf],
                                                               up, lo, self._lam_full, new_rows)
            if new_rows:
                data["A"] = self._M
            data.update(bupper=up_all, blower=lo_all, sense=sense)
            self._pending_W = W
            self._screen_data = (k_up2, up, lo)
            new_knot_M = False
        if new_knot_M:
            nf, buf = self.n_fixed_rows, self._M_bufs[self._M_next]
            if nf:
                buf[:nf] = M_fixed if loaded else self._M[:nf]
            Scl3 = self._Scl.reshape(N, nx, -1)
            if isinstance(self._knot_order, slice):
                np.matmul(knot_G, Scl3, out=buf[nf:].reshape(N, self.n_knot, -1))
            else:
                buf[nf:] = np.matmul(knot_G, Scl3).reshape(self.n_k_rows, -1)[self._knot_order]
            self._M, self._M_next = buf, 1 - self._M_next
            data["A"] = self._M
        if knot is not None:
            self._knot_G, self._knot_h = np.array(knot_G), np.array(knot_h)  # (copies: compared with the next)
        self._pending = data
        self._step = (xf, rx, ru, u_lo, u_hi, x_lo, x_hi, lx)
        self._condense_time = time.perf_counter() - t0
        return None

    def _reason(self, code, i, x0, rx, ru, cs, u_lo, u_hi, x_lo, x_hi, lo, up) -> str:
        """Why ``step_vectors`` refused a step (``code``, ``i`` as it returned them)."""
        N, nx, nu = self.N, self.nx, self.nu
        if code == kernels.NON_FINITE:
            for name, arr in (("x0", x0), ("rx", rx), ("ru", ru), ("cs", cs)):
                bad = ~np.isfinite(arr)
                if bad.any():
                    idx = np.unravel_index(int(np.argmax(bad)), arr.shape)
                    return f"non-finite {name}[{', '.join(str(int(j)) for j in idx)}] = {float(arr[idx])!r}"
            return "non-finite free response or cost vector (x0 or c_k too large for the dynamics)"
        if code == kernels.BEYOND_INFINITY:
            return (f"bounds [{float(lo[i]):.6g}, {float(up[i]):.6g}] lie beyond DAQP's infinity "
                    f"{DAQP_INFINITY:g} ({self._row_name(i)})")
        names, lo_, hi_, n = ("u_lower", "u_upper"), u_lo, u_hi, nu
        if i >= N * nu:
            i -= N * nu
            names, lo_, hi_, n = ("x_lower", "x_upper"), x_lo, x_hi, nx
        k, j = divmod(int(i), n)
        a, b = float(lo_[i]), float(hi_[i])
        if code == kernels.UNBOUNDED_ENTRY:
            raise LimitError(f"{names[0]}/{names[1]}[{k}, {j}] = [{a!r}, {b!r}]: a bound on an entry that "
                             f"had none when the DenseQP was built (only those entries have constraint rows)")
        if code == kernels.CROSSED:
            return f"{names[0]}[{k}, {j}] = {a:.6g} > {names[1]}[{k}, {j}] = {b:.6g}"
        bad = names[0] if (np.isnan(a) or a == np.inf) else names[1]
        return f"bound {bad}[{k}, {j}] = {a if bad == names[0] else b!r}"

    # --------------------------------------------------------------- solve
    def solve(self) -> DenseSolution:
        """Solve the loaded step, warm-started from the working set of the previous solve.

        Returns:
            ``DenseSolution``; unless its ``solved``, ``du``/``dx`` are zeros and
            the status says why.
        """
        if self._pending is None:
            return self._unsolved(f"update rejected: {self._rejected}", 0, 0, 0.0, self._no_lam)
        pending, self._pending = self._pending, None
        self._rejected = "no update since the last solve"
        self._daqp_time = 0.0  # DAQP's calls of this solve (``_daqp_solve`` adds them up)
        W, self._pending_W = self._pending_W, None  # the working rows of a screened step
        v, flag, lam, iterations, refused = self._daqp_solve(pending, W)
        solves = 0 if refused else 1
        if refused:
            return self._unsolved(refused, 0, 0, self._daqp_time, self._no_lam)
        while True:
            status = _STATUS.get(flag, f"daqp exit flag {flag}")
            if status != "solved" or not math.isfinite(np.add.reduce(v)):
                # A failed solve leaves no working set worth keeping.
                self.reset()
                return self._unsolved("non-finite solution" if status == "solved" else status, flag, iterations,
                                      self._daqp_time, self._lam_layout(lam, W))
            xf, rx, ru, u_lo, u_hi, x_lo, x_hi, lx = self._step
            du, dx, slack, objective, u_active, x_active = kernels.solution(
                self._Ginv, self._Scl, v, xf, self._Qs, self.R, self._PN, rx, ru, lx, u_lo, u_hi, x_lo, x_hi, self._x_sel,
                self._soft_rows, self.rho, self.rho1, ACTIVE_RTOL)
            knot_values = knot_slack = None
            if not self.n_knot:
                break
            # (h = +inf rows: -inf)
            knot_values, failed = kernels.knot_check(self._knot_G, dx[1:], self._knot_h, self.primal_tol,
                                                      self._W if W is None else W, self._screening)
            if not len(failed):
                break
            # Screened rows the solution fails join the working rows; solve again
            # (forming the larger QP counts as condensing time).
            t1 = time.perf_counter()
            lam_full = self._lam_layout(lam, W)
            W = np.union1d(W, failed)
            k_up2, up, lo = self._screen_data
            up_all, lo_all, sense, _ = self._load_slots(W, self._knot_G, k_up2, self._M[: self.n_fixed_rows], up,
                                                        lo, lam_full, True)
            pending = dict(A=self._M, bupper=up_all, blower=lo_all, sense=sense)
            self._condense_time += time.perf_counter() - t1
            v, flag, lam, more, refused = self._daqp_solve(pending, W)
            iterations += more
            solves += 1
            if refused:
                return self._unsolved(refused, 0, iterations, self._daqp_time, self._no_lam)
        solve_time = self._daqp_time
        lam = self._lam_layout(lam, W)
        if self._screening:
            self._lam_full = lam
        diff_values, diff_slack, penalty = self._diff_solution(dx)
        objective += penalty
        if self.n_knot:
            if self._any_knot_soft:
                knot_slack = np.where(self._knot_soft, np.maximum(knot_values, 0.0), 0.0)
                objective += float(np.sum(0.5 * self._knot_w * knot_slack**2 + self.rho1 * knot_slack))
            else:
                knot_slack = np.zeros(knot_values.shape)
        return DenseSolution(du=du, dx=dx, slack=slack, status="solved", solved=True, iterations=iterations,
                             solve_time_s=solve_time, condense_time_s=self._condense_time,
                             objective=float(objective), u_active=u_active, x_active=x_active, lam=lam,
                             exitflag=int(flag), knot_values=knot_values, knot_slack=knot_slack,
                             qp_knot_rows=len(W) if self._screening else self.n_k_rows, solves=solves,
                             diff_values=diff_values, diff_slack=diff_slack)

    def _daqp_solve(self, pending, W):
        """Send ``pending`` to DAQP (a new model when the slots grew) and solve:
        (v, exit flag, lam of DAQP's rows, iterations, None) or (.., why DAQP refused the data)."""
        t0 = time.perf_counter()
        if self._screening and self._n_qp != self._daqp_rows:
            self._setup_daqp(pending.get("f", self._f_last), pending["A"], pending["bupper"], pending["blower"],
                             pending["sense"], self._slot_rho(W))
        else:
            flag = self._daqp.update(**pending)
            if flag is not None and flag < 0:
                # DAQP refused the data by its own checks.
                self.reset()
                self._daqp_time += time.perf_counter() - t0
                return None, 0, None, 0, f"update rejected: DAQP update returned exit flag {flag}"
            if self._screening and self._has_soft and not np.array_equal(W, self._W):
                self._soft_weights(self._daqp, self._slot_rho(W))
        if "f" in pending:
            self._f_last = pending["f"]
        if self._screening:
            self._W = W
        v, _, flag, info = self._daqp.solve()
        iterations = int(info["iterations"])
        if flag in _RETRY_COLD:
            self.reset()
            v, _, flag, info = self._daqp.solve()
            iterations += int(info["iterations"])
        self._daqp_time += time.perf_counter() - t0
        return v, flag, info["lam"], iterations, None

    def _lam_layout(self, lam, W) -> np.ndarray:
        """DAQP's multipliers in the full row layout (screening: the slots' placed, zeros elsewhere)."""
        if not self._screening:
            return np.asarray(lam, dtype=float)
        return kernels.lam_layout(lam, W, self._knot_pos, self.n_fixed_rows, self.n_rows)

    def _unsolved(self, status, flag, iterations, solve_time, lam) -> DenseSolution:
        N, nx, nu = self.N, self.nx, self.nu
        return DenseSolution(du=np.zeros((N, nu)), dx=np.zeros((N + 1, nx)), slack=np.zeros((N, nx)),
                             status=status, solved=False, iterations=iterations, solve_time_s=solve_time,
                             condense_time_s=self._condense_time, objective=float("nan"),
                             u_active=np.zeros((N, nu), np.int8), x_active=np.zeros((N, nx), np.int8),
                             lam=np.asarray(lam, dtype=float), exitflag=int(flag))

    @property
    def pending(self) -> dict | None:
        """The data the next ``solve`` hands to DAQP's ``update`` (None: nothing loaded, or refused)."""
        return self._pending

    @property
    def row_matrix(self) -> np.ndarray:
        """[rows, N nu] the row matrix DAQP holds (in the LDP variables v)."""
        return self._M

    @property
    def sense(self) -> np.ndarray:
        """[rows] DAQP's constraint sense of its rows as set up (soft bits; no working set)."""
        return self._sense

    # ---------------------------------------------------------- warm start
    def reset(self) -> None:
        """Forget the working set: the next solve starts cold."""
        if self._screening:
            self._lam_full = None
            self._daqp.update(sense=self._slot_sense(self._W, None))
        elif self.n_rows:
            self._daqp.update(sense=self._sense.copy())

    def warm_start(self, lam) -> None:
        """Start the next solve from the working set of multipliers ``lam`` [n_rows]
        (a ``DenseSolution.lam``: the rows with a nonzero multiplier, at the
        bound its sign names)."""
        lam = expect_shape(expect_real(lam, "lam"), (self.n_rows,), "lam")
        if self._screening:  # the next update places the working rows and marks them
            self._lam_full = np.array(lam, dtype=float)
            return
        sense = self._sense.copy()
        active = np.isfinite(lam) & (lam != 0)
        sense[active] |= ACTIVE
        sense[active & (lam < 0)] |= LOWER
        if self.n_rows:
            self._daqp.update(sense=sense)
