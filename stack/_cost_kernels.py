"""Compiled (numba) kernels of the receding-horizon cost terms of ``stack.costs``,
evaluated over all knots beside ``stack._ilqr_kernels.cost_sum``:

    tracking (state):    ½ (x_k - ref_k)' W (x_k - ref_k)            W [nx, nx], ref [n, nx]
    tracking (control):  ½ (u_k - ref_k)' W (u_k - ref_k)            W [nu, nu], ref [n, nu]
    frame path:          ½ Σ_j w_j (p_WF(q_k) - p*_k,j)²              p* [n, 3] one point per knot
    constraint (PHR augmented Lagrangian of the rows g(x_k) <= 0, multipliers λ_k >= 0, penalties μ > 0):
                         Σ_j (max(0, μ_j g_kj + λ_kj)² - λ_kj²) / (2 μ_j)

(with λ = 0 the squared hinge ½ μ max(0, g)²).  Row n of the per-knot
arrays belongs to knot k0 + n.  The constraint rows g [K, m] (and their
Jacobians G [K, m, nx]) are knot quantities, filled before the call by the
constraint set (``stack._constraint_kernels``), as the frame positions are by
the rollout.  Gauss-Newton Hessians: W; J'wJ; μ_j G_j'G_j on the rows with
μ_j g_kj + λ_kj > 0.
"""

from __future__ import annotations

from armstack.models._jit import kernel


@kernel
def extra_sum(xs, us, p, rows, k0, k1, scale, xW, xref, uW, uref, frame, ftarget, fw, mu, lam):
    """scale · the terms of the module docstring at knots k0 <= k < k1.

    Args:
        xs: [>= k1, nx], us: [>= k1, nu] (unused without control tracking).
        p: [nf, >= k1, 3] frame positions (m).  rows: [>= k1, m] constraint rows.
        xW: [Tx, nx, nx], xref: [Tx, n, nx]; uW: [Tu, nu, nu], uref: [Tu, n, nu].
        frame: [Tf] rows in p, ftarget: [Tf, n, 3] (m), fw: [Tf, 3].
        mu: [m] penalties (m = 0: no constraint term), lam: [n, m] multipliers.
    """
    total = 0.0
    nx = xs.shape[1]
    for k in range(k0, k1):
        i = k - k0
        for t in range(xW.shape[0]):
            for a in range(nx):
                ra = xs[k, a] - xref[t, i, a]
                s = 0.0
                for b in range(nx):
                    s += xW[t, a, b] * (xs[k, b] - xref[t, i, b])
                total += ra * s
        for t in range(uW.shape[0]):
            nu = us.shape[1]
            for a in range(nu):
                ra = us[k, a] - uref[t, i, a]
                s = 0.0
                for b in range(nu):
                    s += uW[t, a, b] * (us[k, b] - uref[t, i, b])
                total += ra * s
        for t in range(frame.shape[0]):
            f = frame[t]
            for j in range(3):
                r = p[f, k, j] - ftarget[t, i, j]
                total += fw[t, j] * r * r
        for j in range(mu.shape[0]):
            c = mu[j] * rows[k, j] + lam[i, j]
            c = c if c > 0.0 else 0.0
            total += (c * c - lam[i, j] * lam[i, j]) / mu[j]
    return 0.5 * scale * total


@kernel
def extra_derivatives(xs, us, p, J, rows, G, k0, k1, scale, xW, xref, uW, uref, frame, ftarget, fw, mu, lam,
                      lx, lu, lxx, luu):
    """Add the Gauss-Newton derivatives of ``extra_sum`` at knots k0 <= k < k1 into
    row k - k0 of lx [., nx], lu [., nu], lxx [., nx, nx], luu [., nu, nu].

    Args:
        J: [nf, >= k1, 3, nq] = dp/dq (q the first nq = nx/2 entries of x).
        G: [>= k1, m, nx] = dg/dx.
        The others: as ``extra_sum``.
    """
    nx = lx.shape[1]
    nq = nx // 2
    for k in range(k0, k1):
        i = k - k0
        for t in range(xW.shape[0]):
            for a in range(nx):
                s = 0.0
                for b in range(nx):
                    w = scale * xW[t, a, b]
                    s += w * (xs[k, b] - xref[t, i, b])
                    lxx[i, a, b] += w
                lx[i, a] += s
        for t in range(uW.shape[0]):
            nu = lu.shape[1]
            for a in range(nu):
                s = 0.0
                for b in range(nu):
                    w = scale * uW[t, a, b]
                    s += w * (us[k, b] - uref[t, i, b])
                    luu[i, a, b] += w
                lu[i, a] += s
        for t in range(frame.shape[0]):
            f = frame[t]
            for j in range(3):
                w = scale * fw[t, j]
                wr = w * (p[f, k, j] - ftarget[t, i, j])
                for a in range(nq):
                    lx[i, a] += J[f, k, j, a] * wr
                for a in range(nq):
                    c = w * J[f, k, j, a]
                    for b in range(nq):
                        lxx[i, a, b] += c * J[f, k, j, b]
        for j in range(mu.shape[0]):
            c = mu[j] * rows[k, j] + lam[i, j]
            if c <= 0.0:
                continue
            c *= scale
            h = scale * mu[j]
            for a in range(nx):
                ga = G[k, j, a]
                if ga == 0.0:
                    continue
                lx[i, a] += c * ga
                ha = h * ga
                for b in range(nx):
                    lxx[i, a, b] += ha * G[k, j, b]
