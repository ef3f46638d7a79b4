"""Compile (or load) every numba kernel of armstack once, filling numba's
on-disk cache: ``python -m armstack.stack._warm`` (run by ``make install``)."""

from __future__ import annotations

import time

from armstack.models import _jit
from armstack.models import discrete as _discrete  # noqa: F401  (registers its kernels)
from armstack.stack import _condensed_kernels  # noqa: F401  (registers its kernels)
from armstack.stack import _constraint_kernels  # noqa: F401  (registers its kernels)
from armstack.stack import _ilqr_kernels  # noqa: F401  (registers its kernels)


def main() -> float:
    t0 = time.perf_counter()
    compiled = _jit.warm()
    print(f"armstack: numba kernels ready ({compiled:.1f} s compiling, {time.perf_counter() - t0:.1f} s in all)")
    return compiled


if __name__ == "__main__":
    main()
