"""The control chapter's mobile robot: a unicycle, behind the same
``DiscreteDynamics`` interface as the arms.

State x = [p_x, p_y, theta] (m, m, rad), control u = [v, omega] (m/s, rad/s):

    x+ = x + dt [v cos(theta), v sin(theta), omega]      (forward Euler)

with exact Jacobians

    fx = I + dt [[0, 0, -v sin(theta)], [0, 0, v cos(theta)], [0, 0, 0]]
    fu = dt [[cos(theta), 0], [sin(theta), 0], [0, 1]].

Bounds |v| <= v_max, |omega| <= omega_max are the ``u_lower``/``u_upper`` the
solvers plan within.
"""

from __future__ import annotations

import numpy as np

from armstack.models.checks import expect_positive
from armstack.models.discrete import DiscreteDynamicsBase


class Unicycle(DiscreteDynamicsBase):
    """Discrete unicycle.

    Args:
        dt: step (s).
        v_max: speed limit (m/s).
        omega_max: turn-rate limit (rad/s).
    """

    name = "unicycle"

    def __init__(self, dt: float = 0.05, *, v_max: float = 1.0, omega_max: float = 2.0):
        self.dt = expect_positive(dt, "dt")
        self.v_max = expect_positive(v_max, "v_max")
        self.omega_max = expect_positive(omega_max, "omega_max")
        self.nx, self.nu = 3, 2
        self.u_upper = np.array([self.v_max, self.omega_max])
        self.u_lower = -self.u_upper

    def _step(self, x, u):
        c, s = np.cos(x[2]), np.sin(x[2])
        return x + self.dt * np.array([u[0] * c, u[0] * s, u[1]])

    def _derivatives(self, x, u):
        c, s, dt = np.cos(x[2]), np.sin(x[2]), self.dt
        fx = np.eye(3)
        fx[0, 2] = -dt * u[0] * s
        fx[1, 2] = dt * u[0] * c
        fu = np.array([[dt * c, 0.0], [dt * s, 0.0], [0.0, dt]])
        return fx, fu

    @staticmethod
    def continuous(x, u) -> np.ndarray:
        """xdot [3] of the continuous unicycle."""
        return np.array([u[0] * np.cos(x[2]), u[0] * np.sin(x[2]), u[1]])
