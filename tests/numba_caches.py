"""numba caches for the tests that need one lacking a kernel."""

import hashlib
import shutil
from pathlib import Path


def cache_without(cache_dir: Path, missing: str) -> None:
    """Fill ``cache_dir`` (a NUMBA_CACHE_DIR) with the in-tree cache of the kernel
    modules (``make install``'s warm-up), except the entries of the kernel
    ``missing`` ("module.kernel").  The layout is numba's
    ``_UserProvidedCacheLocator``: one folder per source folder, named by it and
    the SHA-1 of its path (were that to change, nothing here would be found and
    every kernel would compile: the test still holds, slower)."""
    from armstack.models import _jit
    from armstack.stack import _ilqr_kernels

    for source_dir in {Path(_jit.__file__).parent, Path(_ilqr_kernels.__file__).parent}:
        target = cache_dir / f"{source_dir.name}_{hashlib.sha1(str(source_dir).encode()).hexdigest()}"
        target.mkdir(parents=True, exist_ok=True)
        for entry in (source_dir / "__pycache__").glob("*.nb[ic]"):
            if not entry.name.startswith(missing + "-"):
                shutil.copy2(entry, target / entry.name)
