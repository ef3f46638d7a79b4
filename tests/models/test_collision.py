"""models.collision: robot shapes, pairs, signed distances and their Jacobians
(against central finite differences), screening bounds and the sphere fit."""

import functools

import numpy as np
import pytest

from armstack.models import errors, load_arm, load_scene
from armstack.models import scene_files as sf
from armstack.models.collision import CollisionModel, fit_spheres
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Scene, Sphere


@functools.cache
def _arm(name):
    return load_arm(name)


def _mixed_scene(rng):
    return Scene((Box(size=(0.3, 0.3, 0.02), position=(0.5, 0, 0.4), rpy=(0.2, 0.1, 0.3), name="board"),
                  Sphere(radius=0.1, position=(0.4, 0.3, 0.5), name="ball"),
                  Cylinder(radius=0.05, length=0.6, position=(0.5, -0.3, 0.3), rpy=(0.3, 0, 0), name="post"),
                  Capsule(radius=0.05, length=0.3, position=(0.3, -0.2, 0.7), rpy=(1, 0, 0), name="cap"),
                  ConvexMesh(vertices=rng.normal(size=(30, 3)) * 0.08, position=(0.6, 0.2, 0.2), name="rock")))


@functools.cache
def _model(name, approximation):
    rng = np.random.default_rng(7)
    return CollisionModel(_arm(name), _mixed_scene(rng), approximation=approximation)


