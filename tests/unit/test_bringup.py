"""Bring-up state machine (ground_station/bringup.py) and the arduplane profile it flies."""

from __future__ import annotations

import math
from typing import Any

import pytest

from ground_station.bringup import Bringup as _Bringup
from ground_station.bringup import Phase
from muav_core.config import FleetConfig, GcsConfig, Wind, paper_scenario
from muav_core.geometry import geodetic_to_ned
from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from muav_core.mavlink.outbound import encode
from muav_core.orders import Arm, ParamRequest, ParamSet, SetMode
from sim_vehicles.profiles import PREARM_S, ArduPlaneAircraft, make_aircraft
from tests.fleet_helpers import acks, heard, wire

SC = paper_scenario().replace(fleet=FleetConfig(profile="arduplane"))
H = tr.CMD_GUIDED_CHANGE_HEADING


class Bringup(_Bringup):
    """The bring-up with its orders as they leave on the wire (what an ArduPlane reads)."""

    def start(self, now: float | None) -> list[Any]:  # type: ignore[override]
        return [encode(self.sysid, o) for o in super().start(now)]

    def poll(self, now: float | None) -> list[Any]:  # type: ignore[override]
        return [encode(self.sysid, o) for o in super().poll(now)]

    def on_event(self, ev: rx.Event, now: float | None) -> list[Any]:  # type: ignore[override]
        return [encode(self.sysid, o) for o in super().on_event(ev, now)]


def _ev(msg: Any, sysid: int = 255, compid: int = 190) -> rx.Event:
    """``msg`` as the ground station's edge hands it on after ``sysid``/``compid`` sent it."""
    return rx.event_from_msg(wire(msg, sysid, compid))


def _plane(sc: Any = SC) -> ArduPlaneAircraft:
    ac = make_aircraft(1, sc.vehicles[0], sc, lockstep=False)
    assert isinstance(ac, ArduPlaneAircraft)
    return ac


class World:
    """One emulated ArduPlane driven the way the fleet drives it, plus what it sent."""

    def __init__(self, ac: ArduPlaneAircraft) -> None:
        self.ac = ac
        self.t_s = 0.0
        self.sent: list[Any] = []

    def run_to(self, t_end_s: float) -> list[Any]:
        """Every event (epochs, guidance, streams) up to ``t_end_s``; returns the messages."""
        ac = self.ac
        out: list[Any] = []
        while True:
            t_epoch = (ac.epoch_k + 1) * ac.dt_s
            t_ev = min(ac.next_control_s(), ac.next_stream_s())
            t = min(t_epoch, t_ev)
            if t > t_end_s + 1e-9:
                break
            if t_epoch <= t_ev + 1e-9:
                ac.begin_epoch(ac.epoch_k + 1)
            out += ac.check_failsafe(t)
            if ac.next_control_s() <= t + 1e-9:
                ac.control(t)
            if ac.next_stream_s() <= t + 1e-9:
                out += ac.due_streams(t)
        self.t_s = t_end_s
        self.sent += out
        return out

    def send(self, msg: Any, sysid: int = 255) -> list[Any]:
        return self.ac.handle(heard(msg, sysid), self.t_s)


def _texts(msgs: list[Any]) -> list[str]:
    return [rx.event_from_msg(m).text for m in msgs if m.get_type() == "STATUSTEXT"]


# ----------------------------------------------------------------------------- the profile


