"""Progress of long loops: a tqdm bar on a terminal, plain lines elsewhere.

``progress_bar(total, desc)`` gives an object with tqdm's ``update``,
``set_postfix``, ``reset`` and ``close`` (and the context-manager protocol).
Where stderr is a terminal it is a tqdm bar; where it is not (a pipe, a log
file, CI), tqdm would stay silent, so the bar prints a plain line to stderr
at most every ``interval`` seconds (5 by default), and one when the loop
ends if it ran that long::

    runs: 120/480 (25 %), 61 s elapsed, about 183 s left

Every layer may use it; it needs only tqdm, imported for a terminal.
"""

from __future__ import annotations

import sys
import time

__all__ = ["LineProgress", "progress_bar"]

#: Seconds between two plain progress lines.
INTERVAL_S = 5.0


class LineProgress:
    """The bar off a terminal: ``desc: done/total (pct), elapsed, left`` on
    ``stream``, at most every ``interval`` seconds (the first line after
    ``interval`` seconds), and a last line on ``close`` when any was printed
    or the loop took at least ``interval`` (unless the last line printed
    already gave the final count)."""

    def __init__(self, total: int | None, desc: str = "", *, interval: float = INTERVAL_S, stream=None,
                 clock=time.monotonic):
        self.total, self.desc, self.interval = total, desc, float(interval)
        self.stream = sys.stderr if stream is None else stream
        self.clock = clock
        self.n, self.postfix, self.printed, self.closed = 0, "", 0, False
        self.shown = None  # the count of the last line printed
        self.start = self.last = clock()

    def line(self) -> str:
        elapsed = self.clock() - self.start
        done = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        text = f"{self.desc + ': ' if self.desc else ''}{done}"
        if self.total:
            text += f" ({100 * self.n / self.total:.0f} %)"
        text += f", {elapsed:.0f} s elapsed"
        if self.total and 0 < self.n < self.total:
            text += f", about {elapsed * (self.total - self.n) / self.n:.0f} s left"
        return text + (f" [{self.postfix}]" if self.postfix else "")

    def _emit(self) -> None:
        print(self.line(), file=self.stream, flush=True)
        self.printed += 1
        self.shown = self.n
        self.last = self.clock()

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.clock() - self.last >= self.interval:
            self._emit()

    def set_postfix(self, **values) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def reset(self, total: int | None = None) -> None:
        self.n = 0
        if total is not None:
            self.total = total

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.shown != self.n and (self.printed or self.clock() - self.start >= self.interval):
            self._emit()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class _Silent:
    """A bar that shows nothing (progress turned off)."""

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix(self, **values) -> None:
        pass

    def reset(self, total: int | None = None) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def progress_bar(total: int | None, desc: str = "", *, enabled: bool = True, leave: bool = True,
                 interval: float | None = None, stream=None):
    """A progress bar over ``total`` steps: tqdm where ``stream`` (stderr by
    default) is a terminal, ``LineProgress`` lines where it is not, nothing
    when ``enabled`` is false (a script's --no-progress).  ``interval``:
    seconds between two plain lines (None: ``INTERVAL_S``)."""
    if not enabled:
        return _Silent()
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    if isatty is not None and isatty():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, leave=leave, file=stream)
    return LineProgress(total, desc, interval=INTERVAL_S if interval is None else interval, stream=stream)
