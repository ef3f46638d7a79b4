"""The simulated arm: a Drake MultibodyPlant built from the arm's own URDF.

The plant and the controller's Pinocchio model (``models.Arm``) come from the
same mechanism, so that, with x = [q, v] and u = tau in armstack's q order
(``arm.joint_names``),

    M(q) vdot + C(q, v) v + g(q) = tau

holds with the same M, C(q, v) v and g(q) on both sides.  In Drake's terms
M = ``CalcMassMatrix``, C(q, v) v = ``CalcBiasTerm`` (which excludes gravity)
and g(q) = -``CalcGravityGeneralizedForces`` (Drake returns the generalized
force *of* gravity, tau_g = -g(q)).

Drake parses the arm's URDF as ``systems.urdf_for_drake.drake_urdf`` rewrites
it (locked joints welded, joints in Pinocchio's order, no collisions, meshes
Meshcat draws, the joint damping the arm honours); the plant then gets the
arm's limits and one actuator per actuated joint (``arm.actuated_joints``, in
q order, so u [nu] means the same on both sides) with effort limit
``arm.torque_limits``.  Damping: Drake applies the URDF's ``<dynamics
damping>`` itself; ``add_arm_model`` checks that it equals ``arm.damping``
(the model's -D v), so both sides have the same viscous damping or none.

``add_arm_plant`` adds a finalized plant of one arm (and its SceneGraph) to a
diagram, under a name of its own, so several arms can share a diagram;
``add_arm_model`` adds the arm to a plant the caller builds (with a table,
other robots, ...) and finalizes.  armstack's blocks connect to any such plant
through its ports for the arm's model instance:

    plant.get_state_output_port(instance)   -> controller "state"  (x = [q, v])
    controller "torque" -> plant.get_actuation_input_port(instance)
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np

from armstack.models.errors import URDFError
from armstack.systems.urdf_for_drake import drake_urdf


class ArmPlant(NamedTuple):
    """Handles of an arm added to a DiagramBuilder.

    Attributes:
        plant: the finalized ``MultibodyPlant`` (named as ``add_arm_plant`` says).
        scene_graph: its ``SceneGraph``.
        model_instance: the arm's ``ModelInstanceIndex``.
        geometry: the scene and robot collision geometry added
            (``systems.scene.PlantGeometry``), or None: a plant without contact.
    """

    plant: object
    scene_graph: object
    model_instance: object
    geometry: object | None = None


def _root_link(root: ET.Element) -> str:
    children = {j.find("child").get("link") for j in root.findall("joint") if j.find("child") is not None}
    roots = [link.get("name") for link in root.findall("link") if link.get("name") not in children]
    if len(roots) != 1:
        raise URDFError(f"expected one root link, got {roots!r}")
    return roots[0]


def add_arm_model(plant, arm, *, cache_dir: str | Path | None = None, visuals: bool = True, payload=None,
                  friction=None, X_WB=None):
    """Parse ``arm`` into a MultibodyPlant that is not finalized yet.

    The arm's URDF as ``drake_urdf`` rewrites it, its root link welded to the
    world (at ``X_WB``), its joints given the arm's position and velocity
    limits, one actuator on each actuated joint (effort limit
    ``arm.torque_limits``, N·m) and the URDF damping the arm honours
    (checked against ``arm.damping``).
    The caller adds whatever else the plant holds and calls ``Finalize()``;
    the arm's state port ``plant.get_state_output_port(instance)`` then
    carries x = [q, v] in armstack's order (``check_arm_dofs`` checks it) and
    ``plant.get_actuation_input_port(instance)`` takes u [nu].

    Args:
        plant: a ``MultibodyPlant``, not finalized.
        arm: a ``models.Arm``.
        cache_dir: see ``drake_urdf``.
        visuals: keep the URDF's visual geometry.
        payload: (mass kg, [3] offset m in the ee frame): a point mass welded
            to the end effector, unknown to the arm's own model.
        friction: scalar or [nv] viscous joint friction (N·m·s/rad), added to
            the arm's own damping.
        X_WB: pose of the arm's root link in the world (a ``RigidTransform``;
            default identity).

    Returns:
        The arm's ``ModelInstanceIndex``.

    Raises:
        URDFError: the URDF or a mesh cannot be prepared or parsed; Drake's
            parsed joint damping differs from ``arm.damping``.
    """
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser

    path = drake_urdf(arm, cache_dir=cache_dir, visuals=visuals)
    parser = Parser(plant)
    parser.SetAutoRenaming(True)
    try:
        (instance,) = parser.AddModels(str(path))
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"Drake could not parse {str(path)!r} (from {str(arm.urdf_path)!r}): {exc}") from exc
    root_link = _root_link(ET.parse(path).getroot())
    if root_link != "world":  # Drake takes a link named "world" to be the world body
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(root_link, instance),
                         RigidTransform() if X_WB is None else X_WB)
    damping = np.asarray(getattr(arm, "damping", np.zeros(arm.nv)), dtype=float)
    actuated = tuple(getattr(arm, "actuated_joints", arm.joint_names))
    for i, name in enumerate(arm.joint_names):
        joint = plant.GetJointByName(name, instance)
        # The arm's limits, not the URDF's: "0 0" or +-1e9 there mean "none".
        joint.set_position_limits([arm.position_lower[i]], [arm.position_upper[i]])
        joint.set_velocity_limits([-arm.velocity_limits[i]], [arm.velocity_limits[i]])
        if name in actuated:
            plant.AddJointActuator(name, joint, float(arm.torque_limits[actuated.index(name)]))
        parsed = float(joint.default_damping())
        if abs(parsed - damping[i]) > 1e-12 * max(1.0, abs(damping[i])):
            raise URDFError(f"{arm.name}: Drake parsed damping {parsed!r} N·m·s/rad on joint {name!r}, the arm's "
                            f"model has {float(damping[i])!r}: the plant would not be the model")
        if friction is not None:
            joint.set_default_damping(parsed + float(np.broadcast_to(friction, (arm.nv,))[i]))
    if payload is not None:
        _add_payload(plant, arm, instance, payload)
    return instance


def check_arm_dofs(plant, arm, instance) -> None:
    """Check that the finalized ``plant`` numbers the arm's dofs as armstack does
    (within its model instance, the joints in ``arm.joint_names`` order).

    Raises:
        URDFError: Drake's joint order differs from armstack's.
    """
    q_idx, v_idx = arm_dof_indices(plant, arm, instance)
    q0, v0 = q_idx.min(initial=0), v_idx.min(initial=0)
    if not (np.array_equal(q_idx - q0, np.arange(arm.nq)) and np.array_equal(v_idx - v0, np.arange(arm.nv))):
        # Drake orders dofs by its own tree traversal; for the serial arms armstack
        # supports this matches Pinocchio's, so x = [q, v] passes through unchanged.
        raise URDFError(
            f"{arm.name}: Drake's joint order {(q_idx - q0).tolist()} differs from armstack's "
            f"{list(arm.joint_names)}"
        )


def _populate(plant, arm, *, gravity: bool, cache_dir=None, visuals: bool = True, payload=None, friction=None,
              add_geometry=None):
    """The arm in ``plant``: added, gravity set, ``add_geometry(instance)`` called
    (the scene and the collision shapes), finalized, dofs checked."""
    instance = add_arm_model(plant, arm, cache_dir=cache_dir, visuals=visuals, payload=payload, friction=friction)
    g = arm.gravity_vector if gravity else np.zeros(3)
    plant.mutable_gravity_field().set_gravity_vector(g)
    geometry = None if add_geometry is None else add_geometry(instance)
    plant.Finalize()
    check_arm_dofs(plant, arm, instance)
    return instance, geometry


def _add_payload(plant, arm, instance, payload) -> None:
    """Weld a point mass ``payload = (mass kg, [3] offset in the ee frame, m)``
    to the body of the arm's end-effector frame."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import SpatialInertia

    mass, offset = check_payload(payload)
    frame = plant.GetFrameByName(arm.ee_frame, instance)
    p_BP = frame.GetFixedPoseInBodyFrame() @ offset
    radius = 0.03  # a small solid sphere, drawn in replays
    body = plant.AddRigidBody("payload", instance, SpatialInertia.SolidSphereWithMass(mass, radius))
    plant.WeldFrames(frame.body().body_frame(), body.body_frame(), RigidTransform(p_BP))
    if plant.geometry_source_is_registered():
        from pydrake.geometry import Sphere

        plant.RegisterVisualGeometry(body, RigidTransform(), Sphere(radius), "payload", [0.9, 0.5, 0.1, 1.0])


