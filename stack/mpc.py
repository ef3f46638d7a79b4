"""Torque-limited model-predictive control on OSQP or a condensed dense QP.

At every control step, with the measured state x, solve over N steps

    minimise    sum_{k<N} (dx_k - rx_k)' Q (dx_k - rx_k) + (du_k - ru_k)' R (du_k - ru_k)
                + (dx_N - rx_N)' P (dx_N - rx_N) + rho sum |s|² + rho1 sum s
    subject to  dx_0 = x - xbar_0
                dx_{k+1} = A_k dx_k + B_k du_k + c_k,       c_k = f(xbar_k, ubar_k) - xbar_{k+1}
                u_lower - ubar_k <= du_k <= u_upper - ubar_k                (hard torque bounds)
                x_lower - xbar_k - s_k <= dx_k <= x_upper - xbar_k + s_k,  s_k >= 0
                                                             (optional joint limits, soft)
                G_k dx_k - E t_k <= hc_k,  t_k >= 0,  k = 1..N        (optional constraint rows)

(with + sum_k (1/2 t_k' W t_k + rho1 sum t_k) in the cost for the soft
constraint rows) in deviations dx = x - xbar, du = u - ubar from a linearisation trajectory
(xbar, ubar) -- the goal equilibrium, once (``mode="lti"``), or, at every step
(``mode="ltv"``), the reference window or the shifted previous solution
(``linearize_about``; with no previous solution -- a run's first step, or
after a fallback -- the measured state held over the horizon, with the
reference torques, so that the first knot's prediction is that of the
model at x and not at the goal) -- with (A_k, B_k) the exact Jacobians of the discrete
model; (rx, ru) is the reference expressed in the same deviations.  Apply
u = ubar_0 + du_0, shift, repeat.

Constraint rows (``constraints=``, a ``stack.constraints.ConstraintSet``:
joint velocity bounds, half-spaces on points of the arm, clearance of
points on the arm from spheres; m rows g(x) <= 0 a knot).  At every step
the rows are linearised about a prediction P_1..P_N of the states of knots
1..N, g(x_k) ~ g(P_k) + G_k (x_k - P_k) <= 0 with G_k = dg/dx(P_k) (the
analytic frame Jacobians), and enter the QP on dx_1..dx_N as

    G_k dx_k <= hc_k = -g(P_k) - G_k (xbar_k - P_k)

(dx_0 is the measured state: its rows are not the plan's to meet).  The
prediction: with ``mode="ltv"`` the linearisation trajectory itself
(P_k = xbar_k: the reference window, or the shifted previous plan);
with ``mode="lti"`` -- whose dynamics stay linearised at the goal, while
constraint rows linearised there would be wrong away from it -- the previous
plan shifted by one knot (its last knot repeated); and, with no plan (a run's
first step, or after a fallback, in LTI and LTV about the previous plan), the
measured state held over the horizon, P_k = x.  Knots that equal the
previous step's prediction (a window that did not move, or moved by one
knot) reuse its linearisation.  A row of a ``hard`` description (the
default: velocity bounds are hard unless made soft) is a hard inequality; a
soft row gets a slack t >= 0 (E selects the soft rows) with the exact
penalty w/2 t^2 + rho1 t, w the row's ``ConstraintSet.weights`` entry and
rho1 the MPC's L1 weight, as the soft joint limits -- zero slack whenever the
rows can be met and their multipliers stay below rho1.  In the OSQP backend the rows are two blocks,
``constraints`` (N m rows, with the structural non-zeros of ``cs.pattern``
on dx_1..dx_N, fixed at construction, and -1 on the soft rows' slacks) and
``constraint_slack`` (t >= 0); their G values are written in place into the
matrix each step (one ``update_data_mat`` with the LTV Jacobians, none when
G did not change).  In the dense backend they are knot rows of
``stack.condensed.DenseQP`` (rows G_k Su_k U <= hc_k - G_k xf_k through the
condensed map x_{1..N} = Su U + xf; soft rows are DAQP soft constraints with
weights 1/w and rho1).  Decision vector z gains the slacks t after s (both
backends, so memories compare).  ``MPCInfo`` reports per step the active
rows (at or beyond their linearised bound) and their kinds, the largest
slack, the worst linearised row G_k dx_k - hc_k of the plan and the worst
true g along the predicted plan.  The linearised rows are exact for the
velocity bounds and first-order for the others: the plan meets g <= 0 to
O(|x_k - P_k|^2), which the next step's re-linearisation about the new plan
corrects.  A set of hard rows that no plan meets (e.g. a start that violates
a half-space the arm cannot leave in one step) makes the QP infeasible: the
step falls back (below) with the solver's status, "primal infeasible"
(OSQP may say "primal infeasible inaccurate"), identically in both backends.
OSQP copes poorly with these state rows: about the shifted previous plan,
whose velocities then sit exactly on their bounds (a degenerate active set,
as with the torques), it runs into its iteration limit on some steps (a
fallback) where DAQP solves -- and, the clipped-LQR torque having pushed the
state against the bounds, often on the steps after (most of the run in
``scripts/bench_mpc.py``'s constrained scene) -- and large soft weights (w = 1e6, the default)
slow it to "solved inaccurate"; the dense backend (``"auto"`` picks it for
every task's size) is the one to use with constraints.

Backends (``backend=``).  The same QP -- same cost and scaling (OSQP's
1/2 z'Pz + q'z, so objectives compare one to one), hard torque bounds, soft
state limits with the exact quadratic + L1 slack penalty -- is solved by one
of two solvers:

* ``"osqp"`` (default): the sparse states-and-controls QP below on OSQP
  (ADMM, polished), the right tool for long horizons and many constraint rows;
* ``"dense"``: the condensed QP of ``stack.condensed`` -- the states
  eliminated, x_{1..N} = Su U + xf, in the controls U alone -- on DAQP, a
  dual active-set method with exact solutions.  ``mode="lti"`` condenses
  (factorises) once; ``mode="ltv"`` re-condenses with the compiled kernels
  whenever the Jacobians change (not when the window did not move).  Its
  rows: every torque bound, then the bounded state entries of knots 1..N
  (DAQP soft rows: a violation v costs rho/2 v^2 + rho1 v, OSQP's slack
  penalty).  The memory's ``z`` has the OSQP layout below (the slacks are the
  rows' violations), its ``y`` holds DAQP's multipliers, which set the
  working set a solve starts from, and ``rho`` stays 0.
* ``"auto"``: ``stack.condensed.auto_backend(N=, nu=, n_state_rows=)``, the
  crossover measured by ``scripts/bench_dense_mpc.py --crossover`` (UR5
  and Panda, N up to 240, with and without soft limits on every joint): the
  dense QP up to N nu = 1500 controls and (N nu)(N nu + state rows) <= 8.5e6
  DAQP row entries, OSQP beyond.  ``MPC.backend`` is the one picked.  Every
  problem of the project's tasks and benchmarks (N nu <= 280) gets ``"dense"``;
  the default stays ``"osqp"`` so that a caller's OSQP settings keep meaning
  what they say.

Both give the same u_0 to the solvers' tolerances (OSQP eps 1e-7, polished;
DAQP exact): agreement to 1e-6 N m along closed loops, except where OSQP's
polishing fails -- LTV about the shifted previous plan, whose torques sit
exactly on their bounds (a degenerate active set), leaves OSQP up to ~2e-5
N m off, with soft state limits OSQP can run into its iteration limit
where DAQP needs a few working-set changes.  Both fall back alike (below),
and the state itself is checked for both: |x - xbar_0| >= OSQP's infinity
(1e30) is refused by either.  ``MPCInfo`` reports each solver's iterations
(OSQP: ADMM iterations; DAQP: working-set changes) and own time, and the
torque and state-limit rows of the plan at a bound, counted the same way.

OSQP backend.  The QP is built once with a fixed sparsity pattern.  Decision vector:

    z = [dx_0 .. dx_N | du_0 .. du_{N-1} | s_1 .. s_N | t_1 .. t_N]
        ((N+1) nx + N nu (+ N nx with soft joint limits) (+ N m_soft with soft constraint rows))

Constraint rows, a list of named blocks (``MPC.row_blocks``; a new kind of
constraint is one more block): initial_state (nx) and dynamics (N nx)
equalities, torque (N nu) bounds, then with joint limits state_lower and
state_upper (N nx each, soft) and slack (N nx, s >= 0) -- or one block
state (N nx) of hard limits; with constraint rows, constraints (N m) and,
with soft ones, constraint_slack (N m_soft, t >= 0).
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
and the solver an ``MPCWorkspace`` (OSQP) or a ``DenseWorkspace`` (DAQP,
whose working set is set from the memory's multipliers whenever it follows
another memory); the ``MPC`` holds the problem
(model, weights, bounds, QP pattern), which never changes after it is built.
``MPC.update(memory, x, ...) -> (u, info, memory)`` is the step as a function
of the memory; ``MPC.control(x, ...)`` is a convenience that runs one run at a
time on a default memory and workspace of the object's (``reset`` starts it
afresh) -- the Drake block never uses them.  A workspace
follows the memory it last produced; handed any other memory (another run's,
an earlier one, a copy) it is set up again from the problem and loaded with
that memory's rho and dual solution, so a run never sees another's solver
state.

If the solver does not report ``solved`` (infeasible -- e.g. hard constraint rows no plan meets --, iteration limit, NaN;
DAQP's exit flags are reported in OSQP's words), or the dense QP refuses the
step's data (non-finite numbers, a failed factorisation), or
rejects a step's data (``update`` of a bound pair with l > u -- which is what a
state with |x| >= 1e30, OSQP's infinity, produces -- or of non-finite numbers,
in which case OSQP would keep, and solve, the previous step's problem), or
the constraint rows cannot be linearised (a non-finite prediction), the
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
from typing import NamedTuple

import numpy as np
import osqp
import scipy.sparse as sp

from armstack.models.errors import ArmstackError, ShapeError, SolverError
from armstack.models.checks import (expect_bounds, expect_option, expect_positive, expect_positive_int,
                                    expect_vector)
from armstack.stack.condensed import DenseQP, KnotRows, auto_backend, bound_activity
from armstack.stack.constraints import ConstraintSet
from armstack.models.checks import check_weight
from armstack.stack.lqr import dlqr

MODES = ("lti", "ltv")
BACKENDS = ("osqp", "dense", "auto")
# Settings of the dense backend (stack.condensed.DenseQP's max_iter, primal_tol and the
# screening distance of its constraint rows).
DENSE_SETTINGS = {"max_iter": 10000, "primal_tol": 1e-8, "screen": 0.1}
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
        status: OSQP status string ("solved", "primal infeasible", ...; the
            dense backend's DAQP exit flags in the same words), or
            "update rejected: ..." naming the data the solver would not take
            (the QP was then not solved).
        iterations: OSQP iterations (dense: DAQP's working-set changes).
        solve_time_s: OSQP solve + polish time (s), as OSQP measures it
            (dense: the wall time of DAQP's update and solve calls).
        fallback: True when the output is the clipped-LQR fallback.
        bound_active: some torque is at its bound.
        objective: QP objective (nan on failure).
        polish_time_s: the polishing part of ``solve_time_s`` (s).
        update_time_s: OSQP's time in this step's data updates (s; its
            ``update_time``, measured outside ``solve_time``): the vectors,
            and in LTV the matrix's re-equilibration and refactorisation.
            Dense: the condensing time (forming the step's QP: the Riccati
            factor when the Jacobians changed, free response, linear term, bounds).
        backend: "osqp" or "dense", the backend that ran.
        active_torque_rows: torque rows of the plan (all N steps) at a bound
            (within 1e-6 (1 + |bound|), ``stack.condensed.bound_activity``), 0 unless solved.
        active_state_rows: state-limit rows of the plan (knots 1..N) at or
            beyond a limit, counted the same way.
        active_constraint_rows: rows of the ``constraints`` (all knots 1..N)
            at or beyond their linearised bound, G_k dx_k >= h_k - 1e-6 (1 + |h_k|); 0 unless solved.
        active_constraint_kinds: the kinds ("velocity", "half_space",
            "clearance") with an active row, in the constraint set's order.
        constraint_slack: the largest slack a soft constraint row used
            (its linearised violation, m or rad/s); 0 when none.
        worst_linearised_violation: max over knots 1..N and rows of
            G_k dx_k - h_k (<= 0: the linearised rows hold; > 0 only by a soft
            row's slack or the solver's tolerance); nan unless solved with constraints.
        worst_violation: max over the plan's knots 1..N and rows of the true
            g(x_k) (``ConstraintSet.evaluate``; <= 0: every constraint holds
            along the predicted plan); nan unless solved with constraints.
    """

    status: str
    iterations: int
    solve_time_s: float
    fallback: bool
    bound_active: bool
    objective: float
    polish_time_s: float = 0.0
    update_time_s: float = 0.0
    backend: str = "osqp"
    active_torque_rows: int = 0
    active_state_rows: int = 0
    active_constraint_rows: int = 0
    active_constraint_kinds: tuple = ()
    constraint_slack: float = 0.0
    worst_linearised_violation: float = float("nan")
    worst_violation: float = float("nan")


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
            "previous" (the shifted previous solution; the measured state
            held, with the reference torques, when there is none).
        x_lower, x_upper: [nx] optional state limits (joint positions and
            velocities); soft with slack penalties rho (quadratic) and rho1 (L1)
            unless ``soft_limits=False``.  -inf / +inf entries mean no limit.
        osqp_settings: overrides of the OSQP settings.
        backend: "osqp" (default), "dense" (the condensed QP on DAQP) or
            "auto" (by size; see the module docstring).  ``self.backend`` is
            the one used, ``self.requested_backend`` the one asked for.
        dense_settings: overrides of the dense backend's ``DENSE_SETTINGS``
            ({"max_iter": DAQP's iteration limit, "primal_tol": its primal tolerance,
            "screen": the distance within which constraint rows go to DAQP,
            the others checked at the solution, or None for every row:
            ``stack.condensed``'s row screening, which changes the time only}).
        constraints: a ``stack.constraints.ConstraintSet`` (or a list of its
            descriptions, on the dynamics' arm): rows G_k dx_k <= h_k on knots
            1..N, linearised each step about the prediction (module
            docstring); hard rows hard, soft rows with the slack penalty
            w/2 s^2 + rho1 s (w the row's ``weights`` entry).

    Raises:
        ShapeError: wrong sizes.  LimitError: a NaN bound, +inf as a lower or
            -inf as an upper bound, or lower > upper (torque bounds of
            ``dynamics`` or state limits), naming the entry.  WeightError,
            NotStabilizableError, SolverError: from the weights and the LQR
            terminal cost, or OSQP refusing the QP at setup.
    """

    def __init__(self, dynamics, *, N: int, Q, R, P=None, x_goal=None, u_goal=None, mode: str = "lti",
                 linearize_about: str = "reference", x_lower=None, x_upper=None, soft_limits: bool = True,
                 rho: float = 1e4, rho1: float = 1e3, osqp_settings: dict | None = None,
                 backend: str = "osqp", dense_settings: dict | None = None, constraints=None):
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
        self.requested_backend = expect_option(backend, BACKENDS, "backend")
        if dense_settings is not None and not isinstance(dense_settings, dict):
            raise TypeError(f"dense_settings: expected a dict, got {dense_settings!r}")
        dense = dict(DENSE_SETTINGS)
        for key, value in (dense_settings or {}).items():
            expect_option(key, tuple(DENSE_SETTINGS), "dense_settings key")
            dense[key] = value
        self._dense_settings = {"max_iter": expect_positive_int(dense["max_iter"], "dense_settings['max_iter']"),
                                "primal_tol": expect_positive(dense["primal_tol"], "dense_settings['primal_tol']"),
                                "screen": (None if dense["screen"] is None else
                                           expect_positive(dense["screen"], "dense_settings['screen']",
                                                           allow_zero=True))}
        if constraints is not None and not isinstance(constraints, ConstraintSet):
            arm = getattr(dynamics, "arm", None)
            if arm is None:
                raise TypeError(f"constraints: expected a ConstraintSet (dynamics without an arm), got {constraints!r}")
            constraints = ConstraintSet(arm, constraints)
        if constraints is not None and constraints.nx != nx:
            raise ShapeError(f"constraints: expected a ConstraintSet on {nx} states, got one on {constraints.nx}")
        #: The ``ConstraintSet`` (None without constraints, or with no rows).
        self.constraints = constraints if constraints is not None and constraints.m else None
        cs = self.constraints
        self.n_c = cs.m if cs is not None else 0  # constraint rows per knot
        self._c_soft = ~cs.hard if cs is not None else np.zeros(0, bool)
        self._c_soft_idx = np.flatnonzero(self._c_soft)
        bounded = np.isfinite(self.x_lower) | np.isfinite(self.x_upper)
        self.n_state_rows = self.N * int(bounded.sum()) if self.has_limits else 0
        self.n_state_rows += self.N * self.n_c
        if self.requested_backend == "auto":
            self.backend = auto_backend(N=self.N, nu=nu, n_state_rows=self.n_state_rows)
        else:
            self.backend = self.requested_backend
        self._build()
        self._memory = self.initial_memory()

    # ------------------------------------------------------------- building
    def _build(self):
        N, nx, nu = self.N, self.nx, self.nu
        self.nX, self.nU = (N + 1) * nx, N * nu
        self.nS = N * nx if (self.has_limits and self.soft) else 0
        self.nT = N * len(self._c_soft_idx)  # slacks of the soft constraint rows
        self.nz = self.nX + self.nU + self.nS + self.nT
        self._shift_idx = self._shift_index()
        # Torque-bound test of _at_bound: finite bounds and their 1e-6 relative bands.
        # u <= b is u < nextafter(b, inf); a side without a bound compares with an infinity and is never at it.
        has_lo, has_hi = np.isfinite(self.u_lower), np.isfinite(self.u_upper)
        lo = np.where(has_lo, self.u_lower, 0.0)
        hi = np.where(has_hi, self.u_upper, 0.0)
        self._lo_band = np.where(has_lo, np.nextafter(lo + 1e-6 * (1 + np.abs(lo)), np.inf), -np.inf)
        self._hi_band = np.where(has_hi, np.nextafter(hi - 1e-6 * (1 + np.abs(hi)), -np.inf), np.inf)
        self._linearize_along = getattr(self.dyn, "linearize_along", None)
        # Initial linearisation: the goal, for every stage.
        self._xbar0 = np.tile(self.x_goal, (N + 1, 1))
        self._ubar0 = np.tile(self.u_goal, (N, 1))
        # The LTI linearisation (the goal, no defects), as the LTV ones are kept.
        self._goal_lin = _Linearisation(self._xbar0, self._ubar0, None, None, np.zeros((N, nx)))
        # The goal's bounds in deviations (the activity counts of MPCInfo).
        self._du_lo0, self._du_hi0 = self.u_lower - self.u_goal, self.u_upper - self.u_goal
        self._dx_lo0, self._dx_hi0 = self.x_lower - self.x_goal, self.x_upper - self.x_goal
        if self.backend == "osqp":
            self._build_osqp()
        else:
            self._build_dense()
        # Sizes of the packed memory: [solved, rho | z | y | xbar | ubar].
        self.memory_size = 2 + self.nz + self.n_con + self.nX + self.nU

    def _build_osqp(self):
        N, nx, nu = self.N, self.nx, self.nu
        nz = self.nz
        # Cost.
        blocks = [sp.kron(sp.eye(N), self.Q), self.P, sp.kron(sp.eye(N), self.R)]
        if self.nS:
            blocks.append(self.rho * sp.eye(self.nS))
        if self.nT:
            blocks.append(sp.diags(np.tile(self.constraints.weights[self._c_soft_idx], N)))
        self._Pmat = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
        # Constraints, by blocks (as OSQP's MPC example), each block of rows a
        # ``_RowBlock`` in ``self.row_blocks`` (stacked in that order; a new
        # kind of constraint is one more block and its bounds in ``_vectors``).
        # Every entry of the (A_k, B_k) blocks is structural (built from
        # ones), so that the pattern stays fixed whatever values the Jacobians
        # take; their values are written in place through the CSC positions found below.
        #   initial_state (nx), dynamics (N nx):  I dx_0 = x - xbar_0;  A_k dx_k + B_k du_k - dx_{k+1} = -c_k
        #   torque (N nu):                        du_k within the torque bounds
        #   with limits:   state_lower: dx_k + s_k >= .. (N nx), state_upper: dx_k - s_k <= .. (N nx),
        #                  slack: s >= 0 (N nx);  (hard limits: one block state of N nx rows on dx_k)
        Ax = (sp.kron(sp.diags(np.r_[1.0, -np.ones(N)]), sp.eye(nx))
              + sp.kron(sp.eye(N + 1, k=-1), np.ones((nx, nx))))
        Bu = sp.kron(sp.vstack([sp.csr_matrix((1, N)), sp.eye(N)]), np.ones((nx, nu)))
        eq = sp.hstack([Ax, Bu, sp.csr_matrix((self.nX, self.nS))], format="csr")
        blocks = [("initial_state", eq[:nx]), ("dynamics", eq[nx:]),
                  ("torque", sp.hstack([sp.csr_matrix((self.nU, self.nX)), sp.eye(self.nU),
                                        sp.csr_matrix((self.nU, self.nS))]))]
        if self.has_limits:
            Xk = sp.hstack([sp.csr_matrix((N * nx, nx)), sp.eye(N * nx), sp.csr_matrix((N * nx, self.nU))])
            if self.nS:
                S = sp.eye(self.nS)
                blocks += [("state_lower", sp.hstack([Xk, S])), ("state_upper", sp.hstack([Xk, -S])),
                           ("slack", sp.hstack([sp.csr_matrix((self.nS, self.nX + self.nU)), S]))]
            else:
                blocks.append(("state", Xk))
        if self.n_c:
            # constraints (N m): G_k dx_k (- t_k on the soft rows) <= h_k, knot-major;
            # constraint_slack (N m_soft): t >= 0.  G's structural entries are
            # cs.pattern's (ones here; the values written in place each step).
            m, ms, pattern = self.n_c, len(self._c_soft_idx), self.constraints.pattern
            Gx = sp.hstack([sp.csr_matrix((N * m, nx)), sp.kron(sp.eye(N), sp.csr_matrix(pattern.astype(float))),
                            sp.csr_matrix((N * m, self.nU + self.nS))])
            if ms:
                sel = sp.csr_matrix((np.ones(ms), (self._c_soft_idx, np.arange(ms))), shape=(m, ms))
                Gx = sp.hstack([Gx, -sp.kron(sp.eye(N), sel)])
                blocks += [("constraints", Gx),
                           ("constraint_slack", sp.hstack([sp.csr_matrix((self.nT, nz - self.nT)), sp.eye(self.nT)]))]
            else:
                blocks.append(("constraints", Gx))
        blocks = [(name, rows if rows.shape[1] == nz else sp.hstack([rows, sp.csr_matrix((rows.shape[0],
                                                                                           nz - rows.shape[1]))]))
                  for name, rows in blocks]
        self.row_blocks, start = [], 0
        for name, rows in blocks:
            self.row_blocks.append(_RowBlock(name, start, rows.shape[0]))
            start += rows.shape[0]
        self._rows = {b.name: slice(b.start, b.start + b.size) for b in self.row_blocks}
        self._Amat = sp.vstack([rows for _, rows in blocks], format="csc")
        self._Amat.sort_indices()
        self.n_con = self._Amat.shape[0]
        # CSC data positions of the entries of A_k [N, nx*nx] and B_k [N, nx*nu]
        # (row-major within each block): the in-place map of the LTV update.
        # The CSC entries sorted by (column, row) have the keys col * n_con + row.
        cols = np.repeat(np.arange(nz), np.diff(self._Amat.indptr))
        keys = cols * self.n_con + self._Amat.indices
        row = self._rows["dynamics"].start + np.arange(N)[:, None, None] * nx + np.arange(nx)[None, :, None]
        col_A = np.arange(N)[:, None, None] * nx + np.arange(nx)[None, None, :]  # [N, 1, nx]
        col_B = self.nX + np.arange(N)[:, None, None] * nu + np.arange(nu)[None, None, :]  # [N, 1, nu]
        self._A_pos = np.searchsorted(keys, col_A * self.n_con + row).reshape(N, nx * nx)
        self._B_pos = np.searchsorted(keys, col_B * self.n_con + row).reshape(N, nx * nu)
        self._AB_pos = np.concatenate((self._A_pos, self._B_pos), axis=1)  # [N, nx (nx + nu)]: one index
        if self.n_c:
            # CSC positions of G_k's structural entries [N, n_pattern] (pattern row-major).
            pr, pc = np.nonzero(self.constraints.pattern)
            self._G_rc = (pr, pc)
            row = self._rows["constraints"].start + np.arange(N)[:, None] * self.n_c + pr[None, :]
            col = nx + np.arange(N)[:, None] * nx + pc[None, :]
            self._G_pos = np.searchsorted(keys, col * self.n_con + row)
        # The template matrix keeps the goal's (A, B) blocks; every workspace copies it.
        As, Bs = np.broadcast_to(self._A0, (N, nx, nx)), np.broadcast_to(self._B0, (N, nx, nu))
        self._set_AB(self._Amat.data, As, Bs)
        if self.n_c:  # the template holds the rows linearised at the goal
            G, _ = self.constraints.rows(self._xbar0[1:])
            self._Amat.data[self._G_pos] = G[:, self._G_rc[0], self._G_rc[1]]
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

    def _build_dense(self):
        # The condensed QP (stack.condensed.DenseQP): rows on the torques of
        # every step, then on the bounded state entries of knots 1..N.
        self._rho0 = 0.0  # (no step size: the memory's rho stays 0)
        try:
            self._workspace = self.make_workspace()
        except ValueError as exc:
            raise SolverError(f"MPC: the dense QP cannot be set up at the goal x_goal = "
                              f"{self.x_goal.tolist()}: {exc}") from None
        self.n_con = self._workspace.qp.n_rows

    def make_workspace(self) -> MPCWorkspace | DenseWorkspace:
        """A new solver workspace for this problem, set up at the goal (a cold
        start): an ``MPCWorkspace`` (OSQP) or a ``DenseWorkspace``."""
        return MPCWorkspace(self) if self.backend == "osqp" else DenseWorkspace(self)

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
        if self.nT:
            blocks.append(self.nX + self.nU + self.nS + np.arange(self.nT).reshape(N, -1))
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
        if self.backend != "osqp":
            ws.lin = lin  # the dense QP takes the Jacobians with the step's data
            return lin, None
        ws.A_data[self._AB_pos] = ab
        if self.n_c:  # sent once with this step's constraint rows (``_load_constraint_matrix``)
            ws.lin, ws.dirty = lin, True
            return lin, None
        rejected = ws.update(Ax=ws.A_data)
        ws.lin = lin if rejected is None else None
        return lin, rejected

    def _ab_along(self, xs, us):
        """([K, nx (nx + nu)] the rows [A_k | B_k] flattened (the values at
        ``_AB_pos``), [K, nx] f(xs_k, us_k)) at the K knots xs [K, nx], us [K, nu]."""
        fxs, fus, nxt = self._derivatives_along(xs, us)
        K = len(us)
        return np.concatenate((fxs.reshape(K, -1), fus.reshape(K, -1)), axis=1), nxt

    def _load_vectors(self, ws, x, lin, xs_ref, us_ref, hc=None):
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
            bad_h = hc is not None and (np.isnan(hc).any() or (hc <= -OSQP_INFTY).any())
            if bad_h or not np.all(np.abs(d) <= OSQP_INFTY):  # NaN, or beyond OSQP's infinity: name the row
                l, u = vec.l.copy(), vec.u.copy()
                l[:nx] = u[:nx] = d
                if hc is not None:
                    u[self._rows["constraints"]] = hc.ravel()
                ws.vectors = None
                return _bad_vectors(None, l, u, row_name=self._row_name)
            vec.l[:nx] = vec.u[:nx] = d
            if hc is not None:
                vec.u[self._rows["constraints"]] = np.minimum(hc.ravel(), OSQP_INFTY)
            rejected = ws.send(l=vec.l, u=vec.u)
        else:
            ws.vectors = None
            q, l, u = self._vectors(x, lin.xbar, lin.ubar, lin.c, xs_ref, us_ref, hc)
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
                               self.rho1 * np.ones(self.nS + self.nT)))

    def _vectors(self, x, xbar, ubar, c, xs_ref, us_ref, hc=None):
        """q, l, u for measured x, linearisation (xbar, ubar, defects c) and
        reference (xs_ref [N+1], us_ref [N])."""
        if (xs_ref is xbar or np.array_equal(xs_ref, xbar)) and (us_ref is ubar or np.array_equal(us_ref, ubar)):
            q = self._q_zero  # rx = 0, ru = 0 (LTV about the reference): the same numbers every step
        else:
            q = self._cost_vector(xs_ref - xbar, us_ref - ubar)
        l = np.empty(self.n_con)
        u = np.empty(self.n_con)
        rows = self._rows
        l[rows["initial_state"]] = u[rows["initial_state"]] = x - xbar[0]
        l[rows["dynamics"]] = u[rows["dynamics"]] = -c.ravel()
        l[rows["torque"]] = (self.u_lower - ubar).ravel()
        u[rows["torque"]] = (self.u_upper - ubar).ravel()
        if self.has_limits:
            lo = (self.x_lower - xbar[1:]).ravel()
            hi = (self.x_upper - xbar[1:]).ravel()
            if self.nS:
                l[rows["state_lower"]], u[rows["state_lower"]] = lo, np.inf  # dx + s >= lo
                l[rows["state_upper"]], u[rows["state_upper"]] = -np.inf, hi  # dx - s <= hi
                l[rows["slack"]], u[rows["slack"]] = 0.0, np.inf
            else:
                l[rows["state"]], u[rows["state"]] = lo, hi
        if self.n_c:
            l[rows["constraints"]] = -np.inf
            u[rows["constraints"]] = np.inf if hc is None else hc.ravel()
            if self.nT:
                l[rows["constraint_slack"]], u[rows["constraint_slack"]] = 0.0, np.inf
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
               workspace: MPCWorkspace | DenseWorkspace | None = None) -> tuple[np.ndarray, MPCInfo, MPCMemory]:
        """One MPC step from ``memory``: the step as a function of a run's memory.

        Args:
            memory: the run's ``MPCMemory`` (``initial_memory()`` for its first step).
            x: [nx] measured state.
            xs_ref: [N+1, nx] reference window (default the goal).
            us_ref: [N, nu] reference torques (default ``u_goal``).
            workspace: the run's workspace (``make_workspace()``); by
                default a new one.  A workspace that did not produce
                ``memory`` is set up again and loaded from it.

        Returns:
            (u [nu] within the bounds, ``MPCInfo``, the memory after the step).
            Unless the solver took the step's data and reported ``solved``, u is the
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
            if self.linearize_about == "reference":
                xbar, ubar = xs_ref, us_ref
            elif memory.solved:
                xbar, ubar = self._shifted_previous(memory)
            else:  # no plan to shift: about the measured state, held, with the reference torques
                xbar, ubar = np.broadcast_to(x, (N + 1, nx)), us_ref
            lin, rejected = self._linearise(ws, xbar, ubar)
        xbar, ubar = lin.xbar, lin.ubar
        if rejected is None:
            # The state itself, for either backend alike: OSQP refuses an
            # initial-state row beyond its infinity, which the dense QP (which
            # has no such row) could solve.
            d = x - xbar[0]
            if not (np.abs(d) <= OSQP_INFTY).all():
                rejected = _bad_vectors(None, d, d, row_name=self._row_name)
        rows = None
        if self.n_c:
            if rejected is None:
                rows, rejected = self._constraint_rows(ws, memory, x, lin)
            if self.backend == "osqp":
                rejected = self._load_constraint_matrix(ws, rows, rejected)
        if self.backend == "osqp":
            step = self._osqp_step(ws, memory, x, lin, xs_ref, us_ref, rejected, rows)
        else:
            step = self._dense_step(ws, x, lin, xs_ref, us_ref, rejected, rows)
        report = {}
        if step.ok:
            u_cmd = ubar[0] + step.z[self.nX : self.nX + nu]
            new = MPCMemory(solved=True, rho=step.rho, z=step.z, y=step.y, xbar=xbar, ubar=ubar)
            n_u, n_x = step.active if step.active is not None else self._active_rows(step.z, xbar, ubar)
            if rows is not None:
                report = self._constraint_report(ws, step.z, xbar, rows, step.values)
        else:
            u_cmd = self._fallback(x, xbar[0], ubar[0])
            new = MPCMemory(solved=False, rho=step.rho, z=memory.z, y=memory.y, xbar=xbar, ubar=ubar)
            n_u = n_x = 0
        ws.memory = new
        u_cmd = np.minimum(np.maximum(u_cmd, self.u_lower), self.u_upper)
        info = MPCInfo(status=step.status, iterations=step.iterations, solve_time_s=step.solve_time,
                       fallback=not step.ok, bound_active=self._at_bound(u_cmd),
                       objective=step.objective if step.ok else float("nan"), polish_time_s=step.polish_time,
                       update_time_s=step.update_time, backend=self.backend, active_torque_rows=n_u,
                       active_state_rows=n_x, **report)
        return u_cmd, info, new

    # ------------------------------------------------------------ constraints
    def _prediction(self, memory, x, lin) -> np.ndarray:
        """[N, nx] the predicted states of knots 1..N the constraint rows are
        linearised about: LTV about the reference, and LTV about the previous
        plan once there is one, the linearisation trajectory's; otherwise
        (LTI) the previous plan shifted by one knot (the last repeated), or,
        with no plan (a run's first step, after a fallback), x held over the
        horizon."""
        N, nx = self.N, self.nx
        if self.mode == "ltv" and (self.linearize_about == "reference" or memory.solved):
            return lin.xbar[1:]
        if memory.solved:
            X = memory.xbar + memory.z[: self.nX].reshape(N + 1, nx)
            return np.vstack((X[2:], X[-1:]))
        return np.broadcast_to(x, (N, nx))

    def _constraint_rows(self, ws, memory, x, lin):
        """((G [N, m, nx], hc [N, m], P [N, nx]), None) -- the constraint rows
        G_k dx_k <= hc_k of this step in the QP's deviations, linearised about
        the prediction P -- or (None, why not).  The linearisation of the
        knots that equal the workspace's previous ones is reused."""
        N, cs = self.N, self.constraints
        P = self._prediction(memory, x, lin)
        cache = ws.rows_cache
        try:
            if cache is not None and np.array_equal(P, cache[0]):
                G, h = cache[1], cache[2]
            elif cache is not None and N > 1 and np.array_equal(P[:-1], cache[0][1:]):
                if np.array_equal(P[-1], cache[0][-1]):  # the shifted plan repeats its last knot
                    G1, h1 = cache[1][-1:], cache[2][-1:]
                else:
                    G1, h1 = cs.rows(P[-1:])
                G, h = np.concatenate((cache[1][1:], G1)), np.concatenate((cache[2][1:], h1))
            else:
                G, h = cs.rows(P)
        except ArmstackError as exc:
            ws.rows_cache = None
            return None, f"constraint rows not linearised: {exc}"
        ws.rows_cache = (np.array(P), G, h)
        shift = P - lin.xbar[1:]
        hc = h if not shift.any() else h + np.einsum("kmi,ki->km", G, shift)
        return (G, hc, P), None

    def _load_constraint_matrix(self, ws, rows, rejected):
        """Write this step's G values (and the LTV Jacobians) into the OSQP
        matrix and send it once; the step's rejection reason, or None."""
        if rejected is None and rows is not None:
            G = rows[0]
            if not (ws.G_loaded is G or (ws.G_loaded is not None and np.array_equal(ws.G_loaded, G))):
                ws.A_data[self._G_pos] = G[:, self._G_rc[0], self._G_rc[1]]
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

    def _constraint_report(self, ws, z, xbar, rows, values=None) -> dict:
        """The ``MPCInfo`` constraint fields of a solved plan z.  Where the next
        step linearises about this plan shifted (LTI, LTV about the previous
        plan), the plan's rows are linearised here (not only evaluated) and
        kept in ``ws.rows_cache``: the next step then computes one knot
        (``values``: the rows' G_k dx_k - hc_k at z, when the solver has them)."""
        N, nx, cs = self.N, self.nx, self.constraints
        G, hc, _ = rows
        dx = z[nx : self.nX].reshape(N, nx)
        if values is None:
            values = np.einsum("kmi,ki->km", G, dx) - hc
        with np.errstate(invalid="ignore"):
            active = values >= -1e-6 * (1.0 + np.abs(hc))
        present = np.bincount(cs.group[active.any(axis=0)], minlength=len(cs.kinds))
        kinds = tuple(cs.kinds[i] for i in np.flatnonzero(present))
        slack = float(z[self.nX + self.nU + self.nS :].max(initial=0.0)) if self.nT else 0.0
        X = xbar[1:] + dx
        if self.mode == "lti" or self.linearize_about == "previous":
            g, G_plan = cs.linearize(X)
            ws.rows_cache = (X, G_plan, -g)
        else:
            g = cs.evaluate(X)
        return dict(active_constraint_rows=int(np.count_nonzero(active)),
                    active_constraint_kinds=tuple(dict.fromkeys(kinds)), constraint_slack=max(slack, 0.0),
                    worst_linearised_violation=float(values.max()), worst_violation=float(g.max()))

    def _osqp_step(self, ws, memory, x, lin, xs_ref, us_ref, rejected, rows=None) -> _Step:
        """Load and solve one step on OSQP (``rejected``: why the step's data cannot be used, or None)."""
        if rejected is None:
            rejected = self._load_vectors(ws, x, lin, xs_ref, us_ref, None if rows is None else rows[1])
        solver = ws.osqp
        if rejected is not None:
            # OSQP kept (part of) an earlier problem: never solve or report it.
            # The next step sends every vector again.
            ws.vectors = None
            return _Step(f"update rejected: {rejected}", False, rho=memory.rho)
        if memory.solved:
            solver.warm_start(memory.z[self._shift_idx], None)  # a refused warm start only costs iterations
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
        return _Step(status, ok, z, solver.solution.y if ok else None, rho, float(info.solve_time) + polish, polish,
                     float(info.update_time), int(info.iter), float(info.obj_val))

    def _dense_step(self, ws, x, lin, xs_ref, us_ref, rejected, rows=None) -> _Step:
        """Load and solve one step on the dense QP (as ``_osqp_step``; its
        update time is the condensing time)."""
        if rejected is not None:
            ws.qp.reset()  # the working set follows the memory: none after a step that was not solved
            return _Step(f"update rejected: {rejected}", False)
        qp, xbar, ubar = ws.qp, lin.xbar, lin.ubar
        d = x - xbar[0]
        if (xs_ref is xbar or np.array_equal(xs_ref, xbar)) and (us_ref is ubar or np.array_equal(us_ref, ubar)):
            rx = ru = None  # the reference is the linearisation: rx = 0, ru = 0
        else:
            rx, ru = xs_ref - xbar, us_ref - ubar
        knot = guess = None
        if rows is not None:  # the rows, and the prediction they were linearised about (screening's guess)
            knot, guess = rows[:2], rows[2] - xbar[1:]
        if self.mode == "lti":
            bad = qp.update(d, rx=rx, ru=ru, knot=knot, knot_guess=guess)
        else:
            data = dict(u_lower=self.u_lower - ubar, u_upper=self.u_upper - ubar, cs=lin.c, knot=knot,
                        knot_guess=guess)
            if self.has_limits:
                data.update(x_lower=self.x_lower - xbar[1:], x_upper=self.x_upper - xbar[1:])
            new_dynamics = lin is not ws.loaded
            if new_dynamics:  # the Jacobians the QP holds are another linearisation's
                data.update(As=lin.As, Bs=lin.Bs)
            bad = qp.update(d, rx=rx, ru=ru, **data)
            if bad is None and new_dynamics:
                ws.loaded = lin
        sol = qp.solve()
        if not sol.solved:
            qp.reset()
            return _Step(sol.status, False, solve_time=sol.solve_time_s, update_time=sol.condense_time_s,
                         iterations=sol.iterations)
        parts = [sol.dx.ravel(), sol.du.ravel()] + ([sol.slack.ravel()] if self.nS else [])
        if self.nT:
            parts.append(sol.knot_slack[:, self._c_soft_idx].ravel())
        return _Step("solved", True, np.concatenate(parts), sol.lam, 0.0, sol.solve_time_s, 0.0, sol.condense_time_s,
                     sol.iterations, sol.objective,
                     (int(np.count_nonzero(sol.u_active)), int(np.count_nonzero(sol.x_active))), sol.knot_values)

    def _active_rows(self, z, xbar, ubar) -> tuple[int, int]:
        """(torque rows, state-limit rows) of the plan z at (or beyond) their bounds, as the dense QP
        counts them (``stack.condensed.bound_activity`` on the deviations)."""
        N, nx, nu = self.N, self.nx, self.nu
        du = z[self.nX : self.nX + self.nU].reshape(N, nu)
        if self.mode == "lti":
            n_u = np.count_nonzero(bound_activity(du, self._du_lo0, self._du_hi0))
        else:
            n_u = np.count_nonzero(bound_activity(du, self.u_lower - ubar, self.u_upper - ubar))
        if not self.has_limits:
            return int(n_u), 0
        dx = z[nx : self.nX].reshape(N, nx)
        if self.mode == "lti":
            n_x = np.count_nonzero(bound_activity(dx, self._dx_lo0, self._dx_hi0))
        else:
            n_x = np.count_nonzero(bound_activity(dx, self.x_lower - xbar[1:], self.x_upper - xbar[1:]))
        return int(n_u), int(n_x)

    def _at_bound(self, u) -> bool:
        """Some torque is at a (finite) bound, within 1e-6 relative."""
        return bool((u < self._lo_band).any() or (u > self._hi_band).any())

    def _row_name(self, i: int) -> str:
        """What constraint row i of the QP is, for messages."""
        nx, nu = self.nx, self.nu
        if i < nx:  # the initial-state rows come first in either backend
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
            k, j = divmod(r, self.n_c)
            return f"row {i}: constraint {self.constraints.names[j]!r} at knot {k + 1}"
        return f"row {i}: {block.name.replace('_', ' ')}"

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
        rho: OSQP's ADMM step size after the last solve (adaptive rho changes
            it); 0 for the dense backend.
        z: [nz] primal solution of the last solved step, in the layout of the
            decision vector (deviations from ``xbar``, ``ubar``).
        y: [n_con] its dual solution (one multiplier per constraint row; dense:
            DAQP's, whose nonzero entries are the working set the next solve starts from).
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
        G_loaded: the constraint rows' G [N, m, nx] whose values the matrix holds (None: the template's).
        rows_cache: (P, G, h) the last linearisation of the constraint rows (reused knot by knot).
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
        self.G_loaded = None  # the constraint rows' G whose values the solver holds (None: the template's)
        self.dirty = False  # A_data holds values the solver has not been sent
        self.rows_cache = None  # (P, G, h): the last linearisation of the constraint rows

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

    @property
    def As(self) -> np.ndarray:
        """[N, nx, nx] the A_k (a view of ``ab``)."""
        N, nx = self.c.shape
        return self.ab[:, : nx * nx].reshape(N, nx, nx)

    @property
    def Bs(self) -> np.ndarray:
        """[N, nx, nu] the B_k (a view of ``ab``)."""
        N, nx = self.c.shape
        return self.ab[:, nx * nx :].reshape(N, nx, -1)


class _Vectors:
    """The q-free part of what a workspace's solver holds: l, u [n_con]
    (clipped to OSQP's infinity) made for ``lin`` and the reference (xs_ref,
    us_ref); a step that keeps all three rewrites only the initial-state rows."""

    __slots__ = ("lin", "xs_ref", "us_ref", "l", "u")

    def __init__(self, lin, xs_ref, us_ref, l, u):  # noqa: E741
        self.lin, self.xs_ref, self.us_ref, self.l, self.u = lin, xs_ref, us_ref, l, u


class _Step(NamedTuple):
    """What one backend's solve of a step gives ``MPC.update``."""

    status: str
    ok: bool
    z: np.ndarray | None = None
    y: np.ndarray | None = None
    rho: float = 0.0
    solve_time: float = 0.0
    polish_time: float = 0.0
    update_time: float = 0.0
    iterations: int = 0
    objective: float = float("nan")
    active: tuple[int, int] | None = None  # (torque, state-limit) rows at a bound, if the solver counted them
    values: np.ndarray | None = None  # [N, m] G_k dx_k - hc_k of the constraint rows, if the solver computed them


@dataclass(frozen=True)
class _RowBlock:
    """One block of constraint rows of the OSQP QP: rows start .. start + size - 1."""

    name: str
    start: int
    size: int


class DenseWorkspace:
    """The dense QP (``stack.condensed.DenseQP`` on DAQP) of one run of an
    ``MPC``: scratch, as ``MPCWorkspace``.  Its DAQP working set is always
    that of the memory it follows (the rows with a nonzero multiplier in
    ``memory.y``, none when ``memory.solved`` is False).

    Attributes:
        qp: the ``DenseQP``, set up at the goal.
        lin: the last LTV linearisation (whose knots the next may reuse), or None.
        loaded: the LTV linearisation whose Jacobians ``qp`` holds, or None (the goal's).
        memory: the ``MPCMemory`` this solver's state belongs to (None: set up, never solved).
        rows_cache: (P, G, h) the last linearisation of the constraint rows (reused knot by knot).
    """

    def __init__(self, mpc: MPC):
        self._mpc = mpc
        m, s = mpc, mpc._dense_settings
        limits = {}
        if m.has_limits:
            limits = dict(x_lower=m.x_lower - m.x_goal, x_upper=m.x_upper - m.x_goal)
        if m.n_c:
            cs = m.constraints
            limits["knot_rows"] = [KnotRows("constraints", cs.m, ~cs.hard, np.where(cs.hard, 0.0, cs.weights))]
        self.qp = DenseQP(N=m.N, Q=m.Q, R=m.R, P=m.P, A=m._A0, B=m._B0, u_lower=m.u_lower - m.u_goal,
                          u_upper=m.u_upper - m.u_goal, mode=m.mode, soft=m.soft, rho=m.rho, rho1=m.rho1,
                          max_iter=s["max_iter"], primal_tol=s["primal_tol"], screen=s["screen"], **limits)
        self.lin = None
        self.loaded = None
        self.memory = None
        self.rows_cache = None  # (P, G, h): the last linearisation of the constraint rows

    def follow(self, memory: MPCMemory) -> None:
        """Make the solver's state that of the run whose memory is ``memory``:
        nothing to do when this workspace produced it (or an equal one) or is
        fresh and nothing is solved in it; otherwise DAQP's working set is set
        from the memory's multipliers (or emptied)."""
        mine = self.memory
        if mine is memory or (isinstance(mine, MPCMemory) and _same_memory(mine, memory)):
            return
        if mine is None and not memory.solved:
            return
        if memory.solved:
            self.qp.warm_start(memory.y)
        else:
            self.qp.reset()
        self.memory = memory


_STEPPING = object()  # MPCWorkspace.memory during a step (it follows no memory)


def _same_memory(a: MPCMemory, b: MPCMemory) -> bool:
    return (a.solved == b.solved and a.rho == b.rho and np.array_equal(a.z, b.z) and np.array_equal(a.y, b.y)
            and np.array_equal(a.xbar, b.xbar) and np.array_equal(a.ubar, b.ubar))
