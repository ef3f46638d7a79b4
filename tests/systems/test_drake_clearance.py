"""Drake's clearance monitor against the controller's coal distances, and against
a run that really hits a box.

The acceptance test of "obstacles as the scene and the robot really are":
coal's and Drake's signed distances agree to 1e-6 m on every primitive pair
and to 1e-4 m on hull pairs over 200 seeded postures of a Panda in a scene of
boxes, spheres, cylinders, capsules and a convex mesh.
"""

import numpy as np
import pytest

from armstack.models.errors import ParameterError
from armstack.models.scene import Box, ConvexMesh, Scene, Sphere
from armstack.systems.clearance import MeasuredClearance, measure_clearance, signed_distances
from armstack.systems.plant import add_arm_plant
from armstack.systems.scenario import PlantScenario

pytestmark = pytest.mark.drake

POSTURES = 200
SEED = 20261213
PRIMITIVE_TOL = 1e-6  # m, both shapes primitives
HULL_TOL = 1e-4  # m, a convex hull on either side
# Drake's largest excess over coal at SEED, measured 1.45e-3 m (docs/clearance.md): pinned with room.
GJK_EXCESS = 3e-3


@pytest.fixture(scope="module")
def workspace(panda, workspace_scene, tmp_path_factory):
    """The Panda and the workspace scene: the controller's collision model, and a
    Drake plant holding the same geometry in a built diagram."""
    from pydrake.systems.framework import DiagramBuilder

    from armstack.models.collision import CollisionModel

    scene = workspace_scene
    model = CollisionModel(panda, scene)
    builder = DiagramBuilder()
    handles = add_arm_plant(builder, panda, scene=scene, collision=model,
                            cache_dir=tmp_path_factory.mktemp("clearance_cache"))
    diagram = builder.Build()
    return dict(scene=scene, model=model, handles=handles, diagram=diagram)


def _postures(arm, rng, n):
    lo, hi = np.asarray(arm.position_lower), np.asarray(arm.position_upper)
    return lo + (hi - lo) * rng.random((n, arm.nq))


@pytest.fixture(scope="module")
def compared(panda, workspace):
    """Drake's and coal's phi [POSTURES, P] over seeded postures, and which pairs
    involve a hull, a curved shape, and a sphere (Drake's closed forms)."""
    model, handles = workspace["model"], workspace["handles"]
    shapes = {s.geometry: s.shape for s in model.robot_shapes} | {o.name: o for o in workspace["scene"]}
    qs = _postures(panda, np.random.default_rng(SEED), POSTURES)
    context = workspace["diagram"].CreateDefaultContext()
    drake = signed_distances(handles.plant, handles.plant.GetMyMutableContextFromRoot(context),
                             handles.geometry.pairs, handles.model_instance, qs)
    coal = np.array([model.distances(q).phi for q in qs])
    kinds = [(type(shapes[p.a]), type(shapes[p.b])) for p in model.pairs]
    return dict(qs=qs, drake=drake, coal=coal, names=[p.name for p in model.pairs],
                hull=np.array([ConvexMesh in k for k in kinds]),
                # Drake computes sphere-{sphere, box, cylinder, capsule} in closed form, the rest
                # through FCL's GJK/EPA (geometry/proximity/distance_to_shape_callback.cc).
                closed_form=np.array([Sphere in k and ConvexMesh not in k for k in kinds]))


def _worst(compared, mask, tol, what):
    err = np.where(mask, np.abs(compared["drake"] - compared["coal"]), 0.0)
    k, j = np.unravel_index(int(np.argmax(err)), err.shape)
    assert err[k, j] <= tol, (f"{what} pair {compared['names'][j]!r} at posture {k} (q = "
                              f"{np.round(compared['qs'][k], 4).tolist()}): Drake {compared['drake'][k, j]!r} m, "
                              f"coal {compared['coal'][k, j]!r} m, |diff| {err[k, j]:.3g} > {tol:g}")


