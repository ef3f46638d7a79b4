"""Which robots ``load_arm`` knows by name, and where their files are.

Two sources of names:

- ``ARMS``: curated arms, with the metadata their URDFs lack (end-effector
  frame, joints to lock, a reference posture, torque limits where the URDF has
  none).  These are the arms armstack is tested and tuned on.
- example-robot-data's own loader list (``example_robot_data.robots_loader.ROBOTS``):
  every fixed-base robot there is accepted by name too.  Its URDF and SRDF are
  found from the loader class (``path``, ``urdf_subpath``, ``urdf_filename``,
  ``srdf_subpath``, ``srdf_filename``, ``ref_posture``) through the package's
  ``getModelPath``, never from a list kept here; robots the loader builds
  with a free-flyer root joint (``free_flyer = True``: legged robots,
  humanoids, drones, mobile bases) are refused, as armstack arms are fixed-base.

Any other URDF path is loaded with the same machinery.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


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
        joint_damping: whether the URDF's joint damping is part of the arm
            (True, ``load_arm``'s rule); False drops it on the model and the
            plant alike, silently (a documented default, said in ``notes``;
            ``load_arm(name, joint_damping=False)`` on another arm warns).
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
    joint_damping: bool = True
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
            # The URDF's damping (10/10/5/5/5/2/2 N·m·s/rad, a simulator's
            # tuning) is a 1.5e4 1/s mode on the wrist's light links: an
            # explicit step diverges unless dt < 0.14 ms.  Dropped, on the
            # model and the plant (the notes say so).
            joint_damping=False,
            notes="URDF effort limits 50/50/30/30/30/20/20 N·m. Joint damping dropped, on the model and the plant.",
        ),
        ArmSpec(
            name="z1",
            urdf="z1_description/urdf/z1.urdf",
            ee_frame="gripperStator",
            srdf="z1_description/srdf/z1.srdf",
            posture="arm_up",
            locked_joints={"jointGripper": 0.0},
            # The URDF's damping (1-2 N·m·s/rad) is a 1.3e3 1/s mode at the
            # wrist: an explicit step diverges unless dt < 1.5 ms.  Dropped, on
            # the model and the plant (the notes say so).
            joint_damping=False,
            notes="Unitree Z1, gripper locked -> 6 dof; URDF effort limits 30/60/30/30/30/30 N·m. "
            "Joint damping dropped, on the model and the plant.",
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
            # The URDF's damping, 0.05 N·m·s/rad per joint, is a 133 1/s mode on
            # links this light (dt·lambda > 1 at the tasks' 10 ms) and takes
            # more energy than the 0.3 N·m swing-up can pump; the seed's
            # double pendulum, like problems/pendulum_swingup.json, is undamped.
            joint_damping=False,
            notes="q = 0 is upright, q = [pi, 0] hangs down. Curated torque limits 2 N·m per joint "
            "(URDF has 0). Joint damping 0.05 in the URDF is dropped, on the model and the plant.",
        ),
    )
}


def robots_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data package."""
    import example_robot_data

    # getModelPath returns the folder that contains the given subpath.
    return Path(example_robot_data.getModelPath(ARMS["ur5"].urdf)).resolve()


def registered_names() -> list[str]:
    """Names of the curated arms (``ARMS``), sorted."""
    return sorted(ARMS)


# ------------------------------------------------------- example-robot-data
@dataclass(frozen=True)
class ErdRobot:
    """An example-robot-data robot, as its loader class describes it.

    Attributes:
        name: the loader's key in ``example_robot_data.robots_loader.ROBOTS``.
        loader: the loader class.
        urdf: its URDF inside the ``robots`` folder (``path/urdf_subpath/urdf_filename``),
            or None for a robot described by an SDF file.
        srdf: its SRDF inside ``robots`` (``path/srdf_subpath/srdf_filename``), or None.
        posture: the loader's ``ref_posture`` (an SRDF group state), or None.
        free_flyer: the loader adds a free-flyer root joint (a floating base).
    """

    name: str
    loader: type
    urdf: str | None
    srdf: str | None
    posture: str | None
    free_flyer: bool

    @property
    def fixed_base(self) -> bool:
        """True when the loader builds the robot on a fixed base from a URDF."""
        return not self.free_flyer and self.urdf is not None

    def urdf_path(self) -> Path:
        """Absolute path of the URDF, found as the loader finds it (``getModelPath``)."""
        return _model_file(self.urdf)

    def srdf_path(self) -> Path | None:
        """Absolute path of the SRDF, or None when the loader has none (or it is missing)."""
        if self.srdf is None:
            return None
        try:
            return _model_file(self.srdf)
        except OSError:
            return None


def _model_file(subpath: str) -> Path:
    import example_robot_data

    return (Path(example_robot_data.getModelPath(subpath)) / subpath).resolve()


def _join(*parts: str) -> str:
    return "/".join(p.strip("/") for p in parts if p)


_ERD: dict[str, ErdRobot] | None = None


def erd_robots() -> dict[str, ErdRobot]:
    """Every robot example-robot-data's loader list names, by name (read once)."""
    global _ERD
    if _ERD is None:
        from example_robot_data.robots_loader import ROBOTS

        robots = {}
        for name, loader in ROBOTS.items():
            urdf = _join(loader.path, loader.urdf_subpath, loader.urdf_filename) if loader.urdf_filename else None
            srdf = _join(loader.path, loader.srdf_subpath, loader.srdf_filename) if loader.srdf_filename else None
            robots[name] = ErdRobot(
                name=name,
                loader=loader,
                urdf=urdf,
                srdf=srdf,
                posture=(loader.ref_posture or None) if srdf else None,
                free_flyer=bool(loader.free_flyer),
            )
        _ERD = robots
    return _ERD


def erd_fixed_base_names() -> list[str]:
    """Names of the fixed-base URDF robots of example-robot-data, sorted."""
    return sorted(name for name, robot in erd_robots().items() if robot.fixed_base)


def known_names() -> list[str]:
    """Every name ``load_arm`` accepts: the curated arms and example-robot-data's
    fixed-base robots, sorted."""
    return sorted(set(ARMS) | set(erd_fixed_base_names()))


def name_urdf(name: str) -> str | None:
    """The URDF a robot name stands for, inside the ``robots`` folder (None if unknown)."""
    if name in ARMS:
        return ARMS[name].urdf
    robot = erd_robots().get(name)
    return None if robot is None else robot.urdf


def urdf_agrees(name: str, urdf_path: str | Path) -> bool:
    """Whether ``urdf_path`` is the URDF of robot ``name``, or a copy of it.

    A copy or an edit keeps the file's name, so the file names are compared:
    for "ur5" (``ur_description/urdf/ur5_robot.urdf``) any ``.../ur5_robot.urdf``
    agrees, and ``ur5_gripper.urdf`` does not.
    """
    own = name_urdf(name)
    return own is not None and Path(own).name == Path(urdf_path).name
