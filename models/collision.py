"""The robot's collision geometry, the pairs to watch, and their signed distances.

Notation: a *pair* (a, b) is a robot shape a and either an obstacle of the
scene (kind "scene") or another robot shape (kind "self").  Its signed
distance phi (m) is the distance between the two shapes when apart and minus
the penetration depth when they overlap; the witness points p_a on a and p_b
on b (world frame, m) and the unit normal n from a to b satisfy

    phi = n . (p_b - p_a)

(coal's convention: ``DistanceResult.normal`` points from the first object to
the second, ``nearest_points`` are on the first and the second; in
penetration p_a is a's point deepest inside b and p_b the point of b's surface
it would leave through; tests/models/test_collision.py checks it).  With the
witness points fixed on their bodies,

    dphi/dq = n' (J_b(p_b) - J_a(p_a))   [nv]

J(p) the translational Jacobian of a point fixed on its body (LOCAL_WORLD_ALIGNED:
J_v(joint) - [p - o_joint]x J_w(joint)); obstacles do not move (zero Jacobian).

Robot shapes (``LinkShape``) come from the URDF's ``<collision>`` elements
through Pinocchio's geometry model: primitives stay primitives (box, sphere,
cylinder, capsule), meshes become the ``ConvexMesh`` of their (scaled)
vertices, which contains the mesh (conservative; robot meshes need not be
closed, see ``models.hulls``).  A shape is posed in the frame of the joint that
moves it (``LinkShape.shape``, as Pinocchio's ``GeometryObject.placement``); its
pose in its link's frame (the body frame Drake attaches it to) is
``LinkShape.in_link_frame()``.

Pairs (``CollisionModel``): every robot shape on a moving body against every
obstacle (shapes fixed to the world, e.g. a base link, never move and are not
paired with the scene), and, with ``self_collision``, every two robot shapes on
different bodies that are not adjacent (a body is everything one joint moves,
links welded by fixed or locked joints included; adjacent: one body's joint is
the other's parent), less the pairs the robot's SRDF disables
(``<disable_collisions link1 link2>``), or without an SRDF the pairs within
1 mm at the arm's reference posture, less ``disabled_pairs``.

Approximation "spheres": each robot shape is replaced by a few spheres whose
union contains it (``fit_spheres``), the pairs are over the spheres (robot
sphere vs obstacle, robot sphere vs robot sphere of a kept self pair), and
their distances have closed forms (a compiled kernel), coal only measuring
spheres against ConvexMesh obstacles.

Screening (``distances_along(activation=...)``): each pair has a cheap lower
bound on phi: for a scene pair the signed distance of the robot shape's
bounding-sphere centre to the obstacle's oriented bounding box (and to its
bounding sphere, the larger of the two) minus the sphere's radius; for a self
pair the distance of the two bounding spheres.  A pair whose bound exceeds
``activation`` is not measured: its phi is the bound, its Jacobian row zero,
and ``exact`` False.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from armstack.models import hulls
from armstack.models.errors import NonFiniteError, ParameterError, ShapeError, SpecError, UnknownNameError, URDFError
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Scene, Shape, Sphere

__all__ = ["CollisionModel", "CollisionPair", "LinkShape", "PairDistances", "fit_spheres", "robot_shapes"]

#: Self pairs closer than this at the reference posture are taken as in contact (srdf=None) (m).
CONTACT_TOLERANCE = 1e-3
#: coal's GJK / EPA tolerances: tight, so that finite differences of phi are meaningful
#: (at 1e-10 coal's EPA fails on some deep hull-cylinder penetrations and returns -DBL_MAX).
GJK_TOLERANCE = 1e-8
#: The tolerance of the second try, when coal's first answer is no distance (EPA failed).
GJK_FALLBACK_TOLERANCE = 1e-6


# --------------------------------------------------------------------------- shapes
@dataclass(frozen=True, eq=False)
class LinkShape:
    """A robot collision shape.

    Attributes:
        link: the URDF link it belongs to.
        joint: the Pinocchio id of the joint that moves it (0: the universe, fixed).
        shape: the shape, posed in that JOINT's frame (``shape.position``,
            ``shape.rpy`` = X_JS, as Pinocchio's ``GeometryObject.placement``).
        geometry: its name in Pinocchio's geometry model ("panda_link3_0": the
            link and the collision element's index).
        X_JL: [4, 4] the link frame's pose in the joint frame (identity unless
            the link is welded to the joint's child link).
    """

    link: str
    joint: int
    shape: Shape
    geometry: str
    X_JL: np.ndarray = field(default_factory=lambda: np.eye(4), kw_only=True)

    def in_link_frame(self) -> Shape:
        """The shape posed in its link's frame (X_LS = X_JL^-1 X_JS), the pose Drake
        welds it at on the link's body."""
        X = np.linalg.inv(self.X_JL) @ self.shape.transform
        return dataclasses.replace(self.shape, position=tuple(X[:3, 3]),
                                   rpy=tuple(pin.rpy.matrixToRpy(X[:3, :3])))


