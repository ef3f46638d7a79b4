"""Condensed linear MPC: the states eliminated, one dense QP solved by DAQP.

The QP of one MPC step is that of ``stack.mpc`` (same cost, same scaling,
same bounds), in deviations dx = x - xbar, du = u - ubar from a linearisation:

    minimise    1/2 sum_{k<N} (dx_k - rx_k)' Q (dx_k - rx_k) + 1/2 sum_{k<N} (du_k - ru_k)' R (du_k - ru_k)
                + 1/2 (dx_N - rx_N)' P (dx_N - rx_N) + sum_{k=1..N} (rho/2 |s_k|^2 + rho1 sum_i s_k,i)
    subject to  dx_0 = x0,   dx_{k+1} = A_k dx_k + B_k du_k + c_k
                du_lo_k <= du_k <= du_hi_k                                  (hard torque bounds)
                dx_lo_k - s_k <= dx_k <= dx_hi_k + s_k,  s_k >= 0,  k = 1..N    (soft state bounds)
                (or dx_lo_k <= dx_k <= dx_hi_k, hard)

(the 1/2 is OSQP's 1/2 z'Pz + q'z, so objective values compare one to one).

Condensing.  With U = [du_0 .. du_{N-1}] [N nu], the states are affine in U:

    X = [dx_1 .. dx_N] = Su U + xf,     xf_0 = x0,  xf_{k+1} = A_k xf_k + c_k   (free response)
    Su block (k, j) = A_{k-1} ... A_{j+1} B_j  for j < k, 0 otherwise           [N nx, N nu]

and the QP in U alone is

    minimise 1/2 U'HU + g'U,   H = Su' Qb Su + Rb,   g = Su' Qb (xf - rX) - Rb rU,
    Qb = blkdiag(Q .. Q, P), Rb = blkdiag(R .. R),

with the torque bounds as rows on U and the state bounds of knots 1..N as rows
Su_i U within [dx_lo_i - xf_i, dx_hi_i - xf_i] (one row per bounded entry).
``condense`` forms Su (forward, Su_{k+1} = A_k Su_k + [.. B_k ..]) and H
(backward, Lam_N = P Su_N, Lam_k = Q Su_k + A_k' Lam_{k+1}, H_{j,:} = B_j' Lam_{j+1} + R),
for reference and for other solvers; the solver path never forms H.

Solver.  DAQP (Arnstrom, Bemporad & Axehill 2022: a dual active-set method
with recursive LDL' updates; exact solutions, warm-started from the working
set of the previous solve) solves the QP in its LDP form: with a factor
H = G'G and v = G U the cost is 1/2 |v|^2 + (G^-T g)' v and a row a'U becomes
(a' G^-1) v, so DAQP gets an identity Hessian and factorises nothing itself
(its own Cholesky and inverse, in unblocked C, take 0.4 ms at N nu = 120: the
bulk of an LTV step).  G comes from the backward Riccati recursion of
``stack.lqr.finite_horizon``,

    S_N = P,  Hh_k = R + B_k' S_{k+1} B_k = L_k L_k',  K_k = Hh_k^-1 B_k' S_{k+1} A_k,
    S_k = Q + A_k' S_{k+1} (A_k - B_k K_k):

completing the squares, 1/2 U'HU = 1/2 sum_k |L_k' (du_k + K_k dx_k)|^2 (x0 = 0,
c = 0), so v_k = L_k' (du_k + K_k dx_k), and G^-1 is the closed-loop response
du_k = L_k^-T v_k - K_k dx_k, dx_{k+1} = A_k dx_k + B_k du_k to v, computed
forward, which gives the state rows Su G^-1 as well.  xf and g come from the
same recursions on vectors (xf_{k+1} = A_k xf_k + c_k; lam_N = P (xf_N - rx_N),
lam_k = Q (xf_k - rx_k) + A_k' lam_{k+1}, g_j = B_j' lam_{j+1} - R ru_j).  That is
O(N nx^3 + N^2 nx^2 nu) flops in 3N block products, compiled
(``stack._condensed_kernels``): a whole LTV ``update`` takes 0.15 ms for UR5
at N = 20 (the factorisation 0.1 ms), where plain numpy condensing alone took
0.78 ms.  ``mode="lti"`` factorises once; ``mode="ltv"`` whenever ``update``
gets new A_k, B_k.

Knot rows (``knot_rows=``, a list of ``KnotRows`` blocks): further
constraints G_k dx_k <= h_k on the states of knots 1..N (m rows a knot; the
values of G [N, m, nx] and h [N, m] come with each ``update``), such as the
linearised velocity, half-space and clearance rows of ``stack.constraints``.
Through the condensed map X = Scl v + xf they are rows (G_k Scl_k) v <=
h_k - G_k xf_k of the LDP variables, after the torque and state-bound rows,
block by block, knot-major within a block.  A soft row's violation r costs
w r^2 / 2 + rho1 r (w its ``weights`` entry: DAQP's weights 1/w and rho1),
hard rows are hard.

Row screening (``screen=``, knot rows only): most knot rows are far from
their bounds -- a clearance row of a point a metre from the obstacle, the
velocity rows of a joint at rest -- and DAQP's time grows with the row count
(its update of the row matrix about 0.4 us, its solve about 0.1 us a row for
UR5 at N = 20), so the QP DAQP solves holds only the working rows: those
within ``screen`` of their bound at the step's guess of the plan (the
predicted states, ``update``'s ``knot_guess``; the distance in the state
space, |g| / |G_k row|, linearised) and those active in the warm start.  The
others are checked at the solution; any that fails (beyond ``primal_tol``
(1 + |h|)) joins the working rows and the QP is solved again, warm-started,
until none fails.  The QP is convex, so a solution that satisfies the rows
it was not given solves the whole QP: screening changes the time, never the
answer.  The working rows sit in a fixed number of DAQP rows (slots; empty
slots are zero rows with infinite bounds), grown when a step needs more, so
the model is set up again only then; which rows are working is a function
of the step's data and its warm-start multipliers alone, so a QP that
follows another run's memory solves what a fresh one does.
``screen=None`` gives DAQP every row.

Soft state bounds are DAQP soft constraints (sense 8): a row's violation v
costs v^2 rho / 2 + rho1 v (DAQP's per-row weights 1/rho and rho1), the
penalty above, since a pair lo <= hi is violated on one side at most: one
slack per entry (``stack.mpc``) or one per side is the same problem.

Why DAQP.  On the UR5 LTI problem (N = 20, 200 states of closed-loop runs from
1.5 rad perturbations, a third of them with torque bounds active), warm-started:
DAQP 0.11 took a median 0.028 ms a solve (p99 0.16-0.28 ms, u_0 exact to 1e-12
against a KKT check), proxsuite 0.8 ``proxqp.dense`` (box constraints, warm
start from the previous result) 0.090 ms at eps_abs = 1e-9 (p99 4.3 ms; at
its default 1e-5, 0.057 ms with u_0 8e-4 off).  DAQP also has the per-row
L1 + quadratic soft constraints that make the soft limits exact without slack
variables, and an infeasibility certificate; it is one small C library (MIT).

Status.  DAQP's exit flags are reported in OSQP's words where OSQP has one
("solved" -- also for DAQP's "soft optimal" -- "primal infeasible", "maximum
iterations reached", ...); a step whose data are refused (non-finite numbers,
crossed bounds, a failed Riccati factorisation) is not solved and
reports "update rejected: <why>".  Only "solved" carries a solution.

Backend choice (``"auto"``): ``auto_backend`` below, from the crossover
measured by ``scripts/bench_dense_mpc.py --crossover``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import daqp
import numpy as np

from armstack.models.errors import LimitError, ShapeError
from armstack.stack import _condensed_kernels as _kernels
from armstack.models.checks import (expect_bounds, expect_option, expect_positive, expect_positive_int,
                                    expect_real, expect_shape)
from armstack.models.checks import check_weight

MODES = ("lti", "ltv")
# DAQP's infinity (DAQP_INF in its constants.h): bounds beyond it are clipped to it.
DAQP_INFINITY = 1e30
# DAQP constraint sense bits (docs: "Constraint classification").
_ACTIVE, _LOWER, _SOFT = 1, 2, 8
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
# A value within ACTIVE_RTOL (1 + |bound|) of a bound is at it (as ``stack.mpc``'s bound_active).
ACTIVE_RTOL = 1e-6
# Row screening: DAQP's slots for the working knot rows at first, and the steps in a row with
# the slots at most a quarter full after which they shrink (module docstring).
SCREEN_SLOTS = 8
SCREEN_SHRINK_STEPS = 20
# Exit flags after which a warm-started solve is retried once from an empty working set.
_RETRY_COLD = (-2, -6)


@dataclass(frozen=True)
class KnotRows:
    """A block of constraint rows G_k dx_k <= h_k on the states of knots 1..N.

    Attributes:
        name: the block's name (row names in messages).
        m: rows per knot.
        soft: [m] bool, the soft rows (default none).
        weights: [m] quadratic penalty weights w of the soft rows (a violation
            r costs w r^2 / 2 + rho1 r; default 1 where soft).
    """

    name: str
    m: int
    soft: np.ndarray | None = None
    weights: np.ndarray | None = None


@dataclass(frozen=True)
class Condensed:
    """The condensed QP of a horizon: minimise 1/2 U'HU + g'U (+ constant).

    Attributes:
        Su: [N nx, N nu] map from U = [du_0 .. du_{N-1}] to X = [dx_1 .. dx_N] - xf_{1..N}.
        H: [N nu, N nu] Hessian Su' blkdiag(Q .. Q, P) Su + blkdiag(R .. R), symmetric.
        g: [N nu] linear term Su' blkdiag(Q .. Q, P) (xf_{1..N} - rX) - blkdiag(R .. R) rU.
        xf: [N+1, nx] free response (U = 0) from x0 with the affine terms c_k.
    """

    Su: np.ndarray
    H: np.ndarray
    g: np.ndarray
    xf: np.ndarray


def condense(As, Bs, Q, R, P, *, x0=None, cs=None, rx=None, ru=None) -> Condensed:
    """Eliminate the states of a horizon (the recursions of the module docstring, compiled).

    Args:
        As: [N, nx, nx], Bs: [N, nx, nu]: dx_{k+1} = A_k dx_k + B_k du_k + c_k.
        Q: [nx, nx], R: [nu, nu], P: [nx, nx]: stage and terminal weights.
        x0: [nx] initial state (default 0).  cs: [N, nx] affine terms (default 0).
        rx: [N+1, nx], ru: [N, nu] references (default 0).

    Returns:
        ``Condensed`` (Su, H, g, xf).
    """
    As, Bs = _dynamics_stacks(As, Bs, None)
    N, nx, nu = Bs.shape
    Q, R, P = _matrix(Q, (nx, nx), "Q"), _matrix(R, (nu, nu), "R"), _matrix(P, (nx, nx), "P")
    x0 = np.zeros(nx) if x0 is None else _matrix(x0, (nx,), "x0")
    cs = np.zeros((N, nx)) if cs is None else _matrix(cs, (N, nx), "cs")
    rx = np.zeros((N + 1, nx)) if rx is None else _matrix(rx, (N + 1, nx), "rx")
    ru = np.zeros((N, nu)) if ru is None else _matrix(ru, (N, nu), "ru")
    Su, H = _kernels.condense(As, Bs, Q, R, P)
    xf, g = _kernels.linear_term(As, Bs, cs, Q, R, P, x0, rx, ru)
    return Condensed(Su=Su, H=H, g=g, xf=xf)


def bound_activity(values, lower, upper, *, rtol: float = ACTIVE_RTOL) -> np.ndarray:
    """Which entries of ``values`` are at (or beyond) a finite bound.

    Args:
        values, lower, upper: arrays of one shape (bounds -inf / inf for none).
        rtol: an entry within rtol (1 + |bound|) of a bound counts as at it.

    Returns:
        int8 array of the shape of ``values``: -1 at the lower bound, +1 at
        the upper, 0 between.
    """
    v = np.asarray(values, dtype=float)
    lo = np.broadcast_to(np.asarray(lower, dtype=float), v.shape)
    hi = np.broadcast_to(np.asarray(upper, dtype=float), v.shape)
    with np.errstate(invalid="ignore"):
        at_lo = np.isfinite(lo) & (v <= lo + rtol * (1 + np.abs(lo)))
        at_hi = np.isfinite(hi) & (v >= hi - rtol * (1 + np.abs(hi)))
    return (at_hi.astype(np.int8) - at_lo.astype(np.int8)).astype(np.int8)


# The "auto" backend rule (see ``auto_backend``).
AUTO_MAX_CONTROLS = 1500  # N nu: below the measured LTV crossover (about 1800)
AUTO_MAX_ROW_ENTRIES = 8_500_000  # (N nu) (N nu + state rows): the largest DAQP row matrix measured


def auto_backend(*, N: int, nu: int, n_state_rows: int = 0) -> str:
    """The backend ``"auto"`` picks for a horizon: ``"dense"`` or ``"osqp"``.

    Measured with ``scripts/bench_dense_mpc.py --crossover`` (closed-loop
    steps, median; the OSQP step is ``stack.mpc``'s sparse QP at its
    settings, eps 1e-7 with polishing, warm-started): UR5 and Panda, N = 10,
    20, 40, 80, 120 (and 240 for UR5 with Q = I, R = I and for Panda),
    LTI and LTV, without state bounds and with soft bounds on every joint
    position and velocity at every knot (N nx rows).  The dense step was
    faster everywhere; the gap closes only for LTV without state rows at the
    far end: Panda, N nu = 840: 12 ms against 55 ms; N nu = 1680: 65 ms
    against 75 ms -- the dense step grows there as (N nu)^2.4, OSQP's as
    (N nu)^0.45, so they cross near N nu = 1800.  With state rows OSQP takes
    thousands of iterations on these problems (up to its limit of 20000)
    and the dense step stays 7-20x faster at N nu = 1680 (3360 rows); LTI
    stays 4x faster there.  Hence:
    dense up to N nu = ``AUTO_MAX_CONTROLS`` (1500) and at most
    ``AUTO_MAX_ROW_ENTRIES`` (8.5e6, the largest measured: 68 MB of DAQP
    rows) entries (N nu) (N nu + n_state_rows), OSQP beyond.

    Args:
        N: horizon, nu: controls per step.
        n_state_rows: state-bound rows (bounded entries of dx_1 .. dx_N).
    """
    n = expect_positive_int(N, "N") * expect_positive_int(nu, "nu")
    rows = int(n_state_rows)
    if rows < 0:
        raise ValueError(f"n_state_rows: expected an integer >= 0, got {n_state_rows!r}")
    return "dense" if n <= AUTO_MAX_CONTROLS and n * (n + rows) <= AUTO_MAX_ROW_ENTRIES else "osqp"


@dataclass(frozen=True)
class DenseSolution:
    """One solve of a ``DenseQP``.

    Attributes:
        du: [N, nu] control deviations (zeros unless ``solved``).
        dx: [N+1, nx] predicted state deviations, dx_0 = x0 (zeros unless ``solved``).
        slack: [N, nx] bound violation of the soft state bounds at knots 1..N
            (row k is knot k+1; 0 where unbounded, hard, or not violated).
        status: "solved", DAQP's failure in OSQP's words ("primal infeasible",
            "maximum iterations reached", ...), or "update rejected: <why>".
        solved: status is "solved" and the solution is finite.
        iterations: DAQP iterations (working-set changes), 0 if not run.
        solve_time_s: wall time of DAQP's calls (its data update and solve;
            every round of a screened solve), s.
        condense_time_s: wall time of forming this step's QP from its data
            (the Riccati factorisation for new A_k, B_k; free response, linear
            term and bounds always; the working rows of each screening round), s.
        objective: the QP objective in ``stack.mpc``'s scaling (nan unless solved).
        u_active: [N, nu] int8, -1 / +1 where du_k is at its lower / upper bound.
        x_active: [N, nx] int8, the same for dx_{k+1} and the state bounds.
        lam: [m] DAQP's multipliers of the constraint rows (torque rows, then
            state rows): negative where a lower bound, positive where an
            upper bound is active; ``DenseQP.warm_start`` takes them back.
        exitflag: DAQP's exit flag (0 if DAQP was not run).
        knot_values: [N, m] G_k dx_k - h_k of the knot rows of every block
            (blocks side by side; <= 0 where a row holds; empty without knot rows).
        knot_slack: [N, m] their violations max(0, G_k dx_k - h_k) on the soft rows, 0 elsewhere.
        qp_knot_rows: knot rows DAQP was given (all of them without screening).
        solves: DAQP solves of the step (1, plus one for each round of
            screened rows that had to join; 0 if DAQP was not run).
    """

    du: np.ndarray
    dx: np.ndarray
    slack: np.ndarray
    status: str
    solved: bool
    iterations: int
    solve_time_s: float
    condense_time_s: float
    objective: float
    u_active: np.ndarray
    x_active: np.ndarray
    lam: np.ndarray
    exitflag: int
    knot_values: np.ndarray | None = None
    knot_slack: np.ndarray | None = None
    qp_knot_rows: int = 0
    solves: int = 1


class DenseQP:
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
        screen: knot rows farther than this from their bound at the guess
            (state-space distance, module docstring) are left out of DAQP's
            QP until a solution violates them; None: every row always.

    Raises:
        ShapeError, WeightError, LimitError (NaN bounds, an infinity on the
        wrong side, lower > upper), UnknownNameError (mode), ValueError.
    """

    def __init__(self, *, N: int, Q, R, P, A, B, u_lower, u_upper, x_lower=None, x_upper=None,
                 mode: str = "lti", soft: bool = True, rho: float = 1e4, rho1: float = 1e3,
                 max_iter: int = 10000, primal_tol: float = 1e-8, knot_rows=(), screen: float | None = 0.1):
        self.N = N = expect_positive_int(N, "N")
        self.mode = expect_option(mode, MODES, "mode")
        As, Bs = _dynamics_stacks(A, B, N)
        self.nx, self.nu = nx, nu = Bs.shape[1:]
        self.Q = check_weight(Q, nx, "Q", definite=False)
        self.R = check_weight(R, nu, "R", definite=True)
        self.P = check_weight(P, nx, "P", definite=False)
        self.soft = bool(soft)
        self.rho = expect_positive(rho, "rho")
        self.rho1 = expect_positive(rho1, "rho1", allow_zero=True)
        self.max_iter = expect_positive_int(max_iter, "max_iter")
        self.primal_tol = expect_positive(primal_tol, "primal_tol")
        self.u_lower, self.u_upper = _grid_bounds(u_lower, u_upper, N, nu, ("u_lower", "u_upper"))
        if x_lower is None and x_upper is None:
            self.x_lower, self.x_upper = np.full((N, nx), -np.inf), np.full((N, nx), np.inf)
        else:
            x_lower = np.full(nx, -np.inf) if x_lower is None else x_lower
            x_upper = np.full(nx, np.inf) if x_upper is None else x_upper
            self.x_lower, self.x_upper = _grid_bounds(x_lower, x_upper, N, nx, ("x_lower", "x_upper"))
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
        self.n_fixed_rows = self.n_u_rows + self.n_x_rows
        self.n_rows = self.n_fixed_rows + self.n_k_rows
        self.n_vars = N * nu
        self._soft_rows = self.soft and self.n_x_rows > 0
        self._sense = np.zeros(self.n_rows, dtype=np.intc)
        if self.soft:
            self._sense[self.n_u_rows:self.n_fixed_rows] = _SOFT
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
        self._sense[self.n_fixed_rows:][knot_soft_rows] = _SOFT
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
        loaded = self._factor(As, Bs)
        if isinstance(loaded, str):
            raise ValueError(f"DenseQP: the condensed QP of the given A, B cannot be set up: {loaded}")
        self._As, self._Bs, self._Ginv, self._Scl, self._M = loaded
        if self.n_k_rows:
            self._M_bufs[0][: self.n_fixed_rows] = self._M
            self._M = self._M_bufs[0]
        _, f, up, lo, _, _ = _kernels.step_vectors(self._As, self._Bs, self._zeros_c, self.Q, self.R, self.P,
                                                   np.zeros(nx), self._zeros_rx, self._zeros_ru, self._Ginv,
                                                   self._u_lo_f, self._u_hi_f, self._u_sel, self._u_bounded,
                                                   self._x_lo_f, self._x_hi_f, self._x_sel, self._x_bounded,
                                                   False, np.inf)
        np.clip(up, -DAQP_INFINITY, DAQP_INFINITY, out=up)
        np.clip(lo, -DAQP_INFINITY, DAQP_INFINITY, out=lo)
        if self.n_k_rows:
            up = np.concatenate((up, np.full(self._cap, DAQP_INFINITY)))
            lo = np.concatenate((lo, np.full(self._cap, -DAQP_INFINITY)))
        # Soft rows' quadratic weights (DAQP's rho = 1/w), in the full layout.
        self._has_soft = bool((self.soft and self.n_x_rows) or self._knot_soft.any())
        self._rho_s = np.full(self.n_rows, 1.0 / self.rho)
        w_knot = np.broadcast_to(self._knot_w, (N, self.n_knot)).ravel()[self._knot_order]
        self._rho_s[self.n_fixed_rows:] = np.where(w_knot > 0, 1.0 / np.where(w_knot > 0, w_knot, 1.0), 1.0 / self.rho)
        self._full_sense = self._sense
        if self._screening:
            self._sense = self._slot_sense(self._W, None)
        self._setup_daqp(f, self._M, up, lo, self._sense.copy(), self._slot_rho(self._W))
        self._pending = None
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
    def _slot_rho(self, W) -> np.ndarray:
        """DAQP's soft weights rho of its rows: the full layout's, or (screening) the
        fixed rows' and the working rows' W in their slots."""
        if not self._screening:
            return self._rho_s
        nf = self.n_fixed_rows
        rho = np.full(self._n_qp, 1.0 / self.rho)
        rho[:nf] = self._rho_s[:nf]
        rho[nf : nf + len(W)] = self._rho_s[nf + self._knot_pos[W]]
        return rho

    def _slot_sense(self, W, lam_full) -> np.ndarray:
        """DAQP's sense of its rows with the working rows W in their slots, the
        rows with a nonzero multiplier in ``lam_full`` (full layout) marked active."""
        return _kernels.slot_sense(self._full_sense, self._knot_pos, W,
                                   self._no_lam if lam_full is None else lam_full, lam_full is not None,
                                   self.n_fixed_rows, self._n_qp, _ACTIVE, _LOWER)

    def _working_rows(self, knot_G, knot_h, guess, lam_full) -> np.ndarray:
        """The knot rows within ``screen`` of their bound at the guess (predicted
        dx_1..N), and those active in ``lam_full``: flat indices, ascending."""
        if lam_full is None:
            warm = self._no_warm
        else:
            warm = (lam_full[self.n_fixed_rows:] != 0)[self._knot_pos]
        return _kernels.working_rows(knot_G, knot_h, self._zeros_c if guess is None else np.ascontiguousarray(guess),
                                     self.screen, warm)

    def _load_slots(self, W, knot_G, k_up, M_fixed, up, lo, lam_full, new_rows):
        """DAQP's rows with the working rows W in the slots (the slots grown when
        W does not fit, shrunk after ``SCREEN_SHRINK_STEPS`` steps in a row in
        which it filled at most a quarter of them): with
        ``new_rows`` (or new slots) the row matrix written to the next buffer
        (``_M``); the (upper bounds, lower bounds, sense) of every row, and
        whether the row matrix is new."""
        nf, n = self.n_fixed_rows, self.n_vars
        self._sparse_steps = self._sparse_steps + 1 if len(W) <= self._cap // 4 else 0
        if len(W) > self._cap or (self._cap > self._cap0 and self._sparse_steps >= SCREEN_SHRINK_STEPS):
            # twice the rows either way (a new DAQP model at the solve)
            self._cap = min(self.n_k_rows, max(self._cap0, 2 * len(W)))
            self._sparse_steps = 0
            self._n_qp = nf + self._cap
            self._M_bufs = [np.zeros((self._n_qp, n)), np.zeros((self._n_qp, n))]
            self._M_next, new_rows = 0, True
        if new_rows:
            buf = self._M_bufs[self._M_next]
            if nf:
                buf[:nf] = M_fixed
            self._M, self._M_next = buf, 1 - self._M_next
        up, lo, sense = _kernels.fill_slots(knot_G, W, self._Scl, self._M, nf, new_rows, k_up, up, lo, DAQP_INFINITY,
                                            self._full_sense, self._knot_pos,
                                            self._no_lam if lam_full is None else lam_full, lam_full is not None,
                                            _ACTIVE, _LOWER)
        return up, lo, sense, new_rows

    # ---------------------------------------------------------------- data
    def _factor(self, As, Bs):
        """(As, Bs, Ginv, Scl, M) of new dynamics, or why they cannot be used."""
        if not (math.isfinite(np.add.reduce(As, axis=None)) and math.isfinite(np.add.reduce(Bs, axis=None))):
            for name, arr in (("As", As), ("Bs", Bs)):
                bad = ~np.isfinite(arr)
                if bad.any():
                    idx = tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), arr.shape))
                    where = ", ".join(map(str, idx))
                    return f"non-finite dynamics entry {name}[{where}] = {float(arr[idx])!r}"
        Ginv, Scl, ok = _kernels.factor(As, Bs, self.Q, self.R, self.P)
        if not ok:
            return ("the Riccati factorisation of the condensed Hessian failed "
                    "(R + B'SB not positive definite)")
        if self._all_u_rows:
            rows = [Ginv]
        else:
            rows = [Ginv[self._u_sel]]
        if self.n_x_rows:
            rows.append(Scl[self._x_sel])
        M = rows[0] if len(rows) == 1 else np.concatenate(rows)
        return As, Bs, Ginv, Scl, M

    def update(self, x0, *, rx=None, ru=None, u_lower=None, u_upper=None, x_lower=None, x_upper=None,
               As=None, Bs=None, cs=None, knot=None, knot_guess=None) -> str | None:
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
        x0 = _array(x0, (nx,), "x0")
        rx = self._zeros_rx if rx is None else _array(rx, (N + 1, nx), "rx")
        ru = self._zeros_ru if ru is None else _array(ru, (N, nu), "ru")
        cs = self._zeros_c if cs is None else _array(cs, (N, nx), "cs")
        u_lo = self._u_lo_f if u_lower is None else _grid(u_lower, N, nu, "u_lower").reshape(-1)
        u_hi = self._u_hi_f if u_upper is None else _grid(u_upper, N, nu, "u_upper").reshape(-1)
        x_lo = self._x_lo_f if x_lower is None else _grid(x_lower, N, nx, "x_lower").reshape(-1)
        x_hi = self._x_hi_f if x_upper is None else _grid(x_upper, N, nx, "x_upper").reshape(-1)
        new_bounds = not (u_lower is None and u_upper is None and x_lower is None and x_upper is None)
        new_dynamics = As is not None or Bs is not None
        if new_dynamics and self.mode != "ltv":
            raise ValueError("DenseQP.update: As/Bs are taken in mode='ltv' only "
                             "(mode='lti' is factorised once)")
        self._pending, self._rejected = None, None
        rejected = loaded = None
        if new_dynamics:
            A_new, B_new = _dynamics_stacks(self._As if As is None else As, self._Bs if Bs is None else Bs, N,
                                            nx=nx, nu=nu)
            # The same matrices again (LTV about a fixed reference): nothing to factorise.
            if not (np.array_equal(A_new, self._As) and np.array_equal(B_new, self._Bs)):
                loaded = self._factor(A_new, B_new)
                if isinstance(loaded, str):
                    rejected, loaded = loaded, None
        knot_G, knot_h = self._knot_G, self._knot_h
        if knot is not None:
            if not self.n_knot:
                raise ValueError("DenseQP.update: knot rows given to a QP built without knot_rows")
            knot_G = _array(knot[0], (N, self.n_knot, nx), "knot G")
            knot_h = _array(knot[1], (N, self.n_knot), "knot h")
        if rejected is None:
            As_, Bs_, Ginv = loaded[:3] if loaded else (self._As, self._Bs, self._Ginv)
            xf, f, up, lo, code, i = _kernels.step_vectors(
                As_, Bs_, cs, self.Q, self.R, self.P, x0, rx, ru, Ginv, u_lo, u_hi, self._u_sel,
                self._u_bounded, x_lo, x_hi, self._x_sel, self._x_bounded, new_bounds, DAQP_INFINITY)
            if code != _kernels.OK:
                rejected = self._reason(code, i, x0, rx, ru, cs, u_lo, u_hi, x_lo, x_hi, lo, up)
        new_knot_M = False
        if rejected is None and self.n_k_rows:
            # G_k dx_k <= h_k with dx_{1..N} = Scl v + xf_{1..N}: rows G_k Scl_k, bounds h_k - G_k xf_k.
            new_knot_M = bool(loaded) or (knot is not None and not np.array_equal(knot_G, self._knot_G))
            k_up2, code, r = _kernels.knot_bounds(knot_G, knot_h, xf, DAQP_INFINITY)  # [N, n_knot]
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
            if not self.n_k_rows:
                self._M = M_fixed
                if self.n_rows:
                    data["A"] = self._M
        if self._screening:
            if knot_guess is not None:
                knot_guess = _array(knot_guess, (N, nx), "knot_guess")
            nf = self.n_fixed_rows
            W = self._working_rows(knot_G, knot_h, knot_guess, self._lam_full)
            new_rows = new_knot_M or not np.array_equal(W, self._W)
            up_all, lo_all, sense, new_rows = self._load_slots(W, knot_G, k_up2, M_fixed if loaded else self._M[:nf],
                                                               up, lo, self._lam_full, new_rows)
            if new_rows:
                data["A"] = self._M
            data.update(bupper=up_all, blower=lo_all, sense=sense, _W=W)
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
        self._step = (xf, rx, ru, u_lo, u_hi, x_lo, x_hi)
        self._condense_time = time.perf_counter() - t0
        return None

    def _reason(self, code, i, x0, rx, ru, cs, u_lo, u_hi, x_lo, x_hi, lo, up) -> str:
        """Why ``step_vectors`` refused a step (``code``, ``i`` as it returned them)."""
        N, nx, nu = self.N, self.nx, self.nu
        if code == _kernels.NON_FINITE:
            for name, arr in (("x0", x0), ("rx", rx), ("ru", ru), ("cs", cs)):
                bad = ~np.isfinite(arr)
                if bad.any():
                    idx = np.unravel_index(int(np.argmax(bad)), arr.shape)
                    return f"non-finite {name}[{', '.join(str(int(j)) for j in idx)}] = {float(arr[idx])!r}"
            return "non-finite free response or cost vector (x0 or c_k too large for the dynamics)"
        if code == _kernels.BEYOND_INFINITY:
            return (f"bounds [{float(lo[i]):.6g}, {float(up[i]):.6g}] lie beyond DAQP's infinity "
                    f"{DAQP_INFINITY:g} ({self._row_name(i)})")
        names, lo_, hi_, n = ("u_lower", "u_upper"), u_lo, u_hi, nu
        if i >= N * nu:
            i -= N * nu
            names, lo_, hi_, n = ("x_lower", "x_upper"), x_lo, x_hi, nx
        k, j = divmod(int(i), n)
        a, b = float(lo_[i]), float(hi_[i])
        if code == _kernels.UNBOUNDED_ENTRY:
            raise LimitError(f"{names[0]}/{names[1]}[{k}, {j}] = [{a!r}, {b!r}]: a bound on an entry that "
                             f"had none when the DenseQP was built (only those entries have constraint rows)")
        if code == _kernels.CROSSED:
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
        W = pending.pop("_W", None)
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
            xf, rx, ru, u_lo, u_hi, x_lo, x_hi = self._step
            du, dx, slack, objective, u_active, x_active = _kernels.solution(
                self._Ginv, self._Scl, v, xf, self.Q, self.R, self.P, rx, ru, u_lo, u_hi, x_lo, x_hi, self._x_sel,
                self._soft_rows, self.rho, self.rho1, ACTIVE_RTOL)
            knot_values = knot_slack = None
            if not self.n_knot:
                break
            # (h = +inf rows: -inf)
            knot_values, failed = _kernels.knot_check(self._knot_G, dx[1:], self._knot_h, self.primal_tol,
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
                             qp_knot_rows=len(W) if self._screening else self.n_k_rows, solves=solves)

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
        return _kernels.lam_layout(lam, W, self._knot_pos, self.n_fixed_rows, self.n_rows)

    def _unsolved(self, status, flag, iterations, solve_time, lam) -> DenseSolution:
        N, nx, nu = self.N, self.nx, self.nu
        return DenseSolution(du=np.zeros((N, nu)), dx=np.zeros((N + 1, nx)), slack=np.zeros((N, nx)),
                             status=status, solved=False, iterations=iterations, solve_time_s=solve_time,
                             condense_time_s=self._condense_time, objective=float("nan"),
                             u_active=np.zeros((N, nu), np.int8), x_active=np.zeros((N, nx), np.int8),
                             lam=np.asarray(lam, dtype=float), exitflag=int(flag))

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
        sense[active] |= _ACTIVE
        sense[active & (lam < 0)] |= _LOWER
        if self.n_rows:
            self._daqp.update(sense=sense)

    def _row_name(self, i: int) -> str:
        """What constraint row i is, for messages."""
        if i >= self.n_fixed_rows:
            r = i - self.n_fixed_rows
            for b in self.knot_rows:
                if r < self.N * b.m:
                    k, j = divmod(r, b.m)
                    return f"row {i}: {b.name} row {j} of knot {k + 1}"
                r -= self.N * b.m
        if i < self.n_u_rows:
            k, j = divmod(int(self._u_sel[i]), self.nu)
            return f"row {i}: torque bound of step {k}, joint {j}"
        k, j = divmod(int(self._x_sel[i - self.n_u_rows]), self.nx)
        return f"row {i}: state bound of knot {k + 1}, state {j}"


