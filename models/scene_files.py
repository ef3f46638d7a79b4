"""Scenes from files: a URDF or SDF world of links welded to the world.

``load_scene(name_or_path)`` reads a shipped scene by name (``SCENES``:
``models/scenes/NAME.urdf``) or any URDF / SDF file, and gives a ``Scene``
whose obstacles are the files' ``<collision>`` elements posed in the world.

URDF: every joint is fixed; the root link is the world (whatever its name,
"world" by convention), and each link's pose is the chain of its joints'
``<origin>`` from the root; a collision's pose is its link's pose times its
``<origin>``.  Geometry: ``<box size>``, ``<sphere radius>``, ``<cylinder
radius length>``, ``<capsule radius length>`` or Drake's ``<drake:capsule>``
(URDF itself has no capsule), ``<mesh filename scale>`` (a ``ConvexMesh``, the
hull of the file's closed mesh; relative file names are relative to the URDF,
``package://`` names are looked up beside it and in example-robot-data's folder).

SDF: ``<model>`` elements (in a ``<world>`` or at the top) whose joints are
fixed; a link's ``<pose>`` is in its model's frame, a collision's in its
link's, a model's in the world (SDF 1.6 semantics: ``relative_to`` is not
read).  Geometry: box ``<size>``, sphere, cylinder, capsule (``<radius>``,
``<length>``), mesh (``<uri>``, ``<scale>``).

Obstacles are named by the collision element's ``name``, else by the link's
name (with the element's index when the link has several).

Shipped scenes (``models/scenes``, the Panda's base at the world origin):
"shelf" (a table and a three-compartment shelf, the task postures
``SHELF_START_Q`` / ``SHELF_GOAL_Q``) and "table_post" (a table and a post,
``POST_START_Q`` / ``POST_GOAL_Q``).

Errors (``SpecError`` naming the file and the element): a joint that is not
fixed, a link reached by two joints or not from the root, an unknown geometry,
numbers that are missing, not finite or out of range, a mesh that is not closed.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from armstack.models.errors import SpecError, UnknownNameError
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Scene, Sphere, rpy_matrix

__all__ = ["POST_GOAL_Q", "POST_START_Q", "SCENES", "SHELF_GOAL_Q", "SHELF_START_Q", "load_scene", "scene_path"]

SCENES_DIR = Path(__file__).resolve().parent / "scenes"


def _shipped() -> dict[str, Path]:
    return {p.stem: p for p in sorted(SCENES_DIR.glob("*.urdf"))} | {p.stem: p for p in sorted(SCENES_DIR.glob("*.sdf"))}


#: The scenes armstack ships, by name (``models/scenes``).
SCENES: dict[str, Path] = _shipped()


def scene_path(name: str) -> Path:
    """The file of the shipped scene ``name``.

    Raises:
        UnknownNameError: not a shipped scene, listing them.
    """
    if name not in SCENES:
        raise UnknownNameError(f"unknown scene {name!r}; shipped scenes: {', '.join(SCENES)} (or pass a .urdf or "
                               ".sdf path)")
    return SCENES[name]


def load_scene(name_or_path) -> Scene:
    """The obstacles of a shipped scene (``SCENES``) or of a URDF / SDF file.

    Raises:
        UnknownNameError: a name that is neither a shipped scene nor a file.
        SpecError: a missing or malformed file, or a bad element (module docstring).
    """
    key = str(name_or_path)
    if isinstance(name_or_path, str) and key in SCENES:
        path = SCENES[key]
    elif isinstance(name_or_path, Path) or key.endswith((".urdf", ".sdf", ".xml")) or "/" in key:
        path = Path(key)
    else:
        scene_path(key)  # raises, listing the shipped scenes
    if not path.is_file():
        raise SpecError(f"scene file not found: {str(path)!r}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SpecError(f"malformed scene XML in {str(path)!r}: {exc}") from exc
    name = path.stem
    if root.tag == "robot":
        obstacles = _urdf_obstacles(root, path)
    elif root.tag == "sdf":
        obstacles = _sdf_obstacles(root, path)
    else:
        raise SpecError(f"{str(path)!r}: expected a <robot> (URDF) or <sdf> root element, got <{root.tag}>")
    return Scene(tuple(obstacles), name=name)


# ------------------------------------------------------------------- numbers
def _numbers(text, n: int, where: str) -> np.ndarray:
    try:
        vals = np.array([float(t) for t in (text or "").split()], dtype=float)
    except ValueError:
        raise SpecError(f"{where}: expected {n} numbers, got {text!r}") from None
    if vals.shape != (n,) or not np.all(np.isfinite(vals)):
        raise SpecError(f"{where}: expected {n} finite numbers, got {text!r}")
    return vals


def _transform(xyz, rpy) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = rpy_matrix(rpy), xyz
    return X


def _urdf_origin(el, where: str) -> np.ndarray:
    o = el.find("origin")
    if o is None:
        return np.eye(4)
    return _transform(_numbers(o.get("xyz", "0 0 0"), 3, f"{where}: <origin xyz>"),
                      _numbers(o.get("rpy", "0 0 0"), 3, f"{where}: <origin rpy>"))


def _placement(X) -> dict:
    import pinocchio as pin

    return dict(position=tuple(float(a) for a in X[:3, 3]),
                rpy=tuple(float(a) for a in pin.rpy.matrixToRpy(np.array(X[:3, :3]))))


def _make(cls, where: str, **fields):
    try:
        return cls(**fields)
    except (SpecError, ValueError) as exc:
        raise SpecError(f"{where}: {exc}") from exc


def _mesh_file(filename: str, base: Path, where: str) -> Path:
    if filename.startswith("file://"):
        return Path(filename[len("file://"):])
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        candidates = [base.parent / rest, base.parent / rest.split("/", 1)[-1]]
        try:
            from armstack.models import registry

            robots = registry.robots_dir()
            candidates += [robots.parent.parent / rest, robots.parent / rest, robots / rest]
        except Exception:  # pragma: no cover
            pass
        for c in candidates:
            if c.is_file():
                return c
        raise SpecError(f"{where}: mesh {filename!r} not found (looked beside {str(base)!r} and in "
                        "example-robot-data)")
    p = Path(filename)
    return p if p.is_absolute() else base.parent / p


# ---------------------------------------------------------------------- URDF
_DRAKE_NS = "{http://drake.mit.edu}"


def _urdf_geometry(geom, X, name: str, path: Path, where: str):
    kids = list(geom)
    if len(kids) != 1:
        raise SpecError(f"{where}: <geometry>: expected one shape element, got {len(kids)}")
    g = kids[0]
    tag = g.tag.replace(_DRAKE_NS, "")
    place = dict(name=name, **_placement(X))
    if tag == "box":
        return _make(Box, where, size=tuple(_numbers(g.get("size"), 3, f"{where}: <box size>")), **place)
    if tag == "sphere":
        return _make(Sphere, where, radius=_numbers(g.get("radius"), 1, f"{where}: <sphere radius>")[0], **place)
    if tag in ("cylinder", "capsule"):
        r = _numbers(g.get("radius"), 1, f"{where}: <{tag} radius>")[0]
        length = _numbers(g.get("length"), 1, f"{where}: <{tag} length>")[0]
        return _make(Cylinder if tag == "cylinder" else Capsule, where, radius=r, length=length, **place)
    if tag == "mesh":
        filename = g.get("filename")
        if not filename:
            raise SpecError(f"{where}: <mesh>: expected a filename attribute")
        scale = _numbers(g.get("scale", "1 1 1"), 3, f"{where}: <mesh scale>")
        file = _mesh_file(filename, path, where)
        try:
            return ConvexMesh.from_file(file, scale=tuple(scale), **place)
        except SpecError as exc:
            raise SpecError(f"{where}: {exc}") from exc
    raise SpecError(f"{where}: unknown geometry <{g.tag}>: expected box, sphere, cylinder, capsule "
                    "(drake:capsule) or mesh")


def _urdf_obstacles(root, path: Path) -> list:
    file = repr(str(path))
    links = {}
    for link in root.findall("link"):
        lname = link.get("name")
        if not lname:
            raise SpecError(f"{file}: a <link> without a name")
        links[lname] = link
    parent_of = {}
    for joint in root.findall("joint"):
        jname = joint.get("name", "?")
        where = f"{file}: joint {jname!r}"
        if joint.get("type") != "fixed":
            raise SpecError(f"{where}: type {joint.get('type')!r}: a scene's links are welded to the world, "
                            "expected type 'fixed'")
        p, c = joint.find("parent"), joint.find("child")
        if p is None or c is None:
            raise SpecError(f"{where}: expected <parent link> and <child link>")
        parent, child = p.get("link"), c.get("link")
        if child in parent_of:
            raise SpecError(f"{where}: link {child!r} is the child of two joints")
        if parent not in links and parent != "world":
            raise SpecError(f"{where}: parent link {parent!r} is not a link of the file")
        if child not in links:
            raise SpecError(f"{where}: child link {child!r} is not a link of the file")
        parent_of[child] = (parent, _urdf_origin(joint, where))
    roots = [n for n in links if n not in parent_of]
    implicit_world = "world" not in links and any(p == "world" for p, _ in parent_of.values())
    if (implicit_world and roots) or (not implicit_world and len(roots) != 1):
        raise SpecError(f"{file}: expected every link welded to one root link (the world), got the roots "
                        f"{(['world'] if implicit_world else []) + roots!r}")
    poses = {}

    def pose(name, seen=()):
        if name in poses:
            return poses[name]
        if name in seen:
            raise SpecError(f"{file}: link {name!r}: the joints form a loop")
        X = np.eye(4)
        if name in parent_of:
            parent, X_PC = parent_of[name]
            X = pose(parent, (*seen, name)) @ X_PC
        poses[name] = X
        return X

    out = []
    for lname, link in links.items():
        X_WL = pose(lname)
        collisions = link.findall("collision")
        for i, col in enumerate(collisions):
            where = f"{file}: link {lname!r} <collision> {i}"
            geom = col.find("geometry")
            if geom is None:
                raise SpecError(f"{where}: expected a <geometry>")
            name = col.get("name") or (lname if len(collisions) == 1 else f"{lname}_{i}")
            out.append(_urdf_geometry(geom, X_WL @ _urdf_origin(col, where), name, path, where))
    return out


# ----------------------------------------------------------------------- SDF
def _sdf_pose(el, where: str) -> np.ndarray:
    p = el.find("pose")
    if p is None or not (p.text or "").strip():
        return np.eye(4)
    v = _numbers(p.text, 6, f"{where}: <pose>")
    return _transform(v[:3], v[3:])


def _sdf_float(g, tag: str, where: str) -> float:
    el = g.find(tag)
    if el is None:
        raise SpecError(f"{where}: expected <{tag}>")
    return float(_numbers(el.text, 1, f"{where}: <{tag}>")[0])


def _sdf_geometry(geom, X, name, path, where):
    kids = list(geom)
    if len(kids) != 1:
        raise SpecError(f"{where}: <geometry>: expected one shape element, got {len(kids)}")
    g = kids[0]
    place = dict(name=name, **_placement(X))
    if g.tag == "box":
        size = g.find("size")
        return _make(Box, where, size=tuple(_numbers(None if size is None else size.text, 3, f"{where}: <size>")),
                     **place)
    if g.tag == "sphere":
        return _make(Sphere, where, radius=_sdf_float(g, "radius", where), **place)
    if g.tag in ("cylinder", "capsule"):
        return _make(Cylinder if g.tag == "cylinder" else Capsule, where, radius=_sdf_float(g, "radius", where),
                     length=_sdf_float(g, "length", where), **place)
    if g.tag == "mesh":
        uri = g.find("uri")
        if uri is None or not (uri.text or "").strip():
            raise SpecError(f"{where}: <mesh>: expected a <uri>")
        sc = g.find("scale")
        scale = _numbers(sc.text, 3, f"{where}: <scale>") if sc is not None else np.ones(3)
        file = _mesh_file(uri.text.strip().replace("model://", "package://"), path, where)
        try:
            return ConvexMesh.from_file(file, scale=tuple(scale), **place)
        except SpecError as exc:
            raise SpecError(f"{where}: {exc}") from exc
    raise SpecError(f"{where}: unknown geometry <{g.tag}>: expected box, sphere, cylinder, capsule or mesh")


def _sdf_obstacles(root, path: Path) -> list:
    file = repr(str(path))
    models = list(root.iter("model"))
    if not models:
        raise SpecError(f"{file}: expected at least one <model>")
    out = []
    for model in models:
        mname = model.get("name", "model")
        X_WM = _sdf_pose(model, f"{file}: model {mname!r}")
        for joint in model.findall("joint"):
            if joint.get("type") != "fixed":
                raise SpecError(f"{file}: model {mname!r} joint {joint.get('name', '?')!r}: type "
                                f"{joint.get('type')!r}: a scene's links are welded to the world, expected 'fixed'")
        for link in model.findall("link"):
            lname = link.get("name", "link")
            X_WL = X_WM @ _sdf_pose(link, f"{file}: link {lname!r}")
            collisions = link.findall("collision")
            for i, col in enumerate(collisions):
                where = f"{file}: link {lname!r} <collision> {col.get('name', i)!r}"
                geom = col.find("geometry")
                if geom is None:
                    raise SpecError(f"{where}: expected a <geometry>")
                name = col.get("name") or (lname if len(collisions) == 1 else f"{lname}_{i}")
                out.append(_sdf_geometry(geom, X_WL @ _sdf_pose(col, where), name, path, where))
    return out


# ------------------------------------------------------- the shipped tasks' postures
# Panda joint values (rad, q order panda_joint1..7; base at the world origin).
#: "ready" above the table: the hand 0.49 m up, pointing down, in front of the shelf.
SHELF_START_Q = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
#: The hand inside the shelf's middle compartment (TCP at (0.70, 0, 0.42) m, pitched
#: 20° down, between the boards at z 0.31 and 0.59 m), 4.9 cm clear of every board and
#: of the arm itself (hull mode); the straight joint path from SHELF_START_Q cuts
#: 3.4 cm into the upper board.  Within the Panda's joint limits (q6 0.16 rad below its upper).
SHELF_GOAL_Q = (0.0, 0.2031, 0.0, -2.1634, 0.0, 3.5883, 0.7854)
#: table_post: the hand low on one side of the post and on the other (12 cm clear);
#: the straight joint path between them sweeps the forearm through the post.
POST_START_Q = (-0.6, 0.3, 0.0, -2.2, 0.0, 2.5, 0.785)
POST_GOAL_Q = (0.6, 0.3, 0.0, -2.2, 0.0, 2.5, 0.785)
