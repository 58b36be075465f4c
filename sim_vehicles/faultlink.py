"""The fleet's fault adapter: applies :mod:`muav_core.mavlink.faults` to real links.

Each aircraft's link gets two seeded :class:`~muav_core.mavlink.faults.FaultModel`
instances, *up* (datagrams it receives) and *down* (datagrams it sends), through
the link's ``rx_interceptor`` / ``tx_interceptor`` hooks. Datagrams that must
wait are held in one time-ordered queue; the world asks :meth:`FaultInjector.next_due_s`
how long it may sleep and calls :meth:`FaultInjector.release` when it wakes.

Times are those of the ``now_s`` callable the world passes in: the vehicle clock
in realtime (so ``--delay-ms 100`` is 100 ms of flight time at any speed-up, as
every other time of the emulation is), the host's monotonic clock in lockstep
(where vehicle time stands still while the world waits for the ground station).
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from typing import Any

from muav_core.mavlink.faults import FaultModel, FaultSpec
from muav_core.mavlink.transport import Link

_UP = 0
_DOWN = 1


class FaultInjector:
    """Faults on every link of a fleet (module docstring).

    Parameters
    ----------
    links : list of Link
        One per aircraft; ``sysids[i]`` is the aircraft of ``links[i]``.
    sysids : list of int
    up, down : FaultSpec
        Ground station -> aircraft and aircraft -> ground station.
    seed : int
        The run seed; each link and direction draws from its own stream.
    now_s : callable
        The time base (module docstring).
    """

    def __init__(
        self,
        links: list[Link],
        sysids: list[int],
        up: FaultSpec,
        down: FaultSpec,
        seed: int,
        now_s: Callable[[], float],
    ) -> None:
        self.links = links
        self.now_s = now_s
        self._heap: list[tuple[float, int, int, int, bytes, Any]] = []
        self._seq = itertools.count()
        self.models: list[tuple[FaultModel, FaultModel]] = []
        for i, (lk, sysid) in enumerate(zip(links, sysids, strict=True)):
            m_up = FaultModel(up, (seed, sysid, _UP))
            m_down = FaultModel(down, (seed, sysid, _DOWN))
            self.models.append((m_up, m_down))
            if up.active:
                lk.rx_interceptor = self._rx_hook(i)
            if down.active:
                lk.tx_interceptor = self._tx_hook(i)

    def _rx_hook(self, i: int) -> Callable[[bytes, Any], None]:
        def hook(data: bytes, addr: Any) -> None:
            self._apply(i, _UP, data, addr)

        return hook

    def _tx_hook(self, i: int) -> Callable[[bytes, int], None]:
        def hook(data: bytes, target_system: int) -> None:
            self._apply(i, _DOWN, data, target_system)

        return hook

    def _apply(self, i: int, direction: int, data: bytes, arg: Any) -> None:
        now = self.now_s()
        for at, d in self.models[i][direction].plan(now, data):
            if at <= now:
                self._deliver(i, direction, d, arg)
            else:
                heapq.heappush(self._heap, (at, next(self._seq), i, direction, d, arg))

    def _deliver(self, i: int, direction: int, data: bytes, arg: Any) -> None:
        lk = self.links[i]
        if lk.closed:
            return
        if direction == _UP:
            lk.deliver(data, arg)
        else:
            lk.send_bytes(data, int(arg))

    def next_due_s(self) -> float:
        """Time of the next held datagram (inf when none)."""
        return self._heap[0][0] if self._heap else float("inf")

    def release(self) -> set[int]:
        """Deliver every held datagram that is due; returns the links that received any."""
        now = self.now_s()
        got: set[int] = set()
        while self._heap and self._heap[0][0] <= now:
            _at, _seq, i, direction, data, arg = heapq.heappop(self._heap)
            self._deliver(i, direction, data, arg)
            if direction == _UP:
                got.add(i)
        return got

    def report(self, i: int) -> dict[str, int]:
        """Counts of link ``i``'s two models, as ``up_lost``, ``down_corrupted``, ..."""
        up, down = self.models[i]
        out = {f"up_{k}": v for k, v in up.counts.as_dict().items()}
        out.update({f"down_{k}": v for k, v in down.counts.as_dict().items()})
        return out
