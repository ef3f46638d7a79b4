"""Compiled (numba) rigid-body kernels for policy rollouts of a Pinocchio model.

A trajectory optimiser rolls a policy out many times per solve.  Called from
Python knot by knot, Pinocchio's ABA costs more in call overhead than in
arithmetic (about 1 µs of a 1.2 µs call for the double pendulum), so a
rollout is done here in one compiled loop: per knot the control law, the
articulated-body algorithm, the gravity torque and the tracked frames'
positions, then the semi-implicit Euler step (the control law, the joint
torque and the Euler step are those of ``models._numerics``).  The
arithmetic is Pinocchio's,
on the parameters of the same ``pinocchio.Model`` (``RigidBodyArrays.of``),
in Pinocchio's conventions (spatial motions [v; w], forces [f; n], each
joint's quantities in its own frame, ``liMi`` = parent-to-joint placement):

    ABA (Featherstone; Pinocchio's ``aba``, local convention):
      forward:   liMi = placement_i · joint_i(q_i),
                 v_i = liMi^-1 v_parent + S_i qd_i,   c_i = v_i x S_i qd_i,
                 Y_i = I_i,   pA_i = v_i x* I_i v_i
      backward:  U_i = Y_i S_i,  D_i = S_i'U_i + armature_i,  u_i = tau_i - S_i'pA_i,
                 Y_parent += liMi · (Y_i - U_i U_i'/D_i),
                 pA_parent += liMi · (pA_i + (Y_i - U_i U_i'/D_i) c_i + U_i u_i/D_i)
      forward:   a_0 = -gravity,  a'_i = liMi^-1 a_parent + c_i,
                 qdd_i = (u_i - U_i'a'_i)/D_i,   a_i = a'_i + S_i qdd_i
    gravity torque g(q) (RNEA at v = 0, qdd = 0): a_i = liMi^-1 a_parent from
      a_0 = -gravity, f_i = I_i a_i; tau_i = S_i'f_i, f_parent += liMi · f_i.
    frame positions: oMi = oM_parent · liMi, p_WF = oR_i p_JF + op_i.

The joint torque of a rollout is tau = B u - D v (``models.arm``): the
actuated joints ``act`` [nu] take u, and every joint's viscous damping D
[nv] acts on its velocity, so underactuated and damped arms roll out here too.

Joints: 1-dof revolute or prismatic about any axis (what ``models.load_arm``
builds; continuous joints are loaded as unbounded revolute joints).  A model
with another joint gives ``RigidBodyArrays.of(model) is None`` and the caller
keeps Pinocchio.  tests/models/test_dynamics.py checks ABA, g(q) and frame
positions against Pinocchio on every arm.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from armstack.models._jit import kernel
from armstack.models._numerics import joint_torque, policy_control, sie_step

REVOLUTE, PRISMATIC = 0, 1


class RigidBodyArrays(NamedTuple):
    """The parameters of a Pinocchio model the kernels read (joint 0 is the
    universe; rows 1..njoints-1 the joints, in Pinocchio's order).

    Attributes:
        parent: [nj] parent joint ids.
        R_place, p_place: [nj, 3, 3], [nj, 3] joint placements in the parent frame.
        axis: [nj, 3] unit joint axis in the joint frame; kind: [nj] REVOLUTE or PRISMATIC.
        inertia: [nj, 6, 6] spatial inertias in the joint frames ([lin; ang]).
        armature: [nj] rotor inertia added to D_i; gravity: [3] (m/s²).
    """

    parent: np.ndarray
    R_place: np.ndarray
    p_place: np.ndarray
    axis: np.ndarray
    kind: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray

    @classmethod
    def of(cls, model: pin.Model) -> RigidBodyArrays | None:
        """The arrays of ``model``, or None when it has a joint that is not a
        1-dof revolute or prismatic joint."""
        nj = model.njoints
        data = model.createData()
        pin.computeJointJacobians(model, data, pin.neutral(model))
        parent = np.array(model.parents, dtype=np.int64)
        R = np.zeros((nj, 3, 3))
        p = np.zeros((nj, 3))
        axis = np.zeros((nj, 3))
        kind = np.zeros(nj, dtype=np.int64)
        inertia = np.zeros((nj, 6, 6))
        armature = np.zeros(nj)
        for i in range(1, nj):
            jm = model.joints[i]
            if jm.nq != 1 or jm.nv != 1 or jm.idx_v != i - 1 or jm.idx_q != i - 1:
                return None
            S = np.array(data.joints[i].S, dtype=float).reshape(6)
            lin, ang = S[:3], S[3:]
            if np.allclose(lin, 0.0, atol=0.0) and abs(np.linalg.norm(ang) - 1.0) < 1e-12:
                kind[i], axis[i] = REVOLUTE, ang
            elif np.allclose(ang, 0.0, atol=0.0) and abs(np.linalg.norm(lin) - 1.0) < 1e-12:
                kind[i], axis[i] = PRISMATIC, lin
            else:
                return None
            M = model.jointPlacements[i]
            R[i], p[i] = M.rotation, M.translation
            inertia[i] = model.inertias[i].matrix()
            armature[i] = model.armature[i - 1]
        arrays = cls(parent, R, p, axis, kind, inertia, armature, np.array(model.gravity.linear, dtype=float))
        # The joint transforms must be those Pinocchio applies (a joint type
        # with the same motion subspace but another transform is rejected).
        q = np.linspace(-0.7, 0.9, model.nq)
        pin.forwardKinematics(model, data, q)
        Rl, pl = np.zeros((nj, 3, 3)), np.zeros((nj, 3))
        place_all(arrays.kind, arrays.axis, arrays.R_place, arrays.p_place, q, Rl, pl)
        for i in range(1, nj):
            if not (np.allclose(Rl[i], data.liMi[i].rotation, atol=1e-12)
                    and np.allclose(pl[i], data.liMi[i].translation, atol=1e-12)):
                return None
        return arrays


@kernel
def place_all(kind, axis, R_place, p_place, q, Rl, pl):
    """liMi = placement_i · joint_i(q_i) for every joint, into Rl [nj, 3, 3], pl [nj, 3]."""
    for i in range(1, kind.shape[0]):
        qi = q[i - 1]
        if kind[i] == REVOLUTE:
            c, s = math.cos(qi), math.sin(qi)
            x, y, z = axis[i, 0], axis[i, 1], axis[i, 2]
            t = 1.0 - c
            # Rodrigues: c I + s [a]x + (1 - c) a a' (exact for the axis-aligned joints)
            j00, j01, j02 = c + t * x * x, t * x * y - s * z, t * x * z + s * y
            j10, j11, j12 = t * x * y + s * z, c + t * y * y, t * y * z - s * x
            j20, j21, j22 = t * x * z - s * y, t * y * z + s * x, c + t * z * z
            for r in range(3):
                a0, a1, a2 = R_place[i, r, 0], R_place[i, r, 1], R_place[i, r, 2]
                Rl[i, r, 0] = a0 * j00 + a1 * j10 + a2 * j20
                Rl[i, r, 1] = a0 * j01 + a1 * j11 + a2 * j21
                Rl[i, r, 2] = a0 * j02 + a1 * j12 + a2 * j22
                pl[i, r] = p_place[i, r]
        else:
            for r in range(3):
                Rl[i, r, 0] = R_place[i, r, 0]
                Rl[i, r, 1] = R_place[i, r, 1]
                Rl[i, r, 2] = R_place[i, r, 2]
                pl[i, r] = p_place[i, r] + qi * (R_place[i, r, 0] * axis[i, 0] + R_place[i, r, 1] * axis[i, 1]
                                                 + R_place[i, r, 2] * axis[i, 2])


@kernel(inline="always")
def aba_scratch(nj):
    """ABA's work arrays for a model of nj joints (``aba``'s V, C, Y, PA, U, D, uu, A, T3)."""
    return (np.zeros((nj, 6)), np.zeros((nj, 6)), np.zeros((nj, 6, 6)), np.zeros((nj, 6)), np.zeros((nj, 6)),
            np.zeros(nj), np.zeros(nj), np.zeros((nj, 6)), np.zeros((8, 3, 3)))


@kernel
def aba(parent, kind, axis, inertia, armature, gravity, Rl, pl, v, tau, qdd, V, C, Y, PA, U, D, uu, A, T3):
    """qdd [nv] = ABA(q, v, tau) with the placements Rl, pl of q (``place_all``).
    V, C, PA, U, A [nj, 6], Y [nj, 6, 6], D, uu [nj], T3 [8, 3, 3]: scratch."""
    nj = parent.shape[0]
    for i in range(1, nj):
        par = parent[i]
        if par > 0:
            m0, m1, m2, m3, m4, m5 = V[par, 0], V[par, 1], V[par, 2], V[par, 3], V[par, 4], V[par, 5]
            p0, p1, p2 = pl[i, 0], pl[i, 1], pl[i, 2]
            u0 = m0 - (p1 * m5 - p2 * m4)
            u1 = m1 - (p2 * m3 - p0 * m5)
            u2 = m2 - (p0 * m4 - p1 * m3)
            for r in range(3):
                V[i, r] = Rl[i, 0, r] * u0 + Rl[i, 1, r] * u1 + Rl[i, 2, r] * u2
                V[i, 3 + r] = Rl[i, 0, r] * m3 + Rl[i, 1, r] * m4 + Rl[i, 2, r] * m5
        else:
            for r in range(6):
                V[i, r] = 0.0
        qd = v[i - 1]
        off = 3 if kind[i] == REVOLUTE else 0
        for r in range(3):
            V[i, off + r] += axis[i, r] * qd
        sv0 = sv1 = sv2 = sw0 = sw1 = sw2 = 0.0
        if kind[i] == REVOLUTE:
            sw0, sw1, sw2 = axis[i, 0] * qd, axis[i, 1] * qd, axis[i, 2] * qd
        else:
            sv0, sv1, sv2 = axis[i, 0] * qd, axis[i, 1] * qd, axis[i, 2] * qd
        vv0, vv1, vv2, w0, w1, w2 = V[i, 0], V[i, 1], V[i, 2], V[i, 3], V[i, 4], V[i, 5]
        # c = v x (S qd)
        C[i, 0] = w1 * sv2 - w2 * sv1 + vv1 * sw2 - vv2 * sw1
        C[i, 1] = w2 * sv0 - w0 * sv2 + vv2 * sw0 - vv0 * sw2
        C[i, 2] = w0 * sv1 - w1 * sv0 + vv0 * sw1 - vv1 * sw0
        C[i, 3] = w1 * sw2 - w2 * sw1
        C[i, 4] = w2 * sw0 - w0 * sw2
        C[i, 5] = w0 * sw1 - w1 * sw0
        # Y = I, pA = v x* (I v)
        for r in range(6):
            s = 0.0
            for c in range(6):
                Y[i, r, c] = inertia[i, r, c]
                s += inertia[i, r, c] * V[i, c]
            A[i, r] = s
        h0, h1, h2, h3, h4, h5 = A[i, 0], A[i, 1], A[i, 2], A[i, 3], A[i, 4], A[i, 5]
        PA[i, 0] = w1 * h2 - w2 * h1
        PA[i, 1] = w2 * h0 - w0 * h2
        PA[i, 2] = w0 * h1 - w1 * h0
        PA[i, 3] = w1 * h5 - w2 * h4 + vv1 * h2 - vv2 * h1
        PA[i, 4] = w2 * h3 - w0 * h5 + vv2 * h0 - vv0 * h2
        PA[i, 5] = w0 * h4 - w1 * h3 + vv0 * h1 - vv1 * h0
    for i in range(nj - 1, 0, -1):
        off = 3 if kind[i] == REVOLUTE else 0
        a0, a1, a2 = axis[i, 0], axis[i, 1], axis[i, 2]
        for r in range(6):
            U[i, r] = Y[i, r, off] * a0 + Y[i, r, off + 1] * a1 + Y[i, r, off + 2] * a2
        Di = U[i, off] * a0 + U[i, off + 1] * a1 + U[i, off + 2] * a2 + armature[i]
        D[i] = Di
        uu[i] = tau[i - 1] - (PA[i, off] * a0 + PA[i, off + 1] * a1 + PA[i, off + 2] * a2)
        par = parent[i]
        if par > 0:
            ud = uu[i] / Di
            iD = 1.0 / Di
            # Ia = Y - U U'/D, by 3x3 blocks [[A, B], [B', C]] in T3[0..2]
            for r in range(3):
                for c in range(3):
                    T3[0, r, c] = Y[i, r, c] - U[i, r] * U[i, c] * iD
                    T3[1, r, c] = Y[i, r, 3 + c] - U[i, r] * U[i, 3 + c] * iD
                    T3[2, r, c] = Y[i, 3 + r, 3 + c] - U[i, 3 + r] * U[i, 3 + c] * iD
            # pa = pA + Ia c + U u/D, kept in A[i] (free until the last pass)
            for r in range(3):
                s0 = PA[i, r] + U[i, r] * ud
                s1 = PA[i, 3 + r] + U[i, 3 + r] * ud
                for c in range(3):
                    s0 += T3[0, r, c] * C[i, c] + T3[1, r, c] * C[i, 3 + c]
                    s1 += T3[1, c, r] * C[i, c] + T3[2, r, c] * C[i, 3 + c]
                A[i, r] = s0
                A[i, 3 + r] = s1
            # liMi · Ia = [[A1, B1 - A1 P], [P A1 + B1', C1 + P B1 - B1' P - P A1 P]]
            # with A1 = R A R', B1 = R B R', C1 = R C R' (T3[3..5]) and P = [p]x.
            for b in range(3):
                for r in range(3):
                    t0 = Rl[i, r, 0] * T3[b, 0, 0] + Rl[i, r, 1] * T3[b, 1, 0] + Rl[i, r, 2] * T3[b, 2, 0]
                    t1 = Rl[i, r, 0] * T3[b, 0, 1] + Rl[i, r, 1] * T3[b, 1, 1] + Rl[i, r, 2] * T3[b, 2, 1]
                    t2 = Rl[i, r, 0] * T3[b, 0, 2] + Rl[i, r, 1] * T3[b, 1, 2] + Rl[i, r, 2] * T3[b, 2, 2]
                    for c in range(3):
                        T3[3 + b, r, c] = t0 * Rl[i, c, 0] + t1 * Rl[i, c, 1] + t2 * Rl[i, c, 2]
            p0, p1, p2 = pl[i, 0], pl[i, 1], pl[i, 2]
            for b in range(2):  # T3[6] = P A1, T3[7] = P B1
                for c in range(3):
                    M0, M1, M2 = T3[3 + b, 0, c], T3[3 + b, 1, c], T3[3 + b, 2, c]
                    T3[6 + b, 0, c] = p1 * M2 - p2 * M1
                    T3[6 + b, 1, c] = p2 * M0 - p0 * M2
                    T3[6 + b, 2, c] = p0 * M1 - p1 * M0
            for r in range(3):
                for c in range(3):
                    Y[par, r, c] += T3[3, r, c]
                    z12 = T3[4, r, c] + T3[6, c, r]  # B1 - A1 P = B1 + (P A1)'
                    Y[par, r, 3 + c] += z12
                    Y[par, 3 + c, r] += z12
            for r in range(3):
                m0, m1, m2 = T3[6, r, 0], T3[6, r, 1], T3[6, r, 2]  # row r of P A1; (P A1 P)[r]
                q0 = m1 * p2 - m2 * p1
                q1 = m2 * p0 - m0 * p2
                q2 = m0 * p1 - m1 * p0
                b0, b1, b2 = T3[4, 0, r], T3[4, 1, r], T3[4, 2, r]  # column r of B1; (B1' P)[r]
                e0 = b1 * p2 - b2 * p1
                e1 = b2 * p0 - b0 * p2
                e2 = b0 * p1 - b1 * p0
                Y[par, 3 + r, 3] += T3[5, r, 0] + T3[7, r, 0] - e0 - q0
                Y[par, 3 + r, 4] += T3[5, r, 1] + T3[7, r, 1] - e1 - q1
                Y[par, 3 + r, 5] += T3[5, r, 2] + T3[7, r, 2] - e2 - q2
            # pA_parent += liMi · pa: f' = R f, n' = R n + p x f'
            pa0, pa1, pa2, pa3, pa4, pa5 = A[i, 0], A[i, 1], A[i, 2], A[i, 3], A[i, 4], A[i, 5]
            f0 = Rl[i, 0, 0] * pa0 + Rl[i, 0, 1] * pa1 + Rl[i, 0, 2] * pa2
            f1 = Rl[i, 1, 0] * pa0 + Rl[i, 1, 1] * pa1 + Rl[i, 1, 2] * pa2
            f2 = Rl[i, 2, 0] * pa0 + Rl[i, 2, 1] * pa1 + Rl[i, 2, 2] * pa2
            PA[par, 0] += f0
            PA[par, 1] += f1
            PA[par, 2] += f2
            PA[par, 3] += Rl[i, 0, 0] * pa3 + Rl[i, 0, 1] * pa4 + Rl[i, 0, 2] * pa5 + p1 * f2 - p2 * f1
            PA[par, 4] += Rl[i, 1, 0] * pa3 + Rl[i, 1, 1] * pa4 + Rl[i, 1, 2] * pa5 + p2 * f0 - p0 * f2
            PA[par, 5] += Rl[i, 2, 0] * pa3 + Rl[i, 2, 1] * pa4 + Rl[i, 2, 2] * pa5 + p0 * f1 - p1 * f0
    for i in range(1, nj):
        par = parent[i]
        if par > 0:
            m0, m1, m2, m3, m4, m5 = A[par, 0], A[par, 1], A[par, 2], A[par, 3], A[par, 4], A[par, 5]
        else:
            m0, m1, m2, m3, m4, m5 = -gravity[0], -gravity[1], -gravity[2], 0.0, 0.0, 0.0
        p0, p1, p2 = pl[i, 0], pl[i, 1], pl[i, 2]
        u0 = m0 - (p1 * m5 - p2 * m4)
        u1 = m1 - (p2 * m3 - p0 * m5)
        u2 = m2 - (p0 * m4 - p1 * m3)
        for r in range(3):
            A[i, r] = Rl[i, 0, r] * u0 + Rl[i, 1, r] * u1 + Rl[i, 2, r] * u2 + C[i, r]
            A[i, 3 + r] = Rl[i, 0, r] * m3 + Rl[i, 1, r] * m4 + Rl[i, 2, r] * m5 + C[i, 3 + r]
        s = 0.0
        for r in range(6):
            s += U[i, r] * A[i, r]
        qddi = (uu[i] - s) / D[i]
        qdd[i - 1] = qddi
        off = 3 if kind[i] == REVOLUTE else 0
        for r in range(3):
            A[i, off + r] += axis[i, r] * qddi


@kernel
def gravity_torque(parent, kind, axis, inertia, gravity, Rl, pl, g, A, F):
    """g [nv] = g(q), the RNEA at v = 0, qdd = 0, with the placements of q.
    A, F [nj, 6]: scratch."""
    nj = parent.shape[0]
    for i in range(1, nj):
        par = parent[i]
        if par > 0:
            m0, m1, m2, m3, m4, m5 = A[par, 0], A[par, 1], A[par, 2], A[par, 3], A[par, 4], A[par, 5]
        else:
            m0, m1, m2, m3, m4, m5 = -gravity[0], -gravity[1], -gravity[2], 0.0, 0.0, 0.0
        p0, p1, p2 = pl[i, 0], pl[i, 1], pl[i, 2]
        u0 = m0 - (p1 * m5 - p2 * m4)
        u1 = m1 - (p2 * m3 - p0 * m5)
        u2 = m2 - (p0 * m4 - p1 * m3)
        for r in range(3):
            A[i, r] = Rl[i, 0, r] * u0 + Rl[i, 1, r] * u1 + Rl[i, 2, r] * u2
            A[i, 3 + r] = Rl[i, 0, r] * m3 + Rl[i, 1, r] * m4 + Rl[i, 2, r] * m5
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += inertia[i, r, c] * A[i, c]
            F[i, r] = s
    for i in range(nj - 1, 0, -1):
        off = 3 if kind[i] == REVOLUTE else 0
        g[i - 1] = F[i, off] * axis[i, 0] + F[i, off + 1] * axis[i, 1] + F[i, off + 2] * axis[i, 2]
        par = parent[i]
        if par > 0:
            f0 = Rl[i, 0, 0] * F[i, 0] + Rl[i, 0, 1] * F[i, 1] + Rl[i, 0, 2] * F[i, 2]
            f1 = Rl[i, 1, 0] * F[i, 0] + Rl[i, 1, 1] * F[i, 1] + Rl[i, 1, 2] * F[i, 2]
            f2 = Rl[i, 2, 0] * F[i, 0] + Rl[i, 2, 1] * F[i, 1] + Rl[i, 2, 2] * F[i, 2]
            p0, p1, p2 = pl[i, 0], pl[i, 1], pl[i, 2]
            F[par, 0] += f0
            F[par, 1] += f1
            F[par, 2] += f2
            F[par, 3] += Rl[i, 0, 0] * F[i, 3] + Rl[i, 0, 1] * F[i, 4] + Rl[i, 0, 2] * F[i, 5] + p1 * f2 - p2 * f1
            F[par, 4] += Rl[i, 1, 0] * F[i, 3] + Rl[i, 1, 1] * F[i, 4] + Rl[i, 1, 2] * F[i, 5] + p2 * f0 - p0 * f2
            F[par, 5] += Rl[i, 2, 0] * F[i, 3] + Rl[i, 2, 1] * F[i, 4] + Rl[i, 2, 2] * F[i, 5] + p0 * f1 - p1 * f0


@kernel
def gravity_along(parent, R_place, p_place, axis, kind, inertia, gravity, act, qs, G):
    """G [K, nu] = B' g(q_k): the actuated joints' (act [nu]) gravity torques at
    the postures qs [K, nq] (``gravity_torque`` at each)."""
    nj, n = parent.shape[0], qs.shape[1]
    Rl = np.zeros((nj, 3, 3))
    pl = np.zeros((nj, 3))
    A = np.zeros((nj, 6))
    F = np.zeros((nj, 6))
    g = np.zeros(n)
    for k in range(qs.shape[0]):
        place_all(kind, axis, R_place, p_place, qs[k], Rl, pl)
        gravity_torque(parent, kind, axis, inertia, gravity, Rl, pl, g, A, F)
        for j in range(act.shape[0]):
            G[k, j] = g[act[j]]


@kernel
def frame_points(parent, Rl, pl, frame_joint, frame_offset, oR, op, P, k):
    """P[j, k] = world position of tracked frame j (fixed at frame_offset[j]
    in joint frame_joint[j]), from the placements of q; oR [nj, 3, 3], op [nj, 3]
    receive the joints' world placements."""
    nj = parent.shape[0]
    for r in range(3):
        for c in range(3):
            oR[0, r, c] = 1.0 if r == c else 0.0
        op[0, r] = 0.0
    for i in range(1, nj):
        par = parent[i]
        for r in range(3):
            s = op[par, r]
            for c in range(3):
                s += oR[par, r, c] * pl[i, c]
            op[i, r] = s
            for c in range(3):
                oR[i, r, c] = oR[par, r, 0] * Rl[i, 0, c] + oR[par, r, 1] * Rl[i, 1, c] + oR[par, r, 2] * Rl[i, 2, c]
    for j in range(frame_joint.shape[0]):
        point_position(oR, op, frame_joint[j], frame_offset[j], P[j, k])


