"""Compiled (numba) analytic derivatives of the forward dynamics along a
trajectory: ABA's qdd and its partial derivatives at every knot, in one call.

What ``pinocchio.computeABADerivatives`` gives knot by knot (``data.ddq``,
``ddq_dq``, ``ddq_dv``, ``Minv``), computed the way Pinocchio does for the
joints ``models._rbd_kernels`` takes (1-dof revolute and prismatic, in
Pinocchio's order, armature on the diagonal): qdd by the articulated-body
algorithm (``_rbd_kernels.aba``), then the RNEA derivatives at (q, v, qdd)
(Carpentier & Mansard 2018, Pinocchio's ``computeRNEADerivatives``, world
frame), and

    dqdd/dq = -M^-1 dtau/dq,   dqdd/dv = -M^-1 dtau/dv,   dqdd/dtau = M^-1,

M = dtau/da + diag(armature) by its Cholesky factor.  Spatial quantities
are 6-vectors [linear; angular] (Pinocchio's), in the world frame:

    forward (joint i, parent p):  S_i = X_i (axis),  ov_i = ov_p + S_i v_i,
        oa_i = oa_p + S_i qdd_i + ov_i x S_i v_i,  oa_gf_i = oa_i - [g; 0],
        Y_i = X* I_i X^-1,  h_i = Y_i ov_i,  f_i = Y_i oa_gf_i + ov_i x* h_i,
        dJ_i = ov_i x S_i,  dV_i = ov_p x S_i,  dA_i = oa_gf_p x S_i + ov_p x dV_i,
        dAv_i = dJ_i + dV_i,  dY_i = ov_i x* Y_i - Y_i ov_i x + [m -> m x* h_i]
    backward (i = n .. 1, subtree columns c..c+s):  Fa_i = Y_i S_i,
        M[c, c..] = S_i' Fa_..;  Fq_i = dY_i dV_i + Y_i dA_i;  T_i = dY_i' S_i;
        dtau/dq[j, c] = Fa_j' dA_i + T_j' dV_i (j > c),  dtau/dq[c, j] = S_i' Fq_j;
        Fq_i += S_i x* f_i;  Fv_i = dY_i S_i + Y_i dAv_i;  dtau/dv likewise;
        Y_p += Y_i,  dY_p += dY_i,  f_p += f_i

(the subtree of a joint is contiguous in Pinocchio's order; Y is applied and
summed as its 10 numbers -- mass, first moment, rotational inertia about the
origin -- and dY as its 15, ``_inertia_apply`` and ``_dinertia_apply``).  Tested against
Pinocchio on every shipped arm, damping and actuation included
(tests/models/test_rbd_derivatives.py).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from armstack.models import _rbd_kernels
from armstack.models._jit import SHARED_SOURCES, kernel
from armstack.models._numerics import sie_jacobians_fill
from armstack.models._rbd_kernels import (REVOLUTE, aba, aba_scratch, frame_points, place_all, point_jacobian,
                                         point_position)

# The kernels here call ABA and the joint placements of ``_rbd_kernels``: their
# cache entries are keyed on that module's source too (``_jit.kernel``).
_DEPS = (*SHARED_SOURCES, Path(_rbd_kernels.__file__))

__all__ = ["aba_derivatives_along", "gravity_derivatives_along", "sie_linearize_along", "subtree_sizes"]


def subtree_sizes(parent: np.ndarray) -> np.ndarray:
    """[nj] the number of joints in each joint's subtree (itself included; 0 for the universe)."""
    n = np.ones(len(parent), dtype=np.int64)
    n[0] = 0
    for i in range(len(parent) - 1, 0, -1):
        if parent[i] > 0:
            n[parent[i]] += n[i]
    return n


@kernel(inline="always", deps=_DEPS)
def _cross_motion(a, b, out):
    """out = a x b (motion on motion): [aw x bv + av x bw; aw x bw]."""
    av0, av1, av2, aw0, aw1, aw2 = a[0], a[1], a[2], a[3], a[4], a[5]
    bv0, bv1, bv2, bw0, bw1, bw2 = b[0], b[1], b[2], b[3], b[4], b[5]
    out[0] = aw1 * bv2 - aw2 * bv1 + av1 * bw2 - av2 * bw1
    out[1] = aw2 * bv0 - aw0 * bv2 + av2 * bw0 - av0 * bw2
    out[2] = aw0 * bv1 - aw1 * bv0 + av0 * bw1 - av1 * bw0
    out[3] = aw1 * bw2 - aw2 * bw1
    out[4] = aw2 * bw0 - aw0 * bw2
    out[5] = aw0 * bw1 - aw1 * bw0


