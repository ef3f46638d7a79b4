"""Diagonal quadratic weights of the state and torque costs, and the standard sets.

A ``Weights(q, v, r)`` gives, for an arm (or its dynamics) with nq positions,
nv velocities and nu torques,

    Q = diag(q on every position, v on every velocity)   [nx, nx]
    R = r I                                               [nu, nu]

the weights of LQR, MPC and TVLQR in ``experiments.catalogue`` (which
re-exports these names) and of the tests of ``stack``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MOTION", "STIFF", "SWING", "UPRIGHT", "Weights"]


@dataclass(frozen=True)
class Weights:
    """Quadratic weights Q = diag(q on each position, v on each velocity), R = r I."""

    q: float
    v: float
    r: float

    def Q(self, arm) -> np.ndarray:
        """[nx, nx] state weight of ``arm`` (anything with nq and nv: an arm or its dynamics)."""
        return np.diag(np.r_[self.q * np.ones(arm.nq), self.v * np.ones(arm.nv)])

    def R(self, arm) -> np.ndarray:
        """[nu, nu] torque weight."""
        return self.r * np.eye(arm.nu)


#: Reaches and tracking on the arms (compare, reach, layered).
MOTION = Weights(q=1e3, v=1.0, r=1e-3)
#: Holding a posture against pulses and faults (balance, robustness).
STIFF = Weights(q=1e4, v=10.0, r=1e-2)
#: The double pendulum about upright.
UPRIGHT = Weights(q=10.0, v=1.0, r=0.1)
#: The double pendulum tracking a swing-up plan: ten times UPRIGHT on the state.
SWING = Weights(q=100.0, v=10.0, r=0.1)
