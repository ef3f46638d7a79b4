"""Compile (or load) every numba kernel signature of armstack once, filling
numba's on-disk cache: ``python -m armstack.stack._warm`` (run by ``make install``);
``--only ilqr``: the kernels of an iLQR solve and the arm's step alone
(``models._signatures.ILQR_KERNELS``, what ``make demo`` runs).

The signatures are the one table of ``models._signatures``; this imports every
kernel module so that ``_jit.warm`` goes through all of it.  On a machine with
two or more cores the kernel modules are compiled by two processes at once:
this one, and a second one for the modules of ``SECOND_PART`` (a cold cache
takes ~70 s of compiling in one process).  The two parts share no compiled
(non-inlined) callee, so the processes never write the same cache entry."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from armstack.models import _jit
from armstack.models import (_collision_kernels, _gjk_kernels, _kernels, _numerics, _rbd_derivatives,  # noqa: F401
                             _rbd_kernels)
from armstack.models._signatures import ILQR_KERNELS, SIGNATURES
from armstack.stack import (_condensed_kernels, _constraint_kernels, _cost_kernels, _ilqr_kernels,  # noqa: F401
                            _task_kernels)

#: The kernel modules the second process compiles (about half of a cold cache's
#: compile time; the other half: the dense QP's, iLQR's, the knot kernels and the
#: shared numerics, which call each other).
SECOND_PART = ("armstack.models._rbd_kernels", "armstack.models._rbd_derivatives", "armstack.models._collision_kernels",
               "armstack.models._gjk_kernels", "armstack.stack._constraint_kernels", "armstack.stack._cost_kernels",
               "armstack.stack._task_kernels")


#: ``--only`` choices: the kernels each names.
ONLY = {"ilqr": ILQR_KERNELS}


def _modules(table: dict, part: str) -> set:
    every = {qualname.rsplit(".", 1)[0] for qualname in table}
    second = set(SECOND_PART) & every
    return {"all": every, "first": every - second, "second": second}[part]


def _cold(table: dict) -> bool:
    """Whether the cache lacks a probe signature (the first of the second part's
    first module): then the second process pays for itself; with a filled cache
    loading everything here takes a fraction of a second."""
    probe = next(q for q in table if q.rsplit(".", 1)[0] == SECOND_PART[0])
    before = _jit.compile_seconds()
    _jit.compile_signatures({probe: table[probe][:1]})
    return _jit.compile_seconds() > before


def main(argv=None) -> float:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=("all", "first", "second"), default=None,
                        help="compile only this part (default: all, in two processes where there are two cores)")
    parser.add_argument("--only", choices=sorted(ONLY), default=None,
                        help="only these kernels (ilqr: an iLQR solve's and the arm's step; default: every one)")
    args = parser.parse_args(argv)
    table = SIGNATURES if args.only is None else {q: SIGNATURES[q] for q in ONLY[args.only]}
    t0 = time.perf_counter()
    what = "the numba kernels" if args.only is None else f"the numba kernels of {args.only}"
    _jit.set_compile_notice(None if args.part else f"armstack: compiling {what} into numba's on-disk cache (once "
                            f"after an install or a change to a kernel: about {25 if args.only else 50} s on two cores)")
    before = _jit.compile_seconds()
    part = args.part or "all"
    child = None
    if args.part is None and (os.cpu_count() or 1) >= 2 and _cold(table):
        only = [] if args.only is None else ["--only", args.only]
        child = subprocess.Popen([sys.executable, "-m", "armstack.stack._warm", "--part", "second", *only],
                                 stdout=subprocess.DEVNULL)
        part = "first"
    _jit.compile_signatures(table, _modules(table, part))
    if child is not None and child.wait() != 0:  # the second part here after all
        _jit.compile_signatures(table, _modules(table, "second"))
    compiled = _jit.compile_seconds() - before
    if args.part is None:
        n = sum(len(sigs) for sigs in table.values())
        print(f"armstack: {what} ready, {n} signatures ({compiled:.1f} s compiling here, "
              f"{time.perf_counter() - t0:.1f} s in all{', two processes' if child is not None else ''})")
    return compiled


if __name__ == "__main__":
    main()
