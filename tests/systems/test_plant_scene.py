"""The scene in the Drake plant: obstacles welded where the scene puts them, with
collision and visual geometry, hulls written once by content, typed errors for
a bad scene, and replays that draw the obstacles and keep the arm in view."""

import base64
import re

import numpy as np
import pytest

from armstack.models.errors import ParameterError
from armstack.models.scene import Box, ConvexMesh, Scene, Sphere
from armstack.systems.plant import add_arm_plant
from armstack.systems.scenario import PlantScenario
from armstack.systems.scene import OBSTACLE_RGBA, add_scene, convex_obj, framing_points

pytestmark = pytest.mark.drake

def _built(arm, cache_dir, **kwargs):
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    handles = add_arm_plant(builder, arm, cache_dir=cache_dir, **kwargs)
    diagram = builder.Build()
    return handles, diagram, diagram.CreateDefaultContext()


def test_obstacles_sit_where_the_scene_puts_them(panda, workspace_scene, cache_dir):
    from pydrake import geometry as g
    from pydrake.geometry import Role

    scene = workspace_scene
    handles, diagram, context = _built(panda, cache_dir, scene=scene, collision=False)
    ids = handles.geometry.scene_ids
    assert list(ids) == list(scene.names)
    query = handles.scene_graph.get_query_output_port().Eval(handles.scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    kinds = {"shelf": g.Box, "ball": g.Sphere, "rod": g.Cylinder, "pill": g.Capsule, "post": g.Convex}
    world_frame = inspector.world_frame_id()
    visual = {inspector.GetName(i): i for i in inspector.GetGeometries(world_frame, Role.kIllustration)}
    for obstacle in scene:
        gid = ids[obstacle.name]
        np.testing.assert_allclose(query.GetPoseInWorld(gid).GetAsMatrix4(), obstacle.transform, atol=1e-15,
                                   err_msg=obstacle.name)
        assert inspector.GetFrameId(gid) == world_frame, f"{obstacle.name}: expected welded to the world"
        assert inspector.GetProximityProperties(gid) is not None, obstacle.name
        assert isinstance(inspector.GetShape(gid), kinds[obstacle.name]), obstacle.name
        vid = visual[obstacle.name]
        np.testing.assert_allclose(query.GetPoseInWorld(vid).GetAsMatrix4(), obstacle.transform, atol=1e-15)
        rgba = inspector.GetIllustrationProperties(vid).GetProperty("phong", "diffuse")
        np.testing.assert_allclose([rgba.r(), rgba.g(), rgba.b(), rgba.a()], OBSTACLE_RGBA)
    box = inspector.GetShape(ids["shelf"])
    assert (box.width(), box.depth(), box.height()) == scene["shelf"].size
    rod = inspector.GetShape(ids["rod"])
    assert (rod.radius(), rod.length()) == (0.025, 0.5)
    pill = inspector.GetShape(ids["pill"])
    assert (pill.radius(), pill.length()) == (0.04, 0.2)
    assert inspector.GetShape(ids["ball"]).radius() == 0.06


def test_a_hull_is_written_once_by_its_content_and_read_back_exactly(workspace_scene, cache_dir):
    from pydrake.geometry import ReadObjToTriangleSurfaceMesh

    post = workspace_scene["post"]
    moved = ConvexMesh(name="other", vertices=post.vertices, position=(1.0, 0.0, 0.0))
    bigger = ConvexMesh(name="post", vertices=2 * post.vertices)
    path = convex_obj(post, cache_dir)
    assert path.parent == cache_dir / "meshes" and path.name.startswith("hull-") and path.suffix == ".obj"
    assert convex_obj(moved, cache_dir) == path, "the placement is no part of the hull's file"
    assert convex_obj(bigger, cache_dir) != path
    mtime = path.stat().st_mtime_ns
    assert convex_obj(post, cache_dir) == path and path.stat().st_mtime_ns == mtime, "written once"
    mesh = ReadObjToTriangleSurfaceMesh(str(path))
    np.testing.assert_array_equal(np.array(mesh.vertices()), post.vertices)
    assert mesh.num_triangles() == len(post.faces)


def test_a_bad_scene_is_refused_with_a_typed_error(panda, cache_dir):
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    with pytest.raises(TypeError, match=r"scene: expected a models.scene.Scene \(or None for no obstacles\), "
                                        r"got \[Box"):
        PlantScenario(scene=[Box()])
    with pytest.raises(TypeError, match="scene: expected a models.scene.Scene, got 'shelf'"):
        plant, _ = AddMultibodyPlantSceneGraph(DiagramBuilder(), 0.0)
        add_scene(plant, "shelf")
    plant, _ = AddMultibodyPlantSceneGraph(DiagramBuilder(), 0.0)
    with pytest.raises(ParameterError, match=r"color: expected RGBA, four numbers in \[0, 1\], got \(1, 0, 0\)"):
        add_scene(plant, Scene((Box(),)), color=(1, 0, 0))
    plant.Finalize()
    with pytest.raises(ParameterError, match="add_scene: expected a plant not finalized yet"):
        add_scene(plant, Scene((Box(),)))
    empty = Scene(())
    assert PlantScenario(scene=empty).scene is empty and PlantScenario().scene is None


def test_framing_keeps_a_large_floor_from_shrinking_the_arm(panda):
    floor = Scene((Box(name="floor", size=(50.0, 50.0, 0.1), position=(0.0, 0.0, -0.05)),
                   Sphere(name="far", radius=0.1, position=(30.0, 0.0, 1.0)),
                   Sphere(name="near", radius=0.05, position=(0.4, 0.0, 0.5))))
    points = framing_points(floor, panda)
    span = points.max(axis=0) - points.min(axis=0)
    assert np.all(span[:2] < 2.5), f"the floor framed to {span} m: expected clipped to the arm's volume"
    near = np.asarray(floor["near"].position)
    assert np.any(np.all(np.isclose(points, near + 0.05), axis=1)), "a near obstacle is framed whole"
    assert not np.any(points[:, 0] > 20.0), "an obstacle beyond reach frames nothing"


def html_blobs(html: str) -> list[bytes]:
    """The decoded base64 blobs (Meshcat's msgpack scene commands) of a StaticHtml page."""
    out = []
    for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html):
        try:
            out.append(base64.b64decode(blob, validate=True))
        except ValueError:
            continue
    return out


