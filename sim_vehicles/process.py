"""Process lifecycle shared by the ``muav vehicles`` and ``muav radar`` commands."""

from __future__ import annotations

import signal
import threading
from types import FrameType


def stop_event() -> threading.Event:
    """An event set by SIGTERM, SIGINT or SIGHUP, so a run loop stops cleanly and flushes.

    Signal handlers can only be installed from the main thread; elsewhere (a test
    running the command in a thread) the event is only set by the caller.
    """
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, on_signal)
    return stop
