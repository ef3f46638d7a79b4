"""URDF reading and rewriting (pure XML, no dynamics library).

armstack arms are serial or tree-shaped chains of 1-dof joints, so that the
configuration is Euclidean (``nq == nv``) and ``q ⊕ dq = q + dq``.  The helpers
here read a URDF with precise errors, map ``continuous`` joints to unbounded
``revolute`` ones (the same convention Drake uses), and weld locked joints at
their values by folding the joint motion into the fixed joint's origin, so that
Pinocchio and Drake are handed the same mechanism.

Mimic joints: ``<mimic joint="leader" multiplier="m" offset="c"/>`` means
q = m·q_leader + c.  armstack models every joint as an independent, actuated
1-dof joint (Pinocchio is asked for no mimic joints, so ``nq == nv``), which a
mimic coupling is not.  ``mimic_locks`` therefore resolves every coupling by
locking:

- a ``<mimic>`` on a fixed joint (in the file, or welded by a lock) constrains
  nothing and is dropped (``normalized``);
- a joint that mimics a locked (or fixed) joint is locked at its mimic value;
- a joint that mimics a free joint is locked together with its leader, the
  leader at its reference value (the Panda's second finger with the first);
- a ``<mimic>`` naming a joint the robot does not have is a ``URDFError``
  unless the joint carrying it is locked.

The locks are returned to the caller (``models.Arm.locked_joints``), so that
the Drake plant welds exactly the same joints.

Also read here: the joints ``<transmission>`` elements drive
(``transmission_joints``: the default actuated joints of ``models.load_arm``)
and the viscous ``<dynamics damping>`` of each joint (``joint_damping``).  A
joint whose parent link is an undeclared "world" is attached to the world, as
Drake reads it (Drake's own Acrobot.urdf does this).
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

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


def transmission_joints(root: ET.Element) -> list[str]:
    """Names of the joints the robot's ``<transmission>`` elements drive, in
    file order, without repeats.  Both spellings are read: ``<joint name=.../>``
    as a child of ``<transmission>`` (ROS ``transmission_interface``, Drake's
    ``SimpleTransmission``) and the older ``<joint>`` text form."""
    out: list[str] = []
    for trans in root.findall("transmission"):
        for j in trans.findall("joint"):
            name = (j.get("name") or (j.text or "")).strip()
            if name and name not in out:
                out.append(name)
    return out


#: The largest joint damping (N·m·s/rad, or N·s/m) and dry friction (N·m, or N)
#: a URDF may give: a hundred times the stiffest damping of a shipped arm
#: (xarm7's 10 N·m·s/rad, a simulator's tuning), far beyond any physical joint.
MAX_JOINT_DAMPING = 1e3
MAX_JOINT_FRICTION = 1e3


def check_joint_dynamics(root: ET.Element, source: str = "URDF") -> None:
    """Check every joint's ``<dynamics damping= friction=>`` before a parser
    reads them: each a finite number in [0, ``MAX_JOINT_DAMPING``] (N·m·s/rad)
    or [0, ``MAX_JOINT_FRICTION``] (N·m).

    Raises:
        URDFError: naming the joint, the attribute and its value.
    """
    for j in joints(root):
        dyn = j.find("dynamics")
        if dyn is None:
            continue
        for attr, hi, unit in (("damping", MAX_JOINT_DAMPING, "N·m·s/rad"), ("friction", MAX_JOINT_FRICTION, "N·m")):
            text = dyn.get(attr)
            if text is None:
                continue
            try:
                value = float(text)
            except ValueError:
                value = float("nan")
            if not (np.isfinite(value) and 0 <= value <= hi):
                raise URDFError(f"{source}: joint {j.get('name')!r}: expected <dynamics {attr}> a finite number "
                                f">= 0 and <= {hi:g} ({unit}), got {text!r}")


def joint_damping(root: ET.Element, source: str = "URDF") -> dict[str, float]:
    """Joint name -> viscous damping ``<dynamics damping="...">`` (N·m·s/rad,
    or N·s/m for prismatic joints) of every 1-dof joint that gives a nonzero one.

    Raises:
        URDFError: a damping that is not a finite number >= 0.
    """
    out = {}
    for j in joints(root):
        dyn = j.find("dynamics")
        if j.get("type") not in MOVABLE_TYPES or dyn is None or dyn.get("damping") is None:
            continue
        try:
            value = float(dyn.get("damping"))
        except ValueError:
            value = float("nan")
        if not (np.isfinite(value) and value >= 0):
            raise URDFError(f"{source}: joint {j.get('name')!r}: expected <dynamics damping> a finite number "
                            f">= 0 (N·m·s/rad), got {dyn.get('damping')!r}")
        if value != 0.0:
            out[j.get("name")] = value
    return out


def _origin(joint: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    o = joint.find("origin")
    xyz = np.zeros(3) if o is None else np.array([float(s) for s in o.get("xyz", "0 0 0").split()])
    rpy = np.zeros(3) if o is None else np.array([float(s) for s in o.get("rpy", "0 0 0").split()])
    return xyz, rpy


def _axis(joint: ET.Element) -> np.ndarray:
    a = joint.find("axis")
    axis = np.array([1.0, 0.0, 0.0]) if a is None else np.array([float(s) for s in a.get("xyz").split()])
    return axis / np.linalg.norm(axis)


def child_links(root: ET.Element) -> dict[str, str]:
    """Joint name -> name of its child link."""
    out = {}
    for j in joints(root):
        child = j.find("child")
        if child is not None:
            out[j.get("name")] = child.get("link")
    return out


def mimic(joint: ET.Element) -> tuple[str, float, float] | None:
    """``(leader, multiplier, offset)`` of a joint's ``<mimic>``, or None.

    Raises:
        URDFError: a <mimic> without a leader, or with a non-numeric factor.
    """
    m = joint.find("mimic")
    if m is None:
        return None
    leader = m.get("joint")
    try:
        multiplier, offset = float(m.get("multiplier", "1")), float(m.get("offset", "0"))
    except ValueError as exc:
        raise URDFError(f"joint {joint.get('name')!r}: malformed <mimic>: {exc}") from exc
    if not leader:
        raise URDFError(f"joint {joint.get('name')!r}: <mimic> names no joint")
    return leader.strip(), multiplier, offset


def default_position(joint: ET.Element) -> float:
    """0 moved inside the joint's position limits, where it has some (rad or m)."""
    lim = joint.find("limit")
    if lim is None or joint.get("type") == "continuous":
        return 0.0
    lo, hi = float(lim.get("lower", "0")), float(lim.get("upper", "0"))
    return float(np.clip(0.0, lo, hi)) if lo < hi else 0.0


