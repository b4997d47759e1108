"""One progress helper (rich) that goes quiet when output is not a terminal."""
from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")


def progress(items: Iterable[T], total: int | None = None, description: str = "working") -> Iterator[T]:
    """Yield items, showing a progress bar on an interactive stderr only."""
    if not sys.stderr.isatty():
        yield from items
        return
    from rich.progress import Progress

    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with Progress(transient=True) as bar:
        task = bar.add_task(description, total=total)
        for item in items:
            yield item
            bar.advance(task)
