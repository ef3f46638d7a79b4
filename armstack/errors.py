"""Every exception and warning armstack raises, importable from one place.

``from armstack.errors import ShapeError, LimitError, ...``: each error derives
from ``ArmstackError`` and from the builtin a caller would catch anyway
(``ValueError`` for a bad input, ``RuntimeError`` for a failure at run time);
messages name the bad value and what was expected.  The classes live in
``armstack.models.errors`` (the lowest floor, so every layer can raise them).
"""

from armstack.models.errors import (
    ActuationError,
    ArmstackError,
    CoarseSamplingWarning,
    DampingWarning,
    DefectError,
    DTypeError,
    EquilibriumError,
    LimitError,
    NonFiniteError,
    NotStabilizableError,
    OutputPathError,
    ParameterError,
    SchedulerError,
    ShapeError,
    SimulationError,
    SolverError,
    SpecError,
    UnknownNameError,
    URDFError,
    WeightError,
)

__all__ = [
    "ActuationError",
    "ArmstackError",
    "CoarseSamplingWarning",
    "DTypeError",
    "EquilibriumError",
    "DampingWarning",
    "DefectError",
    "LimitError",
    "NonFiniteError",
    "NotStabilizableError",
    "OutputPathError",
    "ParameterError",
    "SchedulerError",
    "ShapeError",
    "SimulationError",
    "SolverError",
    "SpecError",
    "URDFError",
    "UnknownNameError",
    "WeightError",
]
