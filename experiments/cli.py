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

__all__ = ["HelpFormatter", "NumberArg", "count", "duration", "finite_float", "fraction", "int_range", "length",
           "positive_float", "seed", "step", "vector"]


def _g(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


@dataclass(frozen=True)
class NumberArg:
    """An argparse ``type=`` for a number (``kind`` float or int) in a range.

    ``lo``/``hi`` are the bounds (None: unbounded on that side);
    ``lo_inclusive``/``hi_inclusive`` say whether they are allowed.
    ``at_most`` is the largest value that makes sense (a simulated hour, a
    second-long step, ...) for a quantity whose range is stated by ``lo``
    alone: a larger one is refused as "expected a finite number > 0 and
    <= 3600, got 1e+308" (other refusals keep naming ``lo``); with no
    ``lo`` >= 0 it bounds |value|: "expected a finite number in [-100, 100]".
    """

    kind: type
    lo: float | int | None = None
    hi: float | int | None = None
    lo_inclusive: bool = True
    hi_inclusive: bool = True
    at_most: float | int | None = None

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
        cap = self.at_most
        if cap is not None and self.lo is not None and self.lo >= 0 and value > cap:
            raise argparse.ArgumentTypeError(f"expected {self.expected()} and <= {_g(cap)}, got {value!r}")
        if cap is not None and (self.lo is None or self.lo < 0) and abs(value) > cap:
            raise argparse.ArgumentTypeError(f"expected {self.expected()} in [{_g(-cap)}, {_g(cap)}], got {value!r}")
        return value

    def __repr__(self) -> str:
        return f"NumberArg({self.expected()})"


def finite_float(min: float | None = None, max: float | None = None, *, min_inclusive: bool = True,
                 max_inclusive: bool = True, at_most: float | None = None) -> NumberArg:
    """A finite float, optionally bounded: ``finite_float(0, min_inclusive=False)`` is > 0
    (``at_most``: see ``NumberArg``)."""
    return NumberArg(float, None if min is None else float(min), None if max is None else float(max),
                     min_inclusive, max_inclusive, None if at_most is None else float(at_most))


def vector(text: str) -> tuple[float, ...]:
    """Comma-separated finite floats, e.g. a joint vector "0,-0.785,0" (rad); its
    length is the caller's to check against the arm.  "0,nan" is refused:
    "expected comma-separated finite numbers, got '0,nan'"."""
    try:
        values = tuple(float(t) for t in text.split(","))
    except ValueError:
        values = ()
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated finite numbers, got {text!r}")
    return values


def positive_float(max: float | None = None, *, max_inclusive: bool = True, at_most: float | None = None) -> NumberArg:
    """A finite float > 0 (and <= ``max`` if given): durations, periods, gains, limits."""
    return finite_float(0.0, max, min_inclusive=False, max_inclusive=max_inclusive, at_most=at_most)


def fraction(*, min_inclusive: bool = True, max_inclusive: bool = True) -> NumberArg:
    """A finite float in [0, 1] (ends excluded on request): margins, levels, shares."""
    return finite_float(0.0, 1.0, min_inclusive=min_inclusive, max_inclusive=max_inclusive)


def int_range(lo: int | None = None, hi: int | None = None, *, at_most: int | None = None) -> NumberArg:
    """An integer in [lo, hi] (None: unbounded on that side; ``at_most``: see ``NumberArg``)."""
    return NumberArg(int, lo, hi, at_most=at_most)


# The largest values that make sense for the scripts' quantities: far beyond
# any task armstack runs, well inside what the solvers, Drake and memory take.
MAX_DURATION_S = 3600.0  #: simulated seconds (durations, holds, pulse times)
MAX_STEP_S = 1.0  #: a model step or controller period (s)
MAX_KNOTS = 100_000  #: horizons and simulated steps
MAX_ITERATIONS = 100_000  #: solver iterations
MAX_REPEATS = 1_000_000  #: timing repeats, rounds, runs
MAX_TORQUE_NM = 1e4  #: torque limits (N·m)
MAX_RATE = 1e4  #: bandwidths (rad/s), speed and turn-rate limits
MAX_LENGTH = 100.0  #: distances (m), angles and bands (rad)
MAX_WEIGHT = 1e9  #: cost weights
MAX_SECONDS_WAIT = 3600.0  #: wall-clock timeouts (s)


def duration(*, allow_zero: bool = False) -> NumberArg:
    """Simulated seconds: > 0 (>= 0 with ``allow_zero``), at most ``MAX_DURATION_S``."""
    return finite_float(0, min_inclusive=allow_zero, at_most=MAX_DURATION_S)


def step() -> NumberArg:
    """A model step or controller period (s): > 0, at most ``MAX_STEP_S``."""
    return positive_float(at_most=MAX_STEP_S)


def count(lo: int = 1, at_most: int = MAX_KNOTS) -> NumberArg:
    """An integer >= lo, at most ``at_most``: horizons, steps, iterations, repeats."""
    return int_range(lo, at_most=at_most)


def length(*, allow_zero: bool = False) -> NumberArg:
    """A distance (m), angle or band (rad): > 0 (>= 0 with ``allow_zero``), at most ``MAX_LENGTH``."""
    return finite_float(0, min_inclusive=allow_zero, at_most=MAX_LENGTH)


#: A random seed: numpy's ``default_rng`` takes any integer >= 0 (kept to 64 bits).
seed = int_range(0, at_most=2**63 - 1)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Help with the module docstring kept as written and every option's
    default shown: ``ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)``."""


def add_swingup_plan_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of a planned swing-up (``swingup.py``, ``acrobot.py``):
    --dt, --horizon, --plan-margin, --hold and --maxiter."""
    parser.add_argument("--dt", type=step(), default=0.01,
                        help=f"step of the plan, the tracker and the stabiliser (s), in (0, {MAX_STEP_S:g}]")
    parser.add_argument("--horizon", type=count(10, 10_000), default=300,
                        help="plan knots (of --dt each), in [10, 10000]")
    parser.add_argument("--plan-margin", type=fraction(min_inclusive=False), default=0.9,
                        help="plan within this fraction of the torque limit, leaving the rest to the feedback")
    parser.add_argument("--hold", type=duration(allow_zero=True), default=2.0,
                        help=f"seconds simulated after the plan ends, in [0, {MAX_DURATION_S:g}]")
    parser.add_argument("--maxiter", type=count(1, MAX_ITERATIONS), default=500,
                        help=f"iLQR iteration limit, in [1, {MAX_ITERATIONS}]")
