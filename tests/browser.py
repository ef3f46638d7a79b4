"""Headless Chromium for tests: render a local HTML page with the network cut off.

Each page gets its own Chromium, with a fresh profile, driven over the DevTools
protocol on a pipe (``--remote-debugging-pipe``: JSON messages ending in NUL,
commands to Chromium's fd 3, answers from its fd 4), so a test can wait until
the page is *ready* (a JavaScript condition, e.g. ``MESHCAT_READY``: Meshcat's
scene loaded and its animation finished) before taking the screenshot, and
learns which URLs the page requested and which JavaScript errors it raised.
(``--screenshot`` alone fires at the load event, before Meshcat has handled
the scene; adding ``--virtual-time-budget`` hung about one run in three with
Chromium 156.)

No network: every request goes to a proxy at 127.0.0.1:9 (the discard port,
where nothing listens), loopback included (``<-loopback>``), so any fetch of
an http(s) URL fails; a page that renders here needs no network.  WebGL runs
on SwiftShader, Chromium's CPU renderer (``--use-angle=swiftshader
--enable-unsafe-swiftshader``; without the latter Chromium 156 falls back to
it with a deprecation error, and later versions refuse).

``chromium()`` returns the executable or None; tests skip, saying why, when it
is None.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import signal
import subprocess
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "chromium", "chromium-browser")

# Flags of every run: headless, no GPU but SwiftShader WebGL, no background
# traffic (updates, sync, QUIC), and every request through a dead proxy.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-default-apps",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
    "--no-default-browser-check",
    "--hide-scrollbars",
    "--proxy-server=127.0.0.1:9",
    "--proxy-bypass-list=<-loopback>",
)

# URL schemes a page may load without the network.
LOCAL_SCHEMES = ("file:", "data:", "blob:", "about:")

# True once Meshcat's scene has stopped changing (same meshes and vertices for 5
# polls in a row, 0.5 s at the default poll) and CONDITION holds: for
# MESHCAT_READY, no animation is playing.
_SCENE_STABLE = """(() => {
  if (document.readyState !== "complete" || typeof viewer === "undefined") return false;
  let meshes = 0, vertices = 0;
  viewer.scene.traverse(o => {
    if (o.isMesh) { meshes++; vertices += o.geometry?.attributes?.position?.count ?? 0; }
  });
  const key = `${meshes}/${vertices}/${viewer.animator.duration}`;
  const w = (window.__armstack_ready ??= {key: null, same: 0});
  w.same = key === w.key ? w.same + 1 : 0;
  w.key = key;
  return w.same >= 5 && CONDITION;
})()"""
MESHCAT_READY = _SCENE_STABLE.replace("CONDITION", "!viewer.animator.playing")
# The same, with the recording's animation loaded (playing or not): a test that seeks
# it (``viewer.animator.pause(); viewer.animator.seek(t)``) need not wait for it to play.
MESHCAT_LOADED = _SCENE_STABLE.replace("CONDITION", "viewer.animator.duration > 0")


def chromium() -> str | None:
    """Path of the Chromium executable, or None when none is installed."""
    for name in CHROMIUM_CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


class BrowserError(RuntimeError):
    """Chromium failed, timed out, or a page never became ready."""


@dataclass(frozen=True)
class Screenshot:
    """What ``screenshot`` saw.

    Attributes:
        png: the PNG written.
        requests: every URL the page requested, in order.
        errors: uncaught JavaScript exceptions and console errors.
        ready_s: seconds from navigation until the page was ready.
    """

    png: Path
    requests: tuple[str, ...]
    errors: tuple[str, ...]
    ready_s: float

    @property
    def external_requests(self) -> tuple[str, ...]:
        """Requested URLs that would need the network (not file:, data:, blob:, about:)."""
        return tuple(u for u in self.requests if not u.startswith(LOCAL_SCHEMES))


def _high_fd(fd: int) -> int:
    """``fd`` moved to a number >= 10 (close-on-exec), so it cannot collide with 3 or 4."""
    high = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
    os.close(fd)
    return high


class Page:
    """One headless Chromium showing one page, driven over the DevTools pipe.

    Use through ``open_page``.  ``requests`` and ``errors`` collect what the
    page requested and raised.
    """

    def __init__(self, *, size: tuple[int, int], timeout_s: float):
        exe = chromium()
        if exe is None:
            raise FileNotFoundError(f"no Chromium executable among {CHROMIUM_CANDIDATES}")
        self.size = (int(size[0]), int(size[1]))
        self.timeout_s = timeout_s
        self.requests: list[str] = []
        self.errors: list[str] = []
        self._buffer = b""
        self._next_id = 0
        self._profile = tempfile.mkdtemp(prefix="armstack-chromium-")
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()
        to_chrome_r, from_chrome_w = _high_fd(to_chrome_r), _high_fd(from_chrome_w)
        flags = [
            *CHROMIUM_FLAGS,
            f"--user-data-dir={self._profile}",
            f"--window-size={self.size[0]},{self.size[1]}",
            "--remote-debugging-pipe",
            "about:blank",
        ]
        # bash puts the pipe ends on the fds Chromium expects (3: commands, 4: answers).
        script = f'exec "$@" 3<&{to_chrome_r} 4>&{from_chrome_w} {to_chrome_r}<&- {from_chrome_w}>&-'
        self._stderr = tempfile.TemporaryFile()
        try:
            self._proc = subprocess.Popen(
                ["/bin/bash", "-c", script, "bash", exe, *flags],
                pass_fds=(to_chrome_r, from_chrome_w),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=self._stderr,
                start_new_session=True,  # its own process group, ended as one in close()
            )
        finally:
            os.close(to_chrome_r)
            os.close(from_chrome_w)
        try:
            targets = self._call("Target.getTargets")["targetInfos"]
            page = next(t for t in targets if t["type"] == "page")
            attached = self._call("Target.attachToTarget", {"targetId": page["targetId"], "flatten": True})
            self._session = attached["sessionId"]
            for domain in ("Page", "Runtime", "Network", "Log"):
                self._call(f"{domain}.enable", session=True)
            self._call(
                "Emulation.setDeviceMetricsOverride",
                {"width": self.size[0], "height": self.size[1], "deviceScaleFactor": 1, "mobile": False},
                session=True,
            )
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ protocol
    def _stderr_tail(self) -> str:
        self._stderr.seek(0)
        lines = self._stderr.read().decode(errors="replace").splitlines()
        return "\n".join(line for line in lines if "dbus" not in line)[-2000:]

    def _receive(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self._from_chrome], [], [], max(0.0, left))
            if not ready:
                raise BrowserError(f"chromium did not answer in time; its stderr:\n{self._stderr_tail()}")
            chunk = os.read(self._from_chrome, 1 << 20)
            if not chunk:
                raise BrowserError(f"chromium closed the DevTools pipe; its stderr:\n{self._stderr_tail()}")
            self._buffer += chunk
        message, _, self._buffer = self._buffer.partition(b"\0")
        return json.loads(message)

    def _event(self, message: dict) -> None:
        method, params = message.get("method"), message.get("params", {})
        if method == "Network.requestWillBeSent":
            self.requests.append(params["request"]["url"])
        elif method == "Runtime.exceptionThrown":
            details = params["exceptionDetails"]
            self.errors.append(details.get("exception", {}).get("description") or details.get("text", ""))
        elif method == "Runtime.consoleAPICalled" and params.get("type") == "error":
            args = params["args"]
            self.errors.append(" ".join(str(a.get("value", a.get("description", ""))) for a in args))
        elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
            self.errors.append(params["entry"].get("text", ""))

    def _call(self, method: str, params: dict | None = None, *, session: bool = False, timeout_s=None):
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = self._session
        data = json.dumps(message).encode() + b"\0"
        while data:
            data = data[os.write(self._to_chrome, data) :]
        deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        while True:
            answer = self._receive(deadline)
            if answer.get("id") == message["id"]:
                if "error" in answer:
                    raise BrowserError(f"{method}: {answer['error']}")
                return answer.get("result", {})
            self._event(answer)

    # ----------------------------------------------------------------- use
    def open(self, html_path: str | Path) -> None:
        """Navigate to the local file ``html_path`` and wait for its load event."""
        html_path = Path(html_path).resolve()
        if not html_path.is_file():
            raise FileNotFoundError(f"no such page: {str(html_path)!r}")
        self.requests.clear()
        self.errors.clear()
        result = self._call("Page.navigate", {"url": html_path.as_uri()}, session=True)
        if result.get("errorText"):
            raise BrowserError(f"cannot open {html_path}: {result['errorText']}")
        deadline = time.monotonic() + self.timeout_s
        while True:
            message = self._receive(deadline)
            self._event(message)
            if message.get("method") == "Page.loadEventFired":
                return

    def evaluate(self, expression: str):
        """The JSON value of the JavaScript ``expression`` in the page (promises awaited)."""
        result = self._call(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True, "awaitPromise": True},
            session=True,
        )
        if "exceptionDetails" in result:
            raise BrowserError(f"{expression[:80]!r} raised: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    def wait_for(self, expression: str, *, timeout_s: float, poll_s: float = 0.1) -> float:
        """Poll ``expression`` until it is true; returns the seconds waited.

        Raises:
            BrowserError: still false after ``timeout_s``.
        """
        start = time.monotonic()
        while not self.evaluate(expression):
            if time.monotonic() - start > timeout_s:
                raise BrowserError(f"page not ready after {timeout_s} s: {expression[:80]!r}")
            time.sleep(poll_s)
        return time.monotonic() - start

    def screenshot(self, png_path: str | Path) -> Path:
        """Save what the page shows now as a PNG; returns its path."""
        data = self._call("Page.captureScreenshot", {"format": "png"}, session=True)["data"]
        png_path = Path(png_path)
        png_path.write_bytes(base64.b64decode(data))
        return png_path

    def close(self) -> None:
        """End Chromium (its whole process group) and remove its profile."""
        proc = getattr(self, "_proc", None)
        if proc is not None and proc.poll() is None:
            try:
                self._call("Browser.close", timeout_s=5.0)
            except (BrowserError, OSError):
                pass
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5.0)
        for fd in (self._to_chrome, self._from_chrome):
            try:
                os.close(fd)
            except OSError:
                pass
        self._stderr.close()
        shutil.rmtree(self._profile, ignore_errors=True)


@contextmanager
def open_page(*, size: tuple[int, int] = (800, 600), timeout_s: float = 60.0):
    """A ``Page`` in a fresh headless Chromium, closed on exit.

    Args:
        size: (width, height) of the viewport in pixels.
        timeout_s: limit of each DevTools call and of loading a page (s).
    """
    page = Page(size=size, timeout_s=timeout_s)
    try:
        yield page
    finally:
        page.close()


def screenshot(
    html_path: str | Path,
    png_path: str | Path,
    *,
    size: tuple[int, int] = (800, 600),
    wait_ms: int = 30_000,
    ready: str = MESHCAT_READY,
) -> Screenshot:
    """Render ``html_path`` in headless Chromium and save a PNG once it is ready.

    Args:
        html_path: the local HTML file.
        png_path: the PNG to write (overwritten).
        size: (width, height) of the viewport in pixels.
        wait_ms: how long the page may take to become ready (ms).
        ready: JavaScript condition that says the page is ready (default:
            ``MESHCAT_READY``).

    Returns:
        A ``Screenshot`` with the PNG path, the requested URLs and the errors.

    Raises:
        FileNotFoundError: no Chromium, or no such page.
        BrowserError: Chromium failed, or the page did not become ready in time.
    """
    with open_page(size=size, timeout_s=max(30.0, wait_ms / 1000)) as page:
        start = time.monotonic()
        page.open(html_path)
        page.wait_for(ready, timeout_s=wait_ms / 1000)
        ready_s = time.monotonic() - start
        png = page.screenshot(png_path)
        return Screenshot(png, tuple(page.requests), tuple(page.errors), ready_s)
