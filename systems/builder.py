"""Names and builds of Drake diagrams, with typed errors instead of process exits.

A Drake diagram needs unique, non-empty subsystem names, and pydrake reports a
clash only when the diagram is built, as a failed assertion that pydrake turns
into ``SystemExit`` (which ``except Exception`` does not catch), after logging
the clashing name.  armstack's builders pick unique default names
(``unique_name``) and build through ``build_diagram``, which names the
clash first as a ``ParameterError``; a user's own diagram can be built with
it too.
"""

from __future__ import annotations

from armstack.models.errors import ParameterError, SimulationError


def system_names(builder) -> list[str]:
    """Names of the systems added to ``builder`` so far, in the order added."""
    return [system.get_name() for system in builder.GetSystems()]


def unique_name(builder, base: str, *alternatives: str) -> str:
    """The first of ``base``, ``alternatives``, then ``{last}_2``, ``{last}_3``, ...
    that no system in ``builder`` has yet."""
    taken = set(system_names(builder))
    for name in (base, *alternatives):
        if name not in taken:
            return name
    last = alternatives[-1] if alternatives else base
    k = 2
    while f"{last}_{k}" in taken:
        k += 1
    return f"{last}_{k}"


def check_free_name(builder, name, what: str) -> str:
    """``name`` if it is a non-empty string no system in ``builder`` has.

    Raises:
        ParameterError: an empty or non-string name, or one already taken,
            naming ``what`` and the name.
    """
    if not isinstance(name, str) or not name:
        raise ParameterError(f"{what}: expected a non-empty name, got {name!r}")
    if name in system_names(builder):
        raise ParameterError(f"{what}: the name {name!r} is already taken by a system in this diagram; "
                             f"expected a unique name")
    return name


def build_diagram(builder, *, name: str | None = None):
    """``builder.Build()``, with its foreseeable failures as typed errors.

    Args:
        builder: a ``DiagramBuilder``.
        name: the diagram's name (optional).

    Returns:
        The ``Diagram``.

    Raises:
        ParameterError: two systems with one name (the names and, for each,
            the systems' types), a system added twice, or a system that
            already belongs to another diagram (a block serves one diagram:
            build the loop once and run it with many Contexts).
        SimulationError: any other refusal of Drake's (its message kept).
    """
    systems = builder.GetSystems()
    seen, twice = set(), []
    for system in systems:
        if id(system) in seen:
            twice.append(system.get_name())
        seen.add(id(system))
    if twice:
        raise ParameterError(f"diagram: systems {sorted(set(twice))!r} were added more than once; "
                             f"expected each system once")
    by_name: dict[str, list[str]] = {}
    for system in systems:
        by_name.setdefault(system.get_name(), []).append(type(system).__name__)
    clashes = {n: kinds for n, kinds in by_name.items() if len(kinds) > 1}
    if clashes:
        detail = "; ".join(f"{n!r} ({', '.join(kinds)})" for n, kinds in sorted(clashes.items()))
        raise ParameterError(f"diagram: subsystem names must be unique, got {detail}; name the blocks "
                             f"(e.g. PIDController(..., name='ur5_pid'), add_arm_plant(..., name='ur5'))")
    try:
        diagram = builder.Build()
    except SystemExit as exc:  # a failed Drake assertion
        raise SimulationError(f"Drake refused to build the diagram: {exc}") from exc
    except RuntimeError as exc:
        if "already been built into a different Diagram" in str(exc):
            raise ParameterError(f"diagram: {exc}; a block or plant serves one diagram: build the loop once "
                                 f"and simulate it many times (each Simulator gets its own Context), or make "
                                 f"new blocks") from exc
        raise
    if name is not None:
        diagram.set_name(name)
    return diagram


__all__ = ["build_diagram", "check_free_name", "system_names", "unique_name"]
