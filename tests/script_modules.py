"""The tests' import of a task script as a module (scripts/ is not a package)."""

import sys
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


def script_module(name):
    """``scripts/NAME.py`` imported as the module ``NAME`` (once: later calls get the same module)."""
    sys.path.insert(0, str(SCRIPTS))
    try:
        return __import__(name)
    finally:
        sys.path.pop(0)