def test_the_comparison_covers_primitive_and_hull_pairs_of_both_kinds(workspace, compared):
    pairs = workspace["handles"].geometry.pairs
    assert [p[0] for p in pairs] == compared["names"] == [p.name for p in workspace["model"].pairs]
    assert {p[1] for p in pairs} == {"scene", "self"}
    assert compared["hull"].any() and (~compared["hull"]).any() and compared["closed_form"].any()
    assert compared["drake"].shape == compared["coal"].shape == (POSTURES, len(pairs))
    coal = compared["coal"]
    assert np.all(np.isfinite(coal)) and np.all(coal > -1.0), "coal failed on a pair (phi not a plausible depth)"
    assert (coal < 0).any() and (coal > 0).any(), "expected both penetrating and separated pairs among the postures"


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "Drake 1.51 measures every pair without a sphere (and sphere-convex) through FCL's libccd GJK, which stops "
    "early on separated pairs: it overestimates phi by up to ~1e-2 m where coal matches an exact polytope "
    "distance to 1e-15 (docs/clearance.md); the issue's tolerances hold where Drake is exact"))
def test_acceptance_coal_and_drake_agree_on_every_pair(compared):
    """The issue's acceptance test as stated: 1e-6 m on every primitive pair, 1e-4 m on hull pairs."""
    _worst(compared, ~compared["hull"], PRIMITIVE_TOL, "primitive")
    _worst(compared, compared["hull"], HULL_TOL, "hull")


def test_coal_and_drake_agree_where_drake_is_exact(compared):
    """Drake's closed forms (a sphere against a box, cylinder, capsule or sphere) to
    1e-6 m, and every penetrating pair (both sides' EPA) to 1e-6 m primitive, 1e-4 m hull."""
    _worst(compared, compared["closed_form"], PRIMITIVE_TOL, "closed-form")
    inside = compared["coal"] < 0
    _worst(compared, inside & ~compared["hull"], PRIMITIVE_TOL, "penetrating primitive")
    _worst(compared, inside & compared["hull"], HULL_TOL, "penetrating hull")


def test_drake_only_overestimates_a_separated_pair_and_by_a_bounded_amount(compared):
    """Where Drake's GJK stops early it stops above the true distance (GJK's iterates
    are distances of points of the two shapes): Drake's clearance is never smaller
    than coal's, and its excess is pinned (measured: 1.5e-3 m at this seed)."""
    apart = compared["coal"] > 0
    excess = np.where(apart, compared["drake"] - compared["coal"], 0.0)
    assert excess.min() >= -PRIMITIVE_TOL, f"Drake below coal by {-excess.min():.3g} m on a separated pair"
    assert excess.max() <= GJK_EXCESS, f"Drake above coal by {excess.max():.3g} m (pinned at {GJK_EXCESS:g} m)"


def test_the_clearance_record_reports_the_worst_pair_of_each_kind():
    clearance = MeasuredClearance(t=np.array([0.0, 0.1, 0.2]), names=("a~b", "a~shelf", "c~shelf"),
                          kinds=("self", "scene", "scene"),
                          phi=np.array([[0.3, 0.2, 0.5], [0.1, -0.01, 0.4], [0.2, 0.05, 0.02]]))
    np.testing.assert_array_equal(clearance.min_scene, [0.2, -0.01, 0.02])
    np.testing.assert_array_equal(clearance.min_self, [0.3, 0.1, 0.2])
    summary = clearance.summary()
    assert summary["scene"] == {"min_m": -0.01, "pair": "a~shelf", "t_s": 0.1, "pairs": 2}
    assert summary["self"] == {"min_m": 0.1, "pair": "a~b", "t_s": 0.1, "pairs": 1}
    assert summary["samples"] == 3
    none = MeasuredClearance(t=np.zeros(1), names=("a~b",), kinds=("self",), phi=np.ones((1, 1)))
    assert none.summary()["scene"] == {"min_m": None, "pair": None, "t_s": None, "pairs": 0}
    with pytest.raises(ParameterError, match="clearance kind: expected one of 'scene', 'self', got 'world'"):
        clearance.of_kind("world")


