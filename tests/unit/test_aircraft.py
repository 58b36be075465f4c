"""One emulated aircraft: ArduPlane command answers, failsafe, streams, the eq. 3 chain."""

from __future__ import annotations

import math

import pytest

from muav_core import vehicle
from muav_core.config import FleetConfig, paper_scenario
from muav_core.mavlink import translate as tr
from sim_vehicles.aircraft import MSG_GLOBAL_POSITION_INT, MSG_STATUSTEXT, Aircraft
from tests.fleet_helpers import acks, wire

H = tr.CMD_GUIDED_CHANGE_HEADING


def _ac(lockstep: bool = False, sysid: int = 2, **fleet) -> Aircraft:
    sc = paper_scenario()
    if fleet:
        sc = sc.replace(fleet=FleetConfig(**fleet))
    return Aircraft(sysid, sc.vehicles[sysid - 1], sc, lockstep=lockstep)


def _heading(ac: Aircraft, deg: float, t_s: float = 0.0, p1: float = 1.0, as_int: bool = False):
    if as_int:
        msg = tr.heading_command_int(ac.sysid, math.radians(deg), 10.0)
        msg.param1, msg.param2 = p1, deg
    else:
        msg = tr.command_long(ac.sysid, H, (p1, deg, 10.0))
    return ac.handle(wire(msg), t_s)


@pytest.mark.parametrize("as_int", [False, True])
def test_heading_ack_cases(as_int: bool) -> None:
    ac = _ac()
    assert acks(_heading(ac, 90.0, as_int=as_int)) == [(H, tr.RESULT_ACCEPTED)]
    assert ac.command_rad == vehicle.command_on_wire(math.radians(90.0))
    for bad in (math.nan, math.inf, -math.inf, 360.0, -1.0, 1e9):
        assert acks(_heading(ac, bad, as_int=as_int)) == [(H, tr.RESULT_DENIED)], bad
    assert acks(_heading(ac, 45.0, p1=7.0, as_int=as_int)) == [(H, tr.RESULT_DENIED)]
    assert acks(_heading(ac, 45.0, p1=math.nan, as_int=as_int)) == [(H, tr.RESULT_DENIED)]
    # Denied commands leave the set-point alone and the aircraft flying.
    assert ac.command_rad == vehicle.command_on_wire(math.radians(90.0))
    assert ac.counters["non_finite"] >= 4 and ac.counters["denied"] == 8
    st = ac.state_at(0.5)
    assert all(math.isfinite(v) for v in (st.north_m, st.east_m, st.heading_rad))


def test_heading_outside_guided_failed_and_unknown_unsupported() -> None:
    ac = _ac()
    r = ac.handle(wire(tr.do_set_mode_command(2, tr.PlaneMode.LOITER)), 0.0)
    assert acks(r) == [(tr.CMD_DO_SET_MODE, tr.RESULT_ACCEPTED)] and ac.mode == tr.PlaneMode.LOITER
    assert acks(_heading(ac, 90.0)) == [(H, tr.RESULT_FAILED)]
    r = ac.handle(wire(tr.command_long(2, 31000, (1.0,))), 0.0)
    assert acks(r) == [(31000, tr.RESULT_UNSUPPORTED)]


def test_ack_goes_back_to_sender() -> None:
    ac = _ac()
    (ack,) = ac.handle(wire(tr.heading_command_long(2, 1.0, 10.0), sysid=254, compid=77), 0.0)
    assert (ack.target_system, ack.target_component) == (254, 77)


def test_other_target_ignored_broadcast_honoured() -> None:
    ac = _ac()
    assert ac.handle(wire(tr.heading_command_long(1, 1.0, 10.0)), 0.0) == []
    assert ac.handle(wire(tr.heading_command_long(2, 1.0, 10.0, target_component=5)), 0.0) == []
    assert ac.handle(wire(tr.set_mode_msg(1, tr.PlaneMode.RTL)), 0.0) == []
    assert ac.counters["other_target"] == 3 and ac.mode == tr.PlaneMode.GUIDED
    assert acks(ac.handle(wire(tr.heading_command_long(0, 1.0, 10.0)), 0.0)) == [
        (H, tr.RESULT_ACCEPTED)
    ]


