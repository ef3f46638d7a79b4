"""A ``stack.costs.CostSum`` as arrays for the compiled evaluation over all knots.

``split_sum`` sorts a sum's terms into

- the four base types (``StateCost``, ``ControlCost``, ``ControlGravityCost``,
  ``FrameTranslationCost`` with one target), packed as ``CostSum.packed``
  packs them (``stack._ilqr_kernels.cost_sum``/``cost_derivatives``);
- the receding-horizon terms of ``stack._cost_kernels`` (``TrackingCost`` on
  the state or the control, ``FrameTranslationCost`` with a target per knot,
  and one ``ConstraintPenalty``, its augmented-Lagrangian multipliers included),
  packed as ``ExtraCost``; the penalty's constraint rows are knot quantities
  the caller fills (``ConstraintPenalty.rows_along``);
- the rest (e.g. ``FrameRotationCost``, whose rotations a rollout does not
  track), evaluated by the terms themselves.

The three parts add up to the sum's value and derivatives.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from armstack.stack.costs import (ConstraintPenalty, ControlCost, ControlGravityCost, CostSum, FrameTranslationCost,
                                  PackedCost, StateCost, TrackingCost)

__all__ = ["ExtraCost", "SplitSum", "split_sum"]


class ExtraCost(NamedTuple):
    """The receding-horizon terms of a sum as the arrays of ``stack._cost_kernels``
    (n: the sum's knots): scale; xW [Tx, nx, nx], xref [Tx, n, nx]; uW [Tu, nu, nu],
    uref [Tu, n, nu]; frame [Tf] (row in the trajectory's frames), ftarget [Tf, n, 3],
    fw [Tf, 3]; mu [m] penalties, lam [n, m] multipliers (m = 0: no constraint term)."""

    scale: float
    xW: np.ndarray
    xref: np.ndarray
    uW: np.ndarray
    uref: np.ndarray
    frame: np.ndarray
    ftarget: np.ndarray
    fw: np.ndarray
    mu: np.ndarray
    lam: np.ndarray


class SplitSum(NamedTuple):
    """``split_sum``'s parts: base (``PackedCost``), extra (``ExtraCost``), penalty
    (the ``ConstraintPenalty`` in extra, or None) and rest (a ``CostSum`` of the
    other terms, same scale)."""

    base: PackedCost
    extra: ExtraCost
    penalty: ConstraintPenalty | None
    rest: CostSum


def split_sum(costs: CostSum, nx: int, nu: int, frames: tuple, n: int) -> SplitSum:
    """The parts of ``costs`` (module docstring), evaluated at n knots, the frames
    numbered as in ``frames`` (a trajectory's)."""
    base, rest, xt, ut, ft = [], [], [], [], []
    penalty = None
    for t in costs.terms:
        kind = type(t)
        if kind in (StateCost, ControlCost, ControlGravityCost) or (kind is FrameTranslationCost
                                                                     and t.target.ndim == 1):
            base.append(t)
        elif kind is TrackingCost and len(t.refs) == n:
            (xt if t.on == "state" else ut).append(t)
        elif kind is FrameTranslationCost and t.frame in frames and len(t.target) == n:
            ft.append(t)
        elif kind is ConstraintPenalty and penalty is None and (t.lambdas is None or len(t.lambdas) == n) \
                and t.constraints.m and np.all(t.weight * t.a > 0):
            penalty = t
        else:
            rest.append(t)

    def stack(arrays, shape):
        return np.ascontiguousarray(np.array(arrays, dtype=float).reshape((len(arrays),) + shape))

    m = penalty.constraints.m if penalty is not None else 0
    lam = np.zeros((n, m)) if penalty is None or penalty.lambdas is None else penalty.lambdas
    extra = ExtraCost(
        float(costs.scale),
        stack([t.weight * t.W for t in xt], (nx, nx)), stack([t.refs for t in xt], (n, nx)),
        stack([t.weight * t.W for t in ut], (nu, nu)), stack([t.refs for t in ut], (n, nu)),
        np.array([frames.index(t.frame) for t in ft], dtype=np.int64),
        stack([t.target for t in ft], (n, 3)), stack([t.weight * t.a for t in ft], (3,)),
        np.ascontiguousarray(penalty.weight * penalty.a if penalty is not None else np.zeros(0), dtype=float),
        np.ascontiguousarray(lam, dtype=float))
    return SplitSum(CostSum(base, costs.scale).packed(nx, nu, frames), extra, penalty, CostSum(rest, costs.scale))
