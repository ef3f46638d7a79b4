"""A scene: the obstacles around an arm, as shapes with poses in the world frame.

Shapes follow Drake's conventions (``pydrake.geometry``), so a scene maps
one to one onto the plant's geometry and onto coal's:

    Box(size)                  full edge lengths (x, y, z) (m), centred on its frame
    Sphere(radius)
    Cylinder(radius, length)   axis z, centred on its frame
    Capsule(radius, length)    axis z; ``length`` is the segment between the caps' centres
    ConvexMesh(vertices)       the convex hull of a vertex set [n, 3] (m, in its frame),
                               e.g. ``ConvexMesh.from_file("post.obj")``

Each shape carries its placement: ``position`` [3] (m) and ``rpy`` [3]
(rad, roll-pitch-yaw, X_WO = (R_z(yaw) R_y(pitch) R_x(roll), position), as
Drake's ``RollPitchYaw`` and Pinocchio's ``rpy.rpyToMatrix``) and a ``name``.
An obstacle's pose is in the world frame; the same shapes describe the
robot's own collision geometry (``models.collision``), posed in their link's
frame.

Shapes are checked when made (typed errors naming the shape and the field);
a ``Scene`` holds uniquely named obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armstack.models.checks import expect_number, expect_numbers
from armstack.models.errors import ParameterError, SpecError

__all__ = ["Box", "Capsule", "ConvexMesh", "Cylinder", "SHAPES", "Scene", "Shape", "Sphere", "rpy_matrix"]

#: The largest extent of any shape (m): beyond any arm's workspace and well inside floats.
MAX_EXTENT = 1e3


def rpy_matrix(rpy) -> np.ndarray:
    """R = R_z(yaw) R_y(pitch) R_x(roll) [3, 3] of ``rpy`` = (roll, pitch, yaw) (rad)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@dataclass(frozen=True, eq=False)
class Shape:
    """A shape's name and placement (the fields every shape has, keyword-only)."""

    name: str = field(default="", kw_only=True)
    position: tuple = field(default=(0.0, 0.0, 0.0), kw_only=True)
    rpy: tuple = field(default=(0.0, 0.0, 0.0), kw_only=True)

    def __post_init__(self):
        if not isinstance(self.name, str):
            raise ParameterError(f"{type(self).__name__}: name: expected a string, got {self.name!r}")
        where = self.label
        p = expect_numbers(self.position, 3, f"{where}: position", unit=" (m)")
        if np.abs(p).max() > MAX_EXTENT:
            raise ParameterError(f"{where}: position: expected coordinates within ±{MAX_EXTENT:g} m, got {p.tolist()!r}")
        rpy = expect_numbers(self.rpy, 3, f"{where}: rpy", unit=" (rad)")
        object.__setattr__(self, "position", tuple(float(a) for a in p))
        object.__setattr__(self, "rpy", tuple(float(a) for a in rpy))
        self._check()

    def _check(self) -> None:  # each shape's own fields
        pass

    @property
    def label(self) -> str:
        """The name, or the shape's kind where it has none."""
        return self.name or type(self).__name__.lower()

    @property
    def rotation(self) -> np.ndarray:
        """R [3, 3] of the placement."""
        return rpy_matrix(self.rpy)

    @property
    def transform(self) -> np.ndarray:
        """X [4, 4] of the placement (homogeneous)."""
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = self.rotation, self.position
        return X

    def _extent(self, value, what: str, *, nonneg: bool = False) -> float:
        x = expect_number(value, f"{self.label}: {what}", positive=not nonneg, nonneg=nonneg, unit=" (m)")
        if x > MAX_EXTENT:
            raise ParameterError(f"{self.label}: {what}: expected at most {MAX_EXTENT:g} m, got {value!r}")
        return x


@dataclass(frozen=True, eq=False)
class Box(Shape):
    """A box of full edge lengths ``size`` = (x, y, z) (m, each > 0), centred on its frame."""

    size: tuple = (0.1, 0.1, 0.1)

    def _check(self):
        s = expect_numbers(self.size, 3, f"{self.label}: size", unit=" (m)")
        object.__setattr__(self, "size", tuple(self._extent(a, f"size[{i}]") for i, a in enumerate(s)))


@dataclass(frozen=True, eq=False)
class Sphere(Shape):
    """A sphere of ``radius`` (m, > 0) centred on its frame's origin."""

    radius: float = 0.05

    def _check(self):
        object.__setattr__(self, "radius", self._extent(self.radius, "radius"))


@dataclass(frozen=True, eq=False)
class Cylinder(Shape):
    """A cylinder of ``radius`` and ``length`` (m, > 0), axis z, centred on its frame."""

    radius: float = 0.05
    length: float = 0.1

    def _check(self):
        object.__setattr__(self, "radius", self._extent(self.radius, "radius"))
        object.__setattr__(self, "length", self._extent(self.length, "length"))


