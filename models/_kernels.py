"""Compiled (numba) kernels for the hot paths of the discretised dynamics.

The Python-level cost of composing a 12x18 Jacobian from three Pinocchio
matrices with numpy (~0.5-1 µs per array operation) is of the order of the
Pinocchio call itself; these loops do it in one compiled call.  Each kernel
also returns whether its inputs and outputs were all finite, so that the
callers can check finiteness without another pass.

Actuation and damping: the model's torque is tau = B u - D v, B [nv, nu] the
unit columns of the actuated joints ``act`` [nu] and D = diag(``damping``)
[nv].  The ABA derivatives (da_dq, da_dv, Minv) are taken at that tau, so the
kernels form da/dv = da_dv - Minv D and da/du = Minv B = Minv[:, act].
"""

from __future__ import annotations

import math

import numpy as np

from armstack.models._jit import kernel
from armstack.models._numerics import joint_torque, policy_control, sie_jacobians_fill, sie_step

__all__ = ["constant_acceleration_jacobians", "derivative_knot", "frame_jacobian", "frame_jacobians_knot",
           "frame_point", "joint_torque", "policy_knot", "same_entries", "sie_jacobians", "sie_jacobians_along",
           "sie_knot", "sie_update"]


@kernel
def sie_update(x, a, dt):
    """Semi-implicit Euler (``_numerics.sie_step``).  Returns (x+ [2n], finite)."""
    out = np.empty(2 * a.shape[0])
    return out, sie_step(x, a, dt, out)


@kernel
def sie_jacobians(da_dq, da_dv, da_du, act, damping, dt, x, u):
    """Jacobians of the semi-implicit Euler step from the ABA derivatives
    (da_du = Minv [n, n]; the actuated columns and the damping as the module says).

        dv+/d(q, v, u) = dt [da_dq, da_dv - Minv D, Minv B] + [0, I, 0]
        dq+/d(q, v, u) = [I, 0, 0] + dt dv+/d(q, v, u)

    Returns (fx [2n, 2n], fu [2n, nu], finite) where finite covers x, u and the
    Jacobians.
    """
    n = da_dq.shape[0]
    fx = np.empty((2 * n, 2 * n))
    fu = np.empty((2 * n, act.shape[0]))
    s = sie_jacobians_fill(da_dq, da_dv, da_du, act, damping, dt, fx, fu)
    for i in range(x.shape[0]):
        s += x[i]
    for i in range(u.shape[0]):
        s += u[i]
    return fx, fu, math.isfinite(s)


@kernel
def sie_jacobians_along(da_dq, da_dv, da_du, act, damping, dt, xs, us, fxs, fus):
    """Batched ``sie_jacobians`` over [N, n, n] stacks, into fxs [N, 2n, 2n] and
    fus [N, 2n, nu].  Returns whether xs [N, nx], us [N, nu] and the Jacobians
    are finite."""
    N = da_dq.shape[0]
    s = 0.0
    for k in range(N):
        s += sie_jacobians_fill(da_dq[k], da_dv[k], da_du[k], act, damping, dt, fxs[k], fus[k])
    for k in range(N):
        for i in range(xs.shape[1]):
            s += xs[k, i]
        for i in range(us.shape[1]):
            s += us[k, i]
    return math.isfinite(s)


# ------------------------------------------------------------------------------------------
# Knot kernels of the fused trajectory passes (``ArmDynamics.rollout_policy``/``linearize``):
# one call per knot, after the Pinocchio calls of that knot, on views of Pinocchio's data.
@kernel
def policy_knot(k, ddq, g, Rt, t, offset, xs, us, p, gs, xs_ref, us_ff, Ks, lower, upper, dt, act, damping, taus):
    """Finish knot k and start knot k+1 of a policy rollout.

    For k >= 0, with ddq = ABA(q_k, v_k, u_k), g = g(q_k) and (Rt, t) the
    parent joint's placement of the first tracked frame (Rt = R^T): stores
    p[k] = R offset + t (if p has rows) and gs[k] = g (if gs has rows), and
    integrates x_{k+1} = semi-implicit Euler(x_k, ddq).  Then, if k+1 < N,
    u_{k+1} = clip(us_ff[k+1] + Ks[k+1] (x_{k+1} - xs_ref[k+1]), lower, upper)
    and its joint torque taus[k+1] [nv] = B u_{k+1} - D v_{k+1}.

    Returns:
        False if x_{k+1} or u_{k+1} is not finite.
    """
    N, n = us.shape[0], xs.shape[1] // 2
    if k >= 0:
        if p.shape[0] > 0:
            for i in range(3):
                s = t[i]
                for j in range(3):
                    s += Rt[j, i] * offset[j]
                p[k, i] = s
        if gs.shape[0] > 0:
            for i in range(n):
                gs[k, i] = g[i]
        if not sie_step(xs[k], ddq, dt, xs[k + 1]):
            return False
    k1 = k + 1
    if k1 < N:
        if not policy_control(us_ff[k1], Ks[k1], xs[k1], xs_ref[k1], lower, upper, us[k1]):
            return False
        joint_torque(act, damping, xs[k1, n:], us[k1], taus[k1])
    return True


