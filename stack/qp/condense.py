"""Condensing the horizon QP: the states eliminated, x_{1..N} = Su U + xf.

The QP of one MPC step (``stack.horizon``) in deviations dx = x - xbar, du = u - ubar:

    minimise    1/2 sum_{k<N} (dx_k - rx_k)' Q (dx_k - rx_k) + 1/2 sum_{k<N} (du_k - ru_k)' R (du_k - ru_k)
                + 1/2 (dx_N - rx_N)' P (dx_N - rx_N) + sum_{k=1..N} (rho/2 |s_k|^2 + rho1 sum_i s_k,i)
    subject to  dx_0 = x0,   dx_{k+1} = A_k dx_k + B_k du_k + c_k
                du_lo_k <= du_k <= du_hi_k                                  (hard torque bounds)
                dx_lo_k - s_k <= dx_k <= dx_hi_k + s_k,  s_k >= 0,  k = 1..N    (soft state bounds)

With U = [du_0 .. du_{N-1}] [N nu] the states are affine in U,

    X = [dx_1 .. dx_N] = Su U + xf,     xf_0 = x0,  xf_{k+1} = A_k xf_k + c_k   (free response)
    Su block (k, j) = A_{k-1} ... A_{j+1} B_j  for j < k, 0 otherwise           [N nx, N nu]

and the QP in U alone is minimise 1/2 U'HU + g'U with H = Su' Qb Su + Rb,
g = Su' Qb (xf - rX) - Rb rU, Qb = blkdiag(Q .. Q, P), Rb = blkdiag(R .. R).
``condense`` forms Su, H, g and xf (compiled, ``stack._condensed_kernels``),
for reference and for other solvers; the DAQP path (``stack.qp.daqp_qp``)
never forms H.  The derivation and measurements: docs/mpc.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.checks import expect_array, expect_dynamics_stacks
from armstack.stack import _condensed_kernels as kernels

__all__ = ["Condensed", "DenseSolution", "KnotRows", "condense"]


@dataclass(frozen=True)
class KnotRows:
    """A block of constraint rows G_k dx_k <= h_k on the states of knots 1..N.

    Attributes:
        name: the block's name (row names in messages).
        m: rows per knot.
        soft: [m] bool, the soft rows (default none).
        weights: [m] quadratic penalty weights w of the soft rows (a violation
            r costs w r^2 / 2 + rho1 r; default 1 where soft).
    """

    name: str
    m: int
    soft: np.ndarray | None = None
    weights: np.ndarray | None = None


@dataclass(frozen=True)
class Condensed:
    """The condensed QP of a horizon: minimise 1/2 U'HU + g'U (+ constant).

    Attributes:
        Su: [N nx, N nu] map from U = [du_0 .. du_{N-1}] to X = [dx_1 .. dx_N] - xf_{1..N}.
        H: [N nu, N nu] Hessian Su' blkdiag(Q .. Q, P) Su + blkdiag(R .. R), symmetric.
        g: [N nu] linear term Su' blkdiag(Q .. Q, P) (xf_{1..N} - rX) - blkdiag(R .. R) rU.
        xf: [N+1, nx] free response (U = 0) from x0 with the affine terms c_k.
    """

    Su: np.ndarray
    H: np.ndarray
    g: np.ndarray
    xf: np.ndarray


def condense(As, Bs, Q, R, P, *, x0=None, cs=None, rx=None, ru=None) -> Condensed:
    """Eliminate the states of a horizon (the recursions of the module docstring, compiled).

    Args:
        As: [N, nx, nx], Bs: [N, nx, nu]: dx_{k+1} = A_k dx_k + B_k du_k + c_k.
        Q: [nx, nx], R: [nu, nu], P: [nx, nx]: stage and terminal weights.
        x0: [nx] initial state (default 0).  cs: [N, nx] affine terms (default 0).
        rx: [N+1, nx], ru: [N, nu] references (default 0).

    Returns:
        ``Condensed`` (Su, H, g, xf).
    """
    As, Bs = expect_dynamics_stacks(As, Bs, None)
    N, nx, nu = Bs.shape
    Q, R, P = (np.ascontiguousarray(expect_array(M, (nx, nx) if n != "R" else (nu, nu), n))
               for M, n in ((Q, "Q"), (R, "R"), (P, "P")))
    x0 = np.zeros(nx) if x0 is None else np.ascontiguousarray(expect_array(x0, (nx,), "x0"))
    cs = np.zeros((N, nx)) if cs is None else np.ascontiguousarray(expect_array(cs, (N, nx), "cs"))
    rx = np.zeros((N + 1, nx)) if rx is None else np.ascontiguousarray(expect_array(rx, (N + 1, nx), "rx"))
    ru = np.zeros((N, nu)) if ru is None else np.ascontiguousarray(expect_array(ru, (N, nu), "ru"))
    Su, H = kernels.condense(As, Bs, Q, R, P)
    xf, g = kernels.linear_term(As, Bs, cs, np.ascontiguousarray(Q[None]), R, P, x0, rx, ru, np.zeros((N + 1, nx)))
    return Condensed(Su=Su, H=H, g=g, xf=xf)


@dataclass(frozen=True)
class DenseSolution:
    """One solve of a ``DenseQP``.

    Attributes:
        du: [N, nu] control deviations (zeros unless ``solved``).
        dx: [N+1, nx] predicted state deviations, dx_0 = x0 (zeros unless ``solved``).
        slack: [N, nx] bound violation of the soft state bounds at knots 1..N
            (row k is knot k+1; 0 where unbounded, hard, or not violated).
        status: "solved", DAQP's failure in OSQP's words ("primal infeasible",
            "maximum iterations reached", ...), or "update rejected: <why>".
        solved: status is "solved" and the solution is finite.
        iterations: DAQP iterations (working-set changes), 0 if not run.
        solve_time_s: wall time of DAQP's calls (its data update and solve;
            every round of a screened solve), s.
        condense_time_s: wall time of forming this step's QP from its data
            (the Riccati factorisation for new A_k, B_k; free response, linear
            term and bounds always; the working rows of each screening round), s.
        objective: the QP objective in ``stack.mpc``'s scaling (nan unless solved).
        u_active: [N, nu] int8, -1 / +1 where du_k is at its lower / upper bound.
        x_active: [N, nx] int8, the same for dx_{k+1} and the state bounds.
        lam: [m] DAQP's multipliers of the constraint rows (torque rows, then
            state rows): negative where a lower bound, positive where an
            upper bound is active; ``DenseQP.warm_start`` takes them back.
        exitflag: DAQP's exit flag (0 if DAQP was not run).
        knot_values: [N, m] G_k dx_k - h_k of the knot rows of every block
            (blocks side by side; <= 0 where a row holds; empty without knot rows).
        knot_slack: [N, m] their violations max(0, G_k dx_k - h_k) on the soft rows, 0 elsewhere.
        qp_knot_rows: knot rows DAQP was given (all of them without screening).
        solves: DAQP solves of the step (1, plus one for each round of
            screened rows that had to join; 0 if DAQP was not run).
        diff_values: [N, m] D (dx_{k+1} - dx_k) of the difference rows (None without).
        diff_slack: [N, m] their violations of their bounds (None without).
    """

    du: np.ndarray
    dx: np.ndarray
    slack: np.ndarray
    status: str
    solved: bool
    iterations: int
    solve_time_s: float
    condense_time_s: float
    objective: float
    u_active: np.ndarray
    x_active: np.ndarray
    lam: np.ndarray
    exitflag: int
    knot_values: np.ndarray | None = None
    knot_slack: np.ndarray | None = None
    qp_knot_rows: int = 0
    solves: int = 1
    diff_values: np.ndarray | None = None
    diff_slack: np.ndarray | None = None
