"""The Drake plant built from an arm's URDF has the arm's dynamics, limits and meshes."""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from armstack import models
from armstack.models import registry, urdf
from armstack.models.errors import LimitError, URDFError
from armstack.systems.plant import add_arm_plant, arm_dof_indices, make_arm_plant
from armstack.systems.urdf_for_drake import drake_urdf

pytestmark = pytest.mark.drake

NAMES = models.registered_names()


def _random_states(arm, rng, n=5):
    """n states (q within limits near reference_q, v random), q, v [nq], [nv]."""
    for _ in range(n):
        q = arm.reference_q + rng.uniform(-0.5, 0.5, arm.nq)
        q = np.clip(q, arm.position_lower, arm.position_upper)
        v = rng.uniform(-1.0, 1.0, arm.nv)
        yield q, v


def _close(actual, desired, what):
    scale = max(1.0, float(np.max(np.abs(desired))))
    np.testing.assert_allclose(actual, desired, rtol=1e-9, atol=1e-9 * scale, err_msg=what)


@pytest.mark.parametrize("name", NAMES)
def test_dynamics_match_pinocchio(name, arms, rng, cache_dir):
    arm = arms[name]
    plant = make_arm_plant(arm, cache_dir=cache_dir)
    context = plant.CreateDefaultContext()
    for q, v in _random_states(arm, rng):
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        at = f"{name} at q={q.round(3).tolist()}, v={v.round(3).tolist()}"
        tau_g = plant.CalcGravityGeneralizedForces(context)  # Drake: tau_g = -g(q)
        _close(plant.CalcMassMatrix(context), arm.mass_matrix(q), f"M(q), {at}")
        _close(-tau_g, arm.gravity(q), f"g(q), {at}")
        _close(plant.CalcBiasTerm(context) - tau_g, arm.bias(q, v), f"C(q,v)v + g(q), {at}")


@pytest.mark.parametrize("name", NAMES)
def test_plant_dimensions_actuators_and_order(name, arms, cache_dir):
    from pydrake.systems.framework import DiagramBuilder

    arm = arms[name]
    builder = DiagramBuilder()
    handles = add_arm_plant(builder, arm, time_step=0.001, cache_dir=cache_dir)
    plant = handles.plant
    assert plant.get_name() == "plant"
    assert plant.is_finalized()
    assert plant.num_positions() == arm.nq and plant.num_velocities() == arm.nv
    assert plant.num_actuators() == arm.nu, f"{name}: {plant.num_actuators()} actuators"
    actuators = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices()]
    assert [a.joint().name() for a in actuators] == list(arm.joint_names)
    np.testing.assert_array_equal([a.effort_limit() for a in actuators], arm.torque_limits)
    q_idx, v_idx = arm_dof_indices(plant, arm, handles.model_instance)
    np.testing.assert_array_equal(q_idx, np.arange(arm.nq), err_msg=f"{name}: Drake q order")
    np.testing.assert_array_equal(v_idx, np.arange(arm.nv), err_msg=f"{name}: Drake v order")
    np.testing.assert_array_equal(plant.GetPositionLowerLimits(), arm.position_lower)
    np.testing.assert_array_equal(plant.GetPositionUpperLimits(), arm.position_upper)
    np.testing.assert_allclose(plant.gravity_field().gravity_vector(), arm.gravity_vector)
    builder.Build()


def test_locked_panda_has_7_dof(arms, cache_dir):
    plant = make_arm_plant(arms["panda"], cache_dir=cache_dir)
    assert plant.num_positions() == 7 and plant.num_actuators() == 7
    assert not plant.HasJointNamed("panda_finger_joint1") or (
        plant.GetJointByName("panda_finger_joint1").num_positions() == 0
    )


def test_gravity_off(arms, cache_dir):
    arm = arms["ur5"]
    plant = make_arm_plant(arm, gravity=False, cache_dir=cache_dir)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, arm.reference_q)
    np.testing.assert_array_equal(plant.CalcGravityGeneralizedForces(context), np.zeros(arm.nv))


@pytest.mark.parametrize("name", NAMES)
def test_drake_urdf_is_drawable_without_collisions(name, arms, cache_dir):
    root = ET.parse(drake_urdf(arms[name], cache_dir=cache_dir)).getroot()
    assert not list(root.iter("collision")), f"{name}: <collision> left"
    assert not list(root.iter("transmission")), f"{name}: <transmission> left"
    # Only the viscous damping the arm honours is left (Drake applies it; so does the model).
    left = [d.attrib for d in root.iter("dynamics")]
    assert all(set(d) == {"damping"} for d in left), f"{name}: <dynamics> {left} left"
    assert sorted(float(d["damping"]) for d in left) == sorted(x for x in arms[name].damping if x), name
    meshes = [m.get("filename") for m in root.iter("mesh")]
    assert meshes, f"{name}: no visual mesh"
    for f in meshes:
        assert Path(f).is_absolute() and Path(f).is_file(), f"{name}: mesh {f!r} missing"
        assert Path(f).suffix in (".obj", ".gltf"), f"{name}: mesh {f!r} not drawable"


