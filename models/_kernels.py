"""Compiled (numba) kernels for the hot paths of the discretised dynamics.

The Python-level cost of composing a 12x18 Jacobian from three Pinocchio
matrices with numpy (~0.5-1 µs per array operation) is of the order of the
Pinocchio call itself; these loops do it in one compiled call.  Each kernel
also returns whether its inputs and outputs were all finite, so that the
callers can check finiteness without another pass.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def sie_update(x, a, dt):
    """Semi-implicit Euler: v+ = v + dt a, q+ = q + dt v+.  Returns (x+, finite)."""
    n = a.shape[0]
    out = np.empty(2 * n)
    s = 0.0
    for i in range(n):
        v_next = x[n + i] + dt * a[i]
        out[n + i] = v_next
        out[i] = x[i] + dt * v_next
        s += out[i] + v_next
    return out, math.isfinite(s)


@numba.njit(cache=True)
def sie_jacobians(da_dq, da_dv, da_du, dt, x, u):
    """Jacobians of the semi-implicit Euler step from the ABA derivatives.

        dv+/d(q, v, u) = dt [da_dq, da_dv, da_du] + [0, I, 0]
        dq+/d(q, v, u) = [I, 0, 0] + dt dv+/d(q, v, u)

    Returns (fx [2n, 2n], fu [2n, n], finite) where finite covers x, u and the
    Jacobians.
    """
    n = da_dq.shape[0]
    fx = np.empty((2 * n, 2 * n))
    fu = np.empty((2 * n, n))
    s = 0.0
    for i in range(n):
        for j in range(n):
            a = dt * da_dq[i, j]
            b = dt * da_dv[i, j]
            c = dt * da_du[i, j]
            if i == j:
                b += 1.0
            fx[n + i, j] = a
            fx[n + i, n + j] = b
            fu[n + i, j] = c
            fx[i, j] = dt * a
            fx[i, n + j] = dt * b
            fu[i, j] = dt * c
            s += a + b + c
        fx[i, i] += 1.0
    for i in range(x.shape[0]):
        s += x[i]
    for i in range(u.shape[0]):
        s += u[i]
    return fx, fu, math.isfinite(s)


@numba.njit(cache=True)
def sie_jacobians_along(da_dq, da_dv, da_du, dt, xs, us):
    """Batched ``sie_jacobians`` over [N, n, n] stacks.  Returns (fxs, fus, finite)
    where finite covers xs [N, nx], us [N, nu] and the Jacobians."""
    N, n = da_dq.shape[0], da_dq.shape[1]
    fxs = np.empty((N, 2 * n, 2 * n))
    fus = np.empty((N, 2 * n, n))
    s = 0.0
    for k in range(N):
        for i in range(n):
            for j in range(n):
                a = dt * da_dq[k, i, j]
                b = dt * da_dv[k, i, j]
                c = dt * da_du[k, i, j]
                if i == j:
                    b += 1.0
                fxs[k, n + i, j] = a
                fxs[k, n + i, n + j] = b
                fus[k, n + i, j] = c
                fxs[k, i, j] = dt * a
                fxs[k, i, n + j] = dt * b
                fus[k, i, j] = dt * c
                s += a + b + c
            fxs[k, i, i] += 1.0
    for k in range(N):
        for i in range(xs.shape[1]):
            s += xs[k, i]
        for i in range(us.shape[1]):
            s += us[k, i]
    return fxs, fus, math.isfinite(s)
