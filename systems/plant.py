"""The simulated arm: a Drake MultibodyPlant built from the arm's own URDF.

The plant and the controller's Pinocchio model (``models.Arm``) come from the
same mechanism, so that, with x = [q, v] and u = tau in armstack's q order
(``arm.joint_names``),

    M(q) vdot + C(q, v) v + g(q) = tau

holds with the same M, C(q, v) v and g(q) on both sides.  In Drake's terms
M = ``CalcMassMatrix``, C(q, v) v = ``CalcBiasTerm`` (which excludes gravity)
and g(q) = -``CalcGravityGeneralizedForces`` (Drake returns the generalized
force *of* gravity, tau_g = -g(q)).

``drake_urdf`` rewrites the arm's URDF into a form Drake parses and Meshcat
draws:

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
  <transmission> elements (actuators are added here, one per movable joint,
  with ``arm.torque_limits`` as effort limits, so none is duplicated);
- joint <dynamics> (damping, friction) are dropped, since the armstack model
  has none (``keep_damping=True`` keeps the viscous damping);
- ``package://PKG/...`` mesh names become absolute paths, and every visual mesh
  Meshcat cannot draw (.stl, .dae, ...) is converted to .obj with trimesh, one
  .obj per colour, the colour carried as the visual's URDF material; a mesh of
  more than ``MAX_MESH_FACES`` triangles is decimated to about that many, so
  that HTML replays stay small (< 10 MB for every registered arm).

Both the converted meshes and the URDF are cached (by default under
``~/.cache/armstack``: ``meshes/`` and ``urdf/``), keyed by the source files'
path, modification time and size, so repeated calls reuse them.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np

from armstack.models import registry, urdf
from armstack.models.errors import URDFError
from armstack.systems.files import sigterm_as_exit

# Bump when the rewriting or conversion changes, so stale cache entries are ignored
# (_CACHE_VERSION keys meshes and URDFs, _URDF_VERSION the URDF rewriting alone).
_CACHE_VERSION = "3"
_URDF_VERSION = "2"  # 2: joints in Pinocchio's order, <mimic> dropped
# Mesh formats Drake's Meshcat draws as they are.
MESHCAT_MESH_SUFFIXES = (".obj", ".gltf")
# trimesh's colour for geometry that has none (STL): treated as "no colour".
_TRIMESH_DEFAULT_RGBA = (102, 102, 102, 255)
# Converted meshes with more triangles are decimated to about this many: the CAD
# meshes of example-robot-data (up to 56k triangles a link) made the HTML
# replays of panda and z1 46 MB and 68 MB; at 4000 a link every arm's is < 10 MB.
MAX_MESH_FACES = 4000
# Parts of a decimated mesh with at most this many triangles are kept as they are.
_SMALL_PART_FACES = 200
# Decimal digits of the .obj vertex coordinates: 1e-6 of a metre.
_OBJ_DIGITS = 6


def default_cache_dir() -> Path:
    """``~/.cache/armstack``: holds ``meshes/`` (converted meshes) and ``urdf/``."""
    return Path.home() / ".cache" / "armstack"


# --------------------------------------------------------------------- files
def _atomic_write(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``
    (removed again on any exception, Ctrl-C and SIGTERM included)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with sigterm_as_exit():
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data.encode() if isinstance(data, str) else data)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def _file_key(*paths: Path, extra: str = "") -> str:
    """Hash of each file's resolved path, mtime and size, plus ``extra``."""
    h = hashlib.sha256(_CACHE_VERSION.encode())
    for p in paths:
        st = p.stat()
        h.update(f"|{p.resolve()}|{st.st_mtime_ns}|{st.st_size}".encode())
    h.update(extra.encode())
    return h.hexdigest()[:16]


