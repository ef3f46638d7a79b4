"""The queries behind ``models.collision.CollisionModel.distances_along``: the
screening bounds of every pair at every knot, the signed distances of the
measured pairs, and their Jacobian rows (conventions: ``models.collision``).

Methods: bounds and Jacobian rows in compiled kernels (``_gjk_kernels``),
one call for all knots; distances of separated convex pairs by a compiled GJK
on support functions (``_gjk_kernels.convex_pairs``), spheres against spheres,
boxes, cylinders and capsules by closed forms (``_collision_kernels.sphere_pairs``),
and coal's GJK/EPA for what GJK leaves (penetration, touching cores, no
convergence): ``GJK_TOLERANCE`` first, ``GJK_FALLBACK_TOLERANCE`` when coal's
EPA gives no distance.

coal's EPA at the tight tolerance sometimes fails on a curved shape (a
cylinder's support is not a polytope's, so EPA cannot finish at 1e-8): it
returns -DBL_MAX, or, more quietly, stops on a face of its polytope that is not
the nearest, a depth several times the true one (a Panda link-6 hull 2 cm into
the post reported 22 cm deep, its overlap along that normal; the minimum of
h_A(u) + h_B(-u) over directions u, and coal at 1e-6 or 1e-7, give 1.9 cm).
Each EPA answer is the overlap along its normal, an upper bound on the depth
when it is wrong, so a penetrating pair with a curved shape is measured at
both tolerances and the shallower answer is kept when they disagree by more
than ``CURVED_EPA_SLACK`` (they agree to ~1e-6 m otherwise, and the tight one
is kept, for finite differences).
"""

from __future__ import annotations

import numpy as np

from armstack.models import _collision_kernels as ck
from armstack.models import _gjk_kernels as gk
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Sphere
from armstack.models.shapes_geometry import bounding_box, bounding_sphere, coal_geometry

__all__ = ["GJK_FALLBACK_TOLERANCE", "GJK_TOLERANCE", "GJK_ACCURACY", "NarrowPhase"]

#: coal's GJK / EPA tolerances: tight, so that finite differences of phi are meaningful
#: (at 1e-10 coal's EPA fails on some deep hull-cylinder penetrations and returns -DBL_MAX).
GJK_TOLERANCE = 1e-8
#: The tolerance of the second try, when coal's first answer is no distance (EPA failed).
GJK_FALLBACK_TOLERANCE = 1e-6
#: A penetrating pair with a curved shape whose EPA at ``GJK_FALLBACK_TOLERANCE`` is
#: shallower than at ``GJK_TOLERANCE`` by more than this (m) takes the shallower answer.
CURVED_EPA_SLACK = 1e-4
#: The compiled GJK's distance accuracy (m) and the core distance below which coal measures (m).
GJK_ACCURACY, GJK_TOUCH = 1e-10, 1e-6


