"""Solver options of the QP backends, as typed frozen records.

``OSQPOptions`` are the settings the sparse backend hands to ``osqp.OSQP.setup``
(``OSQP_DEFAULTS`` the MPC's); ``DenseOptions`` those of the condensed dense
backend (DAQP's iteration limit and primal tolerance, the row-screening
distance).  Both are built from a dict of overrides with ``from_dict``, which
refuses unknown keys, naming the valid ones.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import math

import numpy as np

from armstack.models.checks import expect_int, expect_number, expect_option, expect_positive, expect_positive_int
from armstack.models.errors import ParameterError

__all__ = ["DenseOptions", "OSQPOptions", "OSQP_DEFAULTS", "DENSE_DEFAULTS", "options_of"]


@dataclass(frozen=True)
class OSQPOptions:
    """Settings of the sparse backend's OSQP solver (OSQP's names and meanings).

    The first six are always sent (the MPC's defaults: tolerances 1e-7, solution
    polishing, warm starts, 20000 ADMM iterations); the others only when set
    (None: OSQP's own default).  ``settings()`` gives the keyword arguments
    of ``osqp.OSQP.setup``.

    Each set value is checked against OSQP's own ranges (``OSQP_RANGES``):
    the flags are booleans; eps_abs, eps_rel, eps_prim_inf, eps_dual_inf and
    time_limit finite and >= 0 (eps_abs and eps_rel not both 0); rho, sigma,
    delta and adaptive_rho_fraction > 0; alpha in (0, 2);
    adaptive_rho_tolerance >= 1; max_iter an integer >= 1; scaling,
    check_termination, adaptive_rho_interval and polish_refine_iter integers >= 0.

    Raises:
        ParameterError: a value out of its range, naming the setting, the range and the value.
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

    def __post_init__(self):
        _check_osqp(self, "OSQPOptions.{}")

    @classmethod
    def from_dict(cls, overrides: dict | None, name: str = "osqp_settings") -> "OSQPOptions":
        """The defaults with ``overrides`` (OSQP setting names) applied (values checked under ``name['key']``).

        Raises:
            UnknownNameError: a key that is not an OSQP setting of this record, listing the valid ones.
            ParameterError: a value out of its range (``OSQP_RANGES``).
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


#: OSQP's range for each numeric setting (OSQP's ``validate_settings``):
#: (kind, lower, lower included, upper) with kind "bool", "int" or "float".
OSQP_RANGES = {
    "verbose": ("bool",), "polishing": ("bool",), "warm_starting": ("bool",), "adaptive_rho": ("bool",),
    "scaled_termination": ("bool",), "check_dualgap": ("bool",),
    "eps_abs": ("float", 0.0, True, math.inf), "eps_rel": ("float", 0.0, True, math.inf),
    "eps_prim_inf": ("float", 0.0, True, math.inf), "eps_dual_inf": ("float", 0.0, True, math.inf),
    "time_limit": ("float", 0.0, True, math.inf),
    "rho": ("float", 0.0, False, math.inf), "sigma": ("float", 0.0, False, math.inf),
    "delta": ("float", 0.0, False, math.inf), "adaptive_rho_fraction": ("float", 0.0, False, math.inf),
    "alpha": ("float", 0.0, False, 2.0), "adaptive_rho_tolerance": ("float", 1.0, True, math.inf),
    "max_iter": ("int", 1), "scaling": ("int", 0), "check_termination": ("int", 0),
    "adaptive_rho_interval": ("int", 0), "polish_refine_iter": ("int", 0),
}


def _check_osqp(opts, label: str) -> dict:
    """Check every set field of ``opts`` against ``OSQP_RANGES`` (messages under ``label.format(key)``)."""
    values = {}
    for key, rng in OSQP_RANGES.items():
        value = getattr(opts, key)
        name = label.format(key)
        if value is None:
            values[key] = None
            continue
        kind = rng[0]
        if kind == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise ParameterError(f"{name}: expected True or False, got {value!r}")
            values[key] = bool(value)
        elif kind == "int":
            values[key] = expect_int(value, name, minimum=rng[1])
        else:
            lo, closed, hi = rng[1:]
            val = expect_number(value, name)
            if not ((val >= lo if closed else val > lo) and val < hi):
                span = f"{'>=' if closed else '>'} {lo:g}" + (f" and < {hi:g}" if math.isfinite(hi) else "")
                raise ParameterError(f"{name}: expected a number {span}, got {value!r}")
            values[key] = val
    if values["eps_abs"] == 0.0 and values["eps_rel"] == 0.0:
        raise ParameterError(f"{label.format('eps_abs')}, {label.format('eps_rel')}: expected at least one > 0 "
                             f"(OSQP could never stop), got 0 and 0")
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
    # The values are checked on a probe first, so that errors name them as the caller gave them.
    check = _check_dense if cls is DenseOptions else _check_osqp
    probe = _Probe(**{**asdict(cls()), **overrides})
    check(probe, name + "[{!r}]")
    return cls(**vars(probe))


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
