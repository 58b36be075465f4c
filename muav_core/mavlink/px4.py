"""PX4 on the wire: what muav must know to fly a PX4 fixed-wing, as pure functions.

Everything here was checked against PX4 SITL (upstream ``main`` 752ecd3, 1.17.0-dev,
the SIH fixed-wing ``sihsim_airplane``); ``docs/px4.md`` gives the measurements and
the commands that reproduce them. Nothing here reads a clock or a socket.

Recognising PX4
    HEARTBEAT of component 1 with ``autopilot = MAV_AUTOPILOT_PX4`` (12),
    ``type = MAV_TYPE_FIXED_WING`` (1) for the plane (:func:`is_px4`).
Modes
    ``custom_mode = (main << 16) | (sub << 24)``: main MANUAL 1, ALTCTL 2, POSCTL 3,
    AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO's sub modes TAKEOFF 2,
    LOITER 3 ("Hold"), MISSION 4, RTL 5, LAND 6. Set with ``MAV_CMD_DO_SET_MODE``
    (p1 = 1 custom, p2 = main, p3 = sub; :func:`set_mode_command`). There is no
    GUIDED: ArduPlane's mode numbers mean nothing to PX4. A disarmed PX4 plane on
    the ground already reports AUTO.LOITER.
Heading set-point (muav's choice: Hold + reposition)
    PX4 answers ``MAV_CMD_GUIDED_CHANGE_HEADING`` with UNSUPPORTED. muav sends
    ``MAV_CMD_DO_REPOSITION`` as COMMAND_INT to a point :data:`LOOKAHEAD_M` ahead
    of the aircraft on the wanted heading, p1 = -1 (default speed), p2 = 1
    (``MAV_DO_REPOSITION_FLAGS_CHANGE_MODE``: with 0 PX4 answers UNSUPPORTED),
    p3 = 0, p4 = NaN (yaw unchanged), z = altitude AMSL: PX4 takes z as AMSL
    whatever the frame says (:func:`heading_setpoint_command`). Each one is
    ACKed on its own and needs nothing streamed: PX4 flies the line from where it
    is to the point, in Hold (AUTO.LOITER), until the next. OFFBOARD with
    position set-points also steers, but must be streamed faster than
    ``COM_OF_LOSS_T`` (1 s; PX4's SITL start-up multiplies it by the speed
    factor); when the stream stops PX4 falls back to POSCTL and flies straight on
    for ever (``COM_OBL_RC_ACT`` 0): a ground station that stalls would lose the
    aircraft's turn, where Hold keeps flying the last line (60 s of silence
    measured) and, by Hold's semantics, would then circle the point. Hence Hold +
    reposition, re-sent once per planning step (every second) so the point stays
    ahead.
Take-off and arming
    ``MAV_CMD_NAV_TAKEOFF`` with p7 = altitude **AMSL** (p4-p6 NaN), then
    ``MAV_CMD_COMPONENT_ARM_DISARM`` p1 = 1 (:func:`takeoff_command`,
    :func:`arm_command`). PX4 does a runway take-off in AUTO.TAKEOFF and switches
    itself to AUTO.LOITER when it is at the take-off altitude.
Limits (the planner's reach)
    ``FW_AIRSPD_TRIM``/``MIN``/``MAX`` (m/s) and ``FW_R_LIM`` (deg), REAL32.
    PX4's parameters are typed and INT32 values are sent bytewise
    (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``): the four bytes of the
    float field are the integer's, not a float cast (:func:`param_value`).
    :func:`turn_limit` turns them into a :class:`muav_core.planners.TurnLimit`.
Telemetry rates
    PX4 ignores REQUEST_DATA_STREAM. ``MAV_CMD_SET_MESSAGE_INTERVAL`` works; an
    interval of 0 means PX4's built-in default for the link's mode (5 Hz for
    GLOBAL_POSITION_INT on a Normal link), not what the SITL start-up script set
    (50 Hz); -1 stops the message. Rates are per PX4 (simulated) second.
Time
    PX4 sends no SYSTEM_TIME: its clock is ``time_boot_ms`` of what it streams
    (:func:`vehicle_time_s`), in simulated time, which runs the speed factor
    faster than the host's in SITL.
Signing
    PX4 does not sign: it never signs what it sends, ignores SETUP_SIGNING and
    accepts signed packets without checking them (:data:`SIGNS` False).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

from muav_core import vehicle
from muav_core.geometry import geodetic_to_ned, ned_to_geodetic, wrap_pi_scalar
from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from muav_core.planners import TurnLimit

Message = Any
mav = tr.mav

AUTOPILOT_PX4 = int(mav.MAV_AUTOPILOT_PX4)  # 12
TYPE_FIXED_WING = int(mav.MAV_TYPE_FIXED_WING)  # 1
CMD_DO_REPOSITION = int(mav.MAV_CMD_DO_REPOSITION)  # 192
REPOSITION_FLAG_CHANGE_MODE = int(mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)  # 1
LOOKAHEAD_M = 3000.0
"""Distance of the reposition point ahead of the aircraft [m]: far beyond the 80 m
loiter radius (``NAV_LOITER_RAD``), so PX4 flies a line, not an orbit, for well over
a planning step even at 20 m/s; near enough that the line's bearing is the heading."""
SIGNS = False
"""PX4 neither signs nor checks MAVLink 2 signatures (module docstring)."""
SENDS_SYSTEM_TIME = False
OBEYS_REQUEST_DATA_STREAM = False
GCS_LOSS_PARAMS = ("NAV_DLL_ACT", "COM_DL_LOSS_T")
"""What PX4 does when the ground station goes silent: action (0 = none) and timeout [s]."""
REACH_PARAMS = ("FW_AIRSPD_TRIM", "FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "FW_R_LIM")
"""Parameters of the aircraft's turn limit (:func:`turn_limit`)."""


class MainMode(IntEnum):
    """PX4's main modes (``custom_mode`` bits 16-23)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoMode(IntEnum):
    """PX4's AUTO sub modes (``custom_mode`` bits 24-31)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9
    VTOL_TAKEOFF = 10


def custom_mode(main: int, sub: int = 0) -> int:
    """``custom_mode`` of PX4 main mode ``main`` and sub mode ``sub``."""
    if not (0 <= main <= 255 and 0 <= sub <= 255):
        raise ValueError(f"PX4 main/sub modes are bytes: {main}, {sub}")
    return (int(main) << 16) | (int(sub) << 24)


def split_mode(mode: int) -> tuple[int, int]:
    """(main, sub) of a HEARTBEAT ``custom_mode``."""
    return (int(mode) >> 16) & 0xFF, (int(mode) >> 24) & 0xFF


HOLD = custom_mode(MainMode.AUTO, AutoMode.LOITER)
"""AUTO.LOITER, PX4's "Hold": the mode muav commands headings in."""
TAKEOFF = custom_mode(MainMode.AUTO, AutoMode.TAKEOFF)
OFFBOARD = custom_mode(MainMode.OFFBOARD)
POSCTL = custom_mode(MainMode.POSCTL)
RTL = custom_mode(MainMode.AUTO, AutoMode.RTL)
LAND = custom_mode(MainMode.AUTO, AutoMode.LAND)


def mode_name(mode: int) -> str:
    """``AUTO.LOITER``, ``OFFBOARD``, ``POSCTL``... (numbers where PX4 has no name)."""
    main, sub = split_mode(mode)
    try:
        name = MainMode(main).name
    except ValueError:
        return f"MODE{main}.{sub}"
    if main == MainMode.AUTO:
        try:
            return f"{name}.{AutoMode(sub).name}"
        except ValueError:
            return f"{name}.{sub}"
    return name


def is_px4(hb: rx.HeartbeatEvent) -> bool:
    """A HEARTBEAT from a PX4 autopilot (component 1, ``MAV_AUTOPILOT_PX4``)."""
    return hb.autopilot == AUTOPILOT_PX4 and hb.compid == tr.COMP_ID_AUTOPILOT


def heartbeat_msg(mode: int, armed: bool) -> Message:
    """The HEARTBEAT a PX4 fixed-wing sends: autopilot 12, type 1, ``mode`` as ``custom_mode``.

    ``base_mode`` as PX4 SITL reports it in AUTO: custom mode enabled, auto, guided and
    stabilised (29), plus the armed flag (157 armed).
    """
    base = int(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) | int(mav.MAV_MODE_FLAG_AUTO_ENABLED) | int(
        mav.MAV_MODE_FLAG_GUIDED_ENABLED) | int(mav.MAV_MODE_FLAG_STABILIZE_ENABLED)
    if armed:
        base |= int(mav.MAV_MODE_FLAG_SAFETY_ARMED)
    return mav.MAVLink_heartbeat_message(
        type=TYPE_FIXED_WING, autopilot=AUTOPILOT_PX4, base_mode=base, custom_mode=int(mode),
        system_status=int(mav.MAV_STATE_ACTIVE if armed else mav.MAV_STATE_STANDBY),
        mavlink_version=3,
    )  # fmt: skip


def set_mode_command(target_system: int, mode: int, target_component: int = 1) -> Message:
    """COMMAND_LONG ``MAV_CMD_DO_SET_MODE``: p1 = 1 (custom), p2 = main, p3 = sub."""
    main, sub = split_mode(mode)
    return tr.command_long(
        target_system, tr.CMD_DO_SET_MODE,
        (float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)),
        target_component,
    )  # fmt: skip


