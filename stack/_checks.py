"""Argument checks for ``stack``: those of ``models._validate`` (re-exported)
and the gain, real-dtype and bound checks of the controllers."""

from armstack.models._validate import (  # noqa: F401
    expect_finite,
    expect_matrix,
    expect_option,
    expect_positive,
    expect_positive_int,
    expect_shape,
    expect_vector,
)

import numpy as np

from armstack.models.errors import DTypeError, LimitError, ShapeError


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
