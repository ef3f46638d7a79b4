"""Bounding volumes, sphere covers and coal geometries of the scene's shapes
(``models.scene``), for ``models.collision``.

Frames: each function works in the frame the shape is posed in (a shape's
``position`` / ``rpy`` place it there), so the same code serves obstacles
(world frame) and robot shapes (their joint's frame).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from armstack.models import hulls
from armstack.models.errors import URDFError
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Shape, Sphere

__all__ = ["srdf_disabled_pairs", "bounding_box", "bounding_sphere", "coal_geometry", "cover_excess", "fit_spheres", "shape_points", "signed_box_distance"]


def shape_points(shape: Shape, *, sides: int = 16) -> np.ndarray | None:
    """[n, 3] points in the shape's frame whose convex hull contains the shape
    (a box's corners, a prism circumscribing a cylinder or capsule, a hull's
    vertices), or None for a sphere."""
    if isinstance(shape, Box):
        h = np.asarray(shape.size) / 2
        return np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    if isinstance(shape, (Cylinder, Capsule)):
        R = shape.radius / np.cos(np.pi / sides)  # the circumscribed polygon holds the circle
        hz = shape.length / 2 + (shape.radius if isinstance(shape, Capsule) else 0.0)
        a = 2 * np.pi * np.arange(sides) / sides
        ring = np.c_[R * np.cos(a), R * np.sin(a)]
        return np.r_[np.c_[ring, np.full(sides, -hz)], np.c_[ring, np.full(sides, hz)]]
    if isinstance(shape, ConvexMesh):
        return np.asarray(shape.vertices)
    return None


def _enclosing_sphere(P: np.ndarray, iterations: int = 200) -> tuple[np.ndarray, float]:
    """A small sphere (c [3], r) holding the points P [n, 3] (Badoiu-Clarkson
    iterations from the bounding box's centre; r = max |p - c|, so it holds them exactly)."""
    c = (P.max(axis=0) + P.min(axis=0)) / 2
    for i in range(1, iterations + 1):
        far = P[np.argmax(np.einsum("ij,ij->i", P - c, P - c))]
        c = c + (far - c) / (i + 1)
    c0 = (P.max(axis=0) + P.min(axis=0)) / 2
    r, r0 = np.linalg.norm(P - c, axis=1).max(), np.linalg.norm(P - c0, axis=1).max()
    return (c, float(r)) if r <= r0 else (c0, float(r0))


def bounding_sphere(shape: Shape) -> tuple[np.ndarray, float]:
    """(centre [3] in the frame the shape is posed in, radius) of a sphere holding the shape."""
    X = shape.transform
    if isinstance(shape, Sphere):
        return X[:3, 3].copy(), float(shape.radius)
    if isinstance(shape, Capsule):
        return X[:3, 3].copy(), shape.length / 2 + shape.radius
    if isinstance(shape, Cylinder):
        return X[:3, 3].copy(), float(np.hypot(shape.radius, shape.length / 2))
    if isinstance(shape, Box):
        return X[:3, 3].copy(), float(np.linalg.norm(shape.size) / 2)
    P = shape_points(shape) @ X[:3, :3].T + X[:3, 3]
    return _enclosing_sphere(P)


def bounding_box(shape: Shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre [3], R [3, 3], half extents [3]) of an oriented box holding the
    shape, in the frame the shape is posed in."""
    X = shape.transform
    R, p = X[:3, :3], X[:3, 3]
    if isinstance(shape, Box):
        return p.copy(), R.copy(), np.asarray(shape.size) / 2
    if isinstance(shape, Sphere):
        return p.copy(), R.copy(), np.full(3, shape.radius)
    if isinstance(shape, (Cylinder, Capsule)):
        hz = shape.length / 2 + (shape.radius if isinstance(shape, Capsule) else 0.0)
        return p.copy(), R.copy(), np.array([shape.radius, shape.radius, hz])
    V = np.asarray(shape.vertices)
    lo, hi = V.min(axis=0), V.max(axis=0)
    return R @ ((lo + hi) / 2) + p, R.copy(), (hi - lo) / 2


def fit_spheres(shape: Shape, count: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``count`` spheres whose union contains ``shape``.

    Method: the convex polytope holding the shape (``shape_points``) is cut
    into slabs of equal thickness along its principal axis (as many as its
    length over its width allows, at most ``count``); each slab of the
    polytope is itself convex, with vertices the polytope's vertices inside
    the slab and the points where its edges cross the slab's planes, so a
    sphere holding those vertices (``_enclosing_sphere``) holds the slab, and
    the spheres together hold the whole polytope.

    Returns:
        (centres [s, 3] in the frame the shape is posed in (m), radii [s] (m)).
    """
    if isinstance(shape, Sphere):
        return np.asarray(shape.position, dtype=float)[None].copy(), np.array([shape.radius])
    X = shape.transform
    P = shape_points(shape) @ X[:3, :3].T + X[:3, 3]
    V, F = hulls.convex_hull(P, shape.label)
    mean = V.mean(axis=0)
    _, sv, Vt = np.linalg.svd(V - mean, full_matrices=False)
    axis = Vt[0]
    t = (V - mean) @ axis
    width = max(float(np.ptp((V - mean) @ Vt[1])), float(np.ptp((V - mean) @ Vt[2])), 1e-9)
    n = int(np.clip(round(float(np.ptp(t)) / width), 1, max(1, int(count))))
    cuts = np.linspace(t.min(), t.max(), n + 1)
    edges = np.unique(np.sort(np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=0)
    ta, tb = t[edges[:, 0]], t[edges[:, 1]]
    centres, radii = [], []
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        pts = [V[(t >= lo - 1e-12) & (t <= hi + 1e-12)]]
        for plane in (lo, hi):
            cross = (np.minimum(ta, tb) < plane) & (np.maximum(ta, tb) > plane)
            if cross.any():
                e = edges[cross]
                s = ((plane - t[e[:, 0]]) / (t[e[:, 1]] - t[e[:, 0]]))[:, None]
                pts.append(V[e[:, 0]] + s * (V[e[:, 1]] - V[e[:, 0]]))
        c, r = _enclosing_sphere(np.concatenate(pts))
        centres.append(c)
        radii.append(r * (1 + 1e-12) + 1e-12)
    return np.array(centres), np.array(radii)


def coal_geometry(shape: Shape):
    import coal

    if isinstance(shape, Box):
        return coal.Box(*shape.size)
    if isinstance(shape, Sphere):
        return coal.Sphere(shape.radius)
    if isinstance(shape, Cylinder):
        return coal.Cylinder(shape.radius, shape.length)
    if isinstance(shape, Capsule):
        return coal.Capsule(shape.radius, shape.length)
    vs = coal.StdVec_Vec3s()
    for v in np.asarray(shape.vertices, dtype=float):
        vs.append(v)
    ts = coal.StdVec_Triangle()
    for a, b, c in np.asarray(shape.faces):
        ts.append(coal.Triangle(int(a), int(b), int(c)))
    return coal.Convex(vs, ts)


def signed_box_distance(x, c, R, h):
    """Signed distance of points x [..., 3] to oriented boxes (c, R, h) [..., 3], [..., 3, 3], [..., 3]."""
    d = np.abs(np.einsum("...ji,...j->...i", R, x - c)) - h
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    return outside + np.minimum(d.max(axis=-1), 0.0)


def cover_excess(shape: Shape, centres: np.ndarray, radii: np.ndarray, samples: int = 200) -> float:
    """How far spheres (centres [s, 3], radii [s], in the shape's frame) that
    contain ``shape`` reach beyond it (m): the largest distance from a point of
    the spheres' surfaces (``samples`` a sphere, a Fibonacci lattice) to the
    shape's polytope (``shape_points``' hull), measured by coal; 0 for a sphere."""
    import coal

    if isinstance(shape, Sphere):
        return 0.0
    i = np.arange(samples) + 0.5
    z, a = 1 - 2 * i / samples, np.pi * (1 + 5 ** 0.5) * i
    u = np.c_[np.sqrt(1 - z * z) * np.cos(a), np.sqrt(1 - z * z) * np.sin(a), z]
    X = shape.transform
    V, _ = hulls.convex_hull(shape_points(shape) @ X[:3, :3].T + X[:3, 3], shape.label)
    poly, eye = coal_geometry(ConvexMesh(vertices=V)), np.eye(3)
    point, req, res, T0 = coal.Sphere(1e-12), coal.DistanceRequest(), coal.DistanceResult(), coal.Transform3s()
    worst = 0.0
    for c, r in zip(centres, radii):
        for x in c + r * u:
            res.clear()
            worst = max(worst, coal.distance(point, coal.Transform3s(eye, x), poly, T0, req, res))
    return float(worst)


def srdf_disabled_pairs(path: Path) -> set[frozenset]:
    """The link pairs an SRDF disables (``<disable_collisions link1 link2>``), as frozensets."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise URDFError(f"cannot read the SRDF {str(path)!r}: {exc}") from exc
    return {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}