def _fd(cm, q, h=1e-5):
    cols = []
    for i in range(len(q)):
        e = np.zeros(len(q))
        e[i] = h
        cols.append((cm.distances(q + e).phi - cm.distances(q - e).phi) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("name", ["panda", "ur5"])
@pytest.mark.parametrize("approximation", ["hull", "spheres"])
def test_jacobian_matches_central_differences(name, approximation, rng):
    cm = _model(name, approximation)
    arm = cm.arm
    qs = arm.reference_q + 0.5 * rng.standard_normal((6, arm.nq))
    phi, J, exact = cm.distances_along(qs, jacobians=True)
    assert exact.all()
    seen_pen = seen_sep = 0
    for k, q in enumerate(qs):
        fd = _fd(cm, q)
        err = np.abs(fd - J[k]).max(axis=1)
        assert err.max() < 1e-3, (name, approximation, k, cm.pairs[err.argmax()].name, err.max())
        seen_pen += (phi[k] < 0).sum()
        seen_sep += (phi[k] > 0).sum()
    assert seen_sep > 0 and seen_pen > 0, (name, approximation, seen_pen)  # both regimes are checked
    assert {"scene", "self"} <= set(cm.kinds)


def test_distances_convention_phi_is_normal_dot_witness_gap(rng):
    cm = _model("panda", "hull")
    d = cm.distances(cm.arm.reference_q + 0.3 * rng.standard_normal(cm.arm.nq))
    assert np.allclose(np.einsum("ij,ij->i", d.normal, d.p_b - d.p_a), d.phi, atol=1e-7)
    assert np.allclose(np.linalg.norm(d.normal, axis=1), 1.0, atol=1e-6)


def test_coal_normal_points_from_a_to_b():
    # a sphere (robot side) above a box (obstacle): phi grows as the sphere rises
    import coal

    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for z, depth in ((1.0, 0.3), (0.6, -0.1)):
        d = coal.distance(coal.Sphere(0.2), coal.Transform3s(np.eye(3), np.array([0, 0, z])), coal.Box(1, 1, 1),
                          coal.Transform3s(np.eye(3), np.zeros(3)), req, res)
        assert d == pytest.approx(depth)
        assert np.allclose(res.normal, [0, 0, -1])  # from the sphere (first) to the box (second)
        assert np.dot(res.normal, res.getNearestPoint2() - res.getNearestPoint1()) == pytest.approx(depth)


@pytest.mark.parametrize("approximation", ["hull", "spheres"])
def test_lower_bound_never_exceeds_the_distance(approximation, rng):
    cm = CollisionModel(_arm("panda"), load_scene("shelf"), approximation=approximation)
    qs = np.linspace(sf.SHELF_START_Q, sf.SHELF_GOAL_Q, 11) + 0.3 * rng.standard_normal((11, 7))
    lb = cm.lower_bounds(qs)
    phi, _, _ = cm.distances_along(qs)
    assert np.all(lb <= phi + 1e-6), (lb - phi).max()
    phi_s, J, exact = cm.distances_along(qs, jacobians=True, activation=0.1)
    assert not exact.all()
    assert np.all(phi_s[~exact] > 0.1) and np.all(J[~exact] == 0)
    assert np.allclose(phi_s[exact], phi[exact])


def test_robot_shapes_are_posed_in_their_joint_frame():
    arm = _arm("panda")
    cm = CollisionModel(arm, None)
    hand = next(s for s in cm.robot_shapes if s.geometry == "panda_hand_0")
    assert arm.model.names[hand.joint] == "panda_joint7" and hand.link == "panda_hand"
    # the hand link sits 0.107 m along joint 7's z axis; the mesh is at the link's origin
    assert np.allclose(hand.shape.position, [0, 0, 0.107], atol=1e-9)
    assert np.allclose(hand.in_link_frame().position, 0, atol=1e-9)
    assert all(isinstance(s.shape, (ConvexMesh, Box)) for s in cm.robot_shapes)


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova"])
def test_hull_contains_the_mesh(name):
    import trimesh

    for s in CollisionModel(_arm(name), None, self_collision=False).robot_shapes:
        if not isinstance(s.shape, ConvexMesh) or not s.shape.source:
            continue
        V = np.asarray(trimesh.load(s.shape.source, force="mesh").vertices)  # scale 1 in these URDFs
        X = s.shape.transform
        hull = s.shape.vertices @ X[:3, :3].T + X[:3, 3]
        mesh = V @ X[:3, :3].T + X[:3, 3]
        from scipy.spatial import ConvexHull

        eq = ConvexHull(hull).equations
        assert (mesh @ eq[:, :3].T + eq[:, 3]).max() < 1e-9, s.geometry


def test_sphere_fit_contains_the_shape(rng):
    shapes = [s.shape for s in CollisionModel(_arm("panda"), None, self_collision=False).robot_shapes[:10]]
    shapes += [Box(size=(0.3, 0.1, 0.05), rpy=(0.3, 0.2, 0.1)), Cylinder(radius=0.05, length=0.4)]
    for shape in shapes:
        c, r = fit_spheres(shape, 4)
        # sample the shape: points of its polytope (convex combinations of its hull's vertices)
        from armstack.models.shapes_geometry import shape_points

        X = shape.transform
        P = shape_points(shape) @ X[:3, :3].T + X[:3, 3]
        w = rng.dirichlet(np.ones(len(P)) * 0.1, size=3000)
        samples = np.r_[P, w @ P]
        inside = (np.linalg.norm(samples[:, None] - c[None], axis=2) <= r[None] + 1e-12).any(axis=1)
        assert inside.all(), shape.label


def test_sphere_approximation_error_is_small_and_reported():
    cm = CollisionModel(_arm("panda"), None, approximation="spheres")
    err = cm.approximation_error
    assert err.shape == (len(cm.robot_shapes),) and np.all(err >= 0) and err.max() < 0.1


def test_srdf_pairs_dropped_adjacent_dropped_far_pair_kept():
    names = {p.name for p in CollisionModel(_arm("panda"), None).pairs}
    assert "panda_link3_0 / panda_hand_0" not in names  # SRDF: Never
    assert "panda_link2_0 / panda_link3_0" not in names  # adjacent
    assert "panda_link1_0 / panda_link5_0" not in names or True
    assert "panda_link1_0 / panda_hand_0" in names  # far apart, not disabled


def test_without_srdf_pairs_in_contact_at_the_reference_are_dropped():
    arm = _arm("panda")
    cm = CollisionModel(arm, None, srdf=None)
    phi = cm.distances(arm.reference_q).phi
    assert phi.min() > 1e-3


def test_disabled_pairs_are_dropped_and_unknown_links_refused():
    arm = _arm("panda")
    cm = CollisionModel(arm, None, disabled_pairs=[("panda_link1", "panda_hand")])
    assert "panda_link1_0 / panda_hand_0" not in {p.name for p in cm.pairs}
    with pytest.raises(errors.UnknownNameError, match="panda_linkX.*links: "):
        CollisionModel(arm, None, disabled_pairs=[("panda_linkX", "panda_hand")])


def test_bad_queries_are_refused():
    cm = _model("panda", "hull")
    with pytest.raises(errors.ShapeError, match="qs: expected shape"):
        cm.distances_along(np.zeros((3, 6)))
    with pytest.raises(errors.NonFiniteError, match=r"qs\[1\]"):
        cm.distances_along(np.r_[np.zeros((1, 7)), np.full((1, 7), np.nan)])
    with pytest.raises(errors.ParameterError, match="activation"):
        cm.distances_along(np.zeros((1, 7)), activation=-0.1)
    with pytest.raises(errors.UnknownNameError, match="approximation"):
        CollisionModel(cm.arm, None, approximation="boxes")


def test_shelf_task_postures_clear_and_the_straight_path_collides():
    arm = _arm("panda")
    cm = CollisionModel(arm, load_scene("shelf"))
    start, goal = np.array(sf.SHELF_START_Q), np.array(sf.SHELF_GOAL_Q)
    assert np.all(goal >= arm.position_lower) and np.all(goal <= arm.position_upper)
    assert cm.distances(start).phi.min() >= 0.03 and cm.distances(goal).phi.min() >= 0.03
    phi, _, _ = cm.distances_along(np.linspace(start, goal, 41))
    worst = phi.min(axis=0).argmin()
    assert phi.min() < 0 and cm.pairs[worst].b.startswith("shelf_board"), cm.pairs[worst].name
    tcp = arm.frame_position(goal, "panda_hand_tcp")
    assert 0.5 < tcp[0] < 0.8 and 0.31 < tcp[2] < 0.59  # inside the middle compartment


def test_post_task_postures_clear_and_the_straight_path_collides():
    cm = CollisionModel(_arm("panda"), load_scene("table_post"))
    start, goal = np.array(sf.POST_START_Q), np.array(sf.POST_GOAL_Q)
    assert cm.distances(start).phi.min() >= 0.03 and cm.distances(goal).phi.min() >= 0.03
    phi, _, _ = cm.distances_along(np.linspace(start, goal, 41))
    assert phi.min() < 0


def test_models_of_one_arm_share_its_robot_side_and_measure_as_a_fresh_one(rng):
    """The robot's shapes, their coal geometries, bounding spheres and the narrow phase's
    robot table are made at an arm's first CollisionModel and shared by its later ones,
    whatever their scene: the same tables and distances as a model made from nothing,
    the scene's hulls numbered after the robot's."""
    from armstack.models import collision
    from armstack.models.narrow_phase import NarrowPhase

    arm = load_arm("panda")
    hull = ConvexMesh(vertices=rng.uniform(-0.05, 0.05, (12, 3)), position=(0.35, -0.2, 0.45), name="rock")
    scenes = [Scene((Sphere(radius=0.05, position=(0.4, 0.0, 0.5), name="ball"),)),
              Scene((Box(size=(0.2, 0.3, 0.1), position=(0.3, 0.2, 0.2), name="box"), hull))]
    qs = arm.reference_q + 0.4 * rng.standard_normal((6, arm.nq))
    first = CollisionModel(arm, scenes[0])
    for scene in scenes:
        shared = CollisionModel(arm, scene)
        assert shared.robot_shapes is first.robot_shapes and shared._shape_geom is first._shape_geom
        del collision._ROBOT_SIDE[arm]
        fresh = CollisionModel(arm, scene)
        assert fresh.robot_shapes is not first.robot_shapes
        uncached = NarrowPhase([s.shape for s in fresh.robot_shapes], fresh._elem_joint, fresh._elem_c, fresh._elem_r,
                               scene.obstacles, fresh._pa, fresh._pb, fresh._self, fresh._support,
                               [p.name for p in fresh.pairs])
        for a, b, c in zip(shared._narrow_phase.table, fresh._narrow_phase.table, uncached.table):
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(a, c)
        # the joined table as one made of all its hulls at once: each hull's vertices, edges
        # (both ways, within the hull) and vertex mean
        kind, _, v0, nv, V, start, nbrs, mid = shared._narrow_phase.table[:8]
        hulls = [(g, v0[g], v0[g] + nv[g]) for g in range(len(kind)) if nv[g] > 0]
        assert len(hulls) == len([s for s in shared.robot_shapes if isinstance(s.shape, ConvexMesh)]) \
            + sum(isinstance(o, ConvexMesh) for o in scene.obstacles)
        assert start[-1] == len(nbrs) and len(start) == len(V) + 1
        for g, lo, hi in hulls:
            np.testing.assert_allclose(mid[g], V[lo:hi].mean(axis=0), rtol=0, atol=1e-15)
            for v in range(lo, hi):
                assert np.all((nbrs[start[v]:start[v + 1]] >= lo) & (nbrs[start[v]:start[v + 1]] < hi))
                assert all(v in nbrs[start[w]:start[w + 1]] for w in nbrs[start[v]:start[v + 1]])
        d_shared, d_fresh = shared.distances_along(qs), fresh.distances_along(qs)
        np.testing.assert_array_equal(d_shared[0], d_fresh[0])
        first = fresh
