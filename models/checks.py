"""Argument checks used at the public boundary of every layer.

One helper per kind of mistake, each raising a typed exception (``armstack.errors``)
whose message names the argument, the expected value and the value received:
shapes and dtypes (``expect_shape``, ``expect_vector``, ``expect_numbers``,
``expect_matrix``, ``expect_real``, ``expect_real_matrix``), finiteness,
numbers and integers (``expect_positive``, ``expect_number``,
``expect_positive_int``, ``expect_int``), options from a list, bound pairs (``expect_bounds``), gains
(``gain_vector``) and cost weights (``check_weight``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from armstack.models.errors import (DTypeError, LimitError, NonFiniteError, ParameterError, ShapeError, UnknownNameError,
                                    WeightError)


def expect_shape(a, shape: tuple[int, ...], name: str) -> np.ndarray:
    """Return ``a`` as a float array of exactly ``shape``.

    Raises:
        ShapeError: "NAME: expected (4, 4), got (4, 3)".
    """
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}: expected a numeric array of shape {shape}, got {a!r}") from exc
    if arr.shape != tuple(shape):
        raise ShapeError(f"{name}: expected {tuple(shape)}, got {arr.shape}")
    return arr


def expect_finite(arr: np.ndarray, name: str) -> np.ndarray:
    """Raise ``NonFiniteError`` naming the first bad entry unless ``arr`` is finite."""
    # Fast path: one sum is finite iff every entry is (overflow aside, which falls
    # through to the exact check below).  A few numbers (a state, a torque: per knot
    # and per sample) are summed as Python floats, quicker than numpy's reduction.
    if arr.__class__ is np.ndarray and arr.ndim == 1 and arr.size <= 64:
        total = sum(arr.tolist())
    else:
        total = float(np.add.reduce(arr, axis=None))
    if math.isfinite(total):
        return arr
    bad = ~np.isfinite(arr)
    if not bad.any():
        return arr
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    where = idx[0] if len(idx) == 1 else idx
    raise NonFiniteError(f"{name}: expected finite values, got {float(arr[idx])!r} at index {where}")


def expect_vector(a, n: int, name: str) -> np.ndarray:
    """Return ``a`` as a finite float vector of length ``n``."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == (n,):
        arr = a
    else:
        arr = expect_shape(a, (n,), name)
    return expect_finite(arr, name)


def expect_matrix(a, shape: tuple[int, int], name: str) -> np.ndarray:
    """Return ``a`` as a finite float matrix of ``shape``."""
    return expect_finite(expect_shape(a, shape, name), name)


def expect_positive(x, name: str, *, allow_zero: bool = False) -> float:
    """Return ``x`` as a finite float > 0 (or >= 0)."""
    try:
        val = float(x)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a positive number, got {x!r}") from exc
    ok = math.isfinite(val) and (val >= 0 if allow_zero else val > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: expected a finite number {bound}, got {x!r}")
    return val


def expect_positive_int(x, name: str) -> int:
    """Return ``x`` as an int >= 1."""
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 1:
        raise ValueError(f"{name}: expected an integer >= 1, got {x!r}")
    return int(x)


def expect_numbers(a, n: int, name: str, *, unit: str = "", finite: bool = True) -> np.ndarray:
    """Return ``a`` as a float vector of ``n`` numbers (finite unless ``finite=False``).

    ``unit`` (e.g. ``" (m)"``) goes into the message for input that is not numeric.

    Raises:
        ShapeError: "NAME: expected 3 numbers (m), got 'x'" or "NAME: expected (3,), got (2,)".
        NonFiniteError: "NAME: expected finite values, got [0.0, nan, 0.0]".
    """
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}: expected {n} numbers{unit}, got {a!r}") from exc
    if arr.shape != (n,):
        raise ShapeError(f"{name}: expected ({n},), got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name}: expected finite values, got {arr.tolist()!r}")
    return arr


