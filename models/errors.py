"""Typed exceptions shared by every armstack layer.

Every error a user can foresee (a wrong shape, an unknown name, a bad limit, a
malformed URDF) is raised as one of these, with a message that names the bad
value and says what was expected.  Each class also derives from the builtin
exception a caller would naturally catch (``ValueError``, ``KeyError``-like
lookups are ``ValueError`` too, ``RuntimeError`` for failures at run time).
"""

from __future__ import annotations


class ArmstackError(Exception):
    """Base class of every armstack exception."""


class ShapeError(ArmstackError, ValueError):
    """An array has the wrong shape: ``"Q: expected (4, 4), got (4, 3)"``."""


class NonFiniteError(ArmstackError, ValueError):
    """An array holds NaN or infinity where finite numbers are required."""


class UnknownNameError(ArmstackError, ValueError):
    """A name (arm, frame, joint, option) is not one of the known ones."""


class URDFError(ArmstackError, ValueError):
    """A URDF file is missing, malformed, or describes no usable arm."""


class LimitError(ArmstackError, ValueError):
    """A limit (torque, position, velocity) is malformed or cannot be met."""


class SpecError(ArmstackError, ValueError):
    """A problem specification is incomplete or inconsistent."""


class OutputPathError(ArmstackError, ValueError):
    """An output path cannot be written: it is a directory, lies under a file, or is read-only."""


class SolverError(ArmstackError, RuntimeError):
    """A numerical solver failed in a way its result cannot express."""


class SimulationError(ArmstackError, RuntimeError):
    """A simulation diverged or could not be run."""


class WeightError(ArmstackError, ValueError):
    """A cost weight is not symmetric, not positive (semi)definite, or not finite."""


class NotStabilizableError(ArmstackError, ValueError):
    """(A, B) has an unstable mode that the input cannot reach."""


class DTypeError(ArmstackError, ValueError):
    """An array has the wrong element type: complex where real numbers are required."""


class ParameterError(ArmstackError, ValueError):
    """A scalar setting (a time step, a start time, a duration) is outside its range."""


class SchedulerError(ArmstackError, ConnectionError):
    """A Dask scheduler cannot be reached: a malformed address, a closed port, or no answer in time."""


class ActuationError(ArmstackError, ValueError):
    """A torque the actuated joints cannot produce: a posture whose gravity torque
    loads an unactuated joint, an actuated-joint name the arm does not have."""


class EquilibriumError(ActuationError):
    """A goal (x_g, u_g) a design linearises about that is not an equilibrium of the
    model: one step moves it, f(x_g, u_g) != x_g (e.g. a posture whose gravity
    loads an unactuated joint, or a holding torque that does not hold it)."""


class DefectError(ArmstackError, ValueError):
    """A plan (xs, us) that breaks the dynamics it is said to follow:
    f(x_k, u_k) != x_{k+1} at some knot."""


# Warnings: something a run goes on with, said once.
class DampingWarning(UserWarning):
    """URDF joint damping is dropped (on the model and the plant alike)."""


class CoarseSamplingWarning(UserWarning):
    """The sample period is coarse for the plant's fastest mode: the design's
    eigenvalues do not describe the sampled loop."""
