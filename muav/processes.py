"""The SITL launchers' process handling: what ended, and stopping by pid."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Sequence
from typing import TypeVar

T = TypeVar("T")


def ended(instances: Sequence[T], procs: Sequence[subprocess.Popen[bytes]]) -> list[tuple[T, int]]:
    """The instances whose process has ended, with its exit status."""
    return [(inst, int(rc)) for inst, p in zip(instances, procs, strict=False)
            if (rc := p.poll()) is not None]  # fmt: skip


def stop_all(procs: Sequence[subprocess.Popen[bytes]], timeout_s: float = 5.0) -> None:
    """SIGTERM every process by pid, SIGKILL what is still there after ``timeout_s``."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    t_end = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.0, t_end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
