"""Compiled (numba) kernels of ``stack.ilqr``: the backward pass, the box QP
and the cost sums over all knots.

The backward pass is the recursion documented in ``stack.ilqr``, knot by knot
the Riccati recursion of ``models._numerics`` (its Q-function, gains and value
update), with the box QP between the gains and the value update.  It runs
without allocating per knot: the scratch arrays are allocated once per call
and the results written into the caller's ``ks`` and ``Ks``.  Where the
unconstrained step -Quu^-1 Qu already lies inside the box it is the box QP's
solution (the QP is convex), and the QP is skipped.

The box QP is the projected Newton method of Tassa, Mansard & Todorov (2014)
with the iteration rule of Crocoddyl's ``BoxQP`` (src/core/solvers/box-qp.cpp):
the Newton step on the free variables is taken before any convergence test.
"""

from __future__ import annotations

import math

import numpy as np

from armstack.models._jit import kernel
from armstack.models._numerics import (cholesky, cholesky_solve, q_terms, q_terms_sie, regularise, riccati_gains,
                                       riccati_value)


# ``backward``'s Ss when the pass keeps no value Hessians.
NO_ROWS = np.empty((0, 0, 0))


@kernel
def _box_qp(H, g, lower, upper, x, free, idx, L, grad, step, xn, maxiter, th_grad, accept, armijo=False):
    """min ½ x'Hx + g'x on lower <= x <= upper by projected Newton, in place:
    Crocoddyl's ``BoxQP::solve`` (src/core/solvers/box-qp.cpp) step by step.

    x [n]: warm start in, solution out.  On return free [n] is the free set
    of the last iteration, idx[:nf] its indices and L[:nf, :nf] the Cholesky
    factor of H on it (the feedback gains use both).  grad, step, xn [n] are
    scratch.

    Each iteration: the gradient g + Hx; the clamped variables (at a bound,
    the gradient pushing outwards) and the free ones; the Newton step on the
    free ones, dx_f = -H_ff^-1 q_f with q_f their gradient; backtracking along
    its projection, alpha = 1, 1/2, ..., 1/512, accepting the first point with
    f(x) - f(x_new) > accept · ĝ'(x - x_new), ĝ the gradient with its free
    entries replaced by -q_f (Crocoddyl's test: a projected step is kept
    unless it raises the cost by more than ``accept`` of its first-order
    decrease); then, the step taken, it returns if ||q_f||_inf <= th_grad.
    With ``armijo`` (the classical rule) ĝ is the gradient itself, so a step
    must lower the cost by ``accept`` of its first-order decrease, and the
    QP returns when no step is accepted.

    Returns:
        (ok, nf, iterations): ok is False if H on the free set is not positive
        definite.
    """
    n = g.shape[0]
    for i in range(n):
        x[i] = max(min(x[i], upper[i]), lower[i])
    nf = 0
    for it in range(maxiter):
        for i in range(n):
            s = g[i]
            for j in range(n):
                s += H[i, j] * x[j]
            grad[i] = s
        nf = 0
        for i in range(n):
            free[i] = not ((x[i] == lower[i] and grad[i] > 0.0) or (x[i] == upper[i] and grad[i] < 0.0))
            if free[i]:
                idx[nf] = i
                nf += 1
        if not cholesky(H, idx, nf, L):
            return False, nf, it + 1
        qmax = 0.0
        for a in range(nf):
            i = idx[a]
            s = g[i]
            for j in range(n):
                s += H[i, j] * x[j]
            xn[a] = -s
            qmax = max(qmax, abs(s))
        cholesky_solve(L, nf, xn)
        for i in range(n):
            step[i] = 0.0
        for a in range(nf):
            step[idx[a]] = xn[a]
            if not armijo:
                grad[idx[a]] = -grad[idx[a]]
        fold = 0.0
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += H[i, j] * x[j]
            fold += 0.5 * x[i] * s + g[i] * x[i]
        alpha = 1.0
        accepted = False
        for _ in range(10):
            for i in range(n):
                xn[i] = max(min(x[i] + alpha * step[i], upper[i]), lower[i])
            fnew = 0.0
            gd = 0.0
            for i in range(n):
                s = 0.0
                for j in range(n):
                    s += H[i, j] * xn[j]
                fnew += 0.5 * xn[i] * s + g[i] * xn[i]
                gd += grad[i] * (x[i] - xn[i])
            if fold - fnew > accept * gd:
                for i in range(n):
                    x[i] = xn[i]
                accepted = True
                break
            alpha *= 0.5
        if qmax <= th_grad or (armijo and not accepted):
            return True, nf, it + 1
    return True, nf, maxiter


