"""The numerics the compiled kernels of ``models`` and ``stack`` share.

Each exists once, here (with the joint torque tau = B u - D v they feed), and
every kernel calls it (compiled with ``_jit.kernel``, whose on-disk cache is
keyed on this file's source too, so that a change here recompiles its callers
in other modules):

    semi-implicit Euler (``sie_step``): v+ = v + dt a,  q+ = q + dt v+,  x = [q, v];
        its Jacobians from the ABA derivatives (``sie_jacobians_fill``)
    affine policy (``policy_control``): u = clip(u_ff + K (x - x_ref), lower, upper)
        (the kernels' convention du = k + K dx; the public one, u = u_ref - K dx,
        is its negation)
    small dense Cholesky (``cholesky``) of H on an index set, H_ff = L L' (L lower),
        and its solves: (L L')^-1 b (``cholesky_solve``), L^-T (``lower_inverse_t``)
    the Riccati recursion of an LQ problem with cost Hessians lxx, luu, lux, gradients
    lx, lu and dynamics dx+ = fx dx + fu du, one knot at a time, backward from
    (Vx, Vxx) at knot k+1:
        Qx = lx + fx'Vx,  Qu = lu + fu'Vx,  Qxx = lxx + fx'Vxx fx,
        Quu = luu + fu'Vxx fu (+ reg I, symmetrised),  Qux = lux + fu'Vxx fx
            (``q_terms``; ``q_terms_sie`` for the semi-implicit Euler structure,
            ``q_terms_lq`` for quadratic costs),
        K = -Quu^-1 Qux on the free controls (``riccati_gains``),
        Vx = Qx + K'Qu,  Vxx = Qxx + Qux'K (symmetrised, + reg I) (``riccati_value``);
    ``riccati`` runs it over a horizon with quadratic costs (lx = lu = 0, lux = 0;
    the condensed QP's factor); ``stack._ilqr_kernels.backward`` with any costs
    and a box on the controls (iLQR; finite-horizon LQR).

Shapes: x [nx] = [q, v] with nq = nv = n = nx / 2, u [nu], K [nu, nx].  The
pieces called once a knot are inlined into their callers (numba IR inlining:
a call costs more than a small knot's arithmetic).
"""

from __future__ import annotations

import math

import numpy as np

from armstack.models._jit import kernel


# ------------------------------------------------------------------------------ Euler step
@kernel(inline="always")
def sie_step(x, a, dt, out):
    """out [2n] = semi-implicit Euler step of x [2n] under the acceleration a [n]
    (out may be a row of the array x is a row of).  Returns whether out is finite."""
    n = a.shape[0]
    s = 0.0
    for i in range(n):
        v_next = x[n + i] + dt * a[i]
        q_next = x[i] + dt * v_next
        out[n + i] = v_next
        out[i] = q_next
        s += q_next + v_next
    return math.isfinite(s)


@kernel(inline="always")
def sie_jacobians_fill(da_dq, da_dv, Minv, act, damping, dt, fx, fu):
    """fx [2n, 2n], fu [2n, nu] of the semi-implicit Euler step from the ABA
    derivatives at tau = B u - D v (``models._kernels.sie_jacobians``):
    dv+/d(q, v, u) = dt [da_dq, da_dv - Minv D, Minv B] + [0, I, 0],
    dq+/d(q, v, u) = [I, 0, 0] + dt dv+/d(q, v, u).  Returns the sum of the
    entries (a finiteness probe)."""
    n = da_dq.shape[0]
    s = 0.0
    for i in range(n):
        for j in range(n):
            a = dt * da_dq[i, j]
            b = dt * (da_dv[i, j] - Minv[i, j] * damping[j])
            if i == j:
                b += 1.0
            fx[n + i, j] = a
            fx[n + i, n + j] = b
            fx[i, j] = dt * a
            fx[i, n + j] = dt * b
            s += a + b
        fx[i, i] += 1.0
        for j in range(act.shape[0]):
            c = dt * Minv[i, act[j]]
            fu[n + i, j] = c
            fu[i, j] = dt * c
            s += c
    return s


@kernel
def sie_step_along(xs, a, dt):
    """The ``sie_step`` of every row: xs [K, 2n], a [K, n] -> x+ [K, 2n]."""
    out = np.empty(xs.shape)
    for k in range(xs.shape[0]):
        sie_step(xs[k], a[k], dt, out[k])
    return out