def _press_into_box(panda, *, box_x, stride=1, duration=1.0):
    """A Panda run whose PD set-point lies beyond a box in front of its hand."""
    from armstack.stack.pid import PID
    from armstack.systems.controllers import PIDController
    from armstack.systems.diagram import build_closed_loop, simulate

    q_start = np.array(panda.reference_q, dtype=float)
    p_hand = panda.frame_position(q_start)
    box = Box(name="block", size=(0.1, 0.6, 0.6), position=(p_hand[0] + box_x, p_hand[1], p_hand[2]))
    q_goal = q_start.copy()
    q_goal[1] += 0.6  # the shoulder pitches forward: the hand sweeps through the box
    pd = PIDController(PID.for_arm(panda, 0.01, kp=200.0, kd=20.0))
    loop = build_closed_loop(panda, pd, scenario=PlantScenario(scene=Scene((box,)), time_step=1e-3),
                             reference=np.r_[q_goal, np.zeros(panda.nv)], log_period=0.01)
    trace = simulate(loop, x0=np.r_[q_start, np.zeros(panda.nv)], duration=duration, clearance_stride=stride)
    return loop, trace


def test_a_run_driven_into_a_box_has_a_negative_drake_clearance(panda):
    loop, trace = _press_into_box(panda, box_x=0.15)
    clearance = trace.clearance
    assert clearance is not None and len(clearance.t) == len(trace.t)
    assert clearance.min_scene[0] > 0.0, f"expected the hand clear of the box at the start, got {clearance.min_scene[0]}"
    summary = clearance.summary()
    assert summary["scene"]["min_m"] < 0.0, f"expected contact with the box, got {summary}"
    assert summary["scene"]["pair"].endswith("block") or "block" in summary["scene"]["pair"]
    # The box stops the arm: it stays in contact, short of its set-point, rather than passing through.
    q_goal_error = np.abs(trace.x[-1, :panda.nq] - trace.x_ref[-1, :panda.nq]).max()
    assert q_goal_error > 0.05, f"the arm reached its set-point through the box (error {q_goal_error:.3g} rad)"
    assert clearance.min_scene[-1] > -0.01, f"the hand sank {-clearance.min_scene[-1]:.3g} m into the box"
    strided = measure_clearance(loop, trace, stride=7)
    assert strided.stride == 7 and strided.t[-1] == trace.t[-1]
    np.testing.assert_array_equal(strided.phi, clearance.phi[np.unique(np.r_[np.arange(0, len(trace.t), 7),
                                                                               len(trace.t) - 1])])
    with pytest.raises(ParameterError, match="clearance stride: expected an integer >= 1"):
        measure_clearance(loop, trace, stride=0)


def _world_vertices(panda, shape, joint, q):
    """[n, 3] world vertices (m) of a box or hull posed in its joint's frame (joint 0: the world)."""
    import pinocchio as pin

    if isinstance(shape, Box):
        local = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * np.asarray(shape.size) / 2
    else:
        local = shape.vertices
    data = panda.model.createData()
    pin.forwardKinematics(panda.model, data, q)
    X = data.oMi[joint].homogeneous @ shape.transform
    return local @ X[:3, :3].T + X[:3, 3]


def test_an_exact_polytope_distance_sides_with_coal(panda, workspace, compared):
    """Where Drake and coal disagree most on separated polytope pairs (boxes and hulls),
    an exact vertex-face / edge-edge distance agrees with coal to 1e-9 m: the
    difference is Drake's (FCL's GJK stopping early), not a convention or a placement."""
    from polytope_distance import signed_distance

    model, scene = workspace["model"], workspace["scene"]
    robot = {s.geometry: s for s in model.robot_shapes}

    def vertices(name, q):
        if name in robot:
            return _world_vertices(panda, robot[name].shape, robot[name].joint, q)
        return _world_vertices(panda, scene[name], 0, q)

    polytope = np.array([all(isinstance(robot[n].shape if n in robot else scene[n], (Box, ConvexMesh))
                             for n in (p.a, p.b)) for p in model.pairs])
    excess = np.where(polytope & (compared["coal"] > 0), compared["drake"] - compared["coal"], 0.0)
    worst = np.argsort(excess, axis=None)[::-1][:5]
    for k, j in zip(*np.unravel_index(worst, excess.shape)):
        pair, q = model.pairs[j], compared["qs"][k]
        exact = signed_distance(vertices(pair.a, q), vertices(pair.b, q))
        drake, coal = compared["drake"][k, j], compared["coal"][k, j]
        assert abs(coal - exact) <= 1e-9, f"{pair.name} at posture {k}: coal {coal!r}, exact {exact!r}"
        assert drake - exact > PRIMITIVE_TOL, f"{pair.name} at posture {k}: Drake {drake!r}, exact {exact!r}"
