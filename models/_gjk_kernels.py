"""Compiled kernels of ``models.narrow_phase``: the screening bounds of every
pair at every knot, GJK distances of separated convex pairs on support
functions, and the Jacobian rows of the measured pairs.

Conventions (as ``models.collision``): a pair (a, b) has signed distance phi
(m), witness points p_a on a and p_b on b (world frame), and the unit normal n
from a to b, with phi = n . (p_b - p_a); dphi/dq = n' (J_b(p_b) - J_a(p_a)).

Geometries (``convex_pairs``): a table of G convex shapes, each of a kind
(SPHERE, BOX, CYLINDER, CAPSULE, HULL), dimensions (sphere (r, -, -), box
half sizes, cylinder and capsule (r, half length, -), axis z), a pose in the
frame of the joint that moves it (joint -1: posed in the world) and, for a
hull, its vertices (rows v0 .. v0 + nv of one array).  A sphere is its centre
and a capsule its axis segment (the cores) grown by the radius: GJK measures
the cores and the radii are subtracted, which is exact whenever the cores are
apart (the depth of a ball-swept shape into a convex set is the radius minus
the core's distance).

GJK (Gilbert, Johnson, Keerthi 1988) on the Minkowski difference A - B: the
closest point of the current simplex to the origin is found over all its faces
(the affine projection of each face, kept where its barycentric coordinates
are >= 0, smallest norm wins), and the iteration stops when the gap between
|v| and the support's lower bound v.w/|v| is below ``tol`` (m), when no point
improves |v| (then the gap must be below 100 tol), or fails (ok False) after ``MAX_ITERATIONS`` or when the cores
come within ``touch`` (m) of each other: those pairs are left to coal's
GJK/EPA.
"""

from __future__ import annotations

import math
import numpy as np

from armstack.models._jit import SHARED_SOURCES, kernel

_DEPS = (*SHARED_SOURCES,)

#: Geometry kinds of ``convex_pairs`` (the first four as ``_collision_kernels``' obstacle kinds).
SPHERE, BOX, CYLINDER, CAPSULE, HULL = 0, 1, 2, 3, 4
#: GJK iterations before a pair is left to coal.
MAX_ITERATIONS = 128


@kernel(deps=_DEPS)
def pair_bounds(oR, op, elem_joint, elem_c, elem_r, pair_a, pair_b, pair_self, bc, bR, bh, sc, sr, centres, lb):
    """The cheap lower bounds on phi of every pair at every knot (``models.collision``).

    Args:
        oR, op: [K, nj, 3, 3], [K, nj, 3] the joints' world placements.
        elem_joint: [E] the joint moving each robot element; elem_c [E, 3] its
            bounding-sphere centre in that joint's frame (m), elem_r [E] the radius.
        pair_a, pair_b, pair_self: [P] element a; element b (self) or obstacle b; self?
        bc, bR, bh: [No, 3], [No, 3, 3], [No, 3] the obstacles' bounding boxes;
            sc, sr: [No, 3], [No] their bounding spheres.
        centres: [K, E, 3] written: the elements' world centres.
        lb: [K, P] written (m).
    """
    E = elem_joint.shape[0]
    for k in range(oR.shape[0]):
        for e in range(E):
            j = elem_joint[e]
            for r in range(3):
                centres[k, e, r] = (op[k, j, r] + oR[k, j, r, 0] * elem_c[e, 0] + oR[k, j, r, 1] * elem_c[e, 1]
                                    + oR[k, j, r, 2] * elem_c[e, 2])
        for m in range(pair_a.shape[0]):
            a, b = pair_a[m], pair_b[m]
            x0, x1, x2 = centres[k, a, 0], centres[k, a, 1], centres[k, a, 2]
            if pair_self[m]:
                d0, d1, d2 = centres[k, b, 0] - x0, centres[k, b, 1] - x1, centres[k, b, 2] - x2
                lb[k, m] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - elem_r[a] - elem_r[b]
                continue
            e0, e1, e2 = x0 - bc[b, 0], x1 - bc[b, 1], x2 - bc[b, 2]
            out, inside = 0.0, -np.inf
            for c in range(3):
                t = abs(bR[b, 0, c] * e0 + bR[b, 1, c] * e1 + bR[b, 2, c] * e2) - bh[b, c]
                if t > 0.0:
                    out += t * t
                inside = max(inside, t)
            box = math.sqrt(out) + min(inside, 0.0)
            d0, d1, d2 = x0 - sc[b, 0], x1 - sc[b, 1], x2 - sc[b, 2]
            ball = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - sr[b]
            lb[k, m] = max(box, ball) - elem_r[a]


