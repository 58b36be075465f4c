"""Progress lines for long commands, on stderr (stdout stays the command's output).

One line per report, never a carriage-return bar: it reads the same in a
terminal, a log file and a CI job. :class:`Progress` prints at most one line
every ``every_s`` seconds, and always the last item's.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO


def format_duration(s: float) -> str:
    """``42 s``, ``1m10s``, ``2h05m``."""
    if s < 60:
        return f"{s:.0f} s"
    m, sec = divmod(int(round(s)), 60)
    if m < 60:
        return f"{m}m{sec:02d}s"
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m"


class Progress:
    """``PROG: DONE/TOTAL UNIT (LABEL), T elapsed, about T left`` lines.

    Parameters
    ----------
    prog : str
        The line's prefix, e.g. ``muav montecarlo``.
    total : int
        Items in all.
    unit : str
        What an item is (``runs``); printed after the count.
    every_s : float
        Least wall time between two lines (the last item is always printed).
    stream : TextIO or None
        Where the lines go (default stderr); None prints nothing.
    clock : callable
        Wall clock [s] (a test passes its own).
    """

    def __init__(
        self,
        prog: str,
        total: int,
        unit: str,
        every_s: float = 5.0,
        stream: TextIO | None = sys.stderr,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.prog = prog
        self.total = total
        self.unit = unit
        self.every_s = every_s
        self.stream = stream
        self.clock = clock
        self.done = 0
        self.t0_s = clock()
        self._last_s = -float("inf")

    def line(self, label: str = "") -> str:
        """The current progress line."""
        elapsed = self.clock() - self.t0_s
        text = f"{self.prog}: {self.done}/{self.total} {self.unit}"
        if label:
            text += f" ({label})"
        text += f", {format_duration(elapsed)} elapsed"
        if 0 < self.done < self.total:
            left = elapsed / self.done * (self.total - self.done)
            text += f", about {format_duration(left)} left"
        return text

    def step(self, n: int = 1, label: str = "") -> None:
        """``n`` more items done; print a line if ``every_s`` has passed or all are done."""
        self.done += n
        now = self.clock()
        if self.stream is None:
            return
        if self.done >= self.total or now - self._last_s >= self.every_s:
            self._last_s = now
            print(self.line(label), file=self.stream, flush=True)


__all__ = ["Progress", "format_duration"]
