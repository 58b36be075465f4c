"""MAVLink messages <-> domain values: the only place that knows wire encodings.

degE7, millimetres, centimetres per second, centidegrees, microseconds and
float32 degree set-points live here and nowhere else; what goes in and comes out
is SI with unit-suffixed names (``heading_rad``, ``t_s``, ``north_m``).
Received messages become typed, immutable events in :mod:`muav_core.mavlink.events`
(the one decoder); the station's orders are encoded by :mod:`muav_core.mavlink.outbound`.

Conventions
-----------
* Time of validity: ``time_usec = round(t_s * 1e6)`` on the vehicle clock (0 at
  the start of a run); decoding gives ``time_usec / 1e6``. Use
  :func:`usec_to_step` to recover the epoch index ``k`` of ``t_k = k dt`` exactly.
* Radar: range units inside (:class:`~muav_core.types.RadarMeasurement`), physical
  units on the wire (delay s, Doppler Hz, carrier Hz, all doubles). The encoder
  picks, among the doubles next to ``r / c``, one that decodes back to exactly
  ``r`` where one exists (and the same for Doppler): decode(encode(m)) equals
  ``m`` bit for bit in ~90 % of draws and is within 1 ulp otherwise (the map
  ``d -> d * c`` skips some doubles). Receiver position/velocity are doubles
  and round-trip exactly.
* Scans: a receiver's epoch is a scan of ``scan_size`` messages (``scan_index`` 0 ..
  ``scan_size - 1``), flagged ``RADAR_FLAG_SCAN``; an empty scan is one message with
  ``scan_size`` 0 and NaN delay and Doppler. A message without the flag (an older
  sender or tlog, whose frames lack the extension fields) is a scan of one.
* Heading set-points: float32 degrees in [0, 360) in ``param2`` of
  ``MAV_CMD_GUIDED_CHANGE_HEADING``. :func:`heading_deg_on_wire` does the rounding;
  :func:`decode_heading_rad` gives exactly ``muav_core.vehicle.command_on_wire``
  of the commanded heading, so in-process and over-the-wire runs fly the same
  command bit for bit.
* Geodetic: GLOBAL_POSITION_INT ``alt`` is taken as height above the WGS-84
  ellipsoid (we have no geoid model) and ``relative_alt`` as height above the
  base; ``hdg`` is course over ground, VFR_HUD ``heading`` and ATTITUDE ``yaw``
  the vehicle heading (as ArduPlane reports them, docs/conventions.md).
"""

from __future__ import annotations

import dataclasses
import math
from enum import IntEnum
from typing import Any

import numpy as np

from muav_core.config import SPEED_OF_LIGHT_MPS
from muav_core.geometry import ned_to_geodetic, wrap_pi_scalar
from muav_core.mavlink import dialect
from muav_core.orders import MissionItem as MissionItem  # the mission functions take it
from muav_core.types import RadarMeasurement

mav: Any = dialect.load()
"""The generated dialect module (constants such as ``mav.MAV_RESULT_ACCEPTED``)."""

Message = Any  # a pymavlink MAVLink_message; the generated classes are untyped for mypy

GCS_SYSID = 255
"""ArduPlane's default MAV_GCS_SYSID."""
UINT16_MAX = 65535

# MAV_CMD / MAV_RESULT numbers used throughout (re-exported so callers need no dialect).
CMD_GUIDED_CHANGE_HEADING = int(mav.MAV_CMD_GUIDED_CHANGE_HEADING)  # 43002
CMD_DO_SET_MODE = int(mav.MAV_CMD_DO_SET_MODE)  # 176
CMD_ARM_DISARM = int(mav.MAV_CMD_COMPONENT_ARM_DISARM)  # 400
CMD_SET_MESSAGE_INTERVAL = int(mav.MAV_CMD_SET_MESSAGE_INTERVAL)  # 511
CMD_REQUEST_MESSAGE = int(mav.MAV_CMD_REQUEST_MESSAGE)  # 512
CMD_NAV_TAKEOFF = int(mav.MAV_CMD_NAV_TAKEOFF)  # 22
CMD_GUIDED_CHANGE_ALTITUDE = int(mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE)  # 43001
COMP_ID_AUTOPILOT = int(mav.MAV_COMP_ID_AUTOPILOT1)  # 1
COMP_ID_PERIPHERAL = int(mav.MAV_COMP_ID_PERIPHERAL)  # 158, the radar payload

RESULT_ACCEPTED = int(mav.MAV_RESULT_ACCEPTED)
RESULT_TEMPORARILY_REJECTED = int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
RESULT_DENIED = int(mav.MAV_RESULT_DENIED)
RESULT_UNSUPPORTED = int(mav.MAV_RESULT_UNSUPPORTED)
RESULT_FAILED = int(mav.MAV_RESULT_FAILED)
RESULT_IN_PROGRESS = int(mav.MAV_RESULT_IN_PROGRESS)