@kernel(inline="always")
def point_position(oR, op, i, offset, p):
    """p [3] = the world position of the point at ``offset`` [3] in joint i, placed at oR[i], op[i]."""
    for r in range(3):
        p[r] = op[i, r] + oR[i, r, 0] * offset[0] + oR[i, r, 1] * offset[1] + oR[i, r, 2] * offset[2]


@kernel
def frame_points_along(parent, R_place, p_place, axis, kind, frame_joint, frame_offset, support, qs, jacobians,
                       Rl, pl, oR, op, P, J):
    """World positions of frames along a trajectory, and their translational
    Jacobians: for each knot k of qs [K, nq], P[j, k] = p_WF (``frame_points``:
    frame j fixed at frame_offset[j] in joint frame_joint[j]) and, with
    ``jacobians``, J[k, j, :, c] = dp_WF/dq_c: (oR_i a_i) x (p_WF - op_i) for
    a revolute joint i (velocity column c = i - 1) that supports the frame
    (support[j, c]), oR_i a_i for a prismatic one, zero elsewhere (Pinocchio's
    LOCAL_WORLD_ALIGNED linear rows).  Rl, pl, oR, op: [nj, 3, 3] / [nj, 3]
    scratch; P [nf, K, 3], J [K, nf, 3, nv]."""
    nf = frame_joint.shape[0]
    for k in range(qs.shape[0]):
        place_all(kind, axis, R_place, p_place, qs[k], Rl, pl)
        frame_points(parent, Rl, pl, frame_joint, frame_offset, oR, op, P, k)
        if not jacobians:
            continue
        for j in range(nf):
            point_jacobian(kind, axis, oR, op, support[j], P[j, k], J[k, j])


