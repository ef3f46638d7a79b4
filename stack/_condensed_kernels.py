"""Compiled (numba) kernels of the dense QP (``stack.qp``): the condensing and the
Riccati factorisation documented there, as a few block products per knot
instead of ~100 small numpy calls per horizon."""

from __future__ import annotations

import math

import numpy as np

from armstack.models._jit import kernel
from armstack.models._numerics import lower_inverse_t, riccati


@kernel
def condense(As, Bs, Q, R, P):
    """Su [N*nx, N*nu] and H [N*nu, N*nu] (symmetric) of the horizon.

    Forward: Su_1 = [B_0, 0 ..], Su_{k+1} = A_k Su_k + [0 .. B_k .. 0] (row block k
    of the result is knot k+1).  Backward: Lam_N = P Su_N, Lam_k = Q Su_k +
    A_k' Lam_{k+1}; row block j of H is B_j' Lam_{j+1} (+ R on the diagonal block).
    """
    N, nx, nu = Bs.shape
    nU = N * nu
    Su = np.zeros((N, nx, nU))
    Su[0, :, :nu] = Bs[0]
    for k in range(1, N):
        c = k * nu
        Su[k, :, :c] = As[k] @ np.ascontiguousarray(Su[k - 1, :, :c])
        Su[k, :, c : c + nu] = Bs[k]
    H = np.empty((nU, nU))
    Lam = P @ Su[N - 1]
    for j in range(N - 1, -1, -1):
        a = j * nu
        # Upper part of row block j only; the lower part is mirrored below.
        H[a : a + nu, a:] = Bs[j].T @ np.ascontiguousarray(Lam[:, a:])
        H[a : a + nu, a : a + nu] += R
        if j > 0:
            Lam_next = As[j].T @ Lam
            Lam_next[:, :a] += Q @ np.ascontiguousarray(Su[j - 1, :, :a])
            Lam = Lam_next
    for i in range(nU):
        for m in range(i):
            H[i, m] = H[m, i]
    return Su.reshape(N * nx, nU), H


@kernel
def factor(As, Bs, Qs, R, P):
    """The LDP factor of the condensed Hessian by the backward Riccati recursion
    (``models._numerics.riccati``, as ``stack.lqr.finite_horizon``), with stage
    weights Qs [1 or N, nx, nx] (one Q for every knot, or Q_k of knots 0..N-1):

        S_N = P;  Hh_k = R + B_k' S_{k+1} B_k = L_k L_k';  K_k = Hh_k^-1 B_k' S_{k+1} A_k;
        S_k = Q_k + A_k' S_{k+1} A_k - (B_k' S_{k+1} A_k)' K_k.
  With v_k = L_k' (du_k + K_k dx_k)
    the quadratic part of the cost is 1/2 |v|^2 (completing the squares,
    x0 = 0), so v = G U with G block lower triangular, H = G' G; G^-1 is the
    closed-loop response du_k = L_k^-T v_k - K_k dx_k, dx_{k+1} = A_k dx_k + B_k du_k
    to v, computed forward.

    Returns:
        (Ginv [N*nu, N*nu]: U = Ginv v, Scl [N*nx, N*nu]: X = [dx_1 .. dx_N] = Scl v
        (zero x0, c), ok: every Hh_k was positive definite and the result finite).
    """
    N, nx, nu = Bs.shape
    nU = N * nu
    nK = np.empty((N, nu, nx))  # -K_k
    Ls = np.empty((N, nu, nu))
    Rs = np.ascontiguousarray(R).reshape(1, nu, nu)
    if not riccati(As, Bs, Qs, Rs, P, nK, np.empty((0, nx, nx)), Ls):
        return np.zeros((nU, nU)), np.zeros((N * nx, nU)), False
    Acl = np.empty((N, nx, nx))
    LiT = np.empty((N, nu, nu))
    for k in range(N):
        lower_inverse_t(Ls[k], nu, LiT[k])
        np.dot(Bs[k], nK[k], Acl[k])
        Acl[k] += As[k]
    Ginv = np.zeros((nU, nU))
    Scl = np.zeros((N, nx, nU))
    for k in range(N):
        a = k * nu
        if k > 0:  # from dx_k's response to v_0 .. v_{k-1} (Scl[k-1, :, :a]), row by row: contiguous inner loops
            X = Scl[k - 1]
            for i in range(nu):
                G = Ginv[a + i]
                for p in range(nx):
                    c, Xp = nK[k, i, p], X[p]
                    for j in range(a):
                        G[j] += c * Xp[j]
            for i in range(nx):
                Sk = Scl[k, i]
                for p in range(nx):
                    c, Xp = Acl[k, i, p], X[p]
                    for j in range(a):
                        Sk[j] += c * Xp[j]
        Ginv[a : a + nu, a : a + nu] = LiT[k]
        Scl[k, :, a : a + nu] = Bs[k] @ LiT[k]
    return Ginv, Scl.reshape(N * nx, nU), math.isfinite(np.sum(Scl) + np.sum(Ginv))