@kernel(deps=_DEPS)
def pair_gradients(S, kk, ii, elem_joint, pair_a, pair_b, pair_self, support, pa, pb, nrm, J):
    """Writes J[kk[m], ii[m]] = n' (J_b(p_b) - J_a(p_a)) [nv] for the M measured pairs.

    Args:
        S: [K, nv, 6] the joints' world spatial Jacobian columns (v0, w).
        kk, ii: [M] knot and pair of each measured pair.
        elem_joint, pair_a, pair_b, pair_self: as ``pair_bounds`` (obstacles do not move).
        support: [nj, nv] bool, the velocity coordinates moving each joint.
        pa, pb, nrm: [M, 3] witness points and normals (world frame).
        J: [K, P, nv] written at the measured rows.
    """
    nv = S.shape[1]
    for m in range(kk.shape[0]):
        k, i = kk[m], ii[m]
        ja = elem_joint[pair_a[i]]
        jb = elem_joint[pair_b[i]] if pair_self[i] else 0
        n0, n1, n2 = nrm[m, 0], nrm[m, 1], nrm[m, 2]
        ca0 = pa[m, 1] * n2 - pa[m, 2] * n1
        ca1 = pa[m, 2] * n0 - pa[m, 0] * n2
        ca2 = pa[m, 0] * n1 - pa[m, 1] * n0
        cb0 = pb[m, 1] * n2 - pb[m, 2] * n1
        cb1 = pb[m, 2] * n0 - pb[m, 0] * n2
        cb2 = pb[m, 0] * n1 - pb[m, 1] * n0
        for c in range(nv):
            v = S[k, c, 0] * n0 + S[k, c, 1] * n1 + S[k, c, 2] * n2
            g = 0.0
            if support[jb, c]:
                g += v + S[k, c, 3] * cb0 + S[k, c, 4] * cb1 + S[k, c, 5] * cb2
            if support[ja, c]:
                g -= v + S[k, c, 3] * ca0 + S[k, c, 4] * ca1 + S[k, c, 5] * ca2
            J[k, i, c] = g


@kernel(deps=_DEPS)
def support_point(kind, dim, v0, nv, verts, adj_start, adj, hint, R, p, d0, d1, d2):
    """(x, y, z, i): the point of a posed geometry's core farthest along the world
    direction d (world frame) and, for a hull, its vertex i (found by climbing the
    hull's edges, ``adj_start`` / ``adj``, from vertex ``hint``: on a convex
    polytope a vertex no neighbour improves on is a maximum)."""
    l0 = R[0, 0] * d0 + R[1, 0] * d1 + R[2, 0] * d2
    l1 = R[0, 1] * d0 + R[1, 1] * d1 + R[2, 1] * d2
    l2 = R[0, 2] * d0 + R[1, 2] * d1 + R[2, 2] * d2
    s0 = s1 = s2 = 0.0
    arg = 0
    if kind == HULL:
        arg = hint if v0 <= hint < v0 + nv else v0
        best = verts[arg, 0] * l0 + verts[arg, 1] * l1 + verts[arg, 2] * l2
        moved = True
        while moved:
            moved = False
            for e in range(adj_start[arg], adj_start[arg + 1]):
                i = adj[e]
                t = verts[i, 0] * l0 + verts[i, 1] * l1 + verts[i, 2] * l2
                if t > best:
                    best, arg, moved = t, i, True
        s0, s1, s2 = verts[arg, 0], verts[arg, 1], verts[arg, 2]
    elif kind == BOX:
        s0 = dim[0] if l0 >= 0.0 else -dim[0]
        s1 = dim[1] if l1 >= 0.0 else -dim[1]
        s2 = dim[2] if l2 >= 0.0 else -dim[2]
    elif kind == CYLINDER:
        rho = math.sqrt(l0 * l0 + l1 * l1)
        if rho > 0.0:
            s0, s1 = dim[0] * l0 / rho, dim[0] * l1 / rho
        s2 = dim[1] if l2 >= 0.0 else -dim[1]
    elif kind == CAPSULE:
        s2 = dim[1] if l2 >= 0.0 else -dim[1]
    return (R[0, 0] * s0 + R[0, 1] * s1 + R[0, 2] * s2 + p[0], R[1, 0] * s0 + R[1, 1] * s1 + R[1, 2] * s2 + p[1],
            R[2, 0] * s0 + R[2, 1] * s1 + R[2, 2] * s2 + p[2], arg)


