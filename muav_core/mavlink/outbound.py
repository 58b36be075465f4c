"""The station's orders on the wire: one encoder, for every order and every autopilot.

:func:`encode` turns a :mod:`muav_core.orders` value into the MAVLink message the
aircraft's autopilot understands (ArduPilot, and muav's emulated fleet, or PX4);
:func:`answered_by` says which ``COMMAND_ACK`` settles it; :func:`flight_mode` reads a
HEARTBEAT's mode back as a :class:`~muav_core.orders.FlightMode`. Nothing above this
module builds a message or knows a command or mode number.

ArduPlane, as flown here (docs/mavlink.md):

=====================  ================================================================
order                  message
=====================  ================================================================
``HeadingSetpoint``    COMMAND_LONG ``MAV_CMD_GUIDED_CHANGE_HEADING`` (43002): p1 = 1
                       (vehicle heading), p2 = heading [deg, float32, in [0, 360)],
                       p3 = lateral acceleration limit [m/s^2]
``SetMode``            COMMAND_LONG ``MAV_CMD_DO_SET_MODE`` (176): p1 = custom mode
                       enabled, p2 = ArduPlane mode number
``Arm``                COMMAND_LONG ``MAV_CMD_COMPONENT_ARM_DISARM`` (400)
``ChangeAltitude``     COMMAND_INT ``MAV_CMD_GUIDED_CHANGE_ALTITUDE`` (43001), z above home
``MessageRate``        COMMAND_LONG ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511)
``DataStreams``        REQUEST_DATA_STREAM
``ParamSet``           PARAM_SET (REAL32); ``ParamRequest``: PARAM_REQUEST_READ by name
``MissionCount``       MISSION_COUNT; ``MissionUpload``: MISSION_ITEM_INT
``Step``               MUAV_STEP (muav's dialect)
``GcsHeartbeat``       HEARTBEAT, MAV_TYPE_GCS
=====================  ================================================================

A retry (``attempt`` > 0) carries its count in COMMAND_LONG's ``confirmation``.

PX4 (:mod:`muav_core.mavlink.px4`, ``docs/px4.md``) differs in four orders: a
``HeadingSetpoint`` is ``MAV_CMD_DO_REPOSITION`` (COMMAND_INT) to the point
:data:`~muav_core.mavlink.px4.LOOKAHEAD_M` ahead of the aircraft on the heading, held
at the set-point's AMSL altitude, in Hold; ``SetMode`` GUIDED is Hold (AUTO.LOITER) and
TAKEOFF is AUTO.TAKEOFF, as PX4's main/sub modes; ``Takeoff`` is ``MAV_CMD_NAV_TAKEOFF``
with an AMSL altitude; ``MessageRate`` is a rate in PX4's own (simulated) time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from muav_core import orders as o
from muav_core.mavlink import events as rx
from muav_core.mavlink import px4
from muav_core.mavlink import translate as tr
from muav_core.mavlink.encode import frame as frame_bytes

Message = Any

GCS_COMPONENT = 190
"""MAV_COMP_ID_MISSIONPLANNER: the ground station's component id on every link."""
MSG_ID_SYS_STATUS = 1
MSG_ID_SYSTEM_TIME = 2
MSG_ID_GLOBAL_POSITION_INT = 33

_MODE_NUMBER = {
    o.FlightMode.GUIDED: tr.PlaneMode.GUIDED,
    o.FlightMode.TAKEOFF: tr.PlaneMode.TAKEOFF,
    o.FlightMode.AUTO: tr.PlaneMode.AUTO,
}
_STREAM_MSG_ID = {o.Telemetry.POSITION: MSG_ID_GLOBAL_POSITION_INT,
                  o.Telemetry.STATUS: MSG_ID_SYS_STATUS,
                  o.Telemetry.CLOCK: MSG_ID_SYSTEM_TIME}  # fmt: skip
