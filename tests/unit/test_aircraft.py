"""One emulated aircraft: ArduPlane command answers, failsafe, streams, the eq. 3 chain."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from muav_core import vehicle
from muav_core.config import FleetConfig, paper_scenario
from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from sim_vehicles.aircraft import MSG_GLOBAL_POSITION_INT, MSG_STATUSTEXT, Aircraft
from sim_vehicles.profiles import make_aircraft
from tests.fleet_helpers import acks, heard, wire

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
    return ac.handle(heard(msg), t_s)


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
    r = ac.handle(heard(tr.do_set_mode_command(2, tr.PlaneMode.LOITER)), 0.0)
    assert acks(r) == [(tr.CMD_DO_SET_MODE, tr.RESULT_ACCEPTED)] and ac.mode == tr.PlaneMode.LOITER
    assert acks(_heading(ac, 90.0)) == [(H, tr.RESULT_FAILED)]
    r = ac.handle(heard(tr.command_long(2, 31000, (1.0,))), 0.0)
    assert acks(r) == [(31000, tr.RESULT_UNSUPPORTED)]


def test_ack_goes_back_to_sender() -> None:
    ac = _ac()
    (ack,) = ac.handle(heard(tr.heading_command_long(2, 1.0, 10.0), sysid=255, compid=77), 0.0)
    assert (ack.target_system, ack.target_component) == (255, 77)
    # A read-only request may come from any system (a payload): answered to it.
    req = tr.command_long(2, tr.CMD_REQUEST_MESSAGE, (float(MSG_STATUSTEXT),))
    ack, _text = ac.handle(heard(req, sysid=254, compid=77), 0.0)
    assert (ack.target_system, ack.target_component, ack.result) == (254, 77, tr.RESULT_ACCEPTED)


def test_other_target_ignored_broadcast_honoured() -> None:
    ac = _ac()
    assert ac.handle(heard(tr.heading_command_long(1, 1.0, 10.0)), 0.0) == []
    assert ac.handle(heard(tr.heading_command_long(2, 1.0, 10.0, target_component=5)), 0.0) == []
    assert ac.handle(heard(tr.set_mode_msg(1, tr.PlaneMode.RTL)), 0.0) == []
    assert ac.counters["other_target"] == 3 and ac.mode == tr.PlaneMode.GUIDED
    assert acks(ac.handle(heard(tr.heading_command_long(0, 1.0, 10.0)), 0.0)) == [
        (H, tr.RESULT_ACCEPTED)
    ]


def test_modes_set_mode_and_arming() -> None:
    ac = _ac()
    r = ac.handle(heard(tr.set_mode_msg(2, tr.PlaneMode.CIRCLE)), 0.0)
    assert acks(r) == [(11, tr.RESULT_ACCEPTED)] and ac.mode == tr.PlaneMode.CIRCLE
    assert acks(ac.handle(heard(tr.do_set_mode_command(2, 99)), 0.0)) == [(176, tr.RESULT_FAILED)]
    assert acks(ac.handle(heard(tr.do_set_mode_command(2, tr.PlaneMode.TAKEOFF)), 0.0)) == [
        (176, tr.RESULT_FAILED)]
    m = tr.do_set_mode_command(2, 15)
    m.param2 = math.nan
    assert acks(ac.handle(heard(m), 0.0)) == [(176, tr.RESULT_DENIED)]
    assert acks(ac.handle(heard(tr.do_set_mode_command(2, 15)), 0.0)) == [(176, 0)]
    # Re-entering GUIDED drops the hold: it circles until a heading arrives.
    assert ac.mode == tr.PlaneMode.GUIDED and ac.guided_heading_rad is None
    assert ac.next_control_s() == 0.0
    assert acks(ac.handle(heard(tr.arm_command(2, True)), 0.0)) == [(400, tr.RESULT_ACCEPTED)]
    r = ac.handle(heard(tr.arm_command(2, False)), 0.0)
    assert acks(r) == [(400, tr.RESULT_FAILED)] and ac.armed
    assert any(x.get_type() == "STATUSTEXT" for x in r)
    forced = tr.command_long(2, 400, (0.0, 21196.0))
    assert acks(ac.handle(heard(forced), 0.0)) == [(400, tr.RESULT_ACCEPTED)] and not ac.armed
    hb = wire(ac.message(0, 0.0), sysid=2)
    assert not rx.event_from_msg(hb).armed


def test_failsafe_arms_on_first_gcs_heartbeat_and_loiters() -> None:
    ac = _ac(gcs_timeout_s=3.0)
    assert ac.check_failsafe(100.0) == []  # never heard a GCS: not armed
    ac.handle(heard(tr.gcs_heartbeat_msg(), sysid=200), 0.5)  # MAV_TYPE_GCS, not sysid 255
    assert not ac.gcs_seen and ac.check_failsafe(100.0) == []  # ArduPilot: MAV_GCS_SYSID only
    ac.handle(heard(tr.gcs_heartbeat_msg()), 1.0)
    ac.handle(heard(tr.command_long(2, H, (1.0, 90.0, 10.0))), 3.5)  # commands don't reset it
    assert ac.check_failsafe(3.9) == []
    out = ac.check_failsafe(4.1)
    assert ac.failsafe and ac.mode == tr.PlaneMode.LOITER
    texts = [rx.event_from_msg(wire(m, 2)).text for m in out]
    assert any("GCS" in t for t in texts)
    hb = rx.event_from_msg(wire(ac.message(0, 4.1), sysid=2))
    assert hb.custom_mode == tr.PlaneMode.LOITER and hb.system_status == tr.mav.MAV_STATE_CRITICAL
    # Heartbeats resume: cleared, but it stays in LOITER (ArduPlane).
    back = ac.handle(heard(tr.gcs_heartbeat_msg()), 5.0)
    assert "Cleared" in rx.event_from_msg(wire(back[0], 2)).text
    assert not ac.failsafe and ac.mode == tr.PlaneMode.LOITER


def test_loiter_stays_near_entry_point() -> None:
    ac = _ac()
    ac.handle(heard(tr.do_set_mode_command(2, tr.PlaneMode.LOITER)), 0.0)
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
    r = ac.handle(heard(tr.set_message_interval_command(2, MSG_GLOBAL_POSITION_INT, 0.5)), 0.0)
    assert acks(r) == [(511, tr.RESULT_ACCEPTED)]
    n_gpi = sum(
        m.get_type() == "GLOBAL_POSITION_INT"
        for j in range(1, 21) for m in ac.due_streams(j * 0.1)
    )
    assert n_gpi == 4  # 0.5, 1.0, 1.5, 2.0
    ac.handle(heard(tr.set_message_interval_command(2, 30, None)), 2.0)  # ATTITUDE off
    assert all(m.get_type() != "ATTITUDE" for j in range(21, 40) for m in ac.due_streams(j * 0.1))
    r = ac.handle(heard(tr.set_message_interval_command(2, 9999, 1.0)), 4.0)
    assert acks(r) == [(511, tr.RESULT_DENIED)]
    r = ac.handle(heard(tr.request_message_command(2, 33)), 4.0)
    assert acks(r) == [(512, 0)] and r[1].get_type() == "GLOBAL_POSITION_INT"
    r = ac.handle(heard(tr.request_message_command(2, MSG_STATUSTEXT)), 4.0)
    assert "crc0" in rx.event_from_msg(wire(r[1], 2)).text
    r = ac.handle(heard(tr.command_long(2, 510, (33.0,))), 4.0)  # GET_MESSAGE_INTERVAL
    assert r[1].get_type() == "MESSAGE_INTERVAL" and r[1].interval_us == 500_000
    r = ac.handle(heard(tr.request_message_command(2, 148)), 4.0)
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
    ac.handle(heard(tr.step_msg(2, 0)), 0.0)
    assert ac.released_for(0) and not ac.released_for(1_000_000)
    _heading(ac, 180.0)  # after the release: next step
    assert ac.segments == ((0.0, vehicle.command_on_wire(math.radians(90.0))),)
    ac.begin_epoch(1)
    assert ac.command_rad == vehicle.command_on_wire(math.radians(180.0))
    assert h0 != ac.command_rad
    ac.handle(heard(tr.step_msg(3, 1_000_000)), 1.0)  # someone else's step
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
    ac.handle(heard(tr.command_long(1, H, (0.0, 90.0, 10.0))), 0.0)
    psi = ac.command_rad
    vn, ve = 10.0 * math.cos(psi) + 3.0, 10.0 * math.sin(psi)
    assert math.atan2(ve, vn) == pytest.approx(math.radians(90.0), abs=1e-6)


def test_arduplane_profile_builds_its_aircraft_and_refuses_lockstep() -> None:
    from sim_vehicles.profiles import ArduPlaneAircraft, make_aircraft

    sc = paper_scenario().replace(fleet=FleetConfig(profile="arduplane"))
    ac = make_aircraft(1, sc.vehicles[0], sc, lockstep=False)
    assert isinstance(ac, ArduPlaneAircraft) and not ac.armed and ac.mode == tr.PlaneMode.MANUAL
    assert ac.has_takeoff_mode
    with pytest.raises(ValueError, match="realtime"):
        make_aircraft(1, sc.vehicles[0], sc, lockstep=True)
    nt = sc.replace(fleet=FleetConfig(profile="arduplane-notakeoff"))
    assert not make_aircraft(1, nt.vehicles[0], nt, lockstep=False).has_takeoff_mode
    guided = make_aircraft(1, paper_scenario().vehicles[0], paper_scenario(), lockstep=True)
    assert type(guided) is Aircraft and guided.armed and guided.mode == tr.PlaneMode.GUIDED


# ----------------------------------------------------------------------------- bank-limited turn


def _bank_scenario():
    sc = paper_scenario()
    v0 = replace(sc.vehicles[0], turn_model="bank-limited", speed_mps=25.0)
    return sc.replace(vehicles=(v0, sc.vehicles[1])), v0


def test_guided_aircraft_flies_the_scenarios_bank_limited_model_step_for_step() -> None:
    # The emulated aircraft's chain is the in-process simulation's: advance_model, bit for bit.
    sc, v0 = _bank_scenario()
    ac = Aircraft(1, v0, sc, lockstep=False)
    ac.handle(heard(tr.heading_command_long(1, math.radians(175.0), 10.0)), 0.0)
    model = vehicle.turn_model_for(v0, sc.fleet.heading_accel_mps2)
    S = ac.state
    r_max = vehicle.max_turn_rate_rad_s(25.0, 10.0, v0.roll_limit_deg)
    for k in range(1, 16):
        S = vehicle.advance_model(S, ac.command_rad, model, sc.dt_s)
        ac.begin_epoch(k)
        assert ac.state == S
        # A reversal is a turn at no more than r_max, not an exponential approach ...
        assert abs(S.heading_rad) <= r_max * k + 1e-9
        if k == 5:  # ... and at about r_max once banked (roll-in: tau = 0.45 s)
            assert abs(S.heading_rad) > r_max * (k - 2 * v0.roll_tau_s)
            att = ac.message(30, ac.epoch_t_s + 0.5)
            assert att.yawspeed == pytest.approx(r_max, rel=1e-3)
            # ATTITUDE banks as SITL does for that rate: atan(V r / (eta g)) = atan(p3 / g).
            assert att.roll == pytest.approx(math.atan(10.0 / 9.80665), rel=1e-3)


def test_simulation_flies_bank_limited_vehicles() -> None:
    # `muav simulate` of a scenario with turn_model = "bank-limited": every step's heading
    # change stays within the turn rate limit; eq. 3 vehicles are unaffected.
    from muav_core import simulate

    sc, v0 = _bank_scenario()
    recs = simulate.run(sc, "ml", "trace", duration_s=40.0)
    r_max = vehicle.max_turn_rate_rad_s(25.0, sc.fleet.heading_accel_mps2, v0.roll_limit_deg)
    h = [r.uav_heading_rad[0] for r in recs]
    steps = [abs(math.remainder(b - a, 2 * math.pi)) for a, b in zip(h, h[1:], strict=False)]
    assert max(steps) <= r_max * sc.dt_s + 1e-9
    # The first step flew the bank-limited model (eq. 3 would reach another point) ...
    S0 = simulate.initial_states(sc)[0]
    cmd0 = vehicle.command_on_wire(recs[0].cmd_heading_rad[0])
    want = vehicle.advance_model(S0, cmd0, vehicle.turn_model_for(v0, 10.0), sc.dt_s)
    assert tuple(recs[1].uav_pos_m[0]) == (want.north_m, want.east_m)
    eq3 = vehicle.advance(S0, cmd0, v0.alpha_psi, sc.dt_s)
    assert cmd0 != S0.heading_rad and (eq3.north_m, eq3.east_m) != (want.north_m, want.east_m)
    # ... and the paper's aircraft still fly eq. 3, bit for bit.
    paper = paper_scenario()
    ref = simulate.run(paper, "ml", "trace", duration_s=3.0)
    p0 = simulate.initial_states(paper)[0]
    eq3 = vehicle.advance(p0, vehicle.command_on_wire(ref[0].cmd_heading_rad[0]), 1.0, 1.0)
    assert tuple(ref[1].uav_pos_m[0]) == (eq3.north_m, eq3.east_m)


def _arduplane(**fleet) -> Aircraft:
    sc = paper_scenario().replace(fleet=FleetConfig(profile="arduplane", **fleet))
    return make_aircraft(1, sc.vehicles[0], sc, lockstep=False)


def _param_read(ac: Aircraft, name: str = "", index: int = -1) -> list:
    msg = tr.mav.MAVLink_param_request_read_message(1, 1, name.encode(), index)
    return ac.handle(heard(msg), 1.0)


def test_arduplane_parameters_by_name_index_and_list() -> None:
    ac = _arduplane()
    (r,) = _param_read(ac, "AIRSPEED_CRUISE")
    assert (tr.param_name(r), r.param_value, r.param_type, r.param_index) == (
        "AIRSPEED_CRUISE", 22.0, tr.PARAM_TYPE_REAL32, 65535)  # fmt: skip
    (r,) = _param_read(ac, "ROLL_LIMIT_DEG")
    assert (r.param_value, r.param_type) == (65.0, tr.PARAM_TYPE_REAL32)
    for name in ("AIRSPEED_MIN", "AIRSPEED_MAX", "TKOFF_ALT"):
        assert _param_read(ac, name)[0].param_type == tr.PARAM_TYPE_INT16
    listed = ac.handle(heard(tr.mav.MAVLink_param_request_list_message(1, 1)), 1.0)
    names = [tr.param_name(m) for m in listed]
    assert names == sorted(names) and {"AIRSPEED_CRUISE", "ROLL_LIMIT_DEG"} <= set(names)
    assert [m.param_index for m in listed] == list(range(len(listed)))
    assert all(m.param_count == len(listed) for m in listed)
    (r,) = _param_read(ac, index=names.index("ROLL_LIMIT_DEG"))
    assert tr.param_name(r) == "ROLL_LIMIT_DEG" and r.param_index == names.index("ROLL_LIMIT_DEG")
    assert _param_read(ac, index=len(listed)) == [] and _param_read(ac, "NOPE") == []
    other = tr.mav.MAVLink_param_request_read_message(9, 1, b"AIRSPEED_CRUISE", -1)
    assert ac.handle(heard(other), 1.0) == []


def _fly_guided(ac: Aircraft) -> float:
    """Arm, TAKEOFF to 100 m, GUIDED; returns the vehicle time it is in GUIDED."""
    ac.handle(heard(tr.param_set_msg(1, "TKOFF_ALT", 100.0)), 0.0)
    k = 0
    while k * ac.dt_s < 24.0:
        k += 1
        ac.begin_epoch(k)
    ac.handle(heard(tr.arm_command(1, True)), k * ac.dt_s)
    ac.handle(heard(tr.do_set_mode_command(1, tr.PlaneMode.TAKEOFF)), k * ac.dt_s)
    while ac.height_at(k * ac.dt_s) < 100.0:
        k += 1
        ac.begin_epoch(k)
    ac.handle(heard(tr.do_set_mode_command(1, tr.PlaneMode.GUIDED)), k * ac.dt_s)
    return k * ac.dt_s


def test_arduplane_flies_airspeed_cruise_and_the_bank_limited_turn_whatever_the_scenario() -> None:
    ac = _arduplane()  # the paper scenario: first-order, 10 m/s
    t = _fly_guided(ac)
    k = round(t / ac.dt_s)
    ac.begin_epoch(k + 1)
    # 22 m/s EAS at 1500 m: SITL's 25.47 m/s over the ground; VFR_HUD shows both.
    assert ac.state.airspeed_mps == pytest.approx(25.47, abs=0.01)
    hud = ac.message(74, ac.epoch_t_s)
    assert (hud.airspeed, hud.groundspeed) == pytest.approx((22.0, 25.47), abs=0.01)
    h0 = ac.state.heading_rad
    ac.handle(heard(tr.heading_command_int(1, h0 + math.radians(170.0), 10.0)), ac.epoch_t_s)
    model = ac.turn_model
    assert model.kind == "bank-limited" and model.lateral_accel_mps2 == 10.0
    t = ac.epoch_t_s + 0.7
    want = vehicle.advance_bank_limited(ac.state, ac.command_rad, model, t - ac.epoch_t_s)
    assert ac.state_at(t) == want
    # PARAM_SET takes effect: a lower AIRSPEED_CRUISE at the next epoch, a lower roll limit
    # caps the turn (g tan(20 deg) = 3.6 m/s^2 < p3 = 10).
    ac.handle(heard(tr.param_set_msg(1, "AIRSPEED_CRUISE", 18.0)), ac.epoch_t_s)
    ac.handle(heard(tr.param_set_msg(1, "ROLL_LIMIT_DEG", 20.0)), ac.epoch_t_s)
    ac.begin_epoch(ac.epoch_k + 1)
    assert ac.state.airspeed_mps == pytest.approx(18.0 / vehicle.isa_density_ratio(1500.0))
    assert ac.turn_model.max_rate_rad_s(ac.state.airspeed_mps) == pytest.approx(
        vehicle.max_turn_rate_rad_s(ac.state.airspeed_mps, 10.0, 20.0))  # fmt: skip
    ac.handle(heard(tr.param_set_msg(1, "AIRSPEED_CRUISE", 50.0)), ac.epoch_t_s)
    ac.begin_epoch(ac.epoch_k + 1)  # held within AIRSPEED_MAX (30)
    assert ac.state.airspeed_mps == pytest.approx(30.0 / vehicle.isa_density_ratio(1500.0))


def test_isa_density_ratio_is_the_standard_atmosphere_at_every_altitude() -> None:
    for h in (-400.0, 0.0, 1500.0, 6000.0, 11_000.0):  # the troposphere, as it always was
        assert vehicle.isa_density_ratio(h) == float((1.0 - 0.0065 * h / 288.15) ** 4.255876)
    # ISA tables (geopotential km: density / 1.225 kg/m^3), above the troposphere.
    for km, sigma in ((20, 0.088035 / 1.225), (32, 0.013225 / 1.225), (47, 0.0014275 / 1.225),
                      (71, 6.4211e-5 / 1.225)):  # fmt: skip
        assert vehicle.isa_density_ratio(km * 1000.0) == pytest.approx(sigma, rel=2e-3), km
    grid = [-1e7, -5e3, 0.0, 11e3 - 1e-6, 11e3 + 1e-6, 44_330.0, 44_400.0, 6e4, 84_852.0, 1e7]
    got = [vehicle.isa_density_ratio(h) for h in grid]  # above 44.33 km the troposphere's
    assert all(isinstance(g, float) and g > 0.0 for g in got)  # formula went complex
    assert got == sorted(got, reverse=True)
    assert vehicle.isa_density_ratio(11e3 - 1e-6) == pytest.approx(got[4], rel=1e-9)
    with pytest.raises(ValueError, match="finite"):
        vehicle.isa_density_ratio(math.nan)


def _command(ac: Aircraft, command: int, *params: float, t_s: float = 0.0) -> list:
    return ac.handle(heard(tr.command_long(1, command, params)), t_s)


def test_arduplane_refuses_out_of_range_commands_as_arduplane_does() -> None:
    from sim_vehicles import profiles

    ac = _arduplane()
    t = _fly_guided(ac)
    ceiling_m = profiles.CEILING_AMSL_M - ac.origin[2]  # above home
    alt, spd, do_spd = tr.CMD_GUIDED_CHANGE_ALTITUDE, 43000, 178
    denied, failed, ok = tr.RESULT_DENIED, tr.RESULT_FAILED, tr.RESULT_ACCEPTED
    cases = [
        (H, (1.0, 360.0, 10.0), denied), (H, (1.0, -0.5, 10.0), denied),
        (H, (1.0, math.nan, 10.0), denied), (H, (7.0, 90.0, 10.0), denied),
        (alt, (0, 0, 0, 0, 0, 0, 0.0), denied), (alt, (0, 0, 0, 0, 0, 0, -1.0), denied),
        (alt, (0, 0, 0, 0, 0, 0, -50.0), denied), (alt, (0, 0, 0, 0, 0, 0, 1e6), denied),
        (alt, (0, 0, 0, 0, 0, 0, ceiling_m + 1.0), denied),
        (alt, (0, 0, math.inf, 0, 0, 0, 200.0), denied),
        (spd, (0.0, 31.0), denied), (spd, (0.0, 9.0), denied), (spd, (1.0, 20.0), denied),
        (spd, (0.0, math.nan), denied),
        (do_spd, (0.0, 31.0), failed), (do_spd, (0.0, 1e30), failed),
        (do_spd, (0.0, math.nan), failed),
        (tr.CMD_DO_SET_MODE, (1.0, 99.0), failed), (tr.CMD_DO_SET_MODE, (1.0, 2.5), failed),
    ]  # fmt: skip
    for command, params, want in cases:
        assert acks(_command(ac, command, *params, t_s=t)) == [(command, want)], (command, params)
    assert ac.mode == tr.PlaneMode.GUIDED and ac._alt_target_m == 100.0
    assert acks(ac.handle(heard(tr.set_mode_msg(1, 99)), t)) == [(11, failed)]
    # In range: accepted; a climb rate is its magnitude, at most the airframe's.
    assert acks(_command(ac, alt, 0, 0, -1e9, 0, 0, 0, ceiling_m, t_s=t)) == [(alt, ok)]
    assert ac.height_at(t + 10.0) == pytest.approx(100.0 + 10.0 * profiles.TAKEOFF_CLIMB_MPS)
    assert acks(_command(ac, alt, 0, 0, -2.0, 0, 0, 0, 150.0, t_s=t)) == [(alt, ok)]
    assert ac.height_at(t + 10.0) == pytest.approx(100.0 + 10.0 * 2.0)
    assert acks(_command(ac, spd, 0.0, 25.0, t_s=t)) == [(spd, ok)]
    k = ac.epoch_k + 1
    ac.begin_epoch(k)
    assert ac.state.airspeed_mps == pytest.approx(
        25.0 / vehicle.isa_density_ratio(ac.origin[2] + ac.alt_m))  # fmt: skip
    replies = _command(ac, do_spd, 0.0, 12.0, t_s=k)
    assert acks(replies) == [(do_spd, ok)] and replies[1].text == "Set airspeed 12 m/s"
    assert acks(_command(ac, do_spd, 0.0, -2.0, t_s=k)) == [(do_spd, ok)]  # back to cruise
    assert ac._speed_mps is None
    # Outside GUIDED (and AUTO): FAILED.
    assert acks(_command(ac, tr.CMD_DO_SET_MODE, 1.0, tr.PlaneMode.LOITER, t_s=k)) == [
        (tr.CMD_DO_SET_MODE, ok)]  # fmt: skip
    for command, params in ((alt, (0, 0, 0, 0, 0, 0, 200.0)), (spd, (0.0, 20.0)),
                            (do_spd, (0.0, 20.0)), (H, (1.0, 90.0, 10.0))):  # fmt: skip
        assert acks(_command(ac, command, *params, t_s=k)) == [(command, failed)]
    # A parameter is held within its type as ArduPilot holds it; the airframe flies
    # within its envelope whatever is stored.
    (r,) = ac.handle(heard(tr.param_set_msg(1, "TKOFF_ALT", 1e9)), k)
    assert r.param_value == 32767.0
    (r,) = ac.handle(heard(tr.param_set_msg(1, "FS_LONG_ACTN", -1e9)), k)
    assert r.param_value == -128.0
    ac.handle(heard(tr.param_set_msg(1, "AIRSPEED_MAX", 32767.0)), k)
    ac.handle(heard(tr.param_set_msg(1, "AIRSPEED_CRUISE", 3e38)), k)
    ac.begin_epoch(k + 1)
    assert ac.state.airspeed_mps == pytest.approx(
        profiles.AIRFRAME_EAS_MPS[1] / vehicle.isa_density_ratio(ac.origin[2] + ac.alt_m))
    # A mission whose take-off goes above the ceiling: refused (INVALID_PARAM7).
    assert ac.handle(heard(tr.mission_count_msg(1, 2)), k + 1)[0].seq == 0
    ac.handle(heard(tr.mission_item_int_msg(1, tr.home_item(ac.origin))), k + 1)
    (ack,) = ac.handle(heard(tr.mission_item_int_msg(1, tr.takeoff_item(1, 0.0, 5e4))), k + 1)
    assert ack.type == int(tr.mav.MAV_MISSION_INVALID_PARAM7)
