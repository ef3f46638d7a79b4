"""Joint damping against the integrator's step: the fastest decay rate of an
arm's URDF damping (``damping_rate``) and the warning a too coarse step gets
(``check_damping_step``, called by every discretised arm)."""

from __future__ import annotations

import warnings

import scipy.linalg
import numpy as np

from armstack.models.errors import DampingWarning

__all__ = ["check_damping_step", "damping_rate"]


# Largest dt·lambda on the negative real axis for which each integrator is
# stable: semi-implicit Euler v+ = (1 - dt lambda) v on a pure damping mode;
# the constant-acceleration step has the same velocity update; classic RK4's
# stability region reaches -2.785.
_DAMPING_STABILITY = {"semi_implicit_euler": 2.0, "constant_acceleration": 2.0, "rk4": 2.785}


def damping_rate(arm, q=None) -> tuple[float, np.ndarray]:
    """(lambda [1/s], eigenvector [nv]): the fastest decay rate of the joint
    damping, the largest eigenvalue of M(q)^-1 D (q default the reference posture)."""
    M = arm.mass_matrix(arm.reference_q if q is None else q)
    lam, vec = scipy.linalg.eigh(np.diag(arm.damping), M)
    return float(lam[-1]), vec[:, -1]


def check_damping_step(arm, dt: float, integrator: str) -> None:
    """Warn (``DampingWarning``) when the arm's joint damping makes the
    explicit step unstable: dt times the fastest damping rate (``damping_rate``,
    at the reference posture) beyond the integrator's stability limit on the
    negative real axis.  The warning names the joints of that mode."""
    lam, vec = damping_rate(arm)
    limit = _DAMPING_STABILITY[integrator]
    if dt * lam < limit:
        return
    weight = np.abs(vec) * np.sqrt(arm.damping)
    joints = [arm.joint_names[i] for i in np.argsort(-weight) if weight[i] >= 0.1 * weight.max()]
    warnings.warn(
        f"{arm.name}: dt = {dt!r} s is too coarse for its URDF joint damping: the damping of "
        + ", ".join(f"{j!r} ({arm.damping[arm.joint_names.index(j)]:g} N·m·s/rad)" for j in joints)
        + f" decays at {lam:.4g} 1/s, and {integrator} is unstable for dt·lambda >= {limit:g} "
        f"(here {dt * lam:.3g}); use dt < {limit / lam:.3g} s, or load the arm with joint_damping=False "
        "(on the plant too)", DampingWarning, stacklevel=4)