@kernel(inline="always", deps=_DEPS)
def _cross_force(a, f, out):
    """out = a x* f (motion on force): [aw x fl; aw x fa + av x fl]."""
    av0, av1, av2, aw0, aw1, aw2 = a[0], a[1], a[2], a[3], a[4], a[5]
    fl0, fl1, fl2, fa0, fa1, fa2 = f[0], f[1], f[2], f[3], f[4], f[5]
    out[0] = aw1 * fl2 - aw2 * fl1
    out[1] = aw2 * fl0 - aw0 * fl2
    out[2] = aw0 * fl1 - aw1 * fl0
    out[3] = aw1 * fa2 - aw2 * fa1 + av1 * fl2 - av2 * fl1
    out[4] = aw2 * fa0 - aw0 * fa2 + av2 * fl0 - av0 * fl2
    out[5] = aw0 * fa1 - aw1 * fa0 + av0 * fl1 - av1 * fl0


@kernel(inline="always", deps=_DEPS)
def _inertia_apply(I, x, out):
    """out = Y x for the spatial inertia Y = [[m 1, -m[c]x], [m[c]x, Ib]] held as
    I = [m, m c (3), Ib's xx, xy, xz, yy, yz, zz] (Ib: the rotational inertia about
    the origin): [m x_l - mc x x_a; mc x x_l + Ib x_a], 42 flops where the 6 x 6
    product takes 72."""
    m, h0, h1, h2 = I[0], I[1], I[2], I[3]
    l0, l1, l2, a0, a1, a2 = x[0], x[1], x[2], x[3], x[4], x[5]
    out[0] = m * l0 - (h1 * a2 - h2 * a1)
    out[1] = m * l1 - (h2 * a0 - h0 * a2)
    out[2] = m * l2 - (h0 * a1 - h1 * a0)
    out[3] = h1 * l2 - h2 * l1 + I[4] * a0 + I[5] * a1 + I[6] * a2
    out[4] = h2 * l0 - h0 * l2 + I[5] * a0 + I[7] * a1 + I[8] * a2
    out[5] = h0 * l1 - h1 * l0 + I[6] * a0 + I[8] * a1 + I[9] * a2


@kernel(inline="always", deps=_DEPS)
def _dinertia(I, v, h, D):
    """D = the 15 numbers of dY = crf(v) Y - Y crm(v) + [m -> m x* h] (``_dinertia_apply``)
    for Y's 10 numbers I (``_inertia_apply``), the motion v and the momentum h = Y v.
    Its symmetric part crf(v) Y - Y crm(v) is the rate of an inertia moving with v:
    no mass, first moment hd = m v_l + w x mc, rotational inertia
    dIb = [w]x Ib - Ib [w]x - (mc v_l' + v_l mc') + 2 (v_l . mc) 1 (w = v_ang); then h."""
    m, c0, c1, c2 = I[0], I[1], I[2], I[3]
    l0, l1, l2, w0, w1, w2 = v[0], v[1], v[2], v[3], v[4], v[5]
    D[0] = m * l0 + (w1 * c2 - w2 * c1)
    D[1] = m * l1 + (w2 * c0 - w0 * c2)
    D[2] = m * l2 + (w0 * c1 - w1 * c0)
    i00, i01, i02, i11, i12, i22 = I[4], I[5], I[6], I[7], I[8], I[9]
    # G = [w]x Ib, then dIb = G + G' - (mc l' + l mc') + 2 (l . mc) 1
    g00, g01, g02 = -w2 * i01 + w1 * i02, -w2 * i11 + w1 * i12, -w2 * i12 + w1 * i22
    g10, g11, g12 = w2 * i00 - w0 * i02, w2 * i01 - w0 * i12, w2 * i02 - w0 * i22
    g20, g21, g22 = -w1 * i00 + w0 * i01, -w1 * i01 + w0 * i11, -w1 * i02 + w0 * i12
    lc = 2.0 * (l0 * c0 + l1 * c1 + l2 * c2)
    D[3] = 2.0 * g00 - 2.0 * c0 * l0 + lc
    D[4] = g01 + g10 - (c0 * l1 + l0 * c1)
    D[5] = g02 + g20 - (c0 * l2 + l0 * c2)
    D[6] = 2.0 * g11 - 2.0 * c1 * l1 + lc
    D[7] = g12 + g21 - (c1 * l2 + l1 * c2)
    D[8] = 2.0 * g22 - 2.0 * c2 * l2 + lc
    for r in range(6):
        D[9 + r] = h[r]


