"""The ``"auto"`` backend rule: the dense QP up to the measured crossover, OSQP beyond.

The measurements behind the constants are in ``docs/mpc.md`` ("Backend choice").
"""

from __future__ import annotations

from armstack.models.checks import expect_positive_int

__all__ = ["AUTO_MAX_CONTROLS", "AUTO_MAX_ROW_ENTRIES", "auto_backend"]

AUTO_MAX_CONTROLS = 1500  # N nu: below the measured LTV crossover (about 1800)
AUTO_MAX_ROW_ENTRIES = 8_500_000  # (N nu) (N nu + state rows): the largest DAQP row matrix measured


def auto_backend(*, N: int, nu: int, n_state_rows: int = 0) -> str:
    """The backend ``"auto"`` picks for a horizon: ``"dense"`` or ``"osqp"``.

    ``"dense"`` when N nu <= ``AUTO_MAX_CONTROLS`` (1500) and
    (N nu) (N nu + n_state_rows) <= ``AUTO_MAX_ROW_ENTRIES`` (8.5e6 DAQP row
    entries), ``"osqp"`` beyond (``scripts/bench_dense_mpc.py --crossover``;
    docs/mpc.md).  Every task of the project (N nu <= 280) gets ``"dense"``.

    Args:
        N: horizon, nu: controls per step.
        n_state_rows: state-bound and constraint rows over knots 1..N.

    Raises:
        ValueError: N or nu not an integer >= 1, n_state_rows < 0.
    """
    n = expect_positive_int(N, "N") * expect_positive_int(nu, "nu")
    rows = int(n_state_rows)
    if rows < 0:
        raise ValueError(f"n_state_rows: expected an integer >= 0, got {n_state_rows!r}")
    return "dense" if n <= AUTO_MAX_CONTROLS and n * (n + rows) <= AUTO_MAX_ROW_ENTRIES else "osqp"
