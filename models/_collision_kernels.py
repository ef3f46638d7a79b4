"""Compiled kernels of ``models.collision``: the joints' world placements and
spatial Jacobian columns along postures, and closed-form signed distances of
spheres to spheres, boxes, cylinders and capsules.

Conventions (as ``models.collision``): a pair (a, b) has signed distance phi
(m, negative when penetrating), witness points p_a on a and p_b on b, and the
unit normal n from a to b, with phi = n . (p_b - p_a).  In penetration p_a is
the point of a deepest inside b and p_b the point of b's surface it would
leave through (coal's convention, checked in tests/models/test_collision.py).
"""

from __future__ import annotations

import math
from pathlib import Path

from armstack.models._jit import SHARED_SOURCES, kernel
from armstack.models._rbd_kernels import REVOLUTE, place_all

_DEPS = (*SHARED_SOURCES, Path(__file__).with_name("_rbd_kernels.py"))

#: Obstacle kinds of ``sphere_pairs`` (a ConvexMesh is measured by coal, not here).
SPHERE, BOX, CYLINDER, CAPSULE = 0, 1, 2, 3


@kernel(deps=_DEPS)
def joint_frames_along(parent, R_place, p_place, axis, kind, qs, Rl, pl, oR, op, S):
    """For each knot k of qs [K, nq]: the joints' world placements oR [K, nj, 3, 3],
    op [K, nj, 3] (joint 0 the universe) and the world spatial Jacobian columns
    S [K, nv, 6] = (v0, w) of each joint (a point p fixed on a body that joint c
    moves has dp/dq_c = v0 + w x p: revolute v0 = op x w, w = oR a; prismatic
    v0 = oR a, w = 0).  Rl, pl [nj, 3, 3] / [nj, 3]: scratch."""
    nj = parent.shape[0]
    for k in range(qs.shape[0]):
        place_all(kind, axis, R_place, p_place, qs[k], Rl, pl)
        for r in range(3):
            for c in range(3):
                oR[k, 0, r, c] = 1.0 if r == c else 0.0
            op[k, 0, r] = 0.0
        for i in range(1, nj):
            par = parent[i]
            for r in range(3):
                s = op[k, par, r]
                for c in range(3):
                    s += oR[k, par, r, c] * pl[i, c]
                op[k, i, r] = s
                for c in range(3):
                    oR[k, i, r, c] = (oR[k, par, r, 0] * Rl[i, 0, c] + oR[k, par, r, 1] * Rl[i, 1, c]
                                      + oR[k, par, r, 2] * Rl[i, 2, c])
            w0 = oR[k, i, 0, 0] * axis[i, 0] + oR[k, i, 0, 1] * axis[i, 1] + oR[k, i, 0, 2] * axis[i, 2]
            w1 = oR[k, i, 1, 0] * axis[i, 0] + oR[k, i, 1, 1] * axis[i, 1] + oR[k, i, 1, 2] * axis[i, 2]
            w2 = oR[k, i, 2, 0] * axis[i, 0] + oR[k, i, 2, 1] * axis[i, 1] + oR[k, i, 2, 2] * axis[i, 2]
            c = i - 1
            if kind[i] == REVOLUTE:
                o0, o1, o2 = op[k, i, 0], op[k, i, 1], op[k, i, 2]
                S[k, c, 0] = o1 * w2 - o2 * w1
                S[k, c, 1] = o2 * w0 - o0 * w2
                S[k, c, 2] = o0 * w1 - o1 * w0
                S[k, c, 3], S[k, c, 4], S[k, c, 5] = w0, w1, w2
            else:
                S[k, c, 0], S[k, c, 1], S[k, c, 2] = w0, w1, w2
                S[k, c, 3] = S[k, c, 4] = S[k, c, 5] = 0.0


