"""What a vehicle hears (muav_core.mavlink.vehicle_wire): one event per message, as sent."""

from __future__ import annotations

import math

import pytest

from muav_core import vehicle
from muav_core.mavlink import events as rx
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink import vehicle_wire as vw
from tests.fleet_helpers import MAV, heard


def test_commands_keep_their_seven_params_and_who_sent_them() -> None:
    ev = heard(tr.command_long(3, tr.CMD_ARM_DISARM, (1.0, 2989.0, 0.0, 0.0, 5.0, 6.0, 7.0), 1),
               255, 190)  # fmt: skip
    assert ev == vw.CommandEvent(255, 190, 3, 1, tr.CMD_ARM_DISARM,
                                 (1.0, 2989.0, 0.0, 0.0, 5.0, 6.0, 7.0), False)  # fmt: skip
    msg = MAV.MAVLink_command_int_message(2, 0, 0, tr.CMD_GUIDED_CHANGE_ALTITUDE, 0, 0,
                                          0.5, 1.5, 2.5, 3.5, -7, 2_000_000_000, 60.25)  # fmt: skip
    ev = heard(msg, 254, 158)
    assert ev == vw.CommandEvent(254, 158, 2, 0, tr.CMD_GUIDED_CHANGE_ALTITUDE,
                                 (0.5, 1.5, 2.5, 3.5, -7.0, 2e9, 60.25), True)  # fmt: skip


def test_mode_step_param_and_mission_requests() -> None:
    assert heard(tr.set_mode_msg(4, tr.PlaneMode.RTL), 255, 190) == vw.SetModeEvent(
        255, 190, 4, tr.MODE_FLAG_CUSTOM_MODE_ENABLED, tr.PlaneMode.RTL)
    assert heard(tr.step_msg(2, 3_000_000, 7)) == vw.StepEvent(255, 190, 2, 1, 3_000_000, 7)
    assert heard(tr.param_set_msg(1, "TKOFF_ALT", 100.5)) == vw.ParamSetEvent(
        255, 190, 1, 1, "TKOFF_ALT", 100.5, tr.PARAM_TYPE_REAL32)
    assert heard(tr.param_request_read_msg(1, "FS_GCS_ENABL")) == vw.ParamReadEvent(
        255, 190, 1, 1, "FS_GCS_ENABL", -1)
    by_index = MAV.MAVLink_param_request_read_message(1, 1, b"", 4)
    assert heard(by_index) == vw.ParamReadEvent(255, 190, 1, 1, "", 4)
    listing = MAV.MAVLink_param_request_list_message(1, 1)
    assert heard(listing) == vw.ParamListEvent(255, 190, 1, 1)
    assert heard(tr.mission_count_msg(1, 3)) == vw.MissionCountEvent(255, 190, 1, 1, 3,
                                                                     tr.MISSION_TYPE_MISSION)
    item = tr.takeoff_item(1, 15.0, 60.0)
    ev = heard(tr.mission_item_int_msg(1, item))
    assert isinstance(ev, vw.MissionItemEvent) and ev.target_system == 1
    assert ev.item == item


def test_anything_else_is_the_stations_event() -> None:
    hb = heard(tr.gcs_heartbeat_msg(), 255, 190)
    assert isinstance(hb, rx.HeartbeatEvent) and hb.is_gcs
    pos = heard(tm.global_position_msg(2.5, 10.0, 20.0, -100.0, 3.0, 4.0, 0.0,
                                       (40.0, -111.0, 1400.0)), 1, 1)  # fmt: skip
    assert isinstance(pos, rx.PositionEvent) and pos.time_boot_s == 2.5 and pos.vn_mps == 3.0
    assert isinstance(heard(tm.system_time_msg(1.0, 0)), rx.SystemTimeEvent)


@pytest.mark.parametrize(("p1", "p2", "p3", "result"), [
    (1.0, 90.0, 10.0, tr.RESULT_ACCEPTED), (0.0, 359.9, 0.0, tr.RESULT_ACCEPTED),
    (2.0, 0.0, 5.0, tr.RESULT_ACCEPTED), (1.0, 360.0, 10.0, tr.RESULT_DENIED),
    (1.0, math.nan, 10.0, tr.RESULT_DENIED), (3.0, 90.0, 10.0, tr.RESULT_DENIED),
    (1.0, 90.0, math.inf, tr.RESULT_DENIED),
])  # fmt: skip
def test_heading_change_is_read_as_arduplane_reads_it(p1: float, p2: float, p3: float,
                                                      result: int) -> None:  # fmt: skip
    hc = vw.decode_heading_change(p1, p2, p3)
    assert hc.result == result and (hc.reason == "") == (result == tr.RESULT_ACCEPTED)
    if result == tr.RESULT_ACCEPTED and p1 != 2.0:
        assert hc.heading_rad == tr.decode_heading_rad(p2)
        assert hc.accel_mps2 == max(p3, 0.05)
    else:
        assert math.isnan(hc.heading_rad)


def test_heading_change_flies_the_in_process_command() -> None:
    cmd = 2.345
    hc = vw.decode_heading_change(1.0, tr.heading_deg_on_wire(cmd), 10.0)
    assert hc.heading_rad == vehicle.command_on_wire(cmd)


def test_source_packer_numbers_each_source_on_its_own() -> None:
    a, b = vw.SourcePacker(1, 158), vw.SourcePacker(2, 158)
    frames = [a.pack(tr.statustext_msg("x")), b.pack(tr.statustext_msg("y")),
              a.pack(tr.statustext_msg("z"))]  # fmt: skip
    rx = MAV.MAVLink(None)
    got = [rx.decode(bytearray(f)) for f in frames]
    assert [(m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) for m in got] == [
        (1, 158, 0), (2, 158, 0), (1, 158, 1)]  # fmt: skip
