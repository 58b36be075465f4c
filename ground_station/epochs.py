"""The epoch book: radar measurements waiting for their planning tick (sans-I/O).

An epoch is keyed by the exact time of validity of its measurements (us on the
vehicles' clock): one tracker update takes measurements of one instant,
whatever grid the senders keep. This is the one place where a measurement is
screened for being late or repeated:

* **stale**: its epoch, or a later one, was already planned;
* **duplicate**: the same receiver's measurement of an epoch already held, or of
  one of the latest planned epochs that it was applied to (a copied datagram
  that arrives after its epoch's tick is a duplicate, not a late measurement).

Closing an epoch (its tick) makes every older open epoch stale.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from muav_core.mavlink.translate import usec_to_step
from muav_core.types import RadarMeasurement

PLANNED_REMEMBERED = 32
"""Planned epochs whose receivers are remembered, to tell a duplicate from a late one."""


class Verdict(Enum):
    """What the book did with a measurement."""

    HELD = "held"
    STALE = "stale"
    DUPLICATE = "duplicate"


@dataclass
class Epoch:
    """One open epoch: its index, time and the measurements received so far, by sysid."""

    k: int
    usec: int
    t_s: float
    meas: dict[int, RadarMeasurement] = field(default_factory=dict)
    lockstep: bool = False
    opened_host_s: float | None = None


class EpochBook:
    """Open epochs, and the latest planned ones.

    Parameters
    ----------
    dt_s : float
        The scenario's epoch length (for epoch indices).
    """

    def __init__(self, dt_s: float) -> None:
        self.dt_s = dt_s
        self.open: dict[int, Epoch] = {}
        self.last_usec = -1  # time of validity of the latest epoch planned (-1: none)
        self._planned: dict[int, frozenset[int]] = {}

    def late(self, usec: int) -> bool:
        """Is a measurement valid at ``usec`` too late to be planned on (or a copy)?"""
        return 0 <= usec <= self.last_usec

    def add(self, m: RadarMeasurement, usec: int, lockstep: bool,
            host_s: float | None) -> Verdict:  # fmt: skip
        """Hold ``m`` (valid at ``usec``) for its epoch's tick, unless late or repeated."""
        sysid = m.receiver_id
        if usec <= self.last_usec:
            return Verdict.DUPLICATE if sysid in self._planned.get(usec, ()) else Verdict.STALE
        ep = self.open.get(usec)
        if ep is None:
            ep = self.open[usec] = Epoch(k=usec_to_step(usec, self.dt_s), usec=usec, t_s=m.t_s,
                                         opened_host_s=host_s)  # fmt: skip
        if sysid in ep.meas:
            return Verdict.DUPLICATE
        ep.meas[sysid] = m
        ep.lockstep = ep.lockstep or lockstep
        return Verdict.HELD

    def oldest(self) -> Epoch | None:
        """The oldest open epoch (None: none open)."""
        return self.open[min(self.open)] if self.open else None

    def close(self, ep: Epoch) -> int:
        """Take ``ep`` out for its tick; returns how many measurements of older epochs it
        made stale (they can no longer be planned)."""
        del self.open[ep.usec]
        self.last_usec = max(self.last_usec, ep.usec)
        self._planned[ep.usec] = frozenset(ep.meas)
        while len(self._planned) > PLANNED_REMEMBERED:
            del self._planned[min(self._planned)]
        stale = 0
        for u in [u for u in self.open if u < ep.usec]:
            stale += len(self.open.pop(u).meas)
        return stale

    def continue_from(self, other: EpochBook) -> None:
        """Treat what ``other`` planned as planned here (a restarted station)."""
        self.last_usec = max(self.last_usec, other.last_usec)

    @property
    def oldest_k(self) -> int:
        """Index of the oldest open epoch (-1 when none)."""
        ep = self.oldest()
        return ep.k if ep is not None else -1

    @property
    def last_planned_k(self) -> int:
        """Index of the latest epoch planned (-1 before the first)."""
        return usec_to_step(self.last_usec, self.dt_s) if self.last_usec >= 0 else -1
