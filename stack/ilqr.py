"""iLQR / DDP with control bounds (box-DDP, Tassa, Mansard & Todorov 2014).

Problem (``stack.problem.Problem``):

    minimise  J = sum_{k<N} l_k(x_k, u_k) + l_N(x_N),   x_{k+1} = f(x_k, u_k),
              u_lower <= u_k <= u_upper.

Each iteration:

1. Linearise f along the current (xs, us) (exact Jacobians fx, fu) and take the
   cost derivatives (Gauss-Newton Hessians).
2. Backward pass from V_N = l_N: with
       Qx  = lx + fx' Vx,          Qu  = lu + fu' Vx,
       Qxx = lxx + fx' Vxx fx,     Quu = luu + fu' Vxx fu + mu I,
       Qux = lux + fu' Vxx fx      (Vxx regularised by + mu I in all three),
   the feedforward k solves the box QP
       min_k  ½ k' Quu k + Qu' k   s.t.  u_lower - u_k <= k <= u_upper - u_k
   (projected Newton, warm-started from the previous k), and the feedback
   K = -Quu_ff^-1 Qux_f on the free controls (0 on the clamped ones); then
       Vx  = Qx + K' Qu,
       Vxx = Qxx + K' Quu K + K' Qux + Qux' K
   (Crocoddyl's value update: the gradient of the clamped controls' feedforward
   is not propagated).
3. Forward pass: u_k = clip(us_k + alpha k_k + K_k (x_k - xs_k)) for
   alpha = 1, 1/2, ..., 1/512; accept the first step that lowers the cost by
   at least 0.1 of the expected decrease alpha d1 + ½ alpha² d2 (by anything,
   where that is negative, as clamping can make it), with
       d1 = -sum Qu_f' k,   d2 = -sum k' Quu k  (Qu zeroed on clamped controls).
4. Stop when |d1 + ½ d2| < th_stop (the expected decrease of a full step).

Levenberg-Marquardt regularisation mu starts at reg_init and is multiplied by
10 when the backward pass fails (Quu not positive definite) or the step is
short, divided by 10 after a long step, within [reg_min, reg_max].

Inside, the policy is du = k + K dx (the seed's notation); the result reports
the public convention u = u_ref - K_pub (x - x_ref), i.e. K_pub = -K.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from armstack.stack import _ilqr_kernels as _kernels
from armstack.stack._checks import expect_shape


@dataclass(frozen=True)
class ILQRResult:
    """Outcome of ``solve``.

    Attributes:
        xs: [N+1, nx] states, us: [N, nu] controls.
        Ks: [N, nu, nx] feedback gains, u = us[k] - Ks[k] (x - xs[k]).
        ks: [N, nu] last feedforward step.
        cost: J(xs, us).
        iterations: accepted and rejected iterations run.
        converged: stopped on the expected-decrease criterion.
        reason: why it stopped.
        history: per iteration dicts (cost, expected_decrease, step, reg, ...).
        wall_time_s: solve time.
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


def box_qp(H, g, lower, upper, x0, *, maxiter: int = 100, th_grad: float = 1e-5, accept: float = 0.1):
    """min ½ x'Hx + g'x  s.t. lower <= x <= upper, by projected Newton
    (Tassa et al. 2014, with the iteration limits of Crocoddyl's BoxQP).

    Each iteration classifies the variables as clamped (at a bound with the
    gradient pushing outwards) or free, takes the Newton step on the free ones
    and backtracks along its projection (alpha = 1, 1/2, ..., 1/512) until the
    decrease is at least ``accept`` times the first-order one.  The step comes
    first: it stops after a step taken where the free variables' gradient was
    below ``th_grad`` (as Crocoddyl's BoxQP), when nothing is free, when no
    step is accepted, or after ``maxiter`` iterations; so a tiny gradient
    (costs scaled by a small dt) never returns the warm start unchanged.

    Args:
        H: [n, n] symmetric, g: [n], lower/upper: [n] (may be -inf/inf), x0: [n]
        warm start.

    Returns:
        (x [n], free [n] bool, ok) where ok is False if H restricted to the
        free variables is not positive definite.
    """
    f = np.ascontiguousarray
    x, free, _, _, ok = _kernels.box_qp(f(H, dtype=float), f(g, dtype=float), f(lower, dtype=float),
                                        f(upper, dtype=float), f(x0, dtype=float), maxiter, th_grad, accept)
    return x, free, ok


def _backward(problem, fxs, fus, dr, dT, us, ks_prev, reg):
    """One backward pass (compiled, ``stack._ilqr_kernels.backward``);
    returns (ok, ks, Ks, d1, d2)."""
    lo, hi = np.asarray(problem.u_lower, float), np.asarray(problem.u_upper, float)
    bounded = bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))
    return _kernels.backward(fxs, fus, dr.lx, dr.lu, dr.lxx, dr.luu, dr.lux, dT.lx[0], dT.lxx[0],
                             np.ascontiguousarray(us), lo, hi, ks_prev, float(reg), bounded)


