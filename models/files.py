"""Files written atomically, checked up front: the one implementation every layer uses.

``check_writable`` tells, before any expensive run, whether a path can be
written; ``atomic_write`` writes through a temporary file in the target folder
and ``os.replace``, so a crash, Ctrl-C or ``kill`` (SIGTERM) never leaves a
partial file or a stray temporary file.  Replays, reports, solver results,
URDF variants and the converted mesh and URDF caches are all written so.
"""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import tempfile
import threading
from pathlib import Path

from armstack.models.errors import OutputPathError


def check_writable(path: str | Path) -> Path:
    """Check that a file can be written at ``path``, leaving nothing behind.

    Call it before an expensive run whose result goes to ``path``.  Missing
    parent folders are fine (``atomic_write`` creates them) as long as they
    can be created; none is created here.  Where the parent folder exists, a
    temporary file is made and removed in it, which catches read-only mounts;
    it leaves nothing behind even when SIGINT or SIGTERM arrives meanwhile
    (see ``_probe``).

    Args:
        path: the output file.

    Returns:
        ``path`` as an absolute ``Path``.

    Raises:
        OutputPathError: ``path`` is a folder or another non-regular file, an
            ancestor of it is a file, or the folder that would hold it is not
            writable.
    """
    path = Path(path).expanduser().absolute()
    if path.is_dir():
        raise OutputPathError(f"output path {str(path)!r} is a directory; expected a file name")
    if path.exists() and not path.is_file():
        raise OutputPathError(f"output path {str(path)!r} exists and is not a regular file")
    ancestor = path.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputPathError(
            f"output path {str(path)!r} cannot be created: {str(ancestor)!r} is a file, not a directory"
        )
    if ancestor == path.parent:
        try:
            _probe(ancestor, path.name)
        except OSError as exc:
            raise OutputPathError(f"output path {str(path)!r} is not writable: {exc}") from exc
    elif not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputPathError(
            f"output path {str(path)!r} cannot be created: {str(ancestor)!r} is not writable"
        )
    return path


#: Errors of ``O_TMPFILE`` that say the folder is not writable (the others: not supported there).
_NOT_WRITABLE = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT}


def _probe(folder: Path, name: str) -> None:
    """Create and remove a file in ``folder``, leaving no file behind even on a signal.

    A real file, because ``os.access`` says yes to root even on a read-only
    mount.  Where the OS allows it the file has no name at all
    (``O_TMPFILE``: nothing to leave, whatever kills the process); elsewhere
    a named ``.NAME.*.probe`` is created and removed with SIGINT and SIGTERM
    held back (``_interrupts_held``), so they arrive once it is gone.

    Raises:
        OSError: the folder is not writable.
    """
    flag = getattr(os, "O_TMPFILE", 0)
    if flag:
        try:
            os.close(os.open(folder, flag | os.O_WRONLY, 0o600))
            return
        except OSError as exc:
            if exc.errno in _NOT_WRITABLE:
                raise
            # Not supported by this file system: fall back to a named file.
    with _interrupts_held():
        fd, probe = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".probe")
        try:
            os.close(fd)
        finally:
            os.unlink(probe)


def _raise_terminated(signum, frame):
    raise SystemExit(128 + signum)


@contextlib.contextmanager
def sigterm_as_exit():
    """Within the block, SIGTERM raises ``SystemExit(143)`` instead of killing
    the process outright, so ``finally``/``except`` clean-up runs (as it does
    for Ctrl-C's KeyboardInterrupt); the process then exits with status 143,
    the one a shell reports for a death by SIGTERM (128 + 15).

    Only a default SIGTERM disposition is replaced, and only in the main
    thread (the one Python delivers signals to); a handler the program
    installed itself, or an ignored SIGTERM, is left alone.  The previous
    disposition is restored on leaving the block.
    """
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextlib.contextmanager
def _interrupts_held():
    """Hold SIGINT and SIGTERM back (they stay pending) within the block, where the OS allows it."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _write_bytes(f, data: bytes) -> None:
    """Write ``data`` to the open file ``f`` (a seam for tests that fail midway)."""
    f.write(data)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see ``atomic_write``)."""
    return atomic_write(path, lambda f: _write_bytes(f, text.encode("utf-8")))


def atomic_write(path: str | Path, write) -> Path:
    """Call ``write(f)`` on a binary temporary file, then ``os.replace`` it onto ``path``.

    Parent folders are created.  On any exception, KeyboardInterrupt included,
    and on SIGTERM (see ``sigterm_as_exit``), the temporary file is removed
    and ``path`` is left as it was.

    Args:
        path: the output file.
        write: a callable taking the open binary file.

    Returns:
        ``path`` as an absolute ``Path``.

    Raises:
        OutputPathError: ``path`` cannot be written (see ``check_writable``).
    """
    path = check_writable(path)
    tmp = None
    with sigterm_as_exit():
        try:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                # Ctrl-C and SIGTERM wait until the new file's name is held, so that it can be removed.
                with _interrupts_held():
                    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            except OSError as exc:
                raise OutputPathError(f"output path {str(path)!r} is not writable: {exc}") from exc
            with os.fdopen(fd, "wb") as f:
                # mkstemp makes the file private (0600); outputs are for sharing.
                os.fchmod(f.fileno(), path.stat().st_mode & 0o777 if path.exists() else 0o644)
                write(f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)
            raise
    return path


__all__ = ["atomic_write", "atomic_write_text", "check_writable", "sigterm_as_exit"]
