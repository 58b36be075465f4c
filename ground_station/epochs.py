"""The epoch book: radar scans waiting for their planning tick (sans-I/O).

An epoch is keyed by the exact time of validity of its measurements (us on the
vehicles' clock): one tracker update takes measurements of one instant,
whatever grid the senders keep. Each receiver's epoch is a scan
(``MUAV_RADAR_MEASUREMENT`` ``scan_size``/``scan_index``, docs/mavlink.md): its
detections, ``scan_size`` parts, or one empty scan. A scan is **complete** when all
its parts (or its empty scan) are held, and an epoch is complete for a receiver
when its scan is: a receiver that detected nothing says so, and is not waited for.
This is the one place where a scan part is screened for being late or repeated:

* **stale**: its epoch, or a later one, was already planned;
* **duplicate**: the same part (receiver and ``scan_index``) of an epoch already
  held, or of one of the latest planned epochs that it was applied to (a copied
  datagram that arrives after its epoch's tick is a duplicate, not a late part);
* **inconsistent**: a part whose ``scan_size`` differs from the one its scan's first
  part announced (the first is kept).

Closing an epoch (its tick) makes every older open epoch stale.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from muav_core.mavlink.translate import usec_to_step
from muav_core.types import RadarMeasurement

PLANNED_REMEMBERED = 32
"""Planned epochs whose scan parts are remembered, to tell a duplicate from a late one."""


class Verdict(Enum):
    """What the book did with a scan part."""

    HELD = "held"
    STALE = "stale"
    DUPLICATE = "duplicate"
    INCONSISTENT = "inconsistent"


@dataclass
class Scan:
    """One receiver's scan of one epoch, as far as it arrived.

    Attributes
    ----------
    size : int
        Detections the scan announced (0: an empty scan, a missed detection).
    parts : dict of int to RadarMeasurement
        The detections held, by ``scan_index``.
    """

    size: int
    parts: dict[int, RadarMeasurement] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """Every announced detection is held (an empty scan is complete on arrival)."""
        return len(self.parts) == self.size

    @property
    def missing(self) -> int:
        """Announced detections not (yet) held: lost packets once the epoch is planned."""
        return self.size - len(self.parts)

    def detections(self) -> list[RadarMeasurement]:
        """The detections held, in scan order."""
        return [self.parts[i] for i in sorted(self.parts)]


@dataclass
class Epoch:
    """One open epoch: its index, time and the scans received so far, by sysid."""

    k: int
    usec: int
    t_s: float
    scans: dict[int, Scan] = field(default_factory=dict)
    lockstep: bool = False
    opened_host_s: float | None = None
    complete_ids: set[int] = field(default_factory=set)  # receivers not to wait for

    def detections(self) -> list[RadarMeasurement]:
        """Every detection held, by receiver id, each receiver's in scan order: the
        epoch's measurements as the in-process simulation hands them to the track."""
        return [m for s in sorted(self.scans) for m in self.scans[s].detections()]

    @property
    def parts(self) -> int:
        """Scan parts held (an empty scan is one part)."""
        return sum(len(sc.parts) if sc.size else 1 for sc in self.scans.values())


class EpochBook:
    """Open epochs, and the latest planned ones.

    Parameters
    ----------
    dt_s : float
        The scenario's epoch length (for epoch indices).

    Attributes
    ----------
    planned_scans : int
        Scans of the epochs closed so far (an empty scan is one).
    planned_detections : int
        Detections those scans held: with clutter more than one per scan, with missed
        detections fewer.
    """

    def __init__(self, dt_s: float) -> None:
        self.dt_s = dt_s
        self.open: dict[int, Epoch] = {}
        self.last_usec = -1  # time of validity of the latest epoch planned (-1: none)
        self._planned: dict[int, frozenset[tuple[int, int]]] = {}
        self.planned_scans = 0
        self.planned_detections = 0

    def late(self, usec: int) -> bool:
        """Is a scan part valid at ``usec`` too late to be planned on (or a copy)?"""
        return 0 <= usec <= self.last_usec

    def add(self, m: RadarMeasurement, usec: int, lockstep: bool, host_s: float | None,
            scan_size: int = 1, scan_index: int = 0) -> Verdict:  # fmt: skip
        """Hold part ``scan_index`` of a scan of ``scan_size`` (``m``, valid at ``usec``)
        for its epoch's tick, unless late, repeated or inconsistent with its scan.

        An empty scan is ``scan_size`` 0 (``m`` then only says who and when)."""
        sysid = m.receiver_id
        part = (sysid, scan_index)
        if usec <= self.last_usec:
            return Verdict.DUPLICATE if part in self._planned.get(usec, ()) else Verdict.STALE
        ep = self.open.get(usec)
        if ep is None:
            ep = self.open[usec] = Epoch(k=usec_to_step(usec, self.dt_s), usec=usec, t_s=m.t_s,
                                         opened_host_s=host_s)  # fmt: skip
        sc = ep.scans.get(sysid)
        if sc is None:
            sc = ep.scans[sysid] = Scan(scan_size)
        elif sc.size != scan_size:
            return Verdict.INCONSISTENT
        elif scan_size == 0 or scan_index in sc.parts:
            return Verdict.DUPLICATE
        if scan_size:
            sc.parts[scan_index] = m
        if sc.complete:
            ep.complete_ids.add(sysid)
        ep.lockstep = ep.lockstep or lockstep
        return Verdict.HELD

    def oldest(self) -> Epoch | None:
        """The oldest open epoch (None: none open)."""
        return self.open[min(self.open)] if self.open else None

    def close(self, ep: Epoch) -> int:
        """Take ``ep`` out for its tick; returns how many scan parts of older epochs it
        made stale (they can no longer be planned)."""
        del self.open[ep.usec]
        self.last_usec = max(self.last_usec, ep.usec)
        self.planned_scans += len(ep.scans)
        self.planned_detections += sum(len(sc.parts) for sc in ep.scans.values())
        self._planned[ep.usec] = frozenset(
            (s, i) for s, sc in ep.scans.items() for i in (sc.parts if sc.size else (0,))
        )
        while len(self._planned) > PLANNED_REMEMBERED:
            del self._planned[min(self._planned)]
        stale = 0
        for u in [u for u in self.open if u < ep.usec]:
            stale += self.open.pop(u).parts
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
