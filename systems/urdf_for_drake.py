"""The arm's URDF rewritten into a form Drake parses and Meshcat draws.

``drake_urdf`` writes (or reuses) one file per arm and options, under
``default_cache_dir()/urdf`` (meshes under ``.../meshes``, ``systems.meshes``):

- continuous joints become unbounded revolute joints and locked joints are
  welded at their values (``models.urdf.normalized``, as for Pinocchio);
  ``arm.locked_joints`` includes the joints locked to resolve mimic couplings,
  and every <mimic> left is dropped, so Drake adds no coupler constraint the
  Pinocchio model lacks;
- <joint> elements are written in Pinocchio's traversal order: Drake numbers
  the dofs of a tree depth first, children in the order their joints are
  declared, while Pinocchio's URDF parser visits children in its own order;
  with the joints reordered, both number the dofs alike and x = [q, v] means
  the same on both sides for tree-shaped robots (Baxter, Tiago, hands) too;
- <collision> elements are dropped (no contact is simulated), and so are
  <transmission> elements (``systems.plant`` adds actuators, one per actuated
  joint ``arm.actuated_joints``, with ``arm.torque_limits`` as effort limits,
  so none is duplicated);
- joint <dynamics>: the viscous ``damping`` is kept when the arm honours it
  (``arm.damping``, the default of ``models.load_arm``), so Drake parses the
  damping itself, and dropped when the arm dropped it; dry friction and the
  other attributes are dropped (modelled on neither side);
- an undeclared parent link named "world" is declared (``models.urdf.normalized``),
  a link Drake takes to be the world body;
- ``package://PKG/...`` mesh names become absolute paths, and every visual mesh
  Meshcat cannot draw (.stl, .dae, ...) is converted to .obj
  (``systems.meshes.convert_mesh``), one .obj per colour, the colour carried
  as the visual's URDF material.

The file is keyed by the source URDF's path, modification time and size
(``systems.meshes.file_key``), the locked joints and the options, so repeated
calls reuse it; it is written atomically (``armstack.models.files``).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

from armstack.models import urdf
from armstack.models.errors import URDFError
from armstack.models.files import atomic_write_text
from armstack.systems.meshes import (
    MESHCAT_MESH_SUFFIXES,
    convert_mesh,
    default_cache_dir,
    file_key,
    resolve_mesh_filename,
)

# Bump when the rewriting changes, so stale cached URDFs are ignored.
_URDF_VERSION = "3"  # 2: joints in Pinocchio's order, <mimic> dropped; 3: damping as the arm, "world" link


def _material_rgba(material: ET.Element | None, named: dict[str, str]) -> str | None:
    """rgba string of a visual's <material>: its own <color>, else the robot-level one."""
    if material is None:
        return None
    color = material.find("color")
    if color is not None and color.get("rgba"):
        return color.get("rgba")
    return named.get(material.get("name", ""))


def _rgba_material(rgba: str) -> ET.Element:
    values = [float(s) for s in rgba.split()]
    mat = ET.Element("material", name="armstack_rgba_" + "_".join(f"{c:.4g}" for c in values))
    ET.SubElement(mat, "color", rgba=" ".join(f"{c:.6g}" for c in values))
    return mat


def strip_for_drake(root: ET.Element, *, keep_damping: bool = False) -> ET.Element:
    """Drop <collision>, <transmission>, joint <dynamics>, <safety_controller>
    and <mimic> (in place).

    With ``keep_damping`` the viscous ``damping`` attribute of <dynamics> is
    kept and its other attributes (friction, ...) are dropped.

    Returns:
        ``root``.
    """
    for trans in root.findall("transmission"):
        root.remove(trans)
    for link in root.findall("link"):
        for col in link.findall("collision"):
            link.remove(col)
    for joint in root.findall("joint"):
        # Drake warns that it ignores <safety_controller>; armstack uses the arm's limits.
        for extra in joint.findall("safety_controller"):
            joint.remove(extra)
        # armstack joints are independent (mimic couplings are locked at load); a
        # <mimic> would become a coupler constraint the Pinocchio model lacks.
        for extra in joint.findall("mimic"):
            joint.remove(extra)
        for dyn in joint.findall("dynamics"):
            damping = dyn.get("damping")
            joint.remove(dyn)
            if keep_damping and damping is not None and float(damping) != 0.0:
                ET.SubElement(joint, "dynamics", damping=damping)
    return root


