"""Task runs that several tests check, each command line run once per test session.

``task_run(tmp_path_factory, "shelf.py", "--duration", "3.0")`` runs
``scripts/shelf.py`` with those arguments and its replay, plot and JSON written
to a folder of the session (``--html``, ``--plot``, ``--json``), or, when a test
of this session (on any pytest-xdist worker) already ran the same command line,
returns that run: its exit status, stdout, stderr and the three files.  A file
lock per command line makes a second worker wait for the first rather than run
it again.  The files are shared: tests read them, never change them.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from script_runs import run_python

ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = {"html": "html", "plot": "png", "json": "json"}


@dataclass(frozen=True)
class TaskRun:
    """One run of a task script: exit status, output and the files it wrote
    (``paths["html"]``, ``["plot"]``, ``["json"]``)."""

    returncode: int
    stdout: str
    stderr: str
    paths: dict


def _session_folder(tmp_path_factory) -> Path:
    """A folder every worker of this test session shares (and no other session does)."""
    base = Path(tmp_path_factory.getbasetemp())
    return (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "task_runs"


def task_run(tmp_path_factory, script: str, *args: str, timeout: float = 600) -> TaskRun:
    """``scripts/<script> *args`` with its three outputs in a session folder, run once a session."""
    key = hashlib.sha1(json.dumps([script, *args]).encode()).hexdigest()[:16]
    folder = _session_folder(tmp_path_factory)
    folder.mkdir(parents=True, exist_ok=True)
    run_dir = folder / f"{Path(script).stem}-{key}"
    paths = {kind: run_dir / f"{Path(script).stem}.{ext}" for kind, ext in OUTPUTS.items()}
    record = run_dir / "run.json"
    with open(folder / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not record.exists():
            run_dir.mkdir(exist_ok=True)
            outputs = (a for kind, path in paths.items() for a in (f"--{kind}", path))
            out = run_python([ROOT / "scripts" / script, *args, *outputs], timeout=timeout, cwd=ROOT)
            record.write_text(json.dumps({"returncode": out.returncode, "stdout": out.stdout, "stderr": out.stderr}))
    done = json.loads(record.read_text())
    return TaskRun(done["returncode"], done["stdout"], done["stderr"], paths)
