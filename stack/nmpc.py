"""Nonlinear model-predictive control: receding-horizon box-iLQR on the full
nonlinear dynamics, with state constraints by an augmented Lagrangian.

At every solve, with the measured state x and a reference window
(xs_ref [N+1, nx], us_ref [N, nu]; default the goal), a few iterations of
``stack.ilqr.solve`` (box-DDP) are run on the ``stack.horizon.HorizonProblem``

    minimise  sum_{k<N} ½|x_k - xs_ref_k|²_Q + ½|u_k - us_ref_k|²_R + ½|x_N - xs_ref_N|²_P
              + sum_{k<=N} sum_j (max(0, w_j g_j(x_k) + λ_kj)² - λ_kj²) / (2 w_j)
              + (with a task) sum_{k<=N} ½|p_WF(q_k) - p*_k|²_w + ½|log3(R*' R_WF(q_k))|²_{w_R}
    s.t.      x_0 = x,  x_{k+1} = f(x_k, u_k)  (the model's discrete dynamics, nonlinear),
              u_lower <= u_k <= u_upper        (hard: the box QP of the backward pass)

with g(x) <= 0 the rows of a ``stack.constraints.ConstraintSet`` and the
augmented-Lagrangian (PHR) term ``stack.costs.ConstraintPenalty`` (w: each
row's ``weight`` times its description's multiplier; λ >= 0 the rows'
multipliers at the knots, kept in the memory; λ = 0 is the squared hinge
½ w max(0, g)²).  The task terms are ``stack.costs.FrameTranslationCost``
(a target per knot) and ``FrameRotationCost`` of ``task`` 's
``stack.task.FrameTarget`` s (weights w, w_R; times ``terminal_weight`` at
knot N), the target given per step (``update(..., target=)``).  All but the
orientation term are evaluated over all knots in compiled kernels
(``stack.cost_packing``).  Units: x in rad, rad/s; u in N·m.

Constraints (``lagrangian``, default True): after each solve the hard rows'
multipliers take the PHR update λ <- max(0, λ + w g) at the plan's knots
(soft rows keep λ = 0), and are shifted by one knot with the plan for the
next solve.  The line search of every solve accepts a step only if its worst
hard row is <= max(``violation_cap``, the current plan's) (``stack.ilqr.solve``'s
filter); while the plan still breaks a hard row at knots 1..N by more than
``violation_tol``, up to ``repair_iterations`` outer steps follow (λ updated,
one iteration from the plan).  The new last knot of a warm start prefers a
control whose next state keeps the hard rows within ``violation_tol``.

Each solve runs ``iterations`` iLQR iterations (a run's first solve
``first_iterations``; the repairs above may add some) from a plan rolled
out from the measured state: a run's first solve (and the first after a
fallback) from the cheaper of us_ref and, for an arm, holding the measured
posture; every later one from the previous plan's policy shifted by one
knot, its new last control the cheapest of the last one repeated, the
goal's LQR policy and (arm) holding or braking at the posture reached.  The
Levenberg-Marquardt regularisation is carried from solve to solve in the
memory.  With ``penalty_growth`` > 1 the multiplier of a hard description
grows by that factor after a solve whose plan violates it by more than
``violation_tol``, up to ``penalty_max``; by default (1) the weights are fixed.

With ``substeps`` = n > 1 the block runs n times per model step and solves on
every n-th sample; in between it applies the plan's feedback,
u = us_0 - K_0 (x - x_ref(τ)), x_ref(τ) the plan's first interval
interpolated at the time τ since the solve.  When iLQR returns no finite plan,
u = clip(us_ref_0 - K_g (x - xs_ref_0)), K_g the LQR gain at the goal, and
``info.fallback`` is True.

The memory (``NMPCMemory``; the ``stack.horizon.RecedingHorizon`` protocol:
``initial_memory``, ``pack_memory``, ``unpack_memory``,
``update(memory, x, xs_ref, us_ref) -> (u, info, memory)``) holds whether a
plan exists, the samples since its solve, the regularisation of the next
solve, the penalty multipliers, the plan (us [N, nu], xs [N+1, nx],
Ks [N, nu, nx]) and the rows' multipliers λ [N+1, m].  Why each of these choices, and what they were measured
against: docs/mpc.md ("Nonlinear MPC").
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from armstack.models.errors import ParameterError, ShapeError
from armstack.models.checks import expect_positive, expect_positive_int, expect_vector
from armstack.stack.constraints import ConstraintSet
from armstack.stack.costs import ConstraintPenalty, CostSum, TrackingCost
from armstack.stack.nmpc_costs import AccelerationPenalty, task_costs
from armstack.stack.horizon import horizon_problem
from armstack.stack.ilqr import SOLVE_OPTIONS, checked_options, make_workspace, solve
from armstack.stack.lqr import dlqr
from armstack.stack.problem import Problem

__all__ = ["NMPCInfo", "NMPCMemory", "NonlinearMPC"]


@dataclass(frozen=True)
class NMPCInfo:
    """Diagnostics of one step (the fields ``MPCInfo`` has that a block reads, and more).

    Attributes:
        status: "solved" (a finite plan from this sample's iterations),
            "feedback" (between solves: the plan's feedback), or "fallback: ..."
            naming why no plan was used.
        iterations: iLQR iterations run at this sample (0 between solves).
        solve_time_s: wall time of this sample's computation (s).
        fallback: the clipped-LQR fallback was used.
        bound_active: some torque is at its bound.
        objective: the plan's cost (nan between solves and on failure).
        converged: iLQR met its stop test within the budget.
        worst_violation: max over the plan's knots and rows of g (<= 0: all
            hold; nan between solves).
        multipliers: [n_descriptions] the penalty multipliers after this step.
        worst_pair, worst_pair_distance_m: the ``Clearance`` pair closest along
            the plan and its signed distance (m); "" and inf when none.
    """

    status: str
    iterations: int
    solve_time_s: float
    fallback: bool
    bound_active: bool
    objective: float
    converged: bool = False
    worst_violation: float = float("nan")
    multipliers: tuple = ()
    worst_pair: str = ""
    worst_pair_distance_m: float = float("inf")


@dataclass(frozen=True, eq=False)
class NMPCMemory:
    """What one run of a ``NonlinearMPC`` carries from one sample to the next.

    Attributes:
        solved: a plan exists (False before the first solve and after a fallback).
        since: block samples since the plan was solved (0 at a solve).
        reg: the regularisation the next solve starts from.
        multipliers: [n_descriptions] penalty multipliers of the descriptions.
        us: [N, nu] plan controls (N·m); xs: [N+1, nx] plan states; Ks: [N, nu, nx] gains.
        lambdas: [N+1, m] the augmented Lagrangian's multipliers of the rows at
            the plan's knots (>= 0; 0 on soft rows).
    """

    solved: bool
    since: int
    reg: float
    multipliers: np.ndarray
    us: np.ndarray
    xs: np.ndarray
    Ks: np.ndarray
    lambdas: np.ndarray


#: The ``stack.ilqr.solve`` keywords ``NonlinearMPC(ilqr_options=...)`` passes on; the
#: budget (``maxiter``, set by ``iterations``) and the scratch space (``workspace``) are
#: the controller's own.
_OWN_OPTIONS = {"maxiter": "the budget per solve is NonlinearMPC(iterations=...)",
                "workspace": "the controller keeps its own iLQR scratch space"}
ILQR_OPTIONS = tuple(name for name in SOLVE_OPTIONS if name not in _OWN_OPTIONS)


class NonlinearMPC:
    """Receding-horizon box-iLQR (the ``stack.horizon.RecedingHorizon`` protocol, as ``stack.mpc.MPC``).

    Args:
        dynamics: the arm's discrete dynamics (``arm.discretize(dt)``); its
            ``u_lower``/``u_upper`` are the hard torque bounds.
        N: horizon (steps).
        Q: [nx, nx] PSD, R: [nu, nu] PD stage weights; P: [nx, nx] terminal
            weight (default the LQR cost-to-go S at the goal).
        x_goal, u_goal: goal state [nx] and torque [nu] (the default
            reference); for an arm ``arm.equilibrium(q_goal)``.
        constraints: a ``ConstraintSet`` or a list of descriptions
            (``stack.constraints``) on the dynamics' arm; default none.
        iterations: iLQR iterations per solve (the budget).
        substeps: block samples per model step (see the module docstring).
        penalty_growth, penalty_max, violation_tol: the hard penalties'
            schedule (module docstring).
        lagrangian: the hard rows' multipliers λ (else plain squared hinges).
        violation_cap: the line search's filter (m or rad/s; None: off).
        repair_iterations: at most this many outer steps per solve while the
            plan breaks a hard row by more than violation_tol (0: none).
        first_iterations: the budget of a run's first solve (default ``iterations``).
        task: a ``stack.task.FrameTarget`` or a sequence of them (module
            docstring); ``task_size`` is then 3 (a position target) or 12 (a pose).
        acceleration: a ``stack.acceleration.AccelerationBounds``: the rows on
            a_k = (v_{k+1} - v_k) / dt, k < N, by the augmented Lagrangian as the
            constraints' (``stack.nmpc_costs.AccelerationPenalty``, μ its ``weight``;
            not in the line-search filter).
        ilqr_options: further keyword arguments of ``stack.ilqr.solve``
            (``ILQR_OPTIONS``); the budget is ``iterations``, not ``maxiter``,
            and the scratch space is the controller's own (``workspace``).

    Raises:
        ShapeError, WeightError, LimitError, NotStabilizableError: as ``MPC``.
        ParameterError: a budget, substeps or schedule setting out of range,
            or ``ilqr_options`` that set the budget (``maxiter``) or the workspace.
        UnknownNameError: an ``ilqr_options`` key ``stack.ilqr.solve`` does not take.
    """

    mode = "nonlinear"

    def __init__(self, dynamics, *, N: int, Q, R, P=None, x_goal=None, u_goal=None, constraints=None,
                 iterations: int = 1, substeps: int = 1, penalty_growth: float = 1.0, penalty_max: float = 100.0,
                 violation_tol: float = 1e-3, lagrangian: bool = True, violation_cap: float | None = 1e-3,
                 repair_iterations: int = 12, first_iterations: int | None = None, task=None, acceleration=None,
                 acceleration_penalty: float = 1e2,
                 ilqr_options: dict | None = None):
        self.dyn = dynamics
        nx, nu = dynamics.nx, dynamics.nu
        self.nx, self.nu = nx, nu
        try:
            self.N = expect_positive_int(N, "N")
            self.iterations = expect_positive_int(iterations, "iterations")
            self.repair_iterations = expect_positive_int(repair_iterations, "repair_iterations") \
                if repair_iterations != 0 else 0
            self.first_iterations = self.iterations if first_iterations is None else expect_positive_int(
                first_iterations, "first_iterations")
            self.substeps = expect_positive_int(substeps, "substeps")
            self.penalty_growth = expect_positive(penalty_growth, "penalty_growth")
            self.penalty_max = expect_positive(penalty_max, "penalty_max")
            self.violation_tol = expect_positive(violation_tol, "violation_tol", allow_zero=True)
        except ValueError as exc:  # (ParameterError passes unchanged)
            raise exc if isinstance(exc, ParameterError) else ParameterError(str(exc)) from None
        if self.penalty_growth < 1.0 or self.penalty_max < 1.0:
            raise ParameterError(f"penalty_growth, penalty_max: expected numbers >= 1, got {penalty_growth!r}, "
                                 f"{penalty_max!r}")
        horizon = horizon_problem(dynamics, N=self.N, Q=Q, R=R, P=P, x_goal=x_goal, u_goal=u_goal, mode="nonlinear",
                                  constraints=constraints, task=task, acceleration=acceleration)
        #: The ``stack.horizon.HorizonProblem`` (checked once; the weights, goal and bounds below are its).
        self.horizon = horizon
        self.Q, self.R, self.P = horizon.Q, horizon.R, horizon.P
        self.u_lower, self.u_upper = horizon.u_lower, horizon.u_upper
        self.x_goal, self.u_goal = horizon.x_goal, horizon.u_goal
        # The goal's LQR gain (the fallback); P is its cost-to-go unless given.
        self._K_goal = horizon.K_goal if horizon.K_goal is not None else dlqr(horizon.A0, horizon.B0, self.Q,
                                                                                self.R)[0]
        arm = getattr(dynamics, "arm", None)
        constraints = horizon.constraints
        if constraints is None and arm is not None:
            constraints = ConstraintSet(arm, ())
        self.constraints = constraints
        self.n_groups = len(constraints.descriptions) if constraints is not None else 0
        self._hard_group = np.array([bool(c.hard) for c in constraints.descriptions], dtype=bool) \
            if constraints is not None else np.zeros(0, dtype=bool)
        self.m = constraints.m if constraints is not None else 0
        #: Whether the hard rows carry augmented-Lagrangian multipliers (else plain squared hinges).
        self.lagrangian = bool(lagrangian)
        #: The iLQR line search's filter (``stack.ilqr.solve(violation_cap=)``; None: off).
        self.violation_cap = None if violation_cap is None else expect_positive(violation_cap, "violation_cap",
                                                                                 allow_zero=True)
        self._hard_rows = constraints.hard.astype(float) if self.m else np.zeros(0)
        #: The ``stack.acceleration.AccelerationRows`` of ``acceleration`` (None without).
        self.acceleration = horizon.acceleration
        self.acceleration_penalty = expect_positive(acceleration_penalty, "acceleration_penalty")
        self.n_lam = self.m + (2 * self.nu if self.acceleration is not None else 0)  # λ's columns
        self.ilqr_options = checked_options(ilqr_options, _OWN_OPTIONS, "ilqr_options")
        self.ilqr_options.setdefault("unconstrained_first", False)
        # The regularisation a run's first solve starts from; each later one starts
        # where the previous left it (ILQRResult.reg_next, stack.ilqr.solve's schedule).
        self._reg0 = float(self.ilqr_options.get("reg_init", 1e-9))
        self._hold_arm = arm if arm is not None and getattr(dynamics, "nq", None) == arm.nq else None
        self._xbar0 = np.tile(self.x_goal, (self.N + 1, 1))
        self._ubar0 = np.tile(self.u_goal, (self.N, 1))
        # Scratch trajectory of the warm-start and plan-evaluation rollouts (its
        # contents are rewritten by every use; nothing of a run is kept in it).
        frames = () if constraints is None or constraints.needs_rotation else tuple(constraints.frames)
        #: The ``stack.task.TaskTerms`` of ``task`` (None without): frame costs of the iLQR problem.
        self.task = horizon.task
        self._traj = dynamics.trajectory(self.N, frames) if hasattr(dynamics, "trajectory") else None
        self._ilqr_scratch = None  # scratch of the iLQR solves (``_scratch``)
        # The length of ``update``'s target (``RecedingHorizon``): 0 without a task, 3 a position, 12 a pose.
        self.task_size = 0 if self.task is None else (12 if self.task.targets[0].rotation is not None else 3)
        self.memory_size = (3 + self.n_groups + self.N * nu + (self.N + 1) * nx + self.N * nu * nx
                            + (self.N + 1) * self.n_lam)
        self._memory = self.initial_memory()

    # ------------------------------------------------------------- memory
    def initial_memory(self) -> NMPCMemory:
        """The memory of a run before its first sample: no plan, regularisation reg_init, multipliers 1, λ = 0."""
        N, nx, nu = self.N, self.nx, self.nu
        return NMPCMemory(solved=False, since=0, reg=self._reg0, multipliers=np.ones(self.n_groups),
                          us=self._ubar0.copy(), xs=self._xbar0.copy(), Ks=np.zeros((N, nu, nx)),
                          lambdas=np.zeros((N + 1, self.n_lam)))

    def pack_memory(self, memory: NMPCMemory) -> np.ndarray:
        """``memory`` as one vector [memory_size]: [solved, since, reg | multipliers | us | xs | Ks | lambdas]."""
        head = [float(memory.solved), float(memory.since), float(memory.reg)]
        return np.concatenate((head, memory.multipliers, memory.us.ravel(), memory.xs.ravel(), memory.Ks.ravel(),
                               memory.lambdas.ravel()))

    def unpack_memory(self, v) -> NMPCMemory:
        """The ``NMPCMemory`` packed in ``v`` [memory_size] (see ``pack_memory``)."""
        v = np.array(v, dtype=float)
        if v.shape != (self.memory_size,):
            raise ShapeError(f"memory: expected ({self.memory_size},), got {v.shape}")
        N, nx, nu, a = self.N, self.nx, self.nu, 3
        mult, a = v[a: a + self.n_groups], a + self.n_groups
        us, a = v[a: a + N * nu].reshape(N, nu), a + N * nu
        xs, a = v[a: a + (N + 1) * nx].reshape(N + 1, nx), a + (N + 1) * nx
        Ks, a = v[a: a + N * nu * nx].reshape(N, nu, nx), a + N * nu * nx
        lambdas = v[a:].reshape(N + 1, self.n_lam)
        return NMPCMemory(solved=bool(v[0] > 0.5), since=int(round(v[1])), reg=float(v[2]), multipliers=mult,
                          us=us, xs=xs, Ks=Ks, lambdas=lambdas)

    def make_workspace(self):
        """No solver state outside the memory (the protocol of ``MPC``): None."""
        return None

    def reset(self) -> None:
        """Start ``control`` afresh."""
        self._memory = self.initial_memory()

    @property
    def memory(self) -> NMPCMemory:
        return self._memory

    # ------------------------------------------------------------- problem
    def problem(self, x, xs_ref=None, us_ref=None, multipliers=None, lambdas=None, target=None) -> Problem:
        """The optimal-control problem of one solve from x [nx] (see the module
        docstring), with the penalty multipliers [n_descriptions] (default 1),
        the rows' multipliers λ [N+1, m] (default 0) and the task's target
        (``update``'s; None: the ``FrameTarget`` 's own)."""
        N = self.N
        x = expect_vector(x, self.nx, "x")
        xs_ref, us_ref = self._reference(xs_ref, us_ref)
        running = [TrackingCost(self.Q, xs_ref[:N], "state", "x_ref"), TrackingCost(self.R, us_ref, "control", "u_ref")]
        terminal = [TrackingCost(self.P, xs_ref[N:], "state", "x_ref_N")]
        cs = self.constraints
        if cs is not None and cs.m:
            w = self._row_weights(multipliers)
            lam = np.zeros((N + 1, cs.m)) if lambdas is None else np.asarray(lambdas, dtype=float)[:, : cs.m]
            running.append(ConstraintPenalty(cs, w, "constraints", lambdas=lam[:N]))
            terminal.append(ConstraintPenalty(cs, w, "constraints", lambdas=lam[N:]))
        if self.acceleration is not None:
            lam = None if lambdas is None else np.asarray(lambdas, dtype=float)[:N, self.m:]
            running.append(AccelerationPenalty(self.acceleration, self.acceleration_penalty, lam))
        if self.task is not None:
            r, t = task_costs(self.task, self.task.resolve(target), N)
            running += r
            terminal += t
        us_init = np.clip(us_ref, self.u_lower, self.u_upper)
        return Problem(self.dyn, x, N, CostSum(running, scale=1.0), CostSum(terminal), self.u_lower, self.u_upper,
                       us_init, arm=getattr(self.dyn, "arm", None), name="nmpc")

    def _row_weights(self, multipliers) -> np.ndarray:
        """[m] the rows' penalties μ: each description's weight times its multiplier (default 1)."""
        cs = self.constraints
        mult = np.ones(self.n_groups) if multipliers is None else np.asarray(multipliers, dtype=float)
        return cs.weights * mult[cs.group]

    def _reference(self, xs_ref, us_ref):
        N, nx, nu = self.N, self.nx, self.nu
        xs_ref = self._xbar0 if xs_ref is None else np.asarray(xs_ref, dtype=float)
        us_ref = self._ubar0 if us_ref is None else np.asarray(us_ref, dtype=float)
        if xs_ref.shape != (N + 1, nx) or us_ref.shape != (N, nu):
            raise ShapeError(f"reference: expected xs_ref ({N + 1}, {nx}) and us_ref ({N}, {nu}), "
                             f"got {xs_ref.shape} and {us_ref.shape}")
        return xs_ref, us_ref

    # ------------------------------------------------------------- stepping
    def control(self, x, xs_ref=None, us_ref=None, target=None):
        """One sample of this object's own run (``reset`` starts a new one): (u [nu], ``NMPCInfo``)."""
        u, info, self._memory = self.update(self._memory, x, xs_ref, us_ref, target=target)
        return u, info

    def update(self, memory: NMPCMemory, x, xs_ref=None, us_ref=None, *, workspace=None, target=None):
        """One sample from ``memory``: solve (or, between solves, the plan's feedback).

        Args:
            memory: the run's ``NMPCMemory`` (``initial_memory()`` first).
            x: [nx] measured state.
            xs_ref: [N+1, nx], us_ref: [N, nu] reference window (default the goal;
                with a task, us_ref defaults to the gravity torques of the
                previous plan's postures shifted by one knot, x's without a plan).
            workspace: unused (the protocol of ``MPC.update``).
            target: with a task, the step's target (``stack.task.TaskTerms.resolve``:
                a position [3] or window [N+1, 3], a pose [7] or [12]; None: the
                ``FrameTarget`` 's own).

        Returns:
            (u [nu] within the torque bounds, ``NMPCInfo``, the memory after the sample).

        Raises:
            ValueError: a target without a task (or of the wrong kind); ShapeError: its shape.
        """
        t0 = time.perf_counter()
        x = expect_vector(x, self.nx, "x")
        if target is not None and self.task is None:
            raise ValueError("target: this NonlinearMPC has no task-space objective (NonlinearMPC(task=...))")
        if us_ref is None and self.task is not None:
            plan = np.vstack((memory.xs[1:], memory.xs[-1:]))[: self.N] if memory.solved else \
                np.broadcast_to(x, (self.N, self.nx))
            us_ref = self.task.gravity_reference(plan)
        xs_ref, us_ref = self._reference(xs_ref, us_ref)
        if memory.solved and memory.since + 1 < self.substeps:
            since = memory.since + 1
            tau = since / self.substeps  # fraction of the plan's first interval
            x_ref = (1.0 - tau) * memory.xs[0] + tau * memory.xs[1]
            u = self._clip(memory.us[0] - memory.Ks[0] @ (x - x_ref))
            new = NMPCMemory(True, since, memory.reg, memory.multipliers, memory.us, memory.xs, memory.Ks,
                             memory.lambdas)
            info = NMPCInfo("feedback", 0, time.perf_counter() - t0, False, self._at_bound(u), float("nan"),
                            multipliers=tuple(memory.multipliers))
            return u, info, new
        N = self.N
        mult = np.array(memory.multipliers, dtype=float)
        # The multipliers of the plan's knots, shifted by one knot as the plan is (the last repeated).
        lam = np.concatenate((memory.lambdas[1:], memory.lambdas[-1:])) if memory.solved and self.lagrangian \
            else np.zeros((N + 1, self.n_lam))
        problem = self.problem(x, xs_ref, us_ref, mult, lam, target)
        if memory.solved:
            rows = (self._row_weights(mult), lam[N, : self.m]) if self.m else None
            us_init, reg = self._warm_start(memory, x, xs_ref, us_ref, rows), memory.reg
        else:
            us_init, reg = self._first_guess(problem, x, us_ref), self._reg0
        options = dict(self.ilqr_options)
        options["maxiter"] = self.iterations if memory.solved else self.first_iterations
        options.setdefault("violation_cap", self.violation_cap if self.n_lam else None)
        options["reg_init"] = reg
        res = solve(problem, np.clip(us_init, self.u_lower, self.u_upper), workspace=self._scratch(problem),
                    **options)
        finite = bool(np.isfinite(res.cost) and np.all(np.isfinite(res.xs)) and np.all(np.isfinite(res.us)))
        if not finite:
            u = self._clip(np.nan_to_num(us_ref[0] - self._K_goal @ (x - xs_ref[0])))
            new = NMPCMemory(False, 0, self._reg0, mult, self._ubar0.copy(), self._xbar0.copy(),
                             np.zeros((N, self.nu, self.nx)), np.zeros((N + 1, self.n_lam)))
            info = NMPCInfo(f"fallback: {res.reason}", res.iterations, time.perf_counter() - t0, True,
                            self._at_bound(u), float("nan"), multipliers=tuple(mult))
            return u, info, new
        iterations = res.iterations
        g = self._plan_rows(res, x) if self.m else None
        # While the plan breaks a hard row by more than violation_tol, up to repair_iterations
        # outer steps of the augmented Lagrangian: the multipliers' update from the plan's rows,
        # then one iteration from the plan (whose open-loop rollout it is).
        for _ in range(self.repair_iterations if self.n_lam else 0):
            if self._hard_worst(res.xs, g) <= self.violation_tol:
                break
            if self.lagrangian:
                lam = self._dual_update(lam, mult, res.xs, g)
                problem = self.problem(x, xs_ref, us_ref, mult, lam, target)
            more = solve(problem, res.us, workspace=self._scratch(problem), **dict(options, maxiter=1,
                                                                                   reg_init=res.reg_next))
            if more.iterations == 0 or not (np.isfinite(more.cost) and np.all(np.isfinite(more.us))):
                break
            res, iterations = more, iterations + more.iterations
            g = self._plan_rows(res, x) if self.m else None
        worst, pair, grown = float("nan"), {}, mult
        cs = self.constraints
        if cs is not None and cs.m:
            worst = float(g.max())
            if len(cs.collision_rows):
                pair = dict(zip(("worst_pair", "worst_pair_distance_m"), cs.worst_pair(g)))
            per_group = np.array([g[:, cs.group == i].max(initial=-np.inf) for i in range(self.n_groups)])
            grow = self._hard_group & (per_group > self.violation_tol)
            grown = np.where(grow, np.minimum(mult * self.penalty_growth, self.penalty_max), mult)
        if self.lagrangian and self.n_lam:  # with the penalties of this solve, then their growth
            lam = self._dual_update(lam, mult, res.xs, g)
        mult = grown
        u = self._clip(res.us[0])
        new = NMPCMemory(True, 0, res.reg_next, mult, res.us.copy(), res.xs.copy(), res.Ks.copy(), lam)
        info = NMPCInfo("solved", iterations, time.perf_counter() - t0, False, self._at_bound(u),
                        float(res.cost), converged=res.converged, worst_violation=worst, multipliers=tuple(mult),
                        **pair)
        return u, info, new

    def _hard_worst(self, xs, g) -> float:
        """The worst hard row at the knots 1..N of the plan xs [N+1, nx], g [N+1, m] its constraint
        rows (None without) (m, rad/s; rad/s² for the acceleration rows)."""
        cs, acc = self.constraints, self.acceleration
        worst = float(g[1:, cs.hard].max(initial=-np.inf)) if self.m else -np.inf
        if acc is not None and acc.hard:
            worst = max(worst, float(AccelerationPenalty(acc, 1.0).residuals_along(xs).max()))
        return worst

    def _dual_update(self, lam, mult, xs, g) -> np.ndarray:
        """λ [N+1, n_lam] after the PHR update λ <- max(0, λ + μ g) of the hard rows (soft: 0) at the
        plan's states xs [N+1, nx], g [N+1, m] its constraint rows (None without)."""
        m, acc = self.m, self.acceleration
        if m and acc is None:
            return np.maximum(lam + self._row_weights(mult) * g, 0.0) * self._hard_rows
        lam = lam.copy()
        if m:
            lam[:, :m] = np.maximum(lam[:, :m] + self._row_weights(mult) * g, 0.0) * self._hard_rows
        if acc is not None:
            ga = AccelerationPenalty(acc, 1.0).residuals_along(xs)
            lam[:-1, m:] = np.maximum(lam[:-1, m:] + self.acceleration_penalty * ga, 0.0) * float(acc.hard)
        return lam

    def _hold(self, q) -> np.ndarray | None:
        """[nu] the clipped torque that holds posture q (the actuated part of
        g(q)); None for a model without an arm."""
        arm = self._hold_arm
        if arm is None:
            return None
        return self._clip(arm.actuated_part(arm.gravity(q)))

    def _first_guess(self, problem, x, us_ref) -> np.ndarray:
        """[N, nu] the start of a run's first solve: us_ref, or holding the
        measured posture where that rollout costs less (module docstring)."""
        hold = self._hold(x[: self._hold_arm.nq]) if self._hold_arm is not None else None
        if hold is None:
            return us_ref
        us_hold = np.tile(hold, (self.N, 1))
        costs = [solve(problem, np.clip(us, self.u_lower, self.u_upper), maxiter=0,
                       workspace=self._scratch(problem)).cost for us in (us_ref, us_hold)]
        return us_hold if costs[1] < costs[0] else us_ref

    def _warm_start(self, memory: NMPCMemory, x, xs_ref, us_ref, rows) -> np.ndarray:
        """[N, nu] the controls of the previous plan shifted by one knot, rolled
        out from x under the plan's feedback: u_k = clip(us_k - K_k (x_k - xs_k))
        (the shifted policy, so that a start off the plan does not drift).  The
        new last knot's control is the cheapest (its control and terminal
        cost) of: the last one repeated under its gain; the goal's LQR policy
        about the reference, u_ref - K_g (x - x_ref); for an arm, holding the
        posture q reached there, and braking to rest at q under the plan's
        last gain (u = hold(q) - K_{N-1} (x - [q, 0])).  ``rows``: the rows'
        penalties μ [m] and the last knot's multipliers λ_N [m] (None without constraints)."""
        shift = lambda a: np.concatenate((a[1:], a[-1:]))  # noqa: E731
        us, xs, Ks = shift(memory.us), shift(memory.xs), shift(memory.Ks)
        traj = self._traj
        # rollout_policy takes the internal convention du = K dx (K = -K_public).
        if traj is None or not self.dyn.rollout_policy(x, us, xs, -Ks, self.u_lower, self.u_upper, traj):
            return us
        N = self.N
        x_last = traj.xs[N - 1].copy()
        lqr = self._clip(us_ref[N - 1] - self._K_goal @ (x_last - xs_ref[N - 1]))
        candidates = [traj.us[N - 1].copy(), lqr]
        if self._hold_arm is not None:
            nq = self._hold_arm.nq
            hold = self._hold(x_last[:nq])
            rest = np.r_[x_last[:nq], np.zeros(self.nx - nq)]
            candidates += [hold, self._clip(hold - Ks[-1] @ (x_last - rest))]
        best, best_cost = candidates[0], np.inf
        for u, cost in zip(candidates, self._tail_costs(x_last, candidates, xs_ref[N], us_ref[N - 1], rows)):
            if cost < best_cost:
                best, best_cost = u, cost
        us_init = traj.us.copy()
        us_init[N - 1] = best
        return us_init

    def _scratch(self, problem):
        """The iLQR scratch space of this controller's solves (``ilqr.make_workspace``;
        it carries nothing between solves)."""
        if self._ilqr_scratch is None or not self._ilqr_scratch.retarget(problem):
            self._ilqr_scratch = make_workspace(problem)
        return self._ilqr_scratch

    def _tail_costs(self, x, us, x_ref, u_ref, rows) -> list[float]:
        """For each last control u in ``us``, the costs that depend on it from
        the last knot's state x: its control term and the terminal cost of
        f(x, u) (inf if not finite); the constraint rows of all the f(x, u)
        evaluated at once."""
        costs, nexts = [], []
        for u in us:
            try:
                x_next = self.dyn.step(x, u)
            except ValueError:  # a non-finite state, named by the model
                costs.append(np.inf)
                continue
            du, dx = u - u_ref, x_next - x_ref
            costs.append(0.5 * (du @ self.R @ du + dx @ self.P @ dx))
            acc = self.acceleration
            if acc is not None:  # its acceleration rows, as a hinge (hard: only where all candidates break them)
                ga = AccelerationPenalty(acc, 1.0).residuals_along(np.array([x, x_next]))[0]
                costs[-1] += 0.5 * self.acceleration_penalty * float(np.sum(np.maximum(ga, 0.0) ** 2))
                costs[-1] += 1e12 * acc.hard * max(0.0, float(ga.max()) - self.violation_tol)
            nexts.append((len(costs) - 1, x_next))
        if rows is not None and nexts:
            mu, lam = rows  # the constraint term's value at each f(x, u) (``ConstraintPenalty``)
            g = self.constraints.evaluate(np.array([xn for _, xn in nexts]))
            hard = self.constraints.hard
            for (i, _), gi in zip(nexts, g):
                ci = np.maximum(mu * gi + lam, 0.0)
                costs[i] += 0.5 * float(np.sum((ci * ci - lam * lam) / mu))
                # a candidate that breaks a hard row by more than violation_tol only where all do
                costs[i] += 1e12 * max(0.0, float(gi[hard].max(initial=-np.inf)) - self.violation_tol)
        return [float(c) if np.isfinite(c) else np.inf for c in costs]

    def _plan_rows(self, res, x) -> np.ndarray:
        """g [N+1, m] along the plan: from the frames of an open-loop rollout of
        its controls (the same states, the frames placed by the model's fused
        rollout), else from the constraint set's own kinematics."""
        cs, traj = self.constraints, self._traj
        # the rows the solve's own last rollout of this plan filled (its cost's), if it is that plan
        known = self._ilqr_scratch.current_rows() if self._ilqr_scratch is not None else None
        if known is not None and np.array_equal(known[0], res.xs) and np.array_equal(known[0][0], x):
            return known[1]
        if traj is not None and traj.frames:
            zeros = np.zeros((self.N, self.nu, self.nx))
            if self.dyn.rollout_policy(x, res.us, res.xs, zeros, self.u_lower, self.u_upper, traj):
                return cs.evaluate(traj.xs, traj.p.transpose(1, 0, 2))
        return cs.evaluate(res.xs)

    def predicted_state(self, k: int = 1, memory: NMPCMemory | None = None) -> np.ndarray:
        """x_k [nx] of the plan in ``memory`` (default ``control`` 's run); the goal before any plan."""
        memory = self._memory if memory is None else memory
        return memory.xs[min(int(k), self.N)].copy()

    def _clip(self, u):
        return np.minimum(np.maximum(u, self.u_lower), self.u_upper)

    def _at_bound(self, u) -> bool:
        lo, hi = self.u_lower, self.u_upper
        tol = 1e-6 * (1.0 + np.abs(np.where(np.isfinite(lo), lo, 0.0)))
        return bool(np.any(np.isfinite(lo) & (u <= lo + tol)) or np.any(np.isfinite(hi) & (u >= hi - tol)))
