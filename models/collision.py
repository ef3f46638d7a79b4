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
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from armstack.models import hulls
from armstack.models.errors import NonFiniteError, ParameterError, ShapeError, SpecError, UnknownNameError, URDFError
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Scene, Shape, Sphere
from armstack.models.narrow_phase import GJK_FALLBACK_TOLERANCE, GJK_TOLERANCE, NarrowPhase, robot_part
from armstack.models.shapes_geometry import bounding_sphere, cover_excess, fit_spheres, srdf_disabled_pairs

__all__ = ["CollisionModel", "CollisionPair", "GJK_FALLBACK_TOLERANCE", "GJK_TOLERANCE", "LinkShape", "PairDistances",
           "fit_spheres", "robot_shapes"]

#: Self pairs closer than this at the reference posture are taken as in contact (srdf=None) (m).
CONTACT_TOLERANCE = 1e-3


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
        if type(g).__name__ == "Box":
            shape = Box(size=tuple(2 * np.asarray(g.halfSide)), **place)
        elif type(g).__name__ == "Sphere":
            shape = Sphere(radius=float(g.radius), **place)
        elif type(g).__name__ == "Cylinder":
            shape = Cylinder(radius=float(g.radius), length=2 * float(g.halfLength), **place)
        elif type(g).__name__ == "Capsule":
            shape = Capsule(radius=float(g.radius), length=2 * float(g.halfLength), **place)
        elif type(g).__name__.startswith("BVHModel") or type(g).__name__ in ("Convex", "ConvexBase"):
            # a BVH's vertices are scaled by the URDF's mesh scale already
            V = np.array(g.vertices() if type(g).__name__.startswith("BVHModel") else g.points()).reshape(-1, 3)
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


# The robot's side of every CollisionModel of an arm, made once per arm (its shapes
# read from the URDF and hulled, their coal geometries and bounding spheres: ~75 ms
# of a model's ~100 ms on the UR5), whatever the scene: a script that places an
# obstacle by bisection builds dozens of models of one arm.
_ROBOT_SIDE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _robot_side(arm):
    """(robot_shapes(arm), their bounding-sphere centres [n, 3] and radii [n], the narrow
    phase's ``robot_part`` of them: its last item their coal geometries), made at an arm's
    first model and shared by its later ones (read, never changed)."""
    side = _ROBOT_SIDE.get(arm)
    if side is None:
        shapes = robot_shapes(arm)
        bs = [bounding_sphere(s.shape) for s in shapes]
        side = _ROBOT_SIDE[arm] = (shapes, np.array([b[0] for b in bs]).reshape(-1, 3), np.array([b[1] for b in bs]),
                                   robot_part([s.shape for s in shapes], [s.joint for s in shapes]))
    return side


# ------------------------------------------------------------------ the model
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

        if approximation not in ("hull", "spheres"):
            raise UnknownNameError(f"approximation: expected 'hull' or 'spheres', got {approximation!r}")
        if scene is not None and not isinstance(scene, Scene):
            raise TypeError(f"scene: expected a models.Scene or None, got {scene!r}")
        self.arm, self.scene, self.approximation = arm, scene or Scene(()), approximation
        self.robot_shapes, self._shape_c, self._shape_r, robot = _robot_side(arm)
        self._shape_geom = robot[3]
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
        srdf_off = srdf_disabled_pairs(Path(srdf_path)) if srdf_path is not None else None

        shapes = self.robot_shapes
        self._shape_joint = np.array([s.joint for s in shapes], dtype=np.int64)
        X = np.array([s.shape.transform for s in shapes]).reshape(-1, 4, 4)
        self._shape_R, self._shape_p = np.ascontiguousarray(X[:, :3, :3]), np.ascontiguousarray(X[:, :3, 3])

        obstacles = self.scene.obstacles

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
        sphere_mode = approximation == "spheres"
        self._narrow_phase = NarrowPhase(None if sphere_mode else [s.shape for s in shapes], self._elem_joint,
                                         self._elem_c, self._elem_r, obstacles, self._pa, self._pb, self._self,
                                         self._support, [p.name for p in self.pairs],
                                         centres=self.sphere_centres if sphere_mode else None,
                                         radii=self.sphere_radii if sphere_mode else None,
                                         robot=None if sphere_mode else robot)
        self._approximation_error = None

    @property
    def approximation_error(self) -> np.ndarray:
        """[n_shapes] ("spheres") how far each robot shape's spheres reach beyond
        the shape (m): the largest distance from a point of the spheres' surfaces
        to the shape's polytope (``shape_points``' hull), estimated on 200 points a
        sphere (Fibonacci lattice); the spheres contain the shape, so this is the
        one-sided Hausdorff distance of the union from the shape.  Zeros in "hull" mode."""
        if self._approximation_error is None:
            err = np.zeros(len(self.robot_shapes))
            if self.approximation == "spheres":
                for i, ls in enumerate(self.robot_shapes):
                    own = self.sphere_shape == i
                    err[i] = cover_excess(ls.shape, self.sphere_centres[own], self.sphere_radii[own])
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
        req, res, out = coal.DistanceRequest(), coal.DistanceResult(), []
        req.enable_signed_distance = True
        req.gjk_tolerance = req.epa_tolerance = GJK_TOLERANCE
        for i, j in pairs:  # exact shape distances (coal)
            res.clear()
            out.append(coal.distance(self._shape_geom[i], T[i], self._shape_geom[j], T[j], req, res))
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
        return self._narrow_phase.bounds(oR, op)[0]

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
        _, centres = self._narrow_phase.bounds(oR, op)
        phi, pa, pb, n = self._narrow_phase.measure(oR, op, centres, k, np.arange(self.n_pairs))
        return PairDistances(phi, pa, pb, n)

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
        narrow = self._narrow_phase
        phi, centres = narrow.bounds(oR, op)
        exact = np.ones((K, P), dtype=bool) if np.isinf(act) else phi <= act
        kk, ii = np.nonzero(exact)
        d, pa, pb, n = narrow.measure(oR, op, centres, kk, ii)
        phi[kk, ii] = d
        J = None
        if jacobians:
            J = np.zeros((K, P, nv))
            if len(kk):
                narrow.gradients(S, kk, ii, pa, pb, n, J)
        return phi, J, exact
