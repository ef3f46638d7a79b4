"""iLQR / DDP with control bounds (box-DDP, Tassa, Mansard & Todorov 2014),
with the rules of Crocoddyl's SolverBoxFDDP on a feasible start.

Problem (``stack.problem.Problem``):

    minimise  J = sum_{k<N} l_k(x_k, u_k) + l_N(x_N),   x_{k+1} = f(x_k, u_k),
              u_lower <= u_k <= u_upper.

Each iteration:

1. Linearise f along the current (xs, us) (exact Jacobians fx, fu) and take the
   cost derivatives (Gauss-Newton Hessians): once per accepted iterate,
   reusing the frame positions and gravity torques of the rollout that made it.
2. Backward pass from V_N = l_N: with
       Qx  = lx + fx' Vx,          Qu  = lu + fu' Vx,
       Qxx = lxx + fx' Vxx fx,     Quu = luu + fu' Vxx fu + mu I,
       Qux = lux + fu' Vxx fx      (Vxx regularised by + mu I in all three),
   the feedforward k solves the box QP
       min_k  ½ k' Quu k + Qu' k   s.t.  u_lower - u_k <= k <= u_upper - u_k
   (Crocoddyl's BoxQP: projected Newton, its step taken before the free
   gradient is tested; started as Crocoddyl starts it, see
   ``stack._ilqr_kernels.backward``; skipped where the unconstrained step
   -Quu^-1 Qu lies in the box, as it is then the QP's solution), and the
   feedback K = -Quu_ff^-1 Qux_f on the free controls (0 on the clamped
   ones); then
       Vx  = Qx + K' Qu,    Vxx = Qxx + Qux' K
   (Crocoddyl's value update; symmetrised).  The predicted decrease of a step
   alpha is alpha d1 + ½ alpha² d2 with
       d1 = -sum Qu_f' k,   d2 = -sum k' Quu k  (Qu zeroed on clamped controls).
3. Forward pass: u_k = clip(us_k + alpha k_k + K_k (x_k - xs_k)) for
   alpha = 1, 1/2, ..., 1/512, each trial one loop over the knots (control
   law, dynamics, frame positions, gravity torques: ``rollout_policy`` of the
   model) and one evaluation of the cost of all knots.  Crocoddyl's
   acceptance: the first alpha whose predicted decrease is >= 0 and whose
   real decrease is more than accept_ratio times it (any step when
   |d1| < th_grad); an alpha with a negative prediction is skipped without a
   rollout.
4. Stop when |d1 + ½ d2| < th_stop (the expected decrease of a full step),
   after taking that iteration's step, as Crocoddyl does, if it is also below
   1e-6 J; else when it has been below th_stop on ``stop_count`` (2)
   iterations in a row.  With a cost as small as talos_arm_reach's (J ≈ 8e-5,
   th_stop = 1e-7: about 0.1 % of J per iteration in its slow tail) where
   the first pass below th_stop falls is a matter of rounding; the second
   keeps the end below Crocoddyl's.

Levenberg-Marquardt regularisation mu starts at reg_init and is multiplied by
10 when the backward pass fails (Quu not positive definite) or the step is
short (alpha <= step_inc, or none accepted), divided by 10 after a full step
(alpha > step_dec), within [reg_min, reg_max].

Phases (``history[i]["phase"]``; the iterations of every phase count in
``iterations``; one algorithm, one result):

- "unconstrained": with bounds, the solver first runs the same iterations
  without them (no box QP, trials not clipped) while its iterates stay near
  the box (every |u_i| within ``free_margin`` times the bound's reach).  If
  it converges with every control inside the bounds, that is a solution of
  the bounded problem too (the bounds are inactive there, and the box QP's
  step from it is the same Newton step), and the solve ends.  Otherwise:
- "box": the box-DDP above, started afresh (k = 0, mu = reg_init) from the
  best iterate that was inside the bounds (the initial guess at worst).
- "restart": where Crocoddyl's rules stop without converging (the line
  search fails with mu > reg_max: Crocoddyl's BoxFDDP stops there too, e.g.
  on the swing-up of scripts/swingup.py, planned at 90 % of the torque limit),
  the solve starts again from the initial guess under the classical rules,
  those of Tassa et al. as armstack's iLQR ran them before: the box QP starts
  from the previous step and takes its steps by the Armijo test; the line
  search accepts any decrease where the predicted one is not positive (and a
  tenth of it where it is); the stop test comes before the step (once).  The
  better of the two ends is returned.

Inside, the policy is du = k + K dx (the seed's notation); the result reports
the public convention u = u_ref - K_pub (x - x_ref), i.e. K_pub = -K.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass

import numpy as np

from armstack.models import _jit
from armstack.models._signatures import ILQR_KERNELS
from armstack.models.arm_dynamics import ArmDynamicsEuler
from armstack.models.discrete import DiscreteDynamicsBase
from armstack.stack import _cost_kernels
from armstack.stack import _ilqr_kernels as _kernels
from armstack.stack.cost_packing import split_sum
from armstack.models.checks import expect_shape
from armstack.models.errors import ParameterError, UnknownNameError
from armstack.stack.costs import Derivatives, Knots


@dataclass(frozen=True)
class ILQRResult:
    """Outcome of ``solve``.

    Attributes:
        xs: [N+1, nx] states, us: [N, nu] controls.
        Ks: [N, nu, nx] feedback gains, u = us[k] - Ks[k] (x - xs[k]).
        ks: [N, nu] last feedforward step.
        cost: J(xs, us).
        iterations: iterations run (backward passes that succeeded), every phase.
        converged: stopped on the expected-decrease criterion.
        reason: why it stopped.
        history: per iteration dicts (iteration, phase, cost, expected_decrease,
            stop, step, reg, reg_next, cost_after, qp_knots).
        wall_time_s: solve time (numba compilation excluded).
        reg_next: the regularisation the schedule gives after the last
            iteration (``reg`` times 10 after a failed or short step, a tenth
            after a full one, within [reg_min, reg_max]; the start value when
            no iteration ran): where a continuation of this solve starts
            (``reg_init`` of the next, as receding-horizon solvers warm-start).
    """

    xs: np.ndarray
    us: np.ndarray
    Ks: np.ndarray
    ks: np.ndarray
    cost: float
    iterations: int
    converged: bool
    reason: str
    history: tuple
    wall_time_s: float
    reg_next: float


def box_qp(H, g, lower, upper, x0, *, maxiter: int = 100, th_grad: float = 1e-5, accept: float = 0.1):
    """min ½ x'Hx + g'x  s.t. lower <= x <= upper, by projected Newton
    (Tassa et al. 2014, with the iteration rule of Crocoddyl's BoxQP).

    Each iteration classifies the variables as clamped (at a bound with the
    gradient pushing outwards) or free, takes the Newton step on the free ones
    and backtracks along its projection (alpha = 1, 1/2, ..., 1/512) until the
    decrease is at least ``accept`` times the first-order one (if none does,
    it moves along the step to the first bound).  The step comes first: it
    stops after a step taken where the free variables' gradient was below
    ``th_grad`` (as Crocoddyl's BoxQP), when nothing is free, when the
    previous step was the exact Newton step and the free set is unchanged (the
    optimum), or after ``maxiter`` iterations; so a tiny gradient (costs scaled
    by a small dt) never returns the warm start unchanged.

    Args:
        H: [n, n] symmetric, g: [n], lower/upper: [n] (may be -inf/inf), x0: [n]
        warm start.

    Returns:
        (x [n], free [n] bool, ok) where ok is False if H restricted to the
        free variables is not positive definite.
    """
    f = np.ascontiguousarray
    x, free, ok, _ = _kernels.box_qp(f(H, dtype=float), f(g, dtype=float), f(lower, dtype=float),
                                  f(upper, dtype=float), f(x0, dtype=float), int(maxiter), float(th_grad),
                                  float(accept))
    return x, free, ok


class _Protocol(DiscreteDynamicsBase):
    """A model that has only the ``DiscreteDynamics`` protocol, behind the
    trajectory interface (knot by knot)."""

    def __init__(self, dyn, arm):
        self.dyn, self.arm = dyn, arm
        self.nx, self.nu, self.dt = dyn.nx, dyn.nu, dyn.dt

    def _step(self, x, u):
        return self.dyn.step(x, u)

    def _derivatives_along(self, xs, us):
        return self.dyn.derivatives_along(xs, us)


class _Evaluator:
    """Rollouts, costs and derivatives of one problem on reused data."""

    def __init__(self, problem):
        dyn = problem.dynamics
        if not isinstance(dyn, DiscreteDynamicsBase):
            dyn = _Protocol(dyn, problem.arm)
        self.dyn = dyn
        self._structure = _structure(problem)
        _, N, nx, nu, frames, gravity = self._structure
        self.cur = dyn.trajectory(N, frames, gravity)
        self.trial = dyn.trajectory(N, frames, gravity)
        self.dr = Derivatives.zeros(N, nx, nu)
        self.dT = Derivatives.zeros(1, nx, nu)
        # The semi-implicit Euler arm's Jacobians have a structure the backward pass uses.
        self.sie_dt = float(dyn.dt) if type(dyn) is ArmDynamicsEuler else 0.0
        self.us_ff = np.zeros((N, nu))
        self._target(problem)

    def _target(self, problem) -> None:
        """Evaluate ``problem``'s costs from now on (the problem already targeted: nothing to do)."""
        if problem is getattr(self, "problem", None):
            return
        self.problem = problem
        self.running, self.terminal = problem.running, problem.terminal
        nx, nu, N, frames = problem.nx, problem.nu, problem.N, self.cur.frames
        # The cost sums as arrays for the compiled evaluation: ``packed`` where every term
        # is of the four base types; otherwise the terms the compiled kernels cover
        # (``stack.cost_packing``), the constraint rows filled once for all knots (one
        # constraint set), and the rest; neither (None): the terms evaluate themselves.
        split = (split_sum(self.running, nx, nu, frames, N), split_sum(self.terminal, nx, nu, frames, 1))
        self.packed = (split[0].base, split[1].base) if all(sp.base_only for sp in split) else None
        self.split, self.violation, self.last_rows, self.rows_of = None, -np.inf, None, {}
        if self.packed is None:
            pens = [sp.penalty for sp in split if sp.penalty is not None]
            if len({id(t.constraints) for t in pens}) <= 1 and not split[1].trajectory:
                self.split = split
                self.penalty = pens[0] if pens else None
                self.no_rows = (np.zeros((N + 1, 0)), np.zeros((N + 1, 0, nx)))

    def retarget(self, problem) -> bool:
        """Take ``problem`` if it has this one's structure (dynamics, horizon,
        sizes, tracked frames, gravity); False (and nothing changed) otherwise."""
        if _structure(problem) != self._structure:
            return False
        self._target(problem)
        return True

    def rollout(self, us_ff, xs_ref, Ks, lower, upper, out) -> float:
        """Roll the policy out into ``out``; its cost (inf if not finite)."""
        self.violation = np.inf  # until a finite rollout's rows say otherwise
        if not self.dyn.rollout_policy(self.problem.x0, us_ff, xs_ref, Ks, lower, upper, out):
            return np.inf
        self.violation = -np.inf
        if self.packed is not None:
            N, (pr, pT) = out.N, self.packed
            J = (_kernels.cost_sum(out.xs, out.us, out.p, out.g, 0, N, *pr)
                 + _kernels.cost_sum(out.xs, out.us, out.p, out.g, N, N + 1, *pT))
        elif self.split is not None:
            J = self._split_cost(out)
            self.violation = self.hard_max(out)
        else:
            J = float(self.running.values_at(Knots.from_trajectory(out, False)).sum()
                      + self.terminal.values_at(Knots.from_trajectory(out, True)).sum())
        return J if np.isfinite(J) else np.inf

    def linearize(self, traj):
        """Dynamics and cost derivatives along ``traj`` (into self.dr, self.dT)."""
        self.dyn.linearize(traj)
        dr, dT = self.dr, self.dT
        if self.packed is not None:
            N, (pr, pT) = traj.N, self.packed
            args = (traj.xs, traj.us, traj.p, traj.J, traj.g, traj.dg)
            _kernels.cost_derivatives(*args, 0, N, *pr, dr.lx, dr.lu, dr.lxx, dr.luu, dr.lux)
            _kernels.cost_derivatives(*args, N, N + 1, *pT, dT.lx, dT.lu, dT.lxx, dT.luu, dT.lux)
            return
        if self.split is not None:
            self._split_derivatives(traj)
            return
        for d in (dr, dT):
            d.lx.fill(0.0)
            d.lu.fill(0.0)
            d.lxx.fill(0.0)
            d.luu.fill(0.0)
            d.lux.fill(0.0)
        self.running.add_derivatives_at(dr, Knots.from_trajectory(traj, False))
        self.terminal.add_derivatives_at(dT, Knots.from_trajectory(traj, True))

    def hard_max(self, traj) -> float:
        """The worst hard constraint row (``ConstraintPenalty``'s set, and the trajectory terms'
        ``worst_hard``) of the last rollout, into ``traj`` (-inf without; the rows ``_split_cost`` filled)."""
        worst = max([t.worst_hard(traj) for t in self.split[0].trajectory if hasattr(t, "worst_hard")],
                    default=-np.inf)
        if self.penalty is None or self.last_rows is None:
            return worst
        g = self.last_rows
        hard = getattr(self.penalty.constraints, "hard", None)
        g = g if hard is None else g[:, hard]
        return max(worst, float(g.max(initial=-np.inf))) if np.all(np.isfinite(g)) else np.inf

    def current_rows(self):
        """(xs [N+1, nx], g [N+1, m]) of the current iterate's last rollout: the constraint rows
        its cost read (None when the cost has no ``ConstraintPenalty`` or it has not run)."""
        g = self.rows_of.get(id(self.cur)) if self.split is not None else None
        return None if g is None else (self.cur.xs, g)

    def _rows(self, traj, jacobians: bool):
        if self.penalty is None:
            return self.no_rows
        g, G = self.penalty.rows_along(traj, jacobians)
        if not jacobians:
            self.last_rows = self.rows_of[id(traj)] = g
        return g, (G if jacobians else self.no_rows[1])

    def _split_cost(self, out) -> float:
        """The cost of ``out`` from the parts of ``split_sum``: two compiled sums per part, then the rest."""
        N, (sr, sT) = out.N, self.split
        rows, _ = self._rows(out, False)
        J = (_kernels.cost_sum(out.xs, out.us, out.p, out.g, 0, N, *sr.base)
             + _kernels.cost_sum(out.xs, out.us, out.p, out.g, N, N + 1, *sT.base)
             + _cost_kernels.extra_sum(out.xs, out.us, out.p, rows, 0, N, *sr.extra)
             + _cost_kernels.extra_sum(out.xs, out.us, out.p, rows, N, N + 1, *sT.extra))
        if sr.rest.terms:
            J += float(sr.rest.values_at(Knots.from_trajectory(out, False)).sum())
        if sT.rest.terms:
            J += float(sT.rest.values_at(Knots.from_trajectory(out, True)).sum())
        for t in sr.trajectory:
            J += sr.extra.scale * t.trajectory_value(out)
        return J

    def _split_derivatives(self, traj) -> None:
        N, (sr, sT), dr, dT = traj.N, self.split, self.dr, self.dT
        rows, G = self._rows(traj, True)
        args = (traj.xs, traj.us, traj.p, traj.J, traj.g, traj.dg)
        _kernels.cost_derivatives(*args, 0, N, *sr.base, dr.lx, dr.lu, dr.lxx, dr.luu, dr.lux)
        _kernels.cost_derivatives(*args, N, N + 1, *sT.base, dT.lx, dT.lu, dT.lxx, dT.luu, dT.lux)
        for (k0, k1, sp, d) in ((0, N, sr, dr), (N, N + 1, sT, dT)):
            _cost_kernels.extra_derivatives(traj.xs, traj.us, traj.p, traj.J, rows, G, k0, k1, *sp.extra, d.lx, d.lu,
                                            d.lxx, d.luu)
        if sr.rest.terms:
            sr.rest.add_derivatives_at(dr, Knots.from_trajectory(traj, False))
        if sT.rest.terms:
            sT.rest.add_derivatives_at(dT, Knots.from_trajectory(traj, True))
        for t in sr.trajectory:
            t.add_trajectory_derivatives(dr, traj, sr.extra.scale)

    def swap(self):
        self.cur, self.trial = self.trial, self.cur


def _structure(problem) -> tuple:
    frames = tuple(dict.fromkeys(problem.running.frames + problem.terminal.frames))
    return (id(problem.dynamics), problem.N, problem.nx, problem.nu, frames,
            bool(problem.running.gravity or problem.terminal.gravity))


def make_workspace(problem) -> _Evaluator:
    """Scratch space for ``solve(..., workspace=)``: the rollout trajectories
    and cost derivatives of problems with ``problem``'s structure (dynamics,
    horizon, tracked frames), made once and reused by a receding-horizon
    loop.  It carries nothing from one solve to the next: every solve
    overwrites it, so results do not depend on it."""
    return _Evaluator(problem)


def solve(
    problem,
    us_init=None,
    *,
    maxiter: int | None = None,
    th_stop: float | None = None,
    reg_init: float | None = None,
    reg_min: float = 1e-9,
    reg_max: float = 1e9,
    alphas=tuple(2.0 ** -np.arange(10)),
    accept_ratio: float = 0.1,
    step_dec: float = 0.5,
    step_inc: float = 0.01,
    th_grad: float = 1e-12,
    unconstrained_first: bool = True,
    free_margin: float = 2.0,
    qp_th_grad: float = 1e-5,
    stop_count: int = 2,
    violation_cap: float | None = None,
    callback=None,
    workspace=None,
) -> ILQRResult:
    """Solve ``problem`` by box-constrained iLQR from ``us_init``.

    Defaults for maxiter, th_stop and reg_init come from ``problem.settings``
    (then 100, 1e-7, 1e-9).  ``unconstrained_first`` and ``free_margin``: see
    the module docstring; ``th_grad``: a step is taken whatever its cost when
    |d1| is below it; ``qp_th_grad`` is the box QP's gradient tolerance (both
    Crocoddyl's defaults); ``stop_count``: how many iterations in a row must
    meet th_stop where it is not below 1e-6 of the cost.  ``violation_cap``: with a
    ``ConstraintPenalty`` among the costs (compiled: ``stack.cost_packing``), a step is
    accepted only if the worst hard row g of its rollout is <= max(violation_cap, the
    current iterate's) (m or rad/s; a filter on the line search, as constrained DDP's:
    a single Gauss-Newton step sees no curvature of the rows inside their bounds and
    can push them far past); None: no such test.  ``callback(iteration, record)`` is called after
    every iteration (e.g. a progress bar).  ``workspace``: a ``make_workspace``
    scratch space to reuse (one of another structure is not used).  Never raises for a numerical
    failure: the result says ``converged=False`` with the reason.
    """
    _jit.warm(ILQR_KERNELS)  # loads (or, once into a cold cache, compiles) its kernels: not solve time
    t0 = time.perf_counter()
    compiled0 = _jit.compile_seconds()
    s = problem.settings
    maxiter = int(s.get("maxiter", 100) if maxiter is None else maxiter)
    th_stop = float(s.get("th_stop", 1e-7) if th_stop is None else th_stop)
    reg0 = float(s.get("reg_init", 1e-9) if reg_init is None else reg_init)
    reg0 = min(max(reg0, reg_min), reg_max)
    reg = reg0
    N, nx, nu = problem.N, problem.nx, problem.nu
    us = problem.us_init if us_init is None else expect_shape(us_init, (N, nu), "us_init")
    lo = np.array(problem.u_lower, dtype=float)  # writable copies: one kernel signature
    hi = np.array(problem.u_upper, dtype=float)
    us = np.clip(np.asarray(us, dtype=float), lo, hi)
    bounded = bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))
    ev = workspace if workspace is not None and workspace.retarget(problem) else _Evaluator(problem)
    ks, Ks = np.zeros((N, nu)), np.zeros((N, nu, nx))
    ks_new, Ks_new = np.zeros((N, nu)), np.zeros((N, nu, nx))
    J = ev.rollout(us, ev.trial.xs, Ks, lo, hi, ev.cur)
    viol = ev.violation
    history = []

    def result(converged, reason, it):
        wall = time.perf_counter() - t0 - (_jit.compile_seconds() - compiled0)
        return ILQRResult(
            xs=ev.cur.xs.copy(), us=ev.cur.us.copy(), Ks=-Ks, ks=ks.copy(), cost=float(J), iterations=it,
            converged=converged, reason=reason, history=tuple(history), wall_time_s=wall,
            reg_next=history[-1]["reg_next"] if history else reg0,
        )

    if not np.isfinite(J):
        return result(False, "initial rollout has a non-finite cost", 0)
    phase = "unconstrained" if (bounded and unconstrained_first) else "box"
    no_bounds = np.full(nu, np.inf)
    no_lower = -no_bounds
    us0 = ev.cur.us.copy()
    # The best iterate inside the bounds so far: where the box phase starts.
    best_us, best_J = us0.copy(), J
    reach = np.maximum(np.abs(lo), np.abs(hi))
    first = None  # the box phase's end, kept when the restart does no better
    converged, reason, it = False, f"reached maxiter = {maxiter}", 0
    small = 0  # consecutive iterations with an expected decrease below th_stop
    while it < maxiter:
        it += 1
        if not ev.cur.linearized:
            ev.linearize(ev.cur)
        dr, dT = ev.dr, ev.dT
        # The restart runs the classical rules (see the module docstring).
        classical = phase == "restart"
        while True:
            ok, d1, d2, n_qp = _kernels.backward(
                ev.cur.fxs, ev.cur.fus, dr.lx, dr.lu, dr.lxx, dr.luu, dr.lux, dT.lx[0], dT.lxx[0], ev.cur.us,
                lo, hi, ks, reg, bounded and phase != "unconstrained", True, 100, qp_th_grad, 0.1, ks_new, Ks_new,
                classical, ev.sie_dt, _kernels.NO_ROWS)
            if ok:
                break
            reg *= 10.0
            if reg > reg_max:
                it -= 1
                reason = f"backward pass failed (Quu not positive definite) with regularisation > {reg_max:g}"
                return result(False, reason, it) if first is None else first
        ks, ks_new, Ks, Ks_new = ks_new, ks, Ks_new, Ks
        stop = abs(d1 + 0.5 * d2)
        record = {"iteration": it, "phase": phase, "cost": J, "expected_decrease": d1 + 0.5 * d2, "stop": stop,
                  "reg": reg, "qp_knots": n_qp}
        if classical and stop < th_stop:  # the classical rules test before stepping
            record["step"] = 0.0
            record["reg_next"] = min(reg * 10.0, reg_max)
            history.append(record)
            converged, reason = True, f"expected decrease {stop:.3g} < th_stop {th_stop:g} (restart)"
            break
        step_lo, step_hi = (no_lower, no_bounds) if phase == "unconstrained" else (lo, hi)
        accepted = False
        for alpha in alphas:
            expected = alpha * d1 + 0.5 * alpha**2 * d2
            if expected < 0.0 and not classical:
                continue  # never taken under Crocoddyl's rule: not rolled out
            np.multiply(ks, alpha, out=ev.us_ff)
            ev.us_ff += ev.cur.us
            J_new = ev.rollout(ev.us_ff, ev.cur.xs, Ks, step_lo, step_hi, ev.trial)
            if classical:
                accepted = J_new < J and J - J_new > accept_ratio * max(expected, 0.0)
            else:
                accepted = bool(np.isfinite(J_new)) and (abs(d1) < th_grad or J - J_new > accept_ratio * expected)
            if accepted and violation_cap is not None and ev.violation > max(violation_cap, viol):
                accepted = False
            if accepted:
                break
        record["step"] = float(alpha) if accepted else 0.0
        if accepted:
            ev.swap()
            J, viol = J_new, ev.violation
            record["cost_after"] = J
            if alpha > step_dec:
                reg = max(reg / 10.0, reg_min)
            if alpha <= step_inc:
                reg = min(reg * 10.0, reg_max)
        else:
            reg *= 10.0
        record["reg_next"] = min(reg, reg_max)
        history.append(record)
        if callback is not None:
            callback(it, record)
        small = small + 1 if stop < th_stop else 0
        # One pass below th_stop suffices where that is also tiny against the
        # cost; where th_stop is coarse against it, stop_count in a row.
        done = small >= stop_count or (small >= 1 and stop < 1e-6 * abs(J))
        if phase == "unconstrained":
            inside, worst = _kernels.box_margin(ev.cur.us, lo, hi, reach)
            if inside and J < best_J:
                best_us[...], best_J = ev.cur.us, J
            if done and inside:
                converged, reason = True, f"expected decrease {stop:.3g} < th_stop {th_stop:g} (bounds inactive)"
                break
            far = worst > free_margin
            if (stop < th_stop and not inside) or far or (not accepted and reg > reg_max):
                # The box phase starts afresh from the best iterate inside the bounds.
                phase, reg, small = "box", reg0, 0
                ks.fill(0.0)
                Ks.fill(0.0)
                J = ev.rollout(best_us, ev.trial.xs, Ks, lo, hi, ev.cur)
                viol = ev.violation
            continue
        if done:
            converged, reason = True, f"expected decrease {stop:.3g} < th_stop {th_stop:g}"
            break
        if not accepted and reg > reg_max:
            reason = f"line search failed with regularisation > {reg_max:g}"
            if phase == "box" and bounded:
                # Crocoddyl's rules are stuck: start again from the initial guess
                # with the classical ones; the better end is returned.
                first = result(False, reason + " (box phase; the restart did no better)", it)
                phase, reg, small = "restart", reg0, 0
                ks.fill(0.0)
                Ks.fill(0.0)
                J = ev.rollout(us0, ev.trial.xs, Ks, lo, hi, ev.cur)
                viol = ev.violation
                continue
            break
    if first is not None and not converged and first.cost <= J:
        return first
    return result(converged, reason, it)


#: The keyword options of ``solve``.
SOLVE_OPTIONS = tuple(name for name, p in inspect.signature(solve).parameters.items()
                      if p.kind is inspect.Parameter.KEYWORD_ONLY)


def checked_options(options, own: dict, name: str) -> dict:
    """``options`` as a dict of ``SOLVE_OPTIONS`` keys: unknown keys are refused listing the
    valid ones, and a caller's own keys (``own``: key -> where it is set) saying where.

    Raises:
        ParameterError: not a dict, or one of ``own``.  UnknownNameError: another key.
    """
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ParameterError(f"{name}: expected a dict of stack.ilqr.solve keywords, got {options!r}")
    valid = [k for k in SOLVE_OPTIONS if k not in own]
    for key in options:
        if key in own:
            raise ParameterError(f"{name}: {key!r} = {options[key]!r} cannot be set here: {own[key]}")
        if key not in valid:
            raise UnknownNameError(f"{name}: unknown key {key!r}; expected one of " + ", ".join(repr(k) for k in valid))
    return dict(options)