HEADING_TYPE_COURSE_OVER_GROUND = 0
HEADING_TYPE_HEADING = 1
HEADING_TYPE_DEFAULT = 2  # cancels the heading hold

RADAR_FLAG_SIMULATED = int(mav.MUAV_RADAR_FLAG_SIMULATED)
RADAR_FLAG_RX_POSITION_VALID = int(mav.MUAV_RADAR_FLAG_RX_POSITION_VALID)
RADAR_FLAG_RX_VELOCITY_VALID = int(mav.MUAV_RADAR_FLAG_RX_VELOCITY_VALID)
RADAR_FLAG_LOCKSTEP = int(mav.MUAV_RADAR_FLAG_LOCKSTEP)
RADAR_FLAG_SCAN = int(mav.MUAV_RADAR_FLAG_SCAN)
SCAN_SIZE_MAX = 255
"""Most detections one scan can carry (``scan_size`` is a uint8)."""

MSG_ID_RADAR = int(mav.MAVLINK_MSG_ID_MUAV_RADAR_MEASUREMENT)
MSG_ID_STEP = int(mav.MAVLINK_MSG_ID_MUAV_STEP)
MSG_ID_SETUP_SIGNING = int(mav.MAVLINK_MSG_ID_SETUP_SIGNING)

# What the emulated autopilots answer and stream (sim_vehicles names no wire number).
CMD_GET_MESSAGE_INTERVAL = int(mav.MAV_CMD_GET_MESSAGE_INTERVAL)  # 510
CMD_REQUEST_AUTOPILOT_CAPABILITIES = int(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)  # 520
CMD_GUIDED_CHANGE_SPEED = int(mav.MAV_CMD_GUIDED_CHANGE_SPEED)  # 43000
CMD_DO_CHANGE_SPEED = int(mav.MAV_CMD_DO_CHANGE_SPEED)  # 178
MODE_FLAG_CUSTOM_MODE_ENABLED = int(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)  # DO_SET_MODE p1 bit
STATE_CRITICAL = int(mav.MAV_STATE_CRITICAL)  # HEARTBEAT.system_status in a failsafe
MISSION_INVALID_PARAM5_X = int(mav.MAV_MISSION_INVALID_PARAM5_X)  # 10
MISSION_INVALID_PARAM6_Y = int(mav.MAV_MISSION_INVALID_PARAM6_Y)  # 11
MISSION_INVALID_PARAM7 = int(mav.MAV_MISSION_INVALID_PARAM7)  # 12
MSG_ID_HEARTBEAT = int(mav.MAVLINK_MSG_ID_HEARTBEAT)  # 0
MSG_ID_SYS_STATUS = int(mav.MAVLINK_MSG_ID_SYS_STATUS)  # 1
MSG_ID_SYSTEM_TIME = int(mav.MAVLINK_MSG_ID_SYSTEM_TIME)  # 2
MSG_ID_ATTITUDE = int(mav.MAVLINK_MSG_ID_ATTITUDE)  # 30
MSG_ID_GLOBAL_POSITION_INT = int(mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)  # 33
MSG_ID_VFR_HUD = int(mav.MAVLINK_MSG_ID_VFR_HUD)  # 74
MSG_ID_AUTOPILOT_VERSION = int(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)  # 148
MSG_ID_HOME_POSITION = int(mav.MAVLINK_MSG_ID_HOME_POSITION)  # 242
MSG_ID_STATUSTEXT = int(mav.MAVLINK_MSG_ID_STATUSTEXT)  # 253
MSG_ID_SET_MODE = int(mav.MAVLINK_MSG_ID_SET_MODE)  # 11, COMMAND_ACK.command answering SET_MODE


class PlaneMode(IntEnum):
    """ArduPlane custom modes (HEARTBEAT.custom_mode) that the emulated aircraft uses."""

    MANUAL = 0
    CIRCLE = 1
    FBWA = 5
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15


_PLANE_MODE_NAMES = {**{int(m): m.name for m in PlaneMode}, 2: "STABILIZE", 6: "FBWB"}


def plane_mode_name(custom_mode: int | None) -> str:
    """ArduPlane's name for a HEARTBEAT ``custom_mode`` ("?" for None, the number if unknown)."""
    if custom_mode is None:
        return "?"
    return _PLANE_MODE_NAMES.get(custom_mode, str(custom_mode))


class WireError(ValueError):
    """A message carries values that cannot be a valid domain object (NaN, out of range)."""


# ----------------------------------------------------------------------------- time