def expect_number(x, name: str, *, positive: bool = False, nonneg: bool = False, unit: str = "") -> float:
    """Return ``x`` as a finite float (> 0 with ``positive``, >= 0 with ``nonneg``).

    Booleans and strings are refused although ``float()`` takes them.  ``unit``
    (e.g. ``" (m)"``) follows the expectation in the message.

    Raises:
        ParameterError: "NAME: expected a finite number (m), got nan",
        "NAME: expected a number > 0, got -1".
    """
    try:
        val = float(x) if not isinstance(x, (bool, str, bytes)) else None
    except (TypeError, ValueError):
        val = None
    if val is None or not math.isfinite(val):
        raise ParameterError(f"{name}: expected a finite number{unit}, got {x!r}")
    if positive and not val > 0:
        raise ParameterError(f"{name}: expected a number > 0{unit}, got {x!r}")
    if nonneg and not val >= 0:
        raise ParameterError(f"{name}: expected a number >= 0{unit}, got {x!r}")
    return val


def expect_int(x, name: str, *, minimum: int = 0) -> int:
    """Return ``x`` as an int >= ``minimum`` (a Python or numpy integer, not a bool).

    Raises:
        ParameterError: "NAME: expected an integer >= 0, got -1".
    """
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < minimum:
        raise ParameterError(f"{name}: expected an integer >= {minimum}, got {x!r}")
    return int(x)


def expect_option(value, options: Iterable[str], name: str) -> str:
    """Return ``value`` if it is one of ``options``, else list the valid ones."""
    options = tuple(options)
    if value not in options:
        valid = ", ".join(repr(o) for o in options)
        raise UnknownNameError(f"{name}: unknown value {value!r}; expected one of {valid}")
    return value