@kernel
def box_qp(H, g, lower, upper, x0, maxiter, th_grad, accept):
    """Allocating wrapper of ``_box_qp``: returns (x, free, ok, iterations)."""
    n = g.shape[0]
    x = x0.copy()
    free = np.zeros(n, dtype=np.bool_)
    idx = np.zeros(n, dtype=np.int64)
    L = np.zeros((n, n))
    grad, step, xn = np.empty(n), np.empty(n), np.empty(n)
    ok, nf, it = _box_qp(H, g, lower, upper, x, free, idx, L, grad, step, xn, maxiter, th_grad, accept)
    return x, free, ok, it


@kernel
def backward(fxs, fus, lx, lu, lxx, luu, lux, Vx_N, Vxx_N, us, lower, upper, ks_prev, reg, bounded, shortcut,
             qp_maxiter, qp_th_grad, qp_accept, ks, Ks, classical, sie_dt, Ss):
    """One backward pass; writes ks [N, nu], Ks [N, nu, nx] (du = k + K dx) and,
    if Ss has rows (pass ``NO_ROWS`` for none), the value Hessians Ss [N+1, nx, nx].

    Vxx is regularised by + reg I (terminal value included) and so is Quu.
    With ``bounded`` the feedforward solves the box QP (skipped, with
    ``shortcut``, where the unconstrained step lies inside the box: it is then
    the QP's solution); clamped controls get no feedback and their Qu is left
    out of d1.  The QP starts from -ks_prev[k], clipped into the box: the
    warm start of Crocoddyl's BoxFDDP, which passes its stored feedforward
    (k = -du in its convention u = u_ref - k) as the QP's initial point.  That
    start lies on the far side of the previous step, so controls the previous
    step pushed onto a bound begin the QP free; started at +ks_prev instead,
    the solver stalls in poorer minima on pendulum_swingup and
    talos_arm_reach (measured).  With ``classical`` (the rules armstack's
    iLQR used before, after Tassa et al.): the QP starts from +ks_prev and
    accepts its steps by the Armijo test.

    With sie_dt > 0 the Jacobians are those of the semi-implicit Euler step
    of an arm with time step sie_dt (``models.ArmDynamics``), whose structure
    halves the products; 0 for any other model.

    Returns:
        (ok, d1, d2, n_qp): ok False if some Quu (or its free block) is not
        positive definite or a gain is not finite; d1 = -sum Qu_f'k (clamped
        controls left out), d2 = -sum k'Quu k; n_qp the number of knots where
        the QP ran.
    """
    N, nx, nu = fus.shape[0], fus.shape[1], fus.shape[2]
    Vx = Vx_N.copy()
    Vxx = Vxx_N.copy()
    for i in range(nx):
        Vxx[i, i] += reg
    if Ss.shape[0] > 0:
        Ss[N] = Vxx
    VF = np.empty((nx, nx))
    VFu = np.empty((nx, nu))
    nh = nx // 2
    W = np.empty((nx, nh))
    Z = np.empty((nh, nh))
    z = np.empty(nh)
    ZM = np.empty((nh, nx))
    W1M = np.empty((nh, nx))
    T = np.empty((nh, nx))
    ZC = np.empty((nh, nu))
    sie = sie_dt > 0.0
    Qx = np.empty(nx)
    Qu = np.empty(nu)
    Qxx = np.empty((nx, nx))
    Quu = np.empty((nu, nu))
    Qux = np.empty((nu, nx))
    L = np.zeros((nu, nu))
    idx = np.arange(nu)
    free = np.ones(nu, dtype=np.bool_)
    kk = np.empty(nu)
    lo = np.empty(nu)
    hi = np.empty(nu)
    grad, step, xn = np.empty(nu), np.empty(nu), np.empty(nu)
    X = np.empty((nu, nx))
    d1 = 0.0
    d2 = 0.0
    n_qp = 0
    for k in range(N - 1, -1, -1):
        if sie:
            q_terms_sie(fxs, fus, k, sie_dt, Vx, Vxx, lx, lu, lxx, luu, lux, W, Z, z, ZM, W1M, T, ZC, Qx, Qu, Qxx, Quu,
                        Qux)
        else:
            q_terms(fxs, fus, k, Vx, Vxx, lx, lu, lxx, luu, lux, VF, VFu, Qx, Qu, Qxx, Quu, Qux)
        regularise(Quu, reg)
        # Gains: the unconstrained step first; the box QP where it leaves the box.
        nf = nu
        for i in range(nu):
            idx[i] = i
            free[i] = True
        if not cholesky(Quu, idx, nu, L):
            return False, 0.0, 0.0, n_qp
        for i in range(nu):
            kk[i] = -Qu[i]
        cholesky_solve(L, nu, kk)
        use_qp = False
        if bounded:
            for i in range(nu):
                lo[i] = lower[i] - us[k, i]
                hi[i] = upper[i] - us[k, i]
                if not shortcut or kk[i] < lo[i] or kk[i] > hi[i]:
                    use_qp = True
        if use_qp:
            n_qp += 1
            for i in range(nu):
                kk[i] = ks_prev[k, i] if classical else -ks_prev[k, i]
            ok, nf, _ = _box_qp(Quu, Qu, lo, hi, kk, free, idx, L, grad, step, xn, qp_maxiter, qp_th_grad, qp_accept,
                                classical)
            if not ok:
                return False, 0.0, 0.0, n_qp
        K = Ks[k]
        riccati_gains(Qux, L, idx, nf, K, X)
        for i in range(nu):
            ks[k, i] = kk[i]
            if not math.isfinite(kk[i]):
                return False, 0.0, 0.0, n_qp
        # The expected decrease, then the value (Crocoddyl's update, ``riccati_value``).
        for i in range(nu):
            if free[i] or not use_qp:
                d1 -= Qu[i] * kk[i]
            s = 0.0
            for j in range(nu):
                s += Quu[i, j] * kk[j]
            d2 -= kk[i] * s
        riccati_value(Qx, Qu, Qxx, Qux, K, reg, Vx, Vxx, VF)
        if Ss.shape[0] > 0:
            Ss[k] = Vxx
        for i in range(nx):
            if not math.isfinite(Vx[i]):
                return False, 0.0, 0.0, n_qp
            for a in range(nu):
                if not math.isfinite(K[a, i]):
                    return False, 0.0, 0.0, n_qp
    return True, d1, d2, n_qp


