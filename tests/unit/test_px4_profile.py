"""The emulated ``px4`` profile on the wire (sans-I/O), and against the recorded PX4 flight.

Every message goes in as a vehicle hears it (packed and parsed, ``tests.fleet_helpers.heard``)
and every reply comes out as the ground station decodes it. :func:`run` plays the world's
order of events for one aircraft in real time (epochs, failsafe, guidance ticks, streams,
then what arrived). The calibration flies the recorded reposition set-points of
``tests/data/px4_heading_steps.tlog`` through the profile and compares its heading with
PX4's ATTITUDE yaw at every sample (``docs/px4.md``: the fitted model scores 2.47 deg).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from muav import px4probe
from muav_core import vehicle
from muav_core.config import Scenario, paper_scenario
from muav_core.geometry import geodetic_to_ned, ned_to_geodetic, wrap_pi_scalar
from muav_core.mavlink import events as rx
from muav_core.mavlink import px4
from muav_core.mavlink import translate as tr
from muav_core.mavlink.local_links import read_tlog
from muav_core.mavlink.vehicle_wire import VehicleEvent, vehicle_event_from_msg
from sim_vehicles import px4profile as pp
from sim_vehicles.profiles import ArduPlaneAircraft, make_aircraft
from tests.fleet_helpers import acks, heard, wire

TLOG = Path(__file__).resolve().parents[1] / "data" / "px4_heading_steps.tlog"
EPS = 1e-9
ALT_M = 100.0


def _scenario(profile: str = "guided", **base: float) -> Scenario:
    sc = paper_scenario()
    vehicles = tuple(replace(v, autopilot="px4") for v in sc.vehicles)
    return sc.replace(vehicles=vehicles, fleet=replace(sc.fleet, profile=profile),
                      base=replace(sc.base, **base))  # fmt: skip


def _ac(lockstep: bool = False, sc: Scenario | None = None) -> pp.Px4Aircraft:
    sc = sc or _scenario()
    ac = make_aircraft(1, sc.vehicles[0], sc, lockstep)
    assert isinstance(ac, pp.Px4Aircraft)
    return ac


Inbox = list[tuple[float, VehicleEvent | Callable[[float], VehicleEvent]]]
"""What arrives, and when: an event, or a function of the time that makes it then."""


Sent = list[tuple[float, Any]]


def run(ac: pp.Px4Aircraft, t_end_s: float, inbox: Inbox | None = None,
        probes: list[float] | None = None) -> tuple[Sent, list[float]]:  # fmt: skip
    """The world (``fleet.py``, real time) for one aircraft up to ``t_end_s``.

    Returns every message sent, as the station decodes it, with its time, and the
    heading [rad] at each of the ``probes`` times.
    """
    pending = sorted(inbox or [], key=lambda x: x[0])
    looks = sorted(probes or [])
    out: list[tuple[float, Any]] = []
    headings: list[float] = []

    def events(t: float) -> None:
        msgs = ac.check_failsafe(t)
        if ac.next_control_s() <= t + EPS:
            ac.control(t)
        if ac.next_stream_s() <= t + EPS:
            msgs += ac.due_streams(t)
        out.extend((t, wire(m, ac.sysid, 1)) for m in msgs)

    while True:
        t_epoch = (ac.epoch_k + 1) * ac.dt_s
        t_ev = min(ac.next_stream_s(), ac.next_control_s())
        t_in = pending[0][0] if pending else math.inf
        t_look = looks[0] if looks else math.inf
        t = min(t_epoch, t_ev, t_in, t_look)
        if t > t_end_s + EPS:
            return out, headings
        if t_epoch <= t + EPS:
            ac.begin_epoch(ac.epoch_k + 1)
            events(t_epoch)
        elif t_ev <= t + EPS:
            events(t_ev)
        elif t_in <= t + EPS:
            item = pending.pop(0)[1]
            ev = item(t) if callable(item) else item
            out.extend((t, wire(m, ac.sysid, 1)) for m in ac.handle(ev, t))
        else:
            headings.append(ac.state_at(looks.pop(0)).heading_rad)


def _of(out: list[tuple[float, Any]], typ: str) -> list[tuple[float, Any]]:
    return [(t, m) for t, m in out if m.get_type() == typ]


def _cmd(ac: pp.Px4Aircraft, t_s: float, msg: Any) -> list[Any]:
    return [wire(m, ac.sysid, 1) for m in ac.handle(heard(msg), t_s)]


def _fly(ac: pp.Px4Aircraft) -> None:
    """Airborne in Hold at ``ALT_M``, as after its take-off (the epoch it is at)."""
    ac.start_airborne(vehicle.TurnState(0.0, 0.0, 0.0, pp.CRUISE_SPEED_MPS, 0.0), ALT_M)


def _reposition(ac: pp.Px4Aircraft, north_m: float, east_m: float, p2: float = 1.0,
                as_int: bool = True) -> Any:  # fmt: skip
    lat, lon, _ = ned_to_geodetic(north_m, east_m, 0.0, ac.origin)
    z = ac.origin[2] + ALT_M
    if as_int:
        return tr.mav.MAVLink_command_int_message(
            target_system=ac.sysid, target_component=1, frame=tr.FRAME_GLOBAL_INT,
            command=px4.CMD_DO_REPOSITION, current=0, autocontinue=0, param1=-1.0, param2=p2,
            param3=0.0, param4=math.nan, x=round(lat * 1e7), y=round(lon * 1e7), z=z)  # fmt: skip
    return tr.command_long(ac.sysid, px4.CMD_DO_REPOSITION,
                           (-1.0, p2, 0.0, math.nan, lat, lon, z))  # fmt: skip


# ----------------------------------------------------------------------------- the wire


def test_factory_builds_px4_for_px4_vehicles_with_radar_in_the_emulated_world() -> None:
    sc = _scenario()
    assert make_aircraft(1, sc.vehicles[0], sc, lockstep=True).carries_radar
    ardu = replace(sc.vehicles[0], autopilot="arduplane")
    assert not isinstance(make_aircraft(1, ardu, sc, lockstep=True), pp.Px4Aircraft)
    sitl_like = _scenario("arduplane")
    ac = make_aircraft(1, sitl_like.vehicles[0], sitl_like, lockstep=False)
    assert isinstance(ac, pp.Px4Aircraft) and not ac.carries_radar  # SITL carries none
    assert isinstance(make_aircraft(1, ardu, sitl_like, lockstep=False), ArduPlaneAircraft)
    with pytest.raises(ValueError, match="realtime"):
        make_aircraft(1, sitl_like.vehicles[0], sitl_like, lockstep=True)
    assert pp.bringup_allowance_s(sc) == pp.BRINGUP_ALLOWANCE_S
    assert pp.bringup_allowance_s(sitl_like) == 0.0
    assert pp.bringup_allowance_s(paper_scenario()) == 0.0


def test_heartbeat_is_px4_in_hold_disarmed_on_the_ground() -> None:
    out, _ = run(_ac(), 2.0)
    hbs = [m for _t, m in _of(out, "HEARTBEAT")]
    assert len(hbs) == 3  # 1 Hz at 0, 1, 2 s
    hb = hbs[0]
    assert (hb.autopilot, hb.type, hb.custom_mode) == (12, 1, px4.HOLD)
    assert not hb.base_mode & tr.mav.MAV_MODE_FLAG_SAFETY_ARMED
    ev = rx.event_from_msg(hb)
    assert isinstance(ev, rx.HeartbeatEvent) and px4.is_px4(ev) and not ev.armed
    assert not _of(out, "SYSTEM_TIME")  # PX4 sends none


def test_turn_model_is_px4_model() -> None:
    ac = _ac()
    assert ac.turn_model == px4probe.PX4_MODEL  # the fitted constants, FW_R_LIM 50, no p3
    assert ac.signs is False


def test_change_heading_unsupported_and_reposition_needs_p2_1() -> None:
    ac = _ac()
    _fly(ac)
    hdg = tr.command_long(1, tr.CMD_GUIDED_CHANGE_HEADING, (1.0, 90.0, 10.0))
    assert acks(_cmd(ac, 0.0, hdg)) == [(tr.CMD_GUIDED_CHANGE_HEADING, tr.RESULT_UNSUPPORTED)]
    for p2 in (0.0, 3.0, math.nan):
        got = acks(_cmd(ac, 0.0, _reposition(ac, 3000.0, 0.0, p2)))
        assert got == [(px4.CMD_DO_REPOSITION, tr.RESULT_UNSUPPORTED)]
    for as_int in (True, False):
        got = acks(_cmd(ac, 0.0, _reposition(ac, 0.0, 3000.0, as_int=as_int)))
        assert got == [(px4.CMD_DO_REPOSITION, tr.RESULT_ACCEPTED)]
    assert ac.px4_mode == pp.Px4Mode.AUTO_LOITER


def test_reposition_on_the_ground_is_refused() -> None:
    ac = _ac()
    got = acks(_cmd(ac, 7.0, _reposition(ac, 3000.0, 0.0)))
    assert got == [(px4.CMD_DO_REPOSITION, tr.RESULT_TEMPORARILY_REJECTED)]


def test_reposition_is_flown_as_the_line_to_the_point_then_circled() -> None:
    ac = _ac()
    _fly(ac)  # heading north, circling where it is
    point = (-400.0, 700.0)  # behind it, to the right: a turn of 120 degrees
    out, _ = run(ac, 60.0, [(0.0, heard(_reposition(ac, *point)))])
    # The course converges on the bearing from where it is to the point, and stays on it.
    pos = [m for _t, m in _of(out, "GLOBAL_POSITION_INT")]
    courses = []
    for m in pos:
        n, e, _d = vehicle_ned(ac, m)
        want = math.atan2(point[1] - e, point[0] - n)
        vn, ve = m.vx / 100.0, m.vy / 100.0
        courses.append(math.degrees(abs(wrap_pi_scalar(math.atan2(ve, vn) - want))))
    settled = [c for t, c in zip([t for t, _m in _of(out, "GLOBAL_POSITION_INT")], courses,
                                 strict=True) if 8.0 <= t <= 40.0]  # fmt: skip
    assert max(settled) < 2.0
    # 806 m away at 13.6 m/s: there in about a minute, then it circles it at NAV_LOITER_RAD.
    out2, _ = run(ac, 400.0)
    late = [vehicle_ned(ac, m) for t, m in _of(out2, "GLOBAL_POSITION_INT") if t > 200.0]
    r = [math.hypot(n - point[0], e - point[1]) for n, e, _d in late]
    assert min(r) > 0.8 * pp.NAV_LOITER_RAD_M and max(r) < 1.3 * pp.NAV_LOITER_RAD_M


def vehicle_ned(ac: pp.Px4Aircraft, m: Any) -> tuple[float, float, float]:
    return geodetic_to_ned(m.lat * 1e-7, m.lon * 1e-7, m.alt / 1000.0, ac.origin)


def test_takeoff_then_arm_climbs_in_takeoff_and_holds_at_altitude() -> None:
    ac = _ac()
    home_amsl = ac.origin[2]
    takeoff = px4.takeoff_command(1, home_amsl + ALT_M)
    assert acks(_cmd(ac, 1.0, takeoff)) == [(tr.CMD_NAV_TAKEOFF, tr.RESULT_TEMPORARILY_REJECTED)]
    assert acks(_cmd(ac, 1.0, px4.arm_command(1))) == [(tr.CMD_ARM_DISARM, tr.RESULT_DENIED)]
    out, _ = run(ac, 7.0)
    sys_status = [m for _t, m in _of(out, "SYS_STATUS")]
    prearm = tr.mav.MAV_SYS_STATUS_PREARM_CHECK
    assert not sys_status[0].onboard_control_sensors_health & prearm
    assert sys_status[-1].onboard_control_sensors_health & prearm
    first_fix = next(t for t, m in _of(out, "GLOBAL_POSITION_INT") if m.lat != 0)
    assert first_fix == pytest.approx(pp.FIX_S)
    assert acks(_cmd(ac, 7.0, takeoff)) == [(tr.CMD_NAV_TAKEOFF, tr.RESULT_ACCEPTED)]
    assert ac.px4_mode == pp.Px4Mode.AUTO_TAKEOFF and not ac.armed
    assert acks(_cmd(ac, 7.0, px4.arm_command(1))) == [(tr.CMD_ARM_DISARM, tr.RESULT_ACCEPTED)]
    out, _ = run(ac, 45.0)
    modes = [(t, m.custom_mode, bool(m.base_mode & tr.mav.MAV_MODE_FLAG_SAFETY_ARMED))
             for t, m in _of(out, "HEARTBEAT")]  # fmt: skip
    assert modes[0][1:] == (px4.TAKEOFF, True)
    hold_at = next(t for t, mode, _a in modes if mode == px4.HOLD)
    assert 28.0 < hold_at < 34.0  # PX4: 31.2 s from boot, arming at 6.7 s
    rel = [(t, m.relative_alt / 1000.0) for t, m in _of(out, "GLOBAL_POSITION_INT")]
    airborne = next(t for t, h in rel if h > 3.0)
    assert 9.0 < airborne < 12.0  # PX4: 10.1 s
    assert all(h == pytest.approx(ALT_M, abs=0.5) for t, h in rel if t > hold_at)
    assert [m.text for _t, m in _of(out, "STATUSTEXT")][-1] == "Takeoff complete"
    # Disarming in flight is refused.
    assert acks(_cmd(ac, 45.0, px4.arm_command(1, False))) == [(tr.CMD_ARM_DISARM,
                                                                tr.RESULT_DENIED)]  # fmt: skip


def test_set_mode_hold_and_rtl_others_denied() -> None:
    ac = _ac()
    _fly(ac)
    assert acks(_cmd(ac, 0.0, px4.set_mode_command(1, px4.RTL))) == [(tr.CMD_DO_SET_MODE, 0)]
    assert ac.mode_name == "AUTO.RTL"
    assert acks(_cmd(ac, 0.0, px4.set_mode_command(1, px4.HOLD))) == [(tr.CMD_DO_SET_MODE, 0)]
    got = acks(_cmd(ac, 0.0, px4.set_mode_command(1, px4.OFFBOARD)))
    assert got == [(tr.CMD_DO_SET_MODE, tr.RESULT_DENIED)]  # not emulated
    assert ac.mode_name == "AUTO.LOITER"


def test_message_intervals_in_vehicle_time_zero_is_5hz_request_data_stream_ignored() -> None:
    ac = _ac()
    out, _ = run(ac, 0.99)
    assert len(_of(out, "GLOBAL_POSITION_INT")) == 50  # SITL's start-up rate
    gpi = tr.MSG_ID_GLOBAL_POSITION_INT
    ok = tr.set_message_interval_command(1, gpi, 0.1)
    assert acks(_cmd(ac, 1.0, ok)) == [(tr.CMD_SET_MESSAGE_INTERVAL, tr.RESULT_ACCEPTED)]
    out, _ = run(ac, 2.0)  # from the next boundary after now: 1.1 .. 2.0 s
    assert len(_of(out, "GLOBAL_POSITION_INT")) == 10
    _cmd(ac, 2.0, tr.request_data_stream_msg(1, tr.DATA_STREAM_ALL, 2, start=True))
    out, _ = run(ac, 3.0)
    assert len(_of(out, "GLOBAL_POSITION_INT")) == 10  # ignored
    zero = tr.command_long(1, tr.CMD_SET_MESSAGE_INTERVAL, (float(gpi), 0.0))
    assert acks(_cmd(ac, 3.0, zero)) == [(tr.CMD_SET_MESSAGE_INTERVAL, tr.RESULT_ACCEPTED)]
    out, _ = run(ac, 5.0)
    assert len(_of(out, "GLOBAL_POSITION_INT")) == 10  # 5 Hz, not the start-up's 50
    off = tr.set_message_interval_command(1, tr.MSG_ID_ATTITUDE, None)
    assert acks(_cmd(ac, 5.0, off)) == [(tr.CMD_SET_MESSAGE_INTERVAL, tr.RESULT_ACCEPTED)]
    out, _ = run(ac, 6.0)
    assert not _of(out, "ATTITUDE")
    st = tr.set_message_interval_command(1, tr.MSG_ID_SYSTEM_TIME, 1.0)
    assert acks(_cmd(ac, 6.0, st)) == [(tr.CMD_SET_MESSAGE_INTERVAL, tr.RESULT_DENIED)]


def _read(ac: pp.Px4Aircraft, name: str) -> Any:
    msgs = _cmd(ac, 0.0, tr.param_request_read_msg(1, name))
    assert len(msgs) == 1
    return msgs[0]


def test_params_typed_and_int32_bytewise() -> None:
    ac = _ac()
    want = {"FW_AIRSPD_TRIM": 15.0, "FW_AIRSPD_MIN": 10.0, "FW_AIRSPD_MAX": 20.0,
            "FW_R_LIM": 50.0, "NAV_DLL_ACT": 0, "COM_DL_LOSS_T": 10}  # fmt: skip
    for name, value in want.items():
        m = _read(ac, name)
        assert px4.param_value(m) == value and type(px4.param_value(m)) is type(value)
        kind = px4.PARAM_TYPE_INT32 if isinstance(value, int) else px4.PARAM_TYPE_REAL32
        assert m.param_type == kind and m.param_count == len(pp.PARAMS)
    assert _read(ac, "COM_DL_LOSS_T").param_value == pytest.approx(1.4e-44, rel=0.01)  # bytes
    assert px4.Limits.from_params({n: float(want[n]) for n in px4.REACH_PARAMS}) is not None
    assert not _cmd(ac, 0.0, tr.param_request_read_msg(1, "NO_SUCH"))
    listed = _cmd(ac, 0.0, tr.mav.MAVLink_param_request_list_message(1, 1))
    assert sorted(tr.param_name(m) for m in listed) == sorted(pp.PARAMS)
    echo = _cmd(ac, 0.0, px4.param_set_msg(1, "COM_DL_LOSS_T", 7, px4.PARAM_TYPE_INT32))
    assert [px4.param_value(m) for m in echo] == [7]
    _cmd(ac, 0.0, px4.param_set_msg(1, "FW_R_LIM", 40.0, px4.PARAM_TYPE_REAL32))
    assert ac.turn_model.roll_limit_deg == 40.0
    assert ac.turn_model.lateral_accel_mps2 == pytest.approx(9.80665 * math.tan(math.radians(40)))


def _silence(nav_dll_act: int) -> pp.Px4Aircraft:
    ac = _ac()
    _fly(ac)
    _cmd(ac, 0.0, px4.param_set_msg(1, "NAV_DLL_ACT", nav_dll_act, px4.PARAM_TYPE_INT32))
    ac.handle(heard(tr.gcs_heartbeat_msg()), 0.0)
    run(ac, 0.5, [(0.2, heard(_reposition(ac, 3000.0, 0.0)))])
    run(ac, 60.0)  # the ground station is silent from t = 0
    return ac


def test_data_link_loss_does_nothing_by_default_rtl_when_configured() -> None:
    quiet = _silence(0)
    assert quiet.mode_name == "AUTO.LOITER" and not quiet.failsafe
    assert quiet.state.heading_rad == pytest.approx(0.0, abs=0.01)  # still on its line
    rtl = _silence(2)
    assert rtl.mode_name == "AUTO.RTL" and rtl.failsafe


def test_setup_signing_ignored() -> None:
    ac = _ac()
    msg = tr.mav.MAVLink_setup_signing_message(1, 1, bytes(32), 0)
    before = ac.counters["ignored_type"]
    assert ac.handle(vehicle_event_from_msg(wire(msg)), 0.0) == []
    assert ac.counters["ignored_type"] == before + 1


def test_lockstep_reposition_after_step_flies_from_the_next_epoch() -> None:
    def flown(before_step: bool | None) -> list[float]:
        ac = _ac(lockstep=True)
        _fly(ac)
        if before_step:
            _cmd(ac, 0.0, _reposition(ac, 0.0, 3000.0))
        assert ac.handle(heard(tr.step_msg(1, 0, 0)), 0.0) == [] and ac.released_for(0)
        if before_step is False:
            _cmd(ac, 0.0, _reposition(ac, 0.0, 3000.0))  # after the step: from t = 1
        return run(ac, 3.0, probes=[0.5, 1.0, 2.0, 3.0])[1]

    none, before, after = flown(None), flown(True), flown(False)
    assert after[:2] == none[:2]  # the first step flies what it had
    assert before[:2] != none[:2]
    assert after[2:] != none[2:]  # then the reposition
    assert abs(wrap_pi_scalar(after[3] - math.pi / 2)) < abs(wrap_pi_scalar(none[3] - math.pi / 2))


# ----------------------------------------------------------------------------- calibration


def fly_recording(path: Path) -> tuple[float, float, int]:
    """Heading RMS and max [deg] of the profile flying the recording's set-points; samples.

    Each recorded set-point's heading (its bearing from where PX4 was when it was sent)
    is sent to the profile at the PX4 time it was sent, as the ground station sends it:
    a reposition 3 km ahead of the emulated aircraft's own position on that heading.
    """
    rec = px4probe.load_recording(path)
    t0 = rec.commands[1][0]  # as calibrate.score: from the first step on
    home = next(m for _t, sent, m in read_tlog(path)
                if not sent and m.get_type() == "GLOBAL_POSITION_INT")  # fmt: skip
    home_amsl_m = (home.alt - home.relative_alt) / 1000.0
    sc = _scenario(lat_deg=home.lat * 1e-7, lon_deg=home.lon * 1e-7, alt_m=home_amsl_m)
    ac = _ac(sc=sc)
    yaw = np.unwrap(rec.heading_rad)
    h0 = float(np.interp(t0, rec.t_s, yaw))
    rate0 = float(np.interp(t0, rec.t_s[1:], np.diff(yaw) / np.diff(rec.t_s)))
    ac.start_airborne(vehicle.TurnState(0.0, 0.0, wrap_pi_scalar(h0), pp.CRUISE_SPEED_MPS,
                                        rate0), ALT_M)  # fmt: skip

    def setpoint(heading_rad: float) -> Callable[[float], VehicleEvent]:
        def at(t_s: float) -> VehicleEvent:
            st = ac.state_at(t_s)
            lat, lon, _ = ned_to_geodetic(st.north_m, st.east_m, 0.0, ac.origin)
            return heard(px4.heading_setpoint_command(1, lat, lon, heading_rad,
                                                      home_amsl_m + ALT_M))  # fmt: skip
        return at

    inbox: Inbox = [(t - t0, setpoint(h)) for t, h, _a in rec.commands[1:]]
    sel = rec.t_s >= t0
    probes = [float(t - t0) for t in rec.t_s[sel]]
    out, psi = run(ac, probes[-1], inbox, probes)
    accepted = acks([m for _t, m in out]).count((px4.CMD_DO_REPOSITION, tr.RESULT_ACCEPTED))
    assert accepted == len(inbox)
    err = np.degrees(np.angle(np.exp(1j * (np.asarray(psi) - rec.heading_rad[sel]))))
    return float(np.sqrt(np.mean(err**2))), float(np.max(np.abs(err))), len(err)


def test_the_px4_profile_flies_the_recorded_sequence_within_its_figure() -> None:
    rms, worst, n = fly_recording(TLOG)
    assert n > 3000  # the whole 349 s sequence, at 10 Hz
    assert rms < 2.5, (rms, worst)  # the recording's fitted figure: 2.47 deg (measured 2.467)
    assert worst < 15.0
