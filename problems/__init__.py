"""Problem specs shipped with armstack (the format of ``README.md`` in this folder).

Each ``*.json`` here is one finite-horizon optimal-control problem on an arm,
complete enough that two solvers solve exactly the same problem.  Scripts and
tests default to these files; ``armstack.stack.load_problem`` loads any file
of the same format.
"""

from __future__ import annotations

from pathlib import Path

SPEC_DIR = Path(__file__).resolve().parent


def spec_names() -> list[str]:
    """Names of the shipped specs (file stems), sorted."""
    return sorted(p.stem for p in SPEC_DIR.glob("*.json"))


def spec_path(name: str) -> Path:
    """Path of the shipped spec ``name`` (a file stem such as ``"ur5_reach"``).

    Raises:
        UnknownNameError: no shipped spec of that name.
    """
    path = SPEC_DIR / f"{name}.json"
    if not path.is_file():
        from armstack.models.errors import UnknownNameError

        raise UnknownNameError(f"unknown problem spec {name!r}; shipped specs: {', '.join(spec_names())}")
    return path


__all__ = ["SPEC_DIR", "spec_names", "spec_path"]
