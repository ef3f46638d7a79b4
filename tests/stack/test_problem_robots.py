"""Problem specs on any fixed-base example-robot-data robot: ``robot.name``,
``robot.urdf`` (relative to the spec file or to example-robot-data's robots
folder), and the typed refusals of names and URDFs that cannot be loaded."""

import json

import numpy as np
import pytest

from armstack import models
from armstack.models import SpecError
from armstack.models.registry import robots_dir
from armstack.problems import spec_path
from armstack.stack.problem import load_problem


def reach_spec(name, *, frame=None, offset=(0.05, -0.05, 0.05), locked=None):
    """The shipped ur5_reach spec moved onto robot ``name``: start at rest at
    its reference posture, reach ``offset`` (m) away, bounds = its URDF limits."""
    spec = json.loads(spec_path("ur5_reach").read_text())
    arm = models.load_arm(name, locked_joints=locked)
    frame = frame or arm.ee_frame
    nq, nv = arm.nq, arm.nv
    target = (arm.frame_position(arm.reference_q, frame) + np.asarray(offset)).tolist()
    spec["name"] = f"{name}_reach"
    spec["robot"].update(name=name, joint_names=list(arm.joint_names), nq=nq, nv=nv, nu=nv,
                         locked_joints=[{"name": k, "value": v} for k, v in arm.locked_joints.items()])
    spec["x0"] = list(arm.reference_q) + [0.0] * nv
    spec["control_bounds"].update(lower=list(-arm.torque_limits), upper=list(arm.torque_limits))
    for term in spec["cost"]["running"] + spec["cost"]["terminal"]:
        if term["type"] == "frame_translation":
            term.update(frame=frame, target=target)
        if term["type"] == "state":
            term["reference"] = list(arm.reference_q) + [0.0] * nv
            a_q, a_v = term["activation_weights"][0], term["activation_weights"][-1]
            term["activation_weights"] = [a_q] * nq + [a_v] * nv
    spec["goal"].update(frame=frame, target=target)
    return spec


def test_kinova_spec_builds_a_problem():
    problem = load_problem(reach_spec("kinova"))
    arm = problem.arm
    assert arm.name == "kinova" and (problem.nx, problem.nu) == (12, 6)
    assert arm.ee_frame == "j2s6s200_end_effector"
    # The arm's limits are the spec's bounds, and the guess is a finite rollout.
    np.testing.assert_array_equal(arm.torque_limits, problem.u_upper)
    assert arm.torque_limit_source == "problem spec control_bounds"
    xs = problem.dynamics.rollout(problem.x0, problem.us_init)
    assert np.isfinite(problem.cost(xs, problem.us_init))
    assert problem.goal_error(xs[:1]) == pytest.approx(np.linalg.norm([0.05, -0.05, 0.05]))


def test_talos_arm_spec_loads():
    spec = reach_spec("talos_arm", frame="gripper_left_joint")
    problem = load_problem(spec)
    assert problem.arm.nq == 7 and problem.nx == 14
    assert problem.arm.joint_names[-1] == "gripper_left_joint"


