"""Bring-up of one PX4 fixed-wing from the ground to Hold, as PX4 expects (sans-I/O).

The same interface as :class:`ground_station.bringup.Bringup` (``start``,
``on_event``, ``poll``, ``ready``, ``phase``, ``events``, ``acks``), fed every event
from its aircraft and the host time ``now`` (None in replay, which never re-sends);
every transition is caused by what the aircraft says. PX4 has no GUIDED mode and no
``TKOFF_ALT``: the station flies it in Hold (AUTO.LOITER) with reposition set-points
(:mod:`muav_core.mavlink.outbound`), and a take-off is a command with an altitude in
the aircraft's own AMSL (``docs/px4.md``, "Bring-up").

Phases
------
``STREAMS``
    ``SET_MESSAGE_INTERVAL`` for GLOBAL_POSITION_INT (``gcs.position_hz``) and
    SYS_STATUS (``gcs.status_hz``), until both are ACCEPTED (PX4 ignores
    REQUEST_DATA_STREAM: there is no fallback; three tries unanswered: ``FAILED``).
``FIX``
    Until GLOBAL_POSITION_INT carries a position: its ``alt - relative_alt`` is the
    home's AMSL in the aircraft's own frame, which the take-off altitude is given in.
``PREARM``
    Until SYS_STATUS reports the pre-arm health bit. A disarmed PX4 plane already
    reports AUTO.LOITER on the ground: its mode says nothing yet.
``TAKEOFF``
    ``MAV_CMD_NAV_TAKEOFF`` to home + ``takeoff_alt_m``, until ACCEPTED (re-sent every
    ``gcs.retry_s``; a refusal is re-tried too: PX4 refuses it until its estimator is
    ready).
``ARM``
    ``MAV_CMD_COMPONENT_ARM_DISARM`` until ACCEPTED (or a HEARTBEAT shows it armed):
    PX4 then rolls and climbs in AUTO.TAKEOFF.
``CLIMB``
    Until the aircraft is armed in Hold (PX4 switches to it itself at the take-off
    altitude) with ``relative_alt`` within ``gcs.alt_reached_m`` of the take-off
    altitude; then ``READY``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from muav_core.config import GcsConfig
from muav_core.mavlink import events as rx
from muav_core.mavlink import px4
from muav_core.mavlink import translate as tr
from muav_core.orders import Arm, MessageRate, Order, Takeoff, Telemetry

STREAM_TRIES = 3
_TOLD = ("Preflight Fail", "Arming denied", "Takeoff", "Failsafe")
"""STATUSTEXTs that say why a bring-up stalls (kept in its events)."""


class Px4Phase(Enum):
    """Where a PX4 aircraft is in its bring-up (module docstring)."""

    STREAMS = "streams"
    FIX = "fix"
    PREARM = "prearm"
    TAKEOFF = "takeoff"
    ARM = "arm"
    CLIMB = "climb"
    READY = "ready"
    FAILED = "failed"


@dataclass
class Px4Bringup:
    """One PX4 aircraft's bring-up state machine.

    Parameters
    ----------
    sysid : int
    config : GcsConfig
        Rates, the altitude tolerance, retry pacing.
    takeoff_alt_m : float
        Height of the take-off [m above home].
    cruise_alt_m : float
        Height the heading set-points hold [m above home] (they carry it; see
        :class:`ground_station.commander.Commander`).
    gcs_sysid : int
    home : tuple of float
        The scenario's base (unused: PX4 takes its home where it boots).
    """

    sysid: int
    config: GcsConfig
    takeoff_alt_m: float
    cruise_alt_m: float
    gcs_sysid: int = tr.GCS_SYSID
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)
    phase: Px4Phase = Px4Phase.STREAMS
    acks: list[tuple[int, int]] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    fallback_streams: bool = False
    takeoff_method: str | None = None
    mission_acks: list[int] = field(default_factory=list)
    home_amsl_m: float = math.nan  # PX4's own AMSL of its home, from its first fix
    _last_sent: float = -math.inf
    _tries: int = 0
    _streams_accepted: int = 0
    _mode: int | None = None
    _armed: bool = False
    _started: bool = False

    @property
    def ready(self) -> bool:
        """The aircraft may join the plan."""
        return self.phase is Px4Phase.READY

    def start(self, now: float | None) -> list[Order]:
        """First requests (the streams)."""
        self._started = True
        return self._enter(Px4Phase.STREAMS, now)

    def poll(self, now: float | None) -> list[Order]:
        """Re-send the current request if unanswered for ``config.retry_s`` (host s)."""
        if not self._started or now is None or self.phase in (Px4Phase.READY, Px4Phase.FAILED):
            return []
        if now - self._last_sent < self.config.retry_s:
            return []
        if self.phase is Px4Phase.STREAMS and self._tries >= STREAM_TRIES:
            self.events.append(f"no answer to SET_MESSAGE_INTERVAL after {STREAM_TRIES} tries")
            return self._enter(Px4Phase.FAILED, now)
        return self._request(now)

    def on_event(self, ev: rx.Event, now: float | None) -> list[Order]:
        """React to one event from the aircraft."""
        if isinstance(ev, rx.HeartbeatEvent):
            if not ev.is_autopilot:
                return []
            self._mode, self._armed = ev.custom_mode, ev.armed
            return self._on_heartbeat(now)
        if isinstance(ev, rx.CommandAckEvent):
            if ev.target_system not in (0, self.gcs_sysid):
                return []  # the answer to someone else's command (a payload's)
            return self._on_ack(ev.command, ev.result, now)
        if isinstance(ev, rx.PositionEvent) and ev.compid == tr.COMP_ID_AUTOPILOT:
            return self._on_position(ev, now)
        if (isinstance(ev, rx.SysStatusEvent) and self.phase is Px4Phase.PREARM
                and ev.prearm_ok):  # fmt: skip
            return self._enter(Px4Phase.TAKEOFF, now)
        if (isinstance(ev, rx.StatusTextEvent) and self.phase is not Px4Phase.READY
                and ev.text.startswith(_TOLD)):  # fmt: skip
            self.events.append(f"aircraft: {ev.text}")
        return []

    def _enter(self, phase: Px4Phase, now: float | None) -> list[Order]:
        if phase is not self.phase:
            self.events.append(f"{self.phase.value} -> {phase.value}")
        self.phase = phase
        self._tries = 0
        if phase in (Px4Phase.FIX, Px4Phase.PREARM, Px4Phase.CLIMB, Px4Phase.READY,
                     Px4Phase.FAILED):  # fmt: skip
            return []
        return self._request(now)

    def _request(self, now: float | None) -> list[Order]:
        """(Re-)send the request of the current phase."""
        self._tries += 1
        self._last_sent = -math.inf if now is None else now
        p = self.phase
        if p is Px4Phase.STREAMS:
            self._streams_accepted = 0
            return [MessageRate(Telemetry.POSITION, 1.0 / self.config.position_hz),
                    MessageRate(Telemetry.STATUS, 1.0 / self.config.status_hz)]  # fmt: skip
        if p is Px4Phase.TAKEOFF:
            return [Takeoff(self.home_amsl_m + self.takeoff_alt_m)]
        if p is Px4Phase.ARM:
            return [Arm(True)]
        return []

    def _on_ack(self, command: int, result: int, now: float | None) -> list[Order]:
        self.acks.append((command, result))
        p = self.phase
        ok = result == tr.RESULT_ACCEPTED
        if p is Px4Phase.STREAMS and command == tr.CMD_SET_MESSAGE_INTERVAL:
            if ok:
                self._streams_accepted += 1  # an ACK does not say which stream it answers
                if self._streams_accepted >= 2:
                    return self._enter(Px4Phase.FIX, now)
            else:
                self.events.append(f"SET_MESSAGE_INTERVAL refused ({result}); retrying")
            return []
        if p is Px4Phase.TAKEOFF and command == tr.CMD_NAV_TAKEOFF:
            if ok:
                self.takeoff_method = "command"
                return self._enter(Px4Phase.ARM, now)
            self.events.append(f"take-off refused ({result}); retrying")
            return []
        if p is Px4Phase.ARM and command == tr.CMD_ARM_DISARM:
            if ok:
                return self._enter(Px4Phase.CLIMB, now)
            self.events.append(f"arm refused ({result}); retrying")
        return []

    def _on_heartbeat(self, now: float | None) -> list[Order]:
        p = self.phase
        if self._armed and p in (Px4Phase.STREAMS, Px4Phase.FIX, Px4Phase.PREARM):
            # Armed before we armed it: flying already (or armed by hand), ready as it is.
            self.events.append("armed before the bring-up armed it: ready as it is")
            return self._enter(Px4Phase.READY, now)
        if p is Px4Phase.ARM and self._armed:
            return self._enter(Px4Phase.CLIMB, now)
        return []

    def _on_position(self, pos: rx.PositionEvent, now: float | None) -> list[Order]:
        p = self.phase
        if p is Px4Phase.FIX and pos.has_fix:
            self.home_amsl_m = pos.alt_m - pos.relative_alt_m
            return self._enter(Px4Phase.PREARM, now)
        reached_m = self.takeoff_alt_m - self.config.alt_reached_m
        if (p is Px4Phase.CLIMB and self._armed and self._mode == px4.HOLD
                and pos.relative_alt_m >= reached_m):  # fmt: skip
            return self._enter(Px4Phase.READY, now)
        return []
