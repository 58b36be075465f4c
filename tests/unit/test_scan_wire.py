"""A receiver's scan on the wire: encoding, decoding, the format without scan fields."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from gcs_helpers import Wire

from muav_core import world
from muav_core.config import Scenario
from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from muav_core.types import RadarMeasurement

RX = (1500.0, 50.0, 10.0, 0.0)  # receiver north, east, vn, ve at t_k


def _cluttered(paper: Scenario) -> Scenario:
    radar = dataclasses.replace(paper.radar, p_detect=0.8, clutter_per_epoch=3.0)
    return dataclasses.replace(paper, radar=radar)


def _scan_with(scenario: Scenario, n_min: int, n_max: int) -> tuple[float, list[RadarMeasurement]]:
    """The first epoch whose scan by receiver 1 has ``n_min`` to ``n_max`` detections."""
    truth = world.make_truth(scenario, 0)
    for k in range(200):
        s = world.scan(scenario, 0, truth, float(k), 1, *RX)
        if n_min <= len(s) <= n_max:
            return float(k), s
    raise AssertionError("no such scan in 200 epochs")


def _send(msgs: list[object], sysid: int = 1) -> list[rx.Event]:
    wire = Wire()
    return [rx.event_from_msg(wire.from_(sysid, m)) for m in msgs]


def _close(a: float, b: float) -> bool:
    """Equal, or one ulp apart (the delay/Doppler encoding, translate's docstring)."""
    return a == b or abs(a - b) <= math.ulp(max(abs(a), abs(b)))


def test_a_scan_of_several_detections_round_trips(paper: Scenario) -> None:
    sc = _cluttered(paper)
    _t, scan = _scan_with(sc, 3, 50)
    evs = _send(tr.radar_scan_to_msgs(scan, scan[0], sc.radar.carrier_hz, sc.base.origin))
    assert all(isinstance(e, rx.RadarEvent) for e in evs)
    radar = [e for e in evs if isinstance(e, rx.RadarEvent)]
    assert [(e.scan_size, e.scan_index) for e in radar] == [(len(scan), i)
                                                           for i in range(len(scan))]
    assert all(e.flags & tr.RADAR_FLAG_SCAN and not e.empty_scan for e in radar)
    for e, m in zip(radar, scan, strict=True):
        assert _close(e.meas.range_m, m.range_m)
        assert _close(e.meas.range_rate_mps, m.range_rate_mps)
        assert (e.meas.rx_north_m, e.meas.rx_east_m, e.meas.rx_vn_mps, e.meas.rx_ve_mps) == RX
        assert e.meas.receiver_id == 1 and e.time_usec == tr.t_to_usec(m.t_s)


def test_an_empty_scan_is_one_message_with_nan_delay_and_the_receiver(paper: Scenario) -> None:
    truth = world.make_truth(paper, 0)
    rec = world.synthesize(paper, 0, truth, 4.0, 2, *RX)
    msgs = tr.radar_scan_to_msgs([], rec, paper.radar.carrier_hz, paper.base.origin)
    assert len(msgs) == 1
    assert math.isnan(msgs[0].delay) and math.isnan(msgs[0].doppler)  # type: ignore[attr-defined]
    (ev,) = _send(msgs, sysid=2)
    assert isinstance(ev, rx.RadarEvent) and ev.empty_scan
    assert (ev.scan_size, ev.scan_index) == (0, 0) and ev.time_usec == 4_000_000
    assert math.isnan(ev.meas.range_m) and math.isnan(ev.meas.range_rate_mps)
    assert (ev.meas.rx_north_m, ev.meas.rx_east_m, ev.meas.rx_vn_mps, ev.meas.rx_ve_mps) == RX
    assert ev.meas.range_std_m == pytest.approx(rec.range_std_m, rel=1e-15)


def test_a_message_without_scan_fields_is_a_scan_of_one(paper: Scenario) -> None:
    truth = world.make_truth(paper, 0)
    m = world.synthesize(paper, 0, truth, 2.0, 1, *RX)
    old = tr.radar_to_msg(m, paper.radar.carrier_hz, paper.base.origin)
    new = tr.radar_to_msg(m, paper.radar.carrier_hz, paper.base.origin, scan_size=1)
    p = tr.mav.MAVLink(None, srcSystem=1, srcComponent=1)
    old_b, new_b = bytes(old.pack(p)), bytes(new.pack(p))
    # The payload without extensions is 111 bytes (8 + 11 doubles + 3 int32 + uint16 +
    # uint8), less its trailing zeros: no extension byte goes out, so the frame is the
    # one a sender that knows no scan fields sends (the CRC_EXTRA excludes extensions).
    assert old_b[1] <= 111 and new_b[1] == 112  # scan_size 1 sent, scan_index 0 trimmed
    (ev,) = _send([old])
    assert isinstance(ev, rx.RadarEvent) and not ev.flags & tr.RADAR_FLAG_SCAN
    assert (ev.scan_size, ev.scan_index, ev.empty_scan) == (1, 0, False)
    assert _close(ev.meas.range_m, m.range_m)
    # Zero bytes without the flag (any sender that predates it) still mean a scan of one.
    assert tr.radar_scan_position(old) == (1, 0)


@pytest.mark.parametrize(
    ("size", "index", "delay", "why"),
    [(2, 2, 1e-5, "scan_index 2"), (0, 1, math.nan, "scan_index 1"),
     (1, 0, math.nan, "non-finite"), (3, 0, math.inf, "non-finite")],
)
def test_malformed_scan_parts_are_malformed_events(
    paper: Scenario, size: int, index: int, delay: float, why: str
) -> None:
    truth = world.make_truth(paper, 0)
    m = world.synthesize(paper, 0, truth, 1.0, 1, *RX)
    msg = tr.radar_to_msg(m, paper.radar.carrier_hz, paper.base.origin, scan_size=1)
    msg.scan_size, msg.scan_index, msg.delay = size, index, delay  # type: ignore[attr-defined]
    (ev,) = _send([msg])
    assert isinstance(ev, rx.MalformedEvent) and why in ev.reason


def test_the_encoder_refuses_what_the_wire_cannot_carry(paper: Scenario) -> None:
    truth = world.make_truth(paper, 0)
    m = world.synthesize(paper, 0, truth, 1.0, 1, *RX)
    with pytest.raises(ValueError, match="exceeds"):
        tr.radar_scan_to_msgs([m] * (tr.SCAN_SIZE_MAX + 1), m, 1e9, paper.base.origin)
    with pytest.raises(ValueError, match="scan_index"):
        tr.radar_to_msg(m, 1e9, paper.base.origin, scan_size=2, scan_index=2)


def test_perfect_detection_is_one_message_of_a_scan_of_one(paper: Scenario) -> None:
    truth = world.make_truth(paper, 0)
    scan = world.scan(paper, 0, truth, 3.0, 1, *RX)
    msgs = tr.radar_scan_to_msgs(scan, scan[0], paper.radar.carrier_hz, paper.base.origin)
    (ev,) = _send(msgs)
    assert isinstance(ev, rx.RadarEvent) and (ev.scan_size, ev.scan_index) == (1, 0)
    np.testing.assert_array_equal(
        [ev.meas.rx_north_m, ev.meas.rx_east_m], [scan[0].rx_north_m, scan[0].rx_east_m])