def _rewrite_visuals(root: ET.Element, urdf_path: Path, mesh_dir: Path) -> None:
    """Make every visual mesh an absolute .obj/.gltf path with its colour, in place."""
    named = {}
    for mat in root.findall("material"):
        rgba = _material_rgba(mat, {})
        if rgba:
            named[mat.get("name", "")] = rgba
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            rgba = _material_rgba(visual.find("material"), named)
            if rgba is not None:  # inline the colour: no robot-level lookup left
                for mat in visual.findall("material"):
                    visual.remove(mat)
                visual.append(_rgba_material(rgba))
            if mesh is None:
                continue
            src = resolve_mesh_filename(mesh.get("filename", ""), urdf_path)
            if src.suffix.lower() in MESHCAT_MESH_SUFFIXES:
                mesh.set("filename", str(src))
                continue
            parts = convert_mesh(src, mesh_dir)
            index = list(link).index(visual)
            link.remove(visual)
            for k, (obj, part_rgba) in enumerate(parts):
                new = ET.fromstring(ET.tostring(visual))
                if len(parts) > 1 and new.get("name"):
                    new.set("name", f"{new.get('name')}_{k}")
                new.find("geometry/mesh").set("filename", str(obj))
                if rgba is None and part_rgba is not None:
                    for mat in new.findall("material"):
                        new.remove(mat)
                    new.append(_rgba_material(" ".join(str(c) for c in part_rgba)))
                link.insert(index + k, new)


def order_joints_like(root: ET.Element, model) -> ET.Element:
    """Reorder the <joint> elements of ``root`` (in place) into the order in
    which Pinocchio's ``model`` visits them (its joint and fixed-joint frames);
    joints the model does not list keep their place after the others.

    Returns:
        ``root``.
    """
    import pinocchio as pin

    rank: dict[str, int] = {}
    for i, frame in enumerate(model.frames):
        if frame.type in (pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT):
            rank.setdefault(frame.name, i)
    elements = root.findall("joint")
    if not elements:
        return root
    first = list(root).index(elements[0])
    for j in elements:
        root.remove(j)
    ordered = sorted(elements, key=lambda j: rank.get(j.get("name"), len(model.frames)))  # stable
    for k, j in enumerate(ordered):
        root.insert(first + k, j)
    return root


def mesh_filenames(root: ET.Element) -> list[str]:
    """Every <mesh filename> of the robot (visual and collision), in file order."""
    return [m.get("filename", "") for m in root.iter("mesh")]


def drake_urdf(
    arm, *, cache_dir: str | Path | None = None, keep_damping: bool | None = None, visuals: bool = True
) -> Path:
    """Write (or reuse) a Drake-ready URDF of ``arm`` and return its path.

    See the module docstring for what is rewritten.  The file is named after
    the arm and keyed on its URDF (path, mtime, size), its locked joints and the
    options; an existing file whose meshes are all present is returned as is.

    Args:
        arm: a ``models.Arm``.
        cache_dir: cache root (default ``~/.cache/armstack``); meshes go to
            ``cache_dir/meshes``, URDFs to ``cache_dir/urdf``.
        keep_damping: keep joint viscous damping (N·m·s/rad) from the URDF;
            default: when the arm honours it (``arm.damping`` not all zero).
        visuals: keep (and convert) visual geometry; ``False`` drops it, for
            plants that are never drawn.

    Returns:
        Path of the written URDF.

    Raises:
        URDFError: the URDF, or a mesh it names, is missing or cannot be converted.
    """
    if keep_damping is None:
        keep_damping = bool(getattr(arm, "damping", None) is not None and arm.damping.any())
    cache = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    src = Path(arm.urdf_path)
    if not src.is_file():
        raise URDFError(f"URDF file not found: {str(src)!r}")
    locked = json.dumps(sorted((k, float(v)) for k, v in arm.locked_joints.items()))
    key = file_key(src, extra=f"|{locked}|{keep_damping}|{visuals}|urdf{_URDF_VERSION}")
    out = cache / "urdf" / f"{arm.name}-{key}.urdf"
    if out.is_file():
        try:
            if all(Path(f).is_file() for f in mesh_filenames(ET.parse(out).getroot())):
                return out
        except ET.ParseError:
            pass  # damaged cache entry: write it again
    root = urdf.normalized(urdf.read_urdf(src), arm.locked_joints)
    strip_for_drake(root, keep_damping=keep_damping)
    order_joints_like(root, arm.model)
    if visuals:
        _rewrite_visuals(root, src, cache / "meshes")
    else:
        for link in root.findall("link"):
            for visual in link.findall("visual"):
                link.remove(visual)
    atomic_write_text(out, '<?xml version="1.0"?>\n' + urdf.to_string(root))
    return out


__all__ = ["drake_urdf", "mesh_filenames", "order_joints_like", "strip_for_drake"]