def test_spec_loads_the_arm_once(monkeypatch):
    calls = []
    real = models.load_arm

    def counting(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    spec = reach_spec("ur5")
    monkeypatch.setattr(models, "load_arm", counting)
    load_problem(spec)
    assert len(calls) == 1, calls


@pytest.mark.parametrize("where", [".", "robots"])
def test_spec_urdf_relative_to_the_spec_file(tmp_path, where):
    """A heavier copy of the UR5's URDF beside the spec is the model used."""
    original = robots_dir() / "ur_description/urdf/ur5_robot.urdf"
    text = original.read_text()
    assert text.count('<mass value="8.393"/>') == 1  # upper_arm_link
    folder = tmp_path / where
    folder.mkdir(exist_ok=True)
    (folder / "ur5_robot.urdf").write_text(text.replace('<mass value="8.393"/>', '<mass value="12.393"/>'))
    spec = reach_spec("ur5")
    spec["robot"]["urdf"] = f"{where}/ur5_robot.urdf"
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    problem = load_problem(tmp_path / "spec.json")
    assert problem.arm.urdf_path == (folder / "ur5_robot.urdf").resolve()
    ur5 = models.load_arm("ur5")
    total = sum(i.mass for i in problem.arm.model.inertias)
    assert total == pytest.approx(sum(i.mass for i in ur5.model.inertias) + 4.0)
    q = ur5.reference_q
    assert abs(problem.arm.gravity(q)[1]) > abs(ur5.gravity(q)[1]) + 1.0  # the shoulder holds more


def test_spec_urdf_relative_to_robots_folder():
    spec = reach_spec("ur5")
    spec["robot"]["urdf"] = "ur_description/urdf/ur5_robot.urdf"
    problem = load_problem(spec)
    assert problem.arm.urdf_path == (robots_dir() / "ur_description/urdf/ur5_robot.urdf").resolve()


def test_spec_urdf_without_name():
    spec = reach_spec("ur5")
    del spec["robot"]["name"]
    spec["robot"]["urdf"] = str(robots_dir() / "ur_description/urdf/ur5_robot.urdf")
    for term in spec["cost"]["running"] + spec["cost"]["terminal"]:
        if term["type"] == "frame_translation":
            term["frame"] = "tool0"
    assert load_problem(spec).arm.nq == 6


def test_name_and_urdf_that_disagree_are_refused():
    spec = reach_spec("ur5")
    spec["robot"]["urdf"] = "ur_description/urdf/ur5_gripper.urdf"
    with pytest.raises(SpecError, match=r"robot.name 'ur5' and robot.urdf 'ur_description/urdf/ur5_gripper.urdf' "
                                        r"disagree: example-robot-data's 'ur5' is 'ur_description/urdf/ur5_robot.urdf'"):
        load_problem(spec)


def test_missing_spec_urdf(tmp_path):
    spec = reach_spec("ur5")
    spec["robot"]["urdf"] = "nowhere/ur5_robot.urdf"
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    with pytest.raises(SpecError, match=r"robot.urdf 'nowhere/ur5_robot.urdf' not found \(looked at "
                                        r"'.*/nowhere/ur5_robot.urdf', '.*/robots/nowhere/ur5_robot.urdf'\)"):
        load_problem(tmp_path / "spec.json")


def test_floating_base_name_refused():
    spec = reach_spec("ur5")
    spec["robot"]["name"] = "go1"
    with pytest.raises(SpecError, match=r"robot 'go1' has a floating base.*free_flyer"):
        load_problem(spec)


def test_unknown_name_lists_what_is_accepted():
    spec = reach_spec("ur5")
    spec["robot"]["name"] = "kinova9"
    with pytest.raises(SpecError, match=r"unknown arm 'kinova9'; known arms: .*panda.*ur5.*; example-robot-data "
                                        r"fixed-base robots: .*kinova.*talos_arm"):
        load_problem(spec)


def test_joint_names_checked_against_the_model():
    spec = reach_spec("kinova")
    spec["robot"]["joint_names"] = spec["robot"]["joint_names"][::-1]
    with pytest.raises(SpecError, match=r"joint_names .* do not match .*same joints, other order"):
        load_problem(spec)
    spec["robot"]["joint_names"] = ["j2s6s200_joint_1", "nope"]
    with pytest.raises(SpecError, match=r"not joints of the model \['nope'\]"):
        load_problem(spec)


def test_bad_locked_joints_entry():
    spec = reach_spec("ur5")
    spec["robot"]["locked_joints"] = [{"name": "elbow_joint"}]
    with pytest.raises(SpecError, match=r"robot.locked_joints: expected a list of \{name, value\}"):
        load_problem(spec)