def _geometry_table(shapes, joints, centres=None, radii=None):
    """The ``convex_pairs`` arrays of shapes (posed in their joint's frame, joint -1:
    the world), or of spheres (centres [E, 3] in their joint's frame, radii [E])."""
    G = len(joints)
    kind, dim = np.zeros(G, dtype=np.int64), np.zeros((G, 3))
    v0, nv, R, p, V = np.zeros(G, dtype=np.int64), np.zeros(G, dtype=np.int64), np.tile(np.eye(3), (G, 1, 1)), \
        np.zeros((G, 3)), [np.zeros((0, 3))]
    edges = [np.zeros((0, 2), dtype=np.int64)]
    count = 0
    for g in range(G):
        if shapes is None:
            kind[g], dim[g, 0], p[g] = gk.SPHERE, radii[g], centres[g]
            continue
        s = shapes[g]
        R[g], p[g] = s.rotation, s.position
        if isinstance(s, Box):
            kind[g], dim[g] = gk.BOX, np.asarray(s.size) / 2
        elif isinstance(s, Sphere):
            kind[g], dim[g, 0] = gk.SPHERE, s.radius
        elif isinstance(s, (Cylinder, Capsule)):
            kind[g] = gk.CYLINDER if isinstance(s, Cylinder) else gk.CAPSULE
            dim[g, :2] = s.radius, s.length / 2
        else:
            kind[g], v0[g], nv[g] = gk.HULL, count, len(s.vertices)
            V.append(np.asarray(s.vertices, dtype=float))
            F = np.asarray(s.faces, dtype=np.int64) + count
            edges.append(np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
            count += len(s.vertices)
    return [kind, dim, v0, nv, np.ascontiguousarray(np.concatenate(V)), np.concatenate(edges),
            np.asarray(joints, dtype=np.int64), np.ascontiguousarray(R), np.ascontiguousarray(p)]


def _adjacency(edges, n):
    """(start [n + 1], neighbours) of the undirected edges [e, 2] over n vertices (CSR)."""
    e = np.unique(np.r_[edges, edges[:, ::-1]], axis=0) if len(edges) else np.zeros((0, 2), dtype=np.int64)
    start = np.zeros(n + 1, dtype=np.int64)
    np.add.at(start, e[:, 0] + 1, 1)
    return np.cumsum(start), np.ascontiguousarray(e[:, 1], dtype=np.int64)


def _mids(table) -> np.ndarray:
    """[G, 3] the hulls' vertex means (the primitives' centres: 0) of a ``_geometry_table``."""
    mid = np.zeros((len(table[0]), 3))
    for g in np.flatnonzero(table[0] == gk.HULL):
        mid[g] = table[4][table[2][g]:table[2][g] + table[3][g]].mean(axis=0)
    return mid


def robot_part(elements, elem_joint, centres=None, radii=None) -> tuple:
    """What a ``NarrowPhase`` holds of the robot alone (its geometry table, the table's
    vertex adjacency, the hulls' vertex means, the coal geometries): made once for an
    arm's shapes, it is shared by the narrow phases of every scene (``robot=``)."""
    import coal

    table = _geometry_table(elements, np.ascontiguousarray(elem_joint, dtype=np.int64), centres, radii)
    geom = [coal.Sphere(float(r)) for r in radii] if elements is None else [coal_geometry(s) for s in elements]
    return table, _adjacency(table[5], len(table[4])), _mids(table), geom


class NarrowPhase:
    """Bounds, distances and Jacobian rows of a ``CollisionModel``'s pairs.

    Args:
        elements: the robot's elements, shapes posed in their joint's frame
            ("hull"), or None with ``centres`` [E, 3], ``radii`` [E] ("spheres").
        elem_joint: [E] the joint moving each element.
        elem_c, elem_r: [E, 3], [E] their bounding spheres (joint frame).
        obstacles: the scene's shapes (world frame).
        pair_a, pair_b, pair_self: [P] the pairs (element a; element or obstacle b).
        support: [nj, nv] bool, the velocity coordinates moving each joint.
        names: [P] the pairs' names (for errors).
        robot: ``robot_part`` of these elements, made before (else made here).
    """

    def __init__(self, elements, elem_joint, elem_c, elem_r, obstacles, pair_a, pair_b, pair_self, support, names,
                 *, centres=None, radii=None, robot=None):
        import coal

        self.elem_joint, self.elem_c, self.elem_r = (np.ascontiguousarray(elem_joint, dtype=np.int64),
                                                     np.ascontiguousarray(elem_c, dtype=float).reshape(-1, 3),
                                                     np.ascontiguousarray(elem_r, dtype=float))
        self.pair_a, self.pair_b = np.ascontiguousarray(pair_a, dtype=np.int64), np.ascontiguousarray(pair_b, dtype=np.int64)
        self.pair_self, self.support, self.names = np.ascontiguousarray(pair_self, dtype=bool), support, names
        self.spheres = elements is None
        E, No = len(self.elem_joint), len(obstacles)  # noqa: N806
        boxes = [bounding_box(o) for o in obstacles]
        self.obs_bc = np.ascontiguousarray(np.array([b[0] for b in boxes]).reshape(-1, 3))
        self.obs_bR = np.ascontiguousarray(np.array([b[1] for b in boxes]).reshape(-1, 3, 3))
        self.obs_bh = np.ascontiguousarray(np.array([b[2] for b in boxes]).reshape(-1, 3))
        sph = [bounding_sphere(o) for o in obstacles]
        self.obs_sc = np.ascontiguousarray(np.array([b[0] for b in sph]).reshape(-1, 3))
        self.obs_sr = np.ascontiguousarray(np.array([b[1] for b in sph]))
        # the geometry table of convex_pairs: the elements, then the obstacles (the scene's
        # vertices numbered after the robot's, so the two adjacencies (CSR) join end to end)
        if robot is None:
            robot = robot_part(None if self.spheres else elements, self.elem_joint, centres, radii)
        (rtable, (rstart, rnext), rmid, self.geom), nvr = robot, len(robot[0][4])
        scene = _geometry_table(list(obstacles), -np.ones(No, dtype=np.int64))
        sstart, snext = _adjacency(scene[5], len(scene[4]))
        smid = _mids(scene)
        scene[2] = scene[2] + nvr
        # every field joined but the edges (field 5), which enter as the adjacency
        join = [np.ascontiguousarray(np.concatenate([r, s])) for f, (r, s) in enumerate(zip(rtable, scene)) if f != 5]
        adjacency = (np.concatenate([rstart, rstart[-1] + sstart[1:]]), np.concatenate([rnext, snext + nvr]))
        self.table = [*join[:5], *adjacency, np.concatenate([rmid, smid]), *join[5:]]
        self.curved = np.isin(join[0], (gk.SPHERE, gk.CYLINDER, gk.CAPSULE))
        self.pair_ga = self.pair_a
        self.pair_gb = np.ascontiguousarray(np.where(self.pair_self, self.pair_b, E + self.pair_b))
        # coal, for what GJK leaves
        self.req = coal.DistanceRequest()
        self.req.enable_signed_distance = True
        self.req.gjk_tolerance = self.req.epa_tolerance = GJK_TOLERANCE
        self.req_fallback = coal.DistanceRequest()
        self.req_fallback.gjk_tolerance = self.req_fallback.epa_tolerance = GJK_FALLBACK_TOLERANCE
        self.res = coal.DistanceResult()
        self.obs_geom = [coal_geometry(o) for o in obstacles]
        # the obstacles as the closed forms take them (spheres)
        codes = {Sphere: ck.SPHERE, Box: ck.BOX, Cylinder: ck.CYLINDER, Capsule: ck.CAPSULE}
        self.obs_mesh = np.array([isinstance(o, ConvexMesh) for o in obstacles], dtype=bool)
        self.ob_kind = np.array([codes.get(type(o), -1) for o in obstacles], dtype=np.int64)
        self.ob_R = np.ascontiguousarray(np.array([o.rotation for o in obstacles], dtype=float).reshape(No, 3, 3))
        self.ob_p = np.ascontiguousarray(np.array([o.position for o in obstacles], dtype=float).reshape(No, 3))
        self.ob_dim = np.ascontiguousarray(self.table[1][E:])
        # the closed forms' pairs: sphere-sphere, and spheres against primitives
        self.closed_form = self.spheres & (self.pair_self | ~self.obs_mesh[np.where(self.pair_self, 0, self.pair_b)]
                                           if No else self.pair_self)

    def bounds(self, oR, op):
        """([K, P] the lower bounds on phi (m), [K, E, 3] the elements' world centres)."""
        K = len(oR)
        lb, centres = np.empty((K, len(self.pair_a))), np.empty((K, len(self.elem_joint), 3))
        gk.pair_bounds(oR, op, self.elem_joint, self.elem_c, self.elem_r, self.pair_a, self.pair_b, self.pair_self,
                       self.obs_bc, self.obs_bR, self.obs_bh, self.obs_sc, self.obs_sr, centres, lb)
        return lb, centres

    def measure(self, oR, op, centres, k_of, idx):
        """(phi [M], p_a, p_b, n [M, 3]) of the pairs idx [M] at the knots k_of [M]."""
        M = len(idx)
        phi, pa, pb, nrm = np.empty(M), np.empty((M, 3)), np.empty((M, 3)), np.empty((M, 3))
        if M == 0:
            return phi, pa, pb, nrm
        k_of, idx = np.ascontiguousarray(k_of, dtype=np.int64), np.ascontiguousarray(idx, dtype=np.int64)
        ok = np.zeros(M, dtype=bool)
        if self.spheres:
            fast = self.closed_form[idx]
            if fast.any():
                f = np.flatnonzero(fast)
                out = np.empty(len(f)), np.empty((len(f), 3)), np.empty((len(f), 3)), np.empty((len(f), 3))
                ck.sphere_pairs(centres, self.elem_r, self.pair_a[idx[f]], self.pair_b[idx[f]], self.pair_self[idx[f]],
                                self.ob_kind, self.ob_R, self.ob_p, self.ob_dim, k_of[f], *out)
                phi[f], pa[f], pb[f], nrm[f] = out
                ok[f] = True
        gjk = np.flatnonzero(~ok)
        if len(gjk) == 0:
            return phi, pa, pb, nrm
        sub = gjk if len(gjk) < M else slice(None)
        g_idx = idx[sub]
        G = len(gjk)  # noqa: N806
        out = np.empty(G), np.empty((G, 3)), np.empty((G, 3)), np.empty((G, 3)), np.zeros(G, dtype=bool)
        R_W, p_W = np.empty((G, 2, 3, 3)), np.empty((G, 2, 3))
        gk.convex_pairs(*self.table, oR, op, np.ascontiguousarray(self.pair_ga[g_idx]),
                        np.ascontiguousarray(self.pair_gb[g_idx]), np.ascontiguousarray(k_of[sub]),
                        np.ascontiguousarray(g_idx), np.full((len(self.pair_a), 6), -1.0), GJK_ACCURACY, GJK_TOUCH,
                        *out, R_W, p_W)
        phi[sub], pa[sub], pb[sub], nrm[sub] = out[:4]
        for r in np.flatnonzero(~out[4]):
            rows = gjk[r]
            phi[rows], pa[rows], pb[rows], nrm[rows] = self._coal(idx[rows], R_W[r], p_W[r])
        return phi, pa, pb, nrm

    def _coal(self, i, R_W, p_W):
        """coal's (phi, p_a, p_b, n) of pair i, its geometries at the world poses R_W [2, 3, 3], p_W [2, 3]."""
        import coal

        Ta, Tb = coal.Transform3s(R_W[0], p_W[0]), coal.Transform3s(R_W[1], p_W[1])
        ga = self.geom[self.pair_a[i]]
        gb = self.geom[self.pair_b[i]] if self.pair_self[i] else self.obs_geom[self.pair_b[i]]
        res = self.res
        res.clear()
        d = coal.distance(ga, Ta, gb, Tb, self.req, res)
        curved = self.curved[self.pair_ga[i]] or self.curved[self.pair_gb[i]]
        if -1e3 < d < 0.0 and curved:
            out = d, res.getNearestPoint1(), res.getNearestPoint2(), res.normal
            res.clear()
            d2 = coal.distance(ga, Ta, gb, Tb, self.req_fallback, res)
            if not d2 > d + CURVED_EPA_SLACK:
                return out
            d = d2  # the tight EPA stopped on a face too deep: the looser one's (see the module docstring)
        elif not -1e3 < d < 1e6:  # EPA failed (-DBL_MAX): once more, less tight
            res.clear()
            d = coal.distance(ga, Ta, gb, Tb, self.req_fallback, res)
        if not -1e3 < d < 1e6:  # pragma: no cover - not seen
            raise RuntimeError(f"coal gave no distance for {self.names[i]}: {d!r}")
        return d, res.getNearestPoint1(), res.getNearestPoint2(), res.normal

    def gradients(self, S, kk, ii, pa, pb, nrm, J):
        """Writes J[kk, ii] = n' (J_b(p_b) - J_a(p_a)) (``_gjk_kernels.pair_gradients``)."""
        gk.pair_gradients(S, np.ascontiguousarray(kk, dtype=np.int64), np.ascontiguousarray(ii, dtype=np.int64),
                          self.elem_joint, self.pair_a, self.pair_b, self.pair_self, self.support, pa, pb, nrm, J)
