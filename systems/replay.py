"""Meshcat recordings of a simulation, written as self-contained HTML replays.

A run is recorded as Drake does it (``visualizers_test.py``): the diagram has a
``MeshcatVisualizer`` on the SceneGraph; recording starts before the simulation,
and afterwards the recording is stopped, published as the scene's animation,
and ``Meshcat.StaticHtml()`` (the scene, the animation and the viewer's
JavaScript in one file, loading nothing from the network) is written to disk.

``systems.diagram.build_closed_loop(..., meshcat=...)`` does all of it: it
frames the camera on the arm and starts recording, and ``simulate(...,
html=PATH)`` writes the replay.  In a diagram of one's own, one call before
``Build()`` and one after the simulation suffice::

    visualizer = add_replay_recorder(builder, scene_graph, meshcat, arm=arm)
    ...; simulator.AdvanceTo(T); write_replay(meshcat, visualizer, "run.html")

``add_goal_marker`` draws a task's goal (a sphere and a triad) into the scene,
and ``frame_path`` frames the camera on a ground robot's path.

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
from pathlib import Path

import numpy as np

from armstack.models.errors import SimulationError
from armstack.models.files import atomic_write_text, check_writable

# Meshcat's default camera (three.js PerspectiveCamera in meshcat's index.js) has a
# 75 degree vertical field of view; a sphere of radius r fits in it at distance
# r / sin(37.5 deg) = 1.64 r (the 4:3 window is wider than tall).  The bounding
# sphere is loose around an arm, so a little less still shows all of it.
_FIT_DISTANCE_PER_RADIUS = 1.5
# Frames sit at joint origins: link geometry reaches past them by about this much (m).
_GEOMETRY_MARGIN = 0.1
# Viewing direction, from the target towards the camera, in Drake's z-up world:
# in front (+x), to the right (-y) and above (+z) the arm: 45 deg azimuth, 28 deg
# elevation, which shows an arm stretched along x and a pendulum swinging in y-z.
_VIEW_DIRECTION = np.array([1.0, -1.0, 0.75])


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


def camera_pose(arm) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target that frame ``arm`` at its reference posture.

    The target is the centre of the bounding box of every Pinocchio frame at
    ``arm.reference_q``, the world origin (where the arm is mounted) and an
    estimate of each link's far end (twice its centre of mass).  The camera
    looks at it from in front, to the right and above (``_VIEW_DIRECTION``),
    from a distance proportional to the box's half-diagonal plus a margin for
    link geometry.

    Args:
        arm: a ``models.Arm``.

    Returns:
        (p_WC [3], p_WT [3]): camera and target positions in the world (m).
    """
    points = _posture_points(arm, arm.reference_q)
    lo, hi = points.min(axis=0), points.max(axis=0)
    p_WT = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo)) + _GEOMETRY_MARGIN
    direction = _VIEW_DIRECTION / np.linalg.norm(_VIEW_DIRECTION)
    p_WC = p_WT + _FIT_DISTANCE_PER_RADIUS * radius * direction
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
    a ``StaticHtml`` replay shows where the end effector should go.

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
    "atomic_write_text",
    "camera_pose",
    "check_writable",
    "frame_camera",
    "frame_path",
    "make_meshcat",
    "path_camera_pose",
    "recorded_frames",
    "start_recording",
    "write_replay",
]
