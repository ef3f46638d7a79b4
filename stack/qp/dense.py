"""The dense backend: the condensed horizon QP (``stack.qp.daqp_qp.DenseQP``) on DAQP.

``mode="lti"`` condenses (factorises) once; ``mode="ltv"`` re-condenses
whenever the Jacobians change (not when the window did not move).  Its rows:
every torque bound, then the bounded state entries of knots 1..N (DAQP soft
rows), then the acceleration rows (``stack.acceleration``, difference rows
on consecutive knots, ``stack.qp.difference``), then the constraint rows as knot rows.  The step's solution is given
back in the horizon's ``DecisionLayout`` (the slacks are the rows'
violations), so that the memories of both backends compare; ``MPCMemory.y``
holds DAQP's multipliers (the working set a solve starts from) and ``rho``
stays 0.
"""

from __future__ import annotations

import numpy as np

from armstack.models.errors import SolverError
from armstack.stack.qp.base import MPCMemory, StepResult, register_backend, same_memory
from armstack.stack.qp.condense import KnotRows
from armstack.stack.qp.daqp_qp import DenseQP
from armstack.stack.qp.difference import DifferenceRows
from armstack.stack.qp.options import DenseOptions, options_of

__all__ = ["DenseBackend", "DenseWorkspace"]


class DenseWorkspace:
    """The dense QP of one run: scratch, as ``OSQPWorkspace``.  Its DAQP
    working set is always that of the memory it follows (the rows with a
    nonzero multiplier in ``memory.y``, none when ``memory.solved`` is False).

    Attributes:
        qp: the ``DenseQP``, set up at the goal.
        lin: the last LTV linearisation (whose knots the next may reuse), or None.
        loaded: the LTV linearisation whose Jacobians ``qp`` holds, or None (the goal's).
        memory: the ``MPCMemory`` this solver's state belongs to (None: set up, never solved).
        rows_cache: (P, G, h) the last linearisation of the constraint rows (reused knot by knot).
    """

    def __init__(self, problem, options: DenseOptions):
        m = problem
        limits = {}
        if m.has_limits:
            limits = dict(x_lower=m.x_lower - m.x_goal, x_upper=m.x_upper - m.x_goal)
        if m.n_c:
            cs = m.constraints
            limits["knot_rows"] = [KnotRows("constraints", cs.m, ~cs.hard, np.where(cs.hard, 0.0, cs.weights))]
        acc = m.acceleration
        if acc is not None:
            limits["diff_rows"] = DifferenceRows(acc.spec.name, acc.D, soft=not acc.hard, weight=acc.weight)
            self.diff_bounds = acc.bounds(m.xbar0)  # (lo, hi) about the goal (LTI: every step's)
        self.qp = DenseQP(N=m.N, Q=m.Q, R=m.R, P=m.P, A=m.A0, B=m.B0, u_lower=m.u_lower - m.u_goal,
                          u_upper=m.u_upper - m.u_goal, mode=m.mode, soft=m.soft, rho=m.rho, rho1=m.rho1,
                          max_iter=options.max_iter, primal_tol=options.primal_tol, screen=options.screen, **limits)
        self.lin = None
        self.loaded = None
        self.memory = None
        self.rows_cache = None

    def follow(self, memory: MPCMemory) -> None:
        """Make the solver's state that of the run whose memory is ``memory``:
        nothing to do when this workspace produced it (or an equal one) or is
        fresh and nothing is solved in it; otherwise DAQP's working set is set
        from the memory's multipliers (or emptied)."""
        mine = self.memory
        if mine is memory or (isinstance(mine, MPCMemory) and same_memory(mine, memory)):
            return
        if mine is None and not memory.solved:
            return
        if memory.solved:
            self.qp.warm_start(memory.y)
        else:
            self.qp.reset()
        self.memory = memory