@kernel(error_model="numpy")
def box_margin(us, lower, upper, reach):
    """(inside, worst) of the controls us [N, nu] against the box [lower, upper] [nu]:
    whether every u_ki lies in it, and max |u_ki| / reach_i (NaN where some 0 / 0, as
    numpy's max), in one compiled call where numpy takes six."""
    inside = True
    worst = -np.inf
    nan = False
    for k in range(us.shape[0]):
        for i in range(us.shape[1]):
            u = us[k, i]
            if not (u >= lower[i] and u <= upper[i]):
                inside = False
            r = abs(u) / reach[i]
            if r != r:
                nan = True
            elif r > worst:
                worst = r
    return inside, (np.nan if nan else worst)


@kernel
def cost_sum(xs, us, p, g, k0, k1, scale, state_ref, state_w, control_ref, control_w, gravity_w, frame,
             frame_target, frame_w):
    """scale · sum over knots k0 <= k < k1 of the packed terms
    (``stack.costs.PackedCost``) ½ Σ_j w_j r_j², with r = x - ref, u - ref,
    u - g(q), p_WF(q) - target; xs [>= k1, nx], us [>= k1, nu] (unused when
    there are no control terms), p [nf, >= k1, 3], g [>= k1, nv]."""
    total = 0.0
    for k in range(k0, k1):
        for t in range(state_w.shape[0]):
            for j in range(xs.shape[1]):
                r = xs[k, j] - state_ref[t, j]
                total += state_w[t, j] * r * r
        for t in range(control_w.shape[0]):
            for j in range(us.shape[1]):
                r = us[k, j] - control_ref[t, j]
                total += control_w[t, j] * r * r
        for t in range(gravity_w.shape[0]):
            for j in range(us.shape[1]):
                r = us[k, j] - g[k, j]
                total += gravity_w[t, j] * r * r
        for t in range(frame.shape[0]):
            f = frame[t]
            for j in range(3):
                r = p[f, k, j] - frame_target[t, j]
                total += frame_w[t, j] * r * r
    return 0.5 * scale * total


