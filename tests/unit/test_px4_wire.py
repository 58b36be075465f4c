"""PX4's wire encodings (``muav_core.mavlink.px4``) against pymavlink and the recorded flight.

The encodings are checked byte for byte against pymavlink's own ``common`` dialect and
its PX4 mode table (``mavutil.px4_map``); the facts against
``tests/data/px4_heading_steps.tlog``, a flight of the real PX4 SITL.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common

from muav_core import vehicle
from muav_core.geometry import wrap_pi_scalar
from muav_core.mavlink import events as rx
from muav_core.mavlink import px4
from muav_core.mavlink import translate as tr
from muav_core.mavlink.local_links import read_tlog

TLOG = Path(__file__).resolve().parents[1] / "data" / "px4_heading_steps.tlog"


def _packed(msg: object) -> bytes:
    """``msg`` packed by pymavlink's common dialect as system 255, component 190."""
    mav = common.MAVLink(None, srcSystem=255, srcComponent=190)
    return bytes(msg.pack(mav))  # type: ignore[attr-defined]


def _ours(msg: object) -> bytes:
    mav = tr.mav.MAVLink(None, srcSystem=255, srcComponent=190)
    return bytes(msg.pack(mav))  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", ["LOITER", "TAKEOFF", "OFFBOARD", "POSCTL", "RTL", "LAND",
                                  "MISSION", "MANUAL", "ALTCTL", "STABILIZED", "ACRO"])
def test_custom_modes_are_pymavlinks_px4_modes(name: str) -> None:
    _base, main, sub = mavutil.px4_map[name]
    mode = px4.custom_mode(main, sub)
    assert px4.split_mode(mode) == (main, sub)
    # pymavlink names a PX4 HEARTBEAT's mode from the same bits.
    assert mavutil.interpret_px4_mode(0, mode) == name
    expected = f"AUTO.{name}" if main == px4.MainMode.AUTO else name
    assert px4.mode_name(mode) == expected


def test_hold_is_auto_loiter_as_px4_reports_it() -> None:
    assert px4.HOLD == (4 << 16) | (3 << 24) == 0x03040000
    assert px4.mode_name(px4.HOLD) == "AUTO.LOITER"
    assert px4.mode_name(px4.custom_mode(4, 77)) == "AUTO.77"
    assert px4.mode_name(px4.custom_mode(42)) == "MODE42.0"
    with pytest.raises(ValueError):
        px4.custom_mode(256)


def test_set_mode_is_do_set_mode_with_main_and_sub() -> None:
    ours = px4.set_mode_command(2, px4.HOLD)
    ref = common.MAVLink_command_long_message(2, 1, common.MAV_CMD_DO_SET_MODE, 0,
                                              1, 4, 3, 0, 0, 0, 0)  # fmt: skip
    assert _ours(ours) == _packed(ref)


def test_takeoff_altitude_is_amsl_in_p7_with_nan_position() -> None:
    ours = px4.takeoff_command(1, 160.5)
    assert ours.command == common.MAV_CMD_NAV_TAKEOFF
    assert ours.param7 == pytest.approx(160.5)
    assert all(math.isnan(p) for p in (ours.param4, ours.param5, ours.param6))
    nan = float("nan")
    ref = common.MAVLink_command_long_message(1, 1, 22, 0, 0, 0, 0, nan, nan, nan, 160.5)
    assert _ours(ours) == _packed(ref)