@kernel
def frame_point(Rt, t, offset, out):
    """out [3] = R offset + t, the world position of a point fixed in a joint
    frame placed at (R, t) (Rt = R^T)."""
    for i in range(3):
        s = t[i]
        for j in range(3):
            s += Rt[j, i] * offset[j]
        out[i] = s


@kernel
def frame_jacobian(JT, p, support, out):
    """out [3, nv] = dp/dq of a point p moving with a frame, from the joint
    Jacobians J = JT^T [6, nv] (Pinocchio's data.J: each column the joint's
    spatial motion [v; w] in the world frame at the world origin): column c
    is v_c + w_c x p on the joints that carry the frame (support), 0 elsewhere."""
    nv = JT.shape[0]
    for c in range(nv):
        if support[c]:
            w0, w1, w2 = JT[c, 3], JT[c, 4], JT[c, 5]
            out[0, c] = JT[c, 0] + w1 * p[2] - w2 * p[1]
            out[1, c] = JT[c, 1] + w2 * p[0] - w0 * p[2]
            out[2, c] = JT[c, 2] + w0 * p[1] - w1 * p[0]
        else:
            out[0, c] = 0.0
            out[1, c] = 0.0
            out[2, c] = 0.0


@kernel
def frame_jacobians_knot(JT, k, p, supports, first, J):
    """J[j, k] = ``frame_jacobian`` of frame j at knot k, for frames j >= first
    (p [nf, K, 3], supports [nf, nv], J [nf, K, 3, nv]): a knot's frames in one call."""
    for j in range(first, p.shape[0]):
        frame_jacobian(JT, p[j, k], supports[j], J[j, k])


@kernel
def sie_knot(k, da_dq, da_dv, da_du, act, damping, fxs, fus, dt):
    """Knot k of a linearisation that tracks nothing else: fxs[k], fus[k] as
    ``sie_jacobians``, from the ABA derivatives at knot k."""
    sie_jacobians_fill(da_dq, da_dv, da_du, act, damping, dt, fxs[k], fus[k])


@kernel
def derivative_knot(k, da_dq, da_dv, da_du, act, damping, dg, JT, p, support, fxs, fus, Jf, dgs, dt):
    """Knot k of a linearisation, after computeABADerivatives (and the gravity
    derivatives dg) at knot k: fxs[k], fus[k] as ``sie_jacobians``; the first
    tracked frame's Jacobian Jf[k] at its position p[k] (if Jf has rows);
    dgs[k] = dg (if dgs has rows)."""
    n = da_dq.shape[0]
    sie_jacobians_fill(da_dq, da_dv, da_du, act, damping, dt, fxs[k], fus[k])
    if Jf.shape[0] > 0:
        frame_jacobian(JT, p[k], support, Jf[k])
    if dgs.shape[0] > 0:
        for i in range(n):
            for j in range(n):
                dgs[k, i, j] = dg[i, j]


@kernel
def constant_acceleration_jacobians(fxs, fus, dt):
    """Semi-implicit Euler Jacobians fxs [K, 2n, 2n], fus [K, 2n, nu] -> the
    constant-acceleration step's, in place: position rows -= dt/2 (velocity
    rows - [0, I]) (``models.arm_dynamics.ArmDynamicsConstantAcceleration``)."""
    n = fxs.shape[1] // 2
    h = 0.5 * dt
    for k in range(fxs.shape[0]):
        for i in range(n):
            for j in range(2 * n):
                fxs[k, i, j] -= h * fxs[k, n + i, j]
            fxs[k, i, n + i] += h
            for j in range(fus.shape[2]):
                fus[k, i, j] -= h * fus[k, n + i, j]


@kernel
def same_entries(a, b):
    """Whether a and b [K, m] have the same shape and entries (``np.array_equal``, a NaN
    equal to nothing), in one compiled call where numpy takes several."""
    if a.shape[0] != b.shape[0] or a.shape[1] != b.shape[1]:
        return False
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if a[i, j] != b[i, j]:
                return False
    return True