# ------------------------------------------------------------------ checks
def _matrix(M, shape, name) -> np.ndarray:
    return np.ascontiguousarray(expect_shape(expect_real(M, name), shape, name))


def _dynamics_stacks(A, B, N, *, nx=None, nu=None):
    """A, B as contiguous [N, nx, nx], [N, nx, nu] stacks (one matrix is repeated N times)."""
    A = np.asarray(expect_real(A, "A"), dtype=float)
    B = np.asarray(expect_real(B, "B"), dtype=float)
    if N is None:
        if A.ndim != 3:
            raise ShapeError(f"As: expected (N, nx, nx), got {A.shape}")
        N = A.shape[0]
    if nx is None:
        nx = A.shape[-1]
    if nu is None:
        nu = B.shape[-1] if B.ndim >= 2 else -1
    if A.shape == (nx, nx):
        A = np.broadcast_to(A, (N, nx, nx))
    if B.shape == (nx, nu):
        B = np.broadcast_to(B, (N, nx, nu))
    if A.shape != (N, nx, nx) or nx < 1:
        raise ShapeError(f"A: expected ({nx}, {nx}) or ({N}, {nx}, {nx}), got {A.shape}")
    if B.shape != (N, nx, nu) or nu < 1:
        raise ShapeError(f"B: expected ({nx}, nu) or ({N}, {nx}, nu), got {B.shape}")
    return np.ascontiguousarray(A), np.ascontiguousarray(B)


def _grid(a, N: int, n: int, name: str) -> np.ndarray:
    """A [n] or [N, n] array as [N, n]."""
    arr = np.asarray(expect_real(a, name), dtype=float)
    if arr.shape == (n,):
        return np.broadcast_to(arr, (N, n))
    return expect_shape(arr, (N, n), name)


def _grid_bounds(lower, upper, N: int, n: int, names) -> tuple[np.ndarray, np.ndarray]:
    """Checked [N, n] bounds (``expect_bounds`` on every knot)."""
    lo, hi = _grid(lower, N, n, names[0]), _grid(upper, N, n, names[1])
    for k in range(N if (lo.strides[0] or hi.strides[0]) else 1):
        try:
            expect_bounds(lo[k], hi[k], n, names)
        except LimitError as exc:
            raise LimitError(f"step {k}: {exc}") from None
    return np.array(lo), np.array(hi)


def _array(a, shape, name) -> np.ndarray:
    """``a`` as a float array of ``shape`` (fast path for arrays that already are)."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == shape:
        return a
    return expect_shape(expect_real(a, name), shape, name)
