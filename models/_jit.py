"""Compilation of armstack's numba kernels: kept out of every solve time.

The kernels are compiled with ``cache=True``: the first process compiles them
and writes numba's on-disk cache (``__pycache__`` beside each module); later
processes load it in milliseconds.  ``make install`` runs
``python -m armstack.stack._warm``, which compiles every kernel signature the
solvers use (``models._signatures``), so a user's first run finds the cache filled.

Every kernel is compiled by ``kernel`` (``numba.njit`` with that on-disk
cache), whose cache is keyed on the kernel's own source file (numba's index,
by modification time and size) and, in addition, on the source of the
numerics module the kernels share (``models._numerics``): numba alone would
keep loading a cached caller after a callee in another module changed.

Also here: a numba event listener that measures the time spent compiling armstack
kernels in this process (``compile_seconds``) and says so, in one line on
stderr, the first time a kernel has to be compiled; and ``warm()``, which
compiles (or loads) signatures from the one table of them in
``models._signatures``: those of the kernels a solver calls (iLQR's solve loads
``ILQR_KERNELS`` before it starts its clock) or every one of the kernel modules
imported, once per process.
"""

from __future__ import annotations

import hashlib
import importlib
import sys
import threading
import time
from pathlib import Path

import numba
from numba.core import event, types
from numba.core.caching import FunctionCache
from numba.core.registry import CPUDispatcher as Dispatcher

# The modules whose source keys every kernel's cache entries (the kernels call into them).
SHARED_SOURCES = (Path(__file__).with_name("_numerics.py"),)


def sources_digest(paths) -> str:
    """sha256 of the concatenated contents of the files ``paths``."""
    h = hashlib.sha256()
    for path in paths:
        h.update(Path(path).read_bytes())
    return h.hexdigest()


class SharedSourceCache(FunctionCache):
    """numba's on-disk cache of one function, its index keys extended by the
    digest of the files ``deps`` (read on first use)."""

    def __init__(self, py_func, deps):
        super().__init__(py_func)
        self._deps = tuple(deps)
        self._deps_digest = None

    def _index_key(self, sig, codegen):
        if self._deps_digest is None:
            self._deps_digest = sources_digest(self._deps)
        return (*super()._index_key(sig, codegen), self._deps_digest)


def kernel(fn=None, *, deps=SHARED_SOURCES, **options):
    """``numba.njit(**options)`` with the on-disk cache of ``SharedSourceCache`` keyed on
    ``deps`` (default: the shared numerics module).  Use as ``@kernel`` or ``@kernel(deps=...)``."""

    def wrap(f):
        dispatcher = numba.njit(**options)(f)
        dispatcher._cache = SharedSourceCache(dispatcher.py_func, deps)
        return dispatcher

    return wrap if fn is None else wrap(fn)


_lock = threading.Lock()
_state = {"seconds": 0.0, "depth": 0, "start": 0.0, "announced": False, "modules_seen": -1,
          "notice": "armstack: compiling the numba kernels, once (they are not in the on-disk cache yet; "
                    "`make install` compiles them ahead)"}


def set_compile_notice(text: str | None) -> None:
    """The line said on stderr the first time this process compiles a kernel
    (None: nothing); the default tells a solver's user why it waits."""
    _state["notice"] = text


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
                    if _state["notice"]:
                        print(_state["notice"], file=sys.stderr, flush=True)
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


_warmed_modules: set = set()
_warmed_kernels: set = set()


def _type_source(t) -> str:
    """A numba type as the signature text ``compile_signatures`` reads back."""
    if isinstance(t, types.Array):
        dtype = "boolean" if isinstance(t.dtype, types.Boolean) else str(t.dtype)
        if not t.mutable or not t.aligned:
            return f"Array({dtype}, {t.ndim}, {t.layout!r}, readonly={not t.mutable}, aligned={t.aligned})"
        dims = [":"] * t.ndim
        if t.layout == "C":
            dims[-1] = "::1"
        elif t.layout == "F":
            dims[0] = "::1"
        return f"{dtype}[{', '.join(dims)}]"
    if isinstance(t, types.Boolean):
        return "boolean"
    return str(t)


