"""The README's comparison tables are what scripts/compare.py prints at the
committed options (`make readme` regenerates them): seeded metrics exactly,
timing columns excluded."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TIMING_COLUMNS = 2  # step ms (med), step ms (p99): the last two columns


def _tables(text: str) -> dict:
    """{task heading: [row cells without the timing columns]}."""
    tables, task = {}, None
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("**") and line.endswith("**"):
            task = line.strip("*")
            tables[task] = []
        elif task and line.startswith("| ") and not line.startswith("| controller"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            tables[task].append(cells[:-TIMING_COLUMNS])
    return tables


@pytest.mark.drake
def test_readme_tables_match_compare(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import compare
    finally:
        sys.path.pop(0)
    committed = _tables(compare.readme_block((ROOT / "README.md").read_text()))
    assert set(committed) == {"hold_pulse (ur5)", "joint_reach (ur5)", "ee_reach (ur5)", "sine_tracking (ur5)",
                              "pendulum (double_pendulum)"}
    md = tmp_path / "c.md"
    # The first two tasks in the committed order (joint_reach draws the seeded goal after hold_pulse).
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "compare.py"), "--tasks", "hold_pulse",
                          "joint_reach", "--md", str(md), "--json", "", "--plot", "", "--no-progress"],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode in (0, 1), out.stderr
    fresh = _tables(md.read_text())
    for task, rows in fresh.items():
        assert committed[task] == rows, f"README table {task!r} is stale: run `make readme`"