def takeoff_command(target_system: int, alt_amsl_m: float, target_component: int = 1) -> Message:
    """COMMAND_LONG ``MAV_CMD_NAV_TAKEOFF`` to ``alt_amsl_m`` (p7, AMSL; yaw/lat/lon NaN)."""
    nan = math.nan
    return tr.command_long(target_system, tr.CMD_NAV_TAKEOFF,
                           (0.0, 0.0, 0.0, nan, nan, nan, float(alt_amsl_m)),
                           target_component)  # fmt: skip


def arm_command(target_system: int, arm: bool = True, target_component: int = 1) -> Message:
    """COMMAND_LONG ``MAV_CMD_COMPONENT_ARM_DISARM`` (as for ArduPlane)."""
    return tr.arm_command(target_system, arm, target_component)


def _deg_e7(deg: float) -> int:
    return int(round(deg * 1e7))


def reposition_point(lat_deg: float, lon_deg: float, heading_rad: float,
                     distance_m: float = LOOKAHEAD_M) -> tuple[float, float]:  # fmt: skip
    """The point ``distance_m`` from (``lat_deg``, ``lon_deg``) along ``heading_rad``."""
    lat, lon, _ = ned_to_geodetic(distance_m * math.cos(heading_rad),
                                  distance_m * math.sin(heading_rad), 0.0,
                                  (lat_deg, lon_deg, 0.0))  # fmt: skip
    return lat, lon


