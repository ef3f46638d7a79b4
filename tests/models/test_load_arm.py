"""Loading arms: registry metadata, URDF paths, locked joints, limits, and the
typed errors for each foreseeable mistake."""

import math

import numpy as np
import pytest

from armstack import models
from armstack.models import LimitError, NonFiniteError, ShapeError, UnknownNameError, URDFError
from armstack.models import registry
from armstack.models.registry import robots_dir


def test_registry_has_curated_arms():
    names = models.registered_names()
    for required in ("ur5", "panda", "double_pendulum"):
        assert required in names
    assert len(names) >= 5


def test_panda_fingers_locked(arms):
    panda = arms["panda"]
    assert (panda.nq, panda.nv, panda.nu) == (7, 7, 7)
    assert panda.ee_frame == "panda_hand_tcp"
    assert "panda_finger_joint1" not in panda.joint_names
    np.testing.assert_array_equal(panda.torque_limits, [87, 87, 87, 87, 12, 12, 12])


def test_ur5_limits_from_urdf(arms):
    ur5 = arms["ur5"]
    np.testing.assert_array_equal(ur5.torque_limits, [150, 150, 150, 28, 28, 28])
    assert ur5.torque_limit_source == "urdf"
    assert ur5.ee_frame == "tool0"


def test_double_pendulum_curated_limits(arms):
    dp = arms["double_pendulum"]
    np.testing.assert_array_equal(dp.torque_limits, [2.0, 2.0])
    assert "registry" in dp.torque_limit_source
    # URDF position limits are 0/0, i.e. none.
    assert np.all(np.isinf(dp.position_lower)) and np.all(np.isinf(dp.position_upper))
    # The largest static holding torque fits inside the curated limit.
    assert abs(dp.gravity([np.pi / 2, 0])[0]) < dp.torque_limits[0]


def test_load_by_urdf_path_and_overrides():
    path = robots_dir() / "ur_description/urdf/ur5_robot.urdf"
    arm = models.load_arm(str(path), torque_limits=[10] * 6, ee_frame="ee_link")
    assert arm.name == "ur5_robot" and arm.ee_frame == "ee_link"
    np.testing.assert_array_equal(arm.torque_limits, 10)
    assert arm.torque_limit_source == "override"
    same = models.load_arm("ur5")
    np.testing.assert_allclose(arm.mass_matrix(same.reference_q), same.mass_matrix(same.reference_q))


def test_locked_joint_matches_full_model_dynamics():
    """Welding joint k at value c gives the full model's dynamics restricted
    to the other joints (gravity torque of the free joints)."""
    full = models.load_arm("ur5")
    q = np.array([0.2, -1.0, 1.2, -0.5, 0.4, 0.3])
    locked = models.load_arm("ur5", locked_joints={"elbow_joint": 1.2})
    assert locked.nq == 5
    keep = [0, 1, 3, 4, 5]
    np.testing.assert_allclose(locked.gravity(q[keep]), full.gravity(q)[keep], atol=1e-10)
    np.testing.assert_allclose(locked.mass_matrix(q[keep]), full.mass_matrix(q)[np.ix_(keep, keep)], atol=1e-10)
    np.testing.assert_allclose(locked.frame_position(q[keep]), full.frame_position(q), atol=1e-12)


def test_continuous_joint_becomes_unbounded_revolute(tmp_path):
    (tmp_path / "c.urdf").write_text(
        """<robot name="c">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0 0 0.5"/>
    <inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <axis xyz="1 0 0"/><limit effort="5" velocity="2"/></joint>
</robot>"""
    )
    arm = models.load_arm(tmp_path / "c.urdf")
    assert (arm.nq, arm.nv) == (1, 1)
    assert math.isinf(arm.position_upper[0])
    np.testing.assert_array_equal(arm.torque_limits, [5.0])
    # Point mass 1 kg at 0.5 m: g(q) = m g l sin(q) about x.
    np.testing.assert_allclose(abs(arm.gravity([0.3])[0]), 9.81 * 0.5 * np.sin(0.3), rtol=1e-12)


# ----------------------------------------------------------------- bad input
def test_unknown_arm_lists_known_names():
    with pytest.raises(UnknownNameError, match="unknown arm 'ur55'.*panda.*ur5"):
        models.load_arm("ur55")


def test_missing_file():
    with pytest.raises(URDFError, match="not found: '/nonexistent/arm.urdf'"):
        models.load_arm("/nonexistent/arm.urdf")


