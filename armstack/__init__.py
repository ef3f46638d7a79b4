"""armstack: model-based control for robot arms.

One package, four floors; imports go one way only::

    armstack.models   robot models (Pinocchio dynamics and derivatives, discretisation)
    armstack.stack    control algorithms (numpy, scipy, osqp; never pydrake)
    armstack.systems  Drake: the plant, controller blocks, diagrams, replays

The subpackages live in the repository's top-level folders ``models/``,
``stack/`` and ``systems/``; ``pyproject.toml`` maps them here.  Importing
``armstack`` itself is light: pydrake loads only with ``armstack.systems``.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("armstack")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
