"""Screenshots of Meshcat replays in headless Chromium, for the README gallery.

    python scripts/screenshot.py REPLAY.html SHOT.png [REPLAY.html SHOT.png ...]

Each replay is opened in its own headless Chromium (fresh profile, no GPU
but SwiftShader WebGL, every request sent to a dead proxy, so a replay that
renders here needs no network) and captured once Meshcat has loaded its
scene and played its animation to the end: the screenshot shows where the
run ended, goal marker included.  The Chromium driver is the one the replay
tests use (tests/browser.py: DevTools over a pipe, flags --headless
--no-sandbox --disable-gpu --disable-background-networking
--disable-component-update --no-first-run, a fresh --user-data-dir).

Exit status 0 when every screenshot was written; 1 when one failed (no
Chromium, a JavaScript error, a request for the network, or a page that
never became ready); 2 for a usage error.  A PNG is replaced only by a
complete new one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from armstack.experiments import cli
from armstack.models.files import atomic_write, check_writable

ROOT = Path(__file__).resolve().parents[1]


def _browser():
    sys.path.insert(0, str(ROOT / "tests"))
    try:
        import browser
    finally:
        sys.path.pop(0)
    return browser


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    parser.add_argument("pairs", nargs="+", metavar="HTML PNG", help="replay file and the PNG to write, in pairs")
    parser.add_argument("--size", type=cli.count(64, 10_000), nargs=2, default=(800, 600), metavar=("W", "H"),
                        help="viewport in pixels")
    parser.add_argument("--wait", type=cli.positive_float(at_most=cli.MAX_SECONDS_WAIT), default=60.0,
                        help="seconds a replay may take to load and play")
    args = parser.parse_args(argv)
    if len(args.pairs) % 2:
        parser.error(f"expected HTML PNG pairs, got an odd number of paths: {args.pairs!r}")
    pairs = list(zip(args.pairs[::2], args.pairs[1::2]))
    for html, png in pairs:
        if not Path(html).is_file():
            parser.error(f"replay {html!r} not found; expected an HTML file written by a task's --html")
        if not png.endswith(".png"):
            parser.error(f"screenshot {png!r}: expected a .png path")
        check_writable(png)
    browser = _browser()
    if browser.chromium() is None:
        print(f"no Chromium: none of {browser.CHROMIUM_CANDIDATES} is installed (`make browser`)", file=sys.stderr)
        return 1
    failed = 0
    for html, png in pairs:
        tmp = Path(png).with_name(f".{Path(png).name}.shot.png")
        try:
            shot = browser.screenshot(html, tmp, size=tuple(args.size), wait_ms=int(1000 * args.wait))
            problems = [f"requested {list(shot.external_requests)}"] * bool(shot.external_requests) + \
                       [f"JavaScript errors {list(shot.errors)}"] * bool(shot.errors)
            if problems:
                raise RuntimeError("; ".join(problems))
            data = tmp.read_bytes()
            atomic_write(png, lambda f: f.write(data))
            print(f"wrote screenshot: {png} (ready after {shot.ready_s:.1f} s)")
        except Exception as exc:  # noqa: BLE001 - reported per replay, exit status 1
            failed += 1
            print(f"screenshot of {html} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        finally:
            tmp.unlink(missing_ok=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