def t_to_usec(t_s: float) -> int:
    """Vehicle-clock seconds to MAVLink microseconds (rounded)."""
    return int(round(t_s * 1e6))


def usec_to_t(time_usec: int) -> float:
    """MAVLink microseconds to seconds."""
    return time_usec / 1e6


def usec_to_step(time_usec: int, dt_s: float) -> int:
    """Epoch index ``k`` of ``time_usec = round(k dt 1e6)``."""
    return int(round(time_usec / (dt_s * 1e6)))


def t_to_ms(t_s: float) -> int:
    """Seconds to a uint32 millisecond field (``time_boot_ms``), wrapping as the field does."""
    return int(t_s * 1000.0) & 0xFFFFFFFF


def clamp_i32(v: float) -> int:
    """``v`` rounded into an int32 field's range."""
    return max(-(2**31), min(2**31 - 1, int(round(v))))


# ----------------------------------------------------------------------------- radar


def _exact_inverse(value: float, forward: float, decode: Any) -> float:
    """Among the doubles near ``forward`` return one that ``decode`` maps to ``value``."""
    if decode(forward) == value or not math.isfinite(forward):
        return forward
    up = dn = forward
    for _ in range(4):
        up = math.nextafter(up, math.inf)
        if decode(up) == value:
            return up
        dn = math.nextafter(dn, -math.inf)
        if decode(dn) == value:
            return dn
    return forward


def range_to_delay_s(range_m: float) -> float:
    """Bistatic range [m] to the wire delay [s] that decodes back to it where possible."""
    return _exact_inverse(range_m, range_m / SPEED_OF_LIGHT_MPS, delay_to_range_m)


def delay_to_range_m(delay_s: float) -> float:
    """Wire delay [s] to bistatic range [m] (same arithmetic as muav_core.measurement)."""
    return delay_s * SPEED_OF_LIGHT_MPS


def range_rate_to_doppler_hz(range_rate_mps: float, carrier_hz: float) -> float:
    """Bistatic range rate [m/s] to the wire Doppler [Hz], ``f_D = -(f_c / c) rdot``."""
    return _exact_inverse(
        range_rate_mps,
        -range_rate_mps * (carrier_hz / SPEED_OF_LIGHT_MPS),
        lambda f: doppler_to_range_rate_mps(f, carrier_hz),
    )


def doppler_to_range_rate_mps(doppler_hz: float, carrier_hz: float) -> float:
    """Wire Doppler [Hz] to bistatic range rate [m/s] (same arithmetic as measurement)."""
    return -doppler_hz * (SPEED_OF_LIGHT_MPS / carrier_hz)


def radar_to_msg(
    meas: RadarMeasurement,
    carrier_hz: float,
    origin: tuple[float, float, float],
    rx_down_m: float = 0.0,
    rx_vd_mps: float = 0.0,
    flags: int = RADAR_FLAG_RX_POSITION_VALID | RADAR_FLAG_RX_VELOCITY_VALID,
    scan_size: int | None = None,
    scan_index: int = 0,
) -> Message:
    """A ``MUAV_RADAR_MEASUREMENT`` from a measurement in range units.

    Parameters
    ----------
    meas : RadarMeasurement
        The measurement; ``receiver_id`` travels as the sender's system id (not here).
    carrier_hz : float
        Carrier frequency of the transmitter.
    origin : tuple of float
        Geodetic (lat_deg, lon_deg, alt_m) of the base, for the receiver's lat/lon/alt.
    rx_down_m, rx_vd_mps : float
        Receiver's down position and velocity (the paper's model is planar).
    flags : int
        ``MUAV_RADAR_FLAGS`` bits.
    scan_size, scan_index : int
        The detection's place in its receiver's scan; with ``scan_size`` the message
        carries ``RADAR_FLAG_SCAN`` and the extension fields, without it (None) it is
        the single-measurement message of a sender that knows no scans.
    """
    if scan_size is not None:
        if not (0 <= scan_size <= SCAN_SIZE_MAX and 0 <= scan_index < max(scan_size, 1)):
            raise ValueError(f"scan_index {scan_index} of a scan of {scan_size}")
        flags |= RADAR_FLAG_SCAN
    lat_deg, lon_deg, alt_m = ned_to_geodetic(meas.rx_north_m, meas.rx_east_m, rx_down_m, origin)
    return mav.MAVLink_muav_radar_measurement_message(
        time_usec=t_to_usec(meas.t_s),
        delay=range_to_delay_s(meas.range_m),
        doppler=range_rate_to_doppler_hz(meas.range_rate_mps, carrier_hz),
        carrier_freq=carrier_hz,
        delay_std=range_to_delay_s(meas.range_std_m),
        doppler_std=abs(range_rate_to_doppler_hz(meas.range_rate_std_mps, carrier_hz)),
        rx_north=meas.rx_north_m,
        rx_east=meas.rx_east_m,
        rx_down=rx_down_m,
        rx_vn=meas.rx_vn_mps,
        rx_ve=meas.rx_ve_mps,
        rx_vd=rx_vd_mps,
        lat=int(round(lat_deg * 1e7)),
        lon=int(round(lon_deg * 1e7)),
        # mm in int32 spans +-2147 km: a receiver interpolated across a jump of the
        # position fix can lie farther off the ellipsoid; rx_down carries it exactly.
        alt=clamp_i32(alt_m * 1000.0),
        flags=flags,
        target_id=meas.target_id,
        scan_size=scan_size or 0,
        scan_index=scan_index,
    )


