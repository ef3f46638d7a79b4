"""What every QP backend of ``stack.mpc.MPC`` shares: the step record, the
linearisation and memory records, the backend protocol and its registry.

A backend is built from a ``stack.horizon.HorizonProblem`` and its option
records by ``make_backend(name, problem, options)`` (the only place a backend
name is read); ``register_backend`` adds one (a new QP solver plugs in here
without touching ``MPC.update``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from armstack.models.checks import expect_option

__all__ = ["ACTIVE_RTOL", "OSQP_INFTY", "Linearisation", "MPCMemory", "QPBackend", "StepResult", "Workspace",
           "backend_names", "bad_vectors", "bound_activity", "make_backend", "register_backend", "same_memory"]

# OSQP's infinity: bounds beyond it are clipped to it (osqp.OSQP.update, OSQP_INFTY).
OSQP_INFTY = 1e30
# A value within ACTIVE_RTOL (1 + |bound|) of a bound is at it (as ``MPCInfo.bound_active``).
ACTIVE_RTOL = 1e-6


@dataclass(frozen=True)
class StepResult:
    """What one backend's solve of a step gives ``MPC.update``.

    Attributes:
        status: the solver's status in OSQP's words, or "update rejected: <why>".
        ok: solved, with a finite solution.
        z: [nz] the solution in the ``DecisionLayout`` (None unless ok).
        y: [n_con] the backend's multipliers (None unless ok).
        rho: the ADMM step size to remember (0 for backends without one).
        solve_time, polish_time, update_time: the solver's times (s; see ``MPCInfo``).
        iterations: the solver's iterations.
        objective: the QP objective (1/2 z'Pz + q'z scaling; nan unless ok).
        active: (torque rows, state-limit rows) of the plan at a bound (0, 0 unless ok).
        values: [N, m] G_k dx_k - hc_k of the constraint rows, when the solver computed them.
    """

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
    active: tuple[int, int] = (0, 0)
    values: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Linearisation:
    """A linearisation trajectory (xbar [N+1, nx], ubar [N, nu]) with its
    Jacobians ab [N, nx (nx + nu)] (row k: A_k and B_k flattened), next states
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


@dataclass(frozen=True, eq=False)
class MPCMemory:
    """What one run of an ``MPC`` carries from one step to the next.

    Attributes:
        solved: the last step was solved: ``z`` and ``y`` are its solution
            (False before the first step and after a fallback).
        rho: OSQP's ADMM step size after the last solve (adaptive rho changes
            it); 0 for the dense backend.
        z: [nz] primal solution of the last solved step, in the layout of the
            decision vector (``stack.horizon.DecisionLayout``; deviations from ``xbar``, ``ubar``).
        y: [n_con] its dual solution (one multiplier per constraint row of the backend; dense:
            DAQP's, whose nonzero entries are the working set the next solve starts from).
        xbar: [N+1, nx], ubar: [N, nu]: the last step's linearisation trajectory.
    """

    solved: bool
    rho: float
    z: np.ndarray
    y: np.ndarray
    xbar: np.ndarray
    ubar: np.ndarray


def same_memory(a: MPCMemory, b: MPCMemory) -> bool:
    """``a`` and ``b`` hold the same numbers."""
    return (a.solved == b.solved and a.rho == b.rho and np.array_equal(a.z, b.z) and np.array_equal(a.y, b.y)
            and np.array_equal(a.xbar, b.xbar) and np.array_equal(a.ubar, b.ubar))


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


def bad_vectors(q, l, u, row_name=lambda i: f"row {i}"):  # noqa: E741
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


@runtime_checkable
class Workspace(Protocol):
    """The solver scratch of one run.

    Attributes:
        memory: the ``MPCMemory`` its solver state belongs to (None: fresh).
        lin: the last linearisation it took (its Jacobians reused knot by knot), or None.
        rows_cache: (P, G, h) the last linearisation of the constraint rows, or None.
    """

    memory: Any
    lin: Linearisation | None
    rows_cache: Any

    def follow(self, memory: MPCMemory) -> None:
        """Make the solver's state that of the run whose memory is ``memory``."""


@runtime_checkable
class QPBackend(Protocol):
    """One QP solver of the linear horizon problem (``stack.horizon.HorizonProblem``).

    Attributes:
        name: the backend's name (``MPCInfo.backend``).
        n_con: multipliers in ``MPCMemory.y``.
        rho0: ``MPCMemory.rho`` of a fresh run.
        default_workspace: a workspace made at construction (``MPC.control`` 's run uses it).
    """

    name: str
    n_con: int
    rho0: float
    default_workspace: Workspace

    def make_workspace(self) -> Workspace:
        """A new workspace, set up at the goal."""

    def load_dynamics(self, ws: Workspace, lin: Linearisation) -> str | None:
        """Give ``ws`` a new LTV linearisation (``ws.lin``); None, or why the solver refused it."""

    def solve_step(self, ws: Workspace, memory: MPCMemory, x: np.ndarray, lin: Linearisation, xs_ref, us_ref,
                   rejected: str | None, rows, cost=None) -> StepResult:
        """Load and solve one step (``rejected``: why the step's data cannot be used, or None;
        ``rows``: (G [N, m, nx], hc [N, m], P [N, nx]) of the constraint rows, or None;
        ``cost``: a task problem's ``stack.task.TaskCost`` of the step (time-varying
        state weights Q_k + dQ_k and linear terms dq_k), passed only for problems with a task)."""

    def row_name(self, i: int) -> str:
        """What row i of the backend's QP is, for messages."""


_REGISTRY: dict[str, Callable[..., QPBackend]] = {}


def register_backend(name: str, factory: Callable[[Any, tuple], QPBackend]) -> None:
    """Make ``factory(problem, options) -> QPBackend`` the backend ``name`` (``MPC(backend=name)``)."""
    if not isinstance(name, str) or not name or name == "auto":
        raise ValueError(f"register_backend: expected a backend name other than 'auto', got {name!r}")
    _REGISTRY[name] = factory


def unregister_backend(name: str) -> None:
    """Forget the backend ``name`` (added with ``register_backend``)."""
    _REGISTRY.pop(name, None)


def backend_names() -> tuple[str, ...]:
    """The names ``make_backend`` takes: the registered backends and "auto"."""
    return (*_REGISTRY, "auto")


def resolve_backend(name: str, problem) -> str:
    """The backend ``name`` stands for: itself, or ``auto_backend``'s pick for "auto"."""
    expect_option(name, backend_names(), "backend")
    if name == "auto":
        from armstack.stack.qp.auto import auto_backend

        return auto_backend(N=problem.N, nu=problem.nu, n_state_rows=problem.layout.n_state_rows)
    return name


def make_backend(name: str, problem, options=()) -> QPBackend:
    """The backend ``name`` ("auto": ``auto_backend``'s pick) on ``problem``.

    Args:
        name: a registered backend ("osqp", "dense", ...) or "auto".
        problem: the ``HorizonProblem``.
        options: option records (``OSQPOptions``, ``DenseOptions``, ...): each backend takes the
            one of its type, its defaults without.

    Raises:
        UnknownNameError: an unknown name, listing the valid ones.
        SolverError: the solver refused the problem at setup.
    """
    return _REGISTRY[resolve_backend(name, problem)](problem, tuple(options))
