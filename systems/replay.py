"""Meshcat recordings of a simulation, written as self-contained HTML replays.

A run is recorded as Drake does it (``visualizers_test.py``): the diagram has a
``MeshcatVisualizer`` on the SceneGraph; recording starts before the simulation,
and afterwards the recording is stopped, published as the scene's animation,
and ``Meshcat.StaticHtml()`` (the scene, the animation and the viewer's
JavaScript in one file, loading nothing from the network) is written to disk.

``systems.diagram.build_closed_loop(..., meshcat=...)`` does all of it: it
frames the camera on the arm and starts recording, and ``simulate(...,
html=PATH)`` frames the run and writes the replay.  In a diagram of one's
own, one call before ``Build()`` and two after the simulation suffice::

    visualizer = add_replay_recorder(builder, scene_graph, meshcat, arm=arm)
    ...; simulator.AdvanceTo(T)
    frame_run(meshcat, arm, qs)  # qs [T, nq]: the logged postures
    write_replay(meshcat, visualizer, "run.html")

``add_goal_marker`` draws a task's goal (a sphere and a triad) into the scene,
and ``frame_path`` frames the camera on a ground robot's path.

Framing: before a run the camera is framed on the arm's reference posture
(``frame_camera``); ``frame_run`` re-frames it, before the replay is written,
on the volume the run swept -- every logged posture (the body origins and link
ends along the logged trajectory), the goal marker and every object drawn
with ``add_scene_points`` -- so the arm stays in view from the first frame to
the last.  ``simulate(..., html=PATH)`` does it with the run's trace.

``write_replay`` refuses (``SimulationError``) a recording without frames --
recording never started, or nothing simulated -- instead of writing a replay
that does not move.

The file is written atomically: to a temporary file in the target folder, then
renamed over the target, so a crash or Ctrl-C never leaves a partial replay.
``check_writable`` tells up front, before any expensive simulation, whether the
target can be written at all.

Meshcat itself is bound to ``localhost``, never to all interfaces, on the first
free port in 7000-7999.
"""

from __future__ import annotations

import base64
import re
import weakref
from pathlib import Path

import numpy as np

from armstack.models.errors import SimulationError
from armstack.models.files import atomic_write_text, check_writable

# Meshcat's default camera (three.js PerspectiveCamera in meshcat's index.js) has a
# 75 degree vertical field of view; windows are taken as 4:3 (wider than tall, the
# README's 800 x 600 screenshots).  A framed run fills this fraction of the view
# (tan of the half-angles), leaving a border.
_FIELD_OF_VIEW_DEG = 75.0
_ASPECT = 4.0 / 3.0
_FILL = 0.8
# Frames sit at joint origins: link geometry reaches past them by about this much (m).
_GEOMETRY_MARGIN = 0.1
# Viewing direction, from the target towards the camera, in Drake's z-up world:
# in front (+x), to the right (-y) and above (+z) the arm: 45 deg azimuth, 28 deg
# elevation, which shows an arm stretched along x and a pendulum swinging in y-z.
_VIEW_DIRECTION = np.array([1.0, -1.0, 0.75])
# At most this many logged postures enter the swept volume (evenly spaced, the
# first and last always): the box of a few hundred is the box of all of them.
_MAX_FRAMED_POSTURES = 400
# Points (m) of the objects drawn into each Meshcat's scene (goal markers, scene
# objects) that ``frame_run`` keeps in view, per Meshcat (gone with it).
_SCENE_POINTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def make_meshcat(*, port: int | None = None):
    """A Meshcat server listening on localhost only.

    Args:
        port: TCP port; ``None`` takes the first free one in 7000-7999, 0 any
            free ("ephemeral") port.

    Returns:
        ``pydrake.geometry.Meshcat``; ``web_url()`` is ``http://localhost:PORT``.
    """
    import logging

    from pydrake.geometry import Meshcat, MeshcatParams

    # Drake announces the URL at INFO level; a recording needs no browser, so
    # keep the tasks' output to their own summary lines.
    drake_logger = logging.getLogger("drake")
    level = drake_logger.level
    drake_logger.setLevel(logging.WARNING)
    try:
        return Meshcat(MeshcatParams(host="localhost", port=port))
    finally:
        drake_logger.setLevel(level)