def test_scale_and_colour_kept(arms, cache_dir):
    # z1's visuals carry scale="1 1 1" and robot-level materials by name.
    root = ET.parse(drake_urdf(arms["z1"], cache_dir=cache_dir)).getroot()
    visuals = list(root.iter("visual"))
    assert all(v.find("geometry/mesh").get("scale") == "1 1 1" for v in visuals)
    rgba = {v.find("material/color").get("rgba") for v in visuals}
    assert rgba == {"0.698 0.7529 0.8392 1", "0.5569 0.6313 0.7479 1"}


def test_drake_urdf_reuses_cache(arms, cache_dir, monkeypatch):
    arm = arms["double_pendulum"]
    first = drake_urdf(arm, cache_dir=cache_dir)
    objs = [Path(m.get("filename")) for m in ET.parse(first).getroot().iter("mesh")]
    stamps = {p: p.stat().st_mtime_ns for p in [first, *objs]}

    def no_conversion(*args):
        raise AssertionError("mesh converted again")

    assert drake_urdf(arm, cache_dir=cache_dir) == first
    # Rewriting the URDF reuses the converted meshes.
    first.unlink()
    import trimesh

    monkeypatch.setattr(trimesh, "load", no_conversion)
    assert drake_urdf(arm, cache_dir=cache_dir) == first
    assert all(p.stat().st_mtime_ns == stamps[p] for p in objs)


def test_keep_damping(arms, cache_dir):
    """The plant has the URDF damping the arm honours, and none where the arm
    drops it (the curated double pendulum, or ``joint_damping=False``)."""
    arm = arms["double_pendulum"]
    undamped = make_arm_plant(arm, cache_dir=cache_dir)
    assert undamped.GetJointByName("joint1").default_damping() == 0.0 and not arm.damping.any()
    path = drake_urdf(arm, cache_dir=cache_dir, keep_damping=True)
    assert [d.get("damping") for d in ET.parse(path).getroot().iter("dynamics")] == ["0.05", "0.05"]
    damped = models.load_arm("double_pendulum", joint_damping=True)
    assert make_arm_plant(damped, cache_dir=cache_dir).GetJointByName("joint1").default_damping() == 0.05
    with pytest.warns(models.DampingWarning, match=r"'elbow' 0.1 N·m·s/rad"):
        acrobot = models.load_arm("acrobot", joint_damping=False)
    assert make_arm_plant(acrobot, cache_dir=cache_dir).GetJointByName("elbow").default_damping() == 0.0


def _write_urdf(tmp_path, mesh_filename):
    mesh = tmp_path / "meshes"
    mesh.mkdir(exist_ok=True)
    (mesh / "garbage.stl").write_bytes(b"not a mesh at all")
    text = f"""<robot name="one">
  <link name="base"/>
  <link name="l1">
    <inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="{mesh_filename}"/></geometry></visual>
  </link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit effort="5" velocity="1"/></joint>
</robot>"""
    path = tmp_path / "one.urdf"
    path.write_text(text)
    return path


def test_missing_mesh_raises_urdf_error(tmp_path):
    arm = models.load_arm(_write_urdf(tmp_path, "package://nopkg/meshes/l1.stl"))
    with pytest.raises(URDFError, match="package://nopkg/meshes/l1.stl"):
        drake_urdf(arm, cache_dir=tmp_path / "cache")


def test_unreadable_mesh_raises_urdf_error(tmp_path):
    arm = models.load_arm(_write_urdf(tmp_path, "package://meshes/garbage.stl"))
    with pytest.raises(URDFError, match="garbage.stl"):
        drake_urdf(arm, cache_dir=tmp_path / "cache")


def test_plain_urdf_is_welded_and_unbounded(tmp_path):
    # No "world" link: the root link is welded, and the continuous joint is unbounded.
    arm = models.load_arm(_write_urdf(tmp_path, "meshes/garbage.stl"))
    plant = make_arm_plant(arm, cache_dir=tmp_path / "cache")
    assert plant.num_positions() == 1 and plant.num_actuators() == 1
    assert plant.GetPositionUpperLimits()[0] == np.inf
    assert plant.get_joint_actuator(plant.GetJointActuatorIndices()[0]).effort_limit() == 5.0


# --------------------------------------- every fixed-base example-robot-data robot
ERD_NAMES = registry.erd_fixed_base_names()  # from the package's loader list, free_flyer ones left out