@kernel(inline="always", deps=_DEPS)
def _dinertia_apply(D, x, out, sign):
    """out = dY x (sign 1) or dY' x (sign -1) for dY held as D = [hd (3), dIb's xx, xy,
    xz, yy, yz, zz, h_lin (3), h_ang (3)]: an inertia's rate (``_dinertia``) plus the
    blocks [-h_lin]x (lin, ang), [-h_lin]x (ang, lin), [-h_ang]x (ang, ang)."""
    a0, a1, a2 = D[0] + sign * D[9], D[1] + sign * D[10], D[2] + sign * D[11]
    b0, b1, b2 = D[0] - sign * D[9], D[1] - sign * D[10], D[2] - sign * D[11]
    s0, s1, s2 = sign * D[12], sign * D[13], sign * D[14]
    l0, l1, l2, x0, x1, x2 = x[0], x[1], x[2], x[3], x[4], x[5]
    out[0] = -(a1 * x2 - a2 * x1)
    out[1] = -(a2 * x0 - a0 * x2)
    out[2] = -(a0 * x1 - a1 * x0)
    out[3] = b1 * l2 - b2 * l1 + D[3] * x0 + D[4] * x1 + D[5] * x2 - (s1 * x2 - s2 * x1)
    out[4] = b2 * l0 - b0 * l2 + D[4] * x0 + D[6] * x1 + D[7] * x2 - (s2 * x0 - s0 * x2)
    out[5] = b0 * l1 - b1 * l0 + D[5] * x0 + D[7] * x1 + D[8] * x2 - (s0 * x1 - s1 * x0)