@kernel
def cost_derivatives(xs, us, p, J, g, dg, k0, k1, scale, state_ref, state_w, control_ref, control_w, gravity_w,
                     frame, frame_target, frame_w, lx, lu, lxx, luu, lux):
    """Gauss-Newton derivatives of ``cost_sum`` at knots k0 <= k < k1, written
    (not added) into row k - k0 of lx [., nx], lu [., nu], lxx [., nx, nx],
    luu [., nu, nu], lux [., nu, nx]; J [nf, ., 3, nq] = dp/dq, dg [., nq, nq] =
    dg/dq, q the first nq = nx/2 entries of x."""
    nx, nu = lx.shape[1], lu.shape[1]
    nq = nx // 2
    for k in range(k0, k1):
        i = k - k0
        for a in range(nx):
            lx[i, a] = 0.0
            for b in range(nx):
                lxx[i, a, b] = 0.0
        for a in range(nu):
            lu[i, a] = 0.0
            for b in range(nu):
                luu[i, a, b] = 0.0
            for b in range(nx):
                lux[i, a, b] = 0.0
        for t in range(state_w.shape[0]):
            for j in range(nx):
                w = scale * state_w[t, j]
                lx[i, j] += w * (xs[k, j] - state_ref[t, j])
                lxx[i, j, j] += w
        for t in range(control_w.shape[0]):
            for j in range(nu):
                w = scale * control_w[t, j]
                lu[i, j] += w * (us[k, j] - control_ref[t, j])
                luu[i, j, j] += w
        for t in range(gravity_w.shape[0]):
            # r = u - g(q): Ru = I, Rq = -dg/dq
            for j in range(nu):
                w = scale * gravity_w[t, j]
                wr = w * (us[k, j] - g[k, j])
                lu[i, j] += wr
                luu[i, j, j] += w
                for a in range(nq):
                    lx[i, a] -= dg[k, j, a] * wr
                    lux[i, j, a] -= w * dg[k, j, a]
                for a in range(nq):
                    c = w * dg[k, j, a]
                    for b in range(nq):
                        lxx[i, a, b] += c * dg[k, j, b]
        for t in range(frame.shape[0]):
            f = frame[t]
            for j in range(3):
                w = scale * frame_w[t, j]
                wr = w * (p[f, k, j] - frame_target[t, j])
                for a in range(nq):
                    lx[i, a] += J[f, k, j, a] * wr
                for a in range(nq):
                    c = w * J[f, k, j, a]
                    for b in range(nq):
                        lxx[i, a, b] += c * J[f, k, j, b]
