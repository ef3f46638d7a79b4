"""The scene and the robot's collision geometry in the Drake plant.

The plant holds the same geometry as the controller's ``models.collision``
model, so that Drake's signed distances (``systems.clearance``) measure what
the controller's coal distances predict:

- ``add_scene`` welds every obstacle of a ``models.scene.Scene`` to the world
  body, with proximity (collision) and illustration (visual) geometry, drawn
  in one colour (``OBSTACLE_RGBA``);
- ``add_arm_collision`` registers the robot's collision shapes of a
  ``models.collision.CollisionModel`` (primitives as primitives, meshes as the
  convex hulls the controller uses) on the arm's bodies, and excludes contact
  among them (a collision filter): the hulls of adjacent links overlap, and
  those overlaps must not push the links apart.  Contact between the robot
  and the scene stays: a run driven into an obstacle hits it.

Shapes map one to one (``drake_shape``): Box(size) -> ``Box(*size)``,
Sphere, Cylinder and Capsule keep their radius and length (axis z), and a
``ConvexMesh`` becomes a ``Convex`` read from an OBJ file of its hull's
vertices and faces, written (atomically, at full precision) into
``systems.meshes.default_cache_dir()/meshes`` under a name that is a hash of
its content.  Placements are the shapes' own ``transform`` (X_WO for an
obstacle, X_BG in the link frame for a robot shape).

Both functions run before ``plant.Finalize()``; ``systems.plant.add_arm_plant``
(``scene=``, ``collision=``) calls them.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armstack.models.files import atomic_write_text
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Scene, Shape, Sphere
from armstack.systems.meshes import default_cache_dir

__all__ = ["OBSTACLE_RGBA", "ROBOT_FRICTION", "PlantGeometry", "add_arm_collision", "add_plant_geometry",
           "add_scene", "arm_collision_model", "convex_obj", "drake_shape", "framing_points", "shape_corners", "FRAMING_MARGIN"]

#: The obstacles' colour (RGBA in [0, 1]): a half-transparent orange, so the
#: arm stays visible behind a shelf.
OBSTACLE_RGBA = (0.9, 0.55, 0.2, 0.5)
#: Coulomb friction (static, dynamic) of every contact surface: a dry,
#: rubber-on-wood guess; armstack models no grasping.
ROBOT_FRICTION = (0.5, 0.5)
# Digits of the OBJ vertex coordinates: every bit of a float64, so that Drake's
# hull is the controller's to the last ulp (the distance tests compare at 1e-6 m).
_OBJ_FORMAT = "v {:.17g} {:.17g} {:.17g}\n"


def convex_obj(mesh: ConvexMesh, cache_dir: str | Path | None = None) -> Path:
    """The OBJ file of ``mesh``'s hull (its vertices and triangles), written once.

    The file is ``CACHE/meshes/hull-HASH.obj``, HASH the first 16 hex digits
    of the SHA-256 of the vertices' and faces' bytes, so equal hulls share a
    file and a changed hull gets a new one; written atomically.

    Args:
        mesh: a ``models.scene.ConvexMesh``.
        cache_dir: the cache folder (default ``systems.meshes.default_cache_dir()``).

    Returns:
        The file's path.
    """
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    key = hashlib.sha256(vertices.tobytes() + b"|" + faces.tobytes()).hexdigest()[:16]
    path = Path(default_cache_dir() if cache_dir is None else cache_dir) / "meshes" / f"hull-{key}.obj"
    if not path.is_file():
        lines = [f"# convex hull of {mesh.label!r}: {len(vertices)} vertices, {len(faces)} triangles (m)\n"]
        lines += [_OBJ_FORMAT.format(*v) for v in vertices]
        lines += [f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces]
        atomic_write_text(path, "".join(lines))
    return path


def drake_shape(shape: Shape, cache_dir: str | Path | None = None):
    """The ``pydrake.geometry`` shape of a ``models.scene`` shape (its placement aside).

    Raises:
        TypeError: not a Box, Sphere, Cylinder, Capsule or ConvexMesh.
    """
    from pydrake import geometry as g

    if isinstance(shape, Box):
        return g.Box(*shape.size)
    if isinstance(shape, Sphere):
        return g.Sphere(shape.radius)
    if isinstance(shape, Cylinder):
        return g.Cylinder(shape.radius, shape.length)
    if isinstance(shape, Capsule):
        return g.Capsule(shape.radius, shape.length)
    if isinstance(shape, ConvexMesh):
        return g.Convex(str(convex_obj(shape, cache_dir)))
    raise TypeError(f"expected a Box, Sphere, Cylinder, Capsule or ConvexMesh, got {shape!r}")


def _rigid_transform(X: np.ndarray):
    from pydrake.math import RigidTransform, RotationMatrix

    X = np.asarray(X, dtype=float)
    # The placement's own rotation, re-orthonormalised only by Drake's check (rpy_matrix is exact to 1 ulp).
    return RigidTransform(RotationMatrix(X[:3, :3]), X[:3, 3])


def _friction():
    from pydrake.multibody.plant import CoulombFriction

    return CoulombFriction(*ROBOT_FRICTION)


def add_scene(plant, scene: Scene, *, color=OBSTACLE_RGBA, cache_dir: str | Path | None = None) -> dict:
    """Weld every obstacle of ``scene`` to the world body of ``plant``.

    Each obstacle gets collision (proximity) geometry, with Coulomb friction
    ``ROBOT_FRICTION``, and visual (illustration) geometry of ``color``, both
    named as the obstacle and posed at its ``transform`` (X_WO).

    Args:
        plant: a ``MultibodyPlant`` registered with a SceneGraph, not finalized.
        scene: a ``models.scene.Scene``.
        color: RGBA in [0, 1] of every obstacle.
        cache_dir: where hull OBJ files go (``convex_obj``).

    Returns:
        {obstacle name: the collision ``GeometryId``}.

    Raises:
        TypeError: ``scene`` is not a ``Scene``.
        ParameterError: ``color`` is not four numbers in [0, 1], or the plant
            is finalized or has no SceneGraph.
    """
    from armstack.models.errors import ParameterError

    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a models.scene.Scene, got {scene!r}")
    try:
        rgba = np.asarray(color, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        rgba = None
    if rgba is None or rgba.shape != (4,) or not np.all((rgba >= 0) & (rgba <= 1)):
        raise ParameterError(f"color: expected RGBA, four numbers in [0, 1], got {color!r}")
    _check_plant(plant, "add_scene")
    world = plant.world_body()
    ids = {}
    for obstacle in scene:
        shape = drake_shape(obstacle, cache_dir)
        X_WO = _rigid_transform(obstacle.transform)
        ids[obstacle.name] = plant.RegisterCollisionGeometry(world, X_WO, shape, obstacle.name, _friction())
        plant.RegisterVisualGeometry(world, X_WO, shape, obstacle.name, rgba)
    return ids


def _check_plant(plant, who: str) -> None:
    from armstack.models.errors import ParameterError

    if plant.is_finalized():
        raise ParameterError(f"{who}: expected a plant not finalized yet, got {plant.get_name()!r} finalized")
    if not plant.geometry_source_is_registered():
        raise ParameterError(f"{who}: expected a plant registered with a SceneGraph "
                             f"(AddMultibodyPlantSceneGraph), got {plant.get_name()!r} without one")


def _placement_in_link(link_shape) -> np.ndarray:
    """X_LG [4, 4] of a robot collision shape in its link's frame (``LinkShape.in_link_frame()``)."""
    return np.asarray(link_shape.in_link_frame().transform, dtype=float)


