"""Progress away from a terminal: periodic log lines (a pipe must not sit silent for minutes)."""
import io
import logging

from curbside.progress import format_duration, progress, progress_line


class FakeClock:
    """Each call moves time on by ``step`` seconds."""

    def __init__(self, step):
        self.now, self.step = 0.0, step

    def __call__(self):
        self.now += self.step
        return self.now


def progress_messages(caplog, n, step, **kwargs):
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="curbside.progress"):
        out = list(progress(range(n), stream=io.StringIO(), clock=FakeClock(step), **kwargs))
    assert out == list(range(n))  # every item, in order
    return [r.getMessage() for r in caplog.records if r.name == "curbside.progress"]


def test_a_long_loop_in_a_pipe_logs_every_tenth_and_the_end(caplog):
    lines = progress_messages(caplog, 400, 1.5, description="objects", unit="frames", interval=600)  # 10 minutes
    assert lines[0] == "objects: 40/400 frames (10 %), 1m00s, ~9m00s left"
    assert len(lines) == 11 and lines[-1] == "objects: done, 400 frames in 10m00s"  # ten steps and the end


def test_lines_come_at_least_every_interval(caplog):
    lines = progress_messages(caplog, 400, 1.5, description="objects", interval=20)
    assert lines[0] == "objects: 14/400 (4 %), 21s, ~9m39s left"  # the first 20 s passed at item 14
    assert 400 * 1.5 / 21 <= len(lines) <= 400 * 1.5 / 21 + 12


def test_a_slow_loop_without_a_total_logs_every_interval(caplog):
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="curbside.progress"):
        list(progress((i for i in range(5)), description="frames", stream=io.StringIO(), clock=FakeClock(30.0)))
    lines = [r.getMessage() for r in caplog.records]
    assert lines[:2] == ["frames: 1, 30s", "frames: 2, 1m00s"] and lines[-1].startswith("frames: done, 5")


def test_a_quick_loop_says_nothing(caplog):
    assert progress_messages(caplog, 1000, 0.001) == []


def test_line_and_duration_texts():
    assert progress_line("roads", 120, 400, 130.0, "frames") == "roads: 120/400 frames (30 %), 2m10s, ~5m03s left"
    assert format_duration(3 * 3600 + 5 * 60) == "3h05m" and format_duration(float("nan")) == "?"


def test_a_silenced_progress_logger_shows_nothing_even_on_a_terminal(caplog, monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    screen = Terminal()
    monkeypatch.setattr(logging.getLogger("curbside.progress"), "level", logging.ERROR)  # as curbside -q sets it
    assert list(progress(range(50), stream=screen, clock=FakeClock(60.0))) == list(range(50))
    assert screen.getvalue() == "" and not caplog.records
