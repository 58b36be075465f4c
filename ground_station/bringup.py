"""Bring-up of one aircraft from the ground to GUIDED, as ArduPlane expects (sans-I/O).

:class:`Bringup` is fed every event from its aircraft (each received message,
translated once by :func:`muav_core.mavlink.events.event_from_msg`) with
:meth:`~Bringup.on_event` and asked for due re-sends with :meth:`~Bringup.poll`;
both take the host time ``now`` (seconds, or None in replay, which never
re-sends) and return the messages to send to that aircraft. It reads no clock
and owns no socket. Every transition is caused by what the aircraft says (an
ACK, a PARAM_VALUE, a HEARTBEAT, telemetry), so the same inbound traffic walks
it through the same phases; ``now`` only paces re-sends of requests the
aircraft has not answered or refused (every ``gcs.retry_s``).

Phases (docs/conventions.md, "ArduPlane")
-----------------------------------------
``STREAMS``
    ``SET_MESSAGE_INTERVAL`` for GLOBAL_POSITION_INT (``gcs.position_hz``) and
    SYS_STATUS (``gcs.status_hz``): ArduPlane streams about 1 Hz by default.
    ACCEPTED for both moves on; a refusal (DENIED / UNSUPPORTED / FAILED) or
    no answer after three tries falls back to REQUEST_DATA_STREAM (POSITION and
    EXTENDED_STATUS), which has no answer.
``FIX``
    Until GLOBAL_POSITION_INT carries a position (ArduPilot sends lat = lon = 0
    before its EKF has an origin).
``PREARM``
    Until SYS_STATUS reports the ``MAV_SYS_STATUS_PREARM_CHECK`` health bit; no
    mode is set before it (ArduPlane's RC mode channel overrides an early one).
``TKOFF_ALT``
    PARAM_SET ``TKOFF_ALT`` = the take-off altitude, until PARAM_VALUE echoes it.
``ARM``
    ``MAV_CMD_COMPONENT_ARM_DISARM`` (400, p1 = 1) until ACCEPTED (or a HEARTBEAT
    shows it armed); FAILED (with an "Arm: ..." STATUSTEXT) is re-tried.
``TAKEOFF``
    ``MAV_CMD_DO_SET_MODE`` TAKEOFF (13) until ACCEPTED (``takeoff_method =
    "mode"``). A refusal, i.e. the ACK says DENIED, UNSUPPORTED or FAILED (an
    ArduPlane without TAKEOFF mode answers FAILED with a "No such mode 13"
    STATUSTEXT and its HEARTBEAT stays in the old mode), goes to ``MISSION``.
    An ACCEPTED mode change that the HEARTBEAT never shows is not a refusal: it
    is re-sent from ``CLIMB`` as before.
``MISSION``
    Upload of a three-item mission with the mission protocol: MISSION_COUNT = 3,
    then each MISSION_REQUEST_INT (or MISSION_REQUEST) from the aircraft is
    answered with that MISSION_ITEM_INT: 0 = home (the scenario's base), 1 =
    ``MAV_CMD_NAV_TAKEOFF`` (p1 = :data:`TAKEOFF_PITCH_DEG`, z = take-off altitude,
    frame GLOBAL_RELATIVE_ALT_INT), 2 = ``MAV_CMD_NAV_LOITER_UNLIM`` at that
    altitude where the aircraft is (lat = lon = 0), so AUTO circles after the
    take-off instead of ending the mission (ArduPlane then switches to RTL).
    MISSION_ACK ACCEPTED after the last item goes to ``AUTO``. INVALID_SEQUENCE
    is ignored (the aircraft asks again); another error, or ``gcs.retry_s``
    without any request or ack, restarts the upload with MISSION_COUNT, at most
    :data:`MISSION_TRIES` times, then ``FAILED``.
``AUTO``
    ``MAV_CMD_DO_SET_MODE`` AUTO (10) until ACCEPTED (``takeoff_method =
    "mission"``); a refusal ends in ``FAILED``. The aircraft is already armed
    (``ARM`` comes first: ArduPlane starts the NAV_TAKEOFF when armed in AUTO).
``CLIMB``
    Until GLOBAL_POSITION_INT.relative_alt is within ``gcs.alt_reached_m`` of the
    take-off altitude (if the mode is seen leaving TAKEOFF, resp. AUTO, back to
    ``TAKEOFF``, resp. ``AUTO``).
``GUIDED``
    ``MAV_CMD_DO_SET_MODE`` GUIDED (15) until ACCEPTED and a HEARTBEAT in GUIDED.
``ALTITUDE``
    With ``gcs.hold_alt``: ``MAV_CMD_GUIDED_CHANGE_ALTITUDE`` (COMMAND_INT, frame
    relative) to the aircraft's ``alt_m`` until ACCEPTED (FAILED = not in GUIDED:
    back to ``GUIDED``).
``READY``
    The aircraft joins the plan; the loop sends its heading set-points (and
    restates them after every later mode change).

An aircraft first heard armed never gets a bring-up: it is ready at once. One
heard armed before ``ARM`` (the disarmed HEARTBEAT that started its bring-up
was forged, or it was armed by hand meanwhile) is taken the same way: ``READY``
as it is, never sent to take off.

Parameters the planner needs
----------------------------
:class:`ParamReader` asks every autopilot the ground station hears, with a
bring-up or without, for ``AIRSPEED_CRUISE`` and ``ROLL_LIMIT_DEG`` with
PARAM_REQUEST_READ (the planner's turn limit, ``ground_station.team.Reach``).
It never holds up a bring-up phase: unanswered names are asked again every
``gcs.retry_s`` up to :data:`PARAM_TRIES` times, then given up (the planner
keeps the aircraft's telemetry speed and the scenario's limits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from muav_core.config import GcsConfig
from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from muav_core.orders import (
    Arm,
    ChangeAltitude,
    DataStreams,
    FlightMode,
    MessageRate,
    MissionCount,
    MissionItem,
    MissionUpload,
    Order,
    ParamRequest,
    ParamSet,
    SetMode,
    Telemetry,
)

STREAM_TRIES = 3
MISSION_TRIES = 3
"""Mission uploads (MISSION_COUNT sends) before the bring-up gives up."""
TAKEOFF_PITCH_DEG = 15.0
"""p1 of the mission's NAV_TAKEOFF: minimum climb-out pitch [deg]."""
REACH_PARAMS = ("AIRSPEED_CRUISE", "ROLL_LIMIT_DEG")
"""Parameters of the aircraft's turn limit: cruise airspeed [m/s] and bank limit [deg]."""
PARAM_TRIES = 3
"""PARAM_REQUEST_READ sends per name before :class:`ParamReader` gives up."""


