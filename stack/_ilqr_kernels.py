"""Compiled (numba) backward pass of ``stack.ilqr``: the same recursion and
box QP as documented there, without the Python overhead of ~20 small numpy
calls per knot."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _cholesky(A, L):
    """A = L L' for a small SPD matrix; returns False if A is not PD."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > 0.0 or not np.isfinite(s):
            return False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            t = A[i, j]
            for p in range(j):
                t -= L[i, p] * L[j, p]
            L[i, j] = t / L[j, j]
        for i in range(j):
            L[i, j] = 0.0
    return True


@numba.njit(cache=True)
def _chol_solve(L, b):
    """Solve L L' x = b for b [n] or [n, m] (columns)."""
    n = L.shape[0]
    x = b.copy()
    m = x.shape[1]
    for c in range(m):
        for i in range(n):
            s = x[i, c]
            for p in range(i):
                s -= L[i, p] * x[p, c]
            x[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = x[i, c]
            for p in range(i + 1, n):
                s -= L[p, i] * x[p, c]
            x[i, c] = s / L[i, i]
    return x


@numba.njit(cache=True)
def _factor_free(H, free):
    idx = np.nonzero(free)[0]
    nf = len(idx)
    Hff = np.empty((nf, nf))
    for a in range(nf):
        for b in range(nf):
            Hff[a, b] = H[idx[a], idx[b]]
    L = np.zeros((nf, nf))
    ok = _cholesky(Hff, L)
    return idx, L, ok


@numba.njit(cache=True)
def box_qp(H, g, lower, upper, x0, maxiter=100, th_grad=1e-5, accept=0.1):
    """See ``stack.ilqr.box_qp``.  Returns (x, free, idx, L, ok).

    As Crocoddyl's BoxQP (src/core/solvers/box-qp.cpp): every iteration takes
    the projected Newton step on the free variables first, and only then
    stops if the gradient of the free variables (at the point the step was
    taken from) was below th_grad; a small gradient alone never returns the
    warm start (with running costs scaled by a 1 ms step, ||g|| is below
    1e-5 far from the minimiser).
    """
    n = len(g)
    x = np.minimum(np.maximum(x0, lower), upper)
    free = np.ones(n, dtype=np.bool_)
    factored = np.zeros(n, dtype=np.bool_)
    have = False
    idx = np.arange(n)
    L = np.zeros((n, n))
    for _ in range(maxiter):
        grad = g + H @ x
        nfree = 0
        for i in range(n):
            free[i] = not ((x[i] == lower[i] and grad[i] > 0) or (x[i] == upper[i] and grad[i] < 0))
            nfree += free[i]
        if nfree == 0:
            idx = np.zeros(0, dtype=np.int64)
            L = np.zeros((0, 0))
            break
        if not have or np.any(free != factored):
            idx, L, ok = _factor_free(H, free)
            if not ok:
                return x, free, idx, L, False
            factored[:] = free
            have = True
        gf = np.empty((len(idx), 1))
        gmax = 0.0
        for a in range(len(idx)):
            gf[a, 0] = grad[idx[a]]
            gmax = max(gmax, abs(grad[idx[a]]))
        sf = _chol_solve(L, gf)
        step = np.zeros(n)
        for a in range(len(idx)):
            step[idx[a]] = -sf[a, 0]
        f0 = 0.5 * x @ H @ x + g @ x
        alpha = 1.0
        accepted = False
        for _a in range(10):
            xn = np.minimum(np.maximum(x + alpha * step, lower), upper)
            fn = 0.5 * xn @ H @ xn + g @ xn
            if f0 - fn > accept * (grad @ (x - xn)):
                x = xn
                accepted = True
                break
            alpha *= 0.5
        if gmax <= th_grad or not accepted:
            break
    return x, free, idx, L, True


@numba.njit(cache=True)
def backward(fxs, fus, lx, lu, lxx, luu, lux, Vx_N, Vxx_N, us, lower, upper, ks_prev, reg, bounded):
    """Returns (ok, ks [N, nu], Ks [N, nu, nx], d1, d2); Ks in du = k + K dx."""
    N, nx, nu = fus.shape[0], fus.shape[1], fus.shape[2]
    ks = np.zeros((N, nu))
    Ks = np.zeros((N, nu, nx))
    Vx = Vx_N.copy()
    Vxx = Vxx_N.copy()
    d1 = 0.0
    d2 = 0.0
    for k in range(N - 1, -1, -1):
        fx = fxs[k]
        fu = fus[k]
        Vxx_r = Vxx.copy()
        for i in range(nx):
            Vxx_r[i, i] += reg
        Qx = lx[k] + fx.T @ Vx
        Qu = lu[k] + fu.T @ Vx
        VxxFx = Vxx_r @ fx
        Qxx = lxx[k] + fx.T @ VxxFx
        Quu = luu[k] + fu.T @ (Vxx_r @ fu)
        for i in range(nu):
            Quu[i, i] += reg
        Quu = 0.5 * (Quu + Quu.T)
        Qux = lux[k] + fu.T @ VxxFx
        K = np.zeros((nu, nx))
        Qu_f = Qu.copy()
        if bounded:
            kk, free, idx, L, ok = box_qp(Quu, Qu, lower - us[k], upper - us[k], ks_prev[k])
            if not ok:
                return False, ks, Ks, 0.0, 0.0
            nf = 0
            for i in range(nu):
                if free[i]:
                    nf += 1
                else:
                    Qu_f[i] = 0.0
            if nf > 0:
                rhs = np.empty((len(idx), nx))
                for a in range(len(idx)):
                    rhs[a] = Qux[idx[a]]
                sol = _chol_solve(L, rhs)
                for a in range(len(idx)):
                    K[idx[a]] = -sol[a]
        else:
            L = np.zeros((nu, nu))
            if not _cholesky(Quu, L):
                return False, ks, Ks, 0.0, 0.0
            rhs = np.empty((nu, nx + 1))
            rhs[:, 0] = Qu
            rhs[:, 1:] = Qux
            sol = _chol_solve(L, rhs)
            kk = -sol[:, 0]
            K = -sol[:, 1:].copy()
        if not (np.all(np.isfinite(kk)) and np.all(np.isfinite(K))):
            return False, ks, Ks, 0.0, 0.0
        ks[k] = kk
        Ks[k] = K
        Vx = Qx + K.T @ Qu
        Vxx = Qxx + K.T @ (Quu @ K) + K.T @ Qux + Qux.T @ K
        Vxx = 0.5 * (Vxx + Vxx.T)
        d1 -= Qu_f @ kk
        d2 -= kk @ (Quu @ kk)
    return True, ks, Ks, d1, d2
