"""Which systems the ground station believes in, and which of their times.

On an unsigned MAVLink link anyone can send a frame as any system, with any
time in it. Two sans-I/O guards (times passed in, O(1) per message) keep a
forged packet from steering the station; ``docs/reliability.md`` ("Forged and
implausible input") states the rules for users.

:class:`TrustGate`
    Plans only with systems it has reason to believe in: the scenario's
    (sysids 1..N from its ``[[vehicle]]`` tables), ``[gcs] sysids``, or a
    system that behaved as an autopilot for ``[gcs] trust_after_s``. Every
    other system is counted (``unknown_systems``) and otherwise ignored: no
    greeting, no bring-up, no set-point, no place in the plan.
:class:`TimeGuard`
    Judges every time a trusted system reports (radar ``time_usec``,
    ``time_boot_ms``, SYSTEM_TIME, TIMESYNC) per system with a
    :class:`~muav_core.peerclock.PeerClock`, and bounds the team's clock by the
    host clock's rate (real time) or the last released epoch (lockstep). What it
    refuses is counted by reason and system (``rejected_times``) and moves nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from muav_core import peerclock as pc
from muav_core.mavlink import events as rx

MAX_CANDIDATES = 16
"""Unknown systems whose behaviour is followed at once; the rest are only counted."""
SHOWN_UNKNOWN = 8
"""Unknown sysids listed in the summary (all are counted)."""
MIN_HEARTBEAT_HZ = 0.2
"""An autopilot's HEARTBEAT rate is at least this (ArduPilot and PX4 send 1 Hz) [Hz]."""
MAX_HEARTBEAT_HZ = 50.0
"""... and at most this: a faster stream is a flood, not an autopilot [Hz]."""
TEAM_SLACK_S = 5.0
"""How far one aircraft's clock may lead the team's beyond the host rate [s]: SITL
instances start milliseconds apart (times the speed-up) and drift under load."""
PENDING_REPEATS = 3
"""Radar of a system's first, unconfirmed instant held besides one whole scan of it."""

STALL_S = 1.0
"""Lockstep: a world left without its MUAV_STEP advances one epoch per ``--lockstep-timeout``
(5 s by default) on its own; the ceiling allows one epoch per this much host time [s]."""


@dataclass
class _Candidate:
    """An unknown system's behaviour so far (time base: host s, or its own clock in replay)."""

    first_s: float = math.nan
    last_s: float = math.nan
    heartbeats: int = 0
    positions: int = 0
    last_pos_s: float = -math.inf


