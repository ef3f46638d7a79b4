"""armstack's plant and blocks compose like Drake's own: several arms in one
diagram, blocks around a MultibodyPlant the user built, and a clash of names
or a block reused in a second diagram as a typed error, never ``SystemExit``."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from armstack.models.errors import ParameterError, ShapeError
from armstack.stack.lqr import Stabiliser
from armstack.stack.pid import PID, gains_for_bandwidth
from armstack.systems.builder import build_diagram
from armstack.systems.controllers import LQRController, PIDController
from armstack.systems.diagram import build_closed_loop
from armstack.systems.plant import add_arm_model, add_arm_plant, check_arm_dofs
from armstack.systems.urdf_for_drake import drake_urdf

pytestmark = pytest.mark.drake


def _pd(arm, q_goal, name):
    kp, _, kd = gains_for_bandwidth(arm, q_goal, omega=20.0)
    return PIDController(PID.for_arm(arm, 0.002, kp=kp, kd=kd), name=name)


def _goal(arm, offset):
    return np.clip(arm.reference_q + offset, arm.position_lower, arm.position_upper)


def _run(diagram, plants_and_x0, duration):
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    for plant, instance, x0 in plants_and_x0:
        plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), instance, x0)
    simulator.AdvanceTo(duration)
    return [plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(context), instance)
            for plant, instance, _ in plants_and_x0]


def test_two_arms_each_with_its_controller_in_one_diagram(arms, cache_dir):
    ur5, panda = arms["ur5"], arms["panda"]
    builder = DiagramBuilder()
    a = add_arm_plant(builder, ur5, cache_dir=cache_dir)
    b = add_arm_plant(builder, panda, cache_dir=cache_dir)
    assert (a.plant.get_name(), a.scene_graph.get_name()) == ("plant", "scene_graph")
    assert (b.plant.get_name(), b.scene_graph.get_name()) == ("panda_plant", "panda_plant_scene_graph")
    q_a, q_b = _goal(ur5, 0.2), _goal(panda, -0.2)
    Q, R = np.diag(np.r_[100.0 * np.ones(6), np.ones(6)]), 0.01 * np.eye(6)
    lqr = builder.AddSystem(LQRController(Stabiliser(ur5.discretize(0.005), *ur5.equilibrium(q_a), Q, R),
                                          name="ur5_lqr"))
    pd = builder.AddSystem(_pd(panda, q_b, "panda_pd"))
    ref = builder.AddSystem(ConstantVectorSource(np.r_[q_b, np.zeros(panda.nv)]))
    builder.Connect(a.plant.get_state_output_port(a.model_instance), lqr.get_state_input_port())
    builder.Connect(lqr.get_torque_output_port(), a.plant.get_actuation_input_port(a.model_instance))
    builder.Connect(b.plant.get_state_output_port(b.model_instance), pd.get_state_input_port())
    builder.Connect(ref.get_output_port(), pd.get_desired_state_input_port())
    builder.Connect(pd.get_torque_output_port(), b.plant.get_actuation_input_port(b.model_instance))
    diagram = build_diagram(builder)
    x_a, x_b = _run(diagram, [(a.plant, a.model_instance, np.r_[ur5.reference_q, np.zeros(6)]),
                              (b.plant, b.model_instance, np.r_[panda.reference_q, np.zeros(7)])], 2.0)
    assert np.max(np.abs(x_a[:6] - q_a)) < 1e-3, f"ur5 ends at {x_a[:6]}, goal {q_a}"
    assert np.max(np.abs(x_b[:7] - q_b)) < 1e-3, f"panda ends at {x_b[:7]}, goal {q_b}"


def test_plant_names_are_unique_by_default_and_checked_when_given(arms, cache_dir):
    arm = arms["double_pendulum"]
    builder = DiagramBuilder()
    names = [add_arm_plant(builder, arm, cache_dir=cache_dir).plant.get_name() for _ in range(3)]
    assert names == ["plant", "double_pendulum_plant", "double_pendulum_plant_2"]
    with pytest.raises(ParameterError, match="add_arm_plant name: the name 'plant' is already taken"):
        add_arm_plant(builder, arm, name="plant", cache_dir=cache_dir)
    with pytest.raises(ParameterError, match="add_arm_plant name: expected a non-empty name, got ''"):
        add_arm_plant(builder, arm, name="", cache_dir=cache_dir)
    left = add_arm_plant(builder, arm, name="left", cache_dir=cache_dir)
    assert left.scene_graph.get_name() == "left_scene_graph"
    build_diagram(builder)


def test_two_blocks_of_one_name_are_a_typed_error_not_an_exit(arms):
    arm = arms["double_pendulum"]
    builder = DiagramBuilder()
    builder.AddSystem(_pd(arm, np.zeros(2), "pid"))
    builder.AddSystem(_pd(arm, np.zeros(2), "pid"))
    with pytest.raises(ParameterError, match=r"subsystem names must be unique, got 'pid' \(PIDController, "
                                             r"PIDController\)"):
        build_diagram(builder)


def test_a_block_serves_one_diagram(arms):
    arm = arms["double_pendulum"]
    block = _pd(arm, np.zeros(2), "pid")
    build_closed_loop(arm, block, reference=np.zeros(4))
    with pytest.raises(ParameterError, match="a block or plant serves one diagram: build the loop once"):
        build_closed_loop(arm, block, reference=np.zeros(4))


def test_closed_loop_checks_the_blocks_it_is_given(arms):
    ur5, pendulum = arms["ur5"], arms["double_pendulum"]
    with pytest.raises(ShapeError, match=r"controller 'pid': expected a block for 'ur5' \(state \[12\], "
                                         r"torque \[6\]\), got state \[4\], torque \[2\]"):
        build_closed_loop(ur5, _pd(pendulum, np.zeros(2), "pid"), reference=np.zeros(12))
    inner = PIDController(PID.for_arm(pendulum, 0.001, kp=5.0, kd=1.0), feedforward=True, name="same")
    outer = _pd(pendulum, np.zeros(2), "same")
    with pytest.raises(ParameterError, match="outer: the outer block and the controller are both named 'same'"):
        build_closed_loop(pendulum, inner, outer=outer)


def _table(plant):
    """A 1 m x 1 m x 5 cm table top welded to the world, 1 cm below the arm's base."""
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import SpatialInertia

    table = plant.AddRigidBody("table", SpatialInertia.SolidBoxWithMass(20.0, 1.0, 1.0, 0.05))
    X_WT = RigidTransform([0.0, 0.0, -0.035])
    plant.WeldFrames(plant.world_frame(), table.body_frame(), X_WT)
    box = Box(1.0, 1.0, 0.05)
    plant.RegisterVisualGeometry(table, RigidTransform(), box, "table_visual", [0.6, 0.4, 0.2, 1.0])
    plant.RegisterCollisionGeometry(table, RigidTransform(), box, "table_collision", CoulombFriction(0.5, 0.5))
    return table


