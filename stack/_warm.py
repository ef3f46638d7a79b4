"""Compile (or load) every numba kernel signature of armstack once, filling
numba's on-disk cache: ``python -m armstack.stack._warm`` (run by ``make install``).

The signatures are the one table of ``models._signatures``; this imports every
kernel module so that ``_jit.warm`` goes through all of it."""

from __future__ import annotations

import time

from armstack.models import _jit
from armstack.models import _collision_kernels, _kernels, _numerics, _rbd_kernels  # noqa: F401  (kernel modules)
from armstack.models._signatures import SIGNATURES
from armstack.stack import _condensed_kernels, _constraint_kernels, _cost_kernels, _ilqr_kernels  # noqa: F401


def main() -> float:
    t0 = time.perf_counter()
    compiled = _jit.warm()
    n = sum(len(sigs) for sigs in SIGNATURES.values())
    print(f"armstack: numba kernels ready, {n} signatures ({compiled:.1f} s compiling, "
          f"{time.perf_counter() - t0:.1f} s in all)")
    return compiled


if __name__ == "__main__":
    main()