def test_starts_on_the_ground_and_arming_fails_until_prearm() -> None:
    w = World(_plane())
    msgs = w.run_to(2.0)
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert gpi and all(not _ev(m, 1).has_fix for m in gpi)  # no fix yet
    hb = _ev([m for m in msgs if m.get_type() == "HEARTBEAT"][-1], 1)
    assert isinstance(hb, rx.HeartbeatEvent)
    assert hb.custom_mode == tr.PlaneMode.MANUAL and not hb.armed
    w.run_to(10.0)
    replies = w.send(tr.arm_command(1, True))
    assert acks(replies) == [(tr.CMD_ARM_DISARM, tr.RESULT_FAILED)]
    assert any(t.startswith("Arm: ") for t in _texts(replies))
    sys_status = [m for m in w.sent if m.get_type() == "SYS_STATUS"]
    assert not _ev(sys_status[-1], 1).prearm_ok
    w.run_to(PREARM_S + 1.0)
    sys_status = [m for m in w.sent if m.get_type() == "SYS_STATUS"]
    assert _ev(sys_status[-1], 1).prearm_ok
    assert acks(w.send(tr.arm_command(1, True))) == [(tr.CMD_ARM_DISARM, tr.RESULT_ACCEPTED)]
    # Parked, even in wind, and still not moving while armed on the ground in MANUAL.
    assert w.ac.state.north_m == SC.vehicles[0].north_m


