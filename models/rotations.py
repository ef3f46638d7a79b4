"""SO(3) helpers of the task-space objectives: the logarithm map and its Jacobian, batched.

log3(R) [3] is the rotation vector w with exp([w]x) = R (rad, |w| <= pi);
jlog3(R) [3, 3] its derivative under a right perturbation, d log3(R exp([d]x)) / dd at d = 0:

    jlog3 = I + 1/2 [w]x + (1/theta^2 - (1 + cos theta) / (2 theta sin theta)) [w]x^2,   theta = |w|

(Pinocchio's ``log3``/``Jlog3``; series near theta = 0, Pinocchio's own near theta = pi).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["jlog3", "log3", "log3_along"]

_NEAR_PI = np.pi - 1e-3  # beyond it the closed forms lose digits: Pinocchio's, knot by knot
_SMALL = 1e-4  # below it, series


def _hat(w):
    """[K, 3, 3] [w]x of w [K, 3]."""
    z = np.zeros(len(w))
    return np.stack([np.stack([z, -w[:, 2], w[:, 1]], -1), np.stack([w[:, 2], z, -w[:, 0]], -1),
                     np.stack([-w[:, 1], w[:, 0], z], -1)], 1)


def log3_along(Rs, jacobian: bool = True):
    """(w [K, 3] (rad), J [K, 3, 3] or None): ``log3`` and ``jlog3`` of K rotations Rs [K, 3, 3]."""
    Rs = np.asarray(Rs, dtype=float)
    c = np.clip((np.trace(Rs, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(c)
    v = 0.5 * np.stack([Rs[:, 2, 1] - Rs[:, 1, 2], Rs[:, 0, 2] - Rs[:, 2, 0], Rs[:, 1, 0] - Rs[:, 0, 1]], -1)
    small = th < _SMALL
    s = np.sin(th)
    scale = np.where(small, 1.0 + th * th / 6.0, th / np.where(small, 1.0, s))
    w = v * scale[:, None]
    far = th > _NEAR_PI
    for k in np.flatnonzero(far):
        w[k] = pin.log3(Rs[k])
    if not jacobian:
        return w, None
    th2 = np.where(small, 1.0, th * th)
    coef = np.where(small, 1.0 / 12.0 + th * th / 720.0,
                    1.0 / th2 - (1.0 + c) / (2.0 * np.where(small, 1.0, th) * np.where(small, 1.0, s)))
    H = _hat(w)
    J = np.eye(3)[None] + 0.5 * H + coef[:, None, None] * (H @ H)
    for k in np.flatnonzero(far):
        J[k] = pin.Jlog3(Rs[k])
    return w, J


def log3(R) -> np.ndarray:
    """w [3] (rad): the rotation vector of R [3, 3]."""
    return log3_along(np.asarray(R, dtype=float)[None], jacobian=False)[0][0]


def jlog3(R) -> np.ndarray:
    """[3, 3]: the Jacobian of ``log3`` at R [3, 3] under a right perturbation R exp([d]x)."""
    return log3_along(np.asarray(R, dtype=float)[None])[1][0]
