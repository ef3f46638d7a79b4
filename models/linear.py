"""Linear time-invariant dynamics x+ = A x + B u behind the DiscreteDynamics
interface (for LQ problems, tests, and linearised models)."""

from __future__ import annotations

import numpy as np

from armstack.models.checks import expect_finite, expect_positive, expect_shape
from armstack.models.discrete import DiscreteDynamicsBase


class LinearDynamics(DiscreteDynamicsBase):
    """x+ = A x + B u.

    Args:
        A: [nx, nx], B: [nx, nu], dt: the step the matrices describe (s).
        u_lower, u_upper: [nu] control bounds (default unbounded).
    """

    def __init__(self, A, B, dt: float, u_lower=None, u_upper=None):
        A = np.asarray(A, dtype=float)
        nx = A.shape[0] if A.ndim == 2 else -1
        self.A = expect_finite(expect_shape(A, (nx, nx), "A"), "A")
        B = np.asarray(B, dtype=float)
        self.B = expect_finite(expect_shape(B, (nx, B.shape[1] if B.ndim == 2 else -1), "B"), "B")
        self.nx, self.nu = self.A.shape[0], self.B.shape[1]
        self.dt = expect_positive(dt, "dt")
        self.u_lower = np.full(self.nu, -np.inf) if u_lower is None else np.asarray(u_lower, dtype=float)
        self.u_upper = np.full(self.nu, np.inf) if u_upper is None else np.asarray(u_upper, dtype=float)

    def _step(self, x, u):
        return self.A @ x + self.B @ u

    def _derivatives(self, x, u):
        return self.A.copy(), self.B.copy()
