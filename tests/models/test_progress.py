"""Progress off a terminal: plain lines at most every interval, with done/total and elapsed."""

import io

from armstack.models.progress import LineProgress, progress_bar


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_plain_lines_at_most_every_interval_with_done_total_and_elapsed():
    stream, clock = io.StringIO(), _Clock()
    bar = LineProgress(100, "runs", interval=5.0, stream=stream, clock=clock)
    for _ in range(100):
        clock.t += 0.5  # 50 s in all: 10 lines, one every 5 s
        bar.update(1)
    bar.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10, lines  # at 5, 10, ..., 50 s; close does not repeat 100/100
    assert lines[0] == "runs: 10/100 (10 %), 5 s elapsed, about 45 s left", lines[0]
    assert lines[-1] == "runs: 100/100 (100 %), 50 s elapsed", lines[-1]
    # A loop whose end falls between two lines gets its last line on close.
    stream = io.StringIO()
    bar = LineProgress(10, "runs", interval=5.0, stream=stream, clock=clock)
    for _ in range(10):
        clock.t += 0.7
        bar.update(1)
    bar.close()
    assert stream.getvalue().splitlines()[-1] == "runs: 10/10 (100 %), 7 s elapsed", stream.getvalue()


def test_a_short_loop_prints_nothing_and_off_means_off():
    stream, clock = io.StringIO(), _Clock()
    with LineProgress(3, "runs", stream=stream, clock=clock) as bar:
        for _ in range(3):
            clock.t += 0.1
            bar.update(1)
    assert stream.getvalue() == ""
    stream = io.StringIO()
    with progress_bar(3, "runs", enabled=False, stream=stream) as bar:
        bar.update(3)
    assert stream.getvalue() == ""


def test_a_stream_that_is_not_a_terminal_gets_plain_lines():
    assert isinstance(progress_bar(3, "runs", stream=io.StringIO()), LineProgress)
