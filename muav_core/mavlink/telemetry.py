"""What an aircraft sends, on the wire: the telemetry the emulated fleet streams and the
mirror publishes (GLOBAL_POSITION_INT, VFR_HUD, ATTITUDE, SYS_STATUS, SYSTEM_TIME,
AUTOPILOT_VERSION, HOME_POSITION), from SI values.

Conventions as in :mod:`muav_core.mavlink.translate` (degE7, millimetres, centidegrees
and centimetres per second on the wire; SI with unit-suffixed names here). Decoding is
:mod:`muav_core.mavlink.events`.
"""

from __future__ import annotations

import math
from typing import Any

from muav_core.geometry import ned_to_geodetic, wrap_pi_scalar
from muav_core.mavlink.translate import UINT16_MAX, mav, t_to_ms, t_to_usec

Message = Any


def _cdeg(angle_rad: float) -> int:
    """Angle to centidegrees in [0, 36000)."""
    c = int(round(math.degrees(angle_rad) % 360.0 * 100.0))
    return 0 if c >= 36000 else c


def _clamp_i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


def global_position_msg(
    t_s: float,
    north_m: float,
    east_m: float,
    down_m: float,
    vn_mps: float,
    ve_mps: float,
    vd_mps: float,
    origin: tuple[float, float, float],
) -> Message:
    """GLOBAL_POSITION_INT from a local NED state; ``hdg`` is the course over ground."""
    lat_deg, lon_deg, alt_m = ned_to_geodetic(north_m, east_m, down_m, origin)
    moving = math.hypot(vn_mps, ve_mps) > 1e-6
    hdg = _cdeg(math.atan2(ve_mps, vn_mps)) if moving else UINT16_MAX
    return mav.MAVLink_global_position_int_message(
        time_boot_ms=t_to_ms(t_s),
        lat=int(round(lat_deg * 1e7)),
        lon=int(round(lon_deg * 1e7)),
        alt=int(round(alt_m * 1000.0)),
        relative_alt=int(round(-down_m * 1000.0)),
        vx=_clamp_i16(vn_mps * 100.0),
        vy=_clamp_i16(ve_mps * 100.0),
        vz=_clamp_i16(vd_mps * 100.0),
        hdg=hdg,
    )


def no_fix_global_position_msg(t_s: float) -> Message:
    """GLOBAL_POSITION_INT before a position fix: zeros, as ArduPilot sends it."""
    return mav.MAVLink_global_position_int_message(
        time_boot_ms=t_to_ms(t_s), lat=0, lon=0, alt=0, relative_alt=0, vx=0, vy=0, vz=0,
        hdg=UINT16_MAX,
    )  # fmt: skip


def vfr_hud_msg(
    airspeed_mps: float,
    groundspeed_mps: float,
    heading_rad: float,
    alt_m: float,
    climb_mps: float = 0.0,
    throttle_pct: int = 50,
) -> Message:
    """VFR_HUD; ``heading`` is the vehicle heading in integer degrees [0, 360)."""
    hdg = int(round(math.degrees(heading_rad) % 360.0)) % 360
    return mav.MAVLink_vfr_hud_message(
        airspeed=airspeed_mps,
        groundspeed=groundspeed_mps,
        heading=hdg,
        throttle=throttle_pct,
        alt=alt_m,
        climb=climb_mps,
    )


def attitude_msg(
    t_s: float, roll_rad: float, pitch_rad: float, yaw_rad: float, yaw_rate_radps: float
) -> Message:
    """ATTITUDE; ``yaw`` in [-pi, pi)."""
    return mav.MAVLink_attitude_message(
        time_boot_ms=t_to_ms(t_s),
        roll=roll_rad,
        pitch=pitch_rad,
        yaw=wrap_pi_scalar(yaw_rad),
        rollspeed=0.0,
        pitchspeed=0.0,
        yawspeed=yaw_rate_radps,
    )


_SENSORS = (
    int(mav.MAV_SYS_STATUS_SENSOR_3D_GYRO)
    | int(mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL)
    | int(mav.MAV_SYS_STATUS_SENSOR_GPS)
    | int(mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL)
    | int(mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION)
    | int(mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION)
    | int(mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
)


def sys_status_msg(
    prearm_ok: bool,
    load_pct: float,
    errors_comm: int,
    errors_count: tuple[int, int, int, int] = (0, 0, 0, 0),
) -> Message:
    """SYS_STATUS with healthy simulated sensors and the input-error counters."""
    sensors = _SENSORS | (int(mav.MAV_SYS_STATUS_PREARM_CHECK) if prearm_ok else 0)

    def u16(v: int) -> int:
        return min(max(int(v), 0), UINT16_MAX)

    return mav.MAVLink_sys_status_message(
        onboard_control_sensors_present=sensors | int(mav.MAV_SYS_STATUS_PREARM_CHECK),
        onboard_control_sensors_enabled=sensors,
        onboard_control_sensors_health=sensors,
        load=u16(round(load_pct * 10.0)),
        voltage_battery=12600,
        current_battery=-1,
        battery_remaining=-1,
        drop_rate_comm=0,
        errors_comm=u16(errors_comm),
        errors_count1=u16(errors_count[0]),
        errors_count2=u16(errors_count[1]),
        errors_count3=u16(errors_count[2]),
        errors_count4=u16(errors_count[3]),
    )


def system_time_msg(t_s: float, unix_epoch_usec: int) -> Message:
    """SYSTEM_TIME: boot time ``t_s`` and UNIX time ``unix_epoch_usec + t_s`` (0 = unknown)."""
    unix = unix_epoch_usec + t_to_usec(t_s) if unix_epoch_usec > 0 else 0
    return mav.MAVLink_system_time_message(time_unix_usec=unix, time_boot_ms=t_to_ms(t_s))


def autopilot_version_msg(uid: int) -> Message:
    """AUTOPILOT_VERSION of the emulated autopilot (MAVLink 2, COMMAND_INT capable)."""
    caps = (
        int(mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        | int(mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
        | int(mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
    )
    return mav.MAVLink_autopilot_version_message(
        capabilities=caps,
        flight_sw_version=(4 << 24) | (7 << 16),  # reports itself like ArduPlane 4.7
        middleware_sw_version=0,
        os_sw_version=0,
        board_version=0,
        flight_custom_version=[0] * 8,
        middleware_custom_version=[0] * 8,
        os_custom_version=[0] * 8,
        vendor_id=0,
        product_id=0,
        uid=uid,
    )


def home_position_msg(origin: tuple[float, float, float], t_s: float = 0.0) -> Message:
    """HOME_POSITION at the base (local frame origin)."""
    return mav.MAVLink_home_position_message(
        latitude=int(round(origin[0] * 1e7)),
        longitude=int(round(origin[1] * 1e7)),
        altitude=int(round(origin[2] * 1000.0)),
        x=0.0,
        y=0.0,
        z=0.0,
        q=[1.0, 0.0, 0.0, 0.0],
        approach_x=0.0,
        approach_y=0.0,
        approach_z=0.0,
        time_usec=t_to_usec(t_s),
    )