def add_arm_collision(plant, arm, instance, collision_model, *, scene_graph,
                      cache_dir: str | Path | None = None) -> dict:
    """Register the robot's collision shapes of ``collision_model`` on the arm's bodies.

    Each ``LinkShape`` of ``collision_model.robot_shapes`` goes on the body of
    its link (``plant.GetBodyByName(link, instance)``) at its placement in the
    link frame, with Coulomb friction ``ROBOT_FRICTION``, as collision
    (proximity) geometry only: the URDF's visuals draw the arm.  Contact among
    the robot's own shapes is then excluded (``ExcludeWithin`` on the
    SceneGraph), so overlapping hulls of adjacent links exert no force; contact
    with the scene is kept.  Drake's pair query ignores that filter, so
    ``systems.clearance`` still measures the self pairs.

    Args:
        plant: a ``MultibodyPlant`` holding ``arm`` (``systems.plant.add_arm_model``),
            registered with ``scene_graph``, not finalized.
        arm: the plant's ``models.Arm`` (the one ``collision_model`` was made of).
        instance: the arm's ``ModelInstanceIndex``.
        collision_model: a ``models.collision.CollisionModel`` of ``arm``.
        scene_graph: the plant's ``SceneGraph`` (its collision filter is set).
        cache_dir: where hull OBJ files go (``convex_obj``).

    Returns:
        {robot geometry name (``LinkShape.geometry``): its ``GeometryId``}.

    Raises:
        ParameterError: the plant is finalized or has no SceneGraph; a shape's
            link is not a body of ``instance``.
    """
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    from armstack.models.errors import ParameterError

    _check_plant(plant, "add_arm_collision")
    ids = {}
    for link_shape in collision_model.robot_shapes:
        if not plant.HasBodyNamed(link_shape.link, instance):
            raise ParameterError(f"add_arm_collision: {arm.name}: collision shape {link_shape.geometry!r} is on "
                                 f"link {link_shape.link!r}, which is no body of the plant's arm")
        body = plant.GetBodyByName(link_shape.link, instance)
        X_LG = _rigid_transform(_placement_in_link(link_shape))
        ids[link_shape.geometry] = plant.RegisterCollisionGeometry(
            body, X_LG, drake_shape(link_shape.shape, cache_dir), link_shape.geometry, _friction())
    if ids:
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(GeometrySet(list(ids.values()))))
    return ids