def heading_setpoint_command(
    target_system: int,
    lat_deg: float,
    lon_deg: float,
    heading_rad: float,
    alt_amsl_m: float,
    lookahead_m: float = LOOKAHEAD_M,
    target_component: int = 1,
) -> Message:
    """COMMAND_INT ``MAV_CMD_DO_REPOSITION``: fly ``heading_rad`` from (lat, lon).

    Parameters
    ----------
    target_system : int
    lat_deg, lon_deg : float
        The aircraft's position (its latest GLOBAL_POSITION_INT).
    heading_rad : float
        The wanted heading (course over ground, PX4 flies the line to the point).
    alt_amsl_m : float
        The altitude to hold, in PX4's AMSL (see ``muav.px4sitl``: shifted).
    lookahead_m : float
        How far ahead the point is (:data:`LOOKAHEAD_M`).
    """
    if not all(math.isfinite(v) for v in (lat_deg, lon_deg, heading_rad, alt_amsl_m)):
        raise tr.WireError("a reposition set-point needs a finite position, heading and altitude")
    lat, lon = reposition_point(lat_deg, lon_deg, heading_rad, lookahead_m)
    return mav.MAVLink_command_int_message(
        target_system=target_system, target_component=target_component,
        frame=tr.FRAME_GLOBAL_INT, command=CMD_DO_REPOSITION, current=0, autocontinue=0,
        param1=-1.0, param2=float(REPOSITION_FLAG_CHANGE_MODE), param3=0.0, param4=math.nan,
        x=_deg_e7(lat), y=_deg_e7(lon), z=float(alt_amsl_m),
    )  # fmt: skip


