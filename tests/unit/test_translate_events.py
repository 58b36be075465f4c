"""The ground station's edge: ``events.event_from_msg`` on every message type it reads.

Each event must say what the ``parse_*`` function of its message says, for hostile
field values too (out of range, NaN, invalid text), and keep the sender's ids.
Bounded for CI: each property runs at most 100 examples (about 2 s in all).
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muav_core import config
from muav_core.mavlink import events as rx
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink.selective_udp import RawFrame
from muav_core.types import RadarMeasurement

MAV = tr.mav
SC = config.paper_scenario()
PROPS = settings(max_examples=100, deadline=None)

u8 = st.integers(0, 255)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
i16 = st.integers(-32768, 32767)
i32 = st.integers(-(2**31), 2**31 - 1)
f32 = st.floats(width=32)  # NaN and infinities included


def _wire(msg: Any, sysid: int = 1, compid: int = 1) -> Any:
    """``msg`` as a link decodes it after ``sysid``/``compid`` sent it."""
    return MAV.MAVLink(None).decode(bytearray(msg.pack(MAV.MAVLink(None, sysid, compid))))


def _ev(msg: Any, sysid: int = 1, compid: int = 1) -> rx.Event:
    return rx.event_from_msg(_wire(msg, sysid, compid))


def _same(a: float | None, b: float | None) -> bool:
    """Equal, NaN equal to NaN (what a parse function passed through, the event passes)."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _radar(**kw: Any) -> Any:
    m = RadarMeasurement(t_s=12.0, receiver_id=0, range_m=3000.0, range_rate_mps=-4.0,
                         range_std_m=5.0, range_rate_std_mps=0.5, rx_north_m=100.0,
                         rx_east_m=-50.0, rx_vn_mps=10.0, rx_ve_mps=1.0, target_id=1)
    msg = tr.radar_to_msg(m, SC.radar.carrier_hz, SC.base.origin,
                          flags=tr.RADAR_FLAG_SIMULATED | tr.RADAR_FLAG_LOCKSTEP)
    for k, v in kw.items():
        setattr(msg, k, v)
    return msg


# ----------------------------------------------------------------------------- each type


@pytest.mark.parametrize(("msg", "sysid", "autopilot", "gcs"), [
    (tr.heartbeat_msg(tr.PlaneMode.GUIDED, True), 3, True, False),
    (tr.payload_heartbeat_msg(), 3, False, False),
    (tr.gcs_heartbeat_msg(), 7, False, True),  # MAV_TYPE_GCS
    (tr.heartbeat_msg(tr.PlaneMode.AUTO, False), 255, True, True),  # sysid 255 is a GCS
])  # fmt: skip
def test_heartbeat_event(msg: Any, sysid: int, autopilot: bool, gcs: bool) -> None:
    ev = _ev(msg, sysid, 158)
    assert isinstance(ev, rx.HeartbeatEvent) and (ev.sysid, ev.compid) == (sysid, 158)
    assert (ev.is_autopilot, ev.is_gcs) == (autopilot, gcs)
    assert ev.armed == bool(msg.base_mode & int(MAV.MAV_MODE_FLAG_SAFETY_ARMED))
    assert (ev.mav_type, ev.autopilot, ev.base_mode, ev.custom_mode, ev.system_status) == (
        msg.type, msg.autopilot, msg.base_mode, msg.custom_mode, msg.system_status)


def test_radar_event_carries_the_exact_time_of_validity_and_the_measurement() -> None:
    msg = _radar(time_usec=12_000_001)
    ev = _ev(msg, 2, tr.COMP_ID_PERIPHERAL)
    assert isinstance(ev, rx.RadarEvent)
    assert (ev.sysid, ev.compid, ev.time_usec, ev.flags) == (
        2, tr.COMP_ID_PERIPHERAL, 12_000_001, tr.RADAR_FLAG_SIMULATED | tr.RADAR_FLAG_LOCKSTEP)
    assert ev.meas == tr.radar_from_msg(_wire(msg, 2, tr.COMP_ID_PERIPHERAL))
    assert ev.meas.receiver_id == 2 and ev.t_s == ev.reported_s == 12.000001


@pytest.mark.parametrize("bad", [{"delay": math.nan}, {"rx_vn": math.inf},
                                 {"doppler_std": -math.inf}, {"carrier_freq": 0.0},
                                 {"carrier_freq": -1e9}])  # fmt: skip