@kernel(inline="always", deps=_DEPS)
def _dot6(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


@kernel(deps=_DEPS)
def _rnea_derivatives(parent, axis, kind, inertia, nsub, Rl, pl, v, a, g6, oR, op, S, ov, oa, dY, Yc, f, dV, dA, dAv, Fa,
                      Fq, Fv, T, W, tmp, tmp2, Sv, h, cv, cw, M, Tq, Tv):
    """The RNEA derivatives at (q, v, a), q's placements Rl, pl given
    (``place_all``): Tq = dtau/dq, Tv = dtau/dv, M = dtau/da without armature
    (upper triangle; zero outside the subtrees -- the caller resets them), by
    the module's recursion; g6 = [-g; 0].  The rest: scratch."""
    nj = parent.shape[0]
    # ---- forward: world placements, motions, inertias
    for i in range(1, nj):
        par = parent[i]
        for r in range(3):
            if par > 0:
                s = op[par, r]
                for c in range(3):
                    s += oR[par, r, c] * pl[i, c]
                op[i, r] = s
                for c in range(3):
                    oR[i, r, c] = oR[par, r, 0] * Rl[i, 0, c] + oR[par, r, 1] * Rl[i, 1, c] \
                        + oR[par, r, 2] * Rl[i, 2, c]
            else:
                op[i, r] = pl[i, r]
                for c in range(3):
                    oR[i, r, c] = Rl[i, r, c]
        w0 = oR[i, 0, 0] * axis[i, 0] + oR[i, 0, 1] * axis[i, 1] + oR[i, 0, 2] * axis[i, 2]
        w1 = oR[i, 1, 0] * axis[i, 0] + oR[i, 1, 1] * axis[i, 1] + oR[i, 1, 2] * axis[i, 2]
        w2 = oR[i, 2, 0] * axis[i, 0] + oR[i, 2, 1] * axis[i, 1] + oR[i, 2, 2] * axis[i, 2]
        p0, p1, p2 = op[i, 0], op[i, 1], op[i, 2]
        if kind[i] == REVOLUTE:  # S = [p x w; w]
            S[i, 0], S[i, 1], S[i, 2] = p1 * w2 - p2 * w1, p2 * w0 - p0 * w2, p0 * w1 - p1 * w0
            S[i, 3], S[i, 4], S[i, 5] = w0, w1, w2
        else:  # S = [w; 0]
            S[i, 0], S[i, 1], S[i, 2] = w0, w1, w2
            S[i, 3] = S[i, 4] = S[i, 5] = 0.0
        qd, qa = v[i - 1], a[i - 1]
        for r in range(6):
            Sv[r] = S[i, r] * qd
            ov[i, r] = (ov[par, r] if par > 0 else 0.0) + Sv[r]
        _cross_motion(ov[i], Sv, tmp)
        for r in range(6):  # oa holds oa_gf = oa - [g; 0]: the parent's has it already
            oa[i, r] = (oa[par, r] if par > 0 else g6[r]) + S[i, r] * qa + tmp[r]
        # Y: the body's inertia in the world frame, from its mass m, centre of
        # mass c and rotational inertia Ic about it (I = [[m, -m[c]x], [m[c]x, Ic - m[c]x[c]x]]):
        # c_w = R c + p, Ic_w = R Ic R'
        m = inertia[i, 0, 0]
        if m > 0.0:
            cl0, cl1, cl2 = inertia[i, 5, 1] / m, inertia[i, 3, 2] / m, inertia[i, 4, 0] / m
        else:
            cl0 = cl1 = cl2 = 0.0
        # Ic = I_ang,ang + m [c]x[c]x
        for r in range(3):
            for c in range(3):
                W[r, c] = inertia[i, 3 + r, 3 + c]
        cc = cl0 * cl0 + cl1 * cl1 + cl2 * cl2
        cv[0], cv[1], cv[2] = cl0, cl1, cl2
        for r in range(3):
            for c in range(3):
                W[r, c] += m * (cv[r] * cv[c] - (cc if r == c else 0.0))  # [c]x[c]x = c c' - |c|² I
        for r in range(3):  # W[3:, :3] = R Ic
            for c in range(3):
                W[3 + r, c] = oR[i, r, 0] * W[0, c] + oR[i, r, 1] * W[1, c] + oR[i, r, 2] * W[2, c]
        for r in range(3):
            cw[r] = oR[i, r, 0] * cl0 + oR[i, r, 1] * cl1 + oR[i, r, 2] * cl2 + op[i, r]
        cw0, cw1, cw2 = cw[0], cw[1], cw[2]
        ccw = cw0 * cw0 + cw1 * cw1 + cw2 * cw2
        # Y as its 10 numbers (``_inertia_apply``): m, m c_w, and the rotational inertia
        # about the origin Ib = Ic_w - m [c_w]x[c_w]x (its upper triangle); summed over
        # the subtree in the backward pass
        Yc[i, 0], Yc[i, 1], Yc[i, 2], Yc[i, 3] = m, m * cw0, m * cw1, m * cw2
        e = 4
        for r in range(3):
            for c in range(r, 3):
                icw = W[3 + r, 0] * oR[i, c, 0] + W[3 + r, 1] * oR[i, c, 1] + W[3 + r, 2] * oR[i, c, 2]
                Yc[i, e] = icw - m * (cw[r] * cw[c] - (ccw if r == c else 0.0))
                e += 1
        _inertia_apply(Yc[i], ov[i], h)
        _inertia_apply(Yc[i], oa[i], tmp)
        _cross_force(ov[i], h, tmp2)
        for r in range(6):
            f[i, r] = tmp[r] + tmp2[r]
        # dJ, dV, dA, dAv
        _cross_motion(ov[i], S[i], dAv[i])  # dJ (dAv = dJ + dV below)
        if par > 0:
            _cross_motion(ov[par], S[i], dV[i])
            _cross_motion(oa[par], S[i], dA[i])
            _cross_motion(ov[par], dV[i], tmp)
            for r in range(6):
                dA[i, r] += tmp[r]
                dAv[i, r] += dV[i, r]
        else:
            for r in range(6):
                dV[i, r] = 0.0
            _cross_motion(g6, S[i], dA[i])
        # dY = crf(ov) Y - Y crm(ov) + [m -> m x* h] as its 15 numbers (``_dinertia_apply``)
        _dinertia(Yc[i], ov[i], h, dY[i])
    # ---- backward
    for i in range(nj - 1, 0, -1):
        c0 = i - 1
        ns = nsub[i]
        par = parent[i]
        _inertia_apply(Yc[i], S[i], Fa[i])
        for j in range(c0, c0 + ns):
            M[c0, j] = _dot6(S[i], Fa[j + 1])
        _dinertia_apply(dY[i], dV[i], Fq[i], 1.0)
        _inertia_apply(Yc[i], dA[i], tmp)
        for r in range(6):
            Fq[i, r] += tmp[r]
        _dinertia_apply(dY[i], S[i], T[i], -1.0)  # T = dY' S
        for j in range(c0 + 1, c0 + ns):
            Tq[j, c0] = _dot6(Fa[j + 1], dA[i]) + _dot6(T[j + 1], dV[i])
        for j in range(c0, c0 + ns):
            Tq[c0, j] = _dot6(S[i], Fq[j + 1])
        _cross_force(S[i], f[i], tmp)
        for r in range(6):
            Fq[i, r] += tmp[r]
        _dinertia_apply(dY[i], S[i], Fv[i], 1.0)
        _inertia_apply(Yc[i], dAv[i], tmp)
        for r in range(6):
            Fv[i, r] += tmp[r]
        for j in range(c0 + 1, c0 + ns):
            Tv[j, c0] = _dot6(Fa[j + 1], dAv[i]) + _dot6(T[j + 1], S[i])
        for j in range(c0, c0 + ns):
            Tv[c0, j] = _dot6(S[i], Fv[j + 1])
        if par > 0:
            for r in range(10):
                Yc[par, r] += Yc[i, r]
            for r in range(15):
                dY[par, r] += dY[i, r]
            for r in range(6):
                f[par, r] += f[i, r]


@kernel(deps=_DEPS)
def aba_derivatives_along(parent, R_place, p_place, axis, kind, inertia, armature, gravity, nsub, qs, vs, taus,
                          given, qdd, dq, dv, Minv):
    """qdd [K, n] = ABA(q_k, v_k, tau_k) and its derivatives dq, dv, Minv
    [K, n, n] (dqdd/dq, dqdd/dv, dqdd/dtau) at the K knots qs, vs, taus [K, n]
    (see the module).  Returns whether every result is finite.  With
    ``given``, qdd is read, not written: the accelerations ABA gives at these
    knots (a rollout's), and ABA is not run again."""
    nv = qs.shape[1]
    return _derivatives(parent, R_place, p_place, axis, kind, inertia, armature, gravity, nsub, qs, vs, taus, given,
                        qdd, dq, dv, Minv, np.zeros(0, dtype=np.int64), np.zeros((0, 3)),
                        np.zeros((0, nv), dtype=np.bool_), np.zeros((0, 1, 3, nv)))


@kernel(deps=_DEPS)
def sie_linearize_along(parent, R_place, p_place, axis, kind, inertia, armature, gravity, nsub, qs, vs, taus, qdd,
                        act, damping, dt, frame_joint, frame_offset, support, fxs, fus, J):
    """The semi-implicit Euler step's Jacobians fxs [N, 2n, 2n], fus [N, 2n, nu]
    (``_numerics.sie_jacobians_fill``) at the N knots vs, taus [N, n] and their
    rollout's accelerations qdd [N, n] (read, as ``aba_derivatives_along``'s
    ``given``), and the translational Jacobians J [nf, N+1, 3, nv] of the frames
    (joint frame_joint[j], offset frame_offset[j], supporting joints support[j])
    at the N+1 postures qs [N+1, n] (``_rbd_kernels.frame_points_along``'s
    columns, from the joint placements the derivatives compute): one call where
    ABA's derivatives, the step's Jacobians and the frames' took three.  Returns
    False (fxs, fus, J partly written) where ``aba_derivatives_along`` would."""
    N, n = taus.shape[0], taus.shape[1]
    dq, dv, Minv = np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n, n))
    given = N >= 0  # True, as a run-time boolean: the callee's signature of aba_derivatives_along, compiled once
    if not _derivatives(parent, R_place, p_place, axis, kind, inertia, armature, gravity, nsub, qs, vs, taus, given,
                        qdd, dq, dv, Minv, frame_joint, frame_offset, support, J):
        return False
    for k in range(N):
        sie_jacobians_fill(dq[k], dv[k], Minv[k], act, damping, dt, fxs[k], fus[k])
    if qs.shape[0] > N and frame_joint.shape[0] > 0:  # the last posture's frames: placements alone
        nj = parent.shape[0]
        Rl, pl, oR, op = np.zeros((nj, 3, 3)), np.zeros((nj, 3)), np.zeros((nj, 3, 3)), np.zeros((nj, 3))
        place_all(kind, axis, R_place, p_place, qs[N], Rl, pl)
        frame_points(parent, Rl, pl, frame_joint, frame_offset, oR, op, np.empty((frame_joint.shape[0], 1, 3)), 0)
        _frame_columns(kind, axis, oR, op, frame_joint, frame_offset, support, J, N)
    return True


