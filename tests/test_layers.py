"""Imports go one way: models -> stack -> systems -> experiments -> scripts.
No package imports a layer above it, ``stack`` never imports pydrake, and the
experiments' option types and reports load without pydrake."""

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["models", "stack", "systems", "experiments"]


def _imports(path: Path) -> set[str]:
    """The absolute module names ``path`` imports (anywhere in the file)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


@pytest.mark.parametrize("layer", LAYERS)
def test_no_layer_imports_one_above_it(layer):
    above = LAYERS[LAYERS.index(layer) + 1:]
    forbidden = {f"armstack.{name}" for name in above} | ({"pydrake"} if layer in ("models", "stack") else set())
    bad = [f"{path.relative_to(ROOT)}: {name}" for path in sorted((ROOT / layer).rglob("*.py"))
           for name in sorted(_imports(path)) if any(name == f or name.startswith(f + ".") for f in forbidden)]
    assert not bad, f"{layer}/ imports from above it: {bad}"


def test_experiments_cli_and_report_load_without_pydrake():
    code = textwrap.dedent(
        """
        import importlib.abc, sys

        class BlockPydrake(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name == "pydrake" or name.startswith("pydrake."):
                    raise ImportError("pydrake is blocked in this test")

        sys.meta_path.insert(0, BlockPydrake())
        from armstack.experiments import cli, report
        assert cli.positive_float()("0.5") == 0.5 and report.jsonable({1: float("nan")}) == {"1": None}
        print("ok")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr


# ------------------------------------------------------------ rooms
MAX_MODULE_LINES = 600
# Private names of other packages that armstack reads on purpose, one place each.
THIRD_PARTY_PRIVATE = {
    # osqp's compiled solver: the MPC steps call its update/solve directly (its Python
    # ``solve`` builds a result object of every info field on every call).
    ("stack/qp/sparse.py", "solver._solver"),
    # numba's on-disk cache keyed on the shared numerics' source too: the cache class
    # extends numba's FunctionCache index key and is installed on the dispatcher.
    ("models/_jit.py", "super()._index_key"),
    ("models/_jit.py", "dispatcher._cache"),
}


def _package_modules():
    """{dotted name: path} of every module of the package (``armstack.models`` is models/ ...)."""
    modules = {"armstack": ROOT / "armstack" / "__init__.py"}
    for path in (ROOT / "armstack").glob("*.py"):
        if path.name != "__init__.py":
            modules[f"armstack.{path.stem}"] = path
    for layer in LAYERS:
        for path in sorted((ROOT / layer).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            parts = parts[:-1] if parts[-1] == "__init__" else parts
            modules["armstack." + ".".join(parts)] = path
    return modules


@pytest.mark.parametrize("layer", LAYERS)
def test_no_module_is_over_600_lines(layer):
    big = {str(p.relative_to(ROOT)): n for p in sorted((ROOT / layer).rglob("*.py"))
           if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not big, f"modules over {MAX_MODULE_LINES} lines (split them by job): {big}"


def test_no_private_name_crosses_modules():
    """No ``from m import _name`` of a private function or class, and no ``obj._x`` on
    anything but ``self``/``cls``/``super()`` (private modules of the package may be imported
    inside it: ``from armstack.models import _jit``)."""
    modules = _package_modules()
    bad = []
    paths = [*modules.values(), *sorted((ROOT / "scripts").glob("*.py"))]
    for path in paths:
        rel = str(path.relative_to(ROOT))
        for node in ast.walk(ast.parse(path.read_text(), rel)):
            if isinstance(node, ast.ImportFrom) and node.module:
                for a in node.names:
                    private = a.name.startswith("_") and not a.name.startswith("__")
                    if private and f"{node.module}.{a.name}" not in modules:
                        bad.append(f"{rel}:{node.lineno}: from {node.module} import {a.name}")
            elif (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                  and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))
                  and not (isinstance(node.value, ast.Call) and ast.unparse(node.value) == "super()")):
                seen = f"{ast.unparse(node.value)}.{node.attr}"
                if (rel, seen) not in THIRD_PARTY_PRIVATE:
                    bad.append(f"{rel}:{node.lineno}: {seen}")
    assert not bad, "private names read across modules:\n" + "\n".join(bad)


def test_no_import_circle_inside_the_package():
    """Module-level and function-local imports between the package's modules form no cycle
    (a package's ``__init__`` importing its own modules is the one direction allowed)."""
    modules = _package_modules()
    graph = {}
    for name, path in modules.items():
        deps = set()
        for target in _imports(path):
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name and not name.startswith(target + "."):
                deps.add(target)  # (a module importing its own package's __init__ is not an edge back)
        graph[name] = deps
    cycles, state = [], {}

    def visit(n, stack):
        state[n] = 1
        for d in sorted(graph[n]):
            if state.get(d) == 1:
                cycles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d, stack + [d])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    # A package's __init__ importing its modules, which import one another, is one-way;
    # a cycle needs a module importing back into a package whose __init__ imports it.
    real = [c for c in cycles if not all(part.count(".") <= 1 for part in c.split(" -> "))]
    assert not real, "import circles:\n" + "\n".join(real)


def test_no_two_test_files_share_a_name():
    """pytest imports test files by their base name (no packages under tests/):
    two of one name in different folders fail collection."""
    names = {}
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        names.setdefault(path.name, []).append(str(path.relative_to(ROOT)))
    shared = {k: v for k, v in names.items() if len(v) > 1}
    assert not shared, f"test files of one name: {shared}"
