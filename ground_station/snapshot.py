"""What the ground station shows of itself: one snapshot for the status line, the summary and
the live page (:meth:`ground_station.loop.GroundStation.snapshot`)."""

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