def mimic_locks(root: ET.Element, locked: dict[str, float] | None = None, reference=None,
                source: str = "URDF") -> dict[str, float]:
    """The locks that resolve every mimic coupling of the robot (see module docstring).

    Args:
        root: the ``<robot>`` element.
        locked: joint name -> value of the joints locked by request.
        reference: joint name -> reference value (rad or m) at which a leader
            is locked with its followers; joints it lacks use ``default_position``.
        source: names the file in error messages.

    Returns:
        ``locked`` plus the joints locked to resolve mimic couplings.

    Raises:
        URDFError: a free joint mimics a joint the robot does not have, or
            mimic couplings form a cycle.
    """
    locked = dict(locked or {})
    reference = dict(reference or {})
    by_name = {j.get("name"): j for j in joints(root)}
    followers = {}
    for j in joints(root):
        coupling = mimic(j) if j.get("type") in MOVABLE_TYPES else None
        if coupling is not None:
            followers[j.get("name")] = coupling
    for name, (leader, _, _) in followers.items():
        if name not in locked and leader not in by_name:
            raise URDFError(
                f"{source}: joint {name!r} mimics {leader!r}, which is not a joint of the robot; "
                f"lock it (locked_joints={{{name!r}: value}}) or fix its <mimic>"
            )

    def propagate() -> None:
        changed = True
        while changed:
            changed = False
            for name, (leader, mult, offset) in followers.items():
                if name in locked:
                    continue
                if leader in locked:
                    locked[name] = mult * float(locked[leader]) + offset
                    changed = True
                elif by_name[leader].get("type") not in MOVABLE_TYPES:  # a fixed leader sits at 0
                    locked[name] = offset
                    changed = True

    propagate()
    for name in list(followers):
        if name in locked:
            continue
        top, seen = name, {name}
        while top in followers and top not in locked:
            top = followers[top][0]
            if top in seen:
                raise URDFError(f"{source}: mimic joints form a cycle through {sorted(seen)!r}")
            seen.add(top)
        if top not in locked:
            locked[top] = float(reference.get(top, default_position(by_name[top])))
        propagate()
    return locked


