"""Argument checks for ``stack`` (re-exported from ``models._validate``)."""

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

from armstack.models.errors import ShapeError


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