class Phase(Enum):
    """Where an aircraft is in its bring-up (module docstring)."""

    STREAMS = "streams"
    FIX = "fix"
    PREARM = "prearm"
    TKOFF_ALT = "tkoff_alt"
    ARM = "arm"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    AUTO = "auto"
    CLIMB = "climb"
    GUIDED = "guided"
    ALTITUDE = "altitude"
    READY = "ready"
    FAILED = "failed"


_BEFORE_ARMING = frozenset({Phase.STREAMS, Phase.FIX, Phase.PREARM, Phase.TKOFF_ALT})
"""The phases in which the aircraft must still be disarmed."""


@dataclass
class Bringup:
    """One aircraft's bring-up state machine.

    Parameters
    ----------
    sysid : int
        The aircraft.
    config : GcsConfig
        Rates, altitudes, retry pacing.
    takeoff_alt_m : float
        ``TKOFF_ALT`` to set [m above home].
    cruise_alt_m : float
        Height to hold in GUIDED [m above home] (with ``config.hold_alt``).
    home : tuple of float
        (lat_deg, lon_deg, alt_m) of the mission's item 0 (the scenario's base).

    Attributes
    ----------
    phase : Phase
    acks : list of (command, result)
        Every COMMAND_ACK the aircraft sent during the bring-up, in order.
    events : list of str
        Phase changes and refusals, for the log and the summary.
    takeoff_method : str or None
        ``"mode"`` (TAKEOFF mode) or ``"mission"`` (NAV_TAKEOFF in AUTO) once the
        aircraft accepted it.
    mission_acks : list of int
        Every MISSION_ACK result (MAV_MISSION_RESULT) of the upload, in order.
    """

    sysid: int
    config: GcsConfig
    takeoff_alt_m: float
    cruise_alt_m: float
    gcs_sysid: int = tr.GCS_SYSID
    phase: Phase = Phase.STREAMS
    acks: list[tuple[int, int]] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    fallback_streams: bool = False
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)
    takeoff_method: str | None = None
    mission_acks: list[int] = field(default_factory=list)
    _item_sent: int = -1
    _last_sent: float = -math.inf
    _tries: int = 0
    _streams_accepted: int = 0
    _guided_acked: bool = False
    _mode: int | None = None
    _armed: bool = False
    _started: bool = False

    @property
    def ready(self) -> bool:
        """The aircraft may join the plan."""
        return self.phase is Phase.READY

    # ------------------------------------------------------------------ driving
    def start(self, now: float | None) -> list[Order]:
        """First requests (the streams)."""
        self._started = True
        return self._enter(Phase.STREAMS, now)

    def poll(self, now: float | None) -> list[Order]:
        """Re-send the current request if unanswered for ``config.retry_s`` (host s)."""
        if not self._started or now is None or self.phase in (Phase.READY, Phase.FAILED):
            return []
        if now - self._last_sent < self.config.retry_s:
            return []
        if self.phase is Phase.STREAMS and self._tries >= STREAM_TRIES:
            return self._streams_unanswered(now)
        if self.phase is Phase.MISSION and self._tries >= MISSION_TRIES:
            self.events.append(f"mission upload unanswered after {MISSION_TRIES} tries")
            return self._enter(Phase.FAILED, now)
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
        if isinstance(ev, rx.PositionEvent):
            return self._on_position(ev, now)
        if isinstance(ev, rx.MissionRequestEvent | rx.MissionAckEvent):
            if self.phase is not Phase.MISSION or (
                ev.target_system not in (0, self.gcs_sysid)
                or ev.mission_type != tr.MISSION_TYPE_MISSION
            ):
                return []
            if isinstance(ev, rx.MissionAckEvent):
                return self._on_mission_ack(ev.result, now)
            return self._on_item_request(ev.seq, now)
        if isinstance(ev, rx.SysStatusEvent) and self.phase is Phase.PREARM and ev.prearm_ok:
            return self._enter(self.AFTER_PREARM, now)
        if (
            isinstance(ev, rx.ParamValueEvent)
            and self.phase is Phase.TKOFF_ALT
            and ev.name == "TKOFF_ALT"
            and abs(ev.value - self.takeoff_alt_m) < 0.01
        ):
            return self._enter(Phase.ARM, now)
        if (
            isinstance(ev, rx.StatusTextEvent)
            and self.phase is not Phase.READY
            and ev.text.startswith(self.TOLD)
        ):
            self.events.append(f"aircraft: {ev.text}")
        return []

    # ------------------------------------------------------------------ transitions
    AFTER_PREARM = Phase.TKOFF_ALT
    """The phase that follows the pre-arm bit."""
    TOLD = ("Arm", "PreArm", "No such mode", "Mission")
    """STATUSTEXTs that say why a bring-up stalls (kept in its events)."""

    def _streams_unanswered(self, now: float | None) -> list[Order]:
        self.events.append("no answer to SET_MESSAGE_INTERVAL: REQUEST_DATA_STREAM")
        return self._fallback(now)

    def _enter(self, phase: Phase, now: float | None) -> list[Order]:
        if phase is not self.phase:
            self.events.append(f"{self.phase.value} -> {phase.value}")
        self.phase = phase
        self._tries = 0
        self._guided_acked = False
        if phase in (Phase.FIX, Phase.PREARM, Phase.CLIMB, Phase.READY, Phase.FAILED):
            return []
        return self._request(now)

    def _request(self, now: float | None) -> list[Order]:
        """(Re-)send the request of the current phase."""
        self._tries += 1
        self._last_sent = -math.inf if now is None else now
        p = self.phase
        if p is Phase.STREAMS:
            self._streams_accepted = 0
            # On a radio, first stop every stream the autopilot sends by default (about
            # 1 KB/s on ArduPlane): the two asked for next are all the station reads.
            quiet: list[Order] = (
                [DataStreams(Telemetry.ALL, 0, start=False)] if self.config.quiet_streams else [])
            return quiet + [
                MessageRate(Telemetry.POSITION, 1.0 / self.config.position_hz),
                MessageRate(Telemetry.STATUS, 1.0 / self.config.status_hz),
            ]
        if p is Phase.TKOFF_ALT:
            return [ParamSet("TKOFF_ALT", self.takeoff_alt_m)]
        if p is Phase.ARM:
            return [Arm(True)]
        if p is Phase.TAKEOFF:
            return [SetMode(FlightMode.TAKEOFF)]
        if p is Phase.MISSION:
            self._item_sent = -1
            return [MissionCount(len(self.mission_items()))]
        if p is Phase.AUTO:
            return [SetMode(FlightMode.AUTO)]
        if p is Phase.GUIDED:
            return [SetMode(FlightMode.GUIDED)]
        if p is Phase.ALTITUDE:
            return [ChangeAltitude(self.cruise_alt_m, self.config.climb_rate_mps)]
        return []

    def _fallback(self, now: float | None) -> list[Order]:
        self.fallback_streams = True
        out: list[Order] = [
            DataStreams(Telemetry.POSITION, max(1, round(self.config.position_hz))),
            DataStreams(Telemetry.STATUS, max(1, round(self.config.status_hz))),
        ]
        return out + self._enter(Phase.FIX, now)

    def _on_ack(self, command: int, result: int, now: float | None) -> list[Order]:
        self.acks.append((command, result))
        p = self.phase
        ok = result == tr.RESULT_ACCEPTED
        refused = result in (tr.RESULT_DENIED, tr.RESULT_UNSUPPORTED, tr.RESULT_FAILED)
        if p is Phase.STREAMS and command == tr.CMD_SET_MESSAGE_INTERVAL:
            if ok:
                # An ACK does not say which stream it answers: both were asked for at once.
                self._streams_accepted += 1
                if self._streams_accepted >= 2:
                    return self._enter(Phase.FIX, now)
            elif refused:
                self.events.append(f"SET_MESSAGE_INTERVAL refused ({result}): REQUEST_DATA_STREAM")
                return self._fallback(now)
            return []
        if p is Phase.ARM and command == tr.CMD_ARM_DISARM:
            if ok:
                return self._enter(Phase.TAKEOFF, now)
            self.events.append(f"arm refused ({result}); retrying")
            return []
        if p is Phase.TAKEOFF and command == tr.CMD_DO_SET_MODE:
            if ok:
                self.takeoff_method = "mode"
                return self._enter(Phase.CLIMB, now)
            if refused:
                self.events.append(f"TAKEOFF mode refused ({result}): NAV_TAKEOFF mission")
                return self._enter(Phase.MISSION, now)
            return []
        if p is Phase.AUTO and command == tr.CMD_DO_SET_MODE:
            if ok:
                self.takeoff_method = "mission"
                return self._enter(Phase.CLIMB, now)
            if refused:
                self.events.append(f"AUTO refused ({result})")
                return self._enter(Phase.FAILED, now)
            return []
        if p is Phase.GUIDED and command == tr.CMD_DO_SET_MODE:
            self._guided_acked = self._guided_acked or ok
            if ok and self._mode == tr.PlaneMode.GUIDED:
                return self._after_guided(now)
            return []
        if p is Phase.ALTITUDE and command == tr.CMD_GUIDED_CHANGE_ALTITUDE:
            if ok:
                return self._enter(Phase.READY, now)
            if result == tr.RESULT_FAILED:
                return self._enter(Phase.GUIDED, now)  # not in GUIDED (any more)
            self.events.append(f"altitude refused ({result}); keeping the current height")
            return self._enter(Phase.READY, now)
        return []

    def mission_items(self) -> list[MissionItem]:
        """The take-off mission: home, NAV_TAKEOFF, NAV_LOITER_UNLIM (module docstring)."""
        return [tr.home_item(self.home),
                tr.takeoff_item(1, TAKEOFF_PITCH_DEG, self.takeoff_alt_m),
                tr.loiter_unlim_item(2, self.takeoff_alt_m)]  # fmt: skip

    def _on_item_request(self, seq: int, now: float | None) -> list[Order]:
        items = self.mission_items()
        if not 0 <= seq < len(items):
            self.events.append(f"aircraft asked for mission item {seq} of {len(items)}")
            return []
        self._item_sent = max(self._item_sent, seq)
        self._last_sent = -math.inf if now is None else now  # the upload is progressing
        return [MissionUpload(items[seq])]

    def _on_mission_ack(self, result: int, now: float | None) -> list[Order]:
        self.mission_acks.append(result)
        if result == tr.MISSION_ACCEPTED and self._item_sent == len(self.mission_items()) - 1:
            return self._enter(Phase.AUTO, now)
        if result in (tr.MISSION_INVALID_SEQUENCE, tr.MISSION_ACCEPTED):
            return []  # the aircraft keeps the upload open and asks again (or a stale ACK)
        if self._tries >= MISSION_TRIES:
            self.events.append(f"mission refused ({result}) {self._tries} times")
            return self._enter(Phase.FAILED, now)
        self.events.append(f"mission refused ({result}); uploading again")
        return self._request(now)

    def _after_guided(self, now: float | None) -> list[Order]:
        return self._enter(Phase.ALTITUDE if self.config.hold_alt else Phase.READY, now)

    def _on_heartbeat(self, now: float | None) -> list[Order]:
        p = self.phase
        if self._armed and p in _BEFORE_ARMING:
            # Armed before we armed it: the disarmed HEARTBEAT that started this was not the
            # aircraft's state (a forged one, or it was armed by hand meanwhile). Taken as an
            # aircraft first heard armed: ready as it is, never taken off a second time.
            self.events.append("armed before the bring-up armed it: ready as it is")
            return self._enter(Phase.READY, now)
        if p is Phase.ARM and self._armed:
            return self._enter(Phase.TAKEOFF, now)
        if p is Phase.CLIMB:
            by_mission = self.takeoff_method == "mission"
            climb_mode = tr.PlaneMode.AUTO if by_mission else tr.PlaneMode.TAKEOFF
            if self._mode != climb_mode:
                self.events.append(f"left {climb_mode.name} (mode {self._mode}) while climbing")
                return self._enter(Phase.AUTO if by_mission else Phase.TAKEOFF, now)
        if p is Phase.GUIDED and self._mode == tr.PlaneMode.GUIDED and self._guided_acked:
            return self._after_guided(now)
        return []

    def _on_position(self, pos: rx.PositionEvent, now: float | None) -> list[Order]:
        p = self.phase
        if p not in (Phase.FIX, Phase.CLIMB):
            return []
        if p is Phase.FIX and pos.has_fix:
            return self._enter(Phase.PREARM, now)
        reached_m = self.takeoff_alt_m - self.config.alt_reached_m
        if p is Phase.CLIMB and pos.relative_alt_m >= reached_m:
            return self._enter(Phase.GUIDED, now)
        return []