@dataclass(frozen=True, eq=False)
class Capsule(Shape):
    """A capsule of ``radius`` (m, > 0) about the segment of ``length`` (m, >= 0)
    on its frame's z axis, centred on its frame."""

    radius: float = 0.05
    length: float = 0.1

    def _check(self):
        object.__setattr__(self, "radius", self._extent(self.radius, "radius"))
        object.__setattr__(self, "length", self._extent(self.length, "length", nonneg=True))


@dataclass(frozen=True, eq=False)
class ConvexMesh(Shape):
    """The convex hull of ``vertices`` [n, 3] (m, in the shape's frame).

    Attributes:
        vertices: the hull's vertices (only those on the hull are kept).
        faces: [m, 3] the hull's triangles (indices into ``vertices``, outward by
            the right-hand rule).
        source: the file it was read from, if any.
    """

    vertices: np.ndarray = None
    faces: np.ndarray = None
    source: str | None = None

    def _check(self):
        from armstack.models import hulls  # the hull and mesh-file code

        vertices, faces = hulls.convex_hull(self.vertices, self.label)
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)

    @classmethod
    def from_file(cls, path, *, scale=(1.0, 1.0, 1.0), **placement) -> "ConvexMesh":
        """The convex hull of a mesh file (OBJ, STL, DAE, ...), scaled per axis.

        Raises:
            SpecError: a file that cannot be read, has no volume (flat, or fewer
                than four points off a plane), or is not closed.
        """
        from armstack.models import hulls

        vertices = hulls.read_mesh_vertices(path, scale)
        placement.setdefault("name", str(path).rsplit("/", 1)[-1].rsplit(".", 1)[0])
        return cls(vertices=vertices, source=str(path), **placement)

    @property
    def support_radius(self) -> float:
        """max |v| over the vertices (m): the radius of a sphere about the frame's origin holding the hull."""
        return float(np.linalg.norm(self.vertices, axis=1).max())


#: The shape classes, by their lower-case name (as Drake's and a scene file's).
SHAPES = {cls.__name__.lower(): cls for cls in (Box, Sphere, Cylinder, Capsule, ConvexMesh)}


@dataclass(frozen=True, eq=False)
class Scene:
    """The obstacles of a world: shapes posed in the world frame, uniquely named
    (unnamed ones are named by kind and index).

    Raises:
        TypeError: an entry that is not a shape.
        SpecError: two obstacles of the same name.
    """

    obstacles: tuple = ()
    name: str = "scene"

    def __post_init__(self):
        obstacles = tuple(self.obstacles)
        named = []
        for i, o in enumerate(obstacles):
            if not isinstance(o, Shape) or type(o) is Shape:
                raise TypeError(f"{self.name}: obstacles[{i}]: expected a Box, Sphere, Cylinder, Capsule or "
                                f"ConvexMesh, got {o!r}")
            if not o.name:
                o = _renamed(o, f"{type(o).__name__.lower()}_{i}")
            named.append(o)
        seen = {}
        for i, o in enumerate(named):
            if o.name in seen:
                raise SpecError(f"{self.name}: obstacles[{i}] and obstacles[{seen[o.name]}] are both named "
                                f"{o.name!r}: expected unique names")
            seen[o.name] = i
        object.__setattr__(self, "obstacles", tuple(named))

    @classmethod
    def from_spheres(cls, spheres, *, name: str = "scene", prefix: str = "sphere") -> "Scene":
        """A scene of spheres from (centre [3] (m), radius (m)) pairs, named
        "<prefix>_<i>" (hand-placed obstacles, as ``scripts/avoid.py`` places them).

        Raises:
            ParameterError: a centre that is not three finite numbers or a radius that is not > 0.
        """
        out = []
        for i, item in enumerate(spheres):
            try:
                centre, radius = item
            except (TypeError, ValueError):
                raise ParameterError(f"{name}: spheres[{i}]: expected (centre, radius), got {item!r}") from None
            out.append(Sphere(radius=radius, position=tuple(np.asarray(centre, dtype=float).reshape(-1)),
                              name=f"{prefix}_{i}"))
        return cls(tuple(out), name=name)

    def __len__(self) -> int:
        return len(self.obstacles)

    def __iter__(self):
        return iter(self.obstacles)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.obstacles)

    def __getitem__(self, name: str) -> Shape:
        for o in self.obstacles:
            if o.name == name:
                return o
        raise KeyError(f"{self.name}: no obstacle {name!r}; obstacles: {', '.join(self.names)}")


def _renamed(shape: Shape, name: str) -> Shape:
    import dataclasses

    return dataclasses.replace(shape, name=name)