_STREAM_GROUP = {
    o.Telemetry.POSITION: tr.DATA_STREAM_POSITION,
    o.Telemetry.STATUS: tr.DATA_STREAM_EXTENDED_STATUS,
    o.Telemetry.ALL: tr.DATA_STREAM_ALL,
}
_GCS_HEARTBEAT = tr.gcs_heartbeat_msg()  # the same message every time: built once


def mode_number(mode: o.FlightMode) -> int:
    """ArduPlane's custom mode for ``mode`` (what its HEARTBEAT reports when in it)."""
    return int(_MODE_NUMBER[mode])


def _heading(s: int, c: o.HeadingSetpoint) -> Message:
    params = (float(tr.HEADING_TYPE_HEADING), tr.heading_deg_on_wire(c.heading_rad),
              float(c.accel_mps2))  # fmt: skip
    return tr.command_long(s, tr.CMD_GUIDED_CHANGE_HEADING, params, 1, c.attempt)


def _set_mode(s: int, c: o.SetMode) -> Message:
    return tr.do_set_mode_command(s, _MODE_NUMBER[c.mode], confirmation=c.attempt)


def _arm(s: int, c: o.Arm) -> Message:
    return tr.arm_command(s, c.arm, confirmation=c.attempt)


def _altitude(s: int, c: o.ChangeAltitude) -> Message:
    return tr.change_altitude_command_int(s, c.alt_rel_m, c.climb_rate_mps)


def _rate(s: int, c: o.MessageRate) -> Message:
    return tr.set_message_interval_command(s, _STREAM_MSG_ID[c.stream], c.interval_s,
                                           confirmation=c.attempt)  # fmt: skip


def _streams(s: int, c: o.DataStreams) -> Message:
    return tr.request_data_stream_msg(s, _STREAM_GROUP[c.stream], c.rate_hz, start=c.start)


def _param_set(s: int, c: o.ParamSet) -> Message:
    return tr.param_set_msg(s, c.name, c.value)


def _param_request(s: int, c: o.ParamRequest) -> Message:
    return tr.param_request_read_msg(s, c.name)


def _mission_count(s: int, c: o.MissionCount) -> Message:
    return tr.mission_count_msg(s, c.count)


def _mission_item(s: int, c: o.MissionUpload) -> Message:
    return tr.mission_item_int_msg(s, c.item)


def _step(s: int, c: o.Step) -> Message:
    return tr.step_msg(s, c.time_usec, c.n_commands)


def _tick_mark(_s: int, c: o.TickMark) -> Message:
    # MUAV_STEP to system 0: a lockstep step always names its aircraft (1-250).
    return tr.step_msg(0, c.time_usec, 0)


def _heartbeat(_s: int, _c: o.GcsHeartbeat) -> Message:
    return _GCS_HEARTBEAT


_ENCODERS: dict[type, Callable[[int, Any], Message]] = {
    o.HeadingSetpoint: _heading,
    o.SetMode: _set_mode,
    o.Arm: _arm,
    o.ChangeAltitude: _altitude,
    o.MessageRate: _rate,
    o.DataStreams: _streams,
    o.ParamSet: _param_set,
    o.ParamRequest: _param_request,
    o.MissionCount: _mission_count,
    o.MissionUpload: _mission_item,
    o.Step: _step,
    o.TickMark: _tick_mark,
    o.GcsHeartbeat: _heartbeat,
}

_ANSWERED_BY: dict[type, int] = {
    o.HeadingSetpoint: tr.CMD_GUIDED_CHANGE_HEADING,
    o.SetMode: tr.CMD_DO_SET_MODE,
    o.Arm: tr.CMD_ARM_DISARM,
    o.ChangeAltitude: tr.CMD_GUIDED_CHANGE_ALTITUDE,
    o.MessageRate: tr.CMD_SET_MESSAGE_INTERVAL,
}


def _px4_heading(s: int, c: o.HeadingSetpoint) -> Message:
    return px4.heading_setpoint_command(s, c.lat_deg, c.lon_deg, c.heading_rad, c.alt_amsl_m)


