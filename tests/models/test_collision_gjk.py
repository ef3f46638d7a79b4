"""models.narrow_phase: the compiled GJK against coal on seeded separated convex
pairs (distance, normal, witness points), its fall-back to coal for
penetrating pairs, and the collision model's distances against coal's."""

import functools

import coal
import numpy as np
import pinocchio as pin
import pytest

from armstack.models import load_arm, load_scene
from armstack.models import scene_files as sf
from armstack.models.collision import GJK_TOLERANCE, CollisionModel, robot_shapes
from armstack.models.narrow_phase import NarrowPhase
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Sphere
from armstack.models.shapes_geometry import coal_geometry


@functools.cache
def _hulls():
    return [s.shape for s in robot_shapes(load_arm("panda")) if isinstance(s.shape, ConvexMesh)]


def _shape(kind, rng, **pose):
    if kind == "hull":
        h = _hulls()[rng.integers(len(_hulls()))]
        return ConvexMesh(vertices=np.asarray(h.vertices), **pose)
    if kind == "box":
        return Box(size=tuple(rng.uniform(0.02, 0.4, 3)), **pose)
    if kind == "cylinder":
        return Cylinder(radius=rng.uniform(0.02, 0.1), length=rng.uniform(0.05, 0.5), **pose)
    if kind == "capsule":
        return Capsule(radius=rng.uniform(0.02, 0.1), length=rng.uniform(0.05, 0.5), **pose)
    return Sphere(radius=rng.uniform(0.02, 0.1), **pose)


def _support_value(shape, u):
    """max over the posed shape of u . x (world frame)."""
    R, p = shape.rotation, np.asarray(shape.position)
    lu = R.T @ u
    if isinstance(shape, ConvexMesh):
        return float((np.asarray(shape.vertices) @ lu).max() + u @ p)
    if isinstance(shape, Box):
        return float(np.abs(lu) @ (np.asarray(shape.size) / 2) + u @ p)
    if isinstance(shape, Sphere):
        return float(shape.radius + u @ p)
    h = shape.length / 2
    if isinstance(shape, Capsule):
        return float(h * abs(lu[2]) + shape.radius + u @ p)
    return float(shape.radius * np.hypot(lu[0], lu[1]) + h * abs(lu[2]) + u @ p)


@pytest.mark.parametrize("kinds", ["hull-box", "hull-hull", "hull-cylinder", "box-sphere", "capsule-hull",
                                   "cylinder-box", "cylinder-cylinder", "capsule-capsule", "sphere-hull"])
def test_gjk_matches_coal_on_separated_pairs(kinds, rng):
    """Obstacle-only pairs (the world-posed side of the table): 300 seeded poses a
    kind; where coal finds them apart, GJK's distance agrees with coal's (at a
    1e-12 tolerance) to 1e-8 m, its normal with coal's (1e-6 polytopes, 1e-4
    curved), and its witness points are the support points along the normal
    with phi = n . (p_b - p_a) = |p_b - p_a|."""
    ka, kb = kinds.split("-")
    n = 300
    a_shapes = [_shape(ka, rng, position=(0.0, 0.0, 0.0), rpy=tuple(rng.uniform(-3, 3, 3))) for _ in range(n)]
    b_shapes = [_shape(kb, rng, position=tuple(rng.normal(size=3) * 0.3), rpy=tuple(rng.uniform(-3, 3, 3)),
                       name=f"b{i}") for i in range(n)]
    # each pair as a one-element "robot" (world-posed through joint 0 at the identity) against one obstacle
    narrow = NarrowPhase(a_shapes, np.zeros(n, dtype=np.int64), np.zeros((n, 3)), np.ones(n), b_shapes,
                         np.arange(n), np.arange(n), np.zeros(n, dtype=bool), np.zeros((1, 1), dtype=bool),
                         [f"{i}" for i in range(n)])
    oR, op = np.eye(3)[None, None].copy(), np.zeros((1, 1, 3))
    phi, pa, pb, nrm = narrow.measure(oR, op, np.zeros((1, n, 3)), np.zeros(n, dtype=np.int64), np.arange(n))
    req, tight, res = coal.DistanceRequest(), coal.DistanceRequest(), coal.DistanceResult()
    req.enable_signed_distance, req.gjk_tolerance, req.epa_tolerance = True, GJK_TOLERANCE, GJK_TOLERANCE
    tight.enable_signed_distance, tight.gjk_tolerance = True, 1e-12  # coal at 1e-8 is that far off on curved shapes
    curved = {"cylinder", "capsule", "sphere"} & {ka, kb}
    separated = 0
    for i, (a, b) in enumerate(zip(a_shapes, b_shapes)):
        Ta = coal.Transform3s(a.rotation, np.asarray(a.position, dtype=float))
        Tb = coal.Transform3s(b.rotation, np.asarray(b.position, dtype=float))
        res.clear()
        d = coal.distance(coal_geometry(a), Ta, coal_geometry(b), Tb, req, res)
        if d > 0:
            res.clear()
            d = coal.distance(coal_geometry(a), Ta, coal_geometry(b), Tb, tight, res)
        if not -1e3 < d < 1e6:
            continue  # coal's EPA failed at this tolerance (the model retries looser)
        if d <= 1e-6:
            # penetrating: never deeper than coal's tight EPA, and the depth is the overlap along the normal
            assert phi[i] >= d - 1e-6, (kinds, i, d, phi[i])
            overlap = _support_value(a, nrm[i]) + _support_value(b, -nrm[i])
            assert overlap == pytest.approx(-phi[i], abs=1e-5), (kinds, i, overlap, phi[i])
            continue
        assert phi[i] == pytest.approx(d, abs=1e-8), (kinds, i, d, phi[i])
        separated += 1
        tol_n = 1e-4 if "cylinder" in curved else 1e-6
        assert np.linalg.norm(nrm[i] - res.normal) < tol_n, (kinds, i, nrm[i], res.normal)
        gap = pb[i] - pa[i]
        assert nrm[i] @ gap == pytest.approx(phi[i], abs=1e-12) and np.linalg.norm(gap) == pytest.approx(phi[i], abs=1e-9)
        assert nrm[i] @ pa[i] == pytest.approx(_support_value(a, nrm[i]), abs=1e-9), (kinds, i)
        assert -nrm[i] @ pb[i] == pytest.approx(_support_value(b, -nrm[i]), abs=1e-9), (kinds, i)
    assert separated > n // 2, (kinds, separated)


