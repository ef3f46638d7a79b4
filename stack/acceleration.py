"""Joint acceleration bounds of a horizon problem: rows linear in the predicted states.

With the semi-implicit Euler map (``arm.discretize(dt)``) the acceleration
of step k is a_k = (v_{k+1} - v_k) / dt, k = 0..N-1 (v_0 the measured
velocity), so the bound

    |a_k,i| <= fraction limit_i            (rad/s², every joint i, k = 0..N-1)

is a pair of linear rows coupling knots k and k+1.  In the deviations
dx = x - xbar of a linearisation (``stack.mpc``) the rows read

    lo_k <= (dv_{k+1} - dv_k) / dt <= hi_k,   [lo_k, hi_k] = [-a_max, a_max] - (vbar_{k+1} - vbar_k) / dt,

exact (no linearisation error: the rows are linear in the states).  Hard rows
are hard; soft rows take a slack r >= 0 with the penalty w/2 r^2 + rho1 r
(w the record's ``weight``, rho1 the MPC's L1 weight), as the soft joint
limits.  ``AccelerationBounds`` is the record a controller takes
(``MPC(..., acceleration=AccelerationBounds(...))``); ``AccelerationRows``
is its resolution on a problem's sizes, and ``accelerations`` /
``acceleration_violation`` evaluate a state trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armstack.models.errors import LimitError, ParameterError, ShapeError

__all__ = ["AccelerationBounds", "AccelerationRows", "acceleration_rows", "acceleration_violation", "accelerations"]


@dataclass(frozen=True)
class AccelerationBounds:
    """Bounds |a_k,i| <= fraction limit_i on the joint accelerations a_k = (v_{k+1} - v_k) / dt.

    Args:
        limits: [nv] per-joint limits (rad/s², > 0; +inf: no bound on that joint), or one number for every joint.
        fraction: the part of ``limits`` the plan may use, in (0, 1].
        hard: hard rows (True) or soft rows with the penalty weight/2 r^2 + rho1 r on a violation r.
        weight: the soft rows' quadratic weight w (> 0, per (rad/s²)²).
        name: the rows' name in messages.

    Raises:
        LimitError: a limit <= 0 or NaN, naming the joint.  ShapeError: limits not a number or a vector.
        ParameterError: fraction outside (0, 1], weight <= 0 or not finite.
    """

    limits: object
    fraction: float = 1.0
    hard: bool = True
    weight: float = 1e6
    name: str = "acceleration"

    def __post_init__(self):
        try:
            lim = np.array(self.limits, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"AccelerationBounds limits: expected a number or a vector (rad/s²), "
                             f"got {self.limits!r}") from exc
        if lim.ndim > 1 or lim.size == 0:
            raise ShapeError(f"AccelerationBounds limits: expected a number or a vector (rad/s²), got shape {lim.shape}")
        bad = np.isnan(lim) | (lim <= 0)
        if bad.any():
            i = int(np.argmax(bad.reshape(-1)))
            where = "" if lim.ndim == 0 else f"[{i}]"
            raise LimitError(f"AccelerationBounds limits{where}: expected > 0 (rad/s²), got {float(lim.flat[i])!r}")
        lim.setflags(write=False)
        object.__setattr__(self, "limits", lim)
        try:
            fraction = float(self.fraction)
        except (TypeError, ValueError):
            raise ParameterError(f"AccelerationBounds fraction: expected a number in (0, 1], got {self.fraction!r}")
        if not 0.0 < fraction <= 1.0:
            raise ParameterError(f"AccelerationBounds fraction: expected a number in (0, 1], got {self.fraction!r}")
        object.__setattr__(self, "fraction", fraction)
        try:
            weight = float(self.weight)
        except (TypeError, ValueError):
            weight = float("nan")
        if not (math.isfinite(weight) and weight > 0):
            raise ParameterError(f"AccelerationBounds weight: expected a finite number > 0, got {self.weight!r}")
        object.__setattr__(self, "weight", weight)
        object.__setattr__(self, "hard", bool(self.hard))
        if not isinstance(self.name, str) or not self.name:
            raise ParameterError(f"AccelerationBounds name: expected a non-empty string, got {self.name!r}")

    def bound(self, nv: int) -> np.ndarray:
        """[nv] the bound fraction limit_i of each joint (rad/s²).

        Raises:
            ShapeError: a vector of limits of another length than nv.
        """
        lim = self.limits
        if lim.ndim == 1 and lim.shape != (nv,):
            raise ShapeError(f"AccelerationBounds limits: expected ({nv},) (one per joint velocity), got {lim.shape}")
        return np.broadcast_to(self.fraction * lim, (nv,)).copy()


@dataclass(frozen=True, eq=False)
class AccelerationRows:
    """``AccelerationBounds`` resolved on a problem: the rows lo_k <= D (dx_{k+1} - dx_k) <= hi_k.

    Attributes:
        spec: the ``AccelerationBounds``.
        nq, nv: the state x = [q (nq), v (nv)].  dt: the step (s).
        a_max: [nv] the bounds (rad/s²; inf: none).
        D: [nv, nx] the velocity part of a state over dt (a_k = D (x_{k+1} - x_k)).
        hard: the rows are hard.  weight: the soft rows' quadratic weight.
    """

    spec: AccelerationBounds
    nq: int
    nv: int
    dt: float
    a_max: np.ndarray
    D: np.ndarray
    hard: bool
    weight: float

    def bounds(self, xbar) -> tuple[np.ndarray, np.ndarray]:
        """(lo [N, nv], hi [N, nv]) the rows' bounds on (dv_{k+1} - dv_k) / dt about xbar [N+1, nx]."""
        abar = accelerations(xbar, self.dt, self.nq)
        return -self.a_max - abar, self.a_max - abar

    def report(self, xs, *, rtol: float = 1e-6) -> tuple[int, float]:
        """(rows at or beyond a bound, the worst |a_k,i| - a_max_i (rad/s²)) along states xs [N+1, nx]."""
        a = np.abs(accelerations(xs, self.dt, self.nq))
        with np.errstate(invalid="ignore"):
            active = a >= self.a_max - rtol * (1.0 + self.a_max)
        return int(np.count_nonzero(active)), float((a - self.a_max).max())


def acceleration_rows(spec: AccelerationBounds, *, nx: int, nv: int, dt: float) -> AccelerationRows:
    """Resolve ``spec`` on states of nx = nq + nv entries (velocities last) and the step dt (s).

    Raises:
        ShapeError: limits of another length than nv.  TypeError: spec not an ``AccelerationBounds``.
    """
    if not isinstance(spec, AccelerationBounds):
        raise TypeError(f"acceleration: expected an AccelerationBounds, got {spec!r}")
    nq = nx - nv
    D = np.zeros((nv, nx))
    D[:, nq:] = np.eye(nv) / dt
    return AccelerationRows(spec=spec, nq=nq, nv=nv, dt=float(dt), a_max=spec.bound(nv), D=D, hard=spec.hard,
                            weight=spec.weight)


def accelerations(xs, dt: float, nq: int) -> np.ndarray:
    """[N, nv] a_k = (v_{k+1} - v_k) / dt of the states xs [N+1, nq + nv] (rad/s²)."""
    v = np.asarray(xs, dtype=float)[:, nq:]
    return (v[1:] - v[:-1]) / dt


def acceleration_violation(xs, dt: float, nq: int, a_max) -> float:
    """max_k,i |a_k,i| - a_max_i along xs [N+1, nx] (rad/s²; <= 0: the bounds hold)."""
    return float((np.abs(accelerations(xs, dt, nq)) - np.asarray(a_max, dtype=float)).max())
