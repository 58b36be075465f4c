"""Received MAVLink messages as domain events: the one decoder of what arrives.

:func:`event_from_msg` turns each received message into one of the immutable events
below, once; the ground station, the emulated aircraft (with
:mod:`muav_core.mavlink.vehicle_wire` for what only a vehicle hears) and the radar
payload read events only. Every event keeps the sender's system and component id
(``sysid``, ``compid``); a :data:`TimedEvent` also has the time the sender reported, in
a unit-named field and as ``reported_s`` [s, on the sender's clock]. Units are SI (the
wire's degE7, millimetres, centidegrees ... are converted here).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

from muav_core.geometry import wrap_pi_scalar
from muav_core.mavlink.translate import (
    GCS_SYSID,
    UINT16_MAX,
    WireError,
    mav,
    param_name,
    radar_from_msg,
    radar_scan_position,
)
from muav_core.types import RadarMeasurement

Message = Any


def _course_rad(hdg_cdeg: int) -> float | None:
    """GLOBAL_POSITION_INT ``hdg`` [cdeg] to a course in [-pi, pi); None when unknown."""
    return None if hdg_cdeg == UINT16_MAX else wrap_pi_scalar(math.radians(hdg_cdeg / 100.0))


_PREARM_CHECK = int(mav.MAV_SYS_STATUS_PREARM_CHECK)


def _system_time(msg: Message) -> tuple[float, float | None]:
    """SYSTEM_TIME to (boot time [s], UNIX time [s] or None when unknown)."""
    unix = None if msg.time_unix_usec == 0 else msg.time_unix_usec / 1e6
    return msg.time_boot_ms / 1000.0, unix


def _statustext(text: str | bytes) -> str:
    """STATUSTEXT ``text`` as a str: invalid UTF-8 replaced, trailing NULs dropped."""
    if isinstance(text, bytes | bytearray):
        text = bytes(text).decode("utf-8", "replace")
    return str(text).rstrip("\x00")


# Typed NamedTuples: built several times faster than frozen dataclasses, and one is built
# for every message the station receives.


class HeartbeatEvent(NamedTuple):
    """A HEARTBEAT: what the sender is, and for an autopilot its mode and arming state."""

    sysid: int
    compid: int
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & _SAFETY_ARMED)

    @property
    def is_autopilot(self) -> bool:
        """Sent by a flight controller (not a GCS, payload or companion computer)."""
        return self.autopilot != _AUTOPILOT_INVALID

    @property
    def is_gcs(self) -> bool:
        """Counts as a ground station for the failsafe (sysid 255 or MAV_TYPE_GCS)."""
        return self.sysid == GCS_SYSID or self.mav_type == _TYPE_GCS


_SAFETY_ARMED = int(mav.MAV_MODE_FLAG_SAFETY_ARMED)
_AUTOPILOT_INVALID = int(mav.MAV_AUTOPILOT_INVALID)
_TYPE_GCS = int(mav.MAV_TYPE_GCS)


class RadarEvent(NamedTuple):
    """A valid MUAV_RADAR_MEASUREMENT (an invalid one is a :class:`MalformedEvent`).

    Attributes
    ----------
    time_usec : int
        Time of validity on the wire [us, vehicle clock]: the epoch key, exact.
    t_s : float
        The same in seconds (``meas.t_s``).
    flags : int
        ``MUAV_RADAR_FLAGS`` bits.
    meas : RadarMeasurement
        The detection in range units (:func:`radar_from_msg`); in an empty scan its
        range and range rate are NaN and only its receiver fields mean something.
    scan_size, scan_index : int
        The detection's place in its receiver's scan of ``time_usec``: ``scan_size``
        detections, this one the ``scan_index``-th; ``scan_size`` 0 is an empty scan (a
        missed detection). A message without the scan fields is a scan of one (1, 0).
    """

    sysid: int
    compid: int
    time_usec: int
    t_s: float
    flags: int
    meas: RadarMeasurement
    scan_size: int = 1
    scan_index: int = 0

    @property
    def empty_scan(self) -> bool:
        """The receiver reports no detection at ``time_usec`` (not a lost packet)."""
        return self.scan_size == 0

    @property
    def reported_s(self) -> float:
        return self.t_s


class PositionEvent(NamedTuple):
    """A GLOBAL_POSITION_INT in SI units (see the module docstring for ``alt``/``hdg``).

    ``course_rad`` is None when the sender reports ``hdg`` unknown.
    """

    sysid: int
    compid: int
    time_boot_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    relative_alt_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    course_rad: float | None

    @property
    def reported_s(self) -> float:
        return self.time_boot_s

    @property
    def has_fix(self) -> bool:
        """ArduPilot sends lat = lon = 0 until its EKF has an origin (no position yet)."""
        return not (self.lat_deg == 0.0 and self.lon_deg == 0.0)


class AttitudeEvent(NamedTuple):
    """An ATTITUDE [rad, rad/s]; ``yaw_rad`` is the vehicle heading."""

    sysid: int
    compid: int
    time_boot_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_radps: float

    @property
    def reported_s(self) -> float:
        return self.time_boot_s


class HudEvent(NamedTuple):
    """A VFR_HUD: vehicle heading [rad, -pi..pi), speeds, altitude."""

    sysid: int
    compid: int
    airspeed_mps: float
    groundspeed_mps: float
    heading_rad: float
    alt_m: float
    climb_mps: float
    throttle_pct: int


class SysStatusEvent(NamedTuple):
    """A SYS_STATUS: the pre-arm health bit, load and input-error counters (:class:`SysStatus`)."""

    sysid: int
    compid: int
    prearm_ok: bool
    load_pct: float
    errors_comm: int
    errors_count: tuple[int, int, int, int]


class SystemTimeEvent(NamedTuple):
    """A SYSTEM_TIME: boot time and UNIX time (None when the sender does not know it)."""

    sysid: int
    compid: int
    time_boot_s: float
    time_unix_s: float | None

    @property
    def reported_s(self) -> float:
        return self.time_boot_s


class SimClockEvent(NamedTuple):
    """A simulator's time (PX4 SITL's HIL_ACTUATOR_CONTROLS ``time_usec``).

    PX4's SIH viewer link streams it; in lockstep it is the simulated time that the
    aircraft's ``time_boot_ms`` counts too (within one 4 ms step).
    """

    sysid: int
    compid: int
    time_s: float

    @property
    def reported_s(self) -> float:
        return self.time_s


class TimesyncEvent(NamedTuple):
    """A TIMESYNC: a request (``tc1_ns = 0``, ``ts1_ns`` the sender's clock) or a reply.

    In a reply ``tc1_ns`` is the sender's clock and ``ts1_ns`` echoes the request's.
    """

    sysid: int
    compid: int
    tc1_ns: int
    ts1_ns: int

    @property
    def is_request(self) -> bool:
        return self.tc1_ns == 0

    @property
    def reported_s(self) -> float:
        """The sender's own clock [s]."""
        return (self.ts1_ns if self.tc1_ns == 0 else self.tc1_ns) / 1e9


class CommandAckEvent(NamedTuple):
    """A COMMAND_ACK; ``target_*`` is who it answers (0 when a MAVLink 1 ACK omits it)."""

    sysid: int
    compid: int
    command: int
    result: int
    target_system: int
    target_component: int


class ParamValueEvent(NamedTuple):
    """A PARAM_VALUE: the parameter's name and its value as a float (NaN passes as NaN)."""

    sysid: int
    compid: int
    name: str
    value: float


class StatusTextEvent(NamedTuple):
    """A STATUSTEXT: MAV_SEVERITY and text."""

    sysid: int
    compid: int
    severity: int
    text: str


class MissionRequestEvent(NamedTuple):
    """A MISSION_REQUEST_INT (``is_int``) or MISSION_REQUEST: the aircraft asks for item ``seq``."""

    sysid: int
    compid: int
    seq: int
    target_system: int
    target_component: int
    mission_type: int
    is_int: bool


class MissionAckEvent(NamedTuple):
    """A MISSION_ACK; ``result`` is its MAV_MISSION_RESULT (``type`` on the wire)."""

    sysid: int
    compid: int
    result: int
    target_system: int
    target_component: int
    mission_type: int


class UndecodedEvent(NamedTuple):
    """Frames passed on undecoded (``selective_udp``): evidence the sender is alive.

    ``msg_id`` is the first frame's message id, ``frames`` how many frames there are.
    """

    sysid: int
    compid: int
    msg_id: int
    frames: int


class MalformedEvent(NamedTuple):
    """A message whose values cannot be a valid domain object (:class:`WireError`)."""

    sysid: int
    compid: int
    msg_type: str
    reason: str


class OtherEvent(NamedTuple):
    """A message no event above describes (the ground station only notes who sent it)."""

    sysid: int
    compid: int
    msg_type: str


Event = (
    HeartbeatEvent | RadarEvent | PositionEvent | AttitudeEvent | HudEvent | SysStatusEvent
    | SystemTimeEvent | SimClockEvent | TimesyncEvent | CommandAckEvent | ParamValueEvent
    | StatusTextEvent | MissionRequestEvent | MissionAckEvent | UndecodedEvent | MalformedEvent
    | OtherEvent
)  # fmt: skip
"""Any received event (what :func:`event_from_msg` returns)."""

TimedEvent = RadarEvent | PositionEvent | AttitudeEvent | SystemTimeEvent | TimesyncEvent
"""The events that carry a time the sender reported (``reported_s``)."""


def _heartbeat_event(msg: Message, sysid: int, compid: int) -> Event:
    return HeartbeatEvent(sysid, compid, int(msg.type), int(msg.autopilot), int(msg.base_mode),
                          int(msg.custom_mode), int(msg.system_status))  # fmt: skip


def _radar_event(msg: Message, sysid: int, compid: int) -> Event:
    m = radar_from_msg(msg)
    size, index = radar_scan_position(msg)
    return RadarEvent(sysid, compid, int(msg.time_usec), m.t_s, int(msg.flags), m, size, index)


def _position_event(msg: Message, sysid: int, compid: int) -> Event:
    return PositionEvent(
        sysid, compid, msg.time_boot_ms / 1000.0, msg.lat * 1e-7, msg.lon * 1e-7,
        msg.alt * 1e-3, msg.relative_alt * 1e-3, msg.vx / 100.0, msg.vy / 100.0,
        msg.vz / 100.0, _course_rad(msg.hdg),
    )  # fmt: skip


def _attitude_event(msg: Message, sysid: int, compid: int) -> Event:
    return AttitudeEvent(sysid, compid, msg.time_boot_ms / 1000.0, float(msg.roll),
                         float(msg.pitch), float(msg.yaw), float(msg.yawspeed))  # fmt: skip


def _hud_event(msg: Message, sysid: int, compid: int) -> Event:
    return HudEvent(sysid, compid, float(msg.airspeed), float(msg.groundspeed),
                    wrap_pi_scalar(math.radians(msg.heading)), float(msg.alt), float(msg.climb),
                    int(msg.throttle))  # fmt: skip


def _sys_status_event(msg: Message, sysid: int, compid: int) -> Event:
    return SysStatusEvent(
        sysid, compid, bool(msg.onboard_control_sensors_health & _PREARM_CHECK), msg.load / 10.0,
        int(msg.errors_comm),
        (int(msg.errors_count1), int(msg.errors_count2), int(msg.errors_count3),
         int(msg.errors_count4)),
    )  # fmt: skip


def _system_time_event(msg: Message, sysid: int, compid: int) -> Event:
    boot_s, unix_s = _system_time(msg)
    return SystemTimeEvent(sysid, compid, boot_s, unix_s)


def _sim_clock_event(msg: Message, sysid: int, compid: int) -> Event:
    return SimClockEvent(sysid, compid, msg.time_usec / 1e6)


def _timesync_event(msg: Message, sysid: int, compid: int) -> Event:
    return TimesyncEvent(sysid, compid, int(msg.tc1), int(msg.ts1))


def _command_ack_event(msg: Message, sysid: int, compid: int) -> Event:
    return CommandAckEvent(sysid, compid, int(msg.command), int(msg.result),
                           int(getattr(msg, "target_system", 0)),
                           int(getattr(msg, "target_component", 0)))  # fmt: skip


def _param_value_event(msg: Message, sysid: int, compid: int) -> Event:
    return ParamValueEvent(sysid, compid, param_name(msg), float(msg.param_value))


def _statustext_event(msg: Message, sysid: int, compid: int) -> Event:
    return StatusTextEvent(sysid, compid, int(msg.severity), _statustext(msg.text))


def _mission_request_event(msg: Message, sysid: int, compid: int) -> Event:
    return MissionRequestEvent(sysid, compid, int(msg.seq), int(msg.target_system),
                               int(msg.target_component), int(getattr(msg, "mission_type", 0)),
                               msg.get_type() == "MISSION_REQUEST_INT")  # fmt: skip


def _mission_ack_event(msg: Message, sysid: int, compid: int) -> Event:
    return MissionAckEvent(sysid, compid, int(msg.type), int(msg.target_system),
                           int(msg.target_component),
                           int(getattr(msg, "mission_type", 0)))  # fmt: skip


_EVENT_OF: dict[str, Callable[[Message, int, int], Event]] = {
    "HEARTBEAT": _heartbeat_event,
    "MUAV_RADAR_MEASUREMENT": _radar_event,
    "GLOBAL_POSITION_INT": _position_event,
    "ATTITUDE": _attitude_event,
    "VFR_HUD": _hud_event,
    "SYS_STATUS": _sys_status_event,
    "SYSTEM_TIME": _system_time_event,
    "HIL_ACTUATOR_CONTROLS": _sim_clock_event,
    "TIMESYNC": _timesync_event,
    "COMMAND_ACK": _command_ack_event,
    "PARAM_VALUE": _param_value_event,
    "STATUSTEXT": _statustext_event,
    "MISSION_REQUEST_INT": _mission_request_event,
    "MISSION_REQUEST": _mission_request_event,
    "MISSION_ACK": _mission_ack_event,
}


def event_from_msg(msg: Message) -> Event:
    """The one translation of a received message into a domain event.

    Parameters
    ----------
    msg : pymavlink message
        As a link decoded it, or a ``selective_udp.RawFrame`` (frames passed
        on undecoded, MAVLink 2: the component id is read from the first header).

    Returns
    -------
    Event
        The message's event; :class:`MalformedEvent` when its values cannot be one
        (a radar measurement with a non-finite field or a non-positive carrier), and
        :class:`OtherEvent` for a message type the ground station does not read.
        Fields keep the ``parse_*`` functions' readings (invalid text replaced,
        ``hdg`` unknown as None, NaN parameter values as NaN).
    """
    frames = getattr(msg, "frames", 0)
    if frames:
        return UndecodedEvent(msg.get_srcSystem(), msg.get_msgbuf()[6], msg.get_msgId(), frames)
    typ = msg.get_type()
    make = _EVENT_OF.get(typ)
    if make is None:
        return OtherEvent(msg.get_srcSystem(), msg.get_srcComponent(), typ)
    try:
        return make(msg, msg.get_srcSystem(), msg.get_srcComponent())
    except WireError as e:
        return MalformedEvent(msg.get_srcSystem(), msg.get_srcComponent(), typ, str(e))