def _locks_for(robot) -> dict[str, float]:
    """Joints to lock so that ``robot`` is an armstack arm, derived from its URDF:
    a joint whose <mimic> names a joint the robot lacks (alex_psyonic_hands'
    fingers), and a joint whose child link and everything it carries have no
    mass (bravo7_gripper's fingers).  Each is locked at 0 moved inside its
    limits.  Every other joint stays free (mimic couplings are locked by
    ``load_arm`` itself)."""
    root = urdf.read_urdf(robot.urdf_path())
    names = {j.get("name") for j in urdf.joints(root)}
    children: dict[str, list[str]] = {}
    for j in urdf.joints(root):
        children.setdefault(j.find("parent").get("link"), []).append(j.find("child").get("link"))
    mass = {}
    for link in root.findall("link"):
        m = link.find("inertial/mass")
        mass[link.get("name")] = 0.0 if m is None else float(m.get("value"))

    def subtree_mass(link):
        return mass.get(link, 0.0) + sum(subtree_mass(c) for c in children.get(link, []))

    locks = {}
    for j in urdf.joints(root):
        if j.get("type") not in urdf.MOVABLE_TYPES:
            continue
        coupling = urdf.mimic(j)
        if (coupling is not None and coupling[0] not in names) or subtree_mass(j.find("child").get("link")) == 0:
            locks[j.get("name")] = urdf.default_position(j)
    return locks


@pytest.mark.parametrize("name", ERD_NAMES)
def test_every_fixed_base_robot_matches_drake(name, rng, cache_dir):
    """Each fixed-base robot of example-robot-data loads and its Drake plant has
    Pinocchio's M(q) and g(q) at a seeded random q.  The one refusal allowed
    is a moving link whose inertia is physically impossible, and then Drake
    must indeed have replaced that inertia (the plant could not match)."""
    robot = registry.erd_robots()[name]
    locks = _locks_for(robot)
    if name in models.ARMS:
        locks = {**models.ARMS[name].locked_joints, **locks}
    try:
        try:
            arm = models.load_arm(name, locked_joints=locks)
        except LimitError:  # the URDF gives no effort limits (0): any positive limit builds the plant
            arm = models.load_arm(name, locked_joints=locks, torque_limits=1.0)
    except URDFError as exc:
        match = re.search(r"link '([^']+)': its <inertia> is not physically valid", str(exc))
        assert match, f"{name}: refused for another reason: {exc}"
        _assert_drake_replaces_inertia(robot, match.group(1))
        return
    plant = make_arm_plant(arm, cache_dir=cache_dir)
    assert plant.num_positions() == arm.nq and plant.num_actuators() == arm.nu
    context = plant.CreateDefaultContext()
    (q, _), = _random_states(arm, rng, n=1)
    plant.SetPositions(context, q)
    at = f"{name} at q={q.round(3).tolist()}"
    _close(plant.CalcMassMatrix(context), arm.mass_matrix(q), f"M(q), {at}")
    _close(-plant.CalcGravityGeneralizedForces(context), arm.gravity(q), f"g(q), {at}")


def _assert_drake_replaces_inertia(robot, link):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    root = urdf.read_urdf(robot.urdf_path())
    el = next(e for e in root.findall("link") if e.get("name") == link)
    inertia = el.find("inertial/inertia")
    ixx, iyy, izz = (float(inertia.get(k)) for k in ("ixx", "iyy", "izz"))
    for j in root.findall("joint"):
        for m in j.findall("mimic"):
            j.remove(m)  # Drake refuses dangling mimics; the inertia is what is checked here
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(urdf.to_string(root), "urdf")
    body = plant.GetBodyByName(link)
    I = body.default_spatial_inertia().Shift(body.default_spatial_inertia().get_com()).CalcRotationalInertia()
    drake = np.diag(I.CopyToFullMatrix3())
    assert not np.allclose(drake, [ixx, iyy, izz], rtol=1e-6), f"{robot.name}: Drake kept {link!r}'s inertia"


def test_tree_robot_dof_order_matches(cache_dir):
    """Baxter is a tree (head, two arms): Drake numbers dofs depth first in
    joint declaration order, Pinocchio in its own order; the rewritten URDF
    lists joints in Pinocchio's order, so the dofs line up."""
    arm = models.load_arm("baxter")
    q_idx, v_idx = arm_dof_indices(make_arm_plant(arm, cache_dir=cache_dir), arm)
    np.testing.assert_array_equal(q_idx, np.arange(arm.nq))
    np.testing.assert_array_equal(v_idx, np.arange(arm.nv))


def test_talos_arm_plant_has_no_mimic(cache_dir):
    arm = models.load_arm("talos_arm")
    root = ET.parse(drake_urdf(arm, cache_dir=cache_dir, visuals=False)).getroot()
    assert not list(root.iter("mimic"))
    plant = make_arm_plant(arm, cache_dir=cache_dir)
    assert plant.num_positions() == 7 and plant.num_constraints() == 0