@dataclass(frozen=True)
class CollisionPair:
    """Two shapes watched for collision: ``a`` a robot shape's geometry name,
    ``b`` an obstacle's name (kind "scene") or a robot shape's (kind "self")."""

    a: str
    b: str
    kind: str

    @property
    def name(self) -> str:
        return f"{self.a} / {self.b}"


class PairDistances(NamedTuple):
    """Signed distances of every pair at one posture.

    Attributes:
        phi: [P] signed distance (m, negative when penetrating).
        p_a, p_b: [P, 3] witness points on a and on b (world frame, m).
        normal: [P, 3] unit normal from a to b: phi = normal . (p_b - p_a).
    """

    phi: np.ndarray
    p_a: np.ndarray
    p_b: np.ndarray
    normal: np.ndarray


def _pose(X) -> dict:
    return dict(position=tuple(float(a) for a in X[:3, 3]), rpy=tuple(float(a) for a in pin.rpy.matrixToRpy(X[:3, :3])))


def _package_dirs() -> list[str]:
    from armstack.models import registry

    try:
        robots = registry.robots_dir()
    except Exception:  # pragma: no cover - example-robot-data is a dependency
        return []
    return [str(robots.parent.parent), str(robots.parent), str(robots)]


def robot_shapes(arm) -> tuple[LinkShape, ...]:
    """The arm's collision shapes (its URDF's ``<collision>`` elements, through
    Pinocchio's geometry model built on ``arm.model``, locked joints welded).

    Raises:
        URDFError: a collision mesh Pinocchio cannot find or read, or a geometry
            kind that is not a box, sphere, cylinder, capsule or mesh, naming it.
    """
    try:
        gm = pin.buildGeomFromUrdf(arm.model, str(arm.urdf_path), pin.GeometryType.COLLISION,
                                   package_dirs=_package_dirs())
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"{arm.name}: cannot build the collision geometry of {str(arm.urdf_path)!r}: {exc}") from exc
    model, out = arm.model, []
    for go in gm.geometryObjects:
        g, X_JS = go.geometry, go.placement.homogeneous
        frame = model.frames[go.parentFrame]
        link = frame.name
        X_JL = frame.placement.homogeneous if frame.parentJoint == go.parentJoint else np.eye(4)
        place = dict(name=go.name, **_pose(X_JS))
        if isinstance(g, __import__("coal").Box):
            shape = Box(size=tuple(2 * np.asarray(g.halfSide)), **place)
        elif type(g).__name__ == "Sphere":
            shape = Sphere(radius=float(g.radius), **place)
        elif type(g).__name__ == "Cylinder":
            shape = Cylinder(radius=float(g.radius), length=2 * float(g.halfLength), **place)
        elif type(g).__name__ == "Capsule":
            shape = Capsule(radius=float(g.radius), length=2 * float(g.halfLength), **place)
        elif type(g).__name__.startswith("BVHModel") or type(g).__name__ in ("Convex", "ConvexBase"):
            if type(g).__name__.startswith("BVHModel"):
                V = np.array(g.vertices(), dtype=float).reshape(-1, 3)  # scaled by the URDF's mesh scale
            else:
                V = np.array(g.points(), dtype=float).reshape(-1, 3)
            if len(V) == 0 and go.meshPath:
                V = hulls.read_mesh_vertices(go.meshPath, go.meshScale, closed=False)
            try:
                shape = ConvexMesh(vertices=V, source=go.meshPath or None, **place)
            except SpecError as exc:
                raise URDFError(f"{arm.name}: collision mesh of link {link!r} ({go.meshPath!r}): {exc}") from exc
        else:
            raise URDFError(f"{arm.name}: link {link!r}: collision geometry {type(g).__name__} is not a box, "
                            "sphere, cylinder, capsule or mesh")
        out.append(LinkShape(link, int(go.parentJoint), shape, go.name, X_JL=np.array(X_JL, dtype=float)))
    return tuple(out)


