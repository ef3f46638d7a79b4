"""Discrete-time dynamics x+ = f(x, u) and their exact Jacobians.

For an arm, x = [q, v] [nx = nq + nv], u = tau [nu], a = ABA(q, v, u).

semi_implicit_euler (default; Crocoddyl's IntegratedActionModelEuler)::

    v+ = v + dt a,    q+ = q + dt v+

rk4: classic 4-stage Runge-Kutta on xdot = F(x, u) = [v, a(q, v, u)], with u
held constant over the step (zero-order hold).

Jacobians fx = df/dx [nx, nx] and fu = df/du [nx, nu] are the exact derivatives
of the discrete map, by the chain rule through the integrator from Pinocchio's
analytic ABA derivatives (``computeABADerivatives``); finite differences are for
tests only.  Trajectories are time-first: xs [N+1, nx], us [N, nu],
fxs [N, nx, nx], fus [N, nx, nu].
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from armstack.models import _kernels
from armstack.models._validate import expect_finite, expect_option, expect_positive, expect_shape, expect_vector

INTEGRATORS = ("semi_implicit_euler", "rk4")


@runtime_checkable
class DiscreteDynamics(Protocol):
    """What the solvers in ``stack`` need from a model.

    Attributes:
        nx, nu: state and control dimensions.
        dt: time step (s).
        u_lower, u_upper: [nu] control bounds (-inf/inf where none).
    """

    nx: int
    nu: int
    dt: float
    u_lower: np.ndarray
    u_upper: np.ndarray

    def step(self, x, u) -> np.ndarray:
        """x+ [nx]."""

    def derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(fx [nx, nx], fu [nx, nu]) at (x, u)."""

    def rollout(self, x0, us) -> np.ndarray:
        """xs [N+1, nx] from x0 [nx] under us [N, nu]."""

    def derivatives_along(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        """(fxs [N, nx, nx], fus [N, nx, nu]) at (xs[k], us[k]), k < N."""


class DiscreteDynamicsBase:
    """Shared checks and trajectory loops for ``DiscreteDynamics`` models.

    Subclasses set ``nx, nu, dt, u_lower, u_upper`` and implement the unchecked
    kernels ``_step(x, u)`` and ``_derivatives(x, u)``; they may override
    ``_derivatives_along`` with a faster batched version.
    """

    nx: int
    nu: int
    dt: float

    def step(self, x, u) -> np.ndarray:
        return self._step(expect_vector(x, self.nx, "x"), expect_vector(u, self.nu, "u"))

    def derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        return self._derivatives(expect_vector(x, self.nx, "x"), expect_vector(u, self.nu, "u"))

    def rollout(self, x0, us) -> np.ndarray:
        x0 = expect_vector(x0, self.nx, "x0")
        us = self._check_us(us)
        xs = np.empty((len(us) + 1, self.nx))
        xs[0] = x0
        for k, u in enumerate(us):
            xs[k + 1] = self._step(xs[k], u)
        return xs

    def derivatives_along(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        us = self._check_us(us)
        N = len(us)
        if N == 0:
            from armstack.models.errors import ShapeError

            raise ShapeError(f"us: expected at least one control (N >= 1), got shape {us.shape}")
        xs = np.asarray(xs, dtype=float)
        if xs.ndim != 2 or xs.shape[1] != self.nx or xs.shape[0] not in (N, N + 1):
            raise_shape = f"xs: expected ({N + 1}, {self.nx}) or ({N}, {self.nx}), got {xs.shape}"
            from armstack.models.errors import ShapeError

            raise ShapeError(raise_shape)
        expect_finite(xs[:N], "xs")
        return self._derivatives_along(xs[:N], us)

    def _check_us(self, us) -> np.ndarray:
        us = np.asarray(us, dtype=float)
        if us.ndim != 2 or us.shape[1] != self.nu:
            expect_shape(us, (len(us) if us.ndim else 0, self.nu), "us")
        return expect_finite(us, "us")

    def _derivatives_along(self, xs, us):
        N = len(us)
        fxs, fus = np.empty((N, self.nx, self.nx)), np.empty((N, self.nx, self.nu))
        for k in range(N):
            fxs[k], fus[k] = self._derivatives(xs[k], us[k])
        return fxs, fus


class ArmDynamics(DiscreteDynamicsBase):
    """The discretised arm: x = [q, v], u = tau.

    Holds its own Pinocchio ``Data`` (not shared with the ``Arm``), so one
    instance per thread.

    Args:
        arm: a ``models.Arm``.
        dt: time step (s), finite and > 0.
        integrator: "semi_implicit_euler" or "rk4".
    """

    def __init__(self, arm, dt: float, integrator: str = "semi_implicit_euler"):
        self.arm = arm
        self.dt = expect_positive(dt, "dt")
        self.integrator = expect_option(integrator, INTEGRATORS, "integrator")
        self.model = arm.model
        self.data = arm.model.createData()
        n = arm.nv
        self.nq, self.nv, self.nx, self.nu = arm.nq, n, arm.nq + n, arm.nu
        self.u_lower = -arm.torque_limits
        self.u_upper = arm.torque_limits
        # Views into the Data fields computeABADerivatives writes; they stay
        # valid for the life of self.data, and are copied before being kept.
        self._da_dq, self._da_dv, self._da_du = self.data.ddq_dq, self.data.ddq_dv, self.data.Minv
        self._x_shape, self._u_shape = (self.nx,), (self.nu,)
        self._eye = np.eye(n)
        if self.integrator == "rk4":
            self._step = self._step_rk4
            self._derivatives = self._derivatives_rk4
            self._derivatives_along = super()._derivatives_along
            self.step = super().step
            self.derivatives = super().derivatives
            self.derivatives_along = super().derivatives_along

    def __repr__(self) -> str:
        return f"ArmDynamics({self.arm.name!r}, dt={self.dt}, integrator={self.integrator!r})"

    # ---------------------------------------------------- semi-implicit Euler
    def _fast(self, x, u) -> bool:
        """True when x, u are float64 vectors of the right length (the common
        case; anything else takes the checked path, which converts or raises)."""
        return (
            x.__class__ is np.ndarray
            and u.__class__ is np.ndarray
            and x.shape == self._x_shape
            and u.shape == self._u_shape
            and x.dtype == np.float64
            and u.dtype == np.float64
        )

    def step(self, x, u) -> np.ndarray:
        if not self._fast(x, u):
            return super().step(x, u)
        x_next, finite = self._step_checked(x, u)
        if not finite:
            expect_finite(x, "x")
            expect_finite(u, "u")
        return x_next

    def derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        # _fast inlined: this is the hottest call of the single-knot API.
        if not (
            x.__class__ is np.ndarray
            and u.__class__ is np.ndarray
            and x.shape == self._x_shape
            and u.shape == self._u_shape
            and x.dtype == np.float64
            and u.dtype == np.float64
        ):
            return super().derivatives(x, u)
        n = self.nq
        pin.computeABADerivatives(self.model, self.data, x[:n], x[n:], u)
        fx, fu, finite = _kernels.sie_jacobians(self._da_dq, self._da_dv, self._da_du, self.dt, x, u)
        if not finite:
            expect_finite(x, "x")
            expect_finite(u, "u")
        return fx, fu

    def _step_checked(self, x, u):
        n = self.nq
        return _kernels.sie_update(x, pin.aba(self.model, self.data, x[:n], x[n:], u), self.dt)

    def _step(self, x, u):
        return self._step_checked(x, u)[0]

    def _derivatives(self, x, u):
        n = self.nq
        pin.computeABADerivatives(self.model, self.data, x[:n], x[n:], u)
        fx, fu, _ = _kernels.sie_jacobians(self._da_dq, self._da_dv, self._da_du, self.dt, x, u)
        return fx, fu

    def derivatives_along(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        fast = (
            xs.__class__ is np.ndarray
            and us.__class__ is np.ndarray
            and xs.dtype == np.float64
            and us.dtype == np.float64
            and us.ndim == 2
            and us.shape[1] == self.nu
            and us.shape[0] > 0
            and xs.ndim == 2
            and xs.shape[1] == self.nx
            and xs.shape[0] in (len(us), len(us) + 1)
        )
        if not fast:
            return super().derivatives_along(xs, us)
        fxs, fus, finite = self._sie_along(xs[: len(us)], us)
        if not finite:
            expect_finite(xs[: len(us)], "xs")
            expect_finite(us, "us")
        return fxs, fus

    def _sie_along(self, xs, us):
        n, N = self.nq, len(us)
        A, B, C = np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n, n))
        cabd, model, data = pin.computeABADerivatives, self.model, self.data
        dq, dv, du = self._da_dq, self._da_dv, self._da_du
        for k, (q, v, u) in enumerate(zip(xs[:, :n], xs[:, n:], us)):
            cabd(model, data, q, v, u)
            A[k] = dq
            B[k] = dv
            C[k] = du
        return _kernels.sie_jacobians_along(A, B, C, self.dt, xs, us)

    def _derivatives_along(self, xs, us):
        fxs, fus, _ = self._sie_along(xs, us)
        return fxs, fus

    # -------------------------------------------------------------------- RK4
    def _F(self, x, u):
        n = self.nq
        return np.concatenate((x[n:], pin.aba(self.model, self.data, x[:n], x[n:], u)))

    def _F_derivatives(self, x, u):
        """Continuous Jacobians Fx [nx, nx], Fu [nx, nu] and F(x, u)."""
        n = self.nq
        dq, dv, du = pin.computeABADerivatives(self.model, self.data, x[:n], x[n:], u)
        Fx = np.zeros((2 * n, 2 * n))
        Fx[:n, n:] = self._eye
        Fx[n:, :n] = dq
        Fx[n:, n:] = dv
        Fu = np.zeros((2 * n, n))
        Fu[n:] = du
        F = np.concatenate((x[n:], self.data.ddq))
        return F, Fx, Fu

    def _step_rk4(self, x, u):
        h = self.dt
        k1 = self._F(x, u)
        k2 = self._F(x + 0.5 * h * k1, u)
        k3 = self._F(x + 0.5 * h * k2, u)
        k4 = self._F(x + h * k3, u)
        return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)

    def _derivatives_rk4(self, x, u):
        h, I = self.dt, np.eye(self.nx)
        k1, A1, B1 = self._F_derivatives(x, u)
        dk1x, dk1u = A1, B1
        k2, A2, B2 = self._F_derivatives(x + 0.5 * h * k1, u)
        dk2x, dk2u = A2 @ (I + 0.5 * h * dk1x), A2 @ (0.5 * h * dk1u) + B2
        k3, A3, B3 = self._F_derivatives(x + 0.5 * h * k2, u)
        dk3x, dk3u = A3 @ (I + 0.5 * h * dk2x), A3 @ (0.5 * h * dk2u) + B3
        _, A4, B4 = self._F_derivatives(x + h * k3, u)
        dk4x, dk4u = A4 @ (I + h * dk3x), A4 @ (h * dk3u) + B4
        fx = I + (h / 6.0) * (dk1x + 2 * dk2x + 2 * dk3x + dk4x)
        fu = (h / 6.0) * (dk1u + 2 * dk2u + 2 * dk3u + dk4u)
        return fx, fu

    # ------------------------------------------------------ continuous model
    def continuous_derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(A [nx, nx], B [nx, nu]) of xdot = F(x, u) = [v, ABA(q, v, u)]."""
        _, Fx, Fu = self._F_derivatives(expect_vector(x, self.nx, "x"), expect_vector(u, self.nu, "u"))
        return Fx, Fu