def add_meshcat_visualizer(builder, scene_graph, meshcat, *, publish_period: float = 1 / 64,
                           name: str | None = None):
    """Add a ``MeshcatVisualizer`` drawing ``scene_graph``.

    It draws the illustration geometry (the URDF visuals) under the Meshcat
    path ``/drake/{name}``.

    Args:
        builder: a ``DiagramBuilder`` that holds ``scene_graph``.
        scene_graph: the ``SceneGraph`` (e.g. ``ArmPlant.scene_graph``).
        meshcat: the ``Meshcat`` to draw in (see ``make_meshcat``).
        publish_period: seconds of simulated time between published frames;
            the recording has one frame per period.
        name: the visualizer's name in the diagram; default "visualizer",
            then "visualizer_2", ...: unique in ``builder`` (one per SceneGraph
            of a diagram with several arms).

    Returns:
        The ``MeshcatVisualizer``.

    Raises:
        ParameterError: ``name`` empty or already taken in ``builder``.
    """
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

    from armstack.systems.builder import check_free_name, unique_name

    name = check_free_name(builder, unique_name(builder, "visualizer") if name is None else name,
                           "add_meshcat_visualizer name")
    params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=publish_period, prefix=name)
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    visualizer.set_name(name)
    return visualizer


def add_replay_recorder(builder, scene_graph, meshcat, *, arm=None, publish_period: float = 1 / 64,
                        name: str | None = None):
    """A visualiser that records: ``add_meshcat_visualizer``, the camera framed
    on ``arm`` (``frame_camera``), and ``start_recording``.

    After simulating, ``write_replay(meshcat, visualizer, path)`` writes the replay.

    Args:
        builder, scene_graph, meshcat, publish_period, name: as for ``add_meshcat_visualizer``.
        arm: the ``models.Arm`` to frame (None: keep Meshcat's camera).

    Returns:
        The recording ``MeshcatVisualizer``.
    """
    visualizer = add_meshcat_visualizer(builder, scene_graph, meshcat, publish_period=publish_period, name=name)
    if arm is not None:
        frame_camera(meshcat, arm)
    start_recording(visualizer)
    return visualizer


def _posture_points(arm, q) -> np.ndarray:
    """[n, 3] world points (m) that outline ``arm`` at ``q``.

    The world origin, every frame of the arm, and for each body its centre of
    mass c and the point 2 c - o opposite its joint origin o: frames sit at the
    joints, so a last link (a pendulum's, a tool) reaches past every frame, to
    about twice its centre of mass.
    """
    p_WJ, p_WC = arm.body_origins_and_coms(q)
    far = np.stack([p_WC, 2.0 * p_WC - p_WJ], axis=1).reshape(-1, 3)  # c_1, 2c_1 - o_1, c_2, ...
    return np.vstack([np.zeros((1, 3)), arm.frame_position(q, arm.frame_names), far])


def points_camera_pose(points) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target that frame a cloud of world points.

    The target is the centre of the points' bounding box; the camera looks at
    it from in front, to the right and above (``_VIEW_DIRECTION``), from the
    nearest distance at which every point, padded by a margin for link
    geometry (``_GEOMETRY_MARGIN``), projects inside ``_FILL`` of Meshcat's
    view (75 deg vertical field of view, a 4:3 window).

    Args:
        points: [n, 3] world points (m), n >= 1.

    Returns:
        (p_WC [3], p_WT [3]): camera and target positions in the world (m).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = points.min(axis=0), points.max(axis=0)
    p_WT = 0.5 * (lo + hi)
    back = _VIEW_DIRECTION / np.linalg.norm(_VIEW_DIRECTION)  # from the target towards the camera
    right = np.cross(-back, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -back)
    d = points - p_WT
    # A point at (x, y) across the view and z towards the camera is inside the
    # view from distance D when |y| + margin <= tan_v (D - z), and likewise x.
    tan_v = _FILL * np.tan(np.radians(_FIELD_OF_VIEW_DEG / 2))
    tan_h = tan_v * _ASPECT
    z = d @ back
    need = np.maximum((np.abs(d @ up) + _GEOMETRY_MARGIN) / tan_v, (np.abs(d @ right) + _GEOMETRY_MARGIN) / tan_h)
    distance = float(np.max(z + need))
    return p_WT + distance * back, p_WT


def swept_points(arm, qs) -> np.ndarray:
    """[n, 3] world points (m) that outline ``arm`` at every posture of ``qs``.

    ``_posture_points`` (the world origin, every frame, each body's centre of
    mass and far end) at up to ``_MAX_FRAMED_POSTURES`` postures evenly
    spaced along ``qs``, the first and the last included; non-finite rows are
    skipped.

    Args:
        arm: a ``models.Arm``.
        qs: [T, nq] joint positions (rad), e.g. ``trace.x[:, :arm.nq]``.
    """
    qs = np.asarray(qs, dtype=float).reshape(-1, arm.nq)
    qs = qs[np.all(np.isfinite(qs), axis=1)]
    if not len(qs):
        return _posture_points(arm, arm.reference_q)
    keep = np.unique(np.linspace(0, len(qs) - 1, min(len(qs), _MAX_FRAMED_POSTURES)).round().astype(int))
    return np.vstack([_posture_points(arm, q) for q in qs[keep]])


