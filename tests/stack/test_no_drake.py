"""The algorithms stay usable without Drake: importing ``stack`` (and
``models``) with pydrake blocked works."""

import subprocess
import sys
import textwrap


def test_stack_imports_with_pydrake_blocked():
    code = textwrap.dedent(
        """
        import importlib.abc, sys

        class BlockPydrake(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name == "pydrake" or name.startswith("pydrake."):
                    raise ImportError("pydrake is blocked in this test")
                return None

        sys.meta_path.insert(0, BlockPydrake())
        from armstack import stack, models
        import pkgutil, importlib
        for mod in pkgutil.walk_packages(stack.__path__, "armstack.stack."):
            importlib.import_module(mod.name)
        arm = models.load_arm("double_pendulum")
        arm.discretize(0.01).derivatives([0.1, 0.2, 0, 0], [0, 0])
        assert not any(m == "pydrake" or m.startswith("pydrake.") for m in sys.modules)
        try:
            import pydrake  # noqa: F401
        except ImportError:
            print("blocked-ok")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "blocked-ok" in out.stdout


def test_import_armstack_is_light_and_versioned():
    import tomllib
    from pathlib import Path

    code = "import sys, armstack; print(armstack.__version__, 'pydrake' in sys.modules, 'pinocchio' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    version, drake, pin = out.stdout.split()
    pyproject = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())
    assert version == pyproject["project"]["version"]
    assert (drake, pin) == ("False", "False"), out.stdout
