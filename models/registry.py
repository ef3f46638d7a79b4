"""Curated arms from example-robot-data, with the metadata their URDFs lack.

Each entry names the URDF (and SRDF, for a reference posture) inside the
example-robot-data package, the end-effector frame, the joints to lock, and
torque limits where the URDF has none.  Any other URDF path is loaded with the
same machinery; these are simply the arms armstack is tested on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class ArmSpec:
    """What armstack knows about a registered arm.

    Attributes:
        name: registry key.
        urdf: path inside example-robot-data's ``robots`` folder.
        ee_frame: end-effector frame name.
        srdf: SRDF path inside ``robots`` holding ``posture`` (or None).
        posture: SRDF group state used as the reference posture (or None).
        reference_q: explicit reference posture [nq] where the SRDF has none.
        locked_joints: joint name -> value (rad or m), removed from the model.
        torque_limits: explicit limits [nu] in N·m overriding the URDF's.
        notes: where the curated numbers come from.
    """

    name: str
    urdf: str
    ee_frame: str
    srdf: str | None = None
    posture: str | None = None
    reference_q: tuple[float, ...] | None = None
    locked_joints: dict[str, float] = field(default_factory=dict)
    torque_limits: tuple[float, ...] | None = None
    notes: str = ""


ARMS: dict[str, ArmSpec] = {
    spec.name: spec
    for spec in (
        ArmSpec(
            name="ur5",
            urdf="ur_description/urdf/ur5_robot.urdf",
            ee_frame="tool0",
            # The SRDF has no posture; this is an elbow-up pose with the tool
            # pointing down, away from the stretched-out singularity at q = 0.
            reference_q=(0.0, -1.2, 1.5, -1.87, -1.57, 0.0),
            notes="URDF effort limits 150/150/150/28/28/28 N·m.",
        ),
        ArmSpec(
            name="ur10",
            urdf="ur_description/urdf/ur10_robot.urdf",
            ee_frame="tool0",
            reference_q=(0.0, -1.2, 1.5, -1.87, -1.57, 0.0),
            notes="URDF effort limits 330/330/150/54/54/54 N·m.",
        ),
        ArmSpec(
            name="panda",
            urdf="panda_description/urdf/panda.urdf",
            ee_frame="panda_hand_tcp",
            srdf="panda_description/srdf/panda.srdf",
            posture="default",
            locked_joints={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
            notes="Fingers locked closed -> 7 dof; URDF effort limits 87 (j1-4) and 12 (j5-7) N·m.",
        ),
        ArmSpec(
            name="xarm7",
            urdf="xarm_description/urdf/xarm7.urdf",
            ee_frame="link_eef",
            srdf="xarm_description/srdf/xarm7.srdf",
            posture="home",
            notes="URDF effort limits 50/50/30/30/30/20/20 N·m.",
        ),
        ArmSpec(
            name="z1",
            urdf="z1_description/urdf/z1.urdf",
            ee_frame="gripperStator",
            srdf="z1_description/srdf/z1.srdf",
            posture="arm_up",
            locked_joints={"jointGripper": 0.0},
            notes="Unitree Z1, gripper locked -> 6 dof; URDF effort limits 30/60/30/30/30/30 N·m.",
        ),
        ArmSpec(
            name="double_pendulum",
            urdf="double_pendulum_description/urdf/double_pendulum.urdf",
            ee_frame="link2",
            reference_q=(0.0, 0.0),
            # The URDF's effort (and position and velocity) limits are all 0,
            # i.e. unspecified.  2 N·m per joint is 2.7x the largest static
            # holding torque (0.749 N·m at joint1, q = [pi/2, 0]), so any pose
            # can be held; tasks that must swing set lower limits themselves.
            torque_limits=(2.0, 2.0),
            notes="q = 0 is upright, q = [pi, 0] hangs down. Curated torque limits 2 N·m per joint "
            "(URDF has 0). Joint damping 0.05 in the URDF is not part of the model.",
        ),
    )
}


def robots_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data package."""
    import example_robot_data

    # getModelPath returns the folder that contains the given subpath.
    return Path(example_robot_data.getModelPath(ARMS["ur5"].urdf)).resolve()


def registered_names() -> list[str]:
    """Names accepted by ``load_arm``, sorted."""
    return sorted(ARMS)


def reference_posture(spec: ArmSpec) -> np.ndarray | None:
    """The explicit reference posture of a spec, if it has one."""
    return None if spec.reference_q is None else np.array(spec.reference_q, dtype=float)
