"""Every task's replay shows the arm from its first frame to its last.

Each task runs with short settings and writes its replay; headless Chromium
(network off, tests/browser.py) loads it and is captured with the animation
sought to its last frame and then to t = 0, its first -- each time
once with the arm and once with the arm's geometry hidden, so the pixels that
differ are the arm's.  The camera is framed on the volume the run sweeps
(``systems.replay.frame_run``), so the arm is in view, off the window's edges
and not a speck, in both.
"""

import numpy as np
import pytest
from task_runs import task_run

pytestmark = [pytest.mark.drake, pytest.mark.browser, pytest.mark.slow]

WINDOW = (800, 600)
# Short runs of every task that writes a replay: the runs the tasks' own tests
# check (test_scripts.py, test_shelf.py, test_track.py, test_avoid.py, and
# test_readme.py the defaults of avoid and shelf), shared with them
# (tests/task_runs.py: one run a session).
TASKS = {
    "acrobot": ["--hold", "0.5", "--no-progress"],
    "swingup": ["--no-progress"],
    "reach": ["--duration", "1.5"],
    "avoid": [],  # the README's runs, as test_readme.py checks them
    "shelf": [],
    "track": ["--duration", "2.5"],
    "layered": ["--duration", "0.6", "--mpc-backend", "osqp"],
    "hold": ["--duration", "1.5", "--pulse-start", "0.6"],
}
# The least fraction of the window the arm covers: the pendulums are thin rods
# (about 0.2-0.4 % of an 800 x 600 view even when framed), the 6-7 joint arms
# solid links (1-8 %).
MIN_COVER = {"acrobot": 0.001, "swingup": 0.001}
MIN_COVER_ARM = 0.005
# A pixel belongs to the arm when some channel differs by more than this (of 255)
# between the view with the arm and the same view with the arm hidden.
PIXEL_TOLERANCE = 24
# Two animation frames and a little more: the viewer has drawn what was set.
_DRAWN = "new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => setTimeout(r, 100))))"


def _run(js: str) -> str:
    return f"(async () => {{ {js}; viewer.set_dirty(); await {_DRAWN}; return true; }})()"


def _show_arm(visible: bool) -> str:
    return _run(f'viewer.scene_tree.find(["drake", "visualizer"]).object.visible = {str(visible).lower()}')


def _load_rgb(path):
    from PIL import Image

    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"), dtype=np.int16)


@pytest.fixture(scope="module")
def browser():
    import browser as helper

    if helper.chromium() is None:
        pytest.skip(f"chromium not available: none of {helper.CHROMIUM_CANDIDATES} is installed (`make browser`)")
    return helper


@pytest.mark.parametrize("task", list(TASKS))
def test_task_replay_shows_the_arm_at_the_first_and_the_last_frame(task, browser, tmp_path, tmp_path_factory):
    out = task_run(tmp_path_factory, f"{task}.py", *TASKS[task])
    assert out.returncode == 0, f"{task}: {out.stdout}\n{out.stderr}"
    html = out.paths["html"]
    shots = {}
    with browser.open_page(size=WINDOW) as page:
        page.open(html)
        # Loaded; the animation is paused and sought to its end rather than played there (the same
        # pixels: compared on the reach and swing-up replays; tests/systems/test_replay.py plays them).
        page.wait_for(browser.MESHCAT_LOADED, timeout_s=60)
        for when, seek in (("last", "viewer.animator.pause(); viewer.animator.seek(viewer.animator.duration)"),
                           ("first", "viewer.animator.seek(0)")):
            page.evaluate(_run(seek))
            for visible in (True, False):
                page.evaluate(_show_arm(visible))
                shots[when, visible] = page.screenshot(tmp_path / f"{task}_{when}{'' if visible else '_hidden'}.png")
        assert not page.errors, f"{task}: JavaScript errors {page.errors}"
        assert not [u for u in page.requests if not u.startswith(browser.LOCAL_SCHEMES)], page.requests
    least = MIN_COVER.get(task, MIN_COVER_ARM)
    for when in ("last", "first"):
        with_arm, without = _load_rgb(shots[when, True]), _load_rgb(shots[when, False])
        arm = np.abs(with_arm - without).max(axis=2) > PIXEL_TOLERANCE
        where = f"{task}, {when} frame: see {shots[when, True]}"
        assert arm.mean() > least, f"{where}: the arm covers {arm.mean():.2%} of the view, expected > {least:.1%}"
        rows, cols = np.nonzero(arm)
        height, width = arm.shape
        assert rows.min() > 2 and cols.min() > 2 and rows.max() < height - 3 and cols.max() < width - 3, (
            f"{where}: the arm is cut off (rows {rows.min()}-{rows.max()}, cols {cols.min()}-{cols.max()})")
        extent = max(np.ptp(rows), np.ptp(cols))
        assert extent > 0.15 * min(height, width), f"{where}: the arm is a speck ({extent} px across)"