def radar_scan_to_msgs(
    scan: list[RadarMeasurement],
    receiver: RadarMeasurement,
    carrier_hz: float,
    origin: tuple[float, float, float],
    rx_down_m: float = 0.0,
    rx_vd_mps: float = 0.0,
    flags: int = RADAR_FLAG_RX_POSITION_VALID | RADAR_FLAG_RX_VELOCITY_VALID,
) -> list[Message]:
    """A receiver's scan as ``MUAV_RADAR_MEASUREMENT`` messages, in scan order.

    Parameters
    ----------
    scan : list of RadarMeasurement
        The scan's detections (all of one receiver and time); at most
        :data:`SCAN_SIZE_MAX` (a larger scan raises ``ValueError``).
    receiver : RadarMeasurement
        Any measurement of the same receiver and time: an empty scan takes its receiver
        position, velocity and noise fields (its delay and Doppler go as NaN).
    carrier_hz, origin, rx_down_m, rx_vd_mps, flags
        As :func:`radar_to_msg`.
    """
    if len(scan) > SCAN_SIZE_MAX:
        raise ValueError(f"a scan of {len(scan)} detections exceeds {SCAN_SIZE_MAX}")
    if not scan:
        empty = dataclasses.replace(receiver, range_m=math.nan, range_rate_mps=math.nan)
        return [radar_to_msg(empty, carrier_hz, origin, rx_down_m, rx_vd_mps, flags, 0, 0)]
    n = len(scan)
    return [radar_to_msg(m, carrier_hz, origin, rx_down_m, rx_vd_mps, flags, n, i)
            for i, m in enumerate(scan)]  # fmt: skip


def radar_scan_position(msg: Message) -> tuple[int, int]:
    """``(scan_size, scan_index)`` of a ``MUAV_RADAR_MEASUREMENT``: ``(1, 0)`` without
    ``RADAR_FLAG_SCAN`` (a sender that knows no scans sends a scan of one)."""
    if not int(msg.flags) & RADAR_FLAG_SCAN:
        return 1, 0
    return int(msg.scan_size), int(msg.scan_index)


def radar_from_msg(msg: Message) -> RadarMeasurement:
    """A measurement in range units from a ``MUAV_RADAR_MEASUREMENT``.

    ``receiver_id`` is the sender's system id. An empty scan (:func:`radar_scan_position`
    size 0) gives NaN range and range rate, its receiver fields as sent. Raises
    :class:`WireError` on non-finite values (but an empty scan's delay and Doppler), a
    non-positive carrier, or a ``scan_index`` outside its scan.
    """
    size, index = radar_scan_position(msg)
    if index >= max(size, 1):
        raise WireError(f"MUAV_RADAR_MEASUREMENT: scan_index {index} of a scan of {size}")
    vals = (
        msg.carrier_freq, msg.delay_std, msg.doppler_std,
        msg.rx_north, msg.rx_east, msg.rx_vn, msg.rx_ve,
    ) + ((msg.delay, msg.doppler) if size else ())  # fmt: skip
    if not all(math.isfinite(v) for v in vals):
        raise WireError("MUAV_RADAR_MEASUREMENT: non-finite field")
    if msg.carrier_freq <= 0.0:
        raise WireError("MUAV_RADAR_MEASUREMENT: carrier_freq must be positive")
    return RadarMeasurement(
        t_s=usec_to_t(msg.time_usec),
        receiver_id=int(msg.get_srcSystem()),
        range_m=delay_to_range_m(msg.delay) if size else math.nan,
        range_rate_mps=(doppler_to_range_rate_mps(msg.doppler, msg.carrier_freq) if size
                        else math.nan),  # fmt: skip
        range_std_m=delay_to_range_m(msg.delay_std),
        range_rate_std_mps=abs(doppler_to_range_rate_mps(msg.doppler_std, msg.carrier_freq)),
        rx_north_m=float(msg.rx_north),
        rx_east_m=float(msg.rx_east),
        rx_vn_mps=float(msg.rx_vn),
        rx_ve_mps=float(msg.rx_ve),
        target_id=int(msg.target_id),
    )