def gain_vector(value, n: int, name: str, *, allow_zero: bool = True) -> np.ndarray:
    """A scalar or [n] gain as a finite, non-negative [n] vector.

    Raises:
        ShapeError: wrong length.
        ValueError: negative or non-finite entries.
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ShapeError(f"{name}: expected a scalar or shape ({n},), got {arr.shape}")
    expect_finite(arr, name)
    bad = arr < 0 if allow_zero else arr <= 0
    if bad.any():
        i = int(np.argmax(bad))
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}[{i}]: expected {bound}, got {float(arr[i])!r}")
    return arr


def expect_real(a, name: str):
    """``a`` unchanged unless it is complex.

    Any complex dtype is refused, even with a zero imaginary part: a complex
    array is the output of complex arithmetic (``np.linalg.eig``, an FFT), and
    converting it to float would drop the imaginary part silently (numpy's
    ``ComplexWarning``).  Pass ``a.real`` to mean the real part.

    Raises:
        DTypeError: naming the array, its dtype and its largest imaginary part.
    """
    try:
        arr = np.asarray(a)
    except (TypeError, ValueError):  # ragged or non-numeric: the shape checks report it
        return a
    if np.iscomplexobj(arr):
        imag = np.abs(arr.imag)
        biggest = float(imag.max(initial=0.0))
        idx = tuple(int(i) for i in np.unravel_index(int(np.argmax(imag)), imag.shape)) if biggest > 0 else ()
        where = f" at index {idx[0] if len(idx) == 1 else idx}" if idx else ""
        raise DTypeError(f"{name}: expected real numbers, got dtype {arr.dtype} with largest imaginary part "
                         f"{biggest!r}{where}; pass {name}.real to drop it")
    return a


def expect_bounds(lower, upper, n: int, names: tuple[str, str] = ("lower", "upper")):
    """([n] lower, [n] upper) bounds with lower <= upper.

    Each entry is a number; only ``-inf`` in ``lower`` or ``+inf`` in ``upper``
    is allowed as "no bound" on that side.  NaN, ``+inf`` as a lower bound or
    ``-inf`` as an upper bound are refused.

    Raises:
        ShapeError: wrong length.  LimitError: NaN, an infinity on the wrong
        side, or lower > upper, naming the entry and its value.
    """
    lo_name, hi_name = names
    lo = expect_shape(expect_real(lower, lo_name), (n,), lo_name)
    hi = expect_shape(expect_real(upper, hi_name), (n,), hi_name)
    for arr, name, wrong, side in ((lo, lo_name, np.inf, "lower"), (hi, hi_name, -np.inf, "upper")):
        bad = np.isnan(arr) | (arr == wrong)
        if bad.any():
            i = int(np.argmax(bad))
            none = "-inf" if side == "lower" else "inf"
            raise LimitError(f"{name}[{i}]: expected a number (or {none} for no {side} bound), got {float(arr[i])!r}")
    crossed = lo > hi
    if crossed.any():
        i = int(np.argmax(crossed))
        raise LimitError(f"{lo_name}[{i}] = {float(lo[i])!r} > {hi_name}[{i}] = {float(hi[i])!r}: "
                         f"expected lower <= upper")
    return lo, hi


# A semidefinite weight may have negative eigenvalues down to -PSD_RTOL * ||M||_2:
# they are rounding, not indefiniteness, and are clipped to PSD_FLOOR * ||M||_2 (see check_weight).
PSD_RTOL = 1e-3
#: Smallest eigenvalue (relative to the norm) of a weight clipped onto the PSD cone.
PSD_FLOOR = 1e-12


def expect_real_matrix(M, shape, name) -> np.ndarray:
    """``M`` as a finite real float array of ``shape`` (``expect_real``, ``expect_shape``, ``expect_finite``)."""
    return expect_finite(expect_shape(expect_real(M, name), shape, name), name)


def check_weight(M, n: int, name: str, *, definite: bool) -> np.ndarray:
    """``M`` as a finite, symmetric, PSD (or PD) [n, n] matrix.

    A semidefinite weight (``definite=False``) may have negative eigenvalues
    down to -``PSD_RTOL``·‖M‖₂ = -1e-3·‖M‖₂.  Those are the rounding of printed
    data, not indefiniteness: three-decimal data with ‖M‖ of order 1 carry an
    error of up to 5e-4 per entry, a symmetric error matrix E of such entries
    (of random sign) has ‖E‖₂ ≈ 2·5e-4·sqrt(n/3) ≈ 1e-3 for n = 4, and by
    Weyl's inequality every eigenvalue moves by at most ‖E‖₂.  The CAREX
    benchmark 3 (Benner, Laub & Mehrmann 1995; in scipy's Riccati tests) has
    such a Q, eigenvalue -5.1e-4 at ‖Q‖₂ = 6.5.  Such an ``M`` is returned
    clipped onto the PSD cone, V max(Λ, δ) V' with δ = ``PSD_FLOOR``·‖M‖₂ =
    1e-12·‖M‖₂ (within δ of the nearest PSD matrix in the Frobenius norm, and
    just inside the cone, so that LDL'-based Riccati solvers such as Drake's
    take it); a clearly indefinite one is refused.  A definite weight
    (``definite=True``, for R) gets no such tolerance: its smallest
    eigenvalue must be > 1e-12·max(1, ‖M‖₂).

    Complex input is refused, even with a zero imaginary part (``DTypeError``):
    the weights are real, and a complex array would lose its imaginary part
    silently in the conversion to float; pass ``M.real`` to mean that.

    Raises:
        ShapeError, DTypeError, NonFiniteError, WeightError naming the matrix.
    """
    M = expect_real_matrix(M, (n, n), name)
    asym = np.max(np.abs(M - M.T)) if n else 0.0
    if asym > 1e-9 * max(1.0, np.max(np.abs(M))):
        i, j = np.unravel_index(np.argmax(np.abs(M - M.T)), M.shape)
        raise WeightError(f"{name}: expected a symmetric matrix, but {name}[{i},{j}] = {float(M[i, j])!r} "
                          f"!= {name}[{j},{i}] = {float(M[j, i])!r}")
    M = 0.5 * (M + M.T)
    if not n:
        return M
    eig, vecs = np.linalg.eigh(M)
    norm = float(np.max(np.abs(eig)))
    lo = float(eig[0])
    if definite:
        if lo <= 1e-12 * max(1.0, norm):
            raise WeightError(f"{name}: expected a positive definite matrix, smallest eigenvalue {lo:.3g}")
        return M
    tol = PSD_RTOL * norm
    if lo < -tol:
        raise WeightError(f"{name}: expected a positive semidefinite matrix, smallest eigenvalue {lo:.3g} "
                          f"(below the rounding tolerance -{PSD_RTOL:g}·‖{name}‖₂ = {-tol:.3g})")
    if lo < 0:
        # Just inside the cone (eigenvalues >= PSD_FLOOR ||M||): a matrix clipped to
        # eigenvalue 0 exactly has, after rounding, LDL' pivots of -1e-16 or so,
        # which LDL'-based solvers such as Drake's DARE refuse.
        M = (vecs * np.maximum(eig, PSD_FLOOR * norm)) @ vecs.T
        M = 0.5 * (M + M.T)
    return M



def as_floats(value) -> np.ndarray | None:
    """``value`` as a float array, or None if it is not numeric (a bool is not a number here)."""
    if isinstance(value, bool):
        return None
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None


# ------------------------------------------------- horizons of arrays
def expect_dynamics_stacks(A, B, N, *, nx=None, nu=None):
    """A, B as contiguous [N, nx, nx], [N, nx, nu] stacks (one matrix is repeated N times; N None: A is a stack)."""
    A = np.asarray(expect_real(A, "A"), dtype=float)
    B = np.asarray(expect_real(B, "B"), dtype=float)
    if N is None:
        if A.ndim != 3:
            raise ShapeError(f"As: expected (N, nx, nx), got {A.shape}")
        N = A.shape[0]
    if nx is None:
        nx = A.shape[-1]
    if nu is None:
        nu = B.shape[-1] if B.ndim >= 2 else -1
    if A.shape == (nx, nx):
        A = np.broadcast_to(A, (N, nx, nx))
    if B.shape == (nx, nu):
        B = np.broadcast_to(B, (N, nx, nu))
    if A.shape != (N, nx, nx) or nx < 1:
        raise ShapeError(f"A: expected ({nx}, {nx}) or ({N}, {nx}, {nx}), got {A.shape}")
    if B.shape != (N, nx, nu) or nu < 1:
        raise ShapeError(f"B: expected ({nx}, nu) or ({N}, {nx}, nu), got {B.shape}")
    return np.ascontiguousarray(A), np.ascontiguousarray(B)


def expect_grid(a, N: int, n: int, name: str) -> np.ndarray:
    """A [n] or [N, n] array as [N, n] (a [n] one broadcast, read-only)."""
    arr = np.asarray(expect_real(a, name), dtype=float)
    if arr.shape == (n,):
        return np.broadcast_to(arr, (N, n))
    return expect_shape(arr, (N, n), name)


def expect_grid_bounds(lower, upper, N: int, n: int, names) -> tuple[np.ndarray, np.ndarray]:
    """Checked [N, n] bounds (``expect_bounds`` on every knot)."""
    lo, hi = expect_grid(lower, N, n, names[0]), expect_grid(upper, N, n, names[1])
    for k in range(N if (lo.strides[0] or hi.strides[0]) else 1):
        try:
            expect_bounds(lo[k], hi[k], n, names)
        except LimitError as exc:
            raise LimitError(f"step {k}: {exc}") from None
    return np.array(lo), np.array(hi)


def expect_array(a, shape, name) -> np.ndarray:
    """``a`` as a float array of ``shape`` (fast path for arrays that already are)."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == shape:
        return a
    return expect_shape(expect_real(a, name), shape, name)