def test_malformed_xml(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(URDFError, match="malformed URDF XML"):
        models.load_arm(p)


def test_not_a_robot(tmp_path):
    p = tmp_path / "x.urdf"
    p.write_text("<sdf/>")
    with pytest.raises(URDFError, match="expected a <robot> root element, got <sdf>"):
        models.load_arm(p)


def test_urdf_without_movable_joint(tmp_path):
    p = tmp_path / "fixed.urdf"
    p.write_text(
        "<robot name='f'><link name='a'/><link name='b'/>"
        "<joint name='j' type='fixed'><parent link='a'/><child link='b'/></joint></robot>"
    )
    with pytest.raises(URDFError, match="no movable joint"):
        models.load_arm(p)


def test_floating_joint_rejected(tmp_path):
    p = tmp_path / "float.urdf"
    p.write_text(
        "<robot name='f'><link name='a'/><link name='b'/>"
        "<joint name='free' type='floating'><parent link='a'/><child link='b'/></joint></robot>"
    )
    with pytest.raises(URDFError, match="joint 'free' has type 'floating'"):
        models.load_arm(p)


def test_unknown_locked_joint():
    with pytest.raises(UnknownNameError, match="locked joint 'elbow' is not a movable joint.*elbow_joint"):
        models.load_arm("ur5", locked_joints={"elbow": 0.0})


@pytest.mark.parametrize(
    "limits, match",
    [
        ([1.0, 2.0], r"torque_limits: expected 6 values .*got shape \(2,\)"),
        ([1, 1, -1, 1, 1, 1], r"torque_limits\[2\] \(elbow_joint\): expected a positive number, got -1.0"),
        ([1, 1, 1, float("nan"), 1, 1], r"torque_limits\[3\] \(wrist_1_joint\): expected a positive number, got nan"),
        ([[1, 2], [3, 4]], r"torque_limits: expected 6 values"),
    ],
)
def test_bad_torque_limits(limits, match):
    with pytest.raises(LimitError, match=match):
        models.load_arm("ur5", torque_limits=limits)


def test_zero_urdf_limits_ask_for_override():
    path = robots_dir() / "double_pendulum_description/urdf/double_pendulum.urdf"
    with pytest.raises(LimitError, match=r"torque_limits\[0\] \(joint1\).*got 0.*pass torque_limits"):
        models.load_arm(path)


def test_unknown_frame_lists_frames(arms):
    with pytest.raises(UnknownNameError, match="unknown frame 'hand' on arm 'ur5'; available frames: .*tool0"):
        arms["ur5"].frame_position(np.zeros(6), "hand")
    with pytest.raises(UnknownNameError, match="unknown frame 'nope'"):
        models.load_arm("ur5", ee_frame="nope")


@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda a: a.gravity(np.zeros(5)), ShapeError, r"q: expected \(6,\), got \(5,\)"),
        (lambda a: a.bias(np.zeros(6), np.zeros((6, 1))), ShapeError, r"v: expected \(6,\), got \(6, 1\)"),
        (lambda a: a.forward_dynamics(np.zeros(6), np.zeros(6), np.zeros(7)), ShapeError, r"tau: expected \(6,\)"),
        (lambda a: a.mass_matrix([0, 0, np.nan, 0, 0, 0]), NonFiniteError, r"q: expected finite values, got nan at index 2"),
        (lambda a: a.inverse_dynamics(np.zeros(6), np.zeros(6), [0, 0, 0, 0, np.inf, 0]), NonFiniteError, r"a: expected finite.*index 4"),
        (lambda a: a.gravity("abc"), ShapeError, r"q: expected"),
    ],
)
def test_bad_arrays(arms, call, exc, match):
    with pytest.raises(exc, match=match):
        call(arms["ur5"])


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan"), float("inf"), "fast"])
def test_bad_dt(arms, dt):
    with pytest.raises(ValueError, match="dt: expected a"):
        arms["ur5"].discretize(dt)


def test_unknown_integrator_lists_valid(arms):
    with pytest.raises(UnknownNameError, match="integrator: unknown value 'euler'; expected one of 'semi_implicit_euler', 'constant_acceleration', 'rk4'"):
        arms["ur5"].discretize(0.01, "euler")


