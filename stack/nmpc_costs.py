"""Cost terms of the nonlinear MPC (``stack.nmpc``) beyond ``stack.costs``:
joint acceleration bounds as an augmented-Lagrangian term, and the frame
costs of a task's targets.

Acceleration bounds (``stack.acceleration.AccelerationBounds``): with
a_k = (v_{k+1} - v_k) / dt, k = 0..N-1, the rows

    g_k = [a_k - a_max ; -a_k - a_max] <= 0       [2 nv]  (rad/s²)

depend on (x_k, u_k) through the dynamics (v_{k+1} = f_v(x_k, u_k)), so a
running term of knot k covers them exactly:

    Σ_j (max(0, μ g_kj + λ_kj)² - λ_kj²) / (2 μ)        (PHR, as ``ConstraintPenalty``)

with the Jacobians da_k/dx_k = (∂f_v/∂x - [0 I]) / dt and da_k/du_k = ∂f_v/∂u / dt
read from the trajectory's linearisation (fxs, fus), and the Gauss-Newton
Hessian μ Gᵀ G on the active rows.  It reads the next knot's velocity, so it
is a trajectory term (``trajectory_term``): the solver evaluates it on the
whole rollout (``stack.cost_packing``), never knot by knot.
"""

from __future__ import annotations

import numpy as np

from armstack.models.errors import ShapeError
from armstack.stack.costs import FrameRotationCost, FrameTranslationCost

__all__ = ["AccelerationPenalty", "task_costs"]


class AccelerationPenalty:
    """The acceleration rows of an ``AccelerationRows`` (``stack.acceleration``) as the
    running term of the module docstring.

    Args:
        rows: the ``AccelerationRows`` (nq, nv, dt, a_max [nv]; inf: no bound).
        mu: the penalty μ > 0 (per (rad/s²)²).
        lambdas: [N, 2 nv] multipliers >= 0 (default 0: the squared hinge).
    """

    trajectory_term = True
    frames: tuple = ()
    gravity = False

    def __init__(self, rows, mu: float, lambdas=None, name: str = "acceleration"):
        self.rows, self.mu, self.name = rows, float(mu), name
        self.lambdas = None if lambdas is None else np.asarray(lambdas, dtype=float)
        nv = rows.nv
        if self.lambdas is not None and (self.lambdas.ndim != 2 or self.lambdas.shape[1] != 2 * nv):
            raise ShapeError(f"{name}: lambdas: expected (N, {2 * nv}), got {self.lambdas.shape}")
        self._bounded = np.r_[np.isfinite(rows.a_max), np.isfinite(rows.a_max)]
        self._a_max = np.where(np.isfinite(rows.a_max), rows.a_max, 0.0)

    def residuals_along(self, xs) -> np.ndarray:
        """g [N, 2 nv] at the states xs [N+1, nx] (rad/s²; -inf on unbounded joints)."""
        r = self.rows
        v = np.asarray(xs)[:, r.nq:]
        a = (v[1:] - v[:-1]) / r.dt
        g = np.concatenate((a - self._a_max, -a - self._a_max), axis=1)
        return np.where(self._bounded, g, -np.inf)

    def worst_hard(self, traj) -> float:
        """The worst row along ``traj`` if the rows are hard (rad/s²), else -inf (the line-search filter's)."""
        return float(self.residuals_along(traj.xs).max()) if self.rows.hard else -np.inf

    def _c(self, g):
        lam = 0.0 if self.lambdas is None else self.lambdas
        return np.maximum(self.mu * g + lam, 0.0), lam  # g = -inf (no bound): c = 0

    def trajectory_value(self, traj) -> float:
        """The term's value along a ``models.Trajectory`` (its xs)."""
        c, lam = self._c(self.residuals_along(traj.xs))
        return 0.5 * float(np.sum((c * c - lam * lam) / self.mu))

    def add_trajectory_derivatives(self, d, traj, scale: float) -> None:
        """Add scale times the Gauss-Newton derivatives into ``d`` (running, [N, ...]),
        from the linearised trajectory's fxs [N, nx, nx] and fus [N, nx, nu]."""
        r = self.rows
        nq, nv, dt = r.nq, r.nv, r.dt
        c, _ = self._c(self.residuals_along(traj.xs))
        Ax = traj.fxs[:, nq:, :].copy()  # da/dx [N, nv, nx]
        Ax[:, :, nq:] -= np.eye(nv)
        Ax /= dt
        Au = traj.fus[:, nq:, :] / dt  # da/du [N, nv, nu]
        s = scale * (c[:, :nv] - c[:, nv:])  # the two signs of each joint's pair of rows
        h = scale * self.mu * ((c[:, :nv] > 0).astype(float) + (c[:, nv:] > 0))
        d.lx += np.einsum("ki,kia->ka", s, Ax)
        d.lu += np.einsum("ki,kia->ka", s, Au)
        d.lxx += np.einsum("kia,ki,kib->kab", Ax, h, Ax)
        d.luu += np.einsum("kia,ki,kib->kab", Au, h, Au)
        d.lux += np.einsum("kia,ki,kib->kab", Au, h, Ax)

    def knot_values(self, *args):
        raise ValueError(f"{self.name}: a trajectory term (a_k reads v_k+1): evaluated on a rollout only")

    add_knot_derivatives = knot_residuals = knot_values


def task_costs(task, resolved, N: int) -> tuple[list, list]:
    """(running, terminal) frame cost terms of a ``stack.task.TaskTerms`` at the
    targets ``resolved`` (``TaskTerms.resolve``): a ``FrameTranslationCost`` with a
    point per knot (weight w) and a ``FrameRotationCost`` (w_R), times
    ``terminal_weight`` at knot N."""
    running, terminal = [], []
    arm = task.arm
    for t, (p, R) in zip(task.targets, resolved):
        tw, name = t.terminal_weight, f"task {t.frame}"
        if p is not None:
            running.append(FrameTranslationCost(arm, t.frame, p[:N], t.weight, name=name))
            terminal.append(FrameTranslationCost(arm, t.frame, p[N:], t.weight * tw, name=name))
        if R is not None:
            running.append(FrameRotationCost(arm, t.frame, R, t.orientation_weight, name=name))
            terminal.append(FrameRotationCost(arm, t.frame, R, t.orientation_weight * tw, name=name))
    return running, terminal
