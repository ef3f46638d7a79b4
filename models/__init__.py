"""armstack.models: robot models and their discrete-time dynamics.

``load_arm`` gives an ``Arm`` (Pinocchio dynamics of a URDF arm with analytic
derivatives); ``Arm.discretize`` gives a ``DiscreteDynamics`` x+ = f(x, u) with
exact Jacobians, the interface every solver in ``stack`` is written against.
"""

from armstack.models.arm import Arm, load_arm, with_scaled_link
from armstack.models.discrete import INTEGRATORS, ArmDynamics, DiscreteDynamics, DiscreteDynamicsBase
from armstack.models.linear import LinearDynamics
from armstack.models.unicycle import Unicycle
from armstack.models.errors import (
    ArmstackError,
    LimitError,
    NonFiniteError,
    NotStabilizableError,
    OutputPathError,
    ShapeError,
    SimulationError,
    SolverError,
    SpecError,
    UnknownNameError,
    URDFError,
    WeightError,
)
from armstack.models.registry import ARMS, ArmSpec, registered_names

__all__ = [
    "ARMS",
    "INTEGRATORS",
    "Arm",
    "ArmDynamics",
    "ArmSpec",
    "ArmstackError",
    "DiscreteDynamics",
    "DiscreteDynamicsBase",
    "LinearDynamics",
    "LimitError",
    "NonFiniteError",
    "NotStabilizableError",
    "OutputPathError",
    "ShapeError",
    "SimulationError",
    "SolverError",
    "SpecError",
    "URDFError",
    "Unicycle",
    "UnknownNameError",
    "WeightError",
    "load_arm",
    "with_scaled_link",
    "registered_names",
]
