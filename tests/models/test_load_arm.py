"""Loading arms: registry metadata, URDF paths, locked joints, limits, and the
typed errors for each foreseeable mistake."""

import math

import numpy as np
import pytest

from armstack import models
from armstack.models import LimitError, NonFiniteError, ShapeError, UnknownNameError, URDFError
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
    with pytest.raises(UnknownNameError, match="integrator: unknown value 'euler'; expected one of 'semi_implicit_euler', 'rk4'"):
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
