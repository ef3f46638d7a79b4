"""Numeric command-line options, checked while argparse parses them.

Each factory returns an argparse ``type=`` callable that converts one
command-line string and rejects NaN, infinities, non-numbers and values out of
range with ``argparse.ArgumentTypeError``.  Argparse then stops with a usage
error (exit status 2, no traceback) that names the option::

    error: argument --duration: expected a finite number > 0, got nan

Options with ``nargs`` are checked value by value.  Defaults given as numbers
are not passed through ``type=``; they are the script's own choice.

The module itself needs only ``argparse`` and ``math`` (no pydrake, no numpy):
``scripts/crocoddyl_reference.py`` loads it by file path in Crocoddyl's own
environment, where armstack is not installed, and scripts that never build a
Drake diagram (``bench_models.py``, ``solve.py``) use it without loading pydrake.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

__all__ = ["HelpFormatter", "NumberArg", "finite_float", "fraction", "int_range", "positive_float", "seed"]


def _g(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


@dataclass(frozen=True)
class NumberArg:
    """An argparse ``type=`` for a number (``kind`` float or int) in a range.

    ``lo``/``hi`` are the bounds (None: unbounded on that side);
    ``lo_inclusive``/``hi_inclusive`` say whether they are allowed.
    """

    kind: type
    lo: float | int | None = None
    hi: float | int | None = None
    lo_inclusive: bool = True
    hi_inclusive: bool = True

    def expected(self) -> str:
        """What the option takes, e.g. "a finite number in (0, 1]" or "an integer >= 1"."""
        what = "a finite number" if self.kind is float else "an integer"
        lo, hi = self.lo, self.hi
        if lo is not None and hi is not None:
            return (f"{what} in {'[' if self.lo_inclusive else '('}{_g(lo)}, {_g(hi)}"
                    f"{']' if self.hi_inclusive else ')'}")
        if lo is not None:
            return f"{what} {'>=' if self.lo_inclusive else '>'} {_g(lo)}"
        if hi is not None:
            return f"{what} {'<=' if self.hi_inclusive else '<'} {_g(hi)}"
        return what

    def __call__(self, text: str):
        try:
            value = self.kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected {self.expected()}, got {text!r}") from None
        if self.kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected {self.expected()}, got {value!r}")
        lo, hi = self.lo, self.hi
        too_low = lo is not None and (value < lo if self.lo_inclusive else value <= lo)
        too_high = hi is not None and (value > hi if self.hi_inclusive else value >= hi)
        if too_low or too_high:
            raise argparse.ArgumentTypeError(f"expected {self.expected()}, got {value!r}")
        return value

    def __repr__(self) -> str:
        return f"NumberArg({self.expected()})"


def finite_float(min: float | None = None, max: float | None = None, *, min_inclusive: bool = True,
                 max_inclusive: bool = True) -> NumberArg:
    """A finite float, optionally bounded: ``finite_float(0, min_inclusive=False)`` is > 0."""
    return NumberArg(float, None if min is None else float(min), None if max is None else float(max),
                     min_inclusive, max_inclusive)


def positive_float(max: float | None = None, *, max_inclusive: bool = True) -> NumberArg:
    """A finite float > 0 (and <= ``max`` if given): durations, periods, gains, limits."""
    return finite_float(0.0, max, min_inclusive=False, max_inclusive=max_inclusive)


def fraction(*, min_inclusive: bool = True, max_inclusive: bool = True) -> NumberArg:
    """A finite float in [0, 1] (ends excluded on request): margins, levels, shares."""
    return finite_float(0.0, 1.0, min_inclusive=min_inclusive, max_inclusive=max_inclusive)


def int_range(lo: int | None = None, hi: int | None = None) -> NumberArg:
    """An integer in [lo, hi] (None: unbounded on that side)."""
    return NumberArg(int, lo, hi)


#: A random seed: numpy's ``default_rng`` takes any integer >= 0.
seed = int_range(0)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Help with the module docstring kept as written and every option's
    default shown: ``ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)``."""


def add_swingup_plan_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of a planned swing-up (``swingup.py``, ``acrobot.py``):
    --dt, --horizon, --plan-margin, --hold and --maxiter."""
    parser.add_argument("--dt", type=positive_float(), default=0.01,
                        help="step of the plan, the tracker and the stabiliser (s)")
    parser.add_argument("--horizon", type=int_range(10), default=300,
                        help="plan knots (of --dt each), >= 10")
    parser.add_argument("--plan-margin", type=fraction(min_inclusive=False), default=0.9,
                        help="plan within this fraction of the torque limit, leaving the rest to the feedback")
    parser.add_argument("--hold", type=finite_float(0), default=2.0,
                        help="seconds simulated after the plan ends")
    parser.add_argument("--maxiter", type=int_range(1), default=500, help="iLQR iteration limit")