def _in_view(p_WC, p_WT, points) -> np.ndarray:
    """[n, 2] each point's (across, up) offset from the view axis over its depth, in
    units of the half-field of view (|.| <= 1: inside Meshcat's 75 deg, 4:3 view)."""
    back = (p_WC - p_WT) / np.linalg.norm(p_WC - p_WT)
    right = np.cross(-back, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -back)
    d = np.asarray(points) - p_WC
    depth = d @ -back
    tan_v = np.tan(np.radians(75.0 / 2))
    return np.c_[(d @ right) / depth / (tan_v * 4 / 3), (d @ up) / depth / tan_v]


def test_a_closed_loop_with_a_scene_simulates_and_its_replay_draws_the_obstacles(panda, workspace_scene, tmp_path):
    from armstack.stack.pid import PID
    from armstack.systems.controllers import PIDController
    from armstack.systems.diagram import build_closed_loop, simulate
    from armstack.systems.replay import make_meshcat, swept_points

    scene = Scene(workspace_scene.obstacles + (Box(name="floor", size=(20.0, 20.0, 0.1), position=(0, 0, -0.06)),))
    meshcat = make_meshcat()
    pd = PIDController(PID.for_arm(panda, 0.01, kp=50.0, kd=5.0))
    x0 = np.r_[panda.reference_q, np.zeros(panda.nv)]
    loop = build_closed_loop(panda, pd, scenario=PlantScenario(scene=scene, time_step=1e-3), reference=x0,
                             meshcat=meshcat)
    assert set(loop.geometry.scene_ids) == set(scene.names)
    assert loop.geometry.robot_ids and loop.geometry.pairs
    html_path = tmp_path / "scene.html"
    trace = simulate(loop, x0=x0, duration=0.1, html=html_path)
    assert np.all(np.isfinite(trace.x)) and trace.clearance is not None
    blobs = html_blobs(html_path.read_text())
    for name in scene.names:
        path = f"/drake/visualizer/{name}".encode()
        assert any(b"set_object" in b[:24] and path in b for b in blobs), f"{name}: not drawn in the replay"
    # The camera (as frame_run set it) frames the arm at its first and last logged
    # posture, and the arm is no speck beside the 20 m floor.
    from armstack.systems.replay import camera_pose, scene_points

    qs = trace.x[:, :panda.nq]
    p_WC, p_WT = camera_pose(panda, qs, extra_points=np.vstack([scene_points(meshcat),
                                                                framing_points(scene, panda, qs)]))
    for k in (0, -1):
        offsets = _in_view(p_WC, p_WT, swept_points(panda, trace.x[[k], :panda.nq]))
        assert np.all(np.abs(offsets) <= 1.0), f"sample {k}: arm points out of view: {np.abs(offsets).max(axis=0)}"
        assert np.ptp(offsets[:, 1]) > 0.3, f"sample {k}: the arm spans {np.ptp(offsets[:, 1]):.2f} of the view height"