def resolve_mesh_filename(filename: str, urdf_path: Path) -> Path:
    """Absolute path of a URDF mesh ``filename``.

    ``package://PKG/rest`` is looked up as ``BASE/PKG/rest`` or, where BASE is
    itself named PKG, ``BASE/rest``, for BASE the URDF file's folder and its
    ancestors, then example-robot-data's ``robots`` folder and its ancestors.
    ``file://`` names are absolute; other names are relative to the URDF file.

    Raises:
        URDFError: no such file, naming the mesh, the URDF and the folders tried.
    """
    urdf_dir = Path(urdf_path).resolve().parent
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        bases = [urdf_dir, *urdf_dir.parents]
        try:
            robots = registry.robots_dir()
            bases += [robots, *robots.parents]
        except Exception:  # example-robot-data missing: only the URDF's ancestors
            pass
        for base in dict.fromkeys(bases):
            for cand in ((base / rest) if base.name == pkg else None, base / pkg / rest):
                if cand is not None and cand.is_file():
                    return cand
        raise URDFError(
            f"mesh {filename!r} in {str(urdf_path)!r} not found: no folder named {pkg!r} holding "
            f"{rest!r} in {str(urdf_dir)!r}, its parents, or example-robot-data's robots folder"
        )
    path = Path(filename[len("file://") :] if filename.startswith("file://") else filename)
    path = path if path.is_absolute() else urdf_dir / path
    if not path.is_file():
        raise URDFError(f"mesh {filename!r} in {str(urdf_path)!r} not found (looked at {str(path)!r})")
    return path


# -------------------------------------------------------------------- meshes
def _rgba_of(geometry) -> tuple[float, float, float, float] | None:
    """The main colour trimesh reads for a mesh, as URDF rgba in [0, 1] (or None)."""
    visual = geometry.visual
    color = None
    material = getattr(visual, "material", None)
    if material is not None:
        color = getattr(material, "baseColorFactor", None)
        if color is None:
            color = getattr(material, "main_color", None)
    elif getattr(visual, "kind", None) in ("face", "vertex"):
        color = visual.main_color
    if color is None:
        return None
    color = np.asarray(color, dtype=float).reshape(-1)
    if color.size == 3:
        color = np.append(color, 255.0)
    if tuple(int(c) for c in color) == _TRIMESH_DEFAULT_RGBA:
        return None
    if color.max() > 1.0:
        color = color / 255.0
    return tuple(round(float(c), 4) for c in color[:4])


def decimate(mesh, face_count: int):
    """``mesh`` with about ``face_count`` triangles (quadric edge collapse).

    Vertices at the same position are merged first (CAD exports split them at
    every normal or texture seam, which would stop edges from collapsing);
    colours, texture coordinates and normals are dropped, and the viewer
    computes normals from the faces.  Uses ``fast_simplification`` (the
    Fast-Quadric-Mesh-Simplification library) through trimesh.

    Args:
        mesh: a ``trimesh.Trimesh``.
        face_count: target number of triangles (> 0).

    Returns:
        A new ``trimesh.Trimesh``; ``mesh`` itself when it has no more than
        ``face_count`` triangles.
    """
    import trimesh

    if len(mesh.faces) <= face_count:
        return mesh
    merged = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, process=True)
    if len(merged.faces) <= face_count:
        return merged
    return merged.simplify_quadric_decimation(face_count=int(face_count))


