"""What the ground station shows of itself: its counters, and one snapshot for the status line,
the summary and the live page (:meth:`ground_station.loop.GroundStation.snapshot`)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ground_station.epochs import Scan


@dataclass(frozen=True)
class MemberView:
    """One aircraft as the station sees it now (see :meth:`GroundStation.snapshot`)."""

    sysid: int
    live: bool
    mode: str
    armed: bool
    phase: str | None  # its bring-up's phase (None: none ran)
    degraded: bool
    route: object
    packets: int
    radar: int
    drops: int
    rejoins: int
    retries: int


@dataclass(frozen=True)
class Snapshot:
    """The station's state now: what the status line, the summary and the live page show.

    ``counters`` holds :class:`Counters` plus the commander's ``commands``,
    ``retries`` and ``rate_limited``.
    """

    vehicle_s: float
    counters: dict[str, int]
    aircraft: tuple[MemberView, ...]
    team_text: str
    track_text: str
    trace_p_m2: float
    planner_ms: float
    ticks: str | None
    records: int
    rejected: dict[str, int]
    scans: tuple[ReceiverScans, ...] = ()  # each receiver's, by sysid (ScanTally)


@dataclass(frozen=True)
class ReceiverScans:
    """One receiver's scans over the planned epochs, counted at each epoch's tick.

    The per-receiver split of :class:`Counters`' ``empty_scans``,
    ``incomplete_scans``, ``lost_scan_parts`` and ``absent_scans``: a missed
    detection is an empty scan the receiver sent; a lost packet is a part of a
    scan that never arrived (``lost_parts``) or a scan of which nothing arrived
    (``absent``).
    """

    sysid: int
    scans: int  # scans planned on (empty ones included)
    empty: int  # empty scans: nothing detected, neither the target nor a false alarm
    detections: int  # detections held and handed to the track (false alarms among them)
    incomplete: int  # scans planned with parts missing
    lost_parts: int  # the parts those scans missed
    absent: int  # epochs it was expected at with no part of its scan


class ScanTally:
    """Each receiver's :class:`ReceiverScans`, fed where the station counts its totals."""

    def __init__(self) -> None:
        # sysid -> [scans, empty, detections, incomplete, lost_parts, absent]
        self._n: dict[int, list[int]] = {}

    def count(self, scans: Mapping[int, Scan], absent: Iterable[int] = ()) -> None:
        """One planned epoch's scans, by sysid, and the expected receivers it had none of."""
        for sysid, sc in scans.items():
            n = self._n.setdefault(sysid, [0] * 6)
            n[0] += 1
            n[1] += sc.size == 0
            n[2] += len(sc.parts)
            n[3] += sc.missing > 0
            n[4] += sc.missing
        for sysid in absent:
            self._n.setdefault(sysid, [0] * 6)[5] += 1

    def rows(self) -> tuple[ReceiverScans, ...]:
        """The counts now, by sysid."""
        return tuple(ReceiverScans(s, *self._n[s]) for s in sorted(self._n))


@dataclass
class Counters:
    """Traffic and rejection counts (shown in the status line and the summary)."""

    received: int = 0
    radar: int = 0
    stale: int = 0
    bad_radar: int = 0
    duplicates: int = 0
    steps: int = 0
    unplanned_steps: int = 0
    not_ready: int = 0  # radar from aircraft still in their bring-up (not planned on)
    track_initiations: int = 0  # (re)initiations of the track from an epoch's measurements
    gate_lost_epochs: int = 0  # planned epochs in which the gate rejected every measurement
    # Missed detections against lost packets, counted at each epoch's tick:
    empty_scans: int = 0  # receivers that reported an empty scan (a missed detection)
    incomplete_scans: int = 0  # scans planned with parts missing (lost packets)
    lost_scan_parts: int = 0  # the parts those scans missed
    absent_scans: int = 0  # expected receivers with no part of a scan at the tick
    inconsistent_scans: int = 0  # parts whose scan_size contradicts their scan's (dropped)
