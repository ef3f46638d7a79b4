"""Compiled (numba) kernel of ``stack.constraints``: the rows g and their
Jacobians G of a ``ConstraintSet`` at every knot of a trajectory, in one pass.

At each knot the points are placed from the frames' origins,
p = A p_frames (+ R_WF offset), with their Jacobians dp/dq = A J_frames
(+ d(R_WF offset)/dq), into scratch arrays allocated once per call; then each
row is written whole (every column of G, zeros included):

    velocity      g = sign v_i - limit             G[nq + i] = sign
    half-space    g = n' p - d                      G[:nq] = n' dp/dq
    clearance     g = (r + margin) - |p - c|        G[:nq] = -u' dp/dq,
                  u = (p - c) / |p - c|, or +z where p = c
"""

from __future__ import annotations

import math

import numpy as np

from armstack.models._jit import kernel


@kernel
def constraint_rows(xs, nq, Pf, Jf, Ro, JRo, offsets, A, jacobians,
                    vel_rows, vel_joint, vel_sign, vel_limit,
                    hs_rows, hs_point, hs_normal, hs_d,
                    cl_rows, cl_point, cl_center, cl_reach, g, G):
    """Fill g [K, m] and, with ``jacobians``, G [K, m, nx] at the states xs [K, nx].

    Args:
        xs: [K, nx] states [q, v].
        nq: number of positions (the v columns start there).
        Pf: [K, nf, 3] world origins of the frames (m); read only where there
            are half-space or clearance rows.
        Jf: [K, nf, 3, nv] their dp/dq; read only with ``jacobians``.
        Ro, JRo: [K, n_points, 3] and [K, n_points, 3, nv] the offsets' terms
            R_WF offset and their dp/dq; read only with ``offsets`` (JRo only
            with ``jacobians`` too).
        offsets: whether to add Ro (and JRo).
        A: [n_points, nf] the points' weights on the frame origins.
        jacobians: whether to fill G (else G is not touched).
        vel_rows, vel_joint, vel_sign, vel_limit: the velocity rows: row index,
            joint, ±1 and limit (rad/s).
        hs_rows, hs_point, hs_normal, hs_d: the half-space rows: row index,
            point, unit normal [., 3] and offset d (m).
        cl_rows, cl_point, cl_center, cl_reach: the clearance rows: row index,
            point, sphere centre [., 3] (m) and radius + margin (m).
        g: [K, m] output.
        G: [K, m, nx] output (any shape without ``jacobians``).
    """
    K, nx = xs.shape
    n, nf = A.shape
    nv = Jf.shape[3]
    points = hs_rows.shape[0] > 0 or cl_rows.shape[0] > 0
    # A's non-zeros, point by point (a point lies on one or two frames).
    count = np.zeros(n, dtype=np.int64)
    frame = np.empty((n, nf), dtype=np.int64)
    weight = np.empty((n, nf))
    for i in range(n):
        for f in range(nf):
            if A[i, f] != 0.0:
                frame[i, count[i]] = f
                weight[i, count[i]] = A[i, f]
                count[i] += 1
    P = np.empty((n, 3))
    JP = np.empty((n, 3, nv))
    for k in range(K):
        if points:
            for i in range(n):
                for c in range(3):
                    s = Ro[k, i, c] if offsets else 0.0
                    for t in range(count[i]):
                        s += weight[i, t] * Pf[k, frame[i, t], c]
                    P[i, c] = s
                if jacobians:
                    JPi = JP[i]
                    if offsets:
                        JPi[:, :] = JRo[k, i]
                    else:
                        JPi[:, :] = 0.0
                    for t in range(count[i]):
                        a = weight[i, t]
                        Jkf = Jf[k, frame[i, t]]
                        for c in range(3):
                            for b in range(nv):
                                JPi[c, b] += a * Jkf[c, b]
        if jacobians:
            G[k] = 0.0
        for t in range(vel_rows.shape[0]):
            r, col, sgn = vel_rows[t], nq + vel_joint[t], vel_sign[t]
            g[k, r] = sgn * xs[k, col] - vel_limit[t]
            if jacobians:
                G[k, r, col] = sgn
        for t in range(hs_rows.shape[0]):
            r, j = hs_rows[t], hs_point[t]
            n0, n1, n2 = hs_normal[t, 0], hs_normal[t, 1], hs_normal[t, 2]
            g[k, r] = n0 * P[j, 0] + n1 * P[j, 1] + n2 * P[j, 2] - hs_d[t]
            if jacobians:
                Gr, JPj = G[k, r], JP[j]
                for b in range(nv):
                    Gr[b] = n0 * JPj[0, b] + n1 * JPj[1, b] + n2 * JPj[2, b]
        for t in range(cl_rows.shape[0]):
            r, j = cl_rows[t], cl_point[t]
            d0 = P[j, 0] - cl_center[t, 0]
            d1 = P[j, 1] - cl_center[t, 1]
            d2 = P[j, 2] - cl_center[t, 2]
            dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            g[k, r] = cl_reach[t] - dist
            if jacobians:
                if dist > 0.0:
                    u0, u1, u2 = d0 / dist, d1 / dist, d2 / dist
                else:  # at the centre: no gradient, the +z direction
                    u0, u1, u2 = 0.0, 0.0, 1.0
                Gr, JPj = G[k, r], JP[j]
                for b in range(nv):
                    Gr[b] = -(u0 * JPj[0, b] + u1 * JPj[1, b] + u2 * JPj[2, b])