def arm_dof_indices(plant, arm, model_instance=None) -> tuple[np.ndarray, np.ndarray]:
    """Where each armstack joint sits in the plant's positions and velocities.

    Args:
        plant: a finalized ``MultibodyPlant`` holding the arm.
        arm: the ``models.Arm``.
        model_instance: the arm's instance (default: look joints up plant-wide).

    Returns:
        (q_idx [nq], v_idx [nv]) with ``q_plant[q_idx] == q`` and ``v_plant[v_idx] == v``.
    """
    joints = [
        plant.GetJointByName(n) if model_instance is None else plant.GetJointByName(n, model_instance)
        for n in arm.joint_names
    ]
    return (
        np.array([j.position_start() for j in joints], dtype=int),
        np.array([j.velocity_start() for j in joints], dtype=int),
    )


#: The coarsest discrete plant step (s): ten times the controllers' usual 10 ms.
MAX_TIME_STEP = 0.1


def check_time_step(time_step) -> float:
    """``time_step`` as a float: 0 (a continuous plant) or a finite step in
    (0, ``MAX_TIME_STEP``] (s).

    Checked before Drake sees it: MultibodyPlant aborts the process on a
    negative step.

    Raises:
        ParameterError: "time_step: expected a finite number >= 0 ..., got -1.0".
    """
    from armstack.models.errors import ParameterError

    try:
        value = float(time_step) if not isinstance(time_step, (bool, str, bytes)) else None
    except (TypeError, ValueError):
        value = None
    if value is None or not np.isfinite(value) or value < 0:
        raise ParameterError(f"time_step: expected a finite number >= 0 (0 for a continuous plant), "
                             f"got {time_step!r}")
    if value > MAX_TIME_STEP:
        raise ParameterError(f"time_step: expected a finite number in [0, {MAX_TIME_STEP:g}] s (0 for a continuous "
                             f"plant), got {time_step!r}")
    return value