def test_robot_shapes_sit_on_their_links_where_the_controller_puts_them(panda, workspace_scene, cache_dir, rng):
    """At any posture each robot collision shape's pose in Drake is Pinocchio's
    X_WJ X_JS (the joint's pose, then the shape's placement in it), welded fingers
    and hand included; self-contact is filtered, robot-scene contact is not."""
    import pinocchio as pin
    from pydrake.geometry import Role

    from armstack.models.collision import CollisionModel

    model = CollisionModel(panda, workspace_scene)
    handles, diagram, context = _built(panda, cache_dir, scene=workspace_scene, collision=model)
    robot_ids = handles.geometry.robot_ids
    assert list(robot_ids) == [s.geometry for s in model.robot_shapes]
    plant_context = handles.plant.GetMyMutableContextFromRoot(context)
    data = panda.model.createData()
    lo, hi = np.asarray(panda.position_lower), np.asarray(panda.position_upper)
    for q in lo + (hi - lo) * rng.random((5, panda.nq)):
        handles.plant.SetPositions(plant_context, handles.model_instance, q)
        query = handles.plant.get_geometry_query_input_port().Eval(plant_context)
        pin.forwardKinematics(panda.model, data, q)
        for s in model.robot_shapes:
            X_WS = data.oMi[s.joint].homogeneous @ s.shape.transform
            np.testing.assert_allclose(query.GetPoseInWorld(robot_ids[s.geometry]).GetAsMatrix4(), X_WS,
                                       atol=1e-12, err_msg=f"{s.geometry} at q = {q.tolist()}")
    inspector = query.inspector()
    assert len(inspector.GetAllGeometryIds(Role.kProximity)) == len(robot_ids) + len(workspace_scene)
    # Only robot-scene pairs remain candidates for contact (and not the base link's, welded to the world).
    candidates = {frozenset((a, b)) for a, b in inspector.GetCollisionCandidates()}
    robot, scene = set(robot_ids.values()), set(handles.geometry.scene_ids.values())
    assert candidates and all(len(p & robot) == 1 and len(p & scene) == 1 for p in candidates)
    assert len(candidates) == sum(p.kind == "scene" for p in model.pairs)


def test_a_collision_model_must_be_the_plant_s_in_hull_mode(panda, workspace_scene, cache_dir):
    from armstack.models.collision import CollisionModel
    from armstack.stack.pid import PID
    from armstack.systems.controllers import PIDController
    from armstack.systems.diagram import build_closed_loop

    spheres = CollisionModel(panda, workspace_scene, approximation="spheres")
    with pytest.raises(ParameterError, match="collision: expected a CollisionModel of approximation 'hull'"):
        _built(panda, cache_dir, scene=workspace_scene, collision=spheres)
    other = CollisionModel(panda, Scene((Box(name="crate", position=(0.5, 0.0, 0.2)),)))
    with pytest.raises(ParameterError, match="the plant holds no geometry 'crate'"):
        _built(panda, cache_dir, scene=workspace_scene, collision=other)
    pd = PIDController(PID.for_arm(panda, 0.01, kp=5.0, kd=1.0))
    with pytest.raises(ParameterError, match="collision: a collision model is used with a scene"):
        build_closed_loop(panda, pd, reference=np.zeros(2 * panda.nq), collision=other)