@kernel(inline="always", deps=_DEPS)
def _frame_columns(kind, axis, oR, op, frame_joint, frame_offset, support, J, k):
    """J[j, k] = the translational Jacobian [3, nv] of frame j at the joints' world placements
    oR, op (oR[0], op[0]: the identity): ``_rbd_kernels.frame_points_along``'s helpers."""
    p = np.empty(3)
    for j in range(frame_joint.shape[0]):
        point_position(oR, op, frame_joint[j], frame_offset[j], p)
        point_jacobian(kind, axis, oR, op, support[j], p, J[j, k])


@kernel(deps=_DEPS)
def _derivatives(parent, R_place, p_place, axis, kind, inertia, armature, gravity, nsub, qs, vs, taus, given, qdd, dq,
                 dv, Minv, frame_joint, frame_offset, support, J):
    """``aba_derivatives_along`` at the knots of taus [K, n] (qs, vs: at least K rows), and at each
    the frames' Jacobians J[:, k] (``_frame_columns``; none where frame_joint is empty)."""
    nj = parent.shape[0]
    n = nj - 1
    Rl = np.zeros((nj, 3, 3))
    pl = np.zeros((nj, 3))
    V, C, Ya, PA, U, D, uu, A, T3 = aba_scratch(nj)
    oR = np.zeros((nj, 3, 3))
    op = np.zeros((nj, 3))
    S = np.zeros((nj, 6))
    ov = np.zeros((nj, 6))
    oa = np.zeros((nj, 6))
    dY = np.zeros((nj, 15))
    Yc = np.zeros((nj, 10))
    f = np.zeros((nj, 6))
    dV = np.zeros((nj, 6))
    dA = np.zeros((nj, 6))
    dAv = np.zeros((nj, 6))
    Fa = np.zeros((nj, 6))
    Fq = np.zeros((nj, 6))
    Fv = np.zeros((nj, 6))
    T = np.zeros((nj, 6))
    W = np.zeros((6, 6))
    tmp = np.zeros(6)
    tmp2 = np.zeros(6)
    Sv = np.zeros(6)
    h = np.zeros(6)
    M = np.zeros((n, n))
    L = np.zeros((n, n))
    Ld = np.zeros(n)
    Tq = np.zeros((n, n))
    Tv = np.zeros((n, n))
    cv = np.zeros(3)
    cw = np.zeros(3)
    g6 = np.zeros(6)
    for r in range(3):
        g6[r] = -gravity[r]
    ok = True
    for r in range(3):  # the universe's placement (the recursion never writes it): for frames on it
        oR[0, r, r] = 1.0
    nf = frame_joint.shape[0]
    for k in range(taus.shape[0]):
        place_all(kind, axis, R_place, p_place, qs[k], Rl, pl)
        if not given:
            aba(parent, kind, axis, inertia, armature, gravity, Rl, pl, vs[k], taus[k], qdd[k], V, C, Ya, PA, U, D,
                uu, A, T3)
        _rnea_derivatives(parent, axis, kind, inertia, nsub, Rl, pl, vs[k], qdd[k], g6, oR, op, S, ov, oa, dY, Yc, f,
                          dV, dA, dAv, Fa, Fq, Fv, T, W, tmp, tmp2, Sv, h, cv, cw, M, Tq, Tv)
        if nf > 0:
            _frame_columns(kind, axis, oR, op, frame_joint, frame_offset, support, J, k)
        # ---- M = dtau/da + armature (upper triangle filled; zero where no path), Cholesky, inverse
        for a in range(n):
            for b in range(a):
                M[a, b] = M[b, a]
            M[a, a] += armature[a + 1]
        for a in range(n):
            for b in range(a + 1):
                s = M[a, b]
                for m in range(b):
                    s -= L[a, m] * L[b, m]
                if a == b:
                    if not s > 0.0:
                        return False
                    L[a, a] = math.sqrt(s)
                    Ld[a] = 1.0 / L[a, a]
                else:
                    L[a, b] = s * Ld[b]
        Mi = Minv[k]
        for col in range(n):  # M^-1 e_col by forward and back substitution (Ld: 1 / diag L)
            for a in range(n):
                s = 1.0 if a == col else 0.0
                for m in range(a):
                    s -= L[a, m] * Mi[m, col]
                Mi[a, col] = s * Ld[a]
            for a in range(n - 1, -1, -1):
                s = Mi[a, col]
                for m in range(a + 1, n):
                    s -= L[m, a] * Mi[m, col]
                Mi[a, col] = s * Ld[a]
        for a in range(n):
            for b in range(n):
                sq = 0.0
                sv = 0.0
                for m in range(n):
                    sq += Mi[a, m] * Tq[m, b]
                    sv += Mi[a, m] * Tv[m, b]
                dq[k, a, b] = -sq
                dv[k, a, b] = -sv
            ok = ok and math.isfinite(qdd[k, a])
        # the entries of Tq, Tv, M outside the subtrees stay zero: reset what this knot wrote
        for a in range(n):
            for b in range(n):
                Tq[a, b] = 0.0
                Tv[a, b] = 0.0
                M[a, b] = 0.0
    return ok


