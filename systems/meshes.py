"""Meshes Meshcat can draw: URDF mesh files located, converted and cached.

Drake's Meshcat draws .obj and .gltf meshes only.  ``convert_mesh`` converts
any other mesh a URDF names (.stl, .dae, ...) to Wavefront .obj with trimesh,
one .obj per colour, the colour returned for the URDF material; a mesh of more
than ``MAX_MESH_FACES`` triangles is decimated to about that many, so that
HTML replays stay small (< 10 MB for every registered arm).

Converted meshes (and the Drake-ready URDFs, ``systems.urdf_for_drake``) are
cached under ``default_cache_dir()``, keyed by ``file_key``: the source files'
path, modification time and size, so repeated calls reuse them.  Cache files
are written atomically (``armstack.models.files``).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np

from armstack.models import registry
from armstack.models.errors import URDFError
from armstack.models.files import atomic_write_text

# Bump when the rewriting or conversion changes, so stale cache entries are ignored
# (it keys meshes and URDFs; systems.urdf_for_drake has its own for the rewriting alone).
_CACHE_VERSION = "3"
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


def file_key(*paths: Path, extra: str = "") -> str:
    """Cache key: a hash of each file's resolved path, mtime and size, plus ``extra``.

    Returns:
        16 hex digits.
    """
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
    key = file_key(src, extra=f"|max_faces={max_faces}")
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
        atomic_write_text(out, text)
        parts.append((out, rgba))
    atomic_write_text(manifest, json.dumps([[str(p), c] for p, c in parts]))
    return parts


__all__ = [
    "MAX_MESH_FACES",
    "MESHCAT_MESH_SUFFIXES",
    "convert_mesh",
    "decimate",
    "default_cache_dir",
    "file_key",
    "resolve_mesh_filename",
]