def test_arm_is_component_arm_disarm() -> None:
    ref = common.MAVLink_command_long_message(3, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert _ours(px4.arm_command(3)) == _packed(ref)


@pytest.mark.parametrize("heading_deg", [0.0, 45.0, 90.0, 179.0, 181.0, 270.0, 359.5])
def test_heading_setpoint_is_a_reposition_3_km_ahead(heading_deg: float) -> None:
    lat, lon, alt = 40.2469, -111.6493, 100.0
    msg = px4.heading_setpoint_command(1, lat, lon, math.radians(heading_deg), alt)
    assert msg.get_type() == "COMMAND_INT"
    assert (msg.command, msg.frame) == (common.MAV_CMD_DO_REPOSITION, common.MAV_FRAME_GLOBAL_INT)
    assert (msg.param1, msg.param2, msg.param3) == (-1.0, 1.0, 0.0)  # p2 = 1: else UNSUPPORTED
    assert math.isnan(msg.param4) and msg.z == alt
    ref = common.MAVLink_command_int_message(1, 1, 5, 192, 0, 0, -1, 1, 0, float("nan"),
                                             msg.x, msg.y, alt)  # fmt: skip
    assert _ours(msg) == _packed(ref)
    # The point: 3 km away along the heading (the degE7 rounding is about 1 cm).
    back = px4.setpoint_heading_rad(msg, lat, lon)
    assert abs(math.degrees(wrap_pi_scalar(back - math.radians(heading_deg)))) < 1e-4
    dn = (msg.x * 1e-7 - lat) * math.pi / 180 * 6378137.0
    de = (msg.y * 1e-7 - lon) * math.pi / 180 * 6378137.0 * math.cos(math.radians(lat))
    assert math.hypot(dn, de) == pytest.approx(px4.LOOKAHEAD_M, rel=0.01)


def test_heading_setpoint_refuses_what_it_cannot_encode() -> None:
    with pytest.raises(tr.WireError):
        px4.heading_setpoint_command(1, math.nan, 0.0, 0.0, 100.0)
    with pytest.raises(tr.WireError):
        px4.heading_setpoint_command(1, 40.0, 0.0, 0.0, math.inf)


def _received(name: str, wire_value: float, param_type: int) -> Any:
    """A PARAM_VALUE as it arrives: packed by pymavlink's common dialect, then decoded."""
    msg = common.MAVLink_param_value_message(name.encode(), wire_value, param_type, 1000, 7)
    mav = tr.mav.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.decode(bytearray(_packed(msg)))


@pytest.mark.parametrize("value", [0, 1, 10, -1, 2**31 - 1, -(2**31), 123456789])
def test_int32_parameters_are_decoded_bytewise(value: int) -> None:
    wire = struct.unpack("<f", struct.pack("<i", value))[0]
    got = px4.param_value(_received("COM_DL_LOSS_T", wire, common.MAV_PARAM_TYPE_INT32))
    assert got == value and isinstance(got, int)
    # A float cast would read 10 as 1.4e-44: the cast is what bytewise encoding is not.
    assert px4.encode_int_param(value) == wire or math.isnan(wire)


def test_an_int32_whose_bytes_are_a_signalling_nan_survives() -> None:
    # 0x7F800001 is a signalling NaN as a float: converting through a double would quiet it.
    frame = bytearray(_packed(common.MAVLink_param_value_message(b"X", 0.0, 6, 1, 0)))
    frame[10:14] = struct.pack("<i", 0x7F800001)
    msg = common.MAVLink_param_value_message(b"X", 0.0, 6, 1, 0)
    msg._msgbuf = frame  # the bytes as they came, whatever the CRC
    assert px4.param_value(msg) == 0x7F800001


def test_small_int_types_and_real32() -> None:
    i8 = struct.unpack("<f", struct.pack("<b", -3) + b"\x00\x00\x00")[0]
    assert px4.param_value(_received("A", i8, common.MAV_PARAM_TYPE_INT8)) == -3
    u16 = struct.unpack("<f", struct.pack("<H", 40000) + b"\x00\x00")[0]
    assert px4.param_value(_received("B", u16, common.MAV_PARAM_TYPE_UINT16)) == 40000
    assert px4.param_value(_received("FW_R_LIM", 50.0, common.MAV_PARAM_TYPE_REAL32)) == 50.0


def test_param_set_of_an_integer_is_bytewise() -> None:
    msg = px4.param_set_msg(1, "NAV_DLL_ACT", 2, px4.PARAM_TYPE_INT32)
    raw = _ours(msg)
    assert struct.unpack_from("<i", raw, 10)[0] == 2  # param_value is the payload's first field
    real = px4.param_set_msg(1, "FW_R_LIM", 45.0, px4.PARAM_TYPE_REAL32)
    assert real.param_value == 45.0


def test_turn_limit_from_fw_params() -> None:
    lim = px4.Limits.from_params({"FW_AIRSPD_TRIM": 15.0, "FW_AIRSPD_MIN": 10.0,
                                  "FW_AIRSPD_MAX": 20.0, "FW_R_LIM": 50.0})  # fmt: skip
    tl = px4.turn_limit(lim)
    g_tan = vehicle.GRAVITY_MPS2 * math.tan(math.radians(50.0))
    # No p3 on PX4's set-point: the bank limit alone bounds the turn.
    assert tl.rate_rad_s(12.0) == pytest.approx(g_tan / 12.0)
    assert math.degrees(tl.rate_rad_s(12.0)) == pytest.approx(55.8, abs=0.1)
    # Never computed below FW_AIRSPD_MIN.
    assert tl.rate_rad_s(5.0) == pytest.approx(g_tan / 10.0)
    assert lim.max_turn_rate_rad_s(12.0) == pytest.approx(tl.rate_rad_s(12.0))
    with pytest.raises(KeyError):
        px4.Limits.from_params({"FW_R_LIM": 50.0})


def test_message_interval_rates_and_stop() -> None:
    on = px4.set_message_interval_command(1, 33, 10.0)
    assert (on.command, on.param1, on.param2) == (511, 33.0, 100000.0)
    off = px4.set_message_interval_command(1, 31, None)
    assert off.param2 == -1.0
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            px4.set_message_interval_command(1, 33, bad)


def test_is_px4_from_the_heartbeat() -> None:
    hb = rx.HeartbeatEvent(1, 1, 1, 12, 0, px4.HOLD, 3)
    assert px4.is_px4(hb)
    assert not px4.is_px4(hb._replace(autopilot=3))  # ArduPilot
    assert not px4.is_px4(hb._replace(compid=158))


def test_altitude_shift_round_trips() -> None:
    assert px4.to_px4_amsl_m(1500.0, 1400.0) == 100.0
    assert px4.from_px4_amsl_m(100.0, 1400.0) == 1500.0


# ----------------------------------------------------------------------------- the recording


def _tlog() -> list[tuple[int, bool, Any]]:
    return list(read_tlog(TLOG))


def test_recorded_px4_is_recognised_takes_off_and_flies_in_hold() -> None:
    changes: list[tuple[str, bool]] = []
    first_setpoint_after: tuple[str, bool] | None = None
    for _t, sent, m in _tlog():
        if sent and m.get_type() == "COMMAND_INT" and first_setpoint_after is None:
            first_setpoint_after = changes[-1]
        if sent or m.get_type() != "HEARTBEAT":
            continue
        e = rx.event_from_msg(m)
        assert px4.is_px4(e) and e.mav_type == px4.TYPE_FIXED_WING
        state = (px4.mode_name(e.custom_mode), e.armed)
        if not changes or changes[-1] != state:
            changes.append(state)
    # The log starts at the parameter reads, just before NAV_TAKEOFF and ARM: armed, PX4
    # takes off in AUTO.TAKEOFF and switches itself to Hold at the altitude.
    assert changes == [("AUTO.TAKEOFF", True), ("AUTO.LOITER", True)]
    assert first_setpoint_after == ("AUTO.LOITER", True)


def test_recorded_limits_decode_to_px4s_defaults() -> None:
    params = {tr.param_name(m): (px4.param_value(m), int(m.param_type))
              for _t, sent, m in _tlog() if not sent and m.get_type() == "PARAM_VALUE"}
    assert params["FW_R_LIM"] == (50.0, px4.PARAM_TYPE_REAL32)
    assert params["FW_AIRSPD_TRIM"] == (15.0, px4.PARAM_TYPE_REAL32)
    assert params["FW_AIRSPD_MIN"] == (10.0, px4.PARAM_TYPE_REAL32)
    assert params["FW_AIRSPD_MAX"] == (20.0, px4.PARAM_TYPE_REAL32)
    # Integer parameters, bytewise: the data-link loss action and timeout, the system id.
    assert params["NAV_DLL_ACT"] == (0, px4.PARAM_TYPE_INT32)
    # 10 s times the speed factor (2): PX4's SITL start-up scales it.
    assert params["COM_DL_LOSS_T"] == (20, px4.PARAM_TYPE_INT32)
    assert params["MAV_SYS_ID"] == (1, px4.PARAM_TYPE_INT32)


def test_recorded_setpoints_were_all_accepted_and_px4_never_signed() -> None:
    sent = acks = 0
    for _t, was_sent, m in _tlog():
        buf = m.get_msgbuf()
        if not was_sent:
            assert not (buf[0] == 0xFD and buf[2] & 1), "PX4 sent a signed frame"
        if was_sent and m.get_type() == "COMMAND_INT" and m.command == px4.CMD_DO_REPOSITION:
            sent += 1
        if not was_sent and m.get_type() == "COMMAND_ACK" and m.command == px4.CMD_DO_REPOSITION:
            assert m.result == tr.RESULT_ACCEPTED
            acks += 1
    assert sent >= 300 and acks == sent


def test_the_px4_model_flies_the_recorded_sequence_within_its_figure() -> None:
    from muav import calibrate, px4probe

    rec = px4probe.load_recording(TLOG)
    # The set-points decode back to the sequence's headings, in order, one run per step.
    runs: list[float] = []
    for _t, heading_rad, accel in rec.commands:
        deg = round(math.degrees(heading_rad) % 360.0, 3) % 360.0
        if not runs or runs[-1] != deg:
            runs.append(deg)
        assert accel == pytest.approx(vehicle.GRAVITY_MPS2 * math.tan(math.radians(50.0)))
    assert runs == [h % 360.0 for h, _hold in calibrate.SEQUENCE]
    sc = px4probe.score_recording(rec)
    assert sc["heading_rms_deg"] <= 2.5  # the figure the px4 profile is held to
    assert sc["first_order_10mps_heading_rms_deg"] > 10.0  # eq. 3 is far off PX4's turns
    assert 11.0 < sc["speed_mps"] < 14.5  # SIH flies below its 15 m/s trim
