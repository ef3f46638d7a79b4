"""An exact signed distance of two convex polytopes, as a referee between coal and Drake.

Apart: the smallest of the vertex-triangle distances (both ways) and the
edge-edge distances, which is exact for convex polytopes (the closest points lie
on a vertex-face or an edge-edge pair).  Overlapping: minus the translational
penetration depth, the smallest overlap of the two vertex sets' projections over
the face normals of either hull and the cross products of their edges (the face
normals of the Minkowski difference are among them)."""

import numpy as np
from scipy.spatial import ConvexHull


def _hull(V):
    hull = ConvexHull(V)
    edges = {tuple(sorted((int(u), int(v)))) for a, b, c in hull.simplices for u, v in ((a, b), (b, c), (c, a))}
    return hull.simplices, hull.equations[:, :3], np.array(sorted(edges))


def _segments(p1, q1, p2, q2):
    """[N] distances between segments p1q1 and p2q2 [N, 3] (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = (d1 * d1).sum(-1), (d2 * d2).sum(-1)
    b, c, f = (d1 * d2).sum(-1), (d1 * r).sum(-1), (d2 * r).sum(-1)
    safe_a = np.where(a > 1e-300, a, 1.0)
    den = a * e - b * b
    s = np.where(den > 1e-300, np.clip((b * f - c * e) / np.where(den > 1e-300, den, 1.0), 0, 1), 0.0)
    t = (b * s + f) / e
    s = np.where(t < 0, np.clip(-c / safe_a, 0, 1), np.where(t > 1, np.clip((b - c) / safe_a, 0, 1), s))
    t = np.clip(t, 0, 1)
    point = a <= 1e-300  # the first segment is a point
    s, t = np.where(point, 0.0, s), np.where(point, np.clip(f / e, 0, 1), t)
    return np.linalg.norm(p1 + d1 * s[:, None] - p2 - d2 * t[:, None], axis=-1)


def _points_to_triangles(P, V, F):
    """min over points P [n, 3] and triangles V[F] of their distance."""
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(B - A, C - A)
    n /= np.linalg.norm(n, axis=1)[:, None]
    best = np.inf
    for p in P:
        h = ((p - A) * n).sum(1)
        w = p - h[:, None] * n - A  # the projection on each plane, from A
        v0, v1 = B - A, C - A
        d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
        d20, d21 = (w * v0).sum(1), (w * v1).sum(1)
        den = d00 * d11 - d01 * d01
        beta, gamma = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
        inside = (beta >= 0) & (gamma >= 0) & (beta + gamma <= 1)
        d = np.where(inside, np.abs(h), np.inf)
        pp = np.broadcast_to(p, A.shape)
        for s0, s1 in ((A, B), (B, C), (C, A)):
            d = np.minimum(d, _segments(pp, pp, s0, s1))
        best = min(best, float(d.min()))
    return best


def signed_distance(VA, VB) -> float:
    """Signed distance (m) of the convex hulls of world points VA [n, 3] and VB [m, 3]."""
    VA, VB = np.asarray(VA, dtype=float), np.asarray(VB, dtype=float)
    FA, NA, EA = _hull(VA)
    FB, NB, EB = _hull(VB)
    ea, eb = VA[EA[:, 1]] - VA[EA[:, 0]], VB[EB[:, 1]] - VB[EB[:, 0]]
    cross = np.cross(ea[:, None, :], eb[None, :, :]).reshape(-1, 3)
    norm = np.linalg.norm(cross, axis=1)
    axes = np.vstack([NA, NB, cross[norm > 1e-12] / norm[norm > 1e-12, None]])
    pa, pb = axes @ VA.T, axes @ VB.T
    if np.max(np.maximum(pb.min(1) - pa.max(1), pa.min(1) - pb.max(1))) > 0:  # a separating axis: apart
        i, j = np.repeat(np.arange(len(EA)), len(EB)), np.tile(np.arange(len(EB)), len(EA))
        edge = _segments(VA[EA[i, 0]], VA[EA[i, 1]], VB[EB[j, 0]], VB[EB[j, 1]]).min()
        return min(float(edge), _points_to_triangles(VA, VB, FB), _points_to_triangles(VB, VA, FA))
    return -float(np.min(np.minimum(pa.max(1) - pb.min(1), pb.max(1) - pa.min(1))))
