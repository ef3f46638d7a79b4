"""Script runs for the tests: ``python scripts/X.py ARGS`` in a process of its own,
without paying the interpreter's imports again for each run.

``run_python([path, *args], cwd=..., timeout=...)`` returns what
``subprocess.run([sys.executable, path, *args], capture_output=True, text=True,
...)`` returns: the exit status, stdout and stderr of a process that ran the
script as ``__main__`` from its first line.  The process is forked from a
server started once per test process (this file, run as a script), which has
imported armstack's packages and loaded the compiled kernels from numba's
cache: pydrake, numba, scipy and Pinocchio are imported, and the kernels
linked, once instead of once per run (1-2 s of every run on this project's
machines, where a usage error then takes 0.1 s).  The fork gets the caller's
working directory, environment and argv, its stdin is /dev/null, and it exits
as ``python script.py`` does (an exception's traceback on stderr and status 1,
``sys.exit``'s status, the atexit handlers run).

What a fork cannot show is what a process prints while those packages import
or the kernels load: the server refuses to start if importing armstack or
loading the kernels from the cache prints anything, and where the cache lacks
kernels it compiles them into it and starts again, so that its forks are
processes started after the cache was filled (loading from the cache and the
compile notice are tested in real processes: tests/stack/test_compiled_kernels.py,
tests/scripts/test_solve_compile.py).
A run falls back to a real subprocess when the caller's environment is not the
one the server started with (a test that sets variables), for anything but a
``.py`` file, and for every run when ``ARMSTACK_TEST_SUBPROCESS=1``.
"""

from __future__ import annotations

import json
import os
import selectors
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

# What the task and benchmark scripts import from armstack (their own imports run in each fork).
PRELOAD = ("armstack", "armstack.models", "armstack.stack", "armstack.systems", "armstack.experiments.catalogue",
           "armstack.experiments.report", "armstack.experiments.tasks", "armstack.experiments.campaign",
           "armstack.experiments.cli", "armstack.problems")
ALWAYS_SUBPROCESS = "ARMSTACK_TEST_SUBPROCESS"
# Set by pytest for each test; no import reads it (a fork gets the caller's value).
PER_TEST = ("PYTEST_CURRENT_TEST",)


def _environment() -> dict:
    """This process's environment as imports see it (PER_TEST left out)."""
    return {k: v for k, v in os.environ.items() if k not in PER_TEST}


# ---------------------------------------------------------------------------
# The caller's side (a test process)
# ---------------------------------------------------------------------------

class _Server:
    """The forking server of this test process: started at its first run, stopped at exit."""

    def __init__(self):
        self.env = _environment()
        self.lock = threading.Lock()  # one run at a time (a test's threads may share the server)
        self.log = tempfile.NamedTemporaryFile(prefix="script-server-", suffix=".log", delete=False)
        self.proc = subprocess.Popen([sys.executable, __file__], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self.log, bufsize=0, cwd=Path(__file__).parent)
        ready = self._line(timeout=900)
        if ready != {"ready": True}:
            self.proc.kill()
            raise RuntimeError(f"the script server did not start: {ready!r}; it printed: "
                               f"{Path(self.log.name).read_text()!r}")

    def _line(self, timeout):
        """The server's next reply (a JSON line), or None after ``timeout`` s."""
        data = b""
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            while not data.endswith(b"\n"):
                if not sel.select(timeout):
                    return None
                chunk = self.proc.stdout.read(1)
                if not chunk:
                    raise RuntimeError(f"the script server exited: {Path(self.log.name).read_text()}")
                data += chunk
        return json.loads(data)

    def run(self, argv, cwd, timeout):
        with self.lock, tempfile.TemporaryDirectory(prefix="script-run-") as tmp:
            out, err = Path(tmp, "stdout"), Path(tmp, "stderr")
            request = {"argv": [str(a) for a in argv], "cwd": str(cwd), "env": dict(os.environ), "stdout": str(out),
                       "stderr": str(err)}
            self.proc.stdin.write((json.dumps(request) + "\n").encode())
            pid = self._line(timeout=60)["pid"]
            done = self._line(timeout=timeout)
            if done is None:
                os.kill(pid, 9)
                self._line(timeout=60)
                raise subprocess.TimeoutExpired([sys.executable, *request["argv"]], timeout, out.read_text(),
                                                err.read_text())
            return subprocess.CompletedProcess([sys.executable, *request["argv"]], done["status"], out.read_text(),
                                               err.read_text())

    def stop(self):
        self.proc.stdin.close()
        self.proc.wait(timeout=60)
        os.unlink(self.log.name)