def test_modes_set_mode_and_arming() -> None:
    ac = _ac()
    r = ac.handle(wire(tr.set_mode_msg(2, tr.PlaneMode.CIRCLE)), 0.0)
    assert acks(r) == [(11, tr.RESULT_ACCEPTED)] and ac.mode == tr.PlaneMode.CIRCLE
    assert acks(ac.handle(wire(tr.do_set_mode_command(2, 99)), 0.0)) == [(176, tr.RESULT_FAILED)]
    assert acks(ac.handle(wire(tr.do_set_mode_command(2, tr.PlaneMode.TAKEOFF)), 0.0)) == [
        (176, tr.RESULT_FAILED)]
    m = tr.do_set_mode_command(2, 15)
    m.param2 = math.nan
    assert acks(ac.handle(wire(m), 0.0)) == [(176, tr.RESULT_DENIED)]
    assert acks(ac.handle(wire(tr.do_set_mode_command(2, 15)), 0.0)) == [(176, 0)]
    # Re-entering GUIDED drops the hold: it circles until a heading arrives.
    assert ac.mode == tr.PlaneMode.GUIDED and ac.guided_heading_rad is None
    assert ac.next_control_s() == 0.0
    assert acks(ac.handle(wire(tr.arm_command(2, True)), 0.0)) == [(400, tr.RESULT_ACCEPTED)]
    r = ac.handle(wire(tr.arm_command(2, False)), 0.0)
    assert acks(r) == [(400, tr.RESULT_FAILED)] and ac.armed
    assert any(x.get_type() == "STATUSTEXT" for x in r)
    forced = tr.command_long(2, 400, (0.0, 21196.0))
    assert acks(ac.handle(wire(forced), 0.0)) == [(400, tr.RESULT_ACCEPTED)] and not ac.armed
    hb = wire(ac.message(0, 0.0), sysid=2)
    assert not tr.parse_heartbeat(hb).armed


def test_failsafe_arms_on_first_gcs_heartbeat_and_loiters() -> None:
    ac = _ac(gcs_timeout_s=3.0)
    assert ac.check_failsafe(100.0) == []  # never heard a GCS: not armed
    ac.handle(wire(tr.gcs_heartbeat_msg(), sysid=200), 1.0)  # MAV_TYPE_GCS from any sysid
    ac.handle(wire(tr.command_long(2, H, (1.0, 90.0, 10.0))), 3.5)  # commands don't reset it
    assert ac.check_failsafe(3.9) == []
    out = ac.check_failsafe(4.1)
    assert ac.failsafe and ac.mode == tr.PlaneMode.LOITER
    texts = [tr.parse_statustext(wire(m, 2))[1] for m in out]
    assert any("GCS" in t for t in texts)
    hb = tr.parse_heartbeat(wire(ac.message(0, 4.1), sysid=2))
    assert hb.custom_mode == tr.PlaneMode.LOITER and hb.system_status == tr.mav.MAV_STATE_CRITICAL
    # Heartbeats resume: cleared, but it stays in LOITER (ArduPlane).
    back = ac.handle(wire(tr.gcs_heartbeat_msg()), 5.0)
    assert "Cleared" in tr.parse_statustext(wire(back[0], 2))[1]
    assert not ac.failsafe and ac.mode == tr.PlaneMode.LOITER


def test_loiter_stays_near_entry_point() -> None:
    ac = _ac()
    ac.handle(wire(tr.do_set_mode_command(2, tr.PlaneMode.LOITER)), 0.0)
    center = ac.loiter_center
    assert center is not None
    far = 0.0
    for k in range(1, 200):
        t = (k - 1) * ac.dt_s
        while ac.next_control_s() < k * ac.dt_s - 1e-9:
            ac.control(max(t, ac.next_control_s()))
        ac.begin_epoch(k)
        far = max(far, math.hypot(ac.state.north_m - center[0], ac.state.east_m - center[1]))
    assert far < 3 * 60.0