#: The heaviest payload (kg) and its farthest offset from the end effector (m, per axis).
MAX_PAYLOAD_KG = 1e3
MAX_PAYLOAD_OFFSET_M = 10.0


def check_payload(payload) -> tuple[float, tuple[float, float, float]]:
    """``payload`` as (mass, offset): a mass in (0, ``MAX_PAYLOAD_KG``] (kg) and a
    [3] offset within ±``MAX_PAYLOAD_OFFSET_M`` (m).

    Raises:
        ParameterError: "payload: expected (mass > 0 kg, [3] finite offset m), got (-1.0, ...)".
    """
    from armstack.models.errors import ParameterError

    try:
        mass, offset = payload
        mass = None if isinstance(mass, bool) else np.asarray(mass, dtype=float)
        offset = np.asarray(offset, dtype=float)
    except (TypeError, ValueError):
        mass = offset = None
    if (mass is None or offset is None or mass.ndim != 0 or not (np.isfinite(mass) and mass > 0)
            or offset.shape != (3,) or not np.all(np.isfinite(offset))):
        raise ParameterError(f"payload: expected (mass > 0 kg, [3] finite offset m), got {payload!r}")
    if mass > MAX_PAYLOAD_KG or np.any(np.abs(offset) > MAX_PAYLOAD_OFFSET_M):
        raise ParameterError(f"payload: expected (mass in (0, {MAX_PAYLOAD_KG:g}] kg, [3] offset within "
                             f"±{MAX_PAYLOAD_OFFSET_M:g} m), got {payload!r}")
    return float(mass), tuple(float(o) for o in offset)