def setpoint_heading_rad(msg: Message, lat_deg: float, lon_deg: float) -> float:
    """The heading a reposition COMMAND_INT asks for, seen from (``lat_deg``, ``lon_deg``).

    From the position the set-point was computed from, this gives back the commanded
    heading to about 1e-6 rad (the degE7 rounding of a point 3 km away); from a
    position some metres off, within a few hundredths of a degree.
    """
    n, e, _ = geodetic_to_ned(msg.x * 1e-7, msg.y * 1e-7, 0.0, (lat_deg, lon_deg, 0.0))
    return wrap_pi_scalar(math.atan2(e, n))


# ----------------------------------------------------------------------------- parameters

_INT_FORMATS = {
    int(mav.MAV_PARAM_TYPE_UINT8): "<B", int(mav.MAV_PARAM_TYPE_INT8): "<b",
    int(mav.MAV_PARAM_TYPE_UINT16): "<H", int(mav.MAV_PARAM_TYPE_INT16): "<h",
    int(mav.MAV_PARAM_TYPE_UINT32): "<I", int(mav.MAV_PARAM_TYPE_INT32): "<i",
}  # fmt: skip
PARAM_TYPE_INT32 = int(mav.MAV_PARAM_TYPE_INT32)  # 6
PARAM_TYPE_REAL32 = tr.PARAM_TYPE_REAL32  # 9


def _value_bytes(msg: Message) -> bytes:
    """The four bytes of PARAM_VALUE's ``param_value`` as they came on the wire."""
    buf = msg.get_msgbuf() if hasattr(msg, "get_msgbuf") else None
    if isinstance(buf, bytes | bytearray) and len(buf) > 2 and buf[0] in (0xFD, 0xFE):
        header = 10 if buf[0] == 0xFD else 6
        # param_value is the payload's first field; MAVLink 2 drops trailing zero bytes.
        return bytes(buf[header:header + min(4, buf[1])]).ljust(4, b"\x00")
    # A message built here, never packed: round-trip the float (exact but for NaN payloads).
    return struct.pack("<f", float(msg.param_value))


def param_value(msg: Message) -> float | int:
    """PARAM_VALUE's value decoded by its ``param_type``, bytewise as PX4 sends it.

    REAL32 is the float; the integer types are the leading bytes of the float
    field read as that integer (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``).
    Bytes are taken from the received payload so that integers whose bit pattern is
    a float NaN survive.
    """
    fmt = _INT_FORMATS.get(int(msg.param_type))
    if fmt is None:
        return float(msg.param_value)
    raw = _value_bytes(msg)
    return int(struct.unpack_from(fmt, raw)[0])


def encode_int_param(value: int, param_type: int = PARAM_TYPE_INT32) -> float:
    """The float whose four bytes are ``value`` (for a PARAM_SET of an integer parameter)."""
    fmt = _INT_FORMATS[int(param_type)]
    raw = struct.pack(fmt, int(value)).ljust(4, b"\x00")
    return float(struct.unpack("<f", raw)[0])


def param_set_msg(target_system: int, name: str, value: float | int, param_type: int,
                  target_component: int = 1) -> Message:  # fmt: skip
    """PARAM_SET with PX4's typed encoding (integers bytewise)."""
    wire = encode_int_param(int(value), param_type) if param_type in _INT_FORMATS else float(
        value
    )
    return mav.MAVLink_param_set_message(
        target_system=target_system, target_component=target_component,
        param_id=name.encode("ascii")[:16], param_value=wire, param_type=int(param_type),
    )  # fmt: skip