_PX4_MODE = {o.FlightMode.GUIDED: px4.HOLD, o.FlightMode.TAKEOFF: px4.TAKEOFF}


def _px4_set_mode(s: int, c: o.SetMode) -> Message:
    mode = _PX4_MODE.get(c.mode)
    if mode is None:
        raise TypeError(f"PX4 has no {c.mode} mode for muav to ask for")
    return px4.set_mode_command(s, mode)


def _px4_takeoff(s: int, c: o.Takeoff) -> Message:
    return px4.takeoff_command(s, c.alt_amsl_m)


def _px4_rate(s: int, c: o.MessageRate) -> Message:
    rate_hz = None if c.interval_s is None else 1.0 / c.interval_s
    return px4.set_message_interval_command(s, _STREAM_MSG_ID[c.stream], rate_hz)


_PX4_ENCODERS: dict[type, Callable[[int, Any], Message]] = {
    **_ENCODERS,
    o.HeadingSetpoint: _px4_heading,
    o.SetMode: _px4_set_mode,
    o.Takeoff: _px4_takeoff,
    o.MessageRate: _px4_rate,
}
_PX4_ANSWERED_BY: dict[type, int] = {
    **_ANSWERED_BY,
    o.HeadingSetpoint: px4.CMD_DO_REPOSITION,
    o.Takeoff: tr.CMD_NAV_TAKEOFF,
}
_TABLES = {
    o.Autopilot.ARDUPILOT: (_ENCODERS, _ANSWERED_BY),
    o.Autopilot.PX4: (_PX4_ENCODERS, _PX4_ANSWERED_BY),
}


def encode(sysid: int | None, order: o.Order,
           autopilot: o.Autopilot = o.Autopilot.ARDUPILOT) -> Message:  # fmt: skip
    """The message that carries ``order`` to aircraft ``sysid`` (None: to every aircraft).

    Raises
    ------
    TypeError
        ``order`` is not an order (or not one ``autopilot`` takes), or one that needs a
        single addressee was broadcast.
    """
    enc = _TABLES[autopilot][0].get(type(order))
    if enc is None:
        raise TypeError(f"not an order for {autopilot}: {order!r}")
    if sysid is None and not isinstance(order, o.GcsHeartbeat | o.TickMark):
        raise TypeError(f"{type(order).__name__} needs one aircraft to go to")
    return enc(0 if sysid is None else sysid, order)


def log_only_frame(order: o.TickMark, src_system: int, src_component: int) -> bytes:
    """The tlog record of an order that is logged and never sent (sequence number 0, so
    that no link's sequence skips a number the aircraft would count as lost)."""
    msg = encode(None, order)
    buf = frame_bytes(msg, 0, src_system, src_component)
    if buf is None:  # pragma: no cover - the fast encoder handles MUAV_STEP
        buf = bytes(msg.pack(tr.mav.MAVLink(None, src_system, src_component)))
    return buf


def answered_by(order: o.Order, autopilot: o.Autopilot = o.Autopilot.ARDUPILOT) -> int | None:
    """The command number whose ``COMMAND_ACK`` settles ``order`` (None: no such answer).

    Compare with :attr:`~muav_core.mavlink.translate.CommandAckEvent.command`.
    """
    return _TABLES[autopilot][1].get(type(order))


def steers_to_points(autopilot: o.Autopilot) -> bool:
    """Does ``autopilot`` fly a heading as a point ahead (its set-points need a position)?"""
    return autopilot is o.Autopilot.PX4


def autopilot_of(hb: rx.HeartbeatEvent) -> o.Autopilot:
    """Which flight stack sent this autopilot HEARTBEAT (anything but PX4 speaks ArduPilot)."""
    return o.Autopilot.PX4 if px4.is_px4(hb) else o.Autopilot.ARDUPILOT


_ARDUPILOT_MODES = {int(tr.PlaneMode.GUIDED): o.FlightMode.GUIDED,
                    int(tr.PlaneMode.TAKEOFF): o.FlightMode.TAKEOFF,
                    int(tr.PlaneMode.AUTO): o.FlightMode.AUTO}  # fmt: skip