def _forward(problem, xs, us, ks, Ks, alpha):
    """Roll out u_k = clip(us_k + alpha k_k + K_k (x_k - xs_k)); (None, None) if
    the state becomes non-finite."""
    step = problem.dynamics.step
    lo, hi = problem.u_lower, problem.u_upper
    xs_new = np.empty_like(xs)
    us_new = np.empty_like(us)
    xs_new[0] = xs[0]
    u_ff = us + alpha * ks
    x = xs[0]
    for k in range(problem.N):
        u = np.minimum(np.maximum(u_ff[k] + Ks[k] @ (x - xs[k]), lo), hi)
        us_new[k] = u
        try:
            x = step(x, u)
        except ValueError:  # a non-finite state or control, named by the model
            return None, None
        xs_new[k + 1] = x
    if not np.all(np.isfinite(xs_new)):
        return None, None
    return xs_new, us_new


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
    callback=None,
) -> ILQRResult:
    """Solve ``problem`` by box-constrained iLQR from ``us_init``.

    Defaults for maxiter, th_stop and reg_init come from ``problem.settings``
    (then 100, 1e-7, 1e-9).  ``callback(iteration, record)`` is called after
    every iteration (e.g. a progress bar).  Never raises for a numerical
    failure: the result says ``converged=False`` with the reason.
    """
    t0 = time.perf_counter()
    s = problem.settings
    maxiter = int(s.get("maxiter", 100) if maxiter is None else maxiter)
    th_stop = float(s.get("th_stop", 1e-7) if th_stop is None else th_stop)
    reg = float(s.get("reg_init", 1e-9) if reg_init is None else reg_init)
    reg = min(max(reg, reg_min), reg_max)
    N, nx, nu = problem.N, problem.nx, problem.nu
    us = problem.us_init if us_init is None else expect_shape(us_init, (N, nu), "us_init")
    us = np.clip(np.asarray(us, dtype=float), problem.u_lower, problem.u_upper)
    dyn = problem.dynamics
    xs = dyn.rollout(problem.x0, us)
    J = problem.cost(xs, us)
    history = []
    ks, Ks = np.zeros((N, nu)), np.zeros((N, nu, nx))
    converged, reason, it = False, f"reached maxiter = {maxiter}", 0
    if not np.isfinite(J):
        return ILQRResult(xs, us, -Ks, ks, J, 0, False, "initial rollout has a non-finite cost", (), 0.0)
    for it in range(1, maxiter + 1):
        fxs, fus = dyn.derivatives_along(xs, us)
        dr = problem.running.derivatives(xs[:N], us, nx, nu)
        dT = problem.terminal.derivatives(xs[N:], None, nx, nu)
        while True:
            ok, ks_new, Ks_new, d1, d2 = _backward(problem, fxs, fus, dr, dT, us, ks, reg)
            if ok:
                break
            reg *= 10.0
            if reg > reg_max:
                reason = f"backward pass failed (Quu not positive definite) with regularisation > {reg_max:g}"
                return _result(xs, us, Ks, ks, J, it, False, reason, history, t0)
        ks, Ks = ks_new, Ks_new
        stop = abs(d1 + 0.5 * d2)
        record = {"iteration": it, "cost": J, "expected_decrease": d1 + 0.5 * d2, "stop": stop, "reg": reg}
        if stop < th_stop:
            record["step"] = 0.0
            history.append(record)
            converged, reason = True, f"expected decrease {stop:.3g} < th_stop {th_stop:g}"
            break
        accepted = False
        for alpha in alphas:
            xs_new, us_new = _forward(problem, xs, us, ks, Ks, alpha)
            if xs_new is None:
                continue
            J_new = problem.cost(xs_new, us_new)
            expected = alpha * d1 + 0.5 * alpha**2 * d2
            # Accept a real decrease of at least accept_ratio of the predicted
            # one; where the model predicts none (clamped controls can make
            # the expected decrease of a long step negative), any decrease.
            if np.isfinite(J_new) and J - J_new > accept_ratio * max(expected, 0.0) and J_new < J:
                accepted = True
                break
        record["step"] = float(alpha) if accepted else 0.0
        if accepted:
            xs, us, J = xs_new, us_new, J_new
            record["cost_after"] = J
            if alpha > step_dec:
                reg = max(reg / 10.0, reg_min)
            if alpha <= step_inc:
                reg = min(reg * 10.0, reg_max)
        else:
            reg *= 10.0
            if reg > reg_max:
                history.append(record)
                reason = f"line search failed with regularisation > {reg_max:g}"
                break
        history.append(record)
        if callback is not None:
            callback(it, record)
    return _result(xs, us, Ks, ks, J, it, converged, reason, history, t0)


def _result(xs, us, Ks, ks, J, it, converged, reason, history, t0):
    return ILQRResult(
        xs=xs, us=us, Ks=-Ks, ks=ks, cost=float(J), iterations=it, converged=converged, reason=reason,
        history=tuple(history), wall_time_s=time.perf_counter() - t0,
    )