def normalized(root: ET.Element, locked: dict[str, float] | None = None) -> ET.Element:
    """Return a copy of the robot with continuous joints made unbounded revolute
    joints and each joint in ``locked`` welded at its value; ``<mimic>``
    elements left on fixed joints, or naming a fixed joint, are dropped; an
    undeclared parent link named "world" is declared (an empty link: the world).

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
    # A parent link the file never declares, named "world", is the world (as
    # Drake reads it: Acrobot.urdf welds its base to an undeclared "world").
    declared = {el.get("name") for el in root.findall("link")}
    parents = {j.find("parent").get("link") for j in joints(root) if j.find("parent") is not None}
    if "world" in parents and "world" not in declared:
        root.insert(0, ET.Element("link", name="world"))
    fixed = {j.get("name") for j in joints(root) if j.get("type") not in MOVABLE_TYPES}
    for j in joints(root):
        for m in j.findall("mimic"):
            if j.get("name") in fixed or (m.get("joint") or "").strip() in fixed:
                j.remove(m)
    return root


def _weld(joint: ET.Element, value: float) -> None:
    """Turn a 1-dof joint into a fixed joint at ``value``."""
    from scipy.spatial.transform import Rotation  # here: 0.3 s of every import otherwise (locked joints only)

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


def moving_links(root: ET.Element) -> list[str]:
    """Links that move with some 1-dof joint (every link below one), in file order."""
    children: dict[str, list[str]] = {}
    for j in joints(root):
        parent, child = j.find("parent"), j.find("child")
        if parent is not None and child is not None:
            children.setdefault(parent.get("link"), []).append(child.get("link"))
    moving: set[str] = set()
    stack = [j.find("child").get("link") for j in joints(root)
             if j.get("type") in MOVABLE_TYPES and j.find("child") is not None]
    while stack:
        link = stack.pop()
        if link not in moving:
            moving.add(link)
            stack.extend(children.get(link, []))
    return [el.get("name") for el in root.findall("link") if el.get("name") in moving]


def check_inertials(root: ET.Element, source: str = "URDF") -> None:
    """Reject a moving link whose ``<inertial>`` no rigid body can have.

    A mass must be finite and >= 0, and the rotational inertia about the centre
    of mass must have principal moments that are >= 0 and satisfy the triangle
    inequality (I1 + I2 >= I3), the test Drake's parser applies (here with a
    tolerance of 16 machine epsilons of the trace).  Drake replaces an inertia
    that fails it, so the simulated plant would not be the Pinocchio model.  Links
    that do not move (welded to the base) do not enter the dynamics and are
    not checked.

    Raises:
        URDFError: naming the link and the offending values.
    """
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    by_name = {el.get("name"): el for el in root.findall("link")}
    for name in moving_links(root):
        inertial = by_name[name].find("inertial") if name in by_name else None
        if inertial is None:
            continue
        try:
            m_el, i_el = inertial.find("mass"), inertial.find("inertia")
            mass = float(m_el.get("value")) if m_el is not None else 0.0
            c = {k: float(i_el.get(k, "0")) if i_el is not None else 0.0 for k in keys}
        except (TypeError, ValueError) as exc:
            raise URDFError(f"{source}: link {name!r}: malformed <inertial>: {exc}") from exc
        if not np.isfinite(mass) or mass < 0:
            raise URDFError(f"{source}: link {name!r}: expected a mass >= 0 kg, got {mass!r}")
        inertia = np.array([[c["ixx"], c["ixy"], c["ixz"]], [c["ixy"], c["iyy"], c["iyz"]],
                            [c["ixz"], c["iyz"], c["izz"]]])
        if not np.all(np.isfinite(inertia)):
            raise URDFError(f"{source}: link {name!r}: expected a finite <inertia>, got {c}")
        moments = np.sort(np.linalg.eigvalsh(inertia))
        tol = 16 * np.finfo(float).eps * max(float(np.trace(inertia)), np.finfo(float).tiny)
        if moments[0] < -tol or moments[0] + moments[1] < moments[2] - tol:
            why = "one is negative" if moments[0] < -tol else "I1 + I2 < I3 (the triangle inequality fails)"
            raise URDFError(
                f"{source}: link {name!r}: its <inertia> is not physically valid: principal moments "
                f"{', '.join(f'{x:.6g}' for x in moments)} kg·m², {why}; no rigid body has it, and Drake "
                f"would replace it, so the plant would differ from the model: fix the <inertia> of {name!r}"
            )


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