def camera_pose(arm, qs=None, *, extra_points=None) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target that frame ``arm`` at its reference posture,
    or over every posture of a run (``qs``), with ``extra_points`` in view too.

    The points framed (``points_camera_pose``) are every Pinocchio frame, the
    world origin (where the arm is mounted) and an estimate of each link's far
    end (twice its centre of mass), at ``arm.reference_q`` or along ``qs``
    (``swept_points``).

    Args:
        arm: a ``models.Arm``.
        qs: [T, nq] joint positions (rad) the run passed through; None: the
            reference posture alone.
        extra_points: [m, 3] further world points (m) to keep in view (a goal,
            the scene's objects).

    Returns:
        (p_WC [3], p_WT [3]): camera and target positions in the world (m).
    """
    points = _posture_points(arm, arm.reference_q) if qs is None else swept_points(arm, qs)
    if extra_points is not None and len(extra_points):
        points = np.vstack([points, np.asarray(extra_points, dtype=float).reshape(-1, 3)])
    return points_camera_pose(points)


def add_scene_points(meshcat, points) -> None:
    """Keep ``points`` in view of the replays ``meshcat`` writes (``frame_run``).

    Call it for each object drawn into the scene by hand (an obstacle, a
    table): e.g. its centre plus and minus its half-extent on each axis.
    ``add_goal_marker`` calls it for the goal.

    Args:
        meshcat: the ``Meshcat`` the object is drawn in.
        points: [m, 3] world points (m) of the object.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    _SCENE_POINTS[meshcat] = np.vstack([scene_points(meshcat), points])


def scene_points(meshcat) -> np.ndarray:
    """[m, 3] the points (m) of the objects drawn into ``meshcat``'s scene
    (``add_scene_points``, ``add_goal_marker``); [0, 3] when none."""
    return _SCENE_POINTS.get(meshcat, np.zeros((0, 3)))


def frame_run(meshcat, arm, qs, *, extra_points=None) -> tuple[np.ndarray, np.ndarray]:
    """Point Meshcat's camera at the volume a run swept: every posture of ``qs``,
    the objects drawn into the scene (``scene_points``) and ``extra_points``
    (e.g. the obstacles near the arm, ``systems.scene.framing_points``).

    Call it after the simulation and before ``write_replay``; the pose is part
    of the scene, so the ``StaticHtml`` replay opens with it.

    Args:
        meshcat: the ``Meshcat``.
        arm: the ``models.Arm`` drawn.
        qs: [T, nq] the logged joint positions of the run (rad).
        extra_points: [m, 3] further world points (m) to keep in view, or None.

    Returns:
        (p_WC [3], p_WT [3]) the camera pose set (m).
    """
    points = scene_points(meshcat)
    if extra_points is not None:
        points = np.vstack([points, np.asarray(extra_points, dtype=float).reshape(-1, 3)])
    p_WC, p_WT = camera_pose(arm, qs, extra_points=points)
    meshcat.SetCameraPose(p_WC, p_WT)
    return p_WC, p_WT


def path_camera_pose(points, *, margin: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target that frame a path on the ground (z = 0).

    The target is the centre of the points' bounding box; the camera looks
    down at it from behind and above (-y, +z, 60 deg below the horizon),
    from the distance at which the box plus ``margin`` on every side fills
    Meshcat's 75 deg vertical field of view.

    Args:
        points: [n, 2] or [n, 3] positions on the path (m); z is ignored.
        margin: clearance around the box (m), room for the robot's body.

    Returns:
        (p_WC [3], p_WT [3]): camera and target positions in the world (m).
    """
    xy = np.asarray(points, dtype=float).reshape(len(points), -1)[:, :2]
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo))  # half the larger side: the view is wider than tall
    elevation = np.deg2rad(60.0)
    # The box's larger side across the 4:3 view's height (the tighter one),
    # less a little: seen from 60 deg the ground's depth is foreshortened.
    distance = 0.85 * half / np.tan(np.deg2rad(37.5))
    p_WT = np.r_[centre, 0.0]
    p_WC = p_WT + distance * np.array([0.0, -np.cos(elevation), np.sin(elevation)])
    return p_WC, p_WT


def frame_path(meshcat, points, *, margin: float = 0.25) -> None:
    """Point Meshcat's camera at a ground path (see ``path_camera_pose``); the
    pose is part of the scene, so ``StaticHtml`` replays open with it."""
    p_WC, p_WT = path_camera_pose(points, margin=margin)
    meshcat.SetCameraPose(p_WC, p_WT)


def add_goal_marker(meshcat, p_WG, *, radius: float = 0.03, path: str = "/goal", axes: bool = True) -> None:
    """Draw the goal as a red sphere (and, with ``axes``, a small x-y-z triad
    of red, green and blue rods) at ``p_WG``.

    The marker is part of the scene, not of the animation, so every frame of
    a ``StaticHtml`` replay shows where the end effector should go; its
    points are kept in view by ``frame_run`` (``add_scene_points``).

    Args:
        meshcat: the ``Meshcat``.
        p_WG: [3] goal position in the world (m), e.g. the goal posture's
            end-effector position ``arm.frame_position(q_goal)``.
        radius: sphere radius (m); the rods are 3 radii long.
        path: the Meshcat path of the marker.
        axes: draw the triad as well.
    """
    from pydrake.geometry import Cylinder, Rgba, Sphere
    from pydrake.math import RigidTransform, RotationMatrix

    p_WG = np.asarray(p_WG, dtype=float).reshape(3)
    add_scene_points(meshcat, p_WG[None, :] + 3.0 * radius * np.vstack([np.zeros(3), np.eye(3)]))
    meshcat.SetObject(f"{path}/sphere", Sphere(radius), Rgba(0.9, 0.1, 0.1, 0.6))
    meshcat.SetTransform(path, RigidTransform(p_WG))
    if axes:
        length = 3.0 * radius
        for name, rotation, offset, rgba in (
            ("x", RotationMatrix.MakeYRotation(np.pi / 2), [length / 2, 0, 0], Rgba(0.9, 0.1, 0.1, 1)),
            ("y", RotationMatrix.MakeXRotation(np.pi / 2), [0, length / 2, 0], Rgba(0.1, 0.7, 0.1, 1)),
            ("z", RotationMatrix(), [0, 0, length / 2], Rgba(0.1, 0.2, 0.9, 1)),
        ):
            meshcat.SetObject(f"{path}/{name}", Cylinder(0.15 * radius, length), rgba)
            meshcat.SetTransform(f"{path}/{name}", RigidTransform(rotation, offset))


def frame_camera(meshcat, arm) -> None:
    """Point Meshcat's camera at ``arm`` at its reference posture (see ``camera_pose``).

    The pose is part of the scene, so ``StaticHtml`` replays open with it.

    Args:
        meshcat: the ``Meshcat``.
        arm: a ``models.Arm``.
    """
    p_WC, p_WT = camera_pose(arm)
    meshcat.SetCameraPose(p_WC, p_WT)


# ------------------------------------------------------------------ recording
def start_recording(visualizer) -> None:
    """Start recording every frame ``visualizer`` publishes (call before simulating).

    Args:
        visualizer: the ``MeshcatVisualizer`` (see ``add_meshcat_visualizer``).
    """
    # Also set the scene's transforms while recording, so the replay's static
    # scene is the last frame: before its animation has played (or where it never
    # plays) a replay shows where the run ended, not where it began.
    visualizer.StartRecording(set_transforms_while_recording=True)


def recorded_frames(html: str) -> int:
    """How many frames the animation in a Meshcat ``StaticHtml()`` page has (0: none).

    The page carries each scene command as a base64 msgpack blob; the
    "set_animation" one holds a track per animated property, each a list of
    {"time", "value"} keys, one per frame: frames = keys / tracks.
    """
    for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html):
        try:
            raw = base64.b64decode(blob, validate=True)
        except ValueError:
            continue
        if b"\xa4type\xadset_animation" in raw[:32]:
            tracks = raw.count(b"\xa4keys")
            return raw.count(b"\xa4time") // tracks if tracks else 0
    return 0


def write_replay(meshcat, visualizer, path: str | Path) -> Path:
    """Stop recording, publish the recording, and write the HTML replay to ``path``.

    Args:
        meshcat: the ``Meshcat`` the visualizer draws in.
        visualizer: the recording ``MeshcatVisualizer``.
        path: the output ``.html`` file (parent folders are created).

    Returns:
        ``path`` as an absolute ``Path``.

    Raises:
        OutputPathError: ``path`` cannot be written; checked before anything is
            stopped or published.
        SimulationError: the recording has no frames (``start_recording`` was
            not called before simulating, or nothing was simulated); nothing
            is written.
    """
    path = check_writable(path)
    visualizer.StopRecording()
    visualizer.PublishRecording()
    html = meshcat.StaticHtml()
    if not recorded_frames(html):
        raise SimulationError(f"write_replay: the recording has no frames, so {str(path)!r} would not move; "
                              f"expected start_recording(visualizer) before simulating (build_closed_loop("
                              f"meshcat=...) starts it) and a simulation in between")
    return atomic_write_text(path, html)


__all__ = [
    "add_goal_marker",
    "add_meshcat_visualizer",
    "add_replay_recorder",
    "add_scene_points",
    "atomic_write_text",
    "camera_pose",
    "check_writable",
    "frame_camera",
    "frame_path",
    "frame_run",
    "make_meshcat",
    "path_camera_pose",
    "points_camera_pose",
    "recorded_frames",
    "scene_points",
    "start_recording",
    "swept_points",
    "write_replay",
]