def test_streams_interval_and_request() -> None:
    ac = _ac(telemetry_hz=10.0)
    first = [m.get_type() for m in ac.due_streams(0.0)]
    assert set(first) == {"HEARTBEAT", "SYSTEM_TIME", "SYS_STATUS", "GLOBAL_POSITION_INT",
                          "ATTITUDE", "VFR_HUD"}
    assert ac.next_stream_s() == pytest.approx(0.1)
    r = ac.handle(wire(tr.set_message_interval_command(2, MSG_GLOBAL_POSITION_INT, 0.5)), 0.0)
    assert acks(r) == [(511, tr.RESULT_ACCEPTED)]
    n_gpi = sum(
        m.get_type() == "GLOBAL_POSITION_INT"
        for j in range(1, 21) for m in ac.due_streams(j * 0.1)
    )
    assert n_gpi == 4  # 0.5, 1.0, 1.5, 2.0
    ac.handle(wire(tr.set_message_interval_command(2, 30, None)), 2.0)  # ATTITUDE off
    assert all(m.get_type() != "ATTITUDE" for j in range(21, 40) for m in ac.due_streams(j * 0.1))
    r = ac.handle(wire(tr.set_message_interval_command(2, 9999, 1.0)), 4.0)
    assert acks(r) == [(511, tr.RESULT_DENIED)]
    r = ac.handle(wire(tr.request_message_command(2, 33)), 4.0)
    assert acks(r) == [(512, 0)] and r[1].get_type() == "GLOBAL_POSITION_INT"
    r = ac.handle(wire(tr.request_message_command(2, MSG_STATUSTEXT)), 4.0)
    assert "crc0" in tr.parse_statustext(wire(r[1], 2))[1]
    r = ac.handle(wire(tr.command_long(2, 510, (33.0,))), 4.0)  # GET_MESSAGE_INTERVAL
    assert r[1].get_type() == "MESSAGE_INTERVAL" and r[1].interval_us == 500_000
    r = ac.handle(wire(tr.request_message_command(2, 148)), 4.0)
    assert r[1].get_type() == "AUTOPILOT_VERSION"


def test_chain_is_one_advance_per_step() -> None:
    ac = _ac()
    S0 = ac.state
    cmd = vehicle.command_on_wire(math.radians(123.4))
    _heading(ac, tr.heading_deg_on_wire(math.radians(123.4)))
    # Telemetry in between is advance(S_k, cmd, j * 0.1) and does not alter the chain.
    mid = ac.state_at(0.3)
    assert mid == vehicle.advance(S0, cmd, 1.0, 0.3)
    ac.begin_epoch(1)
    assert ac.state == vehicle.advance(S0, cmd, 1.0, 1.0)  # bit for bit
    with pytest.raises(ValueError):
        ac.begin_epoch(3)


def test_lockstep_latches_at_muav_step() -> None:
    ac = _ac(lockstep=True)
    h0 = ac.command_rad
    _heading(ac, 90.0)
    ac.handle(wire(tr.step_msg(2, 0)), 0.0)
    assert ac.released_for(0) and not ac.released_for(1_000_000)
    _heading(ac, 180.0)  # after the release: next step
    assert ac.segments == ((0.0, vehicle.command_on_wire(math.radians(90.0))),)
    ac.begin_epoch(1)
    assert ac.command_rad == vehicle.command_on_wire(math.radians(180.0))
    assert h0 != ac.command_rad
    ac.handle(wire(tr.step_msg(3, 1_000_000)), 1.0)  # someone else's step
    assert not ac.released_for(1_000_000) and ac.counters["other_target"] == 1


def test_realtime_command_applies_when_it_arrives() -> None:
    ac = _ac()
    S0 = ac.state
    _heading(ac, 90.0, t_s=0.4)
    c = vehicle.command_on_wire(math.radians(90.0))
    ac.begin_epoch(1)
    expect = vehicle.advance(vehicle.advance(S0, S0.heading_rad, 1.0, 0.4), c, 1.0, 1.0 - 0.4)
    assert ac.state.north_m == pytest.approx(expect.north_m, abs=1e-9)
    assert ac.state.heading_rad == pytest.approx(expect.heading_rad, abs=1e-12)


def test_course_over_ground_uses_wind_triangle() -> None:
    from muav_core.config import Wind

    sc = paper_scenario().replace(wind=Wind(vn_mps=3.0, ve_mps=0.0))
    ac = Aircraft(1, sc.vehicles[0], sc, lockstep=False)
    ac.handle(wire(tr.command_long(1, H, (0.0, 90.0, 10.0))), 0.0)
    psi = ac.command_rad
    vn, ve = 10.0 * math.cos(psi) + 3.0, 10.0 * math.sin(psi)
    assert math.atan2(ve, vn) == pytest.approx(math.radians(90.0), abs=1e-6)


def test_arduplane_profile_builds_its_aircraft_and_refuses_lockstep() -> None:
    from sim_vehicles.profiles import ArduPlaneAircraft

    sc = paper_scenario().replace(fleet=FleetConfig(profile="arduplane"))
    ac = Aircraft(1, sc.vehicles[0], sc, lockstep=False)
    assert isinstance(ac, ArduPlaneAircraft) and not ac.armed and ac.mode == tr.PlaneMode.MANUAL
    with pytest.raises(ValueError, match="realtime"):
        Aircraft(1, sc.vehicles[0], sc, lockstep=True)
