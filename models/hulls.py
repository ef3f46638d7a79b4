"""Convex hulls of vertex sets and the vertices of mesh files.

``convex_hull`` gives the hull (scipy's Qhull) as its own vertices and
outward triangles; ``read_mesh_vertices`` reads a mesh file (STL, OBJ, DAE,
PLY, ... through trimesh) as the vertex set a ``models.scene.ConvexMesh``
takes the hull of.

Closed meshes: a *scene* file's mesh must be closed (trimesh's
``is_watertight``: every edge shared by two faces) and have a volume; an open
or flat mesh is refused (``SpecError`` naming the file), since a file that
describes no solid is more likely a mistake than an obstacle.  A *robot's*
collision meshes are read with ``closed=False`` (``models.collision``): some
shipped robot meshes are not watertight (duplicated seam vertices, small
holes), and the robot is collided through the convex hull of the mesh's
vertices anyway, which contains the mesh whether or not it is closed (a
conservative stand-in).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from armstack.models.errors import SpecError

__all__ = ["convex_hull", "read_mesh_vertices"]

#: A hull whose volume is below this fraction of its bounding box's is flat (degenerate).
FLAT_VOLUME_FRACTION = 1e-9


def convex_hull(vertices, label: str) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull of a vertex set.

    Args:
        vertices: [n, 3] points (m), n >= 4, not all on one plane.
        label: the shape's name, for the messages.

    Returns:
        (V [h, 3] float, the points on the hull (duplicates and interior
        points dropped), F [m, 3] int64, its triangles as indices into V, each
        outward by the right-hand rule: (V[b] - V[a]) x (V[c] - V[a]) points
        out of the hull).

    Raises:
        SpecError: not an [n, 3] array of finite numbers, fewer than 4 points,
            or points without volume (all on a plane or a line), naming ``label``.
    """
    from scipy.spatial import ConvexHull, QhullError

    if vertices is None:
        raise SpecError(f"{label}: vertices: expected an [n, 3] array of points (m), got None")
    try:
        pts = np.array(vertices, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SpecError(f"{label}: vertices: expected an [n, 3] array of numbers (m): {exc}") from exc
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise SpecError(f"{label}: vertices: expected shape (n, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        bad = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise SpecError(f"{label}: vertices[{bad}]: expected finite coordinates, got {pts[bad].tolist()!r}")
    unique = np.unique(pts, axis=0)
    if len(unique) < 4:
        raise SpecError(f"{label}: vertices: expected at least 4 distinct points (a solid), got {len(unique)}")
    extent = unique.max(axis=0) - unique.min(axis=0)
    try:
        hull = ConvexHull(unique)
    except QhullError as exc:
        raise SpecError(f"{label}: vertices have no volume (all on a plane or a line; extent "
                        f"{np.round(extent, 9).tolist()} m): a convex mesh must be a solid") from exc
    if hull.volume <= FLAT_VOLUME_FRACTION * max(float(np.prod(extent)), 0.0) or hull.volume <= 0.0:
        raise SpecError(f"{label}: vertices have no volume (hull volume {hull.volume:.3g} m³, extent "
                        f"{np.round(extent, 9).tolist()} m): a convex mesh must be a solid")
    keep = np.sort(hull.vertices)
    index = np.full(len(unique), -1, dtype=np.int64)
    index[keep] = np.arange(len(keep))
    V = np.ascontiguousarray(unique[keep])
    F = index[hull.simplices]
    # Qhull's simplices are not consistently ordered: orient each along its facet's outward normal.
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    flip = np.einsum("ij,ij->i", n, hull.equations[:, :3]) < 0
    F[flip] = F[flip][:, ::-1]
    V.setflags(write=False)
    F = np.ascontiguousarray(F)
    F.setflags(write=False)
    return V, F


def _scale(scale, where: str) -> np.ndarray:
    s = np.array(scale, dtype=float).reshape(-1) if np.ndim(scale) else np.full(3, float(scale))
    if s.shape == (1,):
        s = np.full(3, s[0])
    if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise SpecError(f"{where}: scale: expected one or three finite numbers > 0, got {scale!r}")
    return s


def read_mesh_vertices(path, scale=(1.0, 1.0, 1.0), *, closed: bool = True) -> np.ndarray:
    """The vertices [n, 3] (m) of a mesh file, scaled per axis.

    Args:
        path: an STL, OBJ, DAE, PLY, ... file (what trimesh reads; a file
            holding several meshes gives the vertices of all, in the file's frame).
        scale: one or three factors (> 0) applied to the file's coordinates.
        closed: refuse a mesh that is not closed (trimesh ``is_watertight``):
            the default, for scene files; robot meshes are read with False
            (see the module docstring).

    Raises:
        SpecError: a missing or unreadable file, one without faces, or (closed)
            a mesh that is not closed, naming the file.
    """
    import trimesh

    path = Path(path)
    where = str(path)
    s = _scale(scale, where)
    if not path.is_file():
        raise SpecError(f"mesh file not found: {where!r}")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds (ValueError, KeyError, XML errors, ...)
        raise SpecError(f"cannot read the mesh file {where!r}: {type(exc).__name__}: {exc}") from exc
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))))
    if len(vertices) == 0 or len(faces) == 0:
        raise SpecError(f"mesh file {where!r} holds no triangles (expected a closed surface)")
    if closed and not mesh.is_watertight:
        raise SpecError(f"mesh file {where!r} is not closed (some edges bound only one triangle; trimesh "
                        "is_watertight is False): expected a closed surface")
    return vertices * s
