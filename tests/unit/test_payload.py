"""Radar payload (sim_vehicles/payload.py): boot-clock epochs, interpolation, wire identity."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest

from ground_station.loop import GroundStation, RunOptions
from muav_core import world
from muav_core.config import paper_scenario
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink.links import open_link
from sim_vehicles.payload import PAYLOAD_COMPID, RadarPayload, Sample, Sender, interpolate
from tests.fleet_helpers import heard

SC = paper_scenario()
O = SC.base.origin


def _gpi(t_s: float, n: float, e: float, vn: float, ve: float, h: float = 100.0) -> Any:
    return heard(tm.global_position_msg(t_s, n, e, -h, vn, ve, 0.0, O), 1, 1)


def test_hermite_is_exact_for_a_cubic_path() -> None:
    def p(t: float) -> float:
        return 2.0 + 3.0 * t - 0.5 * t**2 + 0.1 * t**3

    def v(t: float) -> float:
        return 3.0 - t + 0.3 * t**2

    a = Sample(1.0, p(1.0), 0.0, 0.0, v(1.0), 0.0, 0.0)
    b = Sample(1.6, p(1.6), 0.0, 0.0, v(1.6), 0.0, 0.0)
    mid = interpolate(a, b, 1.25)
    assert mid.n_m == pytest.approx(p(1.25), abs=1e-12)
    assert mid.vn_mps == pytest.approx(v(1.0) + (v(1.6) - v(1.0)) * 0.25 / 0.6)
    assert interpolate(a, b, 1.6) is b


def test_epochs_on_the_boot_clock_from_bracketing_samples() -> None:
    pl = RadarPayload(SC, seed=3)
    assert pl.on_position(heard(tm.no_fix_global_position_msg(0.2), 1, 1)) == []
    assert pl.on_position(_gpi(0.4, 100.0, 0.0, 10.0, 0.0)) == []  # no epoch in (-, 0.4]
    out = pl.on_position(_gpi(1.4, 110.0, 0.0, 10.0, 0.0))  # brackets t_1 = 1.0
    assert len(out) == 1
    meas, msg = out[0]
    assert meas.t_s == 1.0 and meas.receiver_id == 1
    assert meas.rx_north_m == pytest.approx(106.0, abs=0.02)  # straight at 10 m/s
    truth = world.make_truth(SC, 3, extra_steps=SC.steps)
    ref = world.synthesize(SC, 3, truth, 1.0, 1, meas.rx_north_m, meas.rx_east_m,
                           meas.rx_vn_mps, meas.rx_ve_mps)  # fmt: skip
    assert meas == ref
    assert msg.time_usec == 1_000_000 and not msg.flags & tr.RADAR_FLAG_LOCKSTEP
    # A sample exactly on t_2 is used as it is; a 3 s hole (> max gap 2 dt) skips t_3..t_5.
    ((m2, _),) = pl.on_position(_gpi(2.0, 116.0, 0.0, 10.0, 0.0))
    assert m2.t_s == 2.0 and m2.rx_north_m == pytest.approx(116.0, abs=0.02)
    assert pl.on_position(_gpi(5.0, 146.0, 0.0, 10.0, 0.0)) == []
    tk = pl.tracks[1]
    assert tk.gaps == 3 and tk.emitted == 2
    assert pl.on_position(_gpi(5.5, 151.0, 0.0, 10.0, 0.0)) == []
    assert [m.t_s for m, _ in pl.on_position(_gpi(6.2, 158.0, 0.0, 10.0, 0.0))] == [6.0]
    # Reboot: the boot clock goes back and the next sample confirms it; the track starts over.
    assert pl.on_position(_gpi(0.5, 0.0, 0.0, 10.0, 0.0)) == []
    assert tk.reboots == 0  # one sample is not a reboot (it could be forged)
    assert pl.on_position(_gpi(0.9, 4.0, 0.0, 10.0, 0.0)) == []
    assert tk.reboots == 1 and tk.rejected == {}
    assert [m.t_s for m, _ in pl.on_position(_gpi(1.3, 8.0, 0.0, 10.0, 0.0))] == [1.0]


def test_payload_radar_is_the_aircraft_s_and_never_takes_its_route() -> None:
    gcs = open_link("udpin:127.0.0.1:0", source_system=255, source_component=190)
    url = f"udpout:127.0.0.1:{gcs.local_address[1]}"
    autopilot = open_link(url, source_system=1, source_component=1)
    payload_out = open_link(url, source_system=254, source_component=PAYLOAD_COMPID)
    try:
        autopilot.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
        pl = RadarPayload(SC, seed=0)
        sender = Sender(payload_out)
        sender.send(1, tr.payload_heartbeat_msg())
        # The first sample is held until the next one confirms the boot clock.
        assert pl.on_position(_gpi(0.0, 1500.0, 50.0, 10.0, 0.0)) == []
        for x_m, t_s in ((1501.0, 0.1), (1511.0, 1.1), (1521.0, 2.1)):  # epochs 0, 1, 2
            for _meas, msg in pl.on_position(_gpi(t_s, x_m, 50.0, 10.0, 0.0)):
                sender.send(1, msg)
        got: list[Any] = []
        for _ in range(100):
            got += gcs.recv()
            if len(got) >= 5:
                break
            time.sleep(0.01)
        assert [(m.get_type(), m.get_srcSystem(), m.get_srcComponent()) for m in got] == [
            ("HEARTBEAT", 1, 1), ("HEARTBEAT", 1, PAYLOAD_COMPID),
            *[("MUAV_RADAR_MEASUREMENT", 1, PAYLOAD_COMPID)] * 3]  # fmt: skip
        assert gcs.peers[1] == autopilot.local_address  # commands still go to the autopilot
        st = GroundStation(SC, RunOptions(expect_scenario_team=False))
        for i, m in enumerate(got):
            st.receive(m, None, float(i))  # host seconds: the radar's clock runs at 1x
        ac = st.team.aircraft[1]
        assert ac.custom_mode == tr.PlaneMode.GUIDED  # the payload's HEARTBEAT is not a mode
        assert st.counters.radar == 3 and st.counters.bad_radar == 0
        # Planned on it (the first time an aircraft reports is believed once a second confirms it).
        assert st.counters.steps >= 1 and math.isfinite(st.records[-1].x[0])
    finally:
        for lk in (gcs, autopilot, payload_out):
            lk.close()


def test_the_payload_sends_each_epoch_as_its_scan() -> None:
    import dataclasses

    radar = dataclasses.replace(SC.radar, p_detect=0.6, clutter_per_epoch=1.5)
    sc = dataclasses.replace(SC, radar=radar)
    pl = RadarPayload(sc, seed=5)
    truth = world.make_truth(sc, 5, extra_steps=sc.steps)
    by_epoch: dict[int, list[Any]] = {}
    for k in range(40):
        for meas, msg in pl.on_position(_gpi(float(k), 1000.0 + 10.0 * k, 0.0, 10.0, 0.0)):
            by_epoch.setdefault(msg.time_usec, []).append((meas, msg))
    assert sorted(by_epoch) == [k * 1_000_000 for k in range(len(by_epoch))]
    assert len(by_epoch) >= 38
    sizes = []
    for usec, out in by_epoch.items():
        msgs = [msg for _m, msg in out]
        assert all(msg.flags & tr.RADAR_FLAG_SCAN for msg in msgs)
        rec = out[0][0]
        want = world.scan(sc, 5, truth, usec / 1e6, 1, rec.rx_north_m, rec.rx_east_m,
                          rec.rx_vn_mps, rec.rx_ve_mps)  # fmt: skip
        if not want:  # an empty scan: one message, NaN delay, the receiver's state
            (msg,) = msgs
            assert msg.scan_size == 0 and math.isnan(msg.delay)
            assert math.isnan(rec.range_m)
            assert rec.rx_north_m == pytest.approx(1000.0 + 10.0 * usec / 1e6, abs=0.02)
        else:
            assert [(msg.scan_size, msg.scan_index) for msg in msgs] == [
                (len(want), i) for i in range(len(want))]
            assert [m for m, _msg in out] == want
        sizes.append(len(want))
    assert 0 in sizes and max(sizes) >= 3  # empty scans and cluttered ones both drawn
    assert pl.tracks[1].emitted == len(by_epoch)  # scans, whatever their size
