"""Compilation of armstack's numba kernels: kept out of every solve time.

The kernels are compiled with ``cache=True``: the first process compiles them
and writes numba's on-disk cache (``__pycache__`` beside each module); later
processes load it in milliseconds.  ``make install`` runs
``python -m armstack.stack._warm``, which calls every kernel once with the
argument types the solvers use, so a user's first run finds the cache filled.

Here: a numba event listener that measures the time spent compiling armstack
kernels in this process (``compile_seconds``) and says so, in one line on
stderr, the first time a kernel has to be compiled; and ``warm()``, which
runs the registered warm-up functions once per process (the solvers call it
before they start their clock).
"""

from __future__ import annotations

import sys
import threading
import time

from numba.core import event

_lock = threading.Lock()
_state = {"seconds": 0.0, "depth": 0, "start": 0.0, "announced": False, "warm": False}
_warmers: list = []


def _ours(ev) -> bool:
    dispatcher = (ev.data or {}).get("dispatcher")
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
    return module.startswith("armstack.")


class _CompileListener(event.Listener):
    """Wall time of the outermost compilations of armstack kernels."""

    def on_start(self, ev):
        if not _ours(ev):
            return
        with _lock:
            if _state["depth"] == 0:
                _state["start"] = time.perf_counter()
                if not _state["announced"]:
                    _state["announced"] = True
                    print("armstack: compiling the numba kernels, once (they are not in the on-disk cache yet; "
                          "`make install` compiles them ahead)", file=sys.stderr, flush=True)
            _state["depth"] += 1

    def on_end(self, ev):
        if not _ours(ev):
            return
        with _lock:
            _state["depth"] -= 1
            if _state["depth"] == 0:
                _state["seconds"] += time.perf_counter() - _state["start"]


event.register("numba:compile", _CompileListener())


def compile_seconds() -> float:
    """Seconds this process has spent compiling armstack kernels (0 when
    every kernel came from the on-disk cache)."""
    return _state["seconds"]


def register_warmer(fn) -> None:
    """Add ``fn()`` (calls kernels with the argument types the code uses) to ``warm``."""
    if fn not in _warmers:
        _warmers.append(fn)
        _state["warm"] = False


def warm() -> float:
    """Run every registered warm-up function once per process (loading the
    kernels from the cache, or compiling them); returns the compile seconds
    it took."""
    if _state["warm"]:
        return 0.0
    before = compile_seconds()
    for fn in list(_warmers):
        fn()
    _state["warm"] = True
    return compile_seconds() - before