def shape_corners(shape: Shape) -> np.ndarray:
    """[8, 3] the corners (m, in the frame the shape is posed in) of a box holding ``shape``."""
    if isinstance(shape, Box):
        half = 0.5 * np.asarray(shape.size)
        local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    elif isinstance(shape, ConvexMesh):
        lo, hi = shape.vertices.min(axis=0), shape.vertices.max(axis=0)
        local = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    else:
        r = shape.radius
        h = 0.0 if isinstance(shape, Sphere) else 0.5 * shape.length + (r if isinstance(shape, Capsule) else 0.0)
        local = np.array([[sx * r, sy * r, sz * (h if h else r)] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    X = shape.transform
    return local @ X[:3, :3].T + X[:3, 3]


#: How far (m) past the volume the arm sweeps an obstacle is still framed in a replay.
FRAMING_MARGIN = 0.3


def framing_points(scene: Scene, arm, qs=None, *, margin: float = FRAMING_MARGIN) -> np.ndarray:
    """[m, 3] world points (m) of the obstacles to keep in a replay's view.

    Each obstacle's bounding box, clipped to the box the arm sweeps
    (``systems.replay.swept_points`` along ``qs``, or at its reference
    posture) grown by ``margin`` on every side: the part of a floor, a wall
    or a shelf the arm could touch is framed, the rest is not, so a large
    obstacle never shrinks the arm to a speck; an obstacle farther away
    frames nothing.

    Args:
        scene: the ``models.scene.Scene``.
        arm: the ``models.Arm`` drawn.
        qs: [T, nq] the run's postures (rad), or None (the reference posture).
        margin: the growth of the arm's box (m).
    """
    from armstack.systems.replay import swept_points

    arm_points = swept_points(arm, np.asarray(arm.reference_q if qs is None else qs, dtype=float))
    lo, hi = arm_points.min(axis=0) - margin, arm_points.max(axis=0) + margin
    points = []
    for obstacle in scene:
        corners = shape_corners(obstacle)
        a, b = np.maximum(corners.min(axis=0), lo), np.minimum(corners.max(axis=0), hi)
        if np.all(a <= b):
            points.append([[x, y, z] for x in (a[0], b[0]) for y in (a[1], b[1]) for z in (a[2], b[2])])
    return np.asarray(points, dtype=float).reshape(-1, 3)


@dataclass(frozen=True)
class PlantGeometry:
    """The geometry ``add_plant_geometry`` put in a plant, and the pairs to measure.

    Attributes:
        scene: the ``models.scene.Scene`` welded in, or None.
        collision_model: the ``models.collision.CollisionModel`` whose robot
            shapes were registered, or None.
        scene_ids: {obstacle name: collision ``GeometryId``}.
        robot_ids: {robot geometry name: ``GeometryId``}.
        pairs: ((pair name, kind, id_A, id_B), ...): every pair of
            ``collision_model`` (kind "scene" or "self"), in its order, with
            the Drake ids of its two geometries.
    """

    scene: object | None
    collision_model: object | None
    scene_ids: dict
    robot_ids: dict
    pairs: tuple


def arm_collision_model(arm, scene=None):
    """``models.collision.CollisionModel(arm, scene)`` with its defaults (convex
    hulls of the URDF's meshes, the SRDF's disabled self pairs): the geometry the
    controller plans with."""
    from armstack.models.collision import CollisionModel

    return CollisionModel(arm, scene)


def _pair_ids(collision_model, scene_ids: dict, robot_ids: dict) -> tuple:
    from armstack.models.errors import ParameterError

    pairs = []
    for pair in collision_model.pairs:
        if pair.kind == "self":
            found = [robot_ids.get(pair.a), robot_ids.get(pair.b)]
        else:  # one robot shape and one obstacle, in either order
            found = ([robot_ids.get(pair.a), scene_ids.get(pair.b)] if pair.a in robot_ids
                     else [scene_ids.get(pair.a), robot_ids.get(pair.b)])
        if None in found:
            missing = pair.a if found[0] is None else pair.b
            raise ParameterError(f"collision pair {pair.name!r}: the plant holds no geometry {missing!r} (obstacles: "
                                 f"{sorted(scene_ids)}); expected the collision model of the plant's arm and scene")
        pairs.append((pair.name, pair.kind, found[0], found[1]))
    return tuple(pairs)


def add_plant_geometry(plant, scene_graph, arm, instance, *, scene=None, collision=True,
                       cache_dir: str | Path | None = None) -> PlantGeometry:
    """``add_scene`` and ``add_arm_collision`` on a plant holding ``arm``, before ``Finalize``.

    Args:
        plant, scene_graph, arm, instance: as for ``add_arm_collision``.
        scene: a ``models.scene.Scene`` or None.
        collision: a ``models.collision.CollisionModel`` of ``arm``, True to
            build one of ``arm`` and ``scene`` (``arm_collision_model``), or
            False for no robot collision geometry (obstacles only).
        cache_dir: where hull OBJ files go (``convex_obj``).

    Returns:
        The ``PlantGeometry``: ids by name and every pair of the collision model.

    Raises:
        TypeError: ``scene`` is not a ``Scene`` (or None).
        ParameterError: a pair of the collision model names geometry the
            plant does not hold (a model of another scene), or a model whose
            approximation is not "hull".
    """
    from armstack.models.errors import ParameterError

    if scene is not None and not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a models.scene.Scene or None, got {scene!r}")
    scene_ids = {} if scene is None else add_scene(plant, scene, cache_dir=cache_dir)
    model = arm_collision_model(arm, scene) if collision is True else (collision or None)
    robot_ids, pairs = {}, ()
    if model is not None and getattr(model, "approximation", "hull") != "hull":
        raise ParameterError(f"collision: expected a CollisionModel of approximation 'hull' (the shapes the plant "
                             f"holds; its pairs are the ones measured), got {model.approximation!r}; build "
                             f"CollisionModel(arm, scene) for the plant and keep the other for the controller")
    if model is not None:
        robot_ids = add_arm_collision(plant, arm, instance, model, scene_graph=scene_graph, cache_dir=cache_dir)
        pairs = _pair_ids(model, scene_ids, robot_ids)
    return PlantGeometry(scene=scene, collision_model=model, scene_ids=scene_ids, robot_ids=robot_ids, pairs=pairs)
