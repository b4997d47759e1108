"""One progress helper: a rich bar on a terminal, periodic log lines anywhere else.

When stderr is not a terminal (a pipe, a log file, CI) a bar would be noise, but silence for
minutes looks like a hang: every ``interval`` seconds, or each further 10 % once a run has
lasted ``quiet_start`` seconds, one line goes to the ``curbside.progress`` logger at INFO,
e.g. ``objects: 120/400 frames, 2m10s, ~5m03s left``. The ``curbside`` command shows these
lines unless ``--quiet``; a library caller sees them where it lets INFO through.
"""
from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

log = logging.getLogger("curbside.progress")

INTERVAL_S = 20.0  # at least one line this often while a long run goes on
QUIET_START_S = 10.0  # a loop done sooner prints nothing at all
STEP_FRACTION = 0.1  # and one line at each further 10 % (after QUIET_START_S)


def progress(items: Iterable[T], total: int | None = None, description: str = "working", unit: str = "",
             stream=None, interval: float = INTERVAL_S, clock: Callable[[], float] = time.monotonic) -> Iterator[T]:
    """Yield ``items``, showing how far the loop has got.

    Parameters
    ----------
    items : iterable
        What the loop goes over.
    total : int, optional
        How many items there are (``len(items)`` where it has one); without it no time left is given.
    description : str
        What is being done ("roads", "simulated scenes").
    unit : str
        What one item is, for the log lines ("frames"); empty: none named.
    stream : text stream, optional
        Where a terminal would show the bar (default ``sys.stderr``): a bar if it is a terminal,
        log lines otherwise.
    interval, clock
        Seconds between log lines, and the clock that measures them (a test passes its own).
    """
    stream = sys.stderr if stream is None else stream
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    if log.level >= logging.ERROR:  # silenced on purpose (curbside --quiet): no bar, no lines
        yield from items
    elif _is_terminal(stream):
        yield from _bar(items, total, description, stream)
    else:
        yield from _logged(items, total, description, unit, interval, clock)


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def _bar(items, total, description, stream):
    from rich.console import Console
    from rich.progress import Progress

    with Progress(transient=True, console=Console(file=stream)) as bar:
        task = bar.add_task(description, total=total)
        for item in items:
            yield item
            bar.advance(task)


def _logged(items, total, description, unit, interval, clock):
    start = last = now = clock()
    done, step, said = 0, 0, False
    for item in items:
        yield item
        done += 1
        now = clock()
        elapsed = now - start
        new_step = int(done / total / STEP_FRACTION) if total else 0
        if now - last >= interval or (new_step > step and elapsed >= QUIET_START_S):
            log.info(progress_line(description, done, total, elapsed, unit))
            last, said = now, True
        step = max(step, new_step)
    if said:  # the run spoke while it went on: say it finished
        log.info("%s: done, %d%s in %s", description, done, f" {unit}" if unit else "", format_duration(now - start))


def progress_line(description: str, done: int, total: int | None, elapsed: float, unit: str = "") -> str:
    """``"objects: 120/400 frames (30 %), 2m10s, ~5m03s left"`` (no total: no share, no time left).

    Parameters
    ----------
    description : str
        What is counted.
    done : int
        Items done.
    total : int or None
        Items in all, when known.
    elapsed : float
        Seconds so far; the time left assumes the same rate.
    unit : str
        Name of the items.

    Returns
    -------
    str
        The line.
    """
    units = f" {unit}" if unit else ""
    if not total:
        return f"{description}: {done}{units}, {format_duration(elapsed)}"
    left = elapsed / done * (total - done) if done else float("nan")
    return (f"{description}: {done}/{total}{units} ({100 * done / total:.0f} %), {format_duration(elapsed)}, "
            f"~{format_duration(left)} left")


def format_duration(seconds: float) -> str:
    """``"45s"``, ``"2m10s"``, ``"1h05m"``."""
    if seconds != seconds:  # NaN: nothing measured yet
        return "?"
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"