# ------------------------------------------------------------- bounding volumes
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


def _coal_geometry(shape: Shape):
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


def _signed_box_distance(x, c, R, h):
    """Signed distance of points x [..., 3] to oriented boxes (c, R, h) [..., 3], [..., 3, 3], [..., 3]."""
    d = np.abs(np.einsum("...ji,...j->...i", R, x - c)) - h
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    return outside + np.minimum(d.max(axis=-1), 0.0)


# ------------------------------------------------------------------ the model
def _srdf_pairs(path: Path) -> set[frozenset]:
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise URDFError(f"cannot read the SRDF {str(path)!r}: {exc}") from exc
    return {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}


class CollisionModel:
    """The pairs of shapes to keep apart on one arm in one scene, and their
    signed distances (see the module docstring for the conventions).

    Args:
        arm: a loaded ``Arm``.
        scene: a ``Scene`` of obstacles (world frame), or None (self pairs only).
        self_collision: also watch pairs of the robot's own shapes.
        srdf: "auto" (the arm's SRDF, ``Arm.srdf_path``, when it has one), a path
            to an SRDF, or None (no SRDF: pairs within ``CONTACT_TOLERANCE`` at
            ``arm.reference_q`` are dropped instead).
        disabled_pairs: (link_a, link_b) pairs of the user's to drop.
        approximation: "hull" (the shapes as they are, meshes by their hull) or
            "spheres" (``fit_spheres``).
        spheres_per_shape: the most spheres a shape gets ("spheres").

    Attributes:
        robot_shapes: tuple of ``LinkShape``, the exact shapes (hulls and primitives).
        pairs: tuple of ``CollisionPair`` (with "spheres": over the spheres, named
            "<geometry>#<i>").
        kinds: [P] array of "scene" / "self".
        n_pairs: P.
        sphere_centres, sphere_radii, sphere_shape: ("spheres") the spheres, their
            centres in their joint's frame [S, 3] (m), radii [S] and robot shape index [S].
        approximation_error: [n_shapes] how far the spheres reach beyond each shape (m).

    Raises:
        UnknownNameError: a link of ``disabled_pairs`` the arm does not have, or
            an unknown ``approximation``.
        URDFError: an SRDF that cannot be read; robot geometry that cannot be built.
    """

    def __init__(self, arm, scene: Scene | None = None, *, self_collision: bool = True, srdf="auto",
                 disabled_pairs=(), approximation: str = "hull", spheres_per_shape: int = 4):
        import coal

        if approximation not in ("hull", "spheres"):
            raise UnknownNameError(f"approximation: expected 'hull' or 'spheres', got {approximation!r}")
        if scene is not None and not isinstance(scene, Scene):
            raise TypeError(f"scene: expected a models.Scene or None, got {scene!r}")
        self.arm, self.scene, self.approximation = arm, scene or Scene(()), approximation
        self.robot_shapes = robot_shapes(arm)
        model = arm.model
        links = sorted({f.name for f in model.frames if f.type == pin.FrameType.BODY})
        dropped = set()
        for pair in disabled_pairs:
            pair = tuple(pair)
            if len(pair) != 2:
                raise UnknownNameError(f"disabled_pairs: expected (link_a, link_b) pairs, got {pair!r}")
            for name in pair:
                if name not in links:
                    raise UnknownNameError(f"disabled_pairs: {name!r} is not a link of {arm.name!r}; links: "
                                           + ", ".join(links))
            dropped.add(frozenset(pair))
        srdf_path = getattr(arm, "srdf_path", None) if srdf == "auto" else srdf
        srdf_off = _srdf_pairs(Path(srdf_path)) if srdf_path is not None else None

        shapes = self.robot_shapes
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        self._req.gjk_tolerance = GJK_TOLERANCE
        self._req.epa_tolerance = GJK_TOLERANCE
        self._res = coal.DistanceResult()
        self._req_fallback = coal.DistanceRequest()
        self._req_fallback.enable_signed_distance = True
        self._req_fallback.gjk_tolerance = self._req_fallback.epa_tolerance = GJK_FALLBACK_TOLERANCE
        self._shape_geom = [_coal_geometry(s.shape) for s in shapes]
        self._shape_joint = np.array([s.joint for s in shapes], dtype=np.int64)
        X = np.array([s.shape.transform for s in shapes]).reshape(-1, 4, 4)
        self._shape_R, self._shape_p = np.ascontiguousarray(X[:, :3, :3]), np.ascontiguousarray(X[:, :3, 3])
        bs = [bounding_sphere(s.shape) for s in shapes]
        self._shape_c = np.array([b[0] for b in bs]).reshape(-1, 3)
        self._shape_r = np.array([b[1] for b in bs])

        obstacles = self.scene.obstacles
        self._obs_geom = [_coal_geometry(o) for o in obstacles]
        self._obs_T = [coal.Transform3s(np.array(o.rotation), np.array(o.position, dtype=float)) for o in obstacles]
        boxes = [bounding_box(o) for o in obstacles]
        self._obs_bc = np.array([b[0] for b in boxes]).reshape(-1, 3)
        self._obs_bR = np.array([b[1] for b in boxes]).reshape(-1, 3, 3)
        self._obs_bh = np.array([b[2] for b in boxes]).reshape(-1, 3)
        sph = [bounding_sphere(o) for o in obstacles]
        self._obs_sc = np.array([b[0] for b in sph]).reshape(-1, 3)
        self._obs_sr = np.array([b[1] for b in sph])

        # shape-level pairs: (a, b, self?)
        parents = list(model.parents)
        scene_pairs = [(i, o) for i, s in enumerate(shapes) if s.joint != 0 for o in range(len(obstacles))]
        self_pairs = []
        if self_collision:
            for i in range(len(shapes)):
                for j in range(i + 1, len(shapes)):
                    a, b = shapes[i], shapes[j]
                    if a.joint == b.joint or parents[a.joint] == b.joint or parents[b.joint] == a.joint:
                        continue
                    key = frozenset((a.link, b.link))
                    if key in dropped or (srdf_off is not None and key in srdf_off):
                        continue
                    self_pairs.append((i, j))
            if srdf_off is None and self_pairs:
                d = self._shape_pairs_at(arm.reference_q, self_pairs)
                self_pairs = [p for p, phi in zip(self_pairs, d) if phi > CONTACT_TOLERANCE]
        self._shape_scene_pairs, self._shape_self_pairs = scene_pairs, self_pairs

        if approximation == "hull":
            names = [s.geometry for s in shapes]
            self.pairs = tuple([CollisionPair(names[i], obstacles[o].name, "scene") for i, o in scene_pairs]
                               + [CollisionPair(names[i], names[j], "self") for i, j in self_pairs])
            self._elem_joint, self._elem_c, self._elem_r = self._shape_joint, self._shape_c, self._shape_r
            pa = [i for i, _ in scene_pairs] + [i for i, _ in self_pairs]
            pb = [o for _, o in scene_pairs] + [j for _, j in self_pairs]
        else:
            cs, rs, owner, names = [], [], [], []
            for i, s in enumerate(shapes):
                c, r = fit_spheres(s.shape, spheres_per_shape)
                cs.append(c)
                rs.append(r)
                owner += [i] * len(r)
                names += [f"{s.geometry}#{k}" for k in range(len(r))]
            self.sphere_centres = np.concatenate(cs)
            self.sphere_radii = np.concatenate(rs)
            self.sphere_shape = np.array(owner, dtype=np.int64)
            members = [np.flatnonzero(self.sphere_shape == i) for i in range(len(shapes))]
            pa, pb, plist = [], [], []
            for i, o in scene_pairs:
                for e in members[i]:
                    pa.append(e), pb.append(o), plist.append(CollisionPair(names[e], obstacles[o].name, "scene"))
            for i, j in self_pairs:
                for e in members[i]:
                    for f in members[j]:
                        pa.append(e), pb.append(f), plist.append(CollisionPair(names[e], names[f], "self"))
            self.pairs = tuple(plist)
            self._elem_joint = self._shape_joint[self.sphere_shape]
            self._elem_c, self._elem_r = self.sphere_centres, self.sphere_radii
            self._sphere_names = tuple(names)
            self._sphere_geom = [coal.Sphere(float(r)) for r in self.sphere_radii]
        # the obstacles as the closed forms take them (models._collision_kernels.sphere_pairs)
        from armstack.models import _collision_kernels as ck

        codes = {Sphere: ck.SPHERE, Box: ck.BOX, Cylinder: ck.CYLINDER, Capsule: ck.CAPSULE}
        No = len(obstacles)
        self._obs_mesh = np.array([isinstance(o, ConvexMesh) for o in obstacles], dtype=bool)
        self._ob_kind = np.array([codes.get(type(o), -1) for o in obstacles], dtype=np.int64)
        self._ob_R = np.ascontiguousarray(np.array([o.rotation for o in obstacles], dtype=float).reshape(No, 3, 3))
        self._ob_p = np.ascontiguousarray(np.array([o.position for o in obstacles], dtype=float).reshape(No, 3))
        self._ob_dim = np.zeros((No, 3))
        for i, o in enumerate(obstacles):
            if isinstance(o, Box):
                self._ob_dim[i] = np.asarray(o.size) / 2
            elif isinstance(o, Sphere):
                self._ob_dim[i, 0] = o.radius
            elif isinstance(o, (Cylinder, Capsule)):
                self._ob_dim[i, :2] = o.radius, o.length / 2
        self.n_pairs = len(self.pairs)
        self.kinds = np.array([p.kind for p in self.pairs], dtype=object)
        self._pa = np.array(pa, dtype=np.int64)
        self._pb = np.array(pb, dtype=np.int64)
        self._self = np.array([p.kind == "self" for p in self.pairs], dtype=bool)
        self._scene_idx, self._self_idx = np.flatnonzero(~self._self), np.flatnonzero(self._self)
        nv = arm.nv
        self._support = np.zeros((model.njoints, nv), dtype=bool)  # joint -> the velocity coordinates moving it
        for j in range(model.njoints):
            for s in model.supports[j]:
                if s > 0:
                    self._support[j, model.joints[s].idx_v] = True
        self._data = model.createData()
        self._approximation_error = None

    @property
    def approximation_error(self) -> np.ndarray:
        """[n_shapes] ("spheres") how far each robot shape's spheres reach beyond
        the shape (m): the largest distance from a point of the spheres' surfaces
        to the shape's polytope (``shape_points``' hull), estimated on 200 points a
        sphere (Fibonacci lattice); the spheres contain the shape, so this is the
        one-sided Hausdorff distance of the union from the shape.  Zeros in "hull" mode."""
        if self._approximation_error is None:
            import coal

            err = np.zeros(len(self.robot_shapes))
            if self.approximation == "spheres":
                n = 200
                i = np.arange(n) + 0.5
                z, a = 1 - 2 * i / n, np.pi * (1 + 5 ** 0.5) * i
                u = np.c_[np.sqrt(1 - z * z) * np.cos(a), np.sqrt(1 - z * z) * np.sin(a), z]
                point, req, res = coal.Sphere(1e-12), coal.DistanceRequest(), coal.DistanceResult()
                for s, ls in enumerate(self.robot_shapes):
                    if isinstance(ls.shape, Sphere):
                        continue
                    X = ls.shape.transform
                    V, F = hulls.convex_hull(shape_points(ls.shape) @ X[:3, :3].T + X[:3, 3], ls.shape.label)
                    poly = _coal_geometry(ConvexMesh(vertices=V))
                    Tp = coal.Transform3s(np.eye(3), np.zeros(3))
                    for e in np.flatnonzero(self.sphere_shape == s):
                        for x in self.sphere_centres[e] + self.sphere_radii[e] * u:
                            res.clear()
                            d = coal.distance(point, coal.Transform3s(np.eye(3), x), poly, Tp, req, res)
                            err[s] = max(err[s], d)
            err.setflags(write=False)
            self._approximation_error = err
        return self._approximation_error

    # ------------------------------------------------------------ kinematics
    def _placements(self, qs: np.ndarray):
        """(oR [K, nj, 3, 3], op [K, nj, 3], S [K, nv, 6]) of the joints at qs (``joint_frames_along``)."""
        arm, K = self.arm, len(qs)
        model, nj, nv = arm.model, arm.model.njoints, arm.nv
        oR, op, S = np.empty((K, nj, 3, 3)), np.empty((K, nj, 3)), np.empty((K, nv, 6))
        rb = arm.compiled.rigid_body
        if rb is not None:
            from armstack.models._collision_kernels import joint_frames_along

            joint_frames_along(rb.parent, rb.R_place, rb.p_place, rb.axis, rb.kind, qs, np.empty((nj, 3, 3)),
                               np.empty((nj, 3)), oR, op, S)
            return oR, op, S
        data = self._data  # pragma: no cover - every shipped arm has compiled kinematics
        for k, q in enumerate(qs):
            pin.computeJointJacobians(model, data, q)
            for j in range(nj):
                oR[k, j], op[k, j] = data.oMi[j].rotation, data.oMi[j].translation
            S[k] = np.asarray(data.J).reshape(6, nv).T
        return oR, op, S

    def _shape_pairs_at(self, q, pairs):
        """phi of shape-level self pairs [(i, j)] at one posture (exact, coal)."""
        import coal

        oR, op, _ = self._placements(np.asarray(q, dtype=float).reshape(1, -1))
        R = np.einsum("sij,sjk->sik", oR[0, self._shape_joint], self._shape_R)
        p = np.einsum("sij,sj->si", oR[0, self._shape_joint], self._shape_p) + op[0, self._shape_joint]
        T = [coal.Transform3s(R[s], p[s]) for s in range(len(R))]
        out = []
        for i, j in pairs:
            self._res.clear()
            out.append(coal.distance(self._shape_geom[i], T[i], self._shape_geom[j], T[j], self._req, self._res))
        return out

    # ------------------------------------------------------------- queries
    def _check_qs(self, qs) -> np.ndarray:
        try:
            qs = np.array(qs, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"qs: expected a (K, {self.arm.nq}) array of numbers: {exc}") from exc
        if qs.ndim != 2 or qs.shape[1] != self.arm.nq:
            raise ShapeError(f"qs: expected shape (K, {self.arm.nq}), got {qs.shape}")
        if not np.all(np.isfinite(qs)):
            k = int(np.flatnonzero(~np.isfinite(qs).all(axis=1))[0])
            raise NonFiniteError(f"qs[{k}]: expected finite joint positions, got {qs[k].tolist()!r}")
        return np.ascontiguousarray(qs)

    def lower_bounds(self, qs) -> np.ndarray:
        """[K, P] the cheap lower bounds on phi (m) at the postures qs [K, nq] (module docstring)."""
        qs = self._check_qs(qs)
        oR, op, _ = self._placements(qs)
        return self._bounds(oR, op)

    def _element_centres(self, oR, op):
        j = self._elem_joint
        return np.einsum("kscd,sd->ksc", oR[:, j], self._elem_c) + op[:, j]

    def _bounds(self, oR, op):
        c = self._element_centres(oR, op)  # [K, E, 3]
        K = len(oR)
        lb = np.empty((K, self.n_pairs))
        si, ti = self._scene_idx, self._self_idx
        if len(si):
            a, o = self._pa[si], self._pb[si]
            x = c[:, a]  # [K, M, 3]
            box = _signed_box_distance(x, self._obs_bc[o], self._obs_bR[o], self._obs_bh[o])
            ball = np.linalg.norm(x - self._obs_sc[o], axis=-1) - self._obs_sr[o]
            lb[:, si] = np.maximum(box, ball) - self._elem_r[a]
        if len(ti):
            a, b = self._pa[ti], self._pb[ti]
            lb[:, ti] = np.linalg.norm(c[:, a] - c[:, b], axis=-1) - self._elem_r[a] - self._elem_r[b]
        return lb

    def distances(self, q) -> PairDistances:
        """Every pair's signed distance and witness points at the posture q [nq]
        (none screened).

        Raises:
            ShapeError, NonFiniteError: q not [nq], or not finite.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.arm.nq,):
            raise ShapeError(f"q: expected shape ({self.arm.nq},), got {q.shape}")
        qs = self._check_qs(q[None])
        oR, op, _ = self._placements(qs)
        k = np.zeros(self.n_pairs, dtype=np.int64)
        phi, pa, pb, n = self._narrow(oR, op, k, np.arange(self.n_pairs))
        return PairDistances(phi, pa, pb, n)

    def _narrow(self, oR, op, k_of, idx):
        """(phi [M], p_a, p_b, n [M, 3]) of the pairs idx [M] at the knots k_of [M]."""
        M = len(idx)
        phi, pa, pb, nrm = np.empty(M), np.empty((M, 3)), np.empty((M, 3)), np.empty((M, 3))
        if M == 0:
            return phi, pa, pb, nrm
        if self.approximation == "hull":
            self._narrow_coal(oR, op, k_of, idx, np.arange(M), phi, pa, pb, nrm)
        else:
            self._narrow_spheres(oR, op, k_of, idx, phi, pa, pb, nrm)
        return phi, pa, pb, nrm

    def _narrow_coal(self, oR, op, k_of, idx, rows, phi, pa, pb, nrm):
        """coal's distances of the hull-mode pairs idx at k_of, into rows of phi, pa, pb, nrm."""
        import coal

        req, res = self._req, self._res
        geom, obs_geom, obs_T = self._shape_geom, self._obs_geom, self._obs_T
        used = np.unique(np.r_[self._pa[idx], self._pb[idx][self._self[idx]]])
        # world poses of the shapes used, per knot
        ks = np.unique(k_of)
        T = {}
        for k in ks:
            j = self._shape_joint[used]
            R = np.einsum("sij,sjk->sik", oR[k, j], self._shape_R[used])
            p = np.einsum("sij,sj->si", oR[k, j], self._shape_p[used]) + op[k, j]
            for s, Rs, ps in zip(used, R, p):
                T[k, s] = coal.Transform3s(Rs, ps)
        pair_a, pair_b, is_self = self._pa[idx], self._pb[idx], self._self[idx]
        for m in range(len(idx)):
            k, a, b = k_of[m], pair_a[m], pair_b[m]
            res.clear()
            ga, Ta = geom[a], T[k, a]
            gb, Tb = (geom[b], T[k, b]) if is_self[m] else (obs_geom[b], obs_T[b])
            d = coal.distance(ga, Ta, gb, Tb, req, res)
            if not -1e3 < d < 1e6:  # EPA failed (-DBL_MAX): once more, less tight
                res.clear()
                d = coal.distance(ga, Ta, gb, Tb, self._req_fallback, res)
                if not -1e3 < d < 1e6:  # pragma: no cover - not seen
                    raise RuntimeError(f"coal gave no distance for {self.pairs[idx[m]].name}: {d!r}")
            r = rows[m]
            phi[r] = d
            pa[r] = res.getNearestPoint1()
            pb[r] = res.getNearestPoint2()
            nrm[r] = res.normal

    def _narrow_spheres(self, oR, op, k_of, idx, phi, pa, pb, nrm):
        """Sphere-mode distances: closed forms (``_collision_kernels.sphere_pairs``),
        coal for spheres against ConvexMesh obstacles."""
        import coal

        from armstack.models._collision_kernels import sphere_pairs

        centres = np.ascontiguousarray(self._element_centres(oR, op))
        is_self = self._self[idx]
        by_coal = ~is_self & self._obs_mesh[np.where(is_self, 0, self._pb[idx])] if len(self._obs_mesh) else \
            np.zeros(len(idx), dtype=bool)
        fast = np.flatnonzero(~by_coal)
        if len(fast):
            out = np.empty(len(fast)), np.empty((len(fast), 3)), np.empty((len(fast), 3)), np.empty((len(fast), 3))
            sphere_pairs(centres, self._elem_r, np.ascontiguousarray(self._pa[idx[fast]]),
                         np.ascontiguousarray(self._pb[idx[fast]]), np.ascontiguousarray(is_self[fast]),
                         self._ob_kind, self._ob_R, self._ob_p, self._ob_dim,
                         np.ascontiguousarray(k_of[fast], dtype=np.int64), *out)
            phi[fast], pa[fast], pb[fast], nrm[fast] = out
        slow = np.flatnonzero(by_coal)
        req, res, eye = self._req, self._res, np.eye(3)
        for r in slow:
            a, b, k = self._pa[idx[r]], self._pb[idx[r]], k_of[r]
            res.clear()
            phi[r] = coal.distance(self._sphere_geom[a], coal.Transform3s(eye, centres[k, a]), self._obs_geom[b],
                                   self._obs_T[b], req, res)
            pa[r], pb[r], nrm[r] = res.getNearestPoint1(), res.getNearestPoint2(), res.normal

    def distances_along(self, qs, *, jacobians: bool = False, activation: float = np.inf):
        """Signed distances of every pair at each of K postures, and their gradients.

        Args:
            qs: [K, nq] postures.
            jacobians: also give dphi/dq.
            activation: pairs whose cheap lower bound exceeds it (m, >= 0) are not
                measured (module docstring).

        Returns:
            (phi [K, P] (m), J [K, P, nv] = dphi/dq or None, exact [K, P] bool:
            False where phi is the lower bound and J's row zero).

        Raises:
            ShapeError, NonFiniteError: qs not [K, nq], or not finite.
            ParameterError: activation not a number >= 0 (inf allowed).
        """
        qs = self._check_qs(qs)
        try:
            act = float(activation)
        except (TypeError, ValueError):
            act = np.nan
        if not act >= 0:
            raise ParameterError(f"activation: expected a distance >= 0 (m, inf for every pair), got {activation!r}")
        K, P, nv = len(qs), self.n_pairs, self.arm.nv
        oR, op, S = self._placements(qs)
        if np.isinf(act):
            exact = np.ones((K, P), dtype=bool)
            phi = np.empty((K, P))
        else:
            phi = self._bounds(oR, op)
            exact = phi <= act
        kk, ii = np.nonzero(exact)
        d, pa, pb, n = self._narrow(oR, op, kk, ii)
        phi[kk, ii] = d
        J = None
        if jacobians:
            J = np.zeros((K, P, nv))
            if len(kk):
                J[kk, ii] = self._gradients(S, kk, ii, pa, pb, n)
        return phi, J, exact

    def _gradients(self, S, kk, ii, pa, pb, n):
        """[M, nv] n' (J_b(p_b) - J_a(p_a)) of the measured pairs (module docstring)."""
        v0, w = S[kk, :, :3], S[kk, :, 3:]  # [M, nv, 3]
        ja = self._elem_joint[self._pa[ii]]
        jb = np.zeros(len(ii), dtype=np.int64)  # obstacles: the universe
        own = self._self[ii]
        jb[own] = self._elem_joint[self._pb[ii][own]]
        ma, mb = self._support[ja], self._support[jb]  # [M, nv]
        nv0 = np.einsum("mcx,mx->mc", v0, n)
        ga = nv0 + np.einsum("mcx,mx->mc", w, np.cross(pa, n))
        gb = nv0 + np.einsum("mcx,mx->mc", w, np.cross(pb, n))
        return np.where(mb, gb, 0.0) - np.where(ma, ga, 0.0)
