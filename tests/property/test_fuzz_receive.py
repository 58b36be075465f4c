"""Fuzz every receive path with hostile input: nothing escapes, every bad input is counted.

Bounded for CI: each property runs at most 200 examples without a deadline.
Targets: the link parser (plain and signing), the ground station's fast ``udpin``
path, :meth:`GroundStation.receive`, :meth:`Aircraft.handle`, and the radar
payload's position input.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ground_station.loop import GroundStation, RunOptions
from muav_core import config, world
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink.events import PositionEvent
from muav_core.mavlink.framing import FrameParser, LinkStats
from muav_core.mavlink.selective_udp import SelectiveUdpLink
from muav_core.mavlink.signing import Verifier
from muav_core.types import RadarMeasurement
from sim_vehicles.aircraft import Aircraft

MAV = tr.mav
PAPER = config.paper_scenario()
KEY = hashlib.sha256(b"fuzz").digest()
FUZZ = settings(max_examples=200, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

doubles = st.floats(allow_nan=True, allow_infinity=True, width=64)
floats32 = st.floats(allow_nan=True, allow_infinity=True, width=32)
u8 = st.integers(0, 255)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
i32 = st.integers(-(2**31), 2**31 - 1)
u64 = st.integers(0, 2**64 - 1)


def _frame(msg: object, sysid: int = 1, compid: int = 1) -> bytes:
    return bytes(msg.pack(MAV.MAVLink(None, sysid, compid)))  # type: ignore[attr-defined]


def _good_frames() -> list[bytes]:
    return [
        _frame(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)),
        _frame(tm.system_time_msg(3.0, 0)),
        _frame(tr.heading_command_long(1, 1.0, 10.0), 255, 190),
    ]


def _rejections(s: LinkStats) -> int:
    return s.rejected + s.junk_bytes


@FUZZ
@given(data=st.binary(max_size=600), datagram=st.booleans(), signed=st.booleans())
def test_parser_random_bytes(data: bytes, datagram: bool, signed: bool) -> None:
    stats = LinkStats()
    p = FrameParser(stats)
    if signed:
        p.verifier = Verifier(KEY)
    out = p.feed(data, datagram)
    if signed:
        assert out == [] or all(m.get_type() == "RADIO_STATUS" for m in out)
    if data and not out and datagram:
        assert _rejections(stats) > 0  # nothing silently swallowed


@FUZZ
@given(which=st.integers(0, 2), cut=st.integers(1, 40), extra=st.binary(min_size=1, max_size=40),
       mode=st.sampled_from(["truncate", "grow", "flip", "oversize"]), pos=st.integers(0, 200))
def test_parser_mangled_valid_frames(which: int, cut: int, extra: bytes, mode: str,
                                     pos: int) -> None:
    good = _good_frames()[which]
    if mode == "truncate":
        bad = good[: max(1, len(good) - cut)]
    elif mode == "grow":
        bad = good + extra  # trailing junk after a good frame
    elif mode == "flip":
        b = bytearray(good)
        b[pos % len(b)] ^= 1 << (cut % 8)
        bad = bytes(b)
    else:  # declared payload longer than the message defines (CRC recomputed)
        body = bytearray(good[:-2])
        msgid = body[7] | (body[8] << 8) | (body[9] << 16)
        full = MAV.mavlink_map[msgid].unpacker.size  # MAVLink 2 trims trailing zeros
        payload = (bytes(body[10:]) + bytes(full))[:full] + extra
        payload = payload[:255]
        body[1] = len(payload)
        hdr = bytes(body[:10])
        crc = MAV.x25crc(hdr[1:] + payload)
        crc.accumulate(bytes([MAV.mavlink_map[msgid].crc_extra]))
        bad = hdr + payload + crc.crc.to_bytes(2, "little")
    stats = LinkStats()
    out = FrameParser(stats).feed(bad, True)
    if mode == "grow":
        assert len(out) >= 1
        return
    if out:
        # A flipped bit may land in a field, leaving a valid frame of other content,
        # only if it also fixed the CRC: impossible for a single flip. Oversized frames
        # are rejected; truncation of a frame's last byte cannot decode.
        raise AssertionError(f"mangled frame decoded: {mode} {out}")
    assert _rejections(stats) > 0


@FUZZ
@given(data=st.lists(st.binary(max_size=120), max_size=6), signed=st.booleans())
def test_fastlink_ingest_random_and_mixed(data: list[bytes], signed: bool) -> None:
    link = SelectiveUdpLink("127.0.0.1", 0)
    try:
        if signed:
            link.setup_signing(KEY)
        link.peers[1] = ("127.0.0.1", 9)  # a known system: the undecoded path is taken
        att = _frame(MAV.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0))
        for chunk in data:
            link._ingest(att + chunk + att, ("127.0.0.1", 9))
        got = link.recv()
        if signed:
            assert got == []  # unsigned ATTITUDE never passes, decoded or not
            assert link.stats.unsigned >= len(data)  # at least each datagram's first frame
        else:
            # Undecoded while the datagram frames cleanly, decoded by the full parser after junk.
            n_att = sum(getattr(m, "frames", 1) for m in got
                        if m.get_type() in ("RAW:ATTITUDE", "ATTITUDE"))  # fmt: skip
            # Junk may swallow the trailing frame (counted); the leading one always passes.
            assert n_att >= len(data)
            if n_att < 2 * len(data):
                assert link.stats.rejected + link.stats.junk_bytes > 0
    finally:
        link.close()


def _station() -> GroundStation:
    return GroundStation(PAPER, RunOptions(), truth=None)


radar_fields = st.fixed_dictionaries({
    "time_usec": st.one_of(u64, st.integers(0, 60_000_000)),
    "delay": doubles, "doppler": doubles, "carrier_freq": doubles,
    "delay_std": doubles, "doppler_std": doubles,
    "rx_north": doubles, "rx_east": doubles, "rx_down": doubles,
    "rx_vn": doubles, "rx_ve": doubles, "rx_vd": doubles,
    "lat": i32, "lon": i32, "alt": i32, "flags": u16, "target_id": u8,
})


def _radar_msg(f: dict) -> object:
    return MAV.MAVLink_muav_radar_measurement_message(**f)


def _good_radar(sysid: int, k: int, truth: world.Truth) -> RadarMeasurement:
    v = PAPER.vehicles[sysid - 1]
    return world.synthesize(PAPER, 0, truth, k * PAPER.dt_s, sysid, v.north_m, v.east_m,
                            v.speed_mps, 0.0)


@FUZZ
@given(msgs=st.lists(st.one_of(
    radar_fields.map(lambda f: ("radar", f)),
    st.tuples(st.just("hb"), u32, u8, u8),
    st.tuples(st.just("ack"), u16, u8),
    st.tuples(st.just("time"), u64, u32),
    st.tuples(st.just("gpi"), u32, i32, i32, i32, st.integers(-32768, 32767), u16),
), min_size=1, max_size=12), sysid=st.integers(1, 3))
def test_ground_station_receive_hostile_but_valid_frames(msgs: list, sysid: int) -> None:
    from gcs_helpers import Wire

    wire = Wire()
    gs = _station()
    host = 0.0
    bad_before = 0
    for item in msgs:
        kind = item[0]
        if kind == "radar":
            m = _radar_msg(item[1])
        elif kind == "hb":
            m = MAV.MAVLink_heartbeat_message(1, 3, item[2], item[1], item[3], 3)
        elif kind == "ack":
            m = MAV.MAVLink_command_ack_message(item[1], item[2], 0, 0, 255, 190)
        elif kind == "time":
            m = MAV.MAVLink_system_time_message(item[1], item[2])
        else:
            m = MAV.MAVLink_global_position_int_message(item[1], item[2], item[3], item[4],
                                                        0, item[5], 0, 0, item[6])
        host += 0.05
        gs.receive(wire.from_(sysid, m), None, host)
        gs.poll(host)
    rej = gs.rejected()
    def malformed(f: dict) -> bool:
        # An empty scan (the scan flag, scan_size 0) carries NaN delay and Doppler by design.
        empty = bool(f.get("flags", 0) & tr.RADAR_FLAG_SCAN) and f.get("scan_size", 0) == 0
        keys = ("carrier_freq", "delay_std", "doppler_std", "rx_north", "rx_east", "rx_vn",
                "rx_ve") + (() if empty else ("delay", "doppler"))
        return not all(math.isfinite(f[k]) for k in keys)

    n_bad = sum(1 for it in msgs if it[0] == "radar" and malformed(it[1]))
    assert rej["bad_wire"] >= n_bad > bad_before - 1
    # Whatever got through the gates, every hypothesis stays a finite estimate.
    assert gs.track.estimate is not None
    for h in gs.track.hypotheses():
        assert np.all(np.isfinite(h.estimate.x)) and np.all(np.isfinite(h.estimate.P))


@FUZZ
@given(kind=st.sampled_from(["long", "int", "mode", "step", "hb"]),
       p=st.lists(floats32, min_size=7, max_size=7), cmd=u16, tgt=u8, comp=u8,
       xy=st.tuples(i32, i32), usec=u64)
def test_aircraft_handle_hostile_commands(kind: str, p: list[float], cmd: int, tgt: int,
                                          comp: int, xy: tuple[int, int], usec: int) -> None:
    from fleet_helpers import heard

    ac = Aircraft(1, PAPER.vehicles[0], PAPER, lockstep=False)
    if kind == "long":
        m = MAV.MAVLink_command_long_message(tgt, comp, cmd, 0, *p)
    elif kind == "int":
        m = MAV.MAVLink_command_int_message(tgt, comp, 0, cmd, 0, 0, p[0], p[1], p[2], p[3],
                                            xy[0], xy[1], p[6])
    elif kind == "mode":
        m = MAV.MAVLink_set_mode_message(tgt, comp, int(usec & 0xFFFFFFFF))
    elif kind == "step":
        m = MAV.MAVLink_muav_step_message(usec, tgt, comp, cmd & 0xFF)
    else:
        m = MAV.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    before = dict(ac.counters)
    replies = ac.handle(heard(m), 0.5)
    for r in replies:  # every reply still packs (no NaN into an int field, ...)
        r.pack(MAV.MAVLink(None, 1, 1))
    st_ = ac.state_at(0.9)
    assert all(math.isfinite(v) for v in (st_.north_m, st_.east_m, st_.heading_rad))
    sent = p if kind == "long" else [p[0], p[1], p[2], p[3], p[6]]  # COMMAND_INT: x, y ints
    nonfinite = not all(math.isfinite(v) for v in sent)
    if kind in ("long", "int") and nonfinite and tgt in (0, 1) and comp in (0, 1):
        assert ac.counters["non_finite"] == before["non_finite"] + 1


@FUZZ
@given(samples=st.lists(st.tuples(st.integers(0, 4_000_000_000), i32, i32, i32,
                                  st.integers(-32768, 32767), st.integers(-32768, 32767)),
                        min_size=1, max_size=8))
def test_radar_payload_hostile_positions(samples: list) -> None:
    from sim_vehicles.payload import RadarPayload

    pl = RadarPayload(PAPER, 0, max_gap_s=2.0)
    for t_ms, lat, lon, alt, vx, vy in samples:
        m = MAV.MAVLink_global_position_int_message(t_ms, lat, lon, alt, 100_000, vx, vy, 0,
                                                    0)
        for meas, out in pl.on_position(_wire_gpi(m)):
            assert math.isfinite(meas.t_s)
            out.pack(MAV.MAVLink(None, 1, 1))


def _wire_gpi(m: object) -> PositionEvent:
    from fleet_helpers import heard

    ev = heard(m, 1, 1)
    assert isinstance(ev, PositionEvent)
    return ev