@kernel(deps=_DEPS)
def gravity_derivatives_along(parent, R_place, p_place, axis, kind, inertia, gravity, nsub, qs, dg):
    """dg [K, n, n] = dg/dq at the postures qs [K, n]: the RNEA derivatives at
    (q, 0, 0) (``_rnea_derivatives``; Pinocchio's
    ``computeGeneralizedGravityDerivatives``)."""
    nj = parent.shape[0]
    n = nj - 1
    Rl, pl = np.zeros((nj, 3, 3)), np.zeros((nj, 3))
    oR, op = np.zeros((nj, 3, 3)), np.zeros((nj, 3))
    S, ov, oa, f = np.zeros((nj, 6)), np.zeros((nj, 6)), np.zeros((nj, 6)), np.zeros((nj, 6))
    dY, Yc = np.zeros((nj, 15)), np.zeros((nj, 10))
    dV, dA, dAv = np.zeros((nj, 6)), np.zeros((nj, 6)), np.zeros((nj, 6))
    Fa, Fq, Fv, T = np.zeros((nj, 6)), np.zeros((nj, 6)), np.zeros((nj, 6)), np.zeros((nj, 6))
    W = np.zeros((6, 6))
    tmp, tmp2, Sv, h = np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6)
    cv, cw = np.zeros(3), np.zeros(3)
    M, Tq, Tv = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
    zero = np.zeros(n)
    g6 = np.zeros(6)
    for r in range(3):
        g6[r] = -gravity[r]
    for k in range(qs.shape[0]):
        place_all(kind, axis, R_place, p_place, qs[k], Rl, pl)
        _rnea_derivatives(parent, axis, kind, inertia, nsub, Rl, pl, zero, zero, g6, oR, op, S, ov, oa, dY, Yc, f,
                          dV, dA, dAv, Fa, Fq, Fv, T, W, tmp, tmp2, Sv, h, cv, cw, M, Tq, Tv)
        for a in range(n):
            for b in range(n):
                dg[k, a, b] = Tq[a, b]
                Tq[a, b] = 0.0
                Tv[a, b] = 0.0
                M[a, b] = 0.0