@kernel(inline="always")
def point_jacobian(kind, axis, oR, op, support, p, Jp):
    """Jp [3, nv] = the translational Jacobian of the world point p [3] carried by the
    joints ``support`` [nv] (``jacobian_column``; zero columns for the others)."""
    for c in range(support.shape[0]):
        if support[c]:
            jacobian_column(kind, axis, oR, op, c + 1, p, Jp, c)
        else:
            for r in range(3):
                Jp[r, c] = 0.0


@kernel(inline="always")
def jacobian_column(kind, axis, oR, op, i, p, Jp, c):
    """Column c of the translational Jacobian Jp [3, nv] of the point p [3]
    (world) on joint i's side: (oR_i a_i) x (p - op_i) for a revolute joint,
    oR_i a_i for a prismatic one.  Returns the column's angular part (the
    world axis of a revolute joint, zeros for a prismatic one)."""
    w0 = oR[i, 0, 0] * axis[i, 0] + oR[i, 0, 1] * axis[i, 1] + oR[i, 0, 2] * axis[i, 2]
    w1 = oR[i, 1, 0] * axis[i, 0] + oR[i, 1, 1] * axis[i, 1] + oR[i, 1, 2] * axis[i, 2]
    w2 = oR[i, 2, 0] * axis[i, 0] + oR[i, 2, 1] * axis[i, 1] + oR[i, 2, 2] * axis[i, 2]
    if kind[i] == REVOLUTE:
        d0, d1, d2 = p[0] - op[i, 0], p[1] - op[i, 1], p[2] - op[i, 2]
        Jp[0, c] = w1 * d2 - w2 * d1
        Jp[1, c] = w2 * d0 - w0 * d2
        Jp[2, c] = w0 * d1 - w1 * d0
        return w0, w1, w2
    Jp[0, c], Jp[1, c], Jp[2, c] = w0, w1, w2
    return 0.0, 0.0, 0.0