@kernel(inline="always")
def joint_torque(act, damping, v, u, tau):
    """tau [nv] = B u - D v, in place: u [nu] on the actuated joints act [nu],
    the viscous damping D = diag(damping) [nv] on the velocities v [nv]."""
    for i in range(tau.shape[0]):
        tau[i] = -damping[i] * v[i]
    for j in range(act.shape[0]):
        tau[act[j]] += u[j]


# ------------------------------------------------------------------------------ policy law
@kernel(inline="always")
def policy_control(u_ff, K, x, x_ref, lower, upper, u):
    """u [nu] = clip(u_ff + K (x - x_ref), lower, upper); u_ff [nu], K [nu, nx].

    Returns:
        False at the first entry that is not finite before clipping (it and the
        entries after it are then not written).
    """
    for i in range(u.shape[0]):
        s = u_ff[i]
        for j in range(x.shape[0]):
            s += K[i, j] * (x[j] - x_ref[j])
        if not math.isfinite(s):
            return False
        u[i] = min(max(s, lower[i]), upper[i])
    return True


# ------------------------------------------------------------------------------ Cholesky
@kernel(inline="always")
def cholesky(H, idx, nf, L):
    """L[:nf, :nf] (lower) = chol(H[idx[:nf]][:, idx[:nf]]) (only the lower
    triangle of H is read, and only the lower triangle of L written).

    Returns:
        False if that block is not positive definite (or not finite).
    """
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


@kernel(inline="always")
def cholesky_solve(L, nf, b):
    """b[:nf] <- (L L')^-1 b[:nf] in place (L [>= nf, >= nf] from ``cholesky``)."""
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


@kernel
def lower_inverse_t(L, n, Li_T):
    """Li_T[:n, :n] = L^-T, L[:n, :n] lower triangular (``cholesky``'s), by
    forward substitution on the identity (row c of Li_T is column c of L^-1)."""
    for c in range(n):
        for i in range(n):
            Li_T[c, i] = 0.0
        for i in range(c, n):
            t = 1.0 if i == c else 0.0
            for p in range(c, i):
                t -= L[i, p] * Li_T[c, p]
            Li_T[c, i] = t / L[i, i]


# ------------------------------------------------------------------------------ Riccati recursion
@kernel(inline="always")
def q_terms(fxs, fus, k, Vx, Vxx, lx, lu, lxx, luu, lux, VF, VFu, Qx, Qu, Qxx, Quu, Qux):
    """The Q-function at knot k for any dynamics Jacobians fx = fxs[k] [nx, nx],
    fu = fus[k] [nx, nu] and the cost derivatives lx[k] .. lux[k] (the module's
    formulas, before the regularisation of Quu), with Vxx symmetric; VF [nx, nx],
    VFu [nx, nu]: scratch (Vxx fx, Vxx fu).  (The stacks are indexed here, not
    sliced by the caller: a view a knot costs more than a small knot's products.)"""
    nx, nu = fus.shape[1], fus.shape[2]
    for i in range(nu):
        Qu[i] = lu[k, i]
        for j in range(nx):
            Qux[i, j] = lux[k, i, j]
        for j in range(nu):
            Quu[i, j] = luu[k, i, j]
    # VF = Vxx fx, VFu = Vxx fu; the products as row updates (axpy over
    # contiguous rows, which the compiler vectorises).
    for i in range(nx):
        for j in range(nx):
            VF[i, j] = 0.0
        for j in range(nu):
            VFu[i, j] = 0.0
        for p in range(nx):
            a = Vxx[i, p]
            for j in range(nx):
                VF[i, j] += a * fxs[k, p, j]
            for j in range(nu):
                VFu[i, j] += a * fus[k, p, j]
    for i in range(nx):
        Qx[i] = lx[k, i]
        for j in range(nx):
            Qxx[i, j] = lxx[k, i, j]
    for p in range(nx):
        vp = Vx[p]
        for i in range(nx):
            a = fxs[k, p, i]
            Qx[i] += a * vp
            for j in range(nx):
                Qxx[i, j] += a * VF[p, j]
        for i in range(nu):
            a = fus[k, p, i]
            Qu[i] += a * vp
            for j in range(nx):
                Qux[i, j] += a * VF[p, j]
            for j in range(nu):
                Quu[i, j] += a * VFu[p, j]


