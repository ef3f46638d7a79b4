"""The checks and the algebraic Riccati solve of an infinite-horizon LQR design
(``stack.lqr``'s ``lqr`` and ``dlqr``).

A stabilising solution S of the algebraic Riccati equation exists iff (A, B) is
stabilisable and no mode of A on the stability boundary (Re(lambda) = 0, or
|lambda| = 1 in discrete time) is unobservable from Q, rank [A - lambda I; Q] = n
(e.g. Lancaster & Rodman, *Algebraic Riccati Equations*, 1995).  Stabilisability is
tested before solving (``check_stabilizable``); the boundary modes when scipy's
solver finds no solution (``riccati``), and the closed loop A - B K of the solution
it returns is checked strictly stable (``check_closed_loop``): where a boundary mode is
undetectable the solvers either fail or return a "solution" whose closed loop keeps
that mode, depending on rounding (LAPACK build, CPU), and both end in
``NotStabilizableError`` naming the mode.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from armstack.models.checks import check_weight, expect_real, expect_real_matrix
from armstack.models.errors import NotStabilizableError, ShapeError, SolverError


def check_AB(A, B):
    """(A [n, n], B [n, nu]) as real float matrices, their shapes and finiteness checked."""
    A = np.asarray(expect_real(A, "A"), dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ShapeError(f"A: expected a square matrix, got {A.shape}")
    n = A.shape[0]
    B = np.asarray(expect_real(B, "B"), dtype=float)
    if B.ndim != 2 or B.shape[0] != n:
        raise ShapeError(f"B: expected ({n}, nu), got {B.shape}")
    return expect_real_matrix(A, (n, n), "A"), expect_real_matrix(B, B.shape, "B")


def check_stabilizable(A, B, *, discrete: bool) -> None:
    """PBH test: every mode that is not asymptotically stable must be
    controllable, rank [A - lambda I, B] = n.

    Raises:
        NotStabilizableError naming the eigenvalue and its eigenvector.
    """
    n = A.shape[0]
    eigvals, eigvecs = np.linalg.eig(A)
    scale = max(1.0, np.linalg.norm(A), np.linalg.norm(B))
    for lam, vec in zip(eigvals, eigvecs.T):
        unstable = abs(lam) >= 1 - 1e-10 if discrete else lam.real >= -1e-10
        if not unstable:
            continue
        M = np.hstack((A - lam * np.eye(n), B))
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] < 1e-9 * scale:
            kind = "|lambda| >= 1" if discrete else "Re(lambda) >= 0"
            raise NotStabilizableError(
                f"(A, B) is not stabilizable: mode lambda = {lam:.6g} ({kind}) with eigenvector "
                f"{np.round(vec, 6)} is not reachable from the input"
            )


def checked_problem(A, B, Q, R, *, discrete: bool):
    """(A, B, Q, R) of an infinite-horizon LQR, checked: shapes, finiteness,
    Q PSD, R PD (symmetrised), (A, B) stabilisable."""
    A, B = check_AB(A, B)
    nx, nu = B.shape
    Q = check_weight(Q, nx, "Q", definite=False)
    R = check_weight(R, nu, "R", definite=True)
    check_stabilizable(A, B, discrete=discrete)
    return A, B, Q, R


# The closed loop A - B K a regulator returns must be strictly stable by a margin
# of CLOSED_LOOP_RTOL times the size of the matrices it is formed from,
# max(1, ||A||_2, ||B K||_2) (discrete) or max(||A||_2, ||B K||_2) (continuous):
# eigenvalues of A - B K are computed to about eps times that size (and to
# sqrt(eps) of it for a defective one), so a real part of +-1e-14 there is a
# mode on the stability boundary, not a decaying one.  Riccati solvers return
# such a "solution" when (A, Q) has an undetectable mode on the boundary
# (Drake's 12x12 undetectable CARE case, issue RobotLocomotion/drake#19191).
CLOSED_LOOP_RTOL = 1e-10


def check_closed_loop(A, B, K, *, discrete: bool) -> np.ndarray:
    """The eigenvalues [nx] of A - B K, checked strictly stable: max |lambda| <
    1 - tol (discrete) or max Re(lambda) < -tol (continuous), tol =
    ``CLOSED_LOOP_RTOL`` * max(1 (discrete only), ||A||_2, ||B K||_2).

    Raises:
        NotStabilizableError: naming the slowest closed-loop mode, the margin
            required and the likely cause (a mode of A on the stability boundary
            that Q does not weigh: (A, Q) not detectable).
    """
    BK = B @ K
    size = max(float(np.linalg.norm(A, 2)), float(np.linalg.norm(BK, 2)), 1.0 if discrete else 0.0)
    tol = CLOSED_LOOP_RTOL * size
    eig = np.linalg.eigvals(A - BK)
    if not eig.size:
        return eig
    if discrete:
        i = int(np.argmax(np.abs(eig)))
        worst, ok, need = abs(eig[i]), abs(eig[i]) < 1 - tol, f"|lambda| < 1 - {tol:.3g}"
    else:
        i = int(np.argmax(eig.real))
        worst, ok, need = eig[i].real, eig[i].real < -tol, f"Re(lambda) < -{tol:.3g}"
    if not ok:
        kind = "|lambda|" if discrete else "Re(lambda)"
        raise NotStabilizableError(
            f"the LQR closed loop A - B K is not strictly stable: mode lambda = {complex(eig[i]):.6g} has "
            f"{kind} = {worst:.6g}, expected {need} ({CLOSED_LOOP_RTOL:g} x the closed loop's scale "
            f"{size:.4g}); the Riccati solution does not stabilise (A, B) -- typically a mode of A on the "
            f"stability boundary that Q does not weigh, (A, Q) not detectable: weigh that mode in Q")
    return eig


# A mode of A counts as on the stability boundary, and as unobservable from Q, to
# BOUNDARY_RTOL times the size of the matrices (sqrt(eps): a defective eigenvalue,
# e.g. the double integrator's, is computed to about sqrt(eps) of it).  Only used to
# explain a Riccati solver's failure.
BOUNDARY_RTOL = 1.5e-8


def check_detectable(A, Q, *, discrete: bool) -> None:
    """PBH test on the stability boundary: every mode lambda of A with Re(lambda) = 0
    (discrete: |lambda| = 1), to ``BOUNDARY_RTOL``, must be observable from Q,
    rank [A - lambda I; Q] = n.

    Raises:
        NotStabilizableError naming the eigenvalue and its eigenvector.
    """
    n = A.shape[0]
    scale = max(1.0, np.linalg.norm(A), np.linalg.norm(Q))
    for lam in np.linalg.eigvals(A):
        edge = abs(abs(lam) - 1.0) if discrete else abs(lam.real)
        if edge > BOUNDARY_RTOL * scale:
            continue
        _, s, Vh = np.linalg.svd(np.vstack((A - lam * np.eye(n), Q)))
        if s[-1] < BOUNDARY_RTOL * scale:
            vec = Vh[-1].conj()  # the mode Q does not see: (A - lambda I) vec = 0, Q vec = 0
            vec = vec / vec[np.argmax(np.abs(vec))]
            vec = vec.real if np.allclose(vec.imag, 0.0) else vec
            kind = "|lambda| = 1" if discrete else "Re(lambda) = 0"
            shown = np.array2string(np.round(vec, 6) + 0.0, max_line_width=10**6, separator=", ")
            raise NotStabilizableError(
                f"mode lambda = {complex(lam):.6g} of A ({kind}: on the stability boundary) with eigenvector "
                f"{shown} is not weighed by Q, (A, Q) is not detectable: no Riccati solution stabilises "
                f"that mode; weigh it in Q")


def riccati(A, B, Q, R, *, discrete: bool) -> np.ndarray:
    """S of the discrete or continuous algebraic Riccati equation (scipy's
    ``solve_discrete_are``, ``solve_continuous_are``), the problem checked
    (``checked_problem``).

    Raises:
        NotStabilizableError: the solver finds no solution and a mode on the stability
            boundary is not detectable from Q (``check_detectable``).
        SolverError: the solver finds no solution otherwise.
    """
    solve = scipy.linalg.solve_discrete_are if discrete else scipy.linalg.solve_continuous_are
    try:
        return solve(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        failure = exc
    check_detectable(A, Q, discrete=discrete)
    kind = "discrete" if discrete else "continuous"
    raise SolverError(f"{kind} Riccati equation has no stabilising solution: {failure}") from failure
