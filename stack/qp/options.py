"""Solver options of the QP backends, as typed frozen records.

``OSQPOptions`` are the settings the sparse backend hands to ``osqp.OSQP.setup``
(``OSQP_DEFAULTS`` the MPC's); ``DenseOptions`` those of the condensed dense
backend (DAQP's iteration limit and primal tolerance, the row-screening
distance).  Both are built from a dict of overrides with ``from_dict``, which
refuses unknown keys, naming the valid ones.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from armstack.models.checks import expect_option, expect_positive, expect_positive_int

__all__ = ["DenseOptions", "OSQPOptions", "OSQP_DEFAULTS", "DENSE_DEFAULTS", "options_of"]


@dataclass(frozen=True)
class OSQPOptions:
    """Settings of the sparse backend's OSQP solver (OSQP's names and meanings).

    The first six are always sent (the MPC's defaults: tolerances 1e-7, solution
    polishing, warm starts, 20000 ADMM iterations); the others only when set
    (None: OSQP's own default).  ``settings()`` gives the keyword arguments
    of ``osqp.OSQP.setup``.
    """

    verbose: bool = False
    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    polishing: bool = True
    warm_starting: bool = True
    max_iter: int = 20000
    rho: float | None = None
    sigma: float | None = None
    alpha: float | None = None
    adaptive_rho: bool | None = None
    adaptive_rho_interval: int | None = None
    adaptive_rho_tolerance: float | None = None
    adaptive_rho_fraction: float | None = None
    scaling: int | None = None
    scaled_termination: bool | None = None
    check_termination: int | None = None
    check_dualgap: bool | None = None
    time_limit: float | None = None
    eps_prim_inf: float | None = None
    eps_dual_inf: float | None = None
    delta: float | None = None
    polish_refine_iter: int | None = None

    @classmethod
    def from_dict(cls, overrides: dict | None, name: str = "osqp_settings") -> "OSQPOptions":
        """The defaults with ``overrides`` (OSQP setting names) applied.

        Raises:
            UnknownNameError: a key that is not an OSQP setting of this record, listing the valid ones.
            TypeError: ``overrides`` is not a dict.
        """
        return _from_dict(cls, overrides, name)

    def settings(self) -> dict:
        """The keyword arguments of ``osqp.OSQP.setup``: every field that is set."""
        return {k: v for k, v in asdict(self).items() if v is not None}


@dataclass(frozen=True)
class DenseOptions:
    """Settings of the dense backend (``stack.qp.daqp_qp.DenseQP``).

    Attributes:
        max_iter: DAQP's iteration limit (>= 1).
        primal_tol: DAQP's primal feasibility tolerance (> 0).
        screen: the distance within which constraint rows go to DAQP, the
            others checked at the solution (>= 0), or None for every row
            (row screening changes the time only).

    Raises:
        ValueError: a value out of range, naming it.
    """

    max_iter: int = 10000
    primal_tol: float = 1e-8
    screen: float | None = 0.1

    def __post_init__(self):
        _check_dense(self, "DenseOptions.{}")

    @classmethod
    def from_dict(cls, overrides: dict | None, name: str = "dense_settings") -> "DenseOptions":
        """The defaults with ``overrides`` applied (values checked under ``name['key']``).

        Raises:
            UnknownNameError: an unknown key ("dense_settings key: unknown value ..."), listing the valid ones.
            ValueError: a value out of range.  TypeError: ``overrides`` is not a dict.
        """
        return _from_dict(cls, overrides, name)


def _check_dense(opts, label: str) -> dict:
    values = {"max_iter": expect_positive_int(opts.max_iter, label.format("max_iter")),
              "primal_tol": expect_positive(opts.primal_tol, label.format("primal_tol")),
              "screen": (None if opts.screen is None else
                         expect_positive(opts.screen, label.format("screen"), allow_zero=True))}
    for key, value in values.items():
        object.__setattr__(opts, key, value)
    return values


def _from_dict(cls, overrides, name):
    if overrides is None:
        return cls()
    if not isinstance(overrides, dict):
        raise TypeError(f"{name}: expected a dict, got {overrides!r}")
    valid = tuple(f.name for f in fields(cls))
    for key in overrides:
        expect_option(key, valid, f"{name} key")
    if cls is DenseOptions:  # the values named as the caller gave them
        merged = {**asdict(DENSE_DEFAULTS), **overrides}
        probe = _Probe(**merged)
        _check_dense(probe, name + "[{!r}]")
        return cls(**vars(probe))
    return replace(cls(), **overrides)


class _Probe:
    def __init__(self, **kw):
        self.__dict__.update(kw)


#: The sparse backend's default OSQP settings (``OSQP_DEFAULTS.settings()``: the dict OSQP gets).
OSQP_DEFAULTS = OSQPOptions()
DENSE_DEFAULTS = DenseOptions()


def options_of(options, kind):
    """The record of type ``kind`` in ``options`` (an iterable of option records), else ``kind()``."""
    for o in options or ():
        if isinstance(o, kind):
            return o
    return kind()