@kernel(inline="always")
def q_terms_sie(fxs, fus, k, dt, Vx, Vxx, lx, lu, lxx, luu, lux, W, Z, z, ZM, W1M, T, ZC, Qx, Qu, Qxx, Quu, Qux):
    """``q_terms`` (knot k of the stacks) for the Jacobians of the semi-implicit
    Euler step of time step dt, whose structure halves the products.

    With M = fx[n:] = [dt da/dq, I + dt da/dv] and Cu = fu[n:] = dt M^-1 B, fx = E + S M
    and fu = S Cu, where E = [[I, 0], [0, 0]] and S = [dt I; I].  With W = Vxx S
    (W1, W2 its row blocks), Z = S'Vxx S = dt W1 + W2 and z = S'Vx:
        Qx = lx + [Vx_1; 0] + M'z,      Qu = lu + Cu'z,
        Qxx = lxx + [[V11, 0], [0, 0]] + [[W1 M], [0]] + [[W1 M], [0]]' + M'Z M,
        Qux = lux + Cu'([W1', 0] + Z M),  Quu = luu + Cu'Z Cu.
    W [nx, n], Z [n, n], z [n], ZM, W1M, T [n, nx], ZC [n, nu]: scratch.
    """
    nx, nu = fus.shape[1], fus.shape[2]
    n = nx // 2
    for i in range(nu):
        Qu[i] = lu[k, i]
        for j in range(nx):
            Qux[i, j] = lux[k, i, j]
        for j in range(nu):
            Quu[i, j] = luu[k, i, j]
    for i in range(nx):
        for j in range(n):
            W[i, j] = dt * Vxx[i, j] + Vxx[i, n + j]
    for i in range(n):
        z[i] = dt * Vx[i] + Vx[n + i]
        for j in range(n):
            Z[i, j] = dt * W[i, j] + W[n + i, j]
    # ZM = Z M, W1M = W1 M  (n x nx)
    for i in range(n):
        for j in range(nx):
            ZM[i, j] = 0.0
            W1M[i, j] = 0.0
        for p in range(n):
            a = Z[i, p]
            c = W[i, p]
            for j in range(nx):
                m = fxs[k, n + p, j]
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
            a = fxs[k, n + p, i]
            Qx[i] += a * zp
            for j in range(nx):
                Qxx[i, j] += a * ZM[p, j]
    # T = [W1', 0] + Z M ; ZC = Z Cu
    for i in range(n):
        for j in range(nx):
            T[i, j] = ZM[i, j] + (W[j, i] if j < n else 0.0)
        for j in range(nu):
            s = 0.0
            for p in range(n):
                s += Z[i, p] * fus[k, n + p, j]
            ZC[i, j] = s
    for p in range(n):
        zp = z[p]
        for i in range(nu):
            a = fus[k, n + p, i]
            Qu[i] += a * zp
            for j in range(nx):
                Qux[i, j] += a * T[p, j]
            for j in range(nu):
                Quu[i, j] += a * ZC[p, j]


@kernel
def q_terms_lq(A, B, Q, R, Vxx, AB, VAB, H, Qxx, Quu, Qux):
    """``q_terms`` of a quadratic cost (lxx = Q, luu = R, lx = lu = lux = 0) with
    Vx = 0 (so Qx = Qu = 0): with F = [A, B], H = F'Vxx F (two BLAS products) holds
    Qxx - Q = A'Vxx A, Qux = B'Vxx A and Quu - R = B'Vxx B.  AB [nx, nx+nu],
    VAB [nx, nx+nu], H [nx+nu, nx+nu]: scratch."""
    nx, nu = B.shape
    for i in range(nx):
        for j in range(nx):
            AB[i, j] = A[i, j]
        for j in range(nu):
            AB[i, nx + j] = B[i, j]
    np.dot(Vxx, AB, VAB)
    np.dot(AB.T, VAB, H)
    for i in range(nx):
        for j in range(nx):
            Qxx[i, j] = Q[i, j] + H[i, j]
    for i in range(nu):
        for j in range(nx):
            Qux[i, j] = H[nx + i, j]
        for j in range(nu):
            Quu[i, j] = R[i, j] + H[nx + i, nx + j]


@kernel(inline="always")
def regularise(Quu, reg):
    """Quu <- (Quu + Quu')/2 + reg I, in place."""
    for i in range(Quu.shape[0]):
        Quu[i, i] += reg
        for j in range(i):
            v = 0.5 * (Quu[i, j] + Quu[j, i])
            Quu[i, j] = v
            Quu[j, i] = v


