"""What the ground station shows of itself: its counters, and one snapshot for the status line,
the summary and the live page (:meth:`ground_station.loop.GroundStation.snapshot`)."""

from __future__ import annotations

from dataclasses import dataclass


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
