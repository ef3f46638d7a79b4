"""armstack.models: robot models and their discrete-time dynamics.

``load_arm`` gives an ``Arm`` (Pinocchio dynamics of a URDF arm with analytic
derivatives); ``Arm.discretize`` gives a ``DiscreteDynamics`` x+ = f(x, u) with
exact Jacobians, the interface every solver in ``stack`` is written against.

Actuation and damping (``models.arm``): u [nu] drives the actuated joints
(default: the URDF's transmissions, else every joint), tau = B u - D v; the
URDF's joint damping D is honoured by default, as the Drake plant honours it
(``load_arm(joint_damping=False)`` drops it on both sides, with a warning).
"""

from armstack.models.arm import Arm, load_arm, with_scaled_link
from armstack.models.errors import DampingWarning
from armstack.models.discrete import INTEGRATORS, ArmDynamics, DiscreteDynamics, DiscreteDynamicsBase
from armstack.models.linear import LinearDynamics
from armstack.models.unicycle import Unicycle
from armstack.models.errors import (
    ActuationError,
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
    "ActuationError",
    "DampingWarning",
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