@kernel(inline="always")
def riccati_gains(Qux, L, idx, nf, K, X):
    """K [nu, nx] = -Quu_ff^-1 Qux_f on the free controls idx[:nf] (L the
    Cholesky factor of Quu on them), 0 on the others; X [nu, nx]: scratch.

    Each column is ``cholesky_solve``'s substitution, operation for operation;
    the columns go together (the divisions of a row pipelined across them).
    """
    nu, nx = K.shape
    M = K if nf == nu else X  # every control free: idx[:nf] = 0 .. nu-1, solve in K
    for a in range(nf):
        for j in range(nx):
            M[a, j] = -Qux[idx[a], j]
    for i in range(nf):
        for p in range(i):
            c = L[i, p]
            for j in range(nx):
                M[i, j] -= c * M[p, j]
        d = L[i, i]
        for j in range(nx):
            M[i, j] /= d
    for i in range(nf - 1, -1, -1):
        for p in range(i + 1, nf):
            c = L[p, i]
            for j in range(nx):
                M[i, j] -= c * M[p, j]
        d = L[i, i]
        for j in range(nx):
            M[i, j] /= d
    if nf < nu:
        for i in range(nu):
            for j in range(nx):
                K[i, j] = 0.0
        for a in range(nf):
            for j in range(nx):
                K[idx[a], j] = X[a, j]


@kernel(inline="always")
def riccati_value(Qx, Qu, Qxx, Qux, K, reg, Vx, Vxx, VF):
    """The value at the knot (Crocoddyl's update): Vx = Qx + K'Qu, Vxx = Qxx +
    Qux'K, symmetrised, + reg I; VF [nx, nx]: scratch."""
    nu, nx = K.shape
    for i in range(nx):
        s = Qx[i]
        for a in range(nu):
            s += K[a, i] * Qu[a]
        Vx[i] = s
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


@kernel(inline="always")
def riccati(As, Bs, Qs, Rs, Qf, Ks, Ss, Ls):
    """The Riccati recursion of sum_{k<N} (x'Q_k x + u'R_k u) + x_N' Qf x_N
    under x+ = A_k x + B_k u, backward from S_N = Qf: the module's knot
    recursion with lx = lu = 0, lxx = Q_k, luu = R_k, lux = 0, reg = 0.

    Args:
        As [N or 1, nx, nx], Bs [N or 1, nx, nu], Qs [N or 1, nx, nx],
        Rs [N or 1, nu, nu] (one matrix: the same at every knot), Qf [nx, nx].
        Ks [N, nu, nx]: receives the gains of du = K dx (u = -(-K) x).
        Ss [N+1, nx, nx] or [0, nx, nx]: receives S_k (the cost-to-go x'S_k x), if it has rows.
        Ls [N, nu, nu]: receives the lower Cholesky factor of R_k + B_k'S_{k+1} B_k.

    Returns:
        False if some R_k + B_k'S_{k+1}B_k is not positive definite (or not finite);
        Ks, Ss, Ls are then written only for the knots after it.
    """
    N, nu, nx = Ks.shape
    Vx = np.zeros(nx)  # stays 0: no linear terms
    Vxx = Qf.copy()
    AB, VAB, H, VF = np.empty((nx, nx + nu)), np.empty((nx, nx + nu)), np.empty((nx + nu, nx + nu)), np.empty((nx, nx))
    Qx, Qu, Qux = np.zeros(nx), np.zeros(nu), np.empty((nu, nx))
    Qxx, Quu = np.empty((nx, nx)), np.empty((nu, nu))
    idx = np.arange(nu)
    X = np.empty((nu, nx))
    if Ss.shape[0] > 0:
        Ss[N] = Vxx
    for k in range(N - 1, -1, -1):
        A = As[k if As.shape[0] > 1 else 0]
        B = Bs[k if Bs.shape[0] > 1 else 0]
        Q = Qs[k if Qs.shape[0] > 1 else 0]
        R = Rs[k if Rs.shape[0] > 1 else 0]
        q_terms_lq(A, B, Q, R, Vxx, AB, VAB, H, Qxx, Quu, Qux)
        regularise(Quu, 0.0)
        L = Ls[k]
        for i in range(nu):
            for j in range(nu):
                L[i, j] = 0.0
        if not cholesky(Quu, idx, nu, L):
            return False
        riccati_gains(Qux, L, idx, nu, Ks[k], X)
        riccati_value(Qx, Qu, Qxx, Qux, Ks[k], 0.0, Vx, Vxx, VF)
        if Ss.shape[0] > 0:
            Ss[k] = Vxx
    return True
