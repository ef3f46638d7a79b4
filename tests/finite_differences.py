"""Central finite differences, the reference the analytic derivatives are held to."""

import numpy as np

#: Relative step of ``central_jacobian``: (2 eps)^(1/3), which balances the
#: truncation error of central differences against rounding.
DEFAULT_STEP = (2 * np.finfo(float).eps) ** (1 / 3)


def central_jacobian(f, x, rel_step: float = DEFAULT_STEP) -> np.ndarray:
    """df/dx [m, n] of f: [n] -> [m] at x by central differences, column i
    with step rel_step * max(1, |x_i|)."""
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        h = rel_step * max(1.0, abs(x[i]))
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)
