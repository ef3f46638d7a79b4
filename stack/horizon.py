"""The horizon problem of a receding-horizon controller, and the protocol such controllers implement.

A ``HorizonProblem`` is what ``stack.mpc.MPC`` and ``stack.nmpc.NonlinearMPC``
solve at every step from the measured state x over N steps of the discrete
dynamics x+ = f(x, u):

    minimise    sum_{k<N} (x_k - xr_k)' Q (x_k - xr_k) + (u_k - ur_k)' R (u_k - ur_k)
                + (x_N - xr_N)' P (x_N - xr_N)  (+ the soft limits' and rows' penalties)
    subject to  x_0 = x,  x_{k+1} = f(x_k, u_k),  u_lower <= u_k <= u_upper,
                x_lower <= x_k <= x_upper (soft: slack weights rho (quadratic), rho1 (L1)),
                g(x_k) <= 0 (the rows of a ``stack.constraints.ConstraintSet``)

with the reference (xr, ur) the goal (x_goal, u_goal) unless a window is
given.  It is built and checked once (``horizon_problem``) and never changes;
the QP backends (``stack.qp``) take it, never a controller's state.

``RecedingHorizon`` is the protocol ``systems.controllers.MPCController``
depends on (``initial_memory``, ``update``, ``pack_memory``/``unpack_memory``,
``make_workspace``, ``predicted_state``); ``StepInfo`` the info fields every
implementation reports.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from armstack.models.checks import (check_weight, expect_bounds, expect_option, expect_positive,
                                    expect_positive_int, expect_vector)
from armstack.models.errors import ShapeError
from armstack.stack.acceleration import AccelerationRows, acceleration_rows
from armstack.stack.constraints import ConstraintSet
from armstack.stack.lqr import check_equilibrium, dlqr
from armstack.stack.task import TaskTerms

__all__ = ["HORIZON_MODES", "LINEARIZE_ABOUT", "DecisionLayout", "HorizonProblem", "RecedingHorizon", "StepInfo",
           "horizon_problem"]

# "lti": linearised once at the goal; "ltv": at every step; "nonlinear": the full dynamics (NonlinearMPC).
HORIZON_MODES = ("lti", "ltv", "nonlinear")
LINEARIZE_ABOUT = ("reference", "previous")


@dataclass(frozen=True, eq=False)
class DecisionLayout:
    """The layout of the QP decision vector of a linear horizon problem (both backends' ``MPCMemory.z``):

        z = [dx_0 .. dx_N | du_0 .. du_{N-1} | s_1 .. s_N | t_1 .. t_N | r_0 .. r_{N-1}]

    Attributes:
        nX: (N+1) nx state deviations; nU: N nu control deviations.
        nS: N nx slacks of soft joint limits (0 without); nT: N m_soft slacks of soft constraint rows.
        nA: N nv slacks r_k of soft acceleration rows (``stack.acceleration``; 0 without, or hard).
        nz: their sum.
        n_c: constraint rows per knot (m); c_soft_idx: [m_soft] indices of the soft ones.
        n_state_rows: state-bound rows plus constraint rows over knots 1..N, plus the N nv acceleration
            rows (the ``auto`` rule's count).
        shift_idx: [nz] positions such that ``z[shift_idx]`` is z advanced by one stage (each block's last
            stage repeated: the warm start).
    """

    nX: int
    nU: int
    nS: int
    nT: int
    nz: int
    n_c: int
    c_soft_idx: np.ndarray
    n_state_rows: int
    shift_idx: np.ndarray
    nA: int = 0


@dataclass(frozen=True, eq=False)
class HorizonProblem:
    """One receding-horizon problem, checked once (``horizon_problem`` builds it).  Never modified.

    Attributes:
        dynamics: the ``DiscreteDynamics`` (dt, f, its Jacobians).
        N: horizon (steps).  nx, nu: state and control sizes.
        Q: [nx, nx] PSD, R: [nu, nu] PD stage weights; P: [nx, nx] PSD terminal weight.
        x_goal: [nx], u_goal: [nu] the goal (the default reference; the LTI linearisation point).
        u_lower, u_upper: [nu] hard torque bounds (N·m; -inf / inf: none), the dynamics'.
        x_lower, x_upper: [nx] state limits (rad, rad/s; -inf / inf: none); has_limits: some were given.
        soft: state limits are soft (slack penalty rho |s|^2 + rho1 sum s); rho > 0, rho1 >= 0.
        constraints: the ``ConstraintSet`` (or None).
        mode: "lti", "ltv" or "nonlinear"; linearize_about: "reference" or "previous" (LTV).
        A0: [nx, nx], B0: [nx, nu] the Jacobians at the goal.
        K_goal: [nu, nx] the LQR gain at the goal when P is its cost-to-go (None when P was given).
        xbar0: [N+1, nx], ubar0: [N, nu] the goal held over the horizon.
        layout: the ``DecisionLayout`` of the linear problem's QP.
        task: the ``stack.task.TaskTerms`` of the task-space objectives (None: joint space only).
        acceleration: the ``stack.acceleration.AccelerationRows`` (None: no acceleration bounds).
    """

    dynamics: Any
    N: int
    nx: int
    nu: int
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    x_goal: np.ndarray
    u_goal: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    x_lower: np.ndarray
    x_upper: np.ndarray
    has_limits: bool
    soft: bool
    rho: float
    rho1: float
    constraints: ConstraintSet | None
    mode: str
    linearize_about: str
    A0: np.ndarray
    B0: np.ndarray
    K_goal: np.ndarray | None
    xbar0: np.ndarray
    ubar0: np.ndarray
    layout: DecisionLayout
    task: TaskTerms | None = None
    acceleration: AccelerationRows | None = None

    @property
    def n_c(self) -> int:
        """Constraint rows per knot (0 without constraints)."""
        return self.layout.n_c


def horizon_problem(dynamics, *, N: int, Q, R, P=None, x_goal=None, u_goal=None, mode: str = "lti",
                    linearize_about: str = "reference", x_lower=None, x_upper=None, soft_limits: bool = True,
                    rho: float = 1e4, rho1: float = 1e3, constraints=None, task=None,
                    acceleration=None) -> HorizonProblem:
    """Check and freeze a horizon problem.

    Args:
        dynamics: a ``DiscreteDynamics`` (its ``u_lower``/``u_upper`` are the torque bounds).
        N: horizon (steps, >= 1).
        Q: [nx, nx] PSD, R: [nu, nu] PD; P: [nx, nx] PSD (default: the LQR cost-to-go at the goal).
        x_goal: [nx] (default 0), u_goal: [nu] (default 0): for an arm ``arm.equilibrium(q_goal)``;
            a goal that is given must be an equilibrium of the model (``stack.lqr.check_equilibrium``).
        mode: one of ``HORIZON_MODES``; linearize_about: one of ``LINEARIZE_ABOUT``.
        x_lower, x_upper: [nx] optional state limits (-inf / inf entries: none), soft unless
            ``soft_limits=False``, with slack weights rho (> 0) and rho1 (>= 0).
        constraints: a ``ConstraintSet``, or a list of its descriptions on the dynamics' arm.
        task: a ``stack.task.FrameTarget`` or a sequence of them (task-space objectives on the dynamics' arm).
        acceleration: a ``stack.acceleration.AccelerationBounds`` (joint accelerations (v_{k+1} - v_k) / dt).

    Raises:
        ShapeError: wrong sizes (also a ConstraintSet on another number of states).
        LimitError: NaN bounds, an infinity on the wrong side, lower > upper.
        WeightError, NotStabilizableError: the weights, the LQR terminal cost.
        EquilibriumError: a given goal that one step of the model moves, naming the joints.
        UnknownNameError: mode, linearize_about.  ValueError: N, rho, rho1.
        TypeError: constraints as descriptions for dynamics without an arm; acceleration of another type.
    """
    nx, nu = dynamics.nx, dynamics.nu
    N = expect_positive_int(N, "N")
    mode = expect_option(mode, HORIZON_MODES, "mode")
    linearize_about = expect_option(linearize_about, LINEARIZE_ABOUT, "linearize_about")
    Q = check_weight(Q, nx, "Q", definite=False)
    R = check_weight(R, nu, "R", definite=True)
    u_lower, u_upper = expect_bounds(dynamics.u_lower, dynamics.u_upper, nu, ("u_lower", "u_upper"))
    given = x_goal is not None or u_goal is not None
    x_goal = np.zeros(nx) if x_goal is None else expect_vector(x_goal, nx, "x_goal")
    u_goal = np.zeros(nu) if u_goal is None else expect_vector(u_goal, nu, "u_goal")
    if given:  # the default (0, 0) is only a placeholder of a tracking MPC's reference
        check_equilibrium(dynamics, x_goal, u_goal)
    has_limits = x_lower is not None or x_upper is not None
    x_lower = np.full(nx, -np.inf) if x_lower is None else x_lower
    x_upper = np.full(nx, np.inf) if x_upper is None else x_upper
    x_lower, x_upper = expect_bounds(x_lower, x_upper, nx, ("x_lower", "x_upper"))
    A0, B0 = dynamics.derivatives(x_goal, u_goal)
    K_goal = None
    if P is None:
        K_goal, P = dlqr(A0, B0, Q, R)
    P = check_weight(P, nx, "P", definite=False)
    soft = bool(soft_limits)
    rho = expect_positive(rho, "rho")
    rho1 = expect_positive(rho1, "rho1", allow_zero=True)
    if constraints is not None and not isinstance(constraints, ConstraintSet):
        arm = getattr(dynamics, "arm", None)
        if arm is None:
            raise TypeError(f"constraints: expected a ConstraintSet (dynamics without an arm), got {constraints!r}")
        constraints = ConstraintSet(arm, constraints)
    if constraints is not None and constraints.nx != nx:
        raise ShapeError(f"constraints: expected a ConstraintSet on {nx} states, got one on {constraints.nx}")
    if acceleration is not None:
        arm = getattr(dynamics, "arm", None)
        acceleration = acceleration_rows(acceleration, nx=nx, nv=nx // 2 if arm is None else arm.nv, dt=dynamics.dt)
    layout = _layout(N, nx, nu, x_lower, x_upper, has_limits, soft, constraints, acceleration)
    if task is not None:
        arm = getattr(dynamics, "arm", None)
        if arm is None:
            raise TypeError(f"task: expected dynamics of an arm, got {dynamics!r}")
        task = TaskTerms(arm, task, N, nx)
    return HorizonProblem(dynamics=dynamics, N=N, nx=nx, nu=nu, Q=Q, R=R, P=P, x_goal=x_goal, u_goal=u_goal,
                          u_lower=u_lower, u_upper=u_upper, x_lower=x_lower, x_upper=x_upper, has_limits=has_limits,
                          soft=soft, rho=rho, rho1=rho1, constraints=constraints, mode=mode,
                          linearize_about=linearize_about, A0=A0, B0=B0, K_goal=K_goal,
                          xbar0=np.tile(x_goal, (N + 1, 1)), ubar0=np.tile(u_goal, (N, 1)), layout=layout,
                          task=task, acceleration=acceleration)


def _layout(N, nx, nu, x_lower, x_upper, has_limits, soft, cs, acc=None) -> DecisionLayout:
    n_c = cs.m if cs is not None else 0
    c_soft_idx = np.flatnonzero(~cs.hard) if n_c else np.zeros(0, dtype=np.int64)
    nX, nU = (N + 1) * nx, N * nu
    nS = N * nx if (has_limits and soft) else 0
    nT = N * len(c_soft_idx)
    nA = N * acc.nv if acc is not None and not acc.hard else 0
    nz = nX + nU + nS + nT + nA
    bounded = np.isfinite(x_lower) | np.isfinite(x_upper)
    n_state_rows = (N * int(bounded.sum()) if has_limits else 0) + N * n_c + (N * acc.nv if acc is not None else 0)
    blocks = [np.arange(nX).reshape(N + 1, nx), nX + np.arange(nU).reshape(N, nu)]
    if nS:
        blocks.append(nX + nU + np.arange(nS).reshape(N, nx))
    if nT:
        blocks.append(nX + nU + nS + np.arange(nT).reshape(N, -1))
    if nA:
        blocks.append(nX + nU + nS + nT + np.arange(nA).reshape(N, -1))
    shift_idx = np.concatenate([np.vstack((b[1:], b[-1:])).ravel() for b in blocks])
    return DecisionLayout(nX=nX, nU=nU, nS=nS, nT=nT, nz=nz, n_c=n_c, c_soft_idx=c_soft_idx,
                          n_state_rows=n_state_rows, shift_idx=shift_idx, nA=nA)


@runtime_checkable
class StepInfo(Protocol):
    """The diagnostics every receding-horizon step reports (``MPCInfo``, ``NMPCInfo``).

    Attributes:
        status: the solver's status ("solved", ...), or why the step fell back.
        iterations: the solver's iterations this step.
        solve_time_s: the solver's time this step (s).
        fallback: the output is the controller's fallback (clipped LQR).
        bound_active: some torque of the output is at its bound.
        objective: the plan's cost (nan when not solved).
        worst_violation: the largest constraint value g along the plan (nan without constraints).
    """

    status: str
    iterations: int
    solve_time_s: float
    fallback: bool
    bound_active: bool
    objective: float
    worst_violation: float


@runtime_checkable
class RecedingHorizon(Protocol):
    """What ``systems.controllers.MPCController`` needs of a receding-horizon controller.

    A run's state between steps is its memory (any object; packed into one
    vector for a Drake discrete state); solver scratch lives in a workspace
    (``make_workspace``; None when there is none), which ``update`` sets up
    again when handed a memory it did not produce.

    Attributes:
        nx, nu, N: state, control sizes and horizon.
        dyn: the ``DiscreteDynamics`` (its dt is the step).
        x_goal: [nx], u_goal: [nu] the goal; u_lower, u_upper: [nu] torque bounds (N·m).
        memory_size: length of a packed memory.
        task_size: length of the target vector ``update`` takes (0: no task-space objective;
            3: a position, 7 or 12: a pose, ``stack.task.TaskTerms.resolve``).
    """

    nx: int
    nu: int
    N: int
    dyn: Any
    x_goal: np.ndarray
    u_goal: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    memory_size: int
    task_size: int

    def initial_memory(self) -> Any:
        """The memory of a run before its first step."""

    def update(self, memory, x, xs_ref=None, us_ref=None, *, workspace=None,
               target=None) -> tuple[np.ndarray, StepInfo, Any]:
        """One step: x [nx], window xs_ref [N+1, nx], us_ref [N, nu] -> (u [nu], info, memory after);
        ``target`` the task-space target of the step (``stack.task.TaskTerms.resolve``; None:
        the problem's own; only with ``task_size`` > 0)."""

    def pack_memory(self, memory) -> np.ndarray:
        """``memory`` as one vector [memory_size]."""

    def unpack_memory(self, v) -> Any:
        """The memory packed in ``v`` [memory_size] (ShapeError on another length)."""

    def make_workspace(self) -> Any:
        """A fresh solver workspace for one run (or None)."""

    def predicted_state(self, k: int = 1, memory=None) -> np.ndarray:
        """x_k [nx] of the plan in ``memory``."""
