"""Task-space objectives of the linear MPC: frame targets as Gauss-Newton cost terms.

A ``FrameTarget`` asks that a frame F of the arm be at the position p*_k
(one point, or a window [N+1, 3] of them) and, optionally, at the
orientation R*.  With x = [q, v] and the frame residual

    r(q) = [p_WF(q) - p*_k ;  log3(R*' R_WF(q))]          (m; rad, the second part with an orientation)

the MPC's QP gets, at knots k = 1..N, the Gauss-Newton terms of the cost
1/2 |r(q_k)|^2_{W_k}, linearised about a prediction qhat_k of the plan
(``stack.mpc``: the previous plan shifted by one knot; the measured state
held when there is none):

    1/2 |W_k^{1/2} (r_k + J_k (q_k - qhat_k))|^2,    r_k = r(qhat_k),  J_k = dr/dq (qhat_k)
    J_k = [J_p ; Jlog3(R*' R) R' J_w]       (J_p, J_w: the frame's LOCAL_WORLD_ALIGNED Jacobian rows)

In the QP's deviations dx_k = x_k - xbar_k that is Hessian blocks
J_k' W_k J_k on the q block of Q_k and linear terms J_k' W_k (r_k + J_k (qbar_k
- qhat_k)) (``TaskCost``), summed over the targets.  W_k = diag(w I3, w_R I3)
with w = ``weight`` (per m^2) and w_R = ``orientation_weight`` (per rad^2) on
knots 1..N-1, times ``terminal_weight`` at knot N (knot 0 is the measured
state: no term).  The joint-space Q, R of the MPC stay as regularisation.
Targets can change every step (``MPC.update(..., target=)``, ``TaskTerms.resolve``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.checks import expect_finite, expect_positive
from armstack.models.errors import ShapeError
from armstack.models.rotations import log3_along
from armstack.stack import _task_kernels

__all__ = ["FrameTarget", "TaskCost", "TaskTerms", "rotation_of"]


def rotation_of(value, name: str) -> np.ndarray:
    """R [3, 3] from a rotation matrix or a unit quaternion [4] (w, x, y, z; normalised here).

    Raises:
        ShapeError: another shape, a zero quaternion, or a matrix that is not a rotation (1e-6).
    """
    a = np.asarray(value, dtype=float)
    if a.shape == (4,):
        n = np.linalg.norm(a)
        if not n > 0:
            raise ShapeError(f"{name}: expected a non-zero quaternion (w, x, y, z), got {a.tolist()!r}")
        w, x, y, z = a / n
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    if a.shape != (3, 3):
        raise ShapeError(f"{name}: expected a rotation matrix (3, 3) or a quaternion (4,), got {a.shape}")
    expect_finite(a, name)
    if not (np.allclose(a.T @ a, np.eye(3), atol=1e-6) and np.linalg.det(a) > 0):
        raise ShapeError(f"{name}: expected a rotation matrix (R'R = I, det R = 1), got {a.tolist()!r}")
    return a


@dataclass(frozen=True, eq=False)
class FrameTarget:
    """A task-space objective of the MPC: frame ``frame`` at ``position`` (and ``rotation``).

    Attributes:
        frame: a frame of the arm (``Arm.frame_names``).
        position: [3] (m) one point for every knot, or [N+1, 3] a window of
            points (row k: knot k); None: no position objective.
        rotation: R*_WF [3, 3], or a quaternion [4] (w, x, y, z); None: no orientation objective.
        weight: w (per m^2) of the position residual on knots 1..N-1.
        orientation_weight: w_R (per rad^2) of the orientation residual.
        terminal_weight: the factor of both weights at knot N.

    Raises:
        ValueError: neither position nor rotation, weights not positive.  ShapeError: their shapes.
    """

    frame: str
    position: np.ndarray | None = None
    rotation: np.ndarray | None = None
    weight: float = 1e4
    orientation_weight: float = 1e2
    terminal_weight: float = 1.0

    def __post_init__(self):
        if self.position is None and self.rotation is None:
            raise ValueError(f"FrameTarget {self.frame!r}: expected a position, a rotation or both, got neither")
        if self.position is not None:
            p = np.array(self.position, dtype=float)
            if p.ndim not in (1, 2) or p.shape[-1] != 3:
                raise ShapeError(f"FrameTarget {self.frame!r} position: expected (3,) or (N+1, 3), got {p.shape}")
            object.__setattr__(self, "position", expect_finite(p, "position"))
        if self.rotation is not None:
            object.__setattr__(self, "rotation", rotation_of(self.rotation, f"FrameTarget {self.frame!r} rotation"))
        for name in ("weight", "orientation_weight", "terminal_weight"):
            object.__setattr__(self, name, expect_positive(getattr(self, name), name, allow_zero=True))


@dataclass(frozen=True, eq=False)
class TaskCost:
    """The Gauss-Newton terms of one step in the QP's deviations (summed over the targets).

    Attributes:
        dQ: [N+1, nx, nx] added stage Hessians (knot N: the terminal one; nonzero on the q block only).
        dq: [N+1, nx] added linear terms (the cost's dq_k' dx_k).
        cost: the task cost 1/2 sum_k |r_k|^2_{W_k} at the prediction.
        position_error: [n_targets] |p_WF - p*| at knot 1 of the prediction (m; nan without a position).
    """

    dQ: np.ndarray
    dq: np.ndarray
    cost: float
    position_error: np.ndarray


class TaskTerms:
    """The ``FrameTarget`` terms of an MPC on an arm (module docstring).

    Args:
        arm: the ``models.Arm`` (revolute or prismatic joints: nq = nv).
        targets: one ``FrameTarget`` or a sequence of them.
        N: the horizon; nx: the state size (nq + nv).

    Raises:
        TypeError: targets not FrameTargets.  ShapeError: a window not [N+1, 3], nq != nv.
        UnknownNameError: a frame the arm does not have.
    """

    def __init__(self, arm, targets, N: int, nx: int):
        targets = (targets,) if isinstance(targets, FrameTarget) else tuple(targets)
        if not targets or not all(isinstance(t, FrameTarget) for t in targets):
            raise TypeError(f"task: expected a FrameTarget or a sequence of them, got {targets!r}")
        if arm.nq != arm.nv or nx != arm.nq + arm.nv:
            raise ShapeError(f"task: expected an arm with nq = nv and nx = nq + nv, got nq {arm.nq}, nv {arm.nv}, "
                             f"nx {nx}")
        self.arm, self.targets, self.N, self.nx, self.nq = arm, targets, N, nx, arm.nq
        for t in targets:
            arm.frame_id(t.frame)
            self._window(t.position, t)
        w = np.ones(N)
        self._knot_scale = [np.r_[w[:-1], t.terminal_weight] for t in targets]  # knots 1..N
        self.defaults = tuple(self._resolved(t, t.position, t.rotation) for t in targets)
        # [N, n] per target: its residuals' weights at knots 1..N (``_weights``)
        self._weight_rows = [np.ascontiguousarray(np.array(([t.weight] * 3 if t.position is not None else [])
                                                           + ([t.orientation_weight] * 3 if t.rotation is not None
                                                              else []))[None, :] * scale[:, None])
                             for t, scale in zip(targets, self._knot_scale)]

    def _window(self, p, t):
        """p [N+1, 3] of a point [3] or a window (ShapeError otherwise)."""
        if p is None:
            return None
        p = np.asarray(p, dtype=float)
        if p.shape == (3,):
            return np.broadcast_to(p, (self.N + 1, 3))
        if p.shape != (self.N + 1, 3):
            raise ShapeError(f"target of {t.frame!r}: expected a position (3,) or a window ({self.N + 1}, 3), "
                             f"got {p.shape}")
        return expect_finite(p, f"target of {t.frame!r}")

    def _resolved(self, t, p, R):
        return (self._window(p, t) if t.position is not None else None,
                R if t.rotation is not None else None)

    def resolve(self, target=None) -> tuple:
        """The step's targets: one (P [N+1, 3] or None, R [3, 3] or None) per ``FrameTarget``.

        Args:
            target: None (the descriptions' own); for one FrameTarget a position
                [3], a window [N+1, 3], a pose [7] (p, quaternion w, x, y, z) or
                [12] (p, R row-major), or a pair (p, R); with several, a sequence
                of those (None entries keep the description's).

        Raises:
            ShapeError: another shape; a rotation for a target without an orientation objective (ValueError).
        """
        if target is None:
            return self.defaults
        values = (target,) if len(self.targets) == 1 else tuple(target)
        if len(values) != len(self.targets):
            raise ShapeError(f"target: expected one per FrameTarget ({len(self.targets)}), got {len(values)}")
        out = []
        for t, d, v in zip(self.targets, self.defaults, values):
            if v is None:
                out.append(d)
                continue
            if isinstance(v, tuple) and len(v) == 2:
                p, R = v
            else:
                a = np.asarray(v, dtype=float)
                p, R = (a[:3], a[3:]) if a.shape in ((7,), (12,)) else (a, None)
                if R is not None and R.shape == (9,):
                    R = R.reshape(3, 3)
            if R is not None:
                if t.rotation is None:
                    raise ValueError(f"target of {t.frame!r}: a rotation for a FrameTarget without one")
                R = rotation_of(R, f"target of {t.frame!r}")
            if p is not None and t.position is None:
                if R is None:
                    raise ValueError(f"target of {t.frame!r}: a position for a FrameTarget without one")
                p = None  # a pose for an orientation-only target: its rotation
            out.append((self._window(p, t) if p is not None else d[0], R if R is not None else d[1]))
        return tuple(out)

    def residuals(self, qs, resolved, knots, jacobian: bool = True):
        """Per target: (r [K, 3 or 6 or 3], J [K, ., nq] or None) of the K postures qs
        [K, nq] at knots ``knots`` [K] of the window (position rows first)."""
        out = []
        qs = np.ascontiguousarray(qs)
        for t, (P, R) in zip(self.targets, resolved):
            parts = []
            if P is not None:
                p, Jp = self.arm.frames_along(qs, (t.frame,), jacobian=True) if jacobian else (
                    self.arm.frames_along(qs, (t.frame,)), None)
                parts.append((p[:, 0] - P[knots], None if Jp is None else Jp[:, 0]))
            if R is not None:
                R_WF, Jw = self.arm.frame_rotations_along(qs, t.frame)
                e, Jl = log3_along(np.matmul(R.T[None], R_WF), jacobian)
                parts.append((e, (Jl @ R_WF.transpose(0, 2, 1) @ Jw) if jacobian else None))
            if len(parts) == 1:
                out.append(parts[0])
            else:
                out.append((np.concatenate([a for a, _ in parts], axis=1),
                            np.concatenate([b for _, b in parts], axis=1) if jacobian else None))
        return out

    def _weights(self, i) -> np.ndarray:
        """[N, n] the residual weights of target i at knots 1..N."""
        return self._weight_rows[i]

    def cost(self, xs, resolved) -> float:
        """The task cost 1/2 sum_{k=1..N} |r(q_k)|^2_{W_k} of states xs [N+1, nx] (not linearised)."""
        knots = np.arange(1, self.N + 1)
        total = 0.0
        for i, (r, _) in enumerate(self.residuals(np.asarray(xs)[1:, : self.nq], resolved, knots, jacobian=False)):
            total += 0.5 * float(np.sum(self._weights(i) * r * r))
        return total

    def gauss_newton(self, prediction, xbar, resolved) -> TaskCost:
        """The step's ``TaskCost``: the terms linearised about the prediction [N, nx]
        (knots 1..N), in deviations from the linearisation xbar [N+1, nx]."""
        N, nx, nq = self.N, self.nx, self.nq
        knots = np.arange(1, N + 1)
        qh = prediction[:, :nq]
        shift = xbar[1:, :nq] - qh  # [N, nq]
        dQ, dq = np.zeros((N + 1, nx, nx)), np.zeros((N + 1, nx))
        cost, err = 0.0, np.full(len(self.targets), np.nan)
        shift = np.ascontiguousarray(shift)
        for i, (r, J) in enumerate(self.residuals(qh, resolved, knots)):
            if resolved[i][0] is not None:
                err[i] = float(np.linalg.norm(r[0, :3]))
            cost += _task_kernels.gauss_newton_terms(np.ascontiguousarray(r), np.ascontiguousarray(J),
                                                     self._weights(i), shift, dQ, dq)
        return TaskCost(dQ=dQ, dq=dq, cost=cost, position_error=err)

    def gravity_reference(self, xs) -> np.ndarray:
        """us_ref [N, nu]: the actuated gravity torques of the postures xs [N, nx] (N·m)."""
        return self.arm.actuated_gravity_along(xs[:, : self.nq])