def test_invalid_radar_is_malformed_with_the_parse_reason(bad: dict[str, float]) -> None:
    msg = _radar(**bad)
    with pytest.raises(tr.WireError) as err:
        tr.radar_from_msg(_wire(msg, 2, 158))
    ev = _ev(msg, 2, 158)
    assert ev == rx.MalformedEvent(2, 158, "MUAV_RADAR_MEASUREMENT", str(err.value))


def test_position_event_without_fix_and_with_unknown_course() -> None:
    ev = _ev(tm.no_fix_global_position_msg(4.2), 1, 1)
    assert isinstance(ev, rx.PositionEvent) and not ev.has_fix and ev.course_rad is None
    assert ev.time_boot_s == ev.reported_s == 4.2
    moving = _ev(tm.global_position_msg(5.0, 100.0, 0.0, -80.0, 0.0, 12.0, 0.0, SC.base.origin))
    assert isinstance(moving, rx.PositionEvent) and moving.has_fix
    assert moving.relative_alt_m == pytest.approx(80.0, abs=1e-3)
    assert moving.course_rad == pytest.approx(math.pi / 2, abs=1e-4)  # due east
    assert (moving.vn_mps, moving.ve_mps) == (0.0, 12.0)


def test_attitude_hud_and_sys_status_events() -> None:
    att = _ev(tm.attitude_msg(2.5, 0.1, -0.2, 3.0, 0.05), 4, 1)
    assert isinstance(att, rx.AttitudeEvent) and (att.sysid, att.compid) == (4, 1)
    assert att.time_boot_s == att.reported_s == 2.5 and att.yaw_rad == pytest.approx(3.0)
    hud = _ev(tm.vfr_hud_msg(21.0, 19.5, math.radians(270.0), 95.0, 1.5, 60))
    assert isinstance(hud, rx.HudEvent) and hud.heading_rad == pytest.approx(-math.pi / 2)
    assert (hud.airspeed_mps, hud.groundspeed_mps, hud.throttle_pct) == (21.0, 19.5, 60)
    ss = _ev(tm.sys_status_msg(True, 12.5, 9, (1, 2, 3, 70000)), 2, 1)
    assert isinstance(ss, rx.SysStatusEvent) and ss.prearm_ok
    assert (ss.load_pct, ss.errors_comm, ss.errors_count) == (12.5, 9, (1, 2, 3, 65535))
    assert not _ev(tm.sys_status_msg(False, 0.0, 0)).prearm_ok  # type: ignore[union-attr]


def test_system_time_and_timesync_carry_the_senders_clock() -> None:
    st_ = _ev(tm.system_time_msg(2.5, 1_700_000_000_000_000), 3, 1)
    assert isinstance(st_, rx.SystemTimeEvent) and st_.time_boot_s == st_.reported_s == 2.5
    assert st_.time_unix_s == pytest.approx(1_700_000_002.5)
    assert _ev(tm.system_time_msg(2.5, 0)).time_unix_s is None  # type: ignore[union-attr]
    req = _ev(MAV.MAVLink_timesync_message(tc1=0, ts1=7_250_000_000), 3, 1)
    assert isinstance(req, rx.TimesyncEvent) and req.is_request and req.reported_s == 7.25
    rep = _ev(MAV.MAVLink_timesync_message(tc1=9_500_000_000, ts1=123), 3, 1)
    assert isinstance(rep, rx.TimesyncEvent) and not rep.is_request and rep.reported_s == 9.5


def test_command_ack_event_says_whom_it_answers() -> None:
    ack = tr.command_ack_msg(tr.CMD_ARM_DISARM, tr.RESULT_FAILED, 254, 158)
    ev = _ev(ack, 2, 1)
    assert ev == rx.CommandAckEvent(2, 1, tr.CMD_ARM_DISARM, tr.RESULT_FAILED, 254, 158)


def test_param_value_and_statustext_text() -> None:
    pv = tr.param_value_msg("ROLL_LIMIT_DEG", math.nan)
    ev = _ev(pv, 1, 1)
    assert isinstance(ev, rx.ParamValueEvent) and ev.name == "ROLL_LIMIT_DEG"
    assert math.isnan(ev.value)  # passed on: the ParamReader refuses it
    bad = MAV.MAVLink_statustext_message(severity=tr.SEVERITY_WARNING, text=b"Arm: \xff\xfe",
                                         id=0, chunk_seq=0)  # fmt: skip
    txt = _ev(bad, 1, 1)
    assert txt == rx.StatusTextEvent(1, 1, tr.SEVERITY_WARNING, "Arm: \ufffd\ufffd")


