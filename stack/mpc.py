"""Torque-limited linear model-predictive control on a QP backend (``stack.qp``).

At every control step, with the measured state x, solve the linearised
``stack.horizon.HorizonProblem`` over N steps

    minimise    sum_{k<N} (dx_k - rx_k)' Q (dx_k - rx_k) + (du_k - ru_k)' R (du_k - ru_k)
                + (dx_N - rx_N)' P (dx_N - rx_N) + rho sum |s|² + rho1 sum s
                (+ sum_k (1/2 t_k' W t_k + rho1 sum t_k) for soft constraint rows)
    subject to  dx_0 = x - xbar_0
                dx_{k+1} = A_k dx_k + B_k du_k + c_k,       c_k = f(xbar_k, ubar_k) - xbar_{k+1}
                u_lower - ubar_k <= du_k <= u_upper - ubar_k                (hard torque bounds)
                x_lower - xbar_k - s_k <= dx_k <= x_upper - xbar_k + s_k,  s_k >= 0
                                                             (optional joint limits, soft)
                G_k dx_k - E t_k <= hc_k,  t_k >= 0,  k = 1..N        (optional constraint rows)

in deviations dx = x - xbar, du = u - ubar from a linearisation trajectory
(xbar, ubar): the goal, once (``mode="lti"``), or at every step
(``mode="ltv"``) the reference window or the shifted previous solution
(``linearize_about``; with no previous solution the measured state held over
the horizon, with the reference torques), (A_k, B_k) the exact Jacobians of
the discrete model and (rx, ru) the reference in the same deviations.  Apply
u = ubar_0 + du_0, shift, repeat.  Units: x in rad and rad/s, u in N·m.

Constraint rows (``constraints=``, a ``stack.constraints.ConstraintSet``;
m rows g(x) <= 0 a knot) are linearised each step about a prediction P_k of
knots 1..N, G_k dx_k <= hc_k = -g(P_k) - G_k (xbar_k - P_k): LTV uses its
linearisation trajectory, LTI the previous plan shifted by one knot, and
with no plan the measured state held.  Hard rows are hard; a soft row gets
a slack with the exact penalty w/2 t^2 + rho1 t (w its ``weights`` entry).

Backends (``backend=``, ``stack.qp``): ``"osqp"`` (the sparse QP),
``"dense"`` (the condensed QP on DAQP), or ``"auto"`` (the default):
``stack.qp.auto_backend(N=, nu=, n_state_rows=)`` -- the dense QP up to
N nu = 1500 controls and (N nu)(N nu + state rows) <= 8.5e6 DAQP row entries,
OSQP beyond.  ``MPC.backend`` is the one picked.  Both solve the same QP
(same cost scaling 1/2 z'Pz + q'z) and give the same u_0 to their
tolerances; their measured agreement and speed are in docs/mpc.md.

What a run carries from one step to the next is an ``MPCMemory``
(``update(memory, x, ...) -> (u, info, memory)``, the ``RecedingHorizon``
protocol of ``stack.horizon``); the solver is a per-run workspace
(``make_workspace``) that follows the memory it is handed.  If the solver
does not report ``solved``, rejects the step's data (non-finite numbers,
bounds beyond 1e30, l > u), or the constraint rows cannot be linearised, the
output falls back to clipped LQR, u = clip(ubar_0 - K (x - xbar_0)), and the
step's ``MPCInfo`` says so (``fallback=True``, ``status`` names the reason).
The torque is always clipped into its bounds.

Task-space objectives (``task=``, ``stack.task.FrameTarget``: a frame's
position, optionally its orientation, running and terminal) enter as
Gauss-Newton terms 1/2 |W^{1/2} (r_k + J_k dx_k)|^2 of the frame residual
linearised about the predicted plan (``stack.task``): per-knot Hessians
J_k' W J_k on the q block of Q_k and linear terms, in both backends; Q, R
are the joint-space regularisation, and the default reference torques are
then the gravity torques of the predicted postures.  The target may change
at every step (``update(..., target=)``).

Joint acceleration bounds (``acceleration=``, ``stack.acceleration``): rows on
(dv_{k+1} - dv_k) / dt, exact in the states, hard or soft, in both backends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.checks import expect_option, expect_vector
from armstack.models.errors import ArmstackError, ShapeError
from armstack.stack.horizon import HorizonProblem, horizon_problem
from armstack.stack.lqr import dlqr
from armstack.stack.qp import (DENSE_DEFAULTS, OSQP_INFTY, DenseOptions, DenseWorkspace, Linearisation, MPCMemory,
                               OSQPOptions, OSQPWorkspace, bad_vectors, backend_names, make_backend, resolve_backend)

__all__ = ["BACKENDS", "DENSE_SETTINGS", "LINEARIZE_ABOUT", "MODES", "MPC", "MPCInfo", "MPCMemory", "MPCWorkspace",
           "DenseWorkspace", "OSQP_INFTY"]

MODES = ("lti", "ltv")
BACKENDS = ("osqp", "dense", "auto")  # the shipped ones (``stack.qp.backend_names()``: every registered one)
# Settings of the dense backend as a dict (``stack.qp.DenseOptions`` is the record).
DENSE_SETTINGS = {"max_iter": DENSE_DEFAULTS.max_iter, "primal_tol": DENSE_DEFAULTS.primal_tol,
                  "screen": DENSE_DEFAULTS.screen}
LINEARIZE_ABOUT = ("reference", "previous")
MPCWorkspace = OSQPWorkspace  # the OSQP backend's workspace, under its former name

_STEPPING = object()  # a workspace's memory during a step (it follows no memory)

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
        backend: the name of the backend that ran ("osqp", "dense", or a registered one).
        active_torque_rows: torque rows of the plan (all N steps) at a bound
            (within 1e-6 (1 + |bound|), ``stack.qp.bound_activity``), 0 unless solved.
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
        worst_pair: the ``Clearance`` pair closest along the solved plan
            ("a / b"); "" without such rows or unless solved.
        worst_pair_distance_m: its signed distance (m; inf when none).
        active_pairs: ``Clearance`` pairs with a row at its linearised bound at
            some knot of the plan (counted as ``active_constraint_rows``).
        task_cost: the task-space cost at the step's prediction (nan without a task).
        task_position_error: the first position target's |p_WF - p*| at knot 1 of the prediction (m).
        active_acceleration_rows: acceleration rows (``stack.acceleration``; steps 0..N-1, joints) of the
            plan at or beyond their bound (within 1e-6 (1 + bound)); 0 unless solved.
        worst_acceleration_violation: max_k,i |a_k,i| - bound_i along the plan (rad/s²; <= 0: the bounds
            hold); nan unless solved with acceleration bounds.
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
    worst_pair: str = ""
    worst_pair_distance_m: float = float("inf")
    active_pairs: int = 0
    task_cost: float = float("nan")
    task_position_error: float = float("nan")
    active_acceleration_rows: int = 0
    worst_acceleration_violation: float = float("nan")



class MPC:
    """Receding-horizon controller with hard torque bounds (the ``RecedingHorizon`` protocol).

    Args:
        dynamics: a ``DiscreteDynamics`` (its ``u_lower``/``u_upper`` are the bounds, N·m).
        N: horizon (steps).
        Q: [nx, nx] PSD, R: [nu, nu] PD stage weights; P: [nx, nx] terminal
            weight (default: the LQR cost-to-go S at the goal).
        x_goal: [nx] goal / linearisation state of the LTI mode (default 0).
        u_goal: [nu] torque at the goal (default 0); for an arm both come from
            ``x_goal, u_goal = arm.equilibrium(q_goal)`` (u_goal = g(q_goal)).
        mode: "lti" (linearise once at the goal) or "ltv" (every step).
        linearize_about: LTV only: "reference" (the reference window) or
            "previous" (the shifted previous solution; the measured state
            held, with the reference torques, when there is none).
        x_lower, x_upper: [nx] optional state limits (rad, rad/s); soft with slack
            penalties rho (quadratic) and rho1 (L1) unless ``soft_limits=False``.
            -inf / +inf entries mean no limit.
        osqp_settings: an ``OSQPOptions`` record, or a dict of overrides of ``OSQP_DEFAULTS``.
        backend: "auto" (default: the dense QP up to the crossover of
            ``stack.qp.auto_backend``, OSQP beyond), "osqp", "dense", or any
            name given to ``stack.qp.register_backend``.  ``self.backend`` is
            the one used, ``self.requested_backend`` the one asked for.
        dense_settings: a ``DenseOptions`` record, or a dict of overrides
            ({"max_iter": DAQP's iteration limit, "primal_tol": its primal tolerance,
            "screen": the row-screening distance of constraint rows, or None for every row}).
        constraints: a ``stack.constraints.ConstraintSet`` (or a list of its
            descriptions, on the dynamics' arm): rows G_k dx_k <= h_k on knots
            1..N, linearised each step (module docstring).
        task: a ``stack.task.FrameTarget`` or a sequence of them: task-space
            objectives (module docstring); ``self.task_size`` is then 3 (a
            position target) or 12 (a pose) for the Drake block's target port.
        acceleration: a ``stack.acceleration.AccelerationBounds``: |(v_{k+1} - v_k) / dt| <= its bounds,
            k = 0..N-1, rows linear in the predicted states (hard or soft), in both backends.

    Attributes:
        horizon: the ``stack.horizon.HorizonProblem`` (its fields are also attributes of the MPC).
        qp: the ``stack.qp.QPBackend``.  nz, n_con, memory_size: sizes of the memory's z, y and packed vector.

    Raises:
        ShapeError: wrong sizes.  LimitError: a NaN bound, +inf as a lower or
            -inf as an upper bound, or lower > upper (torque bounds of
            ``dynamics`` or state limits), naming the entry.  UnknownNameError:
            mode, linearize_about, backend, a settings key.  WeightError,
            NotStabilizableError, SolverError: from the weights and the LQR
            terminal cost, or the solver refusing the QP at setup.
    """

    def __init__(self, dynamics, *, N: int, Q, R, P=None, x_goal=None, u_goal=None, mode: str = "lti",
                 linearize_about: str = "reference", x_lower=None, x_upper=None, soft_limits: bool = True,
                 rho: float = 1e4, rho1: float = 1e3, osqp_settings: OSQPOptions | dict | None = None,
                 backend: str = "auto", dense_settings: DenseOptions | dict | None = None, constraints=None,
                 task=None, acceleration=None):
        problem = horizon_problem(dynamics, N=N, Q=Q, R=R, P=P, x_goal=x_goal, u_goal=u_goal, mode=mode,
                                  linearize_about=linearize_about, x_lower=x_lower, x_upper=x_upper,
                                  soft_limits=soft_limits, rho=rho, rho1=rho1, constraints=constraints, task=task,
                                  acceleration=acceleration)
        expect_option(problem.mode, MODES, "mode")  # (not "nonlinear": that is NonlinearMPC's)
        self.osqp_options = (osqp_settings if isinstance(osqp_settings, OSQPOptions)
                             else OSQPOptions.from_dict(osqp_settings))
        self.dense_options = (dense_settings if isinstance(dense_settings, DenseOptions)
                              else DenseOptions.from_dict(dense_settings))
        self.requested_backend = expect_option(backend, backend_names(), "backend")
        self._adopt(problem)
        self.backend = resolve_backend(backend, problem)
        self.qp = make_backend(self.backend, problem, (self.osqp_options, self.dense_options))
        self.n_con = self.qp.n_con
        self._rho0 = self.qp.rho0
        self._workspace = self.qp.default_workspace
        # Sizes of the packed memory: [solved, rho | z | y | xbar | ubar].
        self.memory_size = 2 + self.nz + self.n_con + self.nX + self.nU
        self._memory = self.initial_memory()

    def _adopt(self, pb: HorizonProblem) -> None:
        """The problem's fields as attributes (read by callers and the steps)."""
        self.horizon = pb
        self.dyn = pb.dynamics
        self.nx, self.nu, self.N = pb.nx, pb.nu, pb.N
        self.mode, self.linearize_about = pb.mode, pb.linearize_about
        self.Q, self.R, self.P = pb.Q, pb.R, pb.P
        self.u_lower, self.u_upper = pb.u_lower, pb.u_upper
        self.x_goal, self.u_goal = pb.x_goal, pb.u_goal
        self.has_limits, self.x_lower, self.x_upper = pb.has_limits, pb.x_lower, pb.x_upper
        self.soft, self.rho, self.rho1 = pb.soft, pb.rho, pb.rho1
        self._K_goal = pb.K_goal
        self.task = pb.task
        self.acceleration = pb.acceleration  # the ``AccelerationRows`` (None without bounds)
        self.task_size = 0 if pb.task is None else (12 if pb.task.targets[0].rotation is not None else 3)
        lay = pb.layout
        #: The ``ConstraintSet`` (None without constraints, or with no rows).
        self.constraints = pb.constraints if lay.n_c else None
        self.n_c = lay.n_c  # constraint rows per knot
        self.n_state_rows = lay.n_state_rows
        self.nX, self.nU, self.nS, self.nT, self.nz = lay.nX, lay.nU, lay.nS, lay.nT, lay.nz
        # Torque-bound test of _at_bound: finite bounds and their 1e-6 relative bands.
        # u <= b is u < nextafter(b, inf); a side without a bound compares with an infinity and is never at it.
        has_lo, has_hi = np.isfinite(self.u_lower), np.isfinite(self.u_upper)
        lo = np.where(has_lo, self.u_lower, 0.0)
        hi = np.where(has_hi, self.u_upper, 0.0)
        self._lo_band = np.where(has_lo, np.nextafter(lo + 1e-6 * (1 + np.abs(lo)), np.inf), -np.inf)
        self._hi_band = np.where(has_hi, np.nextafter(hi - 1e-6 * (1 + np.abs(hi)), -np.inf), np.inf)
        self._linearize_along = getattr(self.dyn, "linearize_along", None)
        self._xbar0, self._ubar0 = pb.xbar0, pb.ubar0
        # The LTI linearisation (the goal, no defects), as the LTV ones are kept.
        self._goal_lin = Linearisation(pb.xbar0, pb.ubar0, None, None, np.zeros((pb.N, pb.nx)))

    # ------------------------------------------------------------- memory
    @property
    def row_blocks(self):
        """The OSQP backend's ``RowBlock`` list of its constraint rows (AttributeError for others)."""
        return self.qp.row_blocks

    @property
    def workspace(self):
        """The workspace of ``control`` 's run."""
        return self._workspace

    def make_workspace(self) -> OSQPWorkspace | DenseWorkspace:
        """A new solver workspace for this problem, set up at the goal (a cold start)."""
        return self.qp.make_workspace()

    def initial_memory(self) -> MPCMemory:
        """The memory of a run before its first step: nothing solved, the
        backend's initial rho (OSQP's; 0 otherwise), linearised at the goal."""
        return MPCMemory(solved=False, rho=self._rho0, z=np.zeros(self.nz), y=np.zeros(self.n_con),
                         xbar=self._xbar0, ubar=self._ubar0)

    def pack_memory(self, memory: MPCMemory) -> np.ndarray:
        """``memory`` as one vector [memory_size], for a Drake discrete state."""
        return np.concatenate(([float(memory.solved), memory.rho], memory.z, memory.y, memory.xbar.ravel(),
                               memory.ubar.ravel()))

    def unpack_memory(self, v) -> MPCMemory:
        """The ``MPCMemory`` packed in ``v`` [memory_size] (see ``pack_memory``).

        Raises:
            ShapeError: ``v`` of another length.
        """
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

    def _row_name(self, i: int) -> str:
        """What constraint row i of the backend's QP is, for messages."""
        return self.qp.row_name(i)

    # ------------------------------------------------------- linearisation
    def _derivatives_along(self, xs, us):
        """(fxs [K, nx, nx], fus [K, nx, nu], f(xs, us) [K, nx]) at the K knots (xs [K, nx], us [K, nu])."""
        if self._linearize_along is not None:
            return self._linearize_along(xs, us)
        fxs, fus = self.dyn.derivatives_along(xs, us)
        return fxs, fus, np.array([self.dyn.step(xk, uk) for xk, uk in zip(xs, us)])

    def _linearise(self, ws, xbar, ubar):
        """The LTV linearisation about (xbar [N+1, nx], ubar [N, nu]), given to
        ``ws``'s solver: (``Linearisation``, None) or (.., why the solver did not take it).

        The one the workspace already holds is returned as it is (no update);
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
        lin = Linearisation(xbar, ubar, ab, nxt, nxt - xbar[1:])
        return lin, self.qp.load_dynamics(ws, lin)

    def _ab_along(self, xs, us):
        """([K, nx (nx + nu)] the rows [A_k | B_k] flattened, [K, nx] f(xs_k, us_k))
        at the K knots xs [K, nx], us [K, nu]."""
        fxs, fus, nxt = self._derivatives_along(xs, us)
        K = len(us)
        return np.concatenate((fxs.reshape(K, -1), fus.reshape(K, -1)), axis=1), nxt

    # ---------------------------------------------------------------- control
    def control(self, x, xs_ref=None, us_ref=None, target=None) -> tuple[np.ndarray, MPCInfo]:
        """One MPC step of this object's own run (see ``update``; ``reset`` starts a new run).

        Args:
            x: [nx] measured state.
            xs_ref: [N+1, nx] reference window (default the goal).
            us_ref: [N, nu] reference torques (default ``u_goal``).
            target: the step's task-space target (see ``update``).

        Returns:
            (u [nu] within the bounds, ``MPCInfo``).
        """
        u, info, self._memory = self.update(self._memory, x, xs_ref, us_ref, workspace=self._workspace,
                                            target=target)
        return u, info

    def update(self, memory: MPCMemory, x, xs_ref=None, us_ref=None, *,
               workspace: OSQPWorkspace | DenseWorkspace | None = None,
               target=None) -> tuple[np.ndarray, MPCInfo, MPCMemory]:
        """One MPC step from ``memory``: the step as a function of a run's memory.

        Args:
            memory: the run's ``MPCMemory`` (``initial_memory()`` for its first step).
            x: [nx] measured state.
            xs_ref: [N+1, nx] reference window (default the goal).
            us_ref: [N, nu] reference torques (default ``u_goal``; with a task, the
                gravity torques of the predicted postures).
            workspace: the run's workspace (``make_workspace()``); by
                default a new one.  A workspace that did not produce
                ``memory`` is set up again and loaded from it.
            target: with a task, the step's target (``stack.task.TaskTerms.resolve``:
                a position [3], a window [N+1, 3], a pose [7] or [12], ...; None: the
                ``FrameTarget`` 's own).

        Returns:
            (u [nu] within the bounds, ``MPCInfo``, the memory after the step).
            Unless the solver took the step's data and reported ``solved``, u is the
            clipped-LQR fallback and ``info.fallback`` is True.

        Raises:
            ShapeError, NonFiniteError: x or the window of the wrong shape, x not finite.
            ValueError: a target without a task (or of the wrong kind).
        """
        N, nx, nu = self.N, self.nx, self.nu
        x = expect_vector(x, nx, "x")
        task = self.task
        if task is None and target is not None:
            raise ValueError("target: this MPC has no task-space objective (MPC(task=...))")
        goals = task.resolve(target) if task is not None else None
        xs_ref = self._xbar0 if xs_ref is None else np.asarray(xs_ref, dtype=float)
        if us_ref is None and task is not None:
            us_ref = task.gravity_reference(self._plan_prediction(memory, x, N)[:N])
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
            # The state itself, for every backend alike: OSQP refuses an
            # initial-state row beyond its infinity, which the dense QP (which
            # has no such row) could solve.
            d = x - xbar[0]
            if not (np.abs(d) <= OSQP_INFTY).all():
                rejected = bad_vectors(None, d, d, row_name=self._row_name)
        rows = cost = None
        if self.n_c and rejected is None:
            rows, rejected = self._constraint_rows(ws, memory, x, lin)
        if task is not None:
            cost = task.gauss_newton(self._plan_prediction(memory, x, N + 1)[1:], xbar, goals)
        # (the task's terms only to a backend of a task problem: the protocol's older signature stays valid)
        step = self.qp.solve_step(ws, memory, x, lin, xs_ref, us_ref, rejected, rows, *(() if cost is None else (cost,)))
        report = {}
        if step.ok:
            u_cmd = ubar[0] + step.z[self.nX : self.nX + nu]
            new = MPCMemory(solved=True, rho=step.rho, z=step.z, y=step.y, xbar=xbar, ubar=ubar)
            n_u, n_x = step.active
            if rows is not None:
                report = self._constraint_report(ws, step.z, xbar, rows, step.values)
            if self.acceleration is not None:
                n_a, worst = self.acceleration.report(xbar + step.z[: self.nX].reshape(N + 1, nx))
                report.update(active_acceleration_rows=n_a, worst_acceleration_violation=worst)
        else:
            u_cmd = self._fallback(x, xbar[0], ubar[0])
            new = MPCMemory(solved=False, rho=step.rho, z=memory.z, y=memory.y, xbar=xbar, ubar=ubar)
            n_u = n_x = 0
        ws.memory = new
        u_cmd = np.minimum(np.maximum(u_cmd, self.u_lower), self.u_upper)
        if cost is not None:
            report.update(task_cost=cost.cost, task_position_error=float(cost.position_error[0]))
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
        if self.mode == "ltv" and (self.linearize_about == "reference" or memory.solved):
            return lin.xbar[1:]
        return self._plan_prediction(memory, x, self.N + 1)[1:]

    def _plan_prediction(self, memory, x, n) -> np.ndarray:
        """[n, nx] knots 0..n-1 of the previous plan shifted by one knot (the last
        repeated), or with no plan x held (where a task's terms are linearised)."""
        N, nx = self.N, self.nx
        if memory.solved:
            X = memory.xbar + memory.z[: self.nX].reshape(N + 1, nx)
            return np.vstack((X[1:], X[-1:]))[:n]
        return np.broadcast_to(x, (n, nx))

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
        pair = {}
        if len(cs.collision_rows):
            name, dist = cs.worst_pair(g)
            pair = dict(worst_pair=name, worst_pair_distance_m=dist,
                        active_pairs=int(np.count_nonzero(active[:, cs.collision_rows].any(axis=0))))
        return dict(**pair, active_constraint_rows=int(np.count_nonzero(active)),
                    active_constraint_kinds=tuple(dict.fromkeys(kinds)), constraint_slack=max(slack, 0.0),
                    worst_linearised_violation=float(values.max()), worst_violation=float(g.max()))

    def _at_bound(self, u) -> bool:
        """Some torque is at a (finite) bound, within 1e-6 relative."""
        return bool((u < self._lo_band).any() or (u > self._hi_band).any())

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