_server: _Server | None = None


def run_python(argv, *, cwd=None, timeout: float = 300) -> subprocess.CompletedProcess:
    """``subprocess.run([sys.executable, *argv], capture_output=True, text=True, cwd=cwd,
    timeout=timeout)`` for ``argv[0]`` a Python file, forked from this process's server."""
    global _server
    argv = [str(a) for a in argv]
    forkable = argv[0].endswith(".py") and os.environ.get(ALWAYS_SUBPROCESS) != "1"
    if forkable and _server is None:
        import atexit
        _server = _Server()
        atexit.register(_server.stop)
    if not forkable or _environment() != _server.env:
        return subprocess.run([sys.executable, *argv], capture_output=True, text=True, cwd=cwd, timeout=timeout)
    return _server.run(argv, Path(os.getcwd() if cwd is None else cwd).resolve(), timeout)


# ---------------------------------------------------------------------------
# The server's side
# ---------------------------------------------------------------------------

def _serve():
    """Import PRELOAD and load the kernels, then fork a child per request; return the request in the child."""
    import importlib
    printed = os.fstat(2).st_size  # stderr: the server's log file
    for name in PRELOAD:
        importlib.import_module(name)
    reply = sys.stdout.buffer

    def send(message):
        reply.write((json.dumps(message) + "\n").encode())
        reply.flush()

    sys.stderr.flush()
    if os.fstat(2).st_size != printed:
        send({"error": "importing armstack printed something"})
        sys.exit(1)
    from armstack.models import _jit
    from armstack.models._signatures import SIGNATURES
    _jit.warm(list(SIGNATURES))
    if _jit.compile_seconds() > 0:
        # The cache lacked kernels, now compiled into it: start again and load them
        # from it, so that no fork inherits this process's compile time.
        if "--again" in sys.argv:
            send({"error": "the kernels compiled again: numba's cache does not keep them"})
            sys.exit(1)
        sys.stderr.flush()
        os.execv(sys.executable, [sys.executable, __file__, "--again"])
    sys.stderr.flush()
    if os.fstat(2).st_size != printed:
        send({"error": "loading the kernels from the cache printed something"})
        sys.exit(1)
    import gc
    gc.freeze()  # the preloaded objects: never collected, not even at a fork's exit (0.1 s of each)
    send({"ready": True})
    for line in sys.stdin.buffer:
        request = json.loads(line)
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            return request
        send({"pid": pid})
        _, status = os.waitpid(pid, 0)
        send({"status": os.waitstatus_to_exitcode(status)})
    sys.exit(0)


def _become(request):
    """Turn this fork into ``python argv[0] argv[1:]`` run in request['cwd']."""
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    for fd, path, flags in ((0, os.devnull, os.O_RDONLY), (1, request["stdout"], os.O_WRONLY | os.O_CREAT),
                            (2, request["stderr"], os.O_WRONLY | os.O_CREAT)):
        opened = os.open(path, flags)
        os.dup2(opened, fd)
        os.close(opened)
    script = request["argv"][0]
    sys.argv = request["argv"]
    sys.path[0] = os.path.dirname(os.path.abspath(script))


if __name__ == "__main__":
    _become(_serve())
    import runpy
    runpy.run_path(sys.argv[0], run_name="__main__")
