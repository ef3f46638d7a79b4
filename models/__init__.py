"""armstack.models: robot models and their discrete-time dynamics.

``load_arm`` (``models.loading``) gives an ``Arm`` (``models.arm``: Pinocchio
dynamics of a URDF arm with analytic derivatives, and its frames' kinematics);
``Arm.discretize`` gives a ``DiscreteDynamics`` x+ = f(x, u) with exact
Jacobians (``models.arm_dynamics``; the interface and the trajectory data in
``models.discrete``), the interface every solver in ``stack`` is written
against.  ``Arm.compiled`` (``models.compiled``) is the model as the compiled
kernels read it.

Actuation and damping (``models.arm``): u [nu] drives the actuated joints
(default: the URDF's transmissions, else every joint), tau = B u - D v; the
URDF's joint damping D is honoured by default, as the Drake plant honours it
(``load_arm(joint_damping=False)`` drops it on both sides, with a warning).

Obstacles: a ``Scene`` of shapes (``models.scene``; ``load_scene`` reads a URDF /
SDF world or a shipped scene, ``models.scene_files``) and the arm's own collision
geometry with the signed distances of the pairs to keep apart (``CollisionModel``,
``models.collision``).
"""

from armstack.models.arm import Arm
from armstack.models.arm_dynamics import ArmDynamics, ArmDynamicsBase, ArmDynamicsEuler, ArmDynamicsRK4
from armstack.models.compiled import CompiledModel
from armstack.models.errors import DampingWarning
from armstack.models.discrete import INTEGRATORS, DiscreteDynamics, DiscreteDynamicsBase, Trajectory
from armstack.models.loading import BUNDLED, BundledArm, load_arm, with_scaled_link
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
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Scene, Shape, Sphere
from armstack.models.scene_files import SCENES, load_scene
from armstack.models.collision import CollisionModel, CollisionPair, LinkShape, PairDistances

__all__ = [
    "ARMS",
    "Box",
    "Capsule",
    "CollisionModel",
    "CollisionPair",
    "ConvexMesh",
    "Cylinder",
    "LinkShape",
    "PairDistances",
    "SCENES",
    "Scene",
    "Shape",
    "Sphere",
    "load_scene",
    "ActuationError",
    "DampingWarning",
    "INTEGRATORS",
    "Arm",
    "ArmDynamics",
    "ArmDynamicsBase",
    "ArmDynamicsEuler",
    "ArmDynamicsRK4",
    "BUNDLED",
    "BundledArm",
    "CompiledModel",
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
    "Trajectory",
    "URDFError",
    "Unicycle",
    "UnknownNameError",
    "WeightError",
    "load_arm",
    "with_scaled_link",
    "registered_names",
]