@dataclass(frozen=True)
class Limits:
    """A PX4 fixed-wing's flight envelope from its parameters.

    Attributes
    ----------
    airspeed_trim_mps, airspeed_min_mps, airspeed_max_mps : float
        ``FW_AIRSPD_TRIM``/``MIN``/``MAX`` [m/s].
    roll_limit_deg : float
        ``FW_R_LIM`` [deg], the bank limit of its turns.
    """

    airspeed_trim_mps: float
    airspeed_min_mps: float
    airspeed_max_mps: float
    roll_limit_deg: float

    @classmethod
    def from_params(cls, params: dict[str, float]) -> Limits:
        """From parameter values by name (:data:`REACH_PARAMS`); KeyError if one is missing."""
        return cls(float(params["FW_AIRSPD_TRIM"]), float(params["FW_AIRSPD_MIN"]),
                   float(params["FW_AIRSPD_MAX"]), float(params["FW_R_LIM"]))  # fmt: skip

    def max_turn_rate_rad_s(self, speed_mps: float, efficiency: float = 1.0) -> float:
        """``efficiency g tan(FW_R_LIM) / V`` at V = max(``speed_mps``, ``FW_AIRSPD_MIN``)."""
        v = max(speed_mps, self.airspeed_min_mps)
        accel = vehicle.GRAVITY_MPS2 * math.tan(math.radians(self.roll_limit_deg))
        return vehicle.max_turn_rate_rad_s(v, accel, self.roll_limit_deg, efficiency)


def turn_limit(limits: Limits, efficiency: float = 1.0) -> TurnLimit:
    """The planner's turn limit of a PX4 fixed-wing.

    PX4's heading set-point carries no lateral-acceleration limit (ArduPlane's p3):
    the bank limit alone bounds the turn, ``a = g tan(FW_R_LIM)``. The turn rate is
    computed at no less than ``FW_AIRSPD_MIN``, not the trim speed: the SIH plane flies
    11-14 m/s and never reaches its 15 m/s trim, so the trim speed would promise a
    wider turn than it flies.
    """
    accel = vehicle.GRAVITY_MPS2 * math.tan(math.radians(limits.roll_limit_deg))
    return TurnLimit(accel, limits.roll_limit_deg, limits.airspeed_min_mps, efficiency)


# ----------------------------------------------------------------------------- telemetry


def set_message_interval_command(target_system: int, msg_id: int, rate_hz: float | None,
                                 target_component: int = 1) -> Message:  # fmt: skip
    """``MAV_CMD_SET_MESSAGE_INTERVAL`` at ``rate_hz`` of PX4's (simulated) time.

    ``None`` stops the message (-1). PX4 reads an interval of 0 as "its default for
    this link's mode", not as "what it streamed at start", so a rate is always given.
    """
    if rate_hz is not None and not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"a message rate must be a positive number of Hz, not {rate_hz}")
    return tr.set_message_interval_command(
        target_system, msg_id, None if rate_hz is None else 1.0 / rate_hz, target_component
    )


def vehicle_time_s(msg: Message) -> float | None:
    """PX4's clock from a message it sent: ``time_boot_ms`` [s], or None if it has none."""
    ms = getattr(msg, "time_boot_ms", None)
    return None if ms is None else float(ms) / 1000.0


def to_px4_amsl_m(alt_m: float, alt_shift_m: float) -> float:
    """A scenario altitude AMSL as PX4 (home at 0 m AMSL, shifted by ``alt_shift_m``) flies it."""
    return alt_m - alt_shift_m


def from_px4_amsl_m(alt_m: float, alt_shift_m: float) -> float:
    """An altitude PX4 reported, in the scenario's AMSL."""
    return alt_m + alt_shift_m