# ----------------------------------------------------------------------------- lockstep


def step_msg(target_system: int, time_usec: int, n_commands: int = 1) -> Message:
    """``MUAV_STEP``: the ground station releases the step that starts at ``time_usec``."""
    return mav.MAVLink_muav_step_message(
        time_usec=time_usec,
        target_system=target_system,
        target_component=1,
        n_commands=min(max(n_commands, 0), 255),
    )


# ----------------------------------------------------------------------------- heading


def heading_deg_on_wire(heading_rad: float) -> float:
    """The float32 degree value in [0, 360) that carries ``heading_rad`` in param2."""
    deg32 = float(np.float32(math.degrees(heading_rad) % 360.0))
    return 0.0 if deg32 >= 360.0 else deg32  # float32 rounding can land on 360


def decode_heading_rad(param2_deg: float) -> float:
    """Heading [rad] in [-pi, pi) that an aircraft flies for a received param2.

    Equals ``muav_core.vehicle.command_on_wire(cmd)`` when ``param2_deg =
    heading_deg_on_wire(cmd)``.
    """
    return wrap_pi_scalar(math.radians(float(np.float32(param2_deg))))


def heading_command_long(
    target_system: int,
    heading_rad: float,
    accel_mps2: float,
    heading_type: int = HEADING_TYPE_HEADING,
    target_component: int = 1,
    confirmation: int = 0,
) -> Message:
    """COMMAND_LONG ``MAV_CMD_GUIDED_CHANGE_HEADING`` (p1 type, p2 float32 deg, p3 accel)."""
    return command_long(
        target_system, CMD_GUIDED_CHANGE_HEADING,
        (float(heading_type), heading_deg_on_wire(heading_rad), accel_mps2),
        target_component, confirmation,
    )  # fmt: skip


def heading_command_int(
    target_system: int,
    heading_rad: float,
    accel_mps2: float,
    heading_type: int = HEADING_TYPE_HEADING,
    target_component: int = 1,
) -> Message:
    """COMMAND_INT ``MAV_CMD_GUIDED_CHANGE_HEADING`` (how ArduPlane handles it natively)."""
    return mav.MAVLink_command_int_message(
        target_system=target_system,
        target_component=target_component,
        frame=int(mav.MAV_FRAME_GLOBAL),
        command=CMD_GUIDED_CHANGE_HEADING,
        current=0,
        autocontinue=0,
        param1=float(heading_type),
        param2=heading_deg_on_wire(heading_rad),
        param3=accel_mps2,
        param4=0.0,
        x=0,
        y=0,
        z=0.0,
    )


# ----------------------------------------------------------------------------- commands