@kernel
def point_velocities_along(parent, R_place, p_place, axis, kind, frame_joint, frame_offset, support, qs, vs,
                           Rl, pl, oR, op, P, J, Pd, dPd):
    """Points rigidly fixed on the arm along a trajectory: their positions, the
    translational Jacobians, their velocities and the velocities' derivatives
    in q.  For knot k and point j (fixed at frame_offset[j] in joint
    frame_joint[j]), as ``frame_points_along``: P[j, k] = p, J[k, j] = dp/dq;
    and Pd[k, j] = pdot = J v, dPd[k, j] = d(pdot)/dq.

    With w_c the world axis of a revolute joint c supporting the point (zero
    for a prismatic one) and J_c its column, a joint c rotates the subtree that
    carries the columns c' >= c (dJ_c'/dq_c = w_c x J_c') and moves the point
    on which the columns c' < c depend (dJ_c'/dq_c = w_c' x J_c), so

        d(pdot)/dq_c = w_c x S_c + W_c x J_c,   S_c = sum_{c' >= c} J_c' v_c',
                                                W_c = sum_{c' < c} w_c' v_c'

    (supports ascending: a joint's ancestors have smaller indices).  Rl, pl,
    oR, op: [nj, 3, 3] / [nj, 3] scratch; P [n, K, 3], J and dPd [K, n, 3, nv],
    Pd [K, n, 3]; qs, vs [K, nv]."""
    nf, nv = frame_joint.shape[0], support.shape[1]
    w = np.zeros((nv, 3))
    S = np.zeros(3)
    W = np.zeros(3)
    for k in range(qs.shape[0]):
        place_all(kind, axis, R_place, p_place, qs[k], Rl, pl)
        frame_points(parent, Rl, pl, frame_joint, frame_offset, oR, op, P, k)
        for j in range(nf):
            for c in range(nv):
                i = c + 1
                for r in range(3):
                    J[k, j, r, c] = 0.0
                    w[c, r] = 0.0
                if not support[j, c]:
                    continue
                w[c, 0], w[c, 1], w[c, 2] = jacobian_column(kind, axis, oR, op, i, P[j, k], J[k, j], c)
            for r in range(3):
                S[r] = 0.0
                W[r] = 0.0
            for c in range(nv - 1, -1, -1):  # S_c, from the last column down
                for r in range(3):
                    S[r] += J[k, j, r, c] * vs[k, c]
                a0, a1, a2 = w[c, 0], w[c, 1], w[c, 2]
                dPd[k, j, 0, c] = a1 * S[2] - a2 * S[1]
                dPd[k, j, 1, c] = a2 * S[0] - a0 * S[2]
                dPd[k, j, 2, c] = a0 * S[1] - a1 * S[0]
            for r in range(3):
                Pd[k, j, r] = S[r]
            for c in range(nv):  # + W_c x J_c, W from the first column up
                j0, j1, j2 = J[k, j, 0, c], J[k, j, 1, c], J[k, j, 2, c]
                dPd[k, j, 0, c] += W[1] * j2 - W[2] * j1
                dPd[k, j, 1, c] += W[2] * j0 - W[0] * j2
                dPd[k, j, 2, c] += W[0] * j1 - W[1] * j0
                for r in range(3):
                    W[r] += w[c, r] * vs[k, c]


