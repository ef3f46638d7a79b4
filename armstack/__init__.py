"""armstack: model-based control for robot arms.

One package, four floors below the scripts; imports go one way only::

    armstack.models       robot models (Pinocchio dynamics and derivatives, discretisation)
    armstack.stack        control algorithms (numpy, scipy, osqp; never pydrake)
    armstack.systems      Drake: the plant, controller blocks, diagrams, replays
    armstack.experiments  what the tasks share: the catalogue of controllers,
                          sweeps, campaigns, reports, command-line options

The subpackages live in the repository's top-level folders ``models/``,
``stack/``, ``systems/`` and ``experiments/``; ``pyproject.toml`` maps them here.  Importing
``armstack`` itself is light: pydrake loads only with ``armstack.systems``.
"""

from importlib.metadata import PackageNotFoundError, version as _version
from pathlib import Path as _Path

# In a source checkout the subpackages are this folder's siblings.  Make them
# importable from the checkout itself too (a source tree on PYTHONPATH, or
# ``python -m pytest`` at the repository root, which puts this folder ahead of
# an installed copy); an installed armstack has no pyproject.toml beside it.
_root = _Path(__file__).resolve().parent.parent
if (_root / "pyproject.toml").is_file() and (_root / "stack" / "__init__.py").is_file():
    __path__.append(str(_root))

try:
    __version__ = _version("armstack")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

del _Path, _root

__all__ = ["__version__"]
