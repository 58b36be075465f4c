"""translate: wire encodings <-> SI domain values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muav_core import vehicle
from muav_core.config import SPEED_OF_LIGHT_MPS
from muav_core.geometry import geodetic_to_ned, ned_to_geodetic
from muav_core.mavlink import events as rx
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink import vehicle_wire as vw
from muav_core.types import RadarMeasurement

ORIGIN = (40.2469, -111.6493, 1400.0)
MAV = tr.mav


def _wire(msg, sysid: int = 2):
    """Pack with sysid and decode, as a receiver would."""
    tx = MAV.MAVLink(None, sysid, 1)
    rx = MAV.MAVLink(None)
    return rx.decode(bytearray(msg.pack(tx)))


def _meas(r: float, rdot: float, n: float = 1500.0, e: float = 50.0) -> RadarMeasurement:
    return RadarMeasurement(
        t_s=17.0, receiver_id=2, range_m=r, range_rate_mps=rdot, range_std_m=math.sqrt(10.0),
        range_rate_std_mps=math.sqrt(10.0), rx_north_m=n, rx_east_m=e, rx_vn_mps=9.5,
        rx_ve_mps=-3.1,
    )


@settings(max_examples=300, deadline=None)
@given(
    r=st.floats(1.0, 5e4),
    rdot=st.floats(-80.0, 80.0),
    fc=st.sampled_from([1e9, 2.4e9 + 17.3, 433.92e6]),
    n=st.floats(-2e4, 2e4),
    e=st.floats(-2e4, 2e4),
)
def test_radar_round_trip(r: float, rdot: float, fc: float, n: float, e: float) -> None:
    m = _meas(r, rdot, n, e)
    got = tr.radar_from_msg(_wire(tr.radar_to_msg(m, fc, ORIGIN, rx_down_m=-100.0)))
    assert got.receiver_id == 2
    assert got.t_s == m.t_s
    # Receiver state travels as doubles: exact.
    assert (got.rx_north_m, got.rx_east_m, got.rx_vn_mps, got.rx_ve_mps) == (
        m.rx_north_m, m.rx_east_m, m.rx_vn_mps, m.rx_ve_mps)
    # Range and range rate: exact where a double exists, else within one ulp.
    assert abs(got.range_m - r) <= math.ulp(r)
    assert abs(got.range_rate_mps - rdot) <= math.ulp(rdot) + 1e-300
    assert got.range_std_m == pytest.approx(m.range_std_m, rel=1e-15)
    assert got.range_rate_std_mps == pytest.approx(m.range_rate_std_mps, rel=1e-15)


def test_radar_mostly_bit_exact() -> None:
    rng = np.random.default_rng(3)
    exact = 0
    for r, rdot in zip(rng.uniform(500, 2e4, 400), rng.normal(0, 20, 400), strict=True):
        got = tr.radar_from_msg(_wire(tr.radar_to_msg(_meas(float(r), float(rdot)), 1e9, ORIGIN)))
        exact += got.range_m == r and got.range_rate_mps == rdot
    assert exact >= 0.8 * 400


def test_radar_physical_units_on_wire() -> None:
    m = _meas(3000.0, -12.0)
    msg = tr.radar_to_msg(m, 1e9, ORIGIN, rx_down_m=-100.0)
    assert msg.delay == pytest.approx(3000.0 / SPEED_OF_LIGHT_MPS, rel=1e-15)
    assert msg.doppler == pytest.approx(12.0 * 1e9 / SPEED_OF_LIGHT_MPS, rel=1e-15)
    assert msg.carrier_freq == 1e9
    assert msg.time_usec == 17_000_000
    lat, lon, alt = ned_to_geodetic(1500.0, 50.0, -100.0, ORIGIN)
    assert (msg.lat, msg.lon) == (round(lat * 1e7), round(lon * 1e7))
    assert msg.alt == round(alt * 1000)  # ellipsoidal: includes the earth's curvature


def test_radar_from_a_receiver_far_off_the_ellipsoid_still_packs() -> None:
    # 12 000 km east in the base's tangent plane is ~7200 km up: beyond int32 mm. The
    # payload interpolates such points across a jump of the position fix (fuzz-found).
    import dataclasses

    m = dataclasses.replace(_meas(3000.0, 1.0), rx_east_m=1.2e7)
    msg = tr.radar_to_msg(m, 1e9, ORIGIN)
    assert msg.alt == 2**31 - 1
    got = tr.radar_from_msg(_wire(msg))
    assert got.rx_east_m == 1.2e7  # the local position travels exactly


def test_radar_rejects_non_finite() -> None:
    msg = tr.radar_to_msg(_meas(3000.0, 1.0), 1e9, ORIGIN)
    msg.delay = math.nan
    with pytest.raises(tr.WireError):
        tr.radar_from_msg(_wire(msg))


@settings(max_examples=500, deadline=None)
@given(st.floats(-20.0, 20.0))
def test_heading_decodes_to_command_on_wire(cmd_rad: float) -> None:
    deg = tr.heading_deg_on_wire(cmd_rad)
    assert 0.0 <= deg < 360.0 and float(np.float32(deg)) == deg
    msg = _wire(tr.heading_command_long(2, cmd_rad, 10.0))
    req = vw.decode_heading_change(msg.param1, msg.param2, msg.param3)
    assert req.result == tr.RESULT_ACCEPTED
    assert req.heading_rad == vehicle.command_on_wire(cmd_rad)  # bit for bit
    assert -math.pi <= req.heading_rad < math.pi


def test_heading_near_360_lands_on_zero() -> None:
    assert tr.heading_deg_on_wire(-1e-12) == 0.0
    assert tr.heading_deg_on_wire(math.radians(359.99999999)) == 0.0


@pytest.mark.parametrize(
    ("p1", "p2", "p3", "result"),
    [
        (1.0, 90.0, 10.0, tr.RESULT_ACCEPTED),
        (0.0, 0.0, 10.0, tr.RESULT_ACCEPTED),
        (2.0, 0.0, 10.0, tr.RESULT_ACCEPTED),  # cancel
        (2.0, math.nan, 10.0, tr.RESULT_DENIED),  # ArduPlane range-checks p2 first
        (1.0, math.nan, 10.0, tr.RESULT_DENIED),
        (1.0, math.inf, 10.0, tr.RESULT_DENIED),
        (1.0, 360.0, 10.0, tr.RESULT_DENIED),
        (1.0, -0.5, 10.0, tr.RESULT_DENIED),
        (3.0, 90.0, 10.0, tr.RESULT_DENIED),
        (0.5, 90.0, 10.0, tr.RESULT_DENIED),
        (math.nan, 90.0, 10.0, tr.RESULT_DENIED),
        (1.0, 90.0, math.nan, tr.RESULT_DENIED),
    ],
)
def test_heading_request_validation(p1: float, p2: float, p3: float, result: int) -> None:
    assert vw.decode_heading_change(p1, p2, p3).result == result


def test_heading_accel_clamped_like_arduplane() -> None:
    assert vw.decode_heading_change(1.0, 10.0, 0.0).accel_mps2 == 0.05
    assert vw.decode_heading_change(1.0, 10.0, 10.0).accel_mps2 == 10.0


def test_command_int_and_parse() -> None:
    msg = _wire(tr.heading_command_int(2, math.radians(90.0), 10.0), sysid=255)
    cmd = vw.vehicle_event_from_msg(msg)
    assert isinstance(cmd, vw.CommandEvent)
    assert cmd.is_int and cmd.command == tr.CMD_GUIDED_CHANGE_HEADING
    assert cmd.target_system == 2 and cmd.sysid == 255
    assert cmd.params[:3] == (1.0, 90.0, 10.0)
    long_ = vw.vehicle_event_from_msg(_wire(tr.do_set_mode_command(1, tr.PlaneMode.LOITER)))
    assert isinstance(long_, vw.CommandEvent)
    assert not long_.is_int and long_.params[:2] == (1.0, 12.0)


@settings(max_examples=100, deadline=None)
@given(n=st.floats(-2e4, 2e4), e=st.floats(-2e4, 2e4), psi=st.floats(-math.pi, math.pi))
def test_global_position_round_trip(n: float, e: float, psi: float) -> None:
    vn, ve = 10.0 * math.cos(psi), 10.0 * math.sin(psi)
    msg = _wire(tm.global_position_msg(12.3, n, e, -100.0, vn, ve, 0.0, ORIGIN))
    gp = rx.event_from_msg(msg)
    assert isinstance(gp, rx.PositionEvent)
    assert gp.sysid == 2 and gp.time_boot_s == pytest.approx(12.3, abs=1e-3)
    north_m, east_m, _down = geodetic_to_ned(gp.lat_deg, gp.lon_deg, gp.alt_m, ORIGIN)
    assert math.hypot(north_m - n, east_m - e) < 0.02  # degE7 ~ 1.1 cm
    assert gp.relative_alt_m == pytest.approx(100.0, abs=1e-3)
    assert gp.vn_mps == pytest.approx(vn, abs=0.006) and gp.ve_mps == pytest.approx(ve, abs=0.006)
    assert gp.course_rad is not None
    assert abs(math.remainder(gp.course_rad - psi, 2 * math.pi)) < math.radians(0.006)


def test_hud_attitude_heading() -> None:
    hud = rx.event_from_msg(_wire(tm.vfr_hud_msg(10.0, 10.0, math.radians(-90.4), 100.0)))
    assert hud.heading_rad == pytest.approx(math.radians(-90.0))
    assert _wire(tm.vfr_hud_msg(10.0, 10.0, math.radians(359.7), 100.0)).heading == 0
    att = rx.event_from_msg(_wire(tm.attitude_msg(1.0, 0.3, 0.0, 4.0, 0.1)))
    assert att.yaw_rad == pytest.approx(4.0 - 2 * math.pi, abs=1e-6)


def test_heartbeat_and_gcs() -> None:
    hb = rx.event_from_msg(_wire(tr.heartbeat_msg(tr.PlaneMode.GUIDED, armed=True), sysid=1))
    assert hb.mav_type == MAV.MAV_TYPE_FIXED_WING
    assert hb.autopilot == MAV.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 15 and hb.armed and not hb.is_gcs
    gcs = rx.event_from_msg(_wire(tr.gcs_heartbeat_msg(), sysid=200))
    assert gcs.is_gcs and not gcs.armed
    other = rx.event_from_msg(_wire(tr.heartbeat_msg(0, armed=False), sysid=255))
    assert other.is_gcs  # ArduPlane's MAV_GCS_SYSID default


def test_sys_status_system_time_statustext() -> None:
    ss = rx.event_from_msg(_wire(tm.sys_status_msg(True, 3.5, 9, (1, 2, 3, 70000))))
    assert ss.prearm_ok and ss.errors_comm == 9 and ss.errors_count == (1, 2, 3, 65535)
    assert not rx.event_from_msg(_wire(tm.sys_status_msg(False, 0, 0))).prearm_ok
    st_ = rx.event_from_msg(_wire(tm.system_time_msg(2.5, 1_700_000_000_000_000)))
    assert st_.time_boot_s == 2.5 and st_.time_unix_s == pytest.approx(1_700_000_002.5)
    assert rx.event_from_msg(_wire(tm.system_time_msg(2.5, 0))).time_unix_s is None
    txt = rx.event_from_msg(_wire(tr.statustext_msg("x" * 80, tr.SEVERITY_WARNING)))
    assert txt.severity == tr.SEVERITY_WARNING and txt.text == "x" * 50


def test_time_and_step_helpers() -> None:
    assert tr.t_to_usec(0.1 * 3) == 300_000
    assert tr.usec_to_step(tr.t_to_usec(837 * 0.1), 0.1) == 837
    msg = _wire(tr.step_msg(2, 5_000_000, n_commands=300), sysid=255)
    assert (msg.time_usec, msg.target_system, msg.n_commands) == (5_000_000, 2, 255)
    ival = _wire(tr.set_message_interval_command(1, 33, 0.5))
    assert (ival.param1, ival.param2) == (33.0, 500000.0)
    assert _wire(tr.set_message_interval_command(1, 33, None)).param2 == -1.0


def test_param_request_read_and_value_round_trip():
    req = _wire(tr.param_request_read_msg(3, "ROLL_LIMIT_DEG"), sysid=255)
    assert req.get_type() == "PARAM_REQUEST_READ"
    assert (req.target_system, req.target_component, req.param_index) == (3, 1, -1)
    assert tr.param_name(req) == "ROLL_LIMIT_DEG"
    # A 16-character name fills param_id without a terminator, and still reads back whole.
    pv = rx.event_from_msg(_wire(tr.param_value_msg("AIRSPEED_CRUISE_", 22.5), sysid=3))
    assert (pv.sysid, pv.name, pv.value) == (3, "AIRSPEED_CRUISE_", 22.5)
