"""The package faces hold: every name a face lists imports, ``armstack.errors``
has every error and warning the package defines, and what the README and the
scripts import is what the faces give (errors from ``armstack.errors``, a name
a face exports from that face, not from its module)."""

import ast
import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIGHT_FACES = ["armstack", "armstack.errors", "armstack.models", "armstack.stack"]
# Internals of the Drake layer that callers import from their modules, not from the face.
SYSTEMS_INTERNALS = {"MESHCAT_MESH_SUFFIXES", "convert_mesh", "default_cache_dir", "resolve_mesh_filename",
                     "drake_urdf", "strip_for_drake"}


def _check_face(name):
    face = importlib.import_module(name)
    names = face.__all__
    assert len(names) == len(set(names)), f"{name}.__all__ lists a name twice: {sorted(names)}"
    missing = [n for n in names if not hasattr(face, n)]
    assert not missing, f"{name}.__all__ lists names it does not have: {missing}"
    scope = {}
    exec(f"from {name} import *", scope)
    assert set(names) <= set(scope), f"from {name} import * misses {sorted(set(names) - set(scope))}"


@pytest.mark.parametrize("name", LIGHT_FACES)
def test_every_name_of_a_face_imports(name):
    _check_face(name)


@pytest.mark.drake
def test_every_name_of_the_systems_face_imports_and_no_mesh_internals():
    _check_face("armstack.systems")
    import armstack.systems

    assert not SYSTEMS_INTERNALS & set(armstack.systems.__all__)


def test_the_stack_face_names_the_ilqr_solver():
    import armstack.stack
    from armstack.stack import ilqr

    assert armstack.stack.solve_ilqr is ilqr.solve
    assert "solve" not in armstack.stack.__all__


def _all_modules():
    """Every module of the package (importing the Drake layer too)."""
    import armstack

    modules = []
    for sub in ("models", "stack", "systems", "experiments", "problems"):
        pkg = importlib.import_module(f"armstack.{sub}")
        modules.append(pkg)
        for info in pkgutil.iter_modules(pkg.__path__, prefix=f"armstack.{sub}."):
            modules.append(importlib.import_module(info.name))
    return [armstack, *modules]


@pytest.mark.drake
def test_armstack_errors_has_every_error_and_warning_of_the_package():
    import armstack.errors
    from armstack.errors import ArmstackError

    defined = {}
    for module in _all_modules():
        for cls_name, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__.startswith("armstack.") and issubclass(cls, (ArmstackError, Warning)):
                defined[f"{cls.__module__}.{cls_name}"] = cls
    found = {cls.__name__ for cls in defined.values()}
    assert set(armstack.errors.__all__) <= found, f"the walk missed {sorted(set(armstack.errors.__all__) - found)}"
    missing = [q for q, cls in defined.items()
               if getattr(armstack.errors, cls.__name__, None) is not cls or cls.__name__ not in armstack.errors.__all__]
    assert not missing, f"armstack.errors does not export {missing}"


def _readme_imports() -> list[str]:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    lines = [line.strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if re.match(r"(from armstack[\w.]* import |import armstack)", line)]


@pytest.mark.drake
def test_the_readme_import_lines_import():
    lines = _readme_imports()
    assert any("armstack.stack" in line for line in lines) and any("armstack.systems" in line for line in lines)
    for line in lines:
        exec(line, {})


def _face_names() -> dict[str, set[str]]:
    import armstack.errors
    import armstack.stack
    import armstack.systems

    return {"armstack.stack": set(armstack.stack.__all__), "armstack.systems": set(armstack.systems.__all__),
            "armstack.errors": set(armstack.errors.__all__)}


def _deep_imports(tree, faces) -> list[str]:
    """``from armstack.<face>.<module> import name`` where the face exports the name,
    and any import of the errors from ``armstack.models``."""
    bad = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("armstack.")):
            continue
        names = {a.name for a in node.names}
        if node.module == "armstack.models.errors" or (node.module == "armstack.models" and names & faces["armstack.errors"]):
            bad.append(f"line {node.lineno}: from {node.module} import {', '.join(sorted(names))}")
        for face, exported in faces.items():
            if node.module.startswith(face + ".") and names & exported:
                bad.append(f"line {node.lineno}: from {node.module} import {', '.join(sorted(names & exported))}")
    return bad


@pytest.mark.drake
def test_readme_and_scripts_import_from_the_faces():
    faces = _face_names()
    bad = {"README.md": _deep_imports(ast.parse("\n".join(_readme_imports())), faces)}
    for path in sorted((ROOT / "scripts").glob("*.py")):
        bad[path.name] = _deep_imports(ast.parse(path.read_text()), faces)
    bad = {k: v for k, v in bad.items() if v}
    assert not bad, f"deep imports of names a face exports (import them from the face): {bad}"
