"""pyproject.toml: what setuptools needs to build the package without a warning
(``pip wheel --no-deps .`` prints none), checked from the file itself."""

import fnmatch
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_license_is_an_spdx_string():
    # A TOML table ({text = ...}) is deprecated by setuptools >= 77, which takes the SPDX string.
    assert PYPROJECT["project"]["license"] == "BSD-3-Clause"
    assert "setuptools>=77" in PYPROJECT["build-system"]["requires"]


def test_every_bundled_robot_folder_is_a_declared_package_with_its_files():
    setup = PYPROJECT["tool"]["setuptools"]
    for folder in sorted(p for p in (ROOT / "models" / "robots").iterdir() if p.is_dir()):
        package = f"armstack.models.robots.{folder.name}"
        assert package in setup["packages"], f"{folder} is not in [tool.setuptools] packages"
        patterns = setup["package-data"].get(package, [])
        for file in folder.iterdir():
            assert any(fnmatch.fnmatch(file.name, pat) for pat in patterns), f"{file} is not package data"


def test_no_warning_filter_hides_the_curated_arms_damping():
    filters = PYPROJECT["tool"]["pytest"]["ini_options"].get("filterwarnings", [])
    assert not [f for f in filters if "damping" in f.lower()], filters
