"""Row screening of the dense QP's knot rows (the mixin of ``stack.qp.daqp_qp.DenseQP``).

Most knot rows are far from their bounds; DAQP holds only the working rows:
those within ``screen`` of their bound at the step's guess of the plan (the
state-space distance |g| / |G_k row|, linearised) and those active in the warm
start, in a fixed number of slots (empty slots are zero rows with infinite
bounds), grown when a step needs more.  The others are checked at the
solution; any that fails joins the working rows and the QP is solved again.
The QP is convex, so screening changes the time, never the answer.
"""

from __future__ import annotations

import numpy as np

from armstack.stack import _condensed_kernels as kernels

__all__ = ["ACTIVE", "DAQP_INFINITY", "LOWER", "SCREEN_SHRINK_STEPS", "SCREEN_SLOTS", "SOFT", "RowScreening"]

# DAQP constraint sense bits (docs: "Constraint classification").
ACTIVE, LOWER, SOFT = 1, 2, 8
# DAQP's infinity (DAQP_INF in its constants.h): bounds beyond it are clipped to it.
DAQP_INFINITY = 1e30
# Row screening: DAQP's slots for the working knot rows at first, and the steps in a row with
# the slots at most a quarter full after which they shrink (module docstring).
SCREEN_SLOTS = 8
SCREEN_SHRINK_STEPS = 20


class RowScreening:
    """The screening half of ``DenseQP`` (its attributes are DenseQP's)."""

    def _slot_rho(self, W) -> np.ndarray:
        """DAQP's soft weights rho of its rows: the full layout's, or (screening) the
        fixed rows' and the working rows' W in their slots."""
        if not self._screening:
            return self._rho_s
        nf = self.n_fixed_rows
        rho = np.full(self._n_qp, 1.0 / self.rho)
        rho[:nf] = self._rho_s[:nf]
        rho[nf : nf + len(W)] = self._rho_s[nf + self._knot_pos[W]]
        return rho

    def _slot_sense(self, W, lam_full) -> np.ndarray:
        """DAQP's sense of its rows with the working rows W in their slots, the
        rows with a nonzero multiplier in ``lam_full`` (full layout) marked active."""
        return kernels.slot_sense(self._full_sense, self._knot_pos, W,
                                   self._no_lam if lam_full is None else lam_full, lam_full is not None,
                                   self.n_fixed_rows, self._n_qp, ACTIVE, LOWER)

    def _working_rows(self, knot_G, knot_h, guess, lam_full) -> np.ndarray:
        """The knot rows within ``screen`` of their bound at the guess (predicted
        dx_1..N), and those active in ``lam_full``: flat indices, ascending."""
        if lam_full is None:
            warm = self._no_warm
        else:
            warm = (lam_full[self.n_fixed_rows:] != 0)[self._knot_pos]
        return kernels.working_rows(knot_G, knot_h, self._zeros_c if guess is None else np.ascontiguousarray(guess),
                                    self.screen, warm)

    def _load_slots(self, W, knot_G, k_up, M_fixed, up, lo, lam_full, new_rows):
        """DAQP's rows with the working rows W in the slots (the slots grown when
        W does not fit, shrunk after ``SCREEN_SHRINK_STEPS`` steps in a row in
        which it filled at most a quarter of them): with
        ``new_rows`` (or new slots) the row matrix written to the next buffer
        (``_M``); the (upper bounds, lower bounds, sense) of every row, and
        whether the row matrix is new."""
        nf, n = self.n_fixed_rows, self.n_vars
        self._sparse_steps = self._sparse_steps + 1 if len(W) <= self._cap // 4 else 0
        if len(W) > self._cap or (self._cap > self._cap0 and self._sparse_steps >= SCREEN_SHRINK_STEPS):
            # twice the rows either way (a new DAQP model at the solve)
            self._cap = min(self.n_k_rows, max(self._cap0, 2 * len(W)))
            self._sparse_steps = 0
            self._n_qp = nf + self._cap
            self._M_bufs = [np.zeros((self._n_qp, n)), np.zeros((self._n_qp, n))]
            self._M_next, new_rows = 0, True
        if new_rows:
            buf = self._M_bufs[self._M_next]
            if nf:
                buf[:nf] = M_fixed
            self._M, self._M_next = buf, 1 - self._M_next
        up, lo, sense = kernels.fill_slots(knot_G, W, self._Scl, self._M, nf, new_rows, k_up, up, lo, DAQP_INFINITY,
                                            self._full_sense, self._knot_pos,
                                            self._no_lam if lam_full is None else lam_full, lam_full is not None,
                                            ACTIVE, LOWER)
        return up, lo, sense, new_rows