@kernel
def linear_term(As, Bs, cs, Qs, R, P, x0, rx, ru, lx):
    """Free response xf [N+1, nx] and linear cost term g [N*nu] of the condensed QP.

    Stage weights Qs [1 or N, nx, nx] (``factor``), lx [N+1, nx] linear state
    terms (the cost's lx_k' dx_k; zeros without).  xf_0 = x0, xf_{k+1} = A_k xf_k + c_k;
    g = Su' (Qb (xf - rX) + lX) - Rb rU by lam_N = P (xf_N - rx_N) + lx_N,
    lam_k = Q_k (xf_k - rx_k) + lx_k + A_k' lam_{k+1}, g_j = B_j' lam_{j+1} - R ru_j.
    """
    N, nx, nu = Bs.shape
    xf = np.empty((N + 1, nx))
    xf[0] = x0
    for k in range(N):
        for i in range(nx):
            t = cs[k, i]
            for j in range(nx):
                t += As[k, i, j] * xf[k, j]
            xf[k + 1, i] = t
    g = np.empty(N * nu)
    lam = np.empty(nx)
    tmp = np.empty(nx)
    one_q = Qs.shape[0] == 1
    for i in range(nx):
        t = lx[N, i]
        for m in range(nx):
            t += P[i, m] * (xf[N, m] - rx[N, m])
        lam[i] = t
    for j in range(N - 1, -1, -1):
        for r in range(nu):
            t = 0.0
            for i in range(nx):
                t += Bs[j, i, r] * lam[i]
            for c in range(nu):
                t -= R[r, c] * ru[j, c]
            g[j * nu + r] = t
        if j > 0:
            Q = Qs[0 if one_q else j]
            for i in range(nx):
                t = lx[j, i]
                for m in range(nx):
                    t += Q[i, m] * (xf[j, m] - rx[j, m]) + As[j, m, i] * lam[m]
                tmp[i] = t
            lam[:] = tmp
    return xf, g


# Codes of ``step_vectors``.
OK, NON_FINITE, BAD_BOUND, CROSSED, UNBOUNDED_ENTRY, BEYOND_INFINITY = 0, 1, 2, 3, 4, 5


@kernel
def _check_bounds(lo, hi, bounded, check_pattern):
    """(code, entry) of the first bad entry of flattened bounds: NaN or an infinity
    on the wrong side (BAD_BOUND), lower > upper (CROSSED), a finite bound where
    ``bounded`` is False (UNBOUNDED_ENTRY, if ``check_pattern``); (OK, -1) if none."""
    for q in range(lo.shape[0]):
        a, b = lo[q], hi[q]
        if math.isnan(a) or math.isnan(b) or a == math.inf or b == -math.inf:
            return BAD_BOUND, q
        if a > b:
            return CROSSED, q
        if check_pattern and not bounded[q] and (math.isfinite(a) or math.isfinite(b)):
            return UNBOUNDED_ENTRY, q
    return OK, -1