def test_parked_aircraft_does_not_drift_in_wind() -> None:
    w = World(_plane(SC.replace(wind=Wind(vn_mps=5.0, ve_mps=-3.0))))
    msgs = w.run_to(8.0)
    last = _ev([m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"][-1], 1)
    assert isinstance(last, rx.PositionEvent)
    north_m, _e, _d = geodetic_to_ned(last.lat_deg, last.lon_deg, last.alt_m, SC.base.origin)
    assert north_m == pytest.approx(SC.vehicles[0].north_m, abs=0.02)
    assert last.vn_mps == 0.0 and last.ve_mps == 0.0


def test_mode_before_prearm_is_overridden_back_to_manual() -> None:
    w = World(_plane())
    w.run_to(1.7)
    assert acks(w.send(tr.do_set_mode_command(1, tr.PlaneMode.GUIDED))) == [
        (tr.CMD_DO_SET_MODE, tr.RESULT_ACCEPTED)]  # fmt: skip
    assert w.ac.mode == tr.PlaneMode.GUIDED
    w.run_to(3.0)
    assert w.ac.mode == tr.PlaneMode.MANUAL and w.ac.counters["mode_overridden"] == 1


def test_heading_refusals_and_modes_by_set_mode() -> None:
    w = World(_plane())
    w.run_to(PREARM_S + 1)
    assert acks(w.send(tr.heading_command_long(1, 1.0, 10.0))) == [(H, tr.RESULT_FAILED)]
    sm = w.send(tr.set_mode_msg(1, tr.PlaneMode.GUIDED))
    assert acks(sm) == [(11, tr.RESULT_ACCEPTED)] and w.ac.mode == tr.PlaneMode.GUIDED
    assert acks(w.send(tr.command_long(1, H, (3.0, 90.0, 10.0)))) == [(H, tr.RESULT_DENIED)]
    assert acks(w.send(tr.command_long(1, H, (1.0, 360.0, 10.0)))) == [(H, tr.RESULT_DENIED)]
    assert acks(w.send(tr.set_mode_msg(1, 99))) == [(11, tr.RESULT_FAILED)]
    assert acks(w.send(tr.command_long(1, 31999, ()))) == [(31999, tr.RESULT_UNSUPPORTED)]


def test_takeoff_climbs_40_m_in_about_7_s_then_guided_holds_heading_until_mode_change() -> None:
    w = World(_plane())
    w.run_to(PREARM_S + 0.5)
    (pv,) = w.send(tr.param_set_msg(1, "TKOFF_ALT", 40.0))
    assert pv.get_type() == "PARAM_VALUE" and tr.param_name(wire(pv, 1)) == "TKOFF_ALT"
    assert w.send(tr.param_set_msg(1, "NO_SUCH_PARAM", 1.0)) == []
    w.send(tr.arm_command(1, True))
    w.send(tr.do_set_mode_command(1, tr.PlaneMode.TAKEOFF))
    t_roll = math.ceil(w.t_s)  # the take-off run starts at the next epoch
    w.run_to(t_roll + 6.5)
    assert 35.0 < w.ac.height_at(w.t_s) < 40.0
    w.run_to(t_roll + 8.0)
    assert w.ac.height_at(w.t_s) == 40.0 and "Takeoff complete at 40.0m" in _texts(w.sent)
    assert w.ac.mode == tr.PlaneMode.TAKEOFF
    assert acks(w.send(tr.change_altitude_command_int(1, 100.0))) == [
        (tr.CMD_GUIDED_CHANGE_ALTITUDE, tr.RESULT_FAILED)]  # fmt: skip
    w.send(tr.do_set_mode_command(1, tr.PlaneMode.GUIDED))
    assert acks(w.send(tr.change_altitude_command_int(1, 0.0))) == [
        (tr.CMD_GUIDED_CHANGE_ALTITUDE, tr.RESULT_DENIED)]  # fmt: skip
    assert acks(w.send(tr.change_altitude_command_int(1, 100.0))) == [
        (tr.CMD_GUIDED_CHANGE_ALTITUDE, tr.RESULT_ACCEPTED)]  # fmt: skip
    assert acks(w.send(tr.heading_command_long(1, math.pi / 2, 10.0))) == [(H, 0)]
    w.run_to(w.t_s + 40.0)  # a bank-limited turn, then within 1e-3 rad (~0.27/s decay)
    assert w.ac.state.heading_rad == pytest.approx(math.pi / 2, abs=1e-3)
    assert w.ac.height_at(w.t_s) == pytest.approx(100.0)
    w.send(tr.do_set_mode_command(1, tr.PlaneMode.LOITER))
    w.send(tr.do_set_mode_command(1, tr.PlaneMode.GUIDED))
    assert w.ac.guided_heading_rad is None  # dropped: the ground station must restate it


@pytest.mark.parametrize(("action", "mode"), [(0, tr.PlaneMode.GUIDED), (1, tr.PlaneMode.RTL),
                                              (2, tr.PlaneMode.FBWA)])  # fmt: skip
def test_gcs_failsafe_follows_fs_params(action: int, mode: int) -> None:
    w = World(_plane())
    w.run_to(PREARM_S + 0.5)
    w.send(tr.gcs_heartbeat_msg())
    w.send(tr.arm_command(1, True))
    w.send(tr.do_set_mode_command(1, tr.PlaneMode.GUIDED))
    w.run_to(40.0)  # FS_GCS_ENABL = 0 (default): no failsafe however long
    assert not w.ac.failsafe
    w.send(tr.param_set_msg(1, "FS_GCS_ENABL", 1.0))
    w.send(tr.param_set_msg(1, "FS_LONG_ACTN", float(action)))
    w.send(tr.gcs_heartbeat_msg())
    w.send(tr.heading_command_long(1, 1.0, 10.0))  # COMMAND_* do not reset the timer
    w.run_to(44.0)
    assert not w.ac.failsafe
    w.run_to(46.5)
    assert w.ac.failsafe and w.ac.mode == mode
    cleared = w.send(tr.gcs_heartbeat_msg())
    assert "GCS Failsafe Cleared" in _texts(cleared) and w.ac.mode == mode


# ----------------------------------------------------------------------------- the bring-up


def _drive(bu: Bringup, w: World, t_end_s: float, now0: float = 0.0) -> None:
    """Shuttle messages between the bring-up and the aircraft; host time = vehicle time."""
    out = bu.start(now0)
    while w.t_s < t_end_s and not bu.ready:
        for m in out:
            for r in w.send(m):
                bu_out = bu.on_event(_ev(r, 1, 1), w.t_s)
                out_next = bu_out
                out += out_next
        out = []
        for m in w.run_to(w.t_s + 0.1):
            out += bu.on_event(_ev(m, 1, 1), w.t_s)
        out += bu.poll(w.t_s)


def test_bringup_takes_the_emulated_arduplane_to_guided() -> None:
    w = World(_plane())
    bu = Bringup(1, GcsConfig(), takeoff_alt_m=40.0, cruise_alt_m=100.0)
    _drive(bu, w, 80.0)
    assert bu.phase is Phase.READY, bu.events
    assert w.ac.mode == tr.PlaneMode.GUIDED and w.ac.armed and w.ac.airborne
    assert w.ac.params["TKOFF_ALT"] == 40.0 and w.ac.counters["arm_failed"] == 0
    assert [a for a in bu.acks if a[1] != tr.RESULT_ACCEPTED] == []
    assert [c for c, _ in bu.acks] == [511, 511, 400, 176, 176, 43001]
    assert w.ac.streams[33].interval_s == pytest.approx(0.1)
    assert [e for e in bu.events if "->" in e][-1] == "altitude -> ready"


def _ack(command: int, result: int, target: int = 255) -> rx.Event:
    return _ev(tr.command_ack_msg(command, result, target, 190), 1, 1)


def test_bringup_falls_back_to_request_data_stream_and_retries_refusals() -> None:
    bu = Bringup(1, GcsConfig(retry_s=1.0), 40.0, 100.0)
    first = bu.start(0.0)
    assert [m.command for m in first] == [511, 511]
    assert bu.on_event(_ack(511, tr.RESULT_ACCEPTED, target=254), 0.1) == []  # not ours
    assert bu.poll(0.5) == []
    assert [m.get_type() for m in bu.poll(1.0)] == ["COMMAND_LONG"] * 2
    out = bu.on_event(_ack(511, tr.RESULT_UNSUPPORTED), 1.1)
    assert [m.get_type() for m in out] == ["REQUEST_DATA_STREAM"] * 2
    assert bu.phase is Phase.FIX and bu.fallback_streams
    bu.phase = Phase.ARM
    assert bu.on_event(_ack(400, tr.RESULT_FAILED), 2.0) == [] and bu.phase is Phase.ARM
    assert [m.command for m in bu.poll(3.5)] == [400]  # re-sent after retry_s
    assert bu.poll(None) == []  # replay never re-sends
    out = bu.on_event(_ack(400, tr.RESULT_ACCEPTED), 3.6)
    assert bu.phase is Phase.TAKEOFF and [(m.command, m.param2) for m in out] == [(176, 13.0)]
    out = bu.on_event(_ack(176, tr.RESULT_UNSUPPORTED), 3.7)  # no TAKEOFF mode: a mission
    assert bu.phase is Phase.MISSION and not bu.ready and _types(out) == ["MISSION_COUNT"]


def test_quiet_streams_stops_the_default_streams_before_asking_for_its_two() -> None:
    # For a telemetry radio: every stream group stopped on this link, then only what the
    # ground station reads (measured on ArduPlane SITL: 365 B/s per aircraft in all).
    bu = Bringup(1, GcsConfig(quiet_streams=True, position_hz=2.0, status_hz=1.0), 40.0, 100.0)
    first = bu.start(0.0)
    assert _types(first) == ["REQUEST_DATA_STREAM", "COMMAND_LONG", "COMMAND_LONG"]
    stop = first[0]
    assert (stop.req_stream_id, stop.start_stop, stop.target_system) == (0, 0, 1)
    assert [(m.command, m.param2) for m in first[1:]] == [(511, 500_000.0), (511, 1_000_000.0)]
    assert _types(Bringup(1, GcsConfig(), 40.0, 100.0).start(0.0)) == ["COMMAND_LONG"] * 2


def test_bringup_without_an_answer_to_set_message_interval_falls_back() -> None:
    bu = Bringup(1, GcsConfig(retry_s=1.0), 40.0, 100.0)
    bu.start(0.0)
    bu.poll(1.0)
    bu.poll(2.0)
    out = bu.poll(3.0)
    assert [m.get_type() for m in out] == ["REQUEST_DATA_STREAM"] * 2 and bu.phase is Phase.FIX


# ----------------------------------------------------------------------------- no TAKEOFF mode

NT = paper_scenario().replace(fleet=FleetConfig(profile="arduplane-notakeoff"))


def _types(msgs: list[Any]) -> list[str]:
    return [m.get_type() for m in msgs]


def _mission_acks(msgs: list[Any]) -> list[int]:
    return [int(m.type) for m in msgs if m.get_type() == "MISSION_ACK"]


def _upload(w: World, items: list[tr.MissionItem]) -> list[Any]:
    """Upload ``items`` by the book; returns every reply (asserting each request's seq)."""
    got = w.send(tr.mission_count_msg(1, len(items)))
    replies = list(got)
    for item in items:
        (req,) = got
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == item.seq
        assert (req.target_system, req.target_component) == (255, 190)
        got = w.send(tr.mission_item_int_msg(1, item))
        replies += got
    return replies


def test_notakeoff_answers_takeoff_like_an_unknown_mode() -> None:
    w = World(_plane(NT))
    w.run_to(PREARM_S + 0.5)
    assert acks(w.send(tr.do_set_mode_command(1, tr.PlaneMode.TAKEOFF))) == [
        (tr.CMD_DO_SET_MODE, tr.RESULT_FAILED)]  # fmt: skip
    assert acks(w.send(tr.set_mode_msg(1, tr.PlaneMode.TAKEOFF))) == [(11, tr.RESULT_FAILED)]
    msgs = w.run_to(w.t_s + 1.0)
    assert _texts(msgs).count("No such mode 13") == 2
    hb = rx.event_from_msg(wire([m for m in msgs if m.get_type() == "HEARTBEAT"][-1], 1))
    assert hb.custom_mode == tr.PlaneMode.MANUAL
    # The full profile still has it.
    w2 = World(_plane())
    assert acks(w2.send(tr.do_set_mode_command(1, tr.PlaneMode.TAKEOFF))) == [
        (tr.CMD_DO_SET_MODE, tr.RESULT_ACCEPTED)]  # fmt: skip


def test_mission_upload_by_the_protocol_and_its_refusals() -> None:
    w = World(_plane(NT))
    items = [tr.home_item(NT.base.origin), tr.takeoff_item(1, 15.0, 60.0),
             tr.loiter_unlim_item(2, 60.0)]  # fmt: skip
    # Item without an upload; out of sequence (the upload goes on); from someone else.
    assert _mission_acks(w.send(tr.mission_item_int_msg(1, items[0]))) == [tr.MISSION_ERROR]
    (req0,) = w.send(tr.mission_count_msg(1, 3))
    assert req0.get_type() == "MISSION_REQUEST_INT" and req0.seq == 0
    assert _mission_acks(w.send(tr.mission_item_int_msg(1, items[1]))) == [
        tr.MISSION_INVALID_SEQUENCE]  # fmt: skip
    other = heard(tr.mission_count_msg(1, 3), 255, 191)  # another component of the station
    assert _mission_acks(w.ac.handle(other, w.t_s)) == [tr.MISSION_DENIED]
    (req1,) = w.send(tr.mission_item_int_msg(1, items[0]))
    assert req1.seq == 1
    # A frame ArduPilot cannot store: refused and the upload abandoned.
    bad = tr.MissionItem(1, tr.CMD_NAV_TAKEOFF, 1, alt_m=60.0)  # MAV_FRAME_LOCAL_NED
    assert _mission_acks(w.send(tr.mission_item_int_msg(1, bad))) == [
        tr.MISSION_UNSUPPORTED_FRAME]  # fmt: skip
    assert _mission_acks(w.send(tr.mission_item_int_msg(1, items[1]))) == [tr.MISSION_ERROR]
    unsupported = tr.MissionItem(1, 21, tr.FRAME_GLOBAL_RELATIVE_ALT_INT)  # NAV_LAND
    w.send(tr.mission_count_msg(1, 2))
    w.send(tr.mission_item_int_msg(1, items[0]))
    assert _mission_acks(w.send(tr.mission_item_int_msg(1, unsupported))) == [
        tr.MISSION_UNSUPPORTED]  # fmt: skip
    assert _mission_acks(w.send(tr.mission_count_msg(1, 101))) == [tr.MISSION_NO_SPACE]
    # By the book.
    replies = _upload(w, items)
    assert _mission_acks(replies) == [tr.MISSION_ACCEPTED]
    assert [i.command for i in w.ac.mission] == [16, tr.CMD_NAV_TAKEOFF, tr.CMD_NAV_LOITER_UNLIM]
    assert w.ac.mission[1].alt_m == 60.0 and w.ac.mission[1].params_1_to_4[0] == 15.0
    assert w.ac.counters["mission_refused"] == 7


def test_mission_upload_re_requests_then_cancels_on_vehicle_time() -> None:
    w = World(_plane(NT))
    w.run_to(5.0)
    w.send(tr.mission_count_msg(1, 3))
    msgs = w.run_to(7.5)
    reqs = [m.seq for m in msgs if m.get_type() == "MISSION_REQUEST_INT"]
    assert reqs and set(reqs) == {0}  # re-requested about every second
    msgs = w.run_to(14.0)
    assert _mission_acks(msgs) == [tr.MISSION_OPERATION_CANCELLED]
    assert _mission_acks(w.send(tr.mission_item_int_msg(1, tr.home_item(NT.base.origin)))) == [
        tr.MISSION_ERROR]  # fmt: skip


def test_auto_flies_the_nav_takeoff_then_loiters_and_a_takeoff_only_mission_ends_in_rtl() -> None:
    for with_loiter in (True, False):
        w = World(_plane(NT))
        w.run_to(PREARM_S + 0.5)
        items = [tr.home_item(NT.base.origin), tr.takeoff_item(1, 15.0, 30.0)]
        if with_loiter:
            items.append(tr.loiter_unlim_item(2, 30.0))
        _upload(w, items)
        w.send(tr.arm_command(1, True))
        assert acks(w.send(tr.do_set_mode_command(1, tr.PlaneMode.AUTO))) == [
            (tr.CMD_DO_SET_MODE, tr.RESULT_ACCEPTED)]  # fmt: skip
        t_roll = math.ceil(w.t_s)
        w.run_to(t_roll + 4.0)
        assert w.ac.airborne and 20.0 < w.ac.height_at(w.t_s) < 30.0
        msgs = w.run_to(t_roll + 8.0)
        assert w.ac.height_at(w.t_s) == 30.0
        texts = _texts(w.sent)
        assert "Mission: 1 Takeoff" in texts and "Takeoff complete at 30.0m" in texts
        assert [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"] == [1]
        if with_loiter:
            assert w.ac.mode == tr.PlaneMode.AUTO and w.ac.mission_seq == 2
            assert [m.seq for m in w.sent if m.get_type() == "MISSION_CURRENT"] == [1, 2]
            assert w.ac.loiter_center is not None
        else:
            assert w.ac.mode == tr.PlaneMode.RTL
            assert "Mission complete, changing mode to RTL" in texts


def test_bringup_takes_the_notakeoff_arduplane_up_with_a_mission() -> None:
    w = World(_plane(NT))
    bu = Bringup(1, GcsConfig(), takeoff_alt_m=40.0, cruise_alt_m=100.0, home=NT.base.origin)
    _drive(bu, w, 90.0)
    assert bu.phase is Phase.READY, bu.events
    assert bu.takeoff_method == "mission" and bu.mission_acks == [tr.MISSION_ACCEPTED]
    assert w.ac.mode == tr.PlaneMode.GUIDED and w.ac.armed and w.ac.airborne
    assert [i.command for i in w.ac.mission] == [16, tr.CMD_NAV_TAKEOFF, tr.CMD_NAV_LOITER_UNLIM]
    assert bu.acks == [(511, 0), (511, 0), (400, 0), (176, tr.RESULT_FAILED), (176, 0), (176, 0),
                       (43001, 0)]  # fmt: skip
    phases = [e for e in bu.events if "->" in e]
    i = phases.index("takeoff -> mission")
    assert phases[i:i + 4] == ["takeoff -> mission", "mission -> auto", "auto -> climb",
                           "climb -> guided"]  # fmt: skip
    assert "aircraft: No such mode 13" in bu.events
    assert w.ac.height_at(w.t_s) >= 40.0 - GcsConfig().alt_reached_m


def _mack(result: int) -> rx.Event:
    return _ev(tr.mission_ack_msg(255, 190, result), 1, 1)


def _mreq(seq: int) -> rx.Event:
    return _ev(tr.mission_request_int_msg(255, 190, seq), 1, 1)


def test_bringup_mission_states_sans_io() -> None:
    bu = Bringup(1, GcsConfig(retry_s=1.0), 40.0, 100.0, home=(40.0, -111.0, 1400.0))
    bu.start(0.0)
    bu.phase = Phase.TAKEOFF
    out = bu.on_event(_ack(176, tr.RESULT_FAILED), 1.0)
    assert bu.phase is Phase.MISSION and _types(out) == ["MISSION_COUNT"] and out[0].count == 3
    (item0,) = bu.on_event(_mreq(0), 1.1)
    assert item0.get_type() == "MISSION_ITEM_INT" and item0.seq == 0 and item0.x == 400000000
    assert bu.poll(1.5) == [] and bu.poll(2.15) != []  # silence for retry_s: MISSION_COUNT again
    (it1,) = bu.on_event(_mreq(1), 2.2)
    assert (it1.command, it1.frame, it1.param1, it1.z) == (22, 6, 15.0, 40.0)
    assert bu.on_event(_mreq(7), 2.3) == []  # not ours to give
    assert bu.on_event(_mack(tr.MISSION_INVALID_SEQUENCE), 2.4) == []
    assert bu.on_event(_mack(tr.MISSION_ACCEPTED), 2.5) == []  # not all items sent yet
    (it2,) = bu.on_event(_mreq(2), 2.6)
    assert it2.command == tr.CMD_NAV_LOITER_UNLIM and it2.x == 0 and it2.y == 0
    assert bu.on_event(_ev(tr.mission_ack_msg(254, 190, 0), 1, 1), 2.7) == []  # not ours
    out = bu.on_event(_mack(tr.MISSION_ACCEPTED), 2.7)
    assert bu.phase is Phase.AUTO and [(m.command, m.param2) for m in out] == [(176, 10.0)]
    bu.on_event(_ack(176, tr.RESULT_ACCEPTED), 2.8)
    assert bu.phase is Phase.CLIMB and bu.takeoff_method == "mission"
    hb = _ev(tr.heartbeat_msg(tr.PlaneMode.RTL, True), 1, 1)
    out = bu.on_event(hb, 3.0)  # left AUTO while climbing: AUTO again
    assert bu.phase is Phase.AUTO and [m.param2 for m in out] == [10.0]
    bu.on_event(_ack(176, tr.RESULT_DENIED), 3.1)
    assert bu.phase is Phase.FAILED


def test_bringup_mission_upload_is_bounded() -> None:
    # Refused every time: MISSION_TRIES uploads, then FAILED.
    bu = Bringup(1, GcsConfig(retry_s=1.0), 40.0, 100.0)
    bu.start(0.0)
    bu.phase = Phase.TAKEOFF
    bu.on_event(_ack(176, tr.RESULT_UNSUPPORTED), 1.0)
    counts = 1
    for _ in range(5):
        counts += _types(bu.on_event(_mack(tr.MISSION_DENIED), 1.1)).count("MISSION_COUNT")
    assert counts == 3 and bu.phase is Phase.FAILED and len(bu.mission_acks) == 3
    # Never answered: re-sent every retry_s, then FAILED.
    bu = Bringup(1, GcsConfig(retry_s=1.0), 40.0, 100.0)
    bu.start(0.0)
    bu.phase = Phase.TAKEOFF
    bu.on_event(_ack(176, tr.RESULT_FAILED), 1.0)
    sent = [_types(bu.poll(t)) for t in (2.0, 3.0, 4.0, 5.0)]
    assert sent[:2] == [["MISSION_COUNT"]] * 2 and sent[2] == [] and bu.phase is Phase.FAILED


# ----------------------------------------------------------------------------- ParamReader


def _names(orders: list[Any]) -> list[str]:
    assert all(isinstance(o, ParamRequest) for o in orders)
    return [o.name for o in orders]


def test_param_reader_asks_again_for_the_unanswered_then_gives_up() -> None:
    from ground_station.bringup import REACH_PARAMS, ParamReader

    rd = ParamReader(7, retry_s=1.0)
    assert _names(rd.start(0.0)) == list(REACH_PARAMS)
    assert rd.poll(0.5) == []  # not yet due
    # An answer from another component (a payload) is not the autopilot's parameter.
    assert not rd.on_event(_ev(tr.param_value_msg("ROLL_LIMIT_DEG", 45.0), 7, 158))
    assert rd.on_event(_ev(tr.param_value_msg("ROLL_LIMIT_DEG", 65.0), 7, 1))
    assert not rd.on_event(_ev(tr.param_value_msg("TKOFF_ALT", 100.0), 7, 1))  # not asked
    assert _names(rd.poll(1.0)) == ["AIRSPEED_CRUISE"]
    assert _names(rd.poll(2.0)) == ["AIRSPEED_CRUISE"]
    assert rd.poll(3.0) == [] and rd.gave_up and not rd.done  # three rounds unanswered
    assert rd.values == {"ROLL_LIMIT_DEG": 65.0} and rd.sent == 3
    assert rd.poll(None) == []  # replay never re-sends


def test_param_reader_reads_the_arduplane_profile_or_nothing() -> None:
    # Whatever the emulated aircraft answers ends up in values; the unanswered stay missing.
    from ground_station.bringup import ParamReader

    world = World(_plane())
    rd = ParamReader(1, retry_s=1.0)
    for m in rd.start(0.0):
        for reply in world.send(encode(1, m)):
            rd.on_event(_ev(reply, 1, 1))
    have = set(world.ac.params)
    assert set(rd.values) == have & set(rd.names)
    assert all(rd.values[n] == world.ac.params[n] for n in rd.values)
    assert rd.done == (set(rd.names) <= have)


@pytest.mark.parametrize("phase", [Phase.STREAMS, Phase.FIX, Phase.PREARM, Phase.TKOFF_ALT])
def test_an_aircraft_heard_armed_before_arming_is_ready_as_it_is(phase: Phase) -> None:
    """A disarmed HEARTBEAT that does not last (a forged one at start-up, say) must not send a
    flying aircraft to take off: armed before ARM, it is ready as it is."""
    bu = Bringup(1, GcsConfig(retry_s=1.0), 40.0, 100.0)
    bu.start(0.0)
    bu.phase = phase
    out = bu.on_event(_ev(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True), 1, 1), 0.5)
    assert bu.ready and out == []
    assert bu.poll(5.0) == []  # nothing more: no arming, no take-off


def test_the_ground_station_does_not_take_off_an_aircraft_after_a_forged_disarmed_heartbeat(
) -> None:
    """One forged disarmed HEARTBEAT before any genuine one: the genuine armed one that
    follows ends the bring-up, and no command to arm or take off is ever sent."""
    from ground_station.loop import GroundStation, RunOptions

    sc = SC.replace(gcs=GcsConfig(bringup=True))
    st = GroundStation(sc, RunOptions())
    forged = st.receive(wire(tr.heartbeat_msg(tr.PlaneMode.MANUAL, False), 1, 1), None, 0.0)
    genuine = st.receive(wire(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True), 1, 1), None, 0.2)
    later = st.poll(3.0) + st.poll(6.0)
    assert st.ready(1) and not st.bringing_up
    sent = {type(o.order) for o in forged + genuine + later}
    assert sent.isdisjoint({Arm, SetMode, ParamSet})