@kernel
def rollout_policy(parent, R_place, p_place, axis, kind, inertia, armature, gravity, frame_joint, frame_offset,
                   x0, us_ff, xs_ref, Ks, lower, upper, dt, with_gravity, xs, us, P, G, act, damping, blend, qdds):
    """Roll out u_k = clip(us_ff[k] + Ks[k] (x_k - xs_ref[k]), lower, upper)
    under v+ = v + dt ABA(q, v, tau), q+ = q + dt (blend v+ + (1 - blend) v)
    (blend 1: semi-implicit Euler; 1/2: the constant-acceleration step;
    tau = B u - D v: u on the actuated joints act [nu], damping D [nv]) from
    x0, writing xs [N+1, nx], us [N, nu], the frames' positions P [nf, N+1, 3],
    (with_gravity) G [N, nv] = g(q_k) and the accelerations qdds [N, nv] =
    ABA(q_k, v_k, tau_k).

    Returns:
        The number of knots rolled out: N when every state and control stayed
        finite, else the knot k whose state or control was not (xs[k+1:] and
        us[k:] are then not written).
    """
    N, nx = us.shape[0], xs.shape[1]
    n = nx // 2
    nj = parent.shape[0]
    nf = frame_joint.shape[0]
    Rl = np.zeros((nj, 3, 3))
    pl = np.zeros((nj, 3))
    V, C, Y, PA, U, D, uu, A, T3 = aba_scratch(nj)
    F = np.zeros((nj, 6))
    oR = np.zeros((nj, 3, 3))
    op = np.zeros((nj, 3))
    qdd = np.zeros(n)
    tau = np.zeros(n)
    for i in range(nx):
        xs[0, i] = x0[i]
    for k in range(N):
        if not policy_control(us_ff[k], Ks[k], xs[k], xs_ref[k], lower, upper, us[k]):
            return k
        place_all(kind, axis, R_place, p_place, xs[k, :n], Rl, pl)
        if nf > 0:
            frame_points(parent, Rl, pl, frame_joint, frame_offset, oR, op, P, k)
        if with_gravity:
            gravity_torque(parent, kind, axis, inertia, gravity, Rl, pl, G[k], A, F)
        joint_torque(act, damping, xs[k, n:], us[k], tau)
        aba(parent, kind, axis, inertia, armature, gravity, Rl, pl, xs[k, n:], tau, qdd, V, C, Y, PA, U, D, uu, A,
            T3)
        for i in range(n):
            qdds[k, i] = qdd[i]
        if not sie_step(xs[k], qdd, dt, xs[k + 1]):
            return k
        if blend != 1.0:
            h = (1.0 - blend) * dt
            for i in range(n):
                xs[k + 1, i] -= h * (xs[k + 1, n + i] - xs[k, n + i])
    if nf > 0:
        place_all(kind, axis, R_place, p_place, xs[N, :n], Rl, pl)
        frame_points(parent, Rl, pl, frame_joint, frame_offset, oR, op, P, N)
    return N