class DenseBackend:
    """The condensed QP of a ``HorizonProblem`` on DAQP (module docstring).

    Args:
        problem: the ``stack.horizon.HorizonProblem`` (mode "lti" or "ltv").
        options: option records; the ``DenseOptions`` among them (default ``DenseOptions()``).

    Raises:
        SolverError: the dense QP cannot be set up at the goal.
    """

    name = "dense"
    rho0 = 0.0  # no step size: the memory's rho stays 0

    def __init__(self, problem, options=()):
        self.problem = problem
        self.options = options_of(options, DenseOptions)
        try:
            self.default_workspace = self.make_workspace()
        except ValueError as exc:
            raise SolverError(f"MPC: the dense QP cannot be set up at the goal x_goal = "
                              f"{problem.x_goal.tolist()}: {exc}") from None
        self.n_con = self.default_workspace.qp.n_rows

    def make_workspace(self) -> DenseWorkspace:
        """A new dense workspace, set up at the goal (a cold start)."""
        return DenseWorkspace(self.problem, self.options)

    def load_dynamics(self, ws, lin) -> None:
        """Keep ``lin``: the dense QP takes its Jacobians with the step's data."""
        ws.lin = lin
        return None

    def row_name(self, i: int) -> str:
        """What row i is in the messages of the state check (the initial-state rows come first)."""
        nx = self.problem.nx
        return f"row {i}: initial state x[{i}]" if i < nx else f"row {i}"

    def solve_step(self, ws, memory, x, lin, xs_ref, us_ref, rejected, rows=None, cost=None) -> StepResult:
        """Load and solve one step on the dense QP (its update time is the condensing time;
        ``cost``: the step's ``stack.task.TaskCost``, or None)."""
        pb = self.problem
        if rejected is not None:
            ws.qp.reset()  # the working set follows the memory: none after a step that was not solved
            return StepResult(status=f"update rejected: {rejected}", ok=False)
        qp, xbar, ubar = ws.qp, lin.xbar, lin.ubar
        d = x - xbar[0]
        if (xs_ref is xbar or np.array_equal(xs_ref, xbar)) and (us_ref is ubar or np.array_equal(us_ref, ubar)):
            rx = ru = None  # the reference is the linearisation: rx = 0, ru = 0
        else:
            rx, ru = xs_ref - xbar, us_ref - ubar
        knot = guess = None
        if rows is not None:  # the rows, and the prediction they were linearised about (screening's guess)
            knot, guess = rows[:2], rows[2] - xbar[1:]
        stage = None
        if cost is not None:  # Q_k = Q + dQ_k, terminal P + dQ_N; linear terms dq + dQ rx (DenseQP's rx is Q_k's)
            lx = cost.dq if rx is None else cost.dq + np.einsum("kij,kj->ki", cost.dQ, rx)
            stage = (pb.Q + cost.dQ[: pb.N], pb.P + cost.dQ[pb.N], np.ascontiguousarray(lx))
        diff = None
        if pb.acceleration is not None:
            diff = ws.diff_bounds if pb.mode == "lti" else pb.acceleration.bounds(xbar)
        if pb.mode == "lti":
            qp.update(d, rx=rx, ru=ru, knot=knot, knot_guess=guess, stage=stage, diff=diff)
        else:
            data = dict(u_lower=pb.u_lower - ubar, u_upper=pb.u_upper - ubar, cs=lin.c, knot=knot,
                        knot_guess=guess, stage=stage, diff=diff)
            if pb.has_limits:
                data.update(x_lower=pb.x_lower - xbar[1:], x_upper=pb.x_upper - xbar[1:])
            new_dynamics = lin is not ws.loaded
            if new_dynamics:  # the Jacobians the QP holds are another linearisation's
                data.update(As=lin.As, Bs=lin.Bs)
            bad = qp.update(d, rx=rx, ru=ru, **data)
            if bad is None and new_dynamics:
                ws.loaded = lin
        sol = qp.solve()
        if not sol.solved:
            qp.reset()
            return StepResult(status=sol.status, ok=False, solve_time=sol.solve_time_s,
                              update_time=sol.condense_time_s, iterations=sol.iterations)
        lay = pb.layout
        parts = [sol.dx.ravel(), sol.du.ravel()] + ([sol.slack.ravel()] if lay.nS else [])
        if lay.nT:
            parts.append(sol.knot_slack[:, lay.c_soft_idx].ravel())
        if lay.nA:
            parts.append(sol.diff_slack.ravel())
        return StepResult(status="solved", ok=True, z=np.concatenate(parts), y=sol.lam, rho=0.0,
                          solve_time=sol.solve_time_s, polish_time=0.0, update_time=sol.condense_time_s,
                          iterations=sol.iterations, objective=sol.objective,
                          active=(int(np.count_nonzero(sol.u_active)), int(np.count_nonzero(sol.x_active))),
                          values=sol.knot_values)


register_backend("dense", DenseBackend)
