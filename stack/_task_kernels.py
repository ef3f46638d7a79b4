"""Compiled (numba) kernel of ``stack.task``: the Gauss-Newton terms of one
frame target along the horizon, accumulated in place."""

from __future__ import annotations

import numpy as np

from armstack.models._jit import kernel


@kernel
def gauss_newton_terms(r, J, W, shift, dQ, dq):
    """Add one target's terms to dQ [N+1, nx, nx] and dq [N+1, nx] (knots 1..N,
    the q block) and return its cost 1/2 sum_k r_k' W_k r_k:

        dQ_k += J_k' W_k J_k,   dq_k += J_k' W_k (r_k + J_k shift_k)

    for the residuals r [N, n] and their Jacobians J [N, n, nq] at the
    prediction, W [N, n] the weights, shift [N, nq] = xbar_k - prediction_k (q)."""
    N, n, nq = J.shape
    cost = 0.0
    rl = np.empty(n)
    for k in range(N):
        for a in range(n):
            t = r[k, a]
            for b in range(nq):
                t += J[k, a, b] * shift[k, b]
            rl[a] = t
            cost += 0.5 * W[k, a] * r[k, a] * r[k, a]
        D, d = dQ[k + 1], dq[k + 1]
        for i in range(nq):
            s = 0.0
            for a in range(n):
                s += J[k, a, i] * W[k, a] * rl[a]
            d[i] += s
            for j in range(i, nq):
                s = 0.0
                for a in range(n):
                    s += J[k, a, i] * W[k, a] * J[k, a, j]
                D[i, j] += s
                if j != i:
                    D[j, i] += s
    return cost