@kernel(deps=_DEPS)
def closest_on_simplex(W, n, lam, idx, mu, G):
    """The point of the simplex W[:n] (n <= 4 points, rows) nearest the origin:
    over every face that holds the newest point W[n - 1] (GJK's new support
    point is in the face nearest the origin), the affine projection of the
    origin where its barycentric coordinates are >= 0; the smallest wins.
    Writes lam [4] (zero off the face) and returns (mask of the face's points,
    v0, v1, v2).  idx [4] (int), mu [4], G [3, 4]: scratch."""
    best, best_mask = np.inf, 0
    b0 = b1 = b2 = 0.0
    newest = 1 << (n - 1)
    for mask in range(1, 1 << n):
        if not mask & newest:
            continue
        s = 0
        for i in range(n):
            if mask >> i & 1:
                idx[s] = i
                s += 1
        y = idx[0]
        # Gram system of the edges e_i = W[idx_i] - W[y]: (E'E) mu = -E' W[y]
        for r in range(s - 1):
            er = idx[r + 1]
            for c in range(s - 1):
                ec = idx[c + 1]
                G[r, c] = ((W[er, 0] - W[y, 0]) * (W[ec, 0] - W[y, 0]) + (W[er, 1] - W[y, 1]) * (W[ec, 1] - W[y, 1])
                           + (W[er, 2] - W[y, 2]) * (W[ec, 2] - W[y, 2]))
            G[r, 3] = -((W[er, 0] - W[y, 0]) * W[y, 0] + (W[er, 1] - W[y, 1]) * W[y, 1]
                        + (W[er, 2] - W[y, 2]) * W[y, 2])
        scale = 1.0
        for r in range(s - 1):
            scale *= G[r, r]
        ok = True
        # Gaussian elimination (the Gram matrix is symmetric positive semi-definite: no pivoting)
        for r in range(s - 1):
            if G[r, r] <= 1e-13 * max(scale, 1e-300) ** (1.0 / max(s - 1, 1)):
                ok = False
                break
            for r2 in range(r + 1, s - 1):
                f = G[r2, r] / G[r, r]
                for c in range(r, s - 1):
                    G[r2, c] -= f * G[r, c]
                G[r2, 3] -= f * G[r, 3]
        if not ok:
            continue
        total = 0.0
        for r in range(s - 2, -1, -1):
            t = G[r, 3]
            for c in range(r + 1, s - 1):
                t -= G[r, c] * mu[c + 1]
            mu[r + 1] = t / G[r, r]
            total += mu[r + 1]
        mu[0] = 1.0 - total
        valid = True
        for r in range(s):
            if mu[r] < 0.0:
                valid = False
        if not valid:
            continue
        v0 = v1 = v2 = 0.0
        for r in range(s):
            v0 += mu[r] * W[idx[r], 0]
            v1 += mu[r] * W[idx[r], 1]
            v2 += mu[r] * W[idx[r], 2]
        vv = v0 * v0 + v1 * v1 + v2 * v2
        if vv < best:
            best, best_mask, b0, b1, b2 = vv, mask, v0, v1, v2
            for r in range(4):
                lam[r] = 0.0
            for r in range(s):
                lam[idx[r]] = mu[r]
    return best_mask, b0, b1, b2