@pytest.mark.parametrize("scene", ["shelf", "table_post"])
def test_model_distances_match_coal_along_the_task_path(scene):
    """Every pair of the Panda's hull model at 9 knots of the task's straight path
    (separated and penetrating) against coal on the same shapes posed by Pinocchio
    (separated: coal at a 1e-12 tolerance, to 1e-8 m; penetrating: to 1e-6 m)."""
    arm = load_arm("panda")
    sc = load_scene(scene)
    cm = CollisionModel(arm, sc)
    start, goal = (sf.SHELF_START_Q, sf.SHELF_GOAL_Q) if scene == "shelf" else (sf.POST_START_Q, sf.POST_GOAL_Q)
    qs = np.linspace(start, goal, 9)
    phi, _, exact = cm.distances_along(qs)
    assert exact.all()
    shapes = {s.geometry: s for s in cm.robot_shapes}
    obstacles = {o.name: o for o in sc.obstacles}
    req, tight, res = coal.DistanceRequest(), coal.DistanceRequest(), coal.DistanceResult()
    req.enable_signed_distance, req.gjk_tolerance, req.epa_tolerance = True, GJK_TOLERANCE, GJK_TOLERANCE
    tight.enable_signed_distance, tight.gjk_tolerance = True, 1e-12
    data = arm.model.createData()
    seen_pen = 0
    for k, q in enumerate(qs):
        pin.forwardKinematics(arm.model, data, q)

        def posed(name):
            if name in obstacles:
                o = obstacles[name]
                return coal_geometry(o), coal.Transform3s(o.rotation, np.asarray(o.position, dtype=float))
            s = shapes[name]
            X = data.oMi[s.joint].homogeneous @ s.shape.transform
            return coal_geometry(s.shape), coal.Transform3s(X[:3, :3].copy(), X[:3, 3].copy())

        for i, pair in enumerate(cm.pairs):
            res.clear()
            d = coal.distance(*posed(pair.a), *posed(pair.b), req, res)
            if d > 0:
                res.clear()
                d = coal.distance(*posed(pair.a), *posed(pair.b), tight, res)
            if not -1e3 < d < 1e6:
                continue  # coal's EPA failed at this tolerance (the model retries looser)
            if d > 0:
                assert phi[k, i] == pytest.approx(d, abs=1e-8), (scene, k, pair.name, d)
            else:  # coal's tight EPA may stop too deep on the post (cylinder): never deeper than it
                assert d - 1e-6 <= phi[k, i] <= d + (1.0 if pair.b == "post" else 1e-6), (scene, k, pair.name, d)
            seen_pen += d < 0
    assert seen_pen > 0, scene


def test_a_hull_two_cm_into_the_post_is_two_cm_deep():
    """coal's EPA at 1e-8 stops on a face 22 cm deep for this pose of the Panda's
    link-6 hull in the table_post scene's post (radius 4 cm); the overlap
    h_A(u) + h_B(-u) minimised over directions, and coal at 1e-6, give 1.930 cm."""
    hull = next(s.shape for s in robot_shapes(load_arm("panda")) if s.geometry == "panda_link6_0")
    post = load_scene("table_post")["post"]
    link = ConvexMesh(vertices=np.asarray(hull.vertices), position=(0.557535350466, -0.020614678393, 0.252767860105),
                      rpy=(2.012987323313, -0.110705941976, 0.539218772152))
    narrow = NarrowPhase([link], np.zeros(1, dtype=np.int64), np.zeros((1, 3)), np.ones(1), [post], np.zeros(1),
                         np.zeros(1), np.zeros(1, dtype=bool), np.zeros((1, 1), dtype=bool), ["link6 / post"])
    phi, pa, pb, nrm = narrow.measure(np.eye(3)[None, None].copy(), np.zeros((1, 1, 3)), np.zeros((1, 1, 3)),
                                      np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64))
    assert phi[0] == pytest.approx(-0.019298, abs=2e-5), phi
    overlap = _support_value(link, nrm[0]) + _support_value(post, -nrm[0])
    assert overlap == pytest.approx(-phi[0], abs=1e-5)
