"""Where the emulated world's vehicle time comes from. Only :class:`WallTimeSource` reads a clock.

The models never read a clock; the world asks its time source for the
vehicle-clock time ``t_s`` and passes it down.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class WallTimeSource:
    """Vehicle time = (wall time since start) x speedup (the realtime world).

    Parameters
    ----------
    speedup : float
        Vehicle seconds per wall second.
    wall_s : callable
        Monotonic wall clock [s] (injectable for tests).
    start_unix_s : float, optional
        UNIX time of vehicle ``t = 0`` (default: now). Processes given the same value
        share one vehicle clock, so a restarted one continues on it.
    """

    def __init__(
        self,
        speedup: float = 1.0,
        wall_s: Callable[[], float] = time.monotonic,
        start_unix_s: float | None = None,
    ) -> None:
        if not speedup > 0:
            raise ValueError("speedup must be positive")
        self.speedup = speedup
        self._wall_s = wall_s
        now_unix = time.time()
        start = now_unix if start_unix_s is None else start_unix_s
        self._t0 = wall_s() - (now_unix - start)  # the monotonic time of t = 0
        self.unix_epoch_usec = int(start * 1e6)  # UNIX time of t = 0, for SYSTEM_TIME

    def now_s(self) -> float:
        """Vehicle time now [s]."""
        return (self._wall_s() - self._t0) * self.speedup


class SteppedTimeSource:
    """Vehicle time set by the world, one step at a time (lockstep); reads no clock."""

    unix_epoch_usec = 0  # unknown: keeps lockstep output identical run to run

    def __init__(self) -> None:
        self._t_s = 0.0

    def set(self, t_s: float) -> None:
        """Vehicle time is ``t_s`` from now on."""
        self._t_s = t_s

    def now_s(self) -> float:
        """Vehicle time now [s]."""
        return self._t_s


TimeSource = WallTimeSource | SteppedTimeSource
"""Either source of vehicle time."""