def convert_mesh(
    src: Path, mesh_dir: Path, *, max_faces: int | None = MAX_MESH_FACES
) -> list[tuple[Path, tuple[float, ...] | None]]:
    """Convert a mesh file to Wavefront .obj files Meshcat can draw, cached.

    The scene graph's transforms are applied, and geometry is grouped by
    colour: one .obj per colour.  Units and up-axis are taken as stored (every
    registered arm's .dae is in metres, Z up).  A file with more than
    ``max_faces`` triangles is decimated (see ``decimate``) to about that many,
    shared among its colour parts in proportion to their size, which keeps
    HTML replays small.

    Args:
        src: the mesh file (.stl, .dae, ... anything trimesh reads).
        mesh_dir: cache folder; reused when ``src``'s path, mtime and size match.
        max_faces: triangle budget of the whole file; ``None`` keeps every triangle.

    Returns:
        [(obj_path, rgba or None)], rgba in [0, 1], None where the file has no colour.

    Raises:
        URDFError: trimesh cannot read the file, or it holds no triangles.
    """
    key = _file_key(src, extra=f"|max_faces={max_faces}")
    manifest = mesh_dir / f"{src.stem}-{key}.json"
    if manifest.is_file():
        try:
            parts = [(Path(p), None if c is None else tuple(c)) for p, c in json.loads(manifest.read_text())]
            if parts and all(p.is_file() for p, _ in parts):
                return parts
        except (ValueError, TypeError):
            pass  # unreadable manifest: convert again
    try:
        import trimesh

        scene = trimesh.load(str(src), force="scene")
        meshes = [
            m for m in scene.dump() if isinstance(m, trimesh.Trimesh) and len(m.faces) > 0
        ]
    except Exception as exc:  # trimesh raises many types (ValueError, KeyError, ImportError, ...)
        is_dae = src.suffix.lower() == ".dae"
        hint = " (reading .dae needs pycollada: pip install pycollada)" if is_dae else ""
        raise URDFError(f"cannot convert mesh {str(src)!r} to .obj: {exc!r}{hint}") from exc
    if not meshes:
        raise URDFError(f"cannot convert mesh {str(src)!r} to .obj: it holds no triangles")
    groups: dict[tuple | None, list] = {}
    for m in meshes:
        groups.setdefault(_rgba_of(m), []).append(m)
    merged = [trimesh.util.concatenate(g) if len(g) > 1 else g[0] for g in groups.values()]
    total = sum(len(m.faces) for m in merged)
    parts = []
    for i, (rgba, mesh) in enumerate(zip(groups, merged)):
        normals = True
        if max_faces is not None and total > max_faces and len(mesh.faces) > _SMALL_PART_FACES:
            target = max(_SMALL_PART_FACES, round(len(mesh.faces) * max_faces / total))
            try:
                mesh = decimate(mesh, target)
                # No normals: three.js computes one per face, crisp at CAD edges, where
                # trimesh's averaged vertex normals blotch; and the file is a third smaller.
                normals = False
            except Exception as exc:  # fast_simplification missing or failing: bigger, still drawable
                warnings.warn(f"mesh {str(src)!r} kept at {len(mesh.faces)} triangles: {exc!r}", stacklevel=2)
        text = trimesh.exchange.obj.export_obj(
            mesh,
            include_normals=normals,
            include_color=False,
            include_texture=False,
            digits=_OBJ_DIGITS,
            header=None,
        )
        out = mesh_dir / f"{src.stem}-{key}-{i}.obj"
        _atomic_write(out, text)
        parts.append((out, rgba))
    _atomic_write(manifest, json.dumps([[str(p), c] for p, c in parts]))
    return parts


# ---------------------------------------------------------------------- URDF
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
    arm, *, cache_dir: str | Path | None = None, keep_damping: bool = False, visuals: bool = True
) -> Path:
    """Write (or reuse) a Drake-ready URDF of ``arm`` and return its path.

    See the module docstring for what is rewritten.  The file is named after
    the arm and keyed on its URDF (path, mtime, size), its locked joints and the
    options; an existing file whose meshes are all present is returned as is.

    Args:
        arm: a ``models.Arm``.
        cache_dir: cache root (default ``~/.cache/armstack``); meshes go to
            ``cache_dir/meshes``, URDFs to ``cache_dir/urdf``.
        keep_damping: keep joint viscous damping (N·m·s/rad) from the URDF.
        visuals: keep (and convert) visual geometry; ``False`` drops it, for
            plants that are never drawn.

    Returns:
        Path of the written URDF.

    Raises:
        URDFError: the URDF, or a mesh it names, is missing or cannot be converted.
    """
    cache = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    src = Path(arm.urdf_path)
    if not src.is_file():
        raise URDFError(f"URDF file not found: {str(src)!r}")
    locked = json.dumps(sorted((k, float(v)) for k, v in arm.locked_joints.items()))
    key = _file_key(src, extra=f"|{locked}|{keep_damping}|{visuals}|urdf{_URDF_VERSION}")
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
    _atomic_write(out, '<?xml version="1.0"?>\n' + urdf.to_string(root))
    return out


# --------------------------------------------------------------------- plant
class ArmPlant(NamedTuple):
    """Handles of an arm added to a DiagramBuilder.

    Attributes:
        plant: the finalized ``MultibodyPlant`` (named "plant").
        scene_graph: its ``SceneGraph``.
        model_instance: the arm's ``ModelInstanceIndex``.
    """

    plant: object
    scene_graph: object
    model_instance: object


def _root_link(root: ET.Element) -> str:
    children = {j.find("child").get("link") for j in root.findall("joint") if j.find("child") is not None}
    roots = [link.get("name") for link in root.findall("link") if link.get("name") not in children]
    if len(roots) != 1:
        raise URDFError(f"expected one root link, got {roots!r}")
    return roots[0]