@pytest.mark.parametrize("how", ["parsed by hand", "add_arm_model"])
def test_blocks_around_a_plant_the_user_built(arms, cache_dir, how):
    """An arm and a table in the user's own MultibodyPlant: the controller
    connects to the arm instance's state output and actuation input."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    arm = arms["ur5"]
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.set_name("workcell")
    _table(plant)
    if how == "parsed by hand":
        # The UR5 URDF welds its base_link to a link named "world", which Drake takes as its world.
        (instance,) = Parser(plant).AddModels(str(drake_urdf(arm, cache_dir=cache_dir)))
        for name, limit in zip(arm.joint_names, arm.torque_limits):
            plant.AddJointActuator(f"{name}_motor", plant.GetJointByName(name, instance), float(limit))
    else:
        instance = add_arm_model(plant, arm, cache_dir=cache_dir)
    plant.Finalize()
    check_arm_dofs(plant, arm, instance)
    assert plant.num_positions(instance) == arm.nq and plant.num_actuated_dofs(instance) == arm.nu
    q_goal = _goal(arm, 0.3)
    pd = builder.AddSystem(_pd(arm, q_goal, "ur5_pd"))
    ref = builder.AddSystem(ConstantVectorSource(np.r_[q_goal, np.zeros(arm.nv)]))
    builder.Connect(plant.get_state_output_port(instance), pd.get_state_input_port())
    builder.Connect(ref.get_output_port(), pd.get_desired_state_input_port())
    builder.Connect(pd.get_torque_output_port(), plant.get_actuation_input_port(instance))
    (x,) = _run(build_diagram(builder), [(plant, instance, np.r_[arm.reference_q, np.zeros(arm.nv)])], 2.0)
    assert np.max(np.abs(x[: arm.nq] - q_goal)) < 1e-3, f"{how}: ends at {x[:arm.nq]}, goal {q_goal}"
