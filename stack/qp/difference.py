"""Difference rows of the dense QP (the mixin of ``stack.qp.daqp_qp.DenseQP``), and its row names.

A ``DifferenceRows`` block holds the rows

    lo_k <= D (dx_{k+1} - dx_k) <= hi_k,   k = 0..N-1,  dx_0 = x0 (the measured state: a constant)

that couple consecutive knots (the joint accelerations of ``stack.acceleration``:
D the velocities over dt).  Through the condensed map dx_{1..N} = Scl v + xf_{1..N}
they are rows D (Scl_{k+1} - Scl_k) v (Scl_0 = 0) within
[lo_k, hi_k] - D (xf_{k+1} - xf_k), which change only with the factor (the
matrix) and with each step's free response (the bounds): DenseQP keeps them
with the fixed rows, after the torque and state-bound rows, never screened.
Soft rows are DAQP soft rows: a violation r costs w r^2 / 2 + rho1 r.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.checks import expect_array

__all__ = ["DifferenceRows", "DifferenceRowsPart"]


@dataclass(frozen=True, eq=False)
class DifferenceRows:
    """A block of rows lo_k <= D (dx_{k+1} - dx_k) <= hi_k, k = 0..N-1 (module docstring).

    Attributes:
        name: the block's name (row names in messages).
        D: [m, nx] the rows' coefficients.
        soft: soft rows (DAQP soft constraints) rather than hard.
        weight: the soft rows' quadratic weight w (> 0).
    """

    name: str
    D: np.ndarray
    soft: bool = False
    weight: float = 1.0


class DifferenceRowsPart:
    """The difference-row half of ``DenseQP`` (its attributes are DenseQP's)."""

    def _diff_init(self, block) -> None:
        """Sizes and default bounds of ``block`` (a ``DifferenceRows`` or None)."""
        N, nx = self.N, self.nx
        self.diff_rows = block
        if block is not None and not isinstance(block, DifferenceRows):
            raise ValueError(f"diff_rows: expected a DifferenceRows block, got {block!r}")
        if block is not None and block.soft and not block.weight > 0:
            raise ValueError(f"diff_rows {block.name!r}: weight of soft rows: expected > 0, got {block.weight!r}")
        self._D = np.zeros((0, nx)) if block is None else expect_array(block.D, (np.shape(block.D)[0], nx), "D")
        self.n_diff = len(self._D)  # rows per step
        self.n_d_rows = N * self.n_diff
        self._diff_soft = block is not None and bool(block.soft)
        self._d_lo, self._d_hi = np.full((N, self.n_diff), -np.inf), np.full((N, self.n_diff), np.inf)

    def _diff_matrix(self, Scl) -> np.ndarray:
        """[N m, N nu] the rows D (Scl_{k+1} - Scl_k) v, Scl_0 = 0 (Scl [N nx, N nu] of knots 1..N)."""
        S = np.matmul(self._D, Scl.reshape(self.N, self.nx, -1))  # [N, m, n]
        S[1:] -= S[:-1].copy()
        return S.reshape(self.n_d_rows, -1)

    def _diff_bounds(self, xf, diff, infinity):
        """(lower, upper [N m] of the rows in v, why not or None) for the bounds ``diff`` = (lo, hi [N, m])
        of this step (None: the last given) and the free response xf [N+1, nx] (xf_0 = x0)."""
        if diff is not None:
            self._d_lo = expect_array(diff[0], (self.N, self.n_diff), "diff lower")
            self._d_hi = expect_array(diff[1], (self.N, self.n_diff), "diff upper")
        Dxf = xf @ self._D.T
        shift = Dxf[1:] - Dxf[:-1]
        lo, up = (self._d_lo - shift).ravel(), (self._d_hi - shift).ravel()
        with np.errstate(invalid="ignore"):
            bad = np.isnan(lo) | np.isnan(up) | (lo > up) | (lo >= infinity) | (up <= -infinity)
        if bad.any():
            r = int(np.argmax(bad))
            return lo, up, (f"{self.diff_rows.name} bounds [{float(lo[r]):.6g}, {float(up[r]):.6g}] cannot be met "
                            f"({self._row_name(self.n_u_rows + self.n_x_rows + r)})")
        return np.clip(lo, -infinity, infinity), np.clip(up, -infinity, infinity), None

    def _diff_solution(self, dx):
        """(values [N, m] D (dx_{k+1} - dx_k), violations [N, m] of their bounds, the soft rows' penalty)
        at the solution dx [N+1, nx]; (None, None, 0) without difference rows."""
        if not self.n_diff:
            return None, None, 0.0
        values = np.diff(dx, axis=0) @ self._D.T
        viol = np.maximum(np.maximum(values - self._d_hi, self._d_lo - values), 0.0)
        penalty = 0.0
        if self._diff_soft:
            penalty = float(np.sum(0.5 * self.diff_rows.weight * viol**2 + self.rho1 * viol))
        return values, viol, penalty

    def _row_name(self, i: int) -> str:
        """What constraint row i is, for messages."""
        if i >= self.n_fixed_rows:
            r = i - self.n_fixed_rows
            for b in self.knot_rows:
                if r < self.N * b.m:
                    k, j = divmod(r, b.m)
                    return f"row {i}: {b.name} row {j} of knot {k + 1}"
                r -= self.N * b.m
        if i < self.n_u_rows:
            k, j = divmod(int(self._u_sel[i]), self.nu)
            return f"row {i}: torque bound of step {k}, joint {j}"
        if i >= self.n_u_rows + self.n_x_rows:
            k, j = divmod(i - self.n_u_rows - self.n_x_rows, self.n_diff)
            return f"row {i}: {self.diff_rows.name} row {j} of step {k}"
        k, j = divmod(int(self._x_sel[i - self.n_u_rows]), self.nx)
        return f"row {i}: state bound of knot {k + 1}, state {j}"
