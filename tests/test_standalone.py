"""The project runs on its own: a copy of the repository with no ``shared/``
folder beside it solves its shipped problem specs and passes the tests that
read them, importing ``armstack`` from the copy."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# The tests that read the shipped specs: the spec solves and checks of the
# iLQR suite, the bad-spec cases, and solve.py / bench_ilqr.py.
SPEC_TESTS = [
    "tests/stack/test_ilqr.py",
    "tests/scripts/test_scripts.py::test_solve_prints_the_promised_json",
    "tests/scripts/test_scripts.py::test_bench_ilqr_without_crocoddyl",
]


# Left out when the checkout is not a git repository (then git cannot say what is tracked).
_UNTRACKED = {".git", ".venv", ".venv-crocoddyl", "out", "__pycache__", ".pytest_cache", ".hypothesis", "build"}


def _source_files() -> list[str]:
    """The checkout's files (as the working tree has them), relative to its root."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True)
    if listed.returncode == 0:
        return [rel for rel in listed.stdout.decode().split("\0") if rel]
    return [str(p.relative_to(ROOT)) for p in ROOT.rglob("*")
            if p.is_file() and not _UNTRACKED & set(p.relative_to(ROOT).parts)]


def _copy_repo(dest: Path) -> Path:
    """The checkout's source files copied to ``dest/repo``."""
    repo = dest / "repo"
    for rel in _source_files():
        src = ROOT / rel
        if src.is_file():
            (repo / rel).parent.mkdir(parents=True, exist_ok=True)
            (repo / rel).write_bytes(src.read_bytes())
    return repo


def _seed_numba_cache(repo: Path) -> int:
    """The checkout's numba cache (``__pycache__/*.nbi, *.nbc`` beside the kernels'
    modules, as ``make install`` fills it) copied beside the copy's modules; returns
    the number of files copied.  numba keys an entry on the source's contents (and
    ``models._jit`` on the shared numerics'), so the copy loads the kernels instead
    of compiling them again; an entry that does not match is compiled, as without
    it.  Compiling into an empty cache is tests/scripts/test_solve_compile.py's."""
    copied = 0
    for cached in [*ROOT.glob("*/__pycache__/*.nb[ic]"), *ROOT.glob("*/*/__pycache__/*.nb[ic]")]:
        rel = cached.relative_to(ROOT)
        if (repo / rel.parent.parent).is_dir():
            (repo / rel).parent.mkdir(exist_ok=True)
            (repo / rel).write_bytes(cached.read_bytes())
            copied += 1
    return copied


@pytest.mark.slow
def test_copy_without_shared_runs_its_spec_tests(tmp_path):
    repo = _copy_repo(tmp_path)
    assert not (repo.parent / "shared").exists()
    _seed_numba_cache(repo)
    env = dict(os.environ, PYTHONPATH=str(repo))
    env.pop("NUMBA_CACHE_DIR", None)  # the copy's cache: its own __pycache__ folders
    probe = "import armstack.problems as p, armstack.stack as s; print(p.SPEC_DIR, s.__file__)"
    where = subprocess.run([sys.executable, "-c", probe], cwd=repo, env=env, capture_output=True, text=True,
                           check=True).stdout.strip()
    spec_dir, stack_init = map(Path, where.split())
    assert spec_dir == repo / "problems" and stack_init == repo / "stack" / "__init__.py", where
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *SPEC_TESTS],
                         cwd=repo, env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert " passed" in out.stdout and "error" not in out.stdout.splitlines()[-1], out.stdout[-1000:]