@kernel(deps=_DEPS)
def convex_pairs(kind, dim, v0, nvert, verts, adj_start, adj, mid, joint, R_J, p_J, oR, op, pair_ga, pair_gb, k_of, slot, last, tol,
                 touch, phi, pa, pb, nrm, ok, R_W, p_W):
    """GJK signed distances of M pairs of convex geometries (module docstring).

    Args:
        kind, dim, v0, nvert, verts: [G], [G, 3], [G], [G], [Nv, 3] the geometries;
            adj_start [Nv + 1], adj: the hulls' vertex neighbours (CSR, global vertex rows);
            mid [G, 3]: a point inside each core (its own frame), where GJK starts.
        joint, R_J, p_J: [G], [G, 3, 3], [G, 3] the joint moving each (-1: the world)
            and its pose in that joint's frame (or the world).
        oR, op: [K, nj, 3, 3], [K, nj, 3] the joints' world placements.
        pair_ga, pair_gb, k_of: [M] the two geometries and the knot of each pair.
        slot: [M] the pair's row in ``last`` [P, 6], which holds the last GJK
            direction found for it, (column 3) its knot and (4, 5) the last hull
            vertices of its supports: a pair measured at knot k - 1 starts at knot k
            from there (warm start; -1 in column 3: none).
        tol: the distance accuracy (m); touch: cores closer than this go to coal (m).
        phi [M], pa, pb, nrm [M, 3]: written where ok.
        ok: [M] written: False where GJK leaves the pair to coal.
        R_W, p_W: [M, 2, 3, 3], [M, 2, 3] written: the world poses of the two geometries.
    """
    Ra, Rb = np.empty((3, 3)), np.empty((3, 3))
    ta, tb = np.empty(3), np.empty(3)
    W, A, B = np.empty((4, 3)), np.empty((4, 3)), np.empty((4, 3))
    lam, lt = np.zeros(4), np.zeros(4)
    idx, mu, G = np.empty(4, dtype=np.int64), np.empty(4), np.empty((3, 4))
    for m in range(pair_ga.shape[0]):
        k = k_of[m]
        for side in range(2):
            g = pair_ga[m] if side == 0 else pair_gb[m]
            Rs, ts = (Ra, ta) if side == 0 else (Rb, tb)
            j = joint[g]
            if j < 0:
                for r in range(3):
                    ts[r] = p_J[g, r]
                    for c in range(3):
                        Rs[r, c] = R_J[g, r, c]
            else:
                for r in range(3):
                    ts[r] = (op[k, j, r] + oR[k, j, r, 0] * p_J[g, 0] + oR[k, j, r, 1] * p_J[g, 1]
                             + oR[k, j, r, 2] * p_J[g, 2])
                    for c in range(3):
                        Rs[r, c] = (oR[k, j, r, 0] * R_J[g, 0, c] + oR[k, j, r, 1] * R_J[g, 1, c]
                                    + oR[k, j, r, 2] * R_J[g, 2, c])
        ga, gb = pair_ga[m], pair_gb[m]
        for r in range(3):
            p_W[m, 0, r], p_W[m, 1, r] = ta[r], tb[r]
            for c in range(3):
                R_W[m, 0, r, c], R_W[m, 1, r, c] = Ra[r, c], Rb[r, c]
        # the first direction: between the cores' centres (their vertices' mean for hulls)
        x0 = x1 = x2 = 0.0
        for r in range(3):
            d = (ta[r] + Ra[r, 0] * mid[ga, 0] + Ra[r, 1] * mid[ga, 1] + Ra[r, 2] * mid[ga, 2]
                 - tb[r] - Rb[r, 0] * mid[gb, 0] - Rb[r, 1] * mid[gb, 1] - Rb[r, 2] * mid[gb, 2])
            if r == 0:
                x0 = d
            elif r == 1:
                x1 = d
            else:
                x2 = d
        sl = slot[m]
        ha, hb = int(last[sl, 4]), int(last[sl, 5])
        if last[sl, 3] == k - 1 and k > 0:
            x0, x1, x2 = last[sl, 0], last[sl, 1], last[sl, 2]
        if x0 * x0 + x1 * x1 + x2 * x2 < 1e-24:
            x0, x1, x2 = 1.0, 0.0, 0.0
        n = 0
        vv = np.inf
        done = False
        gap = np.inf
        for _it in range(MAX_ITERATIONS):
            a0, a1, a2, ha = support_point(kind[ga], dim[ga], v0[ga], nvert[ga], verts, adj_start, adj, ha, Ra, ta,
                                           -x0, -x1, -x2)
            c0, c1, c2, hb = support_point(kind[gb], dim[gb], v0[gb], nvert[gb], verts, adj_start, adj, hb, Rb, tb,
                                           x0, x1, x2)
            w0, w1, w2 = a0 - c0, a1 - c1, a2 - c2
            if n > 0:
                gap = vv - (x0 * w0 + x1 * w1 + x2 * w2)
                if gap <= tol * math.sqrt(vv):
                    done = True
                    break
            dup = False
            for i in range(n):
                if W[i, 0] == w0 and W[i, 1] == w1 and W[i, 2] == w2:
                    dup = True
            if dup:
                done = n > 0 and gap <= 100.0 * tol * math.sqrt(vv)
                break
            W[n, 0], W[n, 1], W[n, 2] = w0, w1, w2
            A[n, 0], A[n, 1], A[n, 2] = a0, a1, a2
            B[n, 0], B[n, 1], B[n, 2] = c0, c1, c2
            n += 1
            mask, y0, y1, y2 = closest_on_simplex(W, n, lt, idx, mu, G)
            yy = y0 * y0 + y1 * y1 + y2 * y2
            if mask == 0 or n == 4 and mask == 15 or yy < touch * touch:
                break  # degenerate, or the origin inside: the cores meet
            if yy >= vv:  # no progress: v is as close as double precision gets
                n -= 1
                done = gap <= 100.0 * tol * math.sqrt(vv)
                break
            s = 0
            for i in range(n):
                if mask >> i & 1:
                    for c in range(3):
                        W[s, c], A[s, c], B[s, c] = W[i, c], A[i, c], B[i, c]
                    lam[s] = lt[i]
                    s += 1
            n = s
            x0, x1, x2, vv = y0, y1, y2, yy
        if not done or vv < touch * touch:
            ok[m] = False
            last[sl, 3] = -1.0
            continue
        last[sl, 0], last[sl, 1], last[sl, 2], last[sl, 3] = x0, x1, x2, k
        last[sl, 4], last[sl, 5] = ha, hb
        # the witness points of the cores: the face's barycentric combination
        p0 = p1 = p2 = q0 = q1 = q2 = 0.0
        for i in range(n):
            p0 += lam[i] * A[i, 0]
            p1 += lam[i] * A[i, 1]
            p2 += lam[i] * A[i, 2]
            q0 += lam[i] * B[i, 0]
            q1 += lam[i] * B[i, 1]
            q2 += lam[i] * B[i, 2]
        d = math.sqrt(vv)
        u0, u1, u2 = -x0 / d, -x1 / d, -x2 / d
        ra = dim[ga, 0] if kind[ga] == SPHERE or kind[ga] == CAPSULE else 0.0
        rb = dim[gb, 0] if kind[gb] == SPHERE or kind[gb] == CAPSULE else 0.0
        phi[m] = d - ra - rb
        pa[m, 0], pa[m, 1], pa[m, 2] = p0 + ra * u0, p1 + ra * u1, p2 + ra * u2
        pb[m, 0], pb[m, 1], pb[m, 2] = q0 - rb * u0, q1 - rb * u1, q2 - rb * u2
        nrm[m, 0], nrm[m, 1], nrm[m, 2] = u0, u1, u2
        ok[m] = True
