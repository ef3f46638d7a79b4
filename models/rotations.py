"""SO(3) helpers of the task-space objectives: the logarithm map and its Jacobian (Pinocchio's).

log3(R) [3] is the rotation vector w with exp([w]x) = R (rad, |w| <= pi);
jlog3(R) [3, 3] its derivative under a right perturbation, d log3(R exp([d]x)) / dd at d = 0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["jlog3", "log3"]


def log3(R) -> np.ndarray:
    """w [3] (rad): the rotation vector of R [3, 3]."""
    return np.array(pin.log3(np.asarray(R, dtype=float)), dtype=float)


def jlog3(R) -> np.ndarray:
    """[3, 3]: the Jacobian of ``log3`` at R [3, 3] under a right perturbation R exp([d]x)."""
    return np.array(pin.Jlog3(np.asarray(R, dtype=float)), dtype=float)