class TrustGate:
    """Admit trusted systems; follow a bounded number of unknown ones (module docstring).

    Parameters
    ----------
    listed : iterable of int
        Trusted from the start (the scenario's sysids and ``[gcs] sysids``).
    trust_after_s : float
        Behaviour needed before an unknown system is trusted [s]; 0 = never.
    """

    def __init__(self, listed: frozenset[int], trust_after_s: float) -> None:
        self.trusted: set[int] = set(listed)
        self.trust_after_s = trust_after_s
        self.candidates: dict[int, _Candidate] = {}
        self.unknown: set[int] = set()  # at most 256 sysids: bounded
        self.shown: list[int] = []
        self.packets = 0
        self.earned: list[int] = []  # trusted by behaviour, in order

    def admit(self, ev: rx.Event, host_s: float | None) -> bool:
        """Whether ``ev``'s sender is trusted; otherwise count it (and follow it, if room)."""
        sysid = ev.sysid
        if sysid in self.trusted:
            return True
        self.packets += 1
        if sysid not in self.unknown:
            self.unknown.add(sysid)
            if len(self.shown) < SHOWN_UNKNOWN:
                self.shown.append(sysid)
        if self.trust_after_s <= 0:
            return False
        c = self.candidates.get(sysid)
        if c is None:
            if len(self.candidates) >= MAX_CANDIDATES:
                return False
            c = self.candidates[sysid] = _Candidate()
        if self._behaves(c, ev, host_s):
            del self.candidates[sysid]
            self.trusted.add(sysid)
            self.earned.append(sysid)
            return True
        return False

    def _behaves(self, c: _Candidate, ev: rx.Event, host_s: float | None) -> bool:
        """Update ``c`` with ``ev``; True once it behaved as an autopilot long enough."""
        if isinstance(ev, rx.PositionEvent):
            if ev.compid == 1 and ev.has_fix and ev.time_boot_s > c.last_pos_s:
                c.positions += 1
                c.last_pos_s = ev.time_boot_s
            return False
        if not (isinstance(ev, rx.HeartbeatEvent) and ev.is_autopilot and not ev.is_gcs):
            return False
        now = host_s if host_s is not None else c.last_pos_s  # replay: its own clock
        if not math.isfinite(now):
            return False
        if math.isnan(c.first_s) or now < c.last_s:
            c.first_s, c.last_s, c.heartbeats = now, now, 0  # a clock going back: start over
        c.heartbeats += 1
        c.last_s = now
        span = now - c.first_s
        if span < self.trust_after_s or c.positions < 2:
            return False
        rate = (c.heartbeats - 1) / span
        if not MIN_HEARTBEAT_HZ <= rate <= MAX_HEARTBEAT_HZ:
            c.first_s, c.heartbeats = now, 1  # not an autopilot's rhythm: start over
            return False
        return True

    def summary(self) -> dict[str, Any]:
        """``unknown_systems`` of ``summary.json``."""
        return {"count": len(self.unknown), "sysids": list(self.shown), "packets": self.packets,
                "following": len(self.candidates), "trusted_by_behaviour": list(self.earned)}


