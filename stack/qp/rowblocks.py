"""The sparse QP's matrices: the cost P and the constraint rows as named blocks.

Every entry of the (A_k, B_k) blocks is structural (built from ones), so that
the pattern stays fixed whatever values the Jacobians take; their values are
written in place through CSC positions (``stack.qp.sparse``).

    initial_state (nx), dynamics (N nx):  I dx_0 = x - xbar_0;  A_k dx_k + B_k du_k - dx_{k+1} = -c_k
    torque (N nu):                        du_k within the torque bounds
    with limits:   state_lower: dx_k + s_k >= .. (N nx), state_upper: dx_k - s_k <= .. (N nx),
                   slack: s >= 0 (N nx);  (hard limits: one block state of N nx rows on dx_k)
    constraints (N m): G_k dx_k (- t_k on the soft rows) <= h_k, knot-major;
    constraint_slack (N m_soft): t >= 0
    with acceleration bounds (``stack.acceleration``): acceleration (N nv): D (dx_{k+1} - dx_k) within
                   [lo_k, hi_k], k = 0..N-1, hard -- or, soft, acceleration_lower (.. + r_k >= lo_k),
                   acceleration_upper (.. - r_k <= hi_k) and acceleration_slack (r >= 0)

With a task-space objective the state blocks of the cost matrix are structural ones
on ``task_pattern`` at every knot (time-varying Q_k, written in place each step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["RowBlock", "osqp_constraint_blocks", "task_pattern"]


@dataclass(frozen=True)
class RowBlock:
    """One block of constraint rows of the OSQP QP: rows start .. start + size - 1."""

    name: str
    start: int
    size: int


def task_pattern(pb) -> np.ndarray:
    """[nx, nx] bool: the entries of a knot's state weight in the cost matrix of a problem with a
    task (those of Q or P, and the whole q block, where the Gauss-Newton terms J' W J go)."""
    mask = (pb.Q != 0) | (pb.P != 0)
    mask[: pb.task.nq, : pb.task.nq] = True
    return mask


def osqp_constraint_blocks(pb):
    """(P [nz, nz] upper-triangular CSC, A [n_con, nz] CSC with sorted indices (structural ones),
    the ``RowBlock`` list) of the sparse QP of the ``HorizonProblem`` ``pb``."""
    N, nx, nu, lay = pb.N, pb.nx, pb.nu, pb.layout
    nX, nU, nS, nT, nz = lay.nX, lay.nU, lay.nS, lay.nT, lay.nz
    acc = pb.acceleration
    if pb.task is None:
        blocks = [sp.kron(sp.eye(N), pb.Q), pb.P, sp.kron(sp.eye(N), pb.R)]
    else:  # structural ones on the pattern of every knot's Q_k (the values are written in place each step)
        blocks = [sp.kron(sp.eye(N + 1), sp.csr_matrix(task_pattern(pb).astype(float))), sp.kron(sp.eye(N), pb.R)]
    if nS:
        blocks.append(pb.rho * sp.eye(nS))
    if nT:
        blocks.append(sp.diags(np.tile(pb.constraints.weights[lay.c_soft_idx], N)))
    if lay.nA:
        blocks.append(acc.weight * sp.eye(lay.nA))
    Pmat = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
    Ax = (sp.kron(sp.diags(np.r_[1.0, -np.ones(N)]), sp.eye(nx))
          + sp.kron(sp.eye(N + 1, k=-1), np.ones((nx, nx))))
    Bu = sp.kron(sp.vstack([sp.csr_matrix((1, N)), sp.eye(N)]), np.ones((nx, nu)))
    eq = sp.hstack([Ax, Bu, sp.csr_matrix((nX, nS))], format="csr")
    blocks = [("initial_state", eq[:nx]), ("dynamics", eq[nx:]),
              ("torque", sp.hstack([sp.csr_matrix((nU, nX)), sp.eye(nU), sp.csr_matrix((nU, nS))]))]
    if pb.has_limits:
        Xk = sp.hstack([sp.csr_matrix((N * nx, nx)), sp.eye(N * nx), sp.csr_matrix((N * nx, nU))])
        if nS:
            S = sp.eye(nS)
            blocks += [("state_lower", sp.hstack([Xk, S])), ("state_upper", sp.hstack([Xk, -S])),
                       ("slack", sp.hstack([sp.csr_matrix((nS, nX + nU)), S]))]
        else:
            blocks.append(("state", Xk))
    if lay.n_c:
        # G's structural entries are cs.pattern's (ones here; the values written in place each step).
        m, ms, pattern = lay.n_c, len(lay.c_soft_idx), pb.constraints.pattern
        Gx = sp.hstack([sp.csr_matrix((N * m, nx)), sp.kron(sp.eye(N), sp.csr_matrix(pattern.astype(float))),
                        sp.csr_matrix((N * m, nU + nS))])
        if ms:
            sel = sp.csr_matrix((np.ones(ms), (lay.c_soft_idx, np.arange(ms))), shape=(m, ms))
            Gx = sp.hstack([Gx, -sp.kron(sp.eye(N), sel)])
            blocks += [("constraints", Gx),
                       ("constraint_slack", sp.hstack([sp.csr_matrix((nT, nz - nT)), sp.eye(nT)]))]
        else:
            blocks.append(("constraints", Gx))
    if acc is not None:
        # D (dx_{k+1} - dx_k) for k = 0..N-1 (velocity rows over dt; constant values)
        Dx = sp.hstack([sp.kron(sp.eye(N, N + 1, k=1) - sp.eye(N, N + 1), sp.csr_matrix(acc.D)),
                        sp.csr_matrix((N * acc.nv, nU + nS + nT))])
        if lay.nA:
            R = sp.eye(lay.nA)
            blocks += [("acceleration_lower", sp.hstack([Dx, R])), ("acceleration_upper", sp.hstack([Dx, -R])),
                       ("acceleration_slack", sp.hstack([sp.csr_matrix((lay.nA, nz - lay.nA)), R]))]
        else:
            blocks.append(("acceleration", Dx))
    blocks = [(name, rows if rows.shape[1] == nz else sp.hstack([rows, sp.csr_matrix((rows.shape[0],
                                                                                       nz - rows.shape[1]))]))
              for name, rows in blocks]
    row_blocks, start = [], 0
    for name, rows in blocks:
        row_blocks.append(RowBlock(name, start, rows.shape[0]))
        start += rows.shape[0]
    Amat = sp.vstack([rows for _, rows in blocks], format="csc")
    Amat.sort_indices()
    return Pmat, Amat, row_blocks
