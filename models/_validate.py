"""Argument checks used at the public boundary of every layer.

One helper per kind of mistake, each raising a typed exception whose message
names the argument, the expected value and the value received.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from armstack.models.errors import NonFiniteError, ShapeError, UnknownNameError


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
    # Fast path: a single reduction is finite iff every entry is (overflow aside,
    # which falls through to the exact check below).
    if math.isfinite(float(np.add.reduce(arr, axis=None))):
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


def expect_option(value, options: Iterable[str], name: str) -> str:
    """Return ``value`` if it is one of ``options``, else list the valid ones."""
    options = tuple(options)
    if value not in options:
        valid = ", ".join(repr(o) for o in options)
        raise UnknownNameError(f"{name}: unknown value {value!r}; expected one of {valid}")
    return value