def _populate(plant, arm, path: Path, *, gravity: bool, payload=None, friction=None):
    """Parse ``path`` into ``plant``, weld it, set limits and actuators, add the
    payload, Finalize."""
    from pydrake.multibody.parsing import Parser

    parser = Parser(plant)
    parser.SetAutoRenaming(True)
    try:
        (instance,) = parser.AddModels(str(path))
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"Drake could not parse {str(path)!r} (from {str(arm.urdf_path)!r}): {exc}") from exc
    root_link = _root_link(ET.parse(path).getroot())
    if root_link != "world":  # Drake takes a link named "world" to be the world body
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(root_link, instance))
    for i, name in enumerate(arm.joint_names):
        joint = plant.GetJointByName(name, instance)
        # The arm's limits, not the URDF's: "0 0" or +-1e9 there mean "none".
        joint.set_position_limits([arm.position_lower[i]], [arm.position_upper[i]])
        joint.set_velocity_limits([-arm.velocity_limits[i]], [arm.velocity_limits[i]])
        plant.AddJointActuator(name, joint, float(arm.torque_limits[i]))
        if friction is not None:
            joint.set_default_damping(float(np.broadcast_to(friction, (arm.nv,))[i]))
    if payload is not None:
        _add_payload(plant, arm, instance, payload)
    g = arm.gravity_vector if gravity else np.zeros(3)
    plant.mutable_gravity_field().set_gravity_vector(g)
    plant.Finalize()
    q_idx, v_idx = arm_dof_indices(plant, arm, instance)
    if not (np.array_equal(q_idx, np.arange(arm.nq)) and np.array_equal(v_idx, np.arange(arm.nv))):
        # Drake orders dofs by its own tree traversal; for the serial arms armstack
        # supports this matches Pinocchio's, so x = [q, v] passes through unchanged.
        raise URDFError(
            f"{arm.name}: Drake's joint order {q_idx.tolist()} differs from armstack's "
            f"{list(arm.joint_names)}"
        )
    return instance


def _add_payload(plant, arm, instance, payload) -> None:
    """Weld a point mass ``payload = (mass kg, [3] offset in the ee frame, m)``
    to the body of the arm's end-effector frame."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import SpatialInertia

    mass, offset = payload
    mass = float(mass)
    offset = np.asarray(offset, dtype=float)
    if not (np.isfinite(mass) and mass > 0) or offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise ValueError(f"payload: expected (mass > 0 kg, [3] finite offset m), got {payload!r}")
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


def check_time_step(time_step) -> float:
    """``time_step`` as a float: 0 (a continuous plant) or a finite step > 0 (s).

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
    return value


def add_arm_plant(
    builder,
    arm,
    *,
    time_step: float = 0.0,
    gravity: bool = True,
    cache_dir: str | Path | None = None,
    payload=None,
    friction=None,
) -> ArmPlant:
    """Add the arm's MultibodyPlant and a SceneGraph to ``builder``.

    The plant has the arm welded to the world, one actuator per joint in
    ``arm.joint_names`` order with effort limit ``arm.torque_limits`` (N·m), the
    arm's position and velocity limits, and state x = [q, v] in armstack order.

    Args:
        builder: a ``DiagramBuilder``.
        arm: a ``models.Arm``.
        time_step: 0 for a continuous plant, else the discrete step (s).
        gravity: ``False`` zeroes the gravity field (m/s²).
        cache_dir: see ``drake_urdf``.
        payload: (mass kg, [3] offset m in the ee frame): a point mass welded
            to the end effector, unknown to the arm's own model.
        friction: scalar or [nv] viscous joint friction (N·m·s/rad) the
            arm's own model lacks.

    Returns:
        ``ArmPlant(plant, scene_graph, model_instance)``, plant finalized.

    Raises:
        URDFError: the URDF or a mesh cannot be prepared or parsed.
        ParameterError: ``time_step`` negative or not finite.
    """
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    time_step = check_time_step(time_step)
    path = drake_urdf(arm, cache_dir=cache_dir)
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    plant.set_name("plant")
    instance = _populate(plant, arm, path, gravity=gravity, payload=payload, friction=friction)
    return ArmPlant(plant, scene_graph, instance)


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
    path = drake_urdf(arm, cache_dir=cache_dir, visuals=False)
    plant = MultibodyPlant(time_step)
    plant.set_name("plant")
    _populate(plant, arm, path, gravity=gravity, payload=payload)
    return plant


__all__ = [
    "MAX_MESH_FACES",
    "MESHCAT_MESH_SUFFIXES",
    "ArmPlant",
    "add_arm_plant",
    "arm_dof_indices",
    "check_time_step",
    "convert_mesh",
    "decimate",
    "default_cache_dir",
    "drake_urdf",
    "make_arm_plant",
    "order_joints_like",
    "resolve_mesh_filename",
    "strip_for_drake",
]