def signature_source(sig) -> tuple:
    """The text of a dispatcher signature (a tuple of numba types), one string an
    argument, e.g. ``("float64[::1]", "int64", "boolean")``."""
    return tuple(_type_source(t) for t in sig)


def _parse(texts) -> tuple:
    namespace = dict(vars(types))
    return tuple(eval(text, {"__builtins__": {}}, namespace) for text in texts)  # noqa: S307 (our own table)


def format_signatures(table) -> str:
    """``table`` ({"module.kernel": [signature]}) as the Python source of ``models._signatures``' table."""
    lines = ["SIGNATURES: dict[str, list[tuple[str, ...]]] = {"]
    for qualname in sorted(table):
        lines.append(f"    {qualname!r}: [".replace("'", '"'))
        for sig in sorted(table[qualname]):
            row, width = "        (", 8
            for i, text in enumerate(sig):
                item = f'"{text}",' if len(sig) == 1 or i < len(sig) - 1 else f'"{text}"'
                if width + len(item) + 2 > 110:
                    lines.append(row.rstrip())
                    row, width = "         ", 9
                row += item + " "
                width += len(item) + 1
            lines.append(row.rstrip() + "),")
        lines.append("    ],")
    lines.append("}")
    return "\n".join(lines) + "\n"


def kernels_of(module) -> dict:
    """{name: dispatcher} of the kernels defined in ``module`` (a module object)."""
    out = {}
    for name, obj in vars(module).items():
        if isinstance(obj, Dispatcher) and getattr(obj.py_func, "__module__", None) == module.__name__:
            out[name] = obj
    return out


def signatures_in_use() -> dict:
    """{"module.kernel": [signature]} of every armstack kernel this process has
    compiled or loaded so far (``signature_source``'s tuples, the format of
    ``models._signatures``)."""
    out = {}
    for modname, module in sorted(sys.modules.items()):
        if not modname.startswith("armstack.") or module is None:
            continue
        for name, dispatcher in sorted(kernels_of(module).items()):
            sigs = sorted(signature_source(sig) for sig in dispatcher.signatures)
            if sigs:
                out[f"{modname}.{name}"] = sigs
    return out


def compile_signatures(table, modules=None) -> int:
    """Compile (or load from the cache) every signature of ``table``
    ({"module.kernel": [signature]}) whose module is imported (or, with
    ``modules``, is one of them); returns how many signatures it went through."""
    count = 0
    for qualname, sigs in table.items():
        modname, name = qualname.rsplit(".", 1)
        module = sys.modules.get(modname)
        if module is None or (modules is not None and modname not in modules):
            continue
        dispatcher = getattr(module, name)
        for sig in sigs:
            dispatcher.compile(_parse(sig))
            count += 1
    return count


def warm(kernels=None) -> float:
    """Compile (or load from the cache) the signatures of ``models._signatures``:
    of ``kernels`` (qualified names, e.g. ``_signatures.ILQR_KERNELS``) if given,
    else of every kernel module imported so far; each once per process.  Returns
    the compile seconds it took."""
    from armstack.models._signatures import SIGNATURES

    before = compile_seconds()
    if kernels is not None:
        todo = [q for q in kernels if q not in _warmed_kernels]
        if todo:
            for modname in {q.rsplit(".", 1)[0] for q in todo}:
                importlib.import_module(modname)
            compile_signatures({q: SIGNATURES[q] for q in todo})
            _warmed_kernels.update(todo)
        return compile_seconds() - before
    if len(sys.modules) == _state["modules_seen"]:  # nothing imported since: a solver's per-call check
        return 0.0
    loaded = {name for name in list(sys.modules) if name.startswith("armstack.")} - _warmed_modules
    if loaded:
        compile_signatures(SIGNATURES, loaded)
        _warmed_modules.update(loaded)
    _state["modules_seen"] = len(sys.modules)
    return compile_seconds() - before