class TimeGuard:
    """Per-system clocks and the team's bound (module docstring).

    Parameters
    ----------
    max_speedup : float
        Real time: peer seconds per host second at most (``[gcs] max_speedup``).
    radar_lag_s : float
        A radar measurement may be this much older than its aircraft's latest
        accepted time and still be used (its epoch is bracketed by later
        positions) [s].
    slack_s : float
        Transport delay and jitter on top of the rate bound [s].
    """

    def __init__(self, max_speedup: float, radar_lag_s: float,
                 slack_s: float = pc.DEFAULT_SLACK_S) -> None:  # fmt: skip
        self.limits = pc.ClockLimits(max_speedup=max_speedup, slack_s=slack_s)
        self.radar_lag_s = radar_lag_s
        self.clocks: dict[int, pc.PeerClock[Any]] = {}
        self.rejected: dict[str, dict[int, int]] = {}
        self.repeats = 0
        # Radar repeating a system's held first sample (a duplicate datagram before its clock
        # started): used with it if it is confirmed, rejected with it otherwise.
        self._pending: dict[int, list[Any]] = {}
        self.reboots: dict[int, int] = {}
        self.team_s = -math.inf  # the team clock's latest accepted time [s]
        self.team_host_s: float | None = None  # host time it was reached [s]
        self.team_started = False  # the team's clock just started (release_held is due)

    def count(self, reason: str, sysid: int) -> None:
        """Count one rejected time."""
        by = self.rejected.setdefault(reason, {})
        by[sysid] = by.get(sysid, 0) + 1

    def _clock(self, sysid: int) -> pc.PeerClock[Any]:
        c = self.clocks.get(sysid)
        if c is None:
            c = self.clocks[sysid] = pc.PeerClock[Any](self.limits, repeat_unstarted=True)
        return c

    def sample(self, sysid: int, t_s: float, host_s: float | None, item: Any,
               ceiling_s: float | None) -> list[Any]:  # fmt: skip
        """Judge a time ``t_s`` from ``sysid``; returns the items to use now, in order.

        ``ceiling_s`` (lockstep) replaces the host rate: pass ``host_s = None`` with it.
        A system's first time starts its clock at once if the team's clock already runs
        and the time lies within ``radar_lag_s`` behind it and :meth:`team_bound_s`
        ahead; otherwise it is held until the next confirms it.
        """
        clock = self._clock(sysid)
        if isinstance(item, rx.RadarEvent):
            own = clock.peer_s
            if own is not None and own - self.radar_lag_s <= t_s <= own and (
                    ceiling_s is None or t_s <= ceiling_s):  # fmt: skip
                return [item]  # its epoch, behind the latest position: the usual case
        if ceiling_s is None and clock.peer_s is None and math.isfinite(self.team_s):
            # Its first time, within what the team's clock allows now: the team's clock is a
            # reference one packet cannot move, so start its clock at once.
            hi = self.team_bound_s(host_s, None)
            if self.team_s - self.radar_lag_s <= t_s <= hi:
                ceiling_s = hi
        v = clock.observe(t_s, host_s, item, ceiling_s)
        for why in v.rejected:
            self.count(why, sysid)
            for _ in self._pending.pop(sysid, ()):
                self.count(why, sysid)
        if v.kind == pc.REBOOT:
            self.reboots[sysid] = self.reboots.get(sysid, 0) + 1
        if v.kind == pc.REPEAT:
            self.repeats += 1
            if not isinstance(item, rx.RadarEvent):
                return []
            if clock.peer_s is not None:
                return [item]  # the same instant again: a radar of it is used
            pending = self._pending.setdefault(sysid, [])
            # One whole scan (clutter makes it several detections of the same instant) and
            # a few repeats besides; a flood of more is not held.
            if len(pending) < PENDING_REPEATS + max(item.scan_size, 1):
                pending.append(item)
            else:
                self.count("time_unconfirmed", sysid)
            return []
        if not v.use:
            return []
        return [*v.replay, *(self._pending.pop(sysid, []) if v.replay else ()), item]

    def team_bound_s(self, host_s: float | None, ceiling_s: float | None) -> float:
        """The latest time the team's clock (and an epoch) may take now [s]."""
        if ceiling_s is not None:
            return ceiling_s
        if host_s is None or self.team_host_s is None or not math.isfinite(self.team_s):
            return math.inf
        return (self.team_s + max(host_s - self.team_host_s, 0.0) * self.limits.max_speedup
                + TEAM_SLACK_S)  # fmt: skip

    def team_admits(self, sysid: int, t_s: float, host_s: float | None,
                    ceiling_s: float | None) -> bool:  # fmt: skip
        """Whether ``t_s`` may move the team's clock (or open an epoch); counts a refusal."""
        if t_s > self.team_bound_s(host_s, ceiling_s):
            self.count("team_ahead", sysid)
            return False
        if t_s > self.team_s:
            if self.team_s == -math.inf:
                self.team_started = True
            self.team_s, self.team_host_s = t_s, host_s
        return True

    def release_held(self, host_s: float | None) -> list[tuple[int, list[Any]]]:
        """Once the team's clock started: start the systems whose held first time fits it.

        Returns (sysid, items to use) for each; at most once per run (O(systems)).
        """
        if not self.team_started:
            return []
        self.team_started = False
        hi, lo = self.team_bound_s(host_s, None), self.team_s - self.radar_lag_s
        out = []
        for sysid, clock in self.clocks.items():
            item = clock.start_held(lo, hi)
            if item is not None:
                out.append((sysid, [item, *self._pending.pop(sysid, [])]))
        return out

    def probe(self, sysid: int, t_s: float, host_s: float | None) -> None:
        """Judge a time that moves nothing (TIMESYNC): count it if the clock refuses it."""
        clock = self.clocks.get(sysid)
        if not (math.isfinite(t_s) and t_s >= 0):
            self.count("timesync_invalid", sysid)
            return
        if clock is None or clock.peer_s is None:
            return
        bound = clock.bound_s(host_s)
        if bound is not None and t_s > bound:
            self.count("timesync_ahead", sysid)
        elif t_s < clock.peer_s - max(self.radar_lag_s, self.limits.slack_s):
            self.count("timesync_back", sysid)

    def summary(self) -> dict[str, Any]:
        """``rejected_times`` of ``summary.json``: by reason, then by sysid."""
        return {why: {str(s): n for s, n in sorted(by.items())}
                for why, by in sorted(self.rejected.items())}