def test_mission_request_and_ack_events() -> None:
    req = _ev(tr.mission_request_int_msg(255, 190, 2), 1, 1)
    assert req == rx.MissionRequestEvent(1, 1, 2, 255, 190, tr.MISSION_TYPE_MISSION, True)
    plain = MAV.MAVLink_mission_request_message(255, 190, 1, 1)  # a fence request
    assert _ev(plain) == rx.MissionRequestEvent(1, 1, 1, 255, 190, 1, False)
    ack = _ev(tr.mission_ack_msg(254, 190, tr.MISSION_DENIED))
    assert ack == rx.MissionAckEvent(1, 1, tr.MISSION_DENIED, 254, 190, tr.MISSION_TYPE_MISSION)


def test_undecoded_frames_and_unread_types_keep_the_sender() -> None:
    att = bytes(tm.attitude_msg(1.0, 0.0, 0.0, 0.0, 0.0).pack(MAV.MAVLink(None, 5, 158)))
    raw = RawFrame(att, 5, 30)
    raw.append(att)
    assert rx.event_from_msg(raw) == rx.UndecodedEvent(5, 158, 30, 2)
    other = _ev(MAV.MAVLink_scaled_pressure_message(0, 1013.0, 0.0, 2000), 6, 1)
    assert other == rx.OtherEvent(6, 1, "SCALED_PRESSURE")
    assert other.sysid == 6  # what the station needs of it: who is alive