@kernel
def chord_rows(Pa, Ja, Pda, dPda, B, point, center, reach, half, rows, nq, jacobians, g, G):
    """The rows of ``SphereClearance.between_knots`` (``ConstraintSet._between_knots``)
    from the anchors' kinematics at every knot (``CompiledModel.point_velocities_along``:
    Pa, Pda [K, na, 3], Ja, dPda [K, na, 3, nv]) and the points' weights on them,
    B [n_points, na]: for row t (row index rows[t], point point[t], centre
    center[t], reach = r + margin, half = dt/2), with p, pdot, J, dpdot/dq the
    point's,

        g = sqrt(reach² + half² |pdot|²) - |p - c|,
        G[:nq] = half² pdot' dpdot/dq / s - u' J,   G[nq:] = half² pdot' J / s.
    """
    K, na = Pa.shape[0], Pa.shape[1]
    nv = Ja.shape[3]
    p = np.empty(3)
    pd = np.empty(3)
    Jp = np.empty((3, nv))
    dJp = np.empty((3, nv))
    for k in range(K):
        for t in range(rows.shape[0]):
            j, r = point[t], rows[t]
            for c in range(3):
                p[c] = 0.0
                pd[c] = 0.0
            if jacobians:
                Jp[:, :] = 0.0
                dJp[:, :] = 0.0
            for a in range(na):
                w = B[j, a]
                if w == 0.0:
                    continue
                for c in range(3):
                    p[c] += w * Pa[k, a, c]
                    pd[c] += w * Pda[k, a, c]
                    if jacobians:
                        for b in range(nv):
                            Jp[c, b] += w * Ja[k, a, c, b]
                            dJp[c, b] += w * dPda[k, a, c, b]
            d0, d1, d2 = p[0] - center[t, 0], p[1] - center[t, 1], p[2] - center[t, 2]
            dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            h2 = half[t] * half[t]
            s = math.sqrt(reach[t] * reach[t] + h2 * (pd[0] * pd[0] + pd[1] * pd[1] + pd[2] * pd[2]))
            g[k, r] = s - dist
            if not jacobians:
                continue
            if dist > 0.0:
                u0, u1, u2 = d0 / dist, d1 / dist, d2 / dist
            else:  # at the centre: no gradient, the +z direction
                u0, u1, u2 = 0.0, 0.0, 1.0
            c0, c1, c2 = h2 * pd[0] / s, h2 * pd[1] / s, h2 * pd[2] / s
            for b in range(nv):
                Jb = c0 * Jp[0, b] + c1 * Jp[1, b] + c2 * Jp[2, b]
                G[k, r, b] = c0 * dJp[0, b] + c1 * dJp[1, b] + c2 * dJp[2, b] \
                    - (u0 * Jp[0, b] + u1 * Jp[1, b] + u2 * Jp[2, b])
                G[k, r, nq + b] = Jb
