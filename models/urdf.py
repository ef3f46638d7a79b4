"""URDF reading and rewriting (pure XML, no dynamics library).

armstack arms are serial or tree-shaped chains of 1-dof joints, so that the
configuration is Euclidean (``nq == nv``) and ``q ⊕ dq = q + dq``.  The helpers
here read a URDF with precise errors, map ``continuous`` joints to unbounded
``revolute`` ones (the same convention Drake uses), and weld locked joints at
their values by folding the joint motion into the fixed joint's origin, so that
Pinocchio and Drake are handed the same mechanism.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from armstack.models.errors import URDFError, UnknownNameError

MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
UNSUPPORTED_TYPES = ("floating", "planar")
# A URDF limit of this magnitude or more means "unbounded" (continuous joints
# are written with it, since urdfdom requires finite limits on revolute joints).
UNBOUNDED = 1e9


def read_urdf(path: str | Path) -> ET.Element:
    """Parse a URDF file and return its ``<robot>`` element.

    Raises:
        URDFError: the file is missing, is not XML, or is not a ``<robot>``.
    """
    path = Path(path)
    if not path.is_file():
        raise URDFError(f"URDF file not found: {str(path)!r}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise URDFError(f"malformed URDF XML in {str(path)!r}: {exc}") from exc
    if root.tag != "robot":
        raise URDFError(f"{str(path)!r}: expected a <robot> root element, got <{root.tag}>")
    return root


def joints(root: ET.Element) -> list[ET.Element]:
    """All ``<joint>`` elements of the robot, in file order."""
    return root.findall("joint")


def movable_joint_names(root: ET.Element) -> list[str]:
    """Names of the 1-dof joints, in file order."""
    return [j.get("name") for j in joints(root) if j.get("type") in MOVABLE_TYPES]


def check_arm_urdf(root: ET.Element, source: str) -> None:
    """Reject URDFs that armstack cannot treat as an arm.

    Raises:
        URDFError: no movable joint, or a floating/planar joint.
    """
    for j in joints(root):
        if j.get("type") in UNSUPPORTED_TYPES:
            raise URDFError(
                f"{source}: joint {j.get('name')!r} has type {j.get('type')!r}; armstack arms "
                f"have fixed-base 1-dof joints ({', '.join(MOVABLE_TYPES)})"
            )
    if not movable_joint_names(root):
        raise URDFError(
            f"{source}: no movable joint; expected at least one joint of type "
            f"{', '.join(MOVABLE_TYPES)}"
        )


def _origin(joint: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    o = joint.find("origin")
    xyz = np.zeros(3) if o is None else np.array([float(s) for s in o.get("xyz", "0 0 0").split()])
    rpy = np.zeros(3) if o is None else np.array([float(s) for s in o.get("rpy", "0 0 0").split()])
    return xyz, rpy


def _axis(joint: ET.Element) -> np.ndarray:
    a = joint.find("axis")
    axis = np.array([1.0, 0.0, 0.0]) if a is None else np.array([float(s) for s in a.get("xyz").split()])
    return axis / np.linalg.norm(axis)


def normalized(root: ET.Element, locked: dict[str, float] | None = None) -> ET.Element:
    """Return a copy of the robot with continuous joints made unbounded revolute
    joints and each joint in ``locked`` welded at its value.

    Args:
        root: the ``<robot>`` element (not modified).
        locked: joint name -> locked position (rad or m).

    Raises:
        UnknownNameError: a locked joint is not a movable joint of the robot.
    """
    root = copy.deepcopy(root)
    locked = dict(locked or {})
    names = movable_joint_names(root)
    for name in locked:
        if name not in names:
            raise UnknownNameError(
                f"locked joint {name!r} is not a movable joint; movable joints: {', '.join(names)}"
            )
    for j in joints(root):
        name, jtype = j.get("name"), j.get("type")
        if name in locked:
            _weld(j, float(locked[name]))
        elif jtype == "continuous":
            j.set("type", "revolute")
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit", effort="0", velocity="0")
            lim.set("lower", f"{-UNBOUNDED:g}")
            lim.set("upper", f"{UNBOUNDED:g}")
    return root


def _weld(joint: ET.Element, value: float) -> None:
    """Turn a 1-dof joint into a fixed joint at ``value``."""
    xyz, rpy = _origin(joint)
    R0 = Rotation.from_euler("xyz", rpy)  # URDF rpy: extrinsic roll-pitch-yaw
    axis = _axis(joint)
    if joint.get("type") == "prismatic":
        xyz = xyz + R0.apply(axis * value)
        R = R0
    else:
        R = R0 * Rotation.from_rotvec(axis * value)
    for child in list(joint):
        if child.tag in ("origin", "axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"):
            joint.remove(child)
    joint.set("type", "fixed")
    o = ET.SubElement(joint, "origin")
    o.set("xyz", " ".join(repr(float(c)) for c in xyz))
    o.set("rpy", " ".join(repr(float(c)) for c in R.as_euler("xyz")))


def to_string(root: ET.Element) -> str:
    """Serialise a robot element to a URDF string."""
    return ET.tostring(root, encoding="unicode")


def scaled_link_inertia(root: ET.Element, link: str, factor: float) -> ET.Element:
    """A copy of the robot with ``link``'s mass and rotational inertia scaled
    by ``factor`` (same centre of mass): a heavier or lighter link.

    Raises:
        UnknownNameError: no such link with an <inertial>.
    """
    root = copy.deepcopy(root)
    for el in root.findall("link"):
        if el.get("name") == link and el.find("inertial") is not None:
            inertial = el.find("inertial")
            mass = inertial.find("mass")
            mass.set("value", repr(float(mass.get("value")) * factor))
            inertia = inertial.find("inertia")
            if inertia is not None:
                for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                    if inertia.get(key) is not None:
                        inertia.set(key, repr(float(inertia.get(key)) * factor))
            return root
    names = [el.get("name") for el in root.findall("link") if el.find("inertial") is not None]
    raise UnknownNameError(f"no link {link!r} with inertia; links with inertia: {', '.join(names)}")