def test_events_are_immutable() -> None:
    ev = _ev(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
    with pytest.raises(AttributeError):
        ev.sysid = 9  # type: ignore[misc]


# ----------------------------------------------------------------------------- parse parity


@PROPS
@given(t_ms=u32, lat=i32, lon=i32, alt=i32, rel=i32, vx=i16, vy=i16, vz=i16, hdg=u16)
def test_position_event_reads_hostile_fields_in_si_units(
    t_ms: int, lat: int, lon: int, alt: int, rel: int, vx: int, vy: int, vz: int, hdg: int
) -> None:
    m = _wire(MAV.MAVLink_global_position_int_message(t_ms, lat, lon, alt, rel, vx, vy, vz, hdg))
    ev = rx.event_from_msg(m)
    assert isinstance(ev, rx.PositionEvent)
    course = None if hdg == 65535 else math.remainder(math.radians(hdg / 100.0), 2 * math.pi)
    assert (ev.time_boot_s, ev.lat_deg, ev.lon_deg, ev.alt_m, ev.relative_alt_m, ev.vn_mps,
            ev.ve_mps, ev.vd_mps, ev.has_fix) == (
        t_ms / 1000.0, lat * 1e-7, lon * 1e-7, alt * 1e-3, rel * 1e-3, vx / 100.0, vy / 100.0,
        vz / 100.0, not (lat == 0 and lon == 0))  # fmt: skip
    assert (ev.course_rad is None) == (course is None)
    if course is not None and ev.course_rad is not None:
        assert abs(math.remainder(ev.course_rad - course, 2 * math.pi)) < 1e-12
        assert -math.pi <= ev.course_rad < math.pi


@PROPS
@given(t_ms=u32, a=st.lists(f32, min_size=4, max_size=4), heading=i16,
       h=st.lists(f32, min_size=4, max_size=4), throttle=u16)
def test_attitude_and_hud_events_read_hostile_fields_in_si_units(
    t_ms: int, a: list[float], heading: int, h: list[float], throttle: int
) -> None:
    m = _wire(MAV.MAVLink_attitude_message(t_ms, a[0], a[1], a[2], 0.0, 0.0, a[3]))
    ev = rx.event_from_msg(m)
    assert isinstance(ev, rx.AttitudeEvent)
    assert ev.time_boot_s == t_ms / 1000.0
    assert all(_same(x, float(y)) for x, y in zip(
        (ev.roll_rad, ev.pitch_rad, ev.yaw_rad, ev.yaw_rate_radps), (m.roll, m.pitch, m.yaw,
                                                                     m.yawspeed), strict=True))
    m = _wire(MAV.MAVLink_vfr_hud_message(h[0], h[1], heading, throttle, h[2], h[3]))
    hv = rx.event_from_msg(m)
    assert isinstance(hv, rx.HudEvent)
    assert all(_same(x, float(y)) for x, y in zip(
        (hv.airspeed_mps, hv.groundspeed_mps, hv.alt_m, hv.climb_mps),
        (m.airspeed, m.groundspeed, m.alt, m.climb), strict=True))  # fmt: skip
    assert hv.throttle_pct == throttle and -math.pi <= hv.heading_rad < math.pi
    assert abs(math.remainder(hv.heading_rad - math.radians(heading), 2 * math.pi)) < 1e-12


@PROPS
@given(mtype=u8, autopilot=u8, base=u8, custom=u32, status=u8, sysid=st.integers(1, 255),
       health=u32, load=u16, errs=st.lists(u16, min_size=5, max_size=5), boot=u32,
       unix=st.integers(0, 2**64 - 1))
def test_heartbeat_sys_status_system_time_read_hostile_fields(
    mtype: int, autopilot: int, base: int, custom: int, status: int, sysid: int, health: int,
    load: int, errs: list[int], boot: int, unix: int,
) -> None:
    m = _wire(MAV.MAVLink_heartbeat_message(mtype, autopilot, base, custom, status, 3), sysid)
    ev = rx.event_from_msg(m)
    assert isinstance(ev, rx.HeartbeatEvent)
    assert (ev.sysid, ev.mav_type, ev.custom_mode) == (sysid, mtype, custom)
    assert ev.armed == bool(base & int(MAV.MAV_MODE_FLAG_SAFETY_ARMED))
    assert ev.is_autopilot == (autopilot != int(MAV.MAV_AUTOPILOT_INVALID))
    assert ev.is_gcs == (sysid == tr.GCS_SYSID or mtype == int(MAV.MAV_TYPE_GCS))
    m = _wire(MAV.MAVLink_sys_status_message(0, 0, health, load, 0, 0, 0, 0, *errs), sysid)
    sv = rx.event_from_msg(m)
    assert isinstance(sv, rx.SysStatusEvent)
    prearm = bool(health & int(MAV.MAV_SYS_STATUS_PREARM_CHECK))
    assert (sv.sysid, sv.prearm_ok, sv.load_pct, sv.errors_comm, sv.errors_count) == (
        sysid, prearm, load / 10.0, errs[0], tuple(errs[1:]))
    m = _wire(MAV.MAVLink_system_time_message(unix, boot), sysid)
    tv = rx.event_from_msg(m)
    assert isinstance(tv, rx.SystemTimeEvent)
    assert (tv.time_boot_s, tv.time_unix_s) == (boot / 1000.0, None if unix == 0 else unix / 1e6)


@PROPS
@given(name=st.binary(max_size=16), value=f32, sev=u8, text=st.binary(max_size=50),
       command=u16, result=u8)
def test_param_value_statustext_and_ack_read_hostile_fields(
    name: bytes, value: float, sev: int, text: bytes, command: int, result: int
) -> None:
    m = _wire(MAV.MAVLink_param_value_message(name, value, 9, 1, 0))
    pv = rx.event_from_msg(m)
    assert isinstance(pv, rx.ParamValueEvent)
    assert pv.name == tr.param_name(m) and _same(pv.value, float(m.param_value))
    m = _wire(MAV.MAVLink_statustext_message(sev, text, 0, 0))
    got = rx.event_from_msg(m)
    assert isinstance(got, rx.StatusTextEvent) and got.severity == sev
    raw = m.text if isinstance(m.text, bytes | bytearray) else m.text.encode("utf-8", "replace")
    expected = raw.decode("utf-8", "replace") if isinstance(raw, bytes | bytearray) else raw
    assert got.text == str(expected).rstrip("\x00")
    m = _wire(MAV.MAVLink_command_ack_message(command, result, 0, 0, 255, 190))
    av = rx.event_from_msg(m)
    assert isinstance(av, rx.CommandAckEvent)
    assert (av.sysid, av.command, av.result, av.target_system) == (1, command, result, 255)


doubles = st.floats(width=64)


@PROPS
@given(f=st.fixed_dictionaries({
    "time_usec": st.integers(0, 2**64 - 1), "delay": doubles, "doppler": doubles,
    "carrier_freq": doubles, "delay_std": doubles, "doppler_std": doubles,
    "rx_north": doubles, "rx_east": doubles, "rx_down": doubles, "rx_vn": doubles,
    "rx_ve": doubles, "rx_vd": doubles, "lat": i32, "lon": i32, "alt": i32, "flags": u16,
    "target_id": u8,
}))  # fmt: skip
def test_radar_event_is_malformed_exactly_when_radar_from_msg_refuses(f: dict[str, Any]) -> None:
    m = _wire(MAV.MAVLink_muav_radar_measurement_message(**f), 2, 158)
    ev = rx.event_from_msg(m)
    try:
        meas = tr.radar_from_msg(m)
    except tr.WireError as e:
        assert ev == rx.MalformedEvent(2, 158, "MUAV_RADAR_MEASUREMENT", str(e))
        return
    assert isinstance(ev, rx.RadarEvent)
    assert (ev.meas, ev.time_usec, ev.flags) == (meas, f["time_usec"], f["flags"])