def add_arm_plant(
    builder,
    arm,
    *,
    name: str | None = None,
    time_step: float = 0.0,
    gravity: bool = True,
    cache_dir: str | Path | None = None,
    payload=None,
    friction=None,
    scene=None,
    collision=None,
) -> ArmPlant:
    """Add the arm's MultibodyPlant and a SceneGraph to ``builder``.

    The plant has the arm welded to the world, one actuator per actuated joint
    (``arm.actuated_joints``, in q order) with effort limit ``arm.torque_limits`` (N·m), the
    arm's position and velocity limits, and state x = [q, v] in armstack order
    (see ``add_arm_model``).  Each call adds its own plant and SceneGraph, so
    several arms can share a diagram.

    Args:
        builder: a ``DiagramBuilder``.
        arm: a ``models.Arm``.
        name: the plant's name in the diagram; its SceneGraph is named
            ``f"{name}_scene_graph"``.  Default: "plant" (and "scene_graph")
            for the builder's first arm, then ``f"{arm.name}_plant"`` (then
            ``..._2``, ``..._3``): unique in ``builder``.
        time_step: 0 for a continuous plant, else the discrete step (s).
        gravity: ``False`` zeroes the gravity field (m/s²).
        cache_dir: see ``drake_urdf``.
        payload: (mass kg, [3] offset m in the ee frame): a point mass welded
            to the end effector, unknown to the arm's own model.
        friction: scalar or [nv] viscous joint friction (N·m·s/rad) the
            arm's own model lacks, added to the damping it has.
        scene: a ``models.scene.Scene`` welded to the world
            (``systems.scene.add_scene``), or None.
        collision: the robot's collision geometry (``systems.scene.add_arm_collision``):
            a ``models.collision.CollisionModel`` of ``arm`` (with or without
            a scene of its own), True to build one of ``arm`` and ``scene``
            (``systems.scene.arm_collision_model``), or None (the default:
            True when a scene is given, so the arm can hit it).

    Returns:
        ``ArmPlant(plant, scene_graph, model_instance, geometry)``, plant
        finalized; ``geometry`` (``systems.scene.PlantGeometry``) is None
        without scene and collision.

    Raises:
        URDFError: the URDF or a mesh cannot be prepared or parsed.
        ParameterError: ``time_step`` negative or not finite; ``name`` empty or
            already taken in ``builder``.
    """
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    from armstack.systems.builder import check_free_name, unique_name

    time_step = check_time_step(time_step)
    if name is None:
        name = unique_name(builder, "plant", f"{arm.name}_plant")
    check_free_name(builder, name, "add_arm_plant name")
    graph_name = "scene_graph" if name == "plant" else f"{name}_scene_graph"
    check_free_name(builder, graph_name, "add_arm_plant name (for its SceneGraph)")
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    plant.set_name(name)
    scene_graph.set_name(graph_name)
    add_geometry = None
    if scene is not None or collision not in (None, False):
        from armstack.systems.scene import add_plant_geometry

        def add_geometry(instance):
            return add_plant_geometry(plant, scene_graph, arm, instance, scene=scene,
                                      collision=True if collision is None else collision, cache_dir=cache_dir)

    instance, geometry = _populate(plant, arm, gravity=gravity, cache_dir=cache_dir, payload=payload,
                                   friction=friction, add_geometry=add_geometry)
    return ArmPlant(plant, scene_graph, instance, geometry)


def make_arm_plant(
    arm,
    *,
    time_step: float = 0.0,
    gravity: bool = True,
    cache_dir: str | Path | None = None,
    payload=None,
):
    """A finalized standalone MultibodyPlant of ``arm`` (no SceneGraph, no visuals).

    For dynamics checks and linearisation; same model as ``add_arm_plant``.

    Args:
        arm: a ``models.Arm``.
        time_step: 0 for a continuous plant, else the discrete step (s).
        gravity: ``False`` zeroes the gravity field.
        cache_dir: see ``drake_urdf``.

    Returns:
        The ``MultibodyPlant`` (named "plant"), x = [q, v] in armstack order.
    """
    from pydrake.multibody.plant import MultibodyPlant

    time_step = check_time_step(time_step)
    plant = MultibodyPlant(time_step)
    plant.set_name("plant")
    _populate(plant, arm, gravity=gravity, cache_dir=cache_dir, visuals=False, payload=payload)
    return plant


__all__ = [
    "ArmPlant",
    "add_arm_model",
    "add_arm_plant",
    "arm_dof_indices",
    "check_arm_dofs",
    "check_payload",
    "check_time_step",
    "make_arm_plant",
]