_PX4_MODES = {px4.HOLD: o.FlightMode.GUIDED, px4.TAKEOFF: o.FlightMode.TAKEOFF}


def flight_mode(autopilot: o.Autopilot, custom_mode: int | None) -> o.FlightMode | None:
    """A HEARTBEAT's ``custom_mode`` as the station's mode (None: none it asks for)."""
    if custom_mode is None:
        return None
    table = _PX4_MODES if autopilot is o.Autopilot.PX4 else _ARDUPILOT_MODES
    return table.get(custom_mode)


def mode_name(autopilot: o.Autopilot, custom_mode: int | None) -> str:
    """The autopilot's own name of a HEARTBEAT's mode ("?" before one)."""
    if custom_mode is None:
        return "?"
    if autopilot is o.Autopilot.PX4:
        return px4.mode_name(custom_mode)
    return tr.plane_mode_name(custom_mode)


def _f32(v: float) -> float:
    return float(np.float32(v))  # as the field travels


def logged_order(msg: Message) -> tuple[str, int, tuple[float, ...]] | None:
    """What a replay compares of one outbound message: its kind, addressee and wire values.

    ``("heading", sysid, values)`` for the first transmission of a heading set-point --
    ArduPilot's param2 degrees (float32), or PX4's reposition point (x, y degE7 and z) --
    ``("step", sysid, (time_usec,))`` for a lockstep step, ``("tick", 0, (time_usec,))``
    for a realtime tick's mark (:class:`~muav_core.orders.TickMark`); None for anything else
    (retransmissions carry COMMAND_LONG ``confirmation > 0``). Exact: the same order
    from the same inbound traffic encodes to the same values.
    """
    kind = msg.get_type()
    if kind == "COMMAND_LONG" and int(msg.command) == tr.CMD_GUIDED_CHANGE_HEADING:
        if int(msg.confirmation) != 0:
            return None
        return "heading", int(msg.target_system), (float(msg.param2),)
    if kind == "COMMAND_INT" and int(msg.command) == px4.CMD_DO_REPOSITION:
        return "heading", int(msg.target_system), (float(msg.x), float(msg.y), _f32(msg.z))
    if kind == "MUAV_STEP":
        to = int(msg.target_system)
        return "tick" if to == 0 else "step", to, (float(msg.time_usec),)
    return None


def target_heartbeat(trusted: bool) -> Message:
    """The HEARTBEAT under which the mirror publishes the target estimate.

    A ground rover (so stock ground stations draw it like a vehicle), ``MAV_STATE_ACTIVE``
    while the estimate may be trusted, ``MAV_STATE_UNINIT`` while the track is ambiguous.
    """
    return tr.component_heartbeat_msg(
        tr.MAV_TYPE_GROUND_ROVER, tr.AUTOPILOT_GENERIC,
        tr.STATE_ACTIVE if trusted else tr.STATE_UNINIT,
    )  # fmt: skip


def decode_order(msg: Message) -> tuple[int, o.Order] | None:
    """The station's own order in a logged outbound message, and its addressee.

    The inverse of :func:`encode` for what a replay compares (heading set-points and
    lockstep steps, tick marks); None for anything else. A set-point's heading is the one the
    wire carried (float32 degrees), in radians.
    """
    kind = msg.get_type()
    if kind == "COMMAND_LONG" and int(msg.command) == tr.CMD_GUIDED_CHANGE_HEADING:
        heading_rad = math.radians(float(msg.param2))
        return int(msg.target_system), o.HeadingSetpoint(heading_rad, float(msg.param3),
                                                         int(msg.confirmation))  # fmt: skip
    if kind == "MUAV_STEP" and int(msg.target_system) == 0:
        return 0, o.TickMark(int(msg.time_usec))
    if kind == "MUAV_STEP":
        return int(msg.target_system), o.Step(int(msg.time_usec), int(msg.n_commands))
    return None