@kernel(deps=_DEPS)
def sphere_pairs(centers, radii, pair_a, pair_b, pair_self, ob_kind, ob_R, ob_p, ob_dim, k_of, phi, pa, pb, nrm):
    """Closed-form signed distances of M (sphere, other) pairs.

    Args:
        centers: [K, Ns, 3] world centres of the robot's spheres at each knot; radii [Ns].
        pair_a: [M] sphere index of side a; pair_b: [M] sphere index (self pair)
            or obstacle index (scene pair) of side b; pair_self: [M] bool.
        ob_kind: [No] SPHERE/BOX/CYLINDER/CAPSULE; ob_R [No, 3, 3], ob_p [No, 3]
            the obstacles' world poses; ob_dim [No, 3]: sphere (r, -, -), box half
            sizes, cylinder (r, half length, -), capsule (r, half length, -).
        k_of: [M] the knot of each pair.
        phi [M], pa, pb, nrm [M, 3]: written (phi = n . (pb - pa), n unit from a to b).
    """
    for m in range(pair_a.shape[0]):
        k = k_of[m]
        i = pair_a[m]
        c0, c1, c2 = centers[k, i, 0], centers[k, i, 1], centers[k, i, 2]
        r = radii[i]
        if pair_self[m]:
            j = pair_b[m]
            d0, d1, d2 = centers[k, j, 0] - c0, centers[k, j, 1] - c1, centers[k, j, 2] - c2
            dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if dist > 1e-12:
                n0, n1, n2 = d0 / dist, d1 / dist, d2 / dist
            else:
                n0, n1, n2 = 0.0, 0.0, 1.0
            rb = radii[j]
            phi[m] = dist - r - rb
            pa[m, 0], pa[m, 1], pa[m, 2] = c0 + r * n0, c1 + r * n1, c2 + r * n2
            pb[m, 0] = centers[k, j, 0] - rb * n0
            pb[m, 1] = centers[k, j, 1] - rb * n1
            pb[m, 2] = centers[k, j, 2] - rb * n2
            nrm[m, 0], nrm[m, 1], nrm[m, 2] = n0, n1, n2
            continue
        o = pair_b[m]
        # the centre in the obstacle's frame
        e0, e1, e2 = c0 - ob_p[o, 0], c1 - ob_p[o, 1], c2 - ob_p[o, 2]
        x0 = ob_R[o, 0, 0] * e0 + ob_R[o, 1, 0] * e1 + ob_R[o, 2, 0] * e2
        x1 = ob_R[o, 0, 1] * e0 + ob_R[o, 1, 1] * e1 + ob_R[o, 2, 1] * e2
        x2 = ob_R[o, 0, 2] * e0 + ob_R[o, 1, 2] * e1 + ob_R[o, 2, 2] * e2
        kd = ob_kind[o]
        # s: the closest surface point (obstacle frame), u: the outward unit normal there, sd: signed distance of x
        if kd == SPHERE or kd == CAPSULE:
            rr = ob_dim[o, 0]
            z = 0.0
            if kd == CAPSULE:
                z = min(max(x2, -ob_dim[o, 1]), ob_dim[o, 1])
            d0, d1, d2 = x0, x1, x2 - z
            dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if dist > 1e-12:
                u0, u1, u2 = d0 / dist, d1 / dist, d2 / dist
            else:
                u0, u1, u2 = 1.0, 0.0, 0.0
            sd = dist - rr
            s0, s1, s2 = rr * u0, rr * u1, z + rr * u2
        elif kd == BOX:
            h0, h1, h2 = ob_dim[o, 0], ob_dim[o, 1], ob_dim[o, 2]
            q0, q1, q2 = abs(x0) - h0, abs(x1) - h1, abs(x2) - h2
            if q0 > 0.0 or q1 > 0.0 or q2 > 0.0:
                s0, s1, s2 = min(max(x0, -h0), h0), min(max(x1, -h1), h1), min(max(x2, -h2), h2)
                d0, d1, d2 = x0 - s0, x1 - s1, x2 - s2
                sd = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                u0, u1, u2 = d0 / sd, d1 / sd, d2 / sd
            else:  # inside: the nearest face
                s0, s1, s2 = x0, x1, x2
                u0 = u1 = u2 = 0.0
                if q0 >= q1 and q0 >= q2:
                    sd = q0
                    u0 = 1.0 if x0 >= 0.0 else -1.0
                    s0 = u0 * h0
                elif q1 >= q2:
                    sd = q1
                    u1 = 1.0 if x1 >= 0.0 else -1.0
                    s1 = u1 * h1
                else:
                    sd = q2
                    u2 = 1.0 if x2 >= 0.0 else -1.0
                    s2 = u2 * h2
        else:  # CYLINDER, axis z
            rr, hh = ob_dim[o, 0], ob_dim[o, 1]
            rho = math.sqrt(x0 * x0 + x1 * x1)
            if rho > 1e-12:
                a0, a1 = x0 / rho, x1 / rho
            else:
                a0, a1 = 1.0, 0.0
            dr, dz = rho - rr, abs(x2) - hh
            sz = 1.0 if x2 >= 0.0 else -1.0
            if dr > 0.0 or dz > 0.0:
                cr = min(rho, rr)
                cz = min(max(x2, -hh), hh)
                s0, s1, s2 = cr * a0, cr * a1, cz
                d0, d1, d2 = x0 - s0, x1 - s1, x2 - s2
                sd = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                u0, u1, u2 = d0 / sd, d1 / sd, d2 / sd
            elif dr >= dz:  # inside, nearer the side wall
                sd = dr
                s0, s1, s2 = rr * a0, rr * a1, x2
                u0, u1, u2 = a0, a1, 0.0
            else:  # inside, nearer a cap
                sd = dz
                s0, s1, s2 = x0, x1, sz * hh
                u0, u1, u2 = 0.0, 0.0, sz
        # back to the world: n from the sphere to the obstacle is -u
        w0 = ob_R[o, 0, 0] * u0 + ob_R[o, 0, 1] * u1 + ob_R[o, 0, 2] * u2
        w1 = ob_R[o, 1, 0] * u0 + ob_R[o, 1, 1] * u1 + ob_R[o, 1, 2] * u2
        w2 = ob_R[o, 2, 0] * u0 + ob_R[o, 2, 1] * u1 + ob_R[o, 2, 2] * u2
        phi[m] = sd - r
        nrm[m, 0], nrm[m, 1], nrm[m, 2] = -w0, -w1, -w2
        pa[m, 0], pa[m, 1], pa[m, 2] = c0 - r * w0, c1 - r * w1, c2 - r * w2
        for t in range(3):
            pb[m, t] = ob_p[o, t] + ob_R[o, t, 0] * s0 + ob_R[o, t, 1] * s1 + ob_R[o, t, 2] * s2