@dataclass
class ParamReader:
    """Reads named parameters of one aircraft with PARAM_REQUEST_READ (sans-I/O).

    Parameters
    ----------
    sysid : int
        The aircraft.
    retry_s : float
        Host seconds between re-sends of the names still unanswered.
    names : tuple of str
        Parameters to read.
    tries : int
        Sends per name before giving up.

    Attributes
    ----------
    values : dict of str to float
        Every answered parameter (PARAM_VALUE from the autopilot, component 1).
    sent : int
        Request rounds sent so far.
    gave_up : bool
        ``tries`` rounds went unanswered for some name (no further requests).
    """

    sysid: int
    retry_s: float = 1.0
    names: tuple[str, ...] = REACH_PARAMS
    tries: int = PARAM_TRIES
    values: dict[str, float] = field(default_factory=dict)
    sent: int = 0
    gave_up: bool = False
    _last_sent: float = -math.inf

    @property
    def done(self) -> bool:
        """Every name has been answered."""
        return all(n in self.values for n in self.names)

    def start(self, now: float | None) -> list[Order]:
        """The first requests."""
        return self._request(now)

    def poll(self, now: float | None) -> list[Order]:
        """Re-send requests unanswered for ``retry_s`` (host s); give up after ``tries``."""
        if self.done or self.gave_up or now is None or self.sent == 0:
            return []
        if now - self._last_sent < self.retry_s:
            return []
        if self.sent >= self.tries:
            self.gave_up = True
            return []
        return self._request(now)

    def on_event(self, ev: rx.Event) -> bool:
        """Take a PARAM_VALUE of one of ``names``; True when it brought a new value."""
        if not isinstance(ev, rx.ParamValueEvent) or ev.compid != tr.COMP_ID_AUTOPILOT:
            return False
        if ev.name not in self.names or not math.isfinite(ev.value):
            return False
        new = self.values.get(ev.name) != ev.value
        self.values[ev.name] = ev.value
        return new

    def _request(self, now: float | None) -> list[Order]:
        missing = [n for n in self.names if n not in self.values]
        if not missing:
            return []
        self.sent += 1
        self._last_sent = -math.inf if now is None else now
        return [ParamRequest(n) for n in missing]
