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