def command_long(
    target_system: int,
    command: int,
    params: tuple[float, ...] = (),
    target_component: int = 1,
    confirmation: int = 0,
) -> Message:
    """A COMMAND_LONG with up to seven params (the rest 0)."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return mav.MAVLink_command_long_message(
        target_system, target_component, command, confirmation, *p[:7]
    )


def command_ack_msg(
    command: int, result: int, target_system: int = 0, target_component: int = 0
) -> Message:
    """COMMAND_ACK back to the sender of a command."""
    return mav.MAVLink_command_ack_message(
        command=command,
        result=result,
        progress=0,
        result_param2=0,
        target_system=target_system,
        target_component=target_component,
    )


def set_mode_msg(target_system: int, mode: int) -> Message:
    """SET_MODE with an ArduPlane custom mode (base_mode = CUSTOM_MODE_ENABLED)."""
    return mav.MAVLink_set_mode_message(
        target_system=target_system,
        base_mode=int(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
        custom_mode=int(mode),
    )


def do_set_mode_command(target_system: int, mode: int, target_component: int = 1,
                        confirmation: int = 0) -> Message:  # fmt: skip
    """COMMAND_LONG MAV_CMD_DO_SET_MODE (p1 = 1 custom, p2 = ArduPlane mode)."""
    return command_long(
        target_system,
        CMD_DO_SET_MODE,
        (float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode)),
        target_component,
        confirmation,
    )


def arm_command(target_system: int, arm: bool, target_component: int = 1,
                confirmation: int = 0) -> Message:  # fmt: skip
    """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM."""
    return command_long(target_system, CMD_ARM_DISARM, (1.0 if arm else 0.0,), target_component,
                        confirmation)  # fmt: skip


def set_message_interval_command(
    target_system: int, msg_id: int, interval_s: float | None, target_component: int = 1,
    confirmation: int = 0,
) -> Message:  # fmt: skip
    """MAV_CMD_SET_MESSAGE_INTERVAL: ``None`` disables the stream, ``0`` restores the default."""
    interval_us = -1.0 if interval_s is None else float(round(interval_s * 1e6))
    return command_long(
        target_system, CMD_SET_MESSAGE_INTERVAL, (float(msg_id), interval_us), target_component,
        confirmation,
    )


def setup_signing_msg(target_system: int, key: bytes, initial_timestamp: int,
                      target_component: int = 1) -> Message:  # fmt: skip
    """SETUP_SIGNING: hand ``target_system`` the 32-byte ``key`` (MAVLink 2 signing)."""
    return mav.MAVLink_setup_signing_message(
        target_system=target_system, target_component=target_component,
        secret_key=list(key), initial_timestamp=int(initial_timestamp),
    )  # fmt: skip


def request_message_command(target_system: int, msg_id: int, target_component: int = 1) -> Message:
    """MAV_CMD_REQUEST_MESSAGE: send ``msg_id`` once."""
    return command_long(target_system, CMD_REQUEST_MESSAGE, (float(msg_id),), target_component)


def request_data_stream_msg(
    target_system: int, stream_id: int, rate_hz: int, target_component: int = 1,
    start: bool = True,
) -> Message:
    """REQUEST_DATA_STREAM (deprecated, the fallback for autopilots without message intervals).

    ``start=False`` stops the stream group (:data:`DATA_STREAM_ALL`: every group) on the
    link it arrives on; ArduPilot then sends only HEARTBEAT and what was asked for by
    SET_MESSAGE_INTERVAL on that link.
    """
    return mav.MAVLink_request_data_stream_message(
        target_system=target_system, target_component=target_component,
        req_stream_id=stream_id, req_message_rate=int(rate_hz), start_stop=int(start),
    )  # fmt: skip


DATA_STREAM_ALL = int(mav.MAV_DATA_STREAM_ALL)  # every stream group
DATA_STREAM_EXTENDED_STATUS = int(mav.MAV_DATA_STREAM_EXTENDED_STATUS)  # SYS_STATUS, GPS_RAW_INT
DATA_STREAM_POSITION = int(mav.MAV_DATA_STREAM_POSITION)  # GLOBAL_POSITION_INT


def change_altitude_command_int(
    target_system: int, alt_rel_m: float, rate_mps: float = 0.0, target_component: int = 1
) -> Message:
    """COMMAND_INT ``MAV_CMD_GUIDED_CHANGE_ALTITUDE``: z = height above home, p3 = climb rate."""
    return mav.MAVLink_command_int_message(
        target_system=target_system, target_component=target_component,
        frame=int(mav.MAV_FRAME_GLOBAL_RELATIVE_ALT), command=CMD_GUIDED_CHANGE_ALTITUDE,
        current=0, autocontinue=0, param1=0.0, param2=0.0, param3=float(rate_mps), param4=0.0,
        x=0, y=0, z=float(alt_rel_m),
    )  # fmt: skip


# ----------------------------------------------------------------------------- mission protocol

CMD_NAV_WAYPOINT = int(mav.MAV_CMD_NAV_WAYPOINT)  # 16 (ArduPilot's item 0, home)
CMD_NAV_LOITER_UNLIM = int(mav.MAV_CMD_NAV_LOITER_UNLIM)  # 17
FRAME_GLOBAL = int(mav.MAV_FRAME_GLOBAL)  # 0, absolute altitude (home item)
FRAME_GLOBAL_INT = int(mav.MAV_FRAME_GLOBAL_INT)  # 5
FRAME_GLOBAL_RELATIVE_ALT = int(mav.MAV_FRAME_GLOBAL_RELATIVE_ALT)  # 3
FRAME_GLOBAL_RELATIVE_ALT_INT = int(mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)  # 6
MISSION_TYPE_MISSION = int(mav.MAV_MISSION_TYPE_MISSION)  # 0 (not fence, not rally)
MISSION_ACCEPTED = int(mav.MAV_MISSION_ACCEPTED)  # 0
MISSION_ERROR = int(mav.MAV_MISSION_ERROR)  # 1
MISSION_UNSUPPORTED_FRAME = int(mav.MAV_MISSION_UNSUPPORTED_FRAME)  # 2
MISSION_UNSUPPORTED = int(mav.MAV_MISSION_UNSUPPORTED)  # 3
MISSION_NO_SPACE = int(mav.MAV_MISSION_NO_SPACE)  # 4
MISSION_INVALID = int(mav.MAV_MISSION_INVALID)  # 5
MISSION_INVALID_SEQUENCE = int(mav.MAV_MISSION_INVALID_SEQUENCE)  # 13
MISSION_DENIED = int(mav.MAV_MISSION_DENIED)  # 14
MISSION_OPERATION_CANCELLED = int(mav.MAV_MISSION_OPERATION_CANCELLED)  # 15


def home_item(origin: tuple[float, float, float]) -> MissionItem:
    """Item 0 of an ArduPilot mission: home (NAV_WAYPOINT at the base, absolute altitude)."""
    return MissionItem(0, CMD_NAV_WAYPOINT, FRAME_GLOBAL, lat_deg=origin[0], lon_deg=origin[1],
                       alt_m=origin[2])  # fmt: skip


def takeoff_item(seq: int, pitch_deg: float, alt_rel_m: float) -> MissionItem:
    """``MAV_CMD_NAV_TAKEOFF``: p1 = minimum pitch [deg], z = altitude above home [m]."""
    return MissionItem(seq, CMD_NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT_INT,
                       (float(pitch_deg), 0.0, 0.0, 0.0), alt_m=float(alt_rel_m))  # fmt: skip


def loiter_unlim_item(seq: int, alt_rel_m: float) -> MissionItem:
    """``MAV_CMD_NAV_LOITER_UNLIM`` where the aircraft is (lat = lon = 0), z above home [m]."""
    return MissionItem(seq, CMD_NAV_LOITER_UNLIM, FRAME_GLOBAL_RELATIVE_ALT_INT,
                       alt_m=float(alt_rel_m))  # fmt: skip


def mission_item_int_msg(
    target_system: int, item: MissionItem, target_component: int = 1
) -> Message:
    """MISSION_ITEM_INT of ``item`` (lat/lon to degE7)."""
    p = item.params_1_to_4
    return mav.MAVLink_mission_item_int_message(
        target_system=target_system, target_component=target_component, seq=item.seq,
        frame=item.frame, command=item.command, current=int(item.current),
        autocontinue=int(item.autocontinue), param1=p[0], param2=p[1], param3=p[2], param4=p[3],
        x=int(round(item.lat_deg * 1e7)), y=int(round(item.lon_deg * 1e7)), z=float(item.alt_m),
        mission_type=item.mission_type,
    )  # fmt: skip


def mission_count_msg(
    target_system: int, count: int, target_component: int = 1,
    mission_type: int = MISSION_TYPE_MISSION,
) -> Message:  # fmt: skip
    """MISSION_COUNT: starts an upload of ``count`` items (item 0 is home on ArduPilot)."""
    return mav.MAVLink_mission_count_message(
        target_system=target_system, target_component=target_component, count=int(count),
        mission_type=mission_type,
    )  # fmt: skip


def mission_request_int_msg(target_system: int, target_component: int, seq: int) -> Message:
    """MISSION_REQUEST_INT: the aircraft asks the uploader for item ``seq``."""
    return mav.MAVLink_mission_request_int_message(
        target_system=target_system, target_component=target_component, seq=int(seq),
        mission_type=MISSION_TYPE_MISSION,
    )  # fmt: skip


def mission_ack_msg(target_system: int, target_component: int, result: int) -> Message:
    """MISSION_ACK with a MAV_MISSION_RESULT (``type``)."""
    return mav.MAVLink_mission_ack_message(
        target_system=target_system, target_component=target_component, type=int(result),
        mission_type=MISSION_TYPE_MISSION,
    )  # fmt: skip


def mission_current_msg(seq: int, total: int) -> Message:
    """MISSION_CURRENT: the item the aircraft is executing, of ``total`` (excluding home)."""
    return mav.MAVLink_mission_current_message(seq=int(seq), total=int(total))


def mission_item_reached_msg(seq: int) -> Message:
    """MISSION_ITEM_REACHED: item ``seq`` completed."""
    return mav.MAVLink_mission_item_reached_message(seq=int(seq))


def param_set_msg(
    target_system: int, name: str, value: float, target_component: int = 1
) -> Message:
    """PARAM_SET of a REAL32 parameter (ArduPilot answers with PARAM_VALUE)."""
    return mav.MAVLink_param_set_message(
        target_system=target_system, target_component=target_component,
        param_id=name.encode("ascii")[:16], param_value=float(value),
        param_type=int(mav.MAV_PARAM_TYPE_REAL32),
    )  # fmt: skip


PARAM_TYPE_INT8 = int(mav.MAV_PARAM_TYPE_INT8)  # 2
PARAM_TYPE_INT16 = int(mav.MAV_PARAM_TYPE_INT16)  # 4
PARAM_TYPE_REAL32 = int(mav.MAV_PARAM_TYPE_REAL32)  # 9


def param_value_msg(name: str, value: float, index: int = 65535, count: int = 0,
                    param_type: int = PARAM_TYPE_REAL32) -> Message:  # fmt: skip
    """PARAM_VALUE; the value travels as a float whatever ``param_type`` (as ArduPilot sends it)."""
    return mav.MAVLink_param_value_message(
        param_id=name.encode("ascii")[:16], param_value=float(value),
        param_type=int(param_type), param_count=count, param_index=index,
    )  # fmt: skip


def param_request_read_msg(target_system: int, name: str, target_component: int = 1,
                           param_index: int = -1) -> Message:  # fmt: skip
    """PARAM_REQUEST_READ of one parameter by name (``param_index = -1``) or by index."""
    return mav.MAVLink_param_request_read_message(
        target_system=target_system, target_component=target_component,
        param_id=name.encode("ascii")[:16], param_index=param_index,
    )  # fmt: skip


def param_name(msg: Message) -> str:
    """The ``param_id`` of a PARAM_SET / PARAM_VALUE / PARAM_REQUEST_READ as text."""
    pid = msg.param_id
    if isinstance(pid, bytes | bytearray):
        pid = bytes(pid).decode("ascii", "replace")
    return str(pid).rstrip("\x00")


def message_interval_msg(msg_id: int, interval_s: float | None) -> Message:
    """MESSAGE_INTERVAL (reply to a SET_MESSAGE_INTERVAL); ``None`` = disabled."""
    interval_us = -1 if interval_s is None else int(round(interval_s * 1e6))
    return mav.MAVLink_message_interval_message(message_id=msg_id, interval_us=interval_us)


# ----------------------------------------------------------------------------- heartbeat


def heartbeat_msg(custom_mode: int, armed: bool, system_status: int | None = None) -> Message:
    """A fixed-wing ArduPilot HEARTBEAT with an ArduPlane custom mode."""
    base = int(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if armed:
        base |= int(mav.MAV_MODE_FLAG_SAFETY_ARMED)
    if custom_mode == PlaneMode.GUIDED:
        base |= int(mav.MAV_MODE_FLAG_GUIDED_ENABLED)
    if custom_mode != PlaneMode.MANUAL:
        base |= int(mav.MAV_MODE_FLAG_STABILIZE_ENABLED)
    status = (
        system_status
        if system_status is not None
        else int(mav.MAV_STATE_ACTIVE if armed else mav.MAV_STATE_STANDBY)
    )
    return mav.MAVLink_heartbeat_message(
        type=int(mav.MAV_TYPE_FIXED_WING),
        autopilot=int(mav.MAV_AUTOPILOT_ARDUPILOTMEGA),
        base_mode=base,
        custom_mode=int(custom_mode),
        system_status=status,
        mavlink_version=3,
    )


MAV_TYPE_GROUND_ROVER = int(mav.MAV_TYPE_GROUND_ROVER)
AUTOPILOT_GENERIC = int(mav.MAV_AUTOPILOT_GENERIC)
STATE_ACTIVE = int(mav.MAV_STATE_ACTIVE)
STATE_UNINIT = int(mav.MAV_STATE_UNINIT)


def component_heartbeat_msg(mav_type: int, autopilot: int = int(mav.MAV_AUTOPILOT_INVALID),
                            system_status: int = STATE_ACTIVE) -> Message:  # fmt: skip
    """HEARTBEAT of a system with no modes (not an autopilot unless ``autopilot`` says so)."""
    return mav.MAVLink_heartbeat_message(
        type=int(mav_type),
        autopilot=int(autopilot),
        base_mode=0,
        custom_mode=0,
        system_status=int(system_status),
        mavlink_version=3,
    )


def payload_heartbeat_msg() -> Message:
    """HEARTBEAT of an onboard payload component (MAV_TYPE_ONBOARD_CONTROLLER, no autopilot)."""
    return component_heartbeat_msg(mav.MAV_TYPE_ONBOARD_CONTROLLER)


def gcs_heartbeat_msg() -> Message:
    """A ground-station HEARTBEAT (MAV_TYPE_GCS, no autopilot)."""
    return component_heartbeat_msg(mav.MAV_TYPE_GCS)


# ----------------------------------------------------------------------------- statustext

SEVERITY_CRITICAL = int(mav.MAV_SEVERITY_CRITICAL)
SEVERITY_WARNING = int(mav.MAV_SEVERITY_WARNING)
SEVERITY_INFO = int(mav.MAV_SEVERITY_INFO)


def statustext_msg(text: str, severity: int = SEVERITY_INFO) -> Message:
    """STATUSTEXT, text truncated to the 50 bytes the message holds."""
    return mav.MAVLink_statustext_message(
        severity=severity, text=text.encode("utf-8", "replace")[:50], id=0, chunk_seq=0
    )
