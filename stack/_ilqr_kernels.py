"""Compiled (numba) kernels of ``stack.ilqr``: the backward pass, the box QP
and the cost sums over all knots.

The backward pass is the recursion documented in ``stack.ilqr``.  It runs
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

import numba
import numpy as np

from armstack.models import _jit


@numba.njit(cache=True)
def _chol_free(H, idx, nf, L):
    """L[:nf, :nf] (lower) = chol(H[idx[:nf]][:, idx[:nf]]); False if not PD."""
    for j in range(nf):
        s = H[idx[j], idx[j]]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not (s > 0.0) or not math.isfinite(s):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, nf):
            t = H[idx[i], idx[j]]
            for p in range(j):
                t -= L[i, p] * L[j, p]
            L[i, j] = t / d
    return True


@numba.njit(cache=True)
def _chol_solve_vec(L, nf, b):
    """b[:nf] <- (L L')^-1 b[:nf] in place."""
    for i in range(nf):
        s = b[i]
        for p in range(i):
            s -= L[i, p] * b[p]
        b[i] = s / L[i, i]
    for i in range(nf - 1, -1, -1):
        s = b[i]
        for p in range(i + 1, nf):
            s -= L[p, i] * b[p]
        b[i] = s / L[i, i]


@numba.njit(cache=True)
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
        if not _chol_free(H, idx, nf, L):
            return False, nf, it + 1
        qmax = 0.0
        for a in range(nf):
            i = idx[a]
            s = g[i]
            for j in range(n):
                s += H[i, j] * x[j]
            xn[a] = -s
            qmax = max(qmax, abs(s))
        _chol_solve_vec(L, nf, xn)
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def backward(fxs, fus, lx, lu, lxx, luu, lux, Vx_N, Vxx_N, us, lower, upper, ks_prev, reg, bounded, shortcut,
             qp_maxiter, qp_th_grad, qp_accept, ks, Ks, classical, sie_dt):
    """One backward pass; writes ks [N, nu], Ks [N, nu, nx] (du = k + K dx).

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
    dt_ = sie_dt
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
    rhs = np.empty(nu)
    d1 = 0.0
    d2 = 0.0
    n_qp = 0
    for k in range(N - 1, -1, -1):
        fx = fxs[k]
        fu = fus[k]
        # Qu = lu, Qux = lux, Quu = luu; each case below adds its products.
        for i in range(nu):
            Qu[i] = lu[k, i]
            for j in range(nx):
                Qux[i, j] = lux[k, i, j]
            for j in range(nu):
                Quu[i, j] = luu[k, i, j]
        if sie:
            # Semi-implicit Euler: with M = fx[n:] = [dt da/dq, I + dt da/dv] and
            # Cu = fu[n:] = dt M^-1, fx = E + S M and fu = S Cu, where
            # E = [[I, 0], [0, 0]] and S = [dt I; I].  With W = Vxx S (W1, W2 its
            # row blocks), Z = S'Vxx S = dt W1 + W2 and z = S'Vx:
            #   Qx = lx + [Vx_1; 0] + M'z,      Qu = lu + Cu'z,
            #   Qxx = lxx + [[V11, 0], [0, 0]] + [[W1 M], [0]] + [[W1 M], [0]]' + M'Z M,
            #   Qux = lux + Cu'([W1', 0] + Z M),  Quu = luu + Cu'Z Cu
            # (about half the products of the general case).
            n = nx // 2
            for i in range(nx):
                for j in range(n):
                    W[i, j] = dt_ * Vxx[i, j] + Vxx[i, n + j]
            for i in range(n):
                z[i] = dt_ * Vx[i] + Vx[n + i]
                for j in range(n):
                    Z[i, j] = dt_ * W[i, j] + W[n + i, j]
            # ZM = Z M, W1M = W1 M  (n x nx)
            for i in range(n):
                for j in range(nx):
                    ZM[i, j] = 0.0
                    W1M[i, j] = 0.0
                for p in range(n):
                    a = Z[i, p]
                    c = W[i, p]
                    for j in range(nx):
                        m = fx[n + p, j]
                        ZM[i, j] += a * m
                        W1M[i, j] += c * m
            for i in range(nx):
                Qx[i] = lx[k, i] + (Vx[i] if i < n else 0.0)
                for j in range(nx):
                    Qxx[i, j] = lxx[k, i, j]
            for i in range(n):
                for j in range(n):
                    Qxx[i, j] += Vxx[i, j]
                for j in range(nx):
                    Qxx[i, j] += W1M[i, j]
                    Qxx[j, i] += W1M[i, j]
            for p in range(n):
                zp = z[p]
                for i in range(nx):
                    a = fx[n + p, i]
                    Qx[i] += a * zp
                    for j in range(nx):
                        Qxx[i, j] += a * ZM[p, j]
            # T = [W1', 0] + Z M ; ZC = Z Cu
            for i in range(n):
                for j in range(nx):
                    T[i, j] = ZM[i, j] + (W[j, i] if j < n else 0.0)
                for j in range(nu):
                    s_ = 0.0
                    for p in range(n):
                        s_ += Z[i, p] * fu[n + p, j]
                    ZC[i, j] = s_
            for p in range(n):
                zp = z[p]
                for i in range(nu):
                    a = fu[n + p, i]
                    Qu[i] += a * zp
                    for j in range(nx):
                        Qux[i, j] += a * T[p, j]
                    for j in range(nu):
                        Quu[i, j] += a * ZC[p, j]
        else:
            # VF = Vxx fx, VFu = Vxx fu (Vxx symmetric, regularised); the products
            # as row updates (axpy over contiguous rows, which the compiler vectorises).
            for i in range(nx):
                for j in range(nx):
                    VF[i, j] = 0.0
                for j in range(nu):
                    VFu[i, j] = 0.0
                for p in range(nx):
                    a = Vxx[i, p]
                    for j in range(nx):
                        VF[i, j] += a * fx[p, j]
                    for j in range(nu):
                        VFu[i, j] += a * fu[p, j]
            # Qx = lx + fx'Vx, Qxx = lxx + fx'VF; Qu += fu'Vx, Qux += fu'VF, Quu += fu'VFu
            for i in range(nx):
                Qx[i] = lx[k, i]
                for j in range(nx):
                    Qxx[i, j] = lxx[k, i, j]
            for p in range(nx):
                vp = Vx[p]
                for i in range(nx):
                    a = fx[p, i]
                    Qx[i] += a * vp
                    for j in range(nx):
                        Qxx[i, j] += a * VF[p, j]
                for i in range(nu):
                    a = fu[p, i]
                    Qu[i] += a * vp
                    for j in range(nx):
                        Qux[i, j] += a * VF[p, j]
                    for j in range(nu):
                        Quu[i, j] += a * VFu[p, j]
        for i in range(nu):
            Quu[i, i] += reg
            for j in range(i):
                v = 0.5 * (Quu[i, j] + Quu[j, i])
                Quu[i, j] = v
                Quu[j, i] = v
        # Gains: the unconstrained step first; the box QP where it leaves the box.
        nf = nu
        for i in range(nu):
            idx[i] = i
            free[i] = True
        if not _chol_free(Quu, idx, nu, L):
            return False, 0.0, 0.0, n_qp
        for i in range(nu):
            kk[i] = -Qu[i]
        _chol_solve_vec(L, nu, kk)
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
        for i in range(nu):
            for j in range(nx):
                K[i, j] = 0.0
        for j in range(nx):
            for a in range(nf):
                rhs[a] = -Qux[idx[a], j]
            _chol_solve_vec(L, nf, rhs)
            for a in range(nf):
                K[idx[a], j] = rhs[a]
        for i in range(nu):
            ks[k, i] = kk[i]
            if not math.isfinite(kk[i]):
                return False, 0.0, 0.0, n_qp
        # Value update (Crocoddyl's): Vx = Qx + K'Qu, Vxx = Qxx + Qux'K, symmetrised, + reg I.
        for i in range(nu):
            if free[i] or not use_qp:
                d1 -= Qu[i] * kk[i]
            s = 0.0
            for j in range(nu):
                s += Quu[i, j] * kk[j]
            d2 -= kk[i] * s
        for i in range(nx):
            s = Qx[i]
            for a in range(nu):
                s += K[a, i] * Qu[a]
            Vx[i] = s
        # Vxx = Qxx + Qux'K, symmetrised, + reg I
        for i in range(nx):
            for j in range(nx):
                VF[i, j] = Qxx[i, j]
        for a in range(nu):
            for i in range(nx):
                c = Qux[a, i]
                for j in range(nx):
                    VF[i, j] += c * K[a, j]
        for i in range(nx):
            for j in range(i, nx):
                v = 0.5 * (VF[i, j] + VF[j, i])
                Vxx[i, j] = v
                Vxx[j, i] = v
            Vxx[i, i] += reg
        for i in range(nx):
            if not math.isfinite(Vx[i]):
                return False, 0.0, 0.0, n_qp
            for a in range(nu):
                if not math.isfinite(K[a, i]):
                    return False, 0.0, 0.0, n_qp
    return True, d1, d2, n_qp


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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


def _warm() -> None:
    """Call every kernel above with the argument types ``stack.ilqr`` passes."""
    N, nx, nu = 2, 4, 2
    H, g, lo = np.eye(nu), np.ones(nu), -np.ones(nu)
    box_qp(H, g, lo, -lo, np.zeros(nu), 100, 1e-5, 0.1)
    z = np.zeros
    backward(z((N, nx, nx)), z((N, nx, nu)), z((N, nx)), z((N, nu)), z((N, nx, nx)), np.tile(H, (N, 1, 1)),
             z((N, nu, nx)), z(nx), z((nx, nx)), z((N, nu)), lo, -lo, z((N, nu)), 1e-9, True, True, 100, 1e-5, 0.1,
             z((N, nu)), z((N, nu, nx)), False, 0.0)
    nq = nx // 2
    one = np.ones((1, nx))
    packed = (1.0, z((1, nx)), one, z((1, nu)), np.ones((1, nu)), np.ones((1, nu)), np.zeros(1, dtype=np.int64),
              z((1, 3)), np.ones((1, 3)))
    xs, us, p, J, g, dg = z((N + 1, nx)), z((N, nu)), z((1, N + 1, 3)), z((1, N + 1, 3, nq)), z((N, nq)), z((N, nq, nq))
    cost_sum(xs, us, p, g, 0, N, *packed)
    cost_derivatives(xs, us, p, J, g, dg, 0, N, *packed, z((N, nx)), z((N, nu)), z((N, nx, nx)), z((N, nu, nu)),
                     z((N, nu, nx)))


_jit.register_warmer(_warm)