@kernel
def step_vectors(As, Bs, cs, Qs, R, P, x0, rx, ru, lx, Ginv, u_lo, u_hi, u_sel, u_bounded, x_lo, x_hi, x_sel,
                 x_bounded, check_bounds, infinity):
    """One step's DAQP data in the LDP variables v (U = Ginv v).

    ``linear_term``'s xf and g (stage weights Qs, linear terms lx), then f = Ginv' g and the bounds of the rows:
    torque rows (entries ``u_sel`` of the flattened [N*nu] bounds) first, then
    state rows (entries ``x_sel`` of the flattened [N*nx] bounds of knots
    1..N, less the free response), clipped to +-``infinity``.  With
    ``check_bounds`` the bounds are checked first (``_check_bounds``, the
    pattern against ``u_bounded`` / ``x_bounded``).

    Returns:
        (xf [N+1, nx], f [N*nu], upper [m], lower [m], code, index): code OK;
        NON_FINITE (inputs, xf or f not finite); BAD_BOUND, CROSSED,
        UNBOUNDED_ENTRY with index = the flattened entry, +N*nu for state
        bounds; BEYOND_INFINITY with index = the row whose lower bound is >=
        ``infinity`` or upper bound <= -``infinity`` (it cannot be met).
    """
    N, nx, nu = Bs.shape
    mu, mx = u_sel.shape[0], x_sel.shape[0]
    f = np.empty(N * nu)
    up = np.empty(mu + mx)
    lo = np.empty(mu + mx)
    xf = np.empty((N + 1, nx))
    if check_bounds:
        code, q = _check_bounds(u_lo, u_hi, u_bounded, True)
        if code == OK:
            code, q = _check_bounds(x_lo, x_hi, x_bounded, True)
            q += N * nu
        if code != OK:
            return xf, f, up, lo, code, q
    if not (math.isfinite(np.sum(x0)) and math.isfinite(np.sum(rx)) and math.isfinite(np.sum(ru))
            and math.isfinite(np.sum(cs)) and math.isfinite(np.sum(lx))):
        return xf, f, up, lo, NON_FINITE, -1
    xf, g = linear_term(As, Bs, cs, Qs, R, P, x0, rx, ru, lx)
    # f = Ginv' g; Ginv is block lower triangular: row block k has columns < (k+1) nu.
    for c in range(N * nu):
        f[c] = 0.0
    for r in range(N * nu):
        gr = g[r]
        for c in range((r // nu + 1) * nu):
            f[c] += Ginv[r, c] * gr
    if not (math.isfinite(np.sum(xf)) and math.isfinite(np.sum(f))):
        return xf, f, up, lo, NON_FINITE, -1
    for i in range(mu):
        q = u_sel[i]
        lo[i] = u_lo[q]
        up[i] = u_hi[q]
    for i in range(mx):
        q = x_sel[i]
        k, j = q // nx, q % nx
        lo[mu + i] = x_lo[q] - xf[k + 1, j]
        up[mu + i] = x_hi[q] - xf[k + 1, j]
    for i in range(mu + mx):
        if lo[i] >= infinity or up[i] <= -infinity:
            return xf, f, up, lo, BEYOND_INFINITY, i
        lo[i] = max(lo[i], -infinity)
        up[i] = min(up[i], infinity)
    return xf, f, up, lo, OK, -1


@kernel
def _activity(val, lo, hi, rtol):
    """-1 / +1 where ``val`` is within rtol (1 + |bound|) of (or beyond) its finite lower / upper bound."""
    if math.isfinite(lo) and val <= lo + rtol * (1.0 + abs(lo)):
        return -1
    if math.isfinite(hi) and val >= hi - rtol * (1.0 + abs(hi)):
        return 1
    return 0


@kernel
def solution(Ginv, Scl, v, xf, Qs, R, P, rx, ru, lx, u_lo, u_hi, x_lo, x_hi, x_sel, soft, rho, rho1, rtol):
    """The step's solution from DAQP's v.

    U = Ginv v, X_0 = xf_0, X_{1..N} = Scl v + xf_{1..N}; the slack of a soft
    row is its bound violation; the objective is the QP's in the scaling of
    ``stack.mpc`` (OSQP's 1/2 z'Pz + q'z over dx_0 .. dx_N, du, s), with the
    stage weights Qs [1 or N, nx, nx] and linear state terms lx [N+1, nx].

    Returns:
        (U [N, nu], X [N+1, nx], slack [N, nx], objective, u_active [N, nu],
        x_active [N, nx]) with the activity of ``_activity``.
    """
    N1, nx = xf.shape
    N = N1 - 1
    nu = ru.shape[1]
    nU = N * nu
    U = np.zeros((N, nu))
    Uf = U.reshape(nU)
    for r in range(nU):
        t = 0.0
        for c in range((r // nu + 1) * nu):
            t += Ginv[r, c] * v[c]
        Uf[r] = t
    X = np.empty((N + 1, nx))
    X[0] = xf[0]
    for k in range(N):
        for i in range(nx):
            row = k * nx + i
            t = xf[k + 1, i]
            for c in range((k + 1) * nu):
                t += Scl[row, c] * v[c]
            X[k + 1, i] = t
    obj = 0.0
    one_q = Qs.shape[0] == 1
    for k in range(N + 1):
        W = P if k == N else Qs[0 if one_q else k]
        for i in range(nx):
            t = 0.0
            for m in range(nx):
                t += W[i, m] * X[k, m]
            obj += (0.5 * X[k, i] - rx[k, i]) * t + lx[k, i] * X[k, i]
    for k in range(N):
        for i in range(nu):
            t = 0.0
            for m in range(nu):
                t += R[i, m] * U[k, m]
            obj += (0.5 * U[k, i] - ru[k, i]) * t
    u_act = np.zeros((N, nu), dtype=np.int8)
    for k in range(N):
        for i in range(nu):
            q = k * nu + i
            u_act[k, i] = _activity(U[k, i], u_lo[q], u_hi[q], rtol)
    S = np.zeros((N, nx))
    x_act = np.zeros((N, nx), dtype=np.int8)
    for i in range(x_sel.shape[0]):
        q = x_sel[i]
        k, j = q // nx, q % nx
        val = X[k + 1, j]
        x_act[k, j] = _activity(val, x_lo[q], x_hi[q], rtol)
        if soft:
            s = max(0.0, x_lo[q] - val, val - x_hi[q])
            S[k, j] = s
            obj += 0.5 * rho * s * s + rho1 * s
    return U, X, S, obj, u_act, x_act


@kernel
def knot_matrix(G, rows, n_knot, Scl, out, start):
    """The LDP rows of the knot rows ``rows`` (flat indices k n_knot + j into
    G [N, n_knot, nx]) written to out[start + s] = G_k[j] Scl_k for slot s, and
    zeros in the remaining slots of ``out`` (knot k's rows Scl_k [nx, N nu] of
    Scl [N nx, N nu]: only its first (k + 1) nu columns are non-zero)."""
    nx = G.shape[2]
    n = out.shape[1]
    nu = n // G.shape[0]
    for s in range(rows.shape[0]):
        k, j = rows[s] // n_knot, rows[s] % n_knot
        o = out[start + s]
        o[:] = 0.0
        width = (k + 1) * nu
        for i in range(nx):
            gi = G[k, j, i]
            if gi != 0.0:
                r = k * nx + i
                for c in range(width):
                    o[c] += gi * Scl[r, c]
    for s in range(start + rows.shape[0], out.shape[0]):
        out[s, :] = 0.0


@kernel
def working_rows(G, h, guess, screen, warm):
    """Row screening: the flat indices k n_knot + j (ascending) of the knot rows
    G_k[j] dx <= h_k[j] (G [N, n_knot, nx], h [N, n_knot]) within ``screen`` of
    their bound at dx = guess_k (guess [N, nx]): G_k[j] guess_k - h_k[j] >=
    -screen |G_k[j]|, or marked in ``warm`` [N n_knot] (active in the warm start)."""
    N, m, nx = G.shape
    out = np.empty(N * m, dtype=np.int64)
    n = 0
    for k in range(N):
        for j in range(m):
            r = k * m + j
            if warm[r]:
                out[n] = r
                n += 1
                continue
            hk = h[k, j]
            if not hk < math.inf:
                continue
            val, sq = -hk, 0.0
            for i in range(nx):
                gi = G[k, j, i]
                val += gi * guess[k, i]
                sq += gi * gi
            if val >= -screen * math.sqrt(sq):
                out[n] = r
                n += 1
    return out[:n]


@kernel
def _marked(sense, lam, use_lam, active_bit, lower_bit):
    """A row's DAQP sense, marked active (at its lower bound where lam < 0) with
    ``use_lam`` and a nonzero finite multiplier lam."""
    if use_lam and lam != 0.0 and math.isfinite(lam):
        sense |= active_bit
        if lam < 0.0:
            sense |= lower_bit
    return sense


@kernel
def slot_sense(full_sense, knot_pos, W, lam_full, use_lam, nf, n_qp, active_bit, lower_bit):
    """DAQP's sense of its n_qp rows: the nf fixed rows, then the working rows W
    (flat knot rows; their full-layout rows nf + knot_pos[W]), then empty slots;
    with ``use_lam``, rows with a nonzero multiplier in lam_full (full layout)
    marked active (and at the lower bound where negative)."""
    sense = np.zeros(n_qp, dtype=np.intc)
    for i in range(nf):
        sense[i] = _marked(full_sense[i], lam_full[i], use_lam, active_bit, lower_bit)
    for s in range(W.shape[0]):
        q = nf + knot_pos[W[s]]
        sense[nf + s] = _marked(full_sense[q], lam_full[q], use_lam, active_bit, lower_bit)
    return sense


@kernel
def knot_check(G, X1, h, tol, W, screened):
    """The knot rows at the solution: values G_k[j] dx_k - h_k[j] [N, n_knot]
    (X1 [N, nx] = dx_1..N; -inf where h = +inf), and, with ``screened``, the
    flat indices of the rows not in W (ascending flat indices) that fail:
    value > tol (1 + |h|)."""
    N, m, nx = G.shape
    values = np.empty((N, m))
    failed = np.empty(N * m, dtype=np.int64)
    in_qp = np.zeros(N * m, dtype=np.bool_)
    if screened:
        for s in range(W.shape[0]):
            in_qp[W[s]] = True
    else:
        in_qp[:] = True
    n = 0
    for k in range(N):
        for j in range(m):
            hk = h[k, j]
            if not hk < math.inf:
                values[k, j] = -math.inf
                continue
            val = -hk
            for i in range(nx):
                val += G[k, j, i] * X1[k, i]
            values[k, j] = val
            r = k * m + j
            if not in_qp[r] and val > tol * (1.0 + abs(hk)):
                failed[n] = r
                n += 1
    return values, failed[:n]


@kernel
def knot_bounds(G, h, xf, infinity):
    """The knot rows' bounds in the LDP variables, h_k - G_k xf_k [N, n_knot]
    (xf [N+1, nx], knots 1..N), and the first flat row whose G or h is not
    finite or a number (code 1), or whose bound is <= -``infinity`` (code 2):
    (bounds, code, row), code 0 and row -1 when all are usable."""
    N, m, nx = G.shape
    up = np.empty((N, m))
    for k in range(N):
        for j in range(m):
            t = h[k, j]
            if math.isnan(t):
                return up, 1, k * m + j
            for i in range(nx):
                gi = G[k, j, i]
                if not math.isfinite(gi):
                    return up, 1, k * m + j
                t -= gi * xf[k + 1, i]
            if not t > -infinity:  # nan, or a bound nothing meets
                return up, 2, k * m + j
            up[k, j] = t
    return up, 0, -1


@kernel
def fill_slots(G, W, Scl, M, nf, write_rows, k_up, up_fixed, lo_fixed, infinity, full_sense, knot_pos, lam_full,
               use_lam, active_bit, lower_bit):
    """DAQP's rows with the working knot rows W in the slots after the nf fixed
    rows of M: with ``write_rows`` their LDP rows (``knot_matrix``); always the
    bounds (upper, lower) and sense of every row (``slot_sense``), the fixed
    rows' bounds from up_fixed / lo_fixed, the slots' from k_up [N, n_knot]
    (clipped to +-``infinity``; empty slots: +-``infinity``)."""
    m = G.shape[1]
    n_qp = M.shape[0]
    if write_rows:
        knot_matrix(G, W, m, Scl, M, nf)
    up = np.empty(n_qp)
    lo = np.empty(n_qp)
    up[:nf] = up_fixed
    lo[:nf] = lo_fixed
    for s in range(nf, n_qp):
        up[s] = infinity
        lo[s] = -infinity
    for s in range(W.shape[0]):
        up[nf + s] = min(k_up[W[s] // m, W[s] % m], infinity)
    sense = slot_sense(full_sense, knot_pos, W, lam_full, use_lam, nf, n_qp, active_bit, lower_bit)
    return up, lo, sense


@kernel
def lam_layout(lam, W, knot_pos, nf, n_rows):
    """DAQP's multipliers of its rows (the nf fixed rows, then the working rows W
    in their slots) in the full row layout: zeros for the rows not given."""
    full = np.zeros(n_rows)
    full[:nf] = lam[:nf]
    for s in range(W.shape[0]):
        full[nf + knot_pos[W[s]]] = lam[nf + s]
    return full
