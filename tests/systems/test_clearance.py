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
from armstack.models.scene import Box, ConvexMesh, Scene
from armstack.systems.clearance import Clearance, measure_clearance, signed_distances
from armstack.systems.plant import add_arm_plant
from armstack.systems.scenario import PlantScenario

pytestmark = pytest.mark.drake

POSTURES = 200
PRIMITIVE_TOL = 1e-6  # m, both shapes primitives
HULL_TOL = 1e-4  # m, a convex hull on either side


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


def test_drake_and_coal_signed_distances_agree_on_every_pair(panda, workspace, rng):
    model, handles = workspace["model"], workspace["handles"]
    pairs = handles.geometry.pairs
    assert [p[0] for p in pairs] == [p.name for p in model.pairs]
    kinds = {p[1] for p in pairs}
    assert kinds == {"scene", "self"}, kinds
    hull = {s.geometry for s in model.robot_shapes if isinstance(s.shape, ConvexMesh)}
    hull |= {o.name for o in workspace["scene"] if isinstance(o, ConvexMesh)}
    is_hull = np.array([p.a in hull or p.b in hull for p in model.pairs])
    assert is_hull.any() and (~is_hull).any(), "expected primitive pairs and hull pairs both"
    qs = _postures(panda, rng, POSTURES)
    context = workspace["diagram"].CreateDefaultContext()
    drake = signed_distances(handles.plant, handles.plant.GetMyMutableContextFromRoot(context), pairs,
                             handles.model_instance, qs)
    coal = np.array([model.distances(q).phi for q in qs])
    assert drake.shape == coal.shape == (POSTURES, len(pairs))
    err = np.abs(drake - coal)
    for mask, tol, what in ((~is_hull, PRIMITIVE_TOL, "primitive"), (is_hull, HULL_TOL, "hull")):
        sub = np.where(mask, err, 0.0)
        k, j = np.unravel_index(int(np.argmax(sub)), sub.shape)
        assert sub[k, j] <= tol, (f"{what} pair {pairs[j][0]!r} at posture {k} (q = {np.round(qs[k], 4).tolist()}): "
                                  f"Drake {drake[k, j]!r} m, coal {coal[k, j]!r} m, |diff| {sub[k, j]:.3g} > {tol:g}")
    assert (coal < 0).any() and (coal > 0).any(), "expected both penetrating and separated pairs among the postures"


def test_the_clearance_record_reports_the_worst_pair_of_each_kind():
    clearance = Clearance(t=np.array([0.0, 0.1, 0.2]), names=("a~b", "a~shelf", "c~shelf"),
                          kinds=("self", "scene", "scene"),
                          phi=np.array([[0.3, 0.2, 0.5], [0.1, -0.01, 0.4], [0.2, 0.05, 0.02]]))
    np.testing.assert_array_equal(clearance.min_scene, [0.2, -0.01, 0.02])
    np.testing.assert_array_equal(clearance.min_self, [0.3, 0.1, 0.2])
    summary = clearance.summary()
    assert summary["scene"] == {"min_m": -0.01, "pair": "a~shelf", "t_s": 0.1, "pairs": 2}
    assert summary["self"] == {"min_m": 0.1, "pair": "a~b", "t_s": 0.1, "pairs": 1}
    assert summary["samples"] == 3
    none = Clearance(t=np.zeros(1), names=("a~b",), kinds=("self",), phi=np.ones((1, 1)))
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
