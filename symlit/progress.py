"""Progress of long loops: a rich bar on a terminal, a line now and then in a log.

A bar redrawn in place means nothing in a file (a batch job's log, ``> run.log``): rich
draws it once, at the end. Without a terminal on standard output, :func:`with_progress`
writes one line to standard error at most every ``interval`` seconds (and at the last
step), with the count, the share done, the time taken and the time left.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TextIO, TypeVar

from rich.progress import track

T = TypeVar("T")

#: Seconds between two lines of progress in a log.
LOG_INTERVAL = 30.0


def _clock(seconds: float) -> str:
    """``seconds`` as ``h:mm:ss`` (``m:ss`` under an hour)."""
    minutes, second = divmod(round(seconds), 60)
    hours, minute = divmod(minutes, 60)
    return f"{hours}:{minute:02d}:{second:02d}" if hours else f"{minute}:{second:02d}"


class ProgressLog:
    """Lines of progress for a log: :meth:`step` after each unit of work.

    Args:
        description: what is being done (``"Rendering 1600 frames"``).
        total: units of work, or None where not known.
        interval: seconds between two lines at least.
        stream: where the lines go (standard error where None).
    """

    def __init__(
        self,
        description: str,
        total: int | None,
        interval: float = LOG_INTERVAL,
        stream: TextIO | None = None,
    ) -> None:
        self.description = description
        self.total = total
        self.interval = interval
        self.stream = stream
        self.done = 0
        self.started = time.monotonic()
        self._last_line = self.started

    def step(self, count: int = 1) -> None:
        """Count ``count`` more units done; write a line where ``interval`` has passed
        since the last one, or the work is complete."""
        self.done += count
        now = time.monotonic()
        complete = self.total is not None and self.done >= self.total
        if complete or now - self._last_line >= self.interval:
            self._last_line = now
            print(self.line(now - self.started), file=self.stream or sys.stderr, flush=True)

    def line(self, elapsed: float) -> str:
        """The line for :attr:`done` units in ``elapsed`` seconds."""
        if not self.total:
            return f"{self.description}: {self.done} done, {_clock(elapsed)} elapsed"
        share = self.done / self.total
        text = f"{self.description}: {self.done}/{self.total} ({share:.0%})"
        text += f", {_clock(elapsed)} elapsed"
        if 0 < self.done < self.total:
            text += f", about {_clock(elapsed * (self.total - self.done) / self.done)} left"
        return text


def with_progress(
    items: Iterable[T],
    description: str,
    total: int | None = None,
    enabled: bool = True,
    transient: bool = True,
    interval: float = LOG_INTERVAL,
) -> Iterator[T]:
    """``items``, showing how far the loop over them has come: a rich bar on a terminal
    (gone when done where ``transient``), else :class:`ProgressLog` lines.

    Args:
        items: the loop's items; total: their number where ``len(items)`` does not say.
        description: what the loop does; enabled: False shows nothing.
        interval: seconds between two lines in a log at least.
    """
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    if not enabled:
        yield from items
    elif sys.stdout.isatty():  # rich draws on standard output
        yield from track(items, description=description, total=total, transient=transient)
    else:
        log = ProgressLog(description, total, interval)
        for item in items:
            yield item
            log.step()