def test_bad_discrete_inputs(arms):
    dyn = arms["ur5"].discretize(0.01)
    with pytest.raises(ShapeError, match=r"x: expected \(12,\), got \(6,\)"):
        dyn.step(np.zeros(6), np.zeros(6))
    with pytest.raises(NonFiniteError, match="u: expected finite values, got nan at index 0"):
        dyn.derivatives(np.zeros(12), [np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(ShapeError, match=r"us: expected \(3, 6\), got \(3, 5\)"):
        dyn.rollout(np.zeros(12), np.zeros((3, 5)))
    with pytest.raises(ShapeError, match=r"xs: expected \(4, 12\) or \(3, 12\), got \(2, 12\)"):
        dyn.derivatives_along(np.zeros((2, 12)), np.zeros((3, 6)))


# --------------------------------------------------- example-robot-data names
def test_every_fixed_base_loader_is_a_known_name():
    from example_robot_data.robots_loader import ROBOTS

    fixed = registry.erd_fixed_base_names()
    assert fixed == sorted(n for n, L in ROBOTS.items() if not L.free_flyer and L.urdf_filename)
    assert {"kinova", "talos_arm", "ur5", "panda"} <= set(fixed)
    assert not {"go1", "talos", "anymal", "solo12"} & set(fixed)
    assert set(registry.known_names()) == set(fixed) | set(registry.registered_names())


@pytest.mark.parametrize("name", models.registered_names())
def test_curated_urdf_is_the_loaders(name):
    """The registry's curated arms use the URDF their example-robot-data loader uses."""
    robot = registry.erd_robots()[name]
    assert robot.urdf == models.ARMS[name].urdf
    assert robot.urdf_path() == (robots_dir() / models.ARMS[name].urdf).resolve()


def test_kinova_loads_with_loader_defaults():
    kinova = models.load_arm("kinova")
    assert (kinova.nq, kinova.nv, kinova.nu) == (6, 6, 6)  # continuous joints become revolute: nq == nv
    assert kinova.ee_frame == "j2s6s200_end_effector"
    assert kinova.torque_limit_source == "urdf" and np.all(kinova.torque_limits > 0)
    # KinovaLoader: srdf kinova.srdf, ref_posture "arm_up".
    np.testing.assert_allclose(kinova.reference_q, [1.5707, 2.618, -1.5707, 3.1415, 2.618, 0.0])
    assert np.all(np.isfinite(kinova.forward_dynamics(kinova.reference_q, np.zeros(6), np.zeros(6))))


def test_talos_arm_drops_mimic_of_fixed_joints():
    """talos_left_arm.urdf has <mimic> on fixed gripper joints: they constrain
    nothing, so the arm is its 6 arm joints and the gripper joint."""
    talos = models.load_arm("talos_arm")
    assert talos.nq == 7 and talos.joint_names[-1] == "gripper_left_joint"
    assert talos.locked_joints == {}
    # TalosArmLoader reads the "half_sitting" posture of talos.srdf.
    np.testing.assert_allclose(talos.reference_q[:3], [0.173046, -0.0002, -0.525366])
    assert np.all(np.linalg.eigvalsh(talos.mass_matrix(talos.reference_q)) > 0)


def test_floating_base_name_refused():
    with pytest.raises(URDFError, match=r"robot 'go1' has a floating base.*free_flyer = True.*fixed-base robots: .*kinova"):
        models.load_arm("go1")


def test_unknown_arm_lists_example_robot_data_names():
    with pytest.raises(UnknownNameError, match=r"unknown arm 'kinova3'.*example-robot-data fixed-base robots: .*kinova.*talos_arm"):
        models.load_arm("kinova3")


def test_urdf_override_agrees_with_name(tmp_path):
    src = robots_dir() / "ur_description/urdf/ur5_robot.urdf"
    copy = tmp_path / "ur5_robot.urdf"
    copy.write_text(src.read_text().replace('<mass value="3.7"/>', '<mass value="5.7"/>', 1))
    heavy = models.load_arm("ur5", urdf=copy)
    ur5 = models.load_arm("ur5")
    assert heavy.urdf_path == copy and heavy.ee_frame == "tool0"  # the name's metadata is kept
    np.testing.assert_array_equal(heavy.reference_q, ur5.reference_q)
    assert heavy.model.inertias[1].mass == pytest.approx(ur5.model.inertias[1].mass + 2.0)
    with pytest.raises(URDFError, match=r"robot 'ur5' and URDF '.*ur5_gripper.urdf' disagree: 'ur5' is "
                                        r"'ur_description/urdf/ur5_robot.urdf'"):
        models.load_arm("ur5", urdf="ur_description/urdf/ur5_gripper.urdf")


def test_scalar_torque_limit_and_with_torque_limits():
    ur5 = models.load_arm("ur5", torque_limits=7.0)
    np.testing.assert_array_equal(ur5.torque_limits, [7.0] * 6)
    other = ur5.with_torque_limits([1, 2, 3, 4, 5, 6], source="test")
    assert other.model is ur5.model and other.data is not ur5.data
    np.testing.assert_array_equal(other.torque_limits, [1, 2, 3, 4, 5, 6])
    assert other.torque_limit_source == "test"
    np.testing.assert_array_equal(ur5.torque_limits, [7.0] * 6)
    with pytest.raises(LimitError, match="expected 6 values"):
        ur5.with_torque_limits([1, 2])


# -------------------------------------------------------------- small URDFs
_INERTIA = '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>'


def _link(name, mass=1.0, inertia=_INERTIA, com="0 0 -0.3"):
    if mass is None:
        return f'<link name="{name}"/>'
    return (f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>{inertia}'
            "</inertial></link>")


def _joint(name, parent, child, jtype="revolute", axis="1 0 0", xyz="0 0 -0.3", extra=""):
    limit = '<limit lower="-3" upper="3" effort="10" velocity="2"/>' if jtype != "fixed" else ""
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}"/><axis xyz="{axis}"/>{limit}{extra}</joint>')


def _write(tmp_path, *elements, name="arm"):
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<robot name="{name}"><link name="base"/>' + "".join(elements) + "</robot>")
    return path


def test_mimic_joint_locked_with_its_leader(tmp_path):
    path = _write(tmp_path, _link("l1"), _joint("j1", "base", "l1"),
                  _link("l2"), _joint("j2", "l1", "l2"),
                  _link("l3"), _joint("j3", "l1", "l3", extra='<mimic joint="j2" multiplier="-2" offset="0.1"/>'))
    arm = models.load_arm(path)
    # j3 mimics j2: both are locked, j2 at its reference (0), j3 at -2 * 0 + 0.1.
    assert arm.joint_names == ("j1",)
    assert arm.locked_joints == {"j2": 0.0, "j3": pytest.approx(0.1)}
    # Locking the leader locks the follower at its mimic value.
    arm = models.load_arm(path, locked_joints={"j2": 0.5})
    assert arm.locked_joints == {"j2": 0.5, "j3": pytest.approx(-0.9)}
    # The same mechanism as welding both by hand.
    by_hand = models.load_arm(_write(tmp_path, _link("l1"), _joint("j1", "base", "l1"),
                                     _link("l2"), _joint("j2", "l1", "l2"), _link("l3"),
                                     _joint("j3", "l1", "l3"), name="plain"),
                              locked_joints={"j2": 0.5, "j3": -0.9})
    q = np.array([0.7])
    np.testing.assert_allclose(arm.mass_matrix(q), by_hand.mass_matrix(q), rtol=1e-12)
    np.testing.assert_allclose(arm.gravity(q), by_hand.gravity(q), rtol=1e-12)


def test_mimic_of_missing_joint(tmp_path):
    path = _write(tmp_path, _link("l1"), _joint("j1", "base", "l1"),
                  _link("l2"), _joint("j2", "l1", "l2", extra='<mimic joint="nope"/>'))
    with pytest.raises(URDFError, match=r"joint 'j2' mimics 'nope', which is not a joint of the robot; lock it"):
        models.load_arm(path)
    assert models.load_arm(path, locked_joints={"j2": 0.0}).joint_names == ("j1",)


def test_mimic_of_fixed_joint_is_dropped(tmp_path):
    path = _write(tmp_path, _link("l1"), _joint("j1", "base", "l1"),
                  _link("l2"), _joint("f", "l1", "l2", jtype="fixed", extra='<mimic joint="j1"/>'))
    arm = models.load_arm(path)
    assert arm.joint_names == ("j1",) and arm.locked_joints == {}


@pytest.mark.parametrize(
    "l2, why",
    [
        (_link("l2", mass=None), "neither it nor any link it carries has a mass"),
        (_link("l2", mass=0.0, inertia='<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>'),
         "neither it nor any link it carries has a mass"),
    ],
    ids=["no inertial", "zero mass"],
)
def test_link_without_inertia_named(tmp_path, l2, why):
    path = _write(tmp_path, _link("l1"), _joint("j1", "base", "l1"), l2, _joint("j2", "l1", "l2"))
    with pytest.raises(URDFError, match=rf"link 'l2' moves with joint 'j2' but carries no inertia: {why}"):
        models.load_arm(path)


def test_massless_link_carrying_mass_is_fine(tmp_path):
    """A link without <inertial> is fine when the links it carries have mass:
    the joint's subtree has inertia and ABA is defined."""
    path = _write(tmp_path, _link("l1"), _joint("j1", "base", "l1"), _link("l2", mass=None),
                  _joint("j2", "l1", "l2"), _link("l3"), _joint("f", "l2", "l3", jtype="fixed"))
    arm = models.load_arm(path)
    assert np.all(np.isfinite(arm.forward_dynamics([0.1, 0.2], [0, 0], [0, 0])))


def test_point_mass_on_the_joint_axis(tmp_path):
    """A point mass (no rotational inertia) on the axis of the revolute joint
    that carries it: M_jj = 0 although the link has a mass."""
    zero = '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>'
    path = _write(tmp_path, _link("l1"), _joint("j1", "base", "l1"),
                  _link("l2", mass=0.5, inertia=zero, com="0.2 0 0"), _joint("j2", "l1", "l2", axis="1 0 0"))
    with pytest.raises(URDFError, match=r"link 'l2' moves with joint 'j2' but carries no inertia: its subtree's "
                                        r"mass \(0.5 kg\) lies on the joint axis"):
        models.load_arm(path)


def test_singular_mass_matrix_names_the_link(tmp_path):
    """Two prismatic joints along the same axis, the first carrying no mass of
    its own: each diagonal entry of M is 1 kg but M = [[1, 1], [1, 1]] is singular."""
    path = _write(tmp_path, _link("l1", mass=None), _joint("p1", "base", "l1", jtype="prismatic"),
                  _link("l2"), _joint("p2", "l1", "l2", jtype="prismatic"))
    with pytest.raises(URDFError, match=r"M\(q\) is not positive definite at the reference posture: the pivot "
                                        r"of joint 'p2' \(link 'l2'\) is not positive"):
        models.load_arm(path)


@pytest.mark.parametrize(
    "inertia, why",
    [
        ('<inertia ixx="-0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>', "one is negative"),
        ('<inertia ixx="0.01" iyy="0.01" izz="0.05" ixy="0" ixz="0" iyz="0"/>', r"I1 \+ I2 < I3"),
    ],
    ids=["negative moment", "triangle inequality"],
)
def test_physically_invalid_inertia_named(tmp_path, inertia, why):
    path = _write(tmp_path, _link("l1"), _joint("j1", "base", "l1"), _link("l2", inertia=inertia),
                  _joint("j2", "l1", "l2"))
    with pytest.raises(URDFError, match=rf"link 'l2': its <inertia> is not physically valid: .*{why}"):
        models.load_arm(path)


def test_negative_mass_named(tmp_path):
    path = _write(tmp_path, _link("l1"), _joint("j1", "base", "l1"), _link("l2", mass=-1.0),
                  _joint("j2", "l1", "l2"))
    with pytest.raises(URDFError, match=r"link 'l2': expected a mass >= 0 kg, got -1.0"):
        models.load_arm(path)


def test_invalid_inertia_of_a_fixed_link_is_not_checked(tmp_path):
    """A link welded to the base never moves: its inertia is not in M(q)."""
    bad = '<inertia ixx="-0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>'
    path = _write(tmp_path, _link("b2", inertia=bad), _joint("f", "base", "b2", jtype="fixed"),
                  _link("l1"), _joint("j1", "b2", "l1"))
    assert models.load_arm(path).nq == 1


def test_bundled_arms_are_records_with_their_files():
    for name, bundled in models.BUNDLED.items():
        assert isinstance(bundled, models.BundledArm) and bundled.path.is_file(), name
        arm = models.load_arm(name)
        assert arm.ee_frame == bundled.ee_frame and tuple(arm.torque_limits) == bundled.torque_limits, name
        assert arm.torque_limit_source == f"armstack bundled ({name})"


def test_with_scaled_link_builds_a_new_arm_and_leaves_the_loaded_one(arms, tmp_path):
    arm = arms["ur5"]
    name, ref, M = arm.name, arm.reference_q.copy(), arm.mass_matrix(arm.reference_q)
    heavy = models.with_scaled_link(arm, "wrist_1_link", 1.5, cache_dir=tmp_path)
    assert heavy is not arm and heavy.model is not arm.model
    assert heavy.name == "ur5 (wrist_1_link x1.5)" and arm.name == name
    np.testing.assert_array_equal(heavy.reference_q, ref)
    np.testing.assert_array_equal(arm.mass_matrix(arm.reference_q), M)
    assert not np.allclose(heavy.mass_matrix(ref), M)
    assert heavy.ee_frame == arm.ee_frame and heavy.locked_joints == arm.locked_joints
    np.testing.assert_array_equal(heavy.torque_limits, arm.torque_limits)
