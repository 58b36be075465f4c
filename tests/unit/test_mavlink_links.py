"""links: URL factory, routing, robust parsing, tlogs. UDP/TCP on 127.0.0.1 only."""

from __future__ import annotations

import itertools
import socket
import struct
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil

from muav_core.mavlink import events as rx
from muav_core.mavlink import framing, links, local_links, transport
from muav_core.mavlink import translate as tr
from tests.fleet_helpers import drain

MAV = tr.mav
_names = itertools.count()


def _bus() -> str:
    return f"mem:test-links-{next(_names)}"


def _frame(msg, sysid: int = 1) -> bytes:
    return bytes(msg.pack(MAV.MAVLink(None, sysid, 1)))


def test_bad_urls() -> None:
    for url in ("nothing", "udpin:127.0.0.1", "udpin:127.0.0.1:x", "foo:1:2", "mem:",
                "tlog:/nonexistent/x.tlog", "tcp:127.0.0.1", "tcpin:127.0.0.1:x",
                "serial:/dev/null", "serial:/nonexistent:57600", "serial:/dev/null:57600"):
        with pytest.raises(framing.LinkError):
            links.open_link(url)


def test_mem_bus_round_trip_and_select() -> None:
    url = _bus()
    with links.open_link(url, 255, 190) as gcs, links.open_link(url, 1, 1) as ac:
        ac.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
        assert transport.wait_readable([gcs], 1.0) == [gcs]
        (m,) = gcs.recv()
        assert m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
        assert gcs.peers == {1: url[4:]}
        gcs.send(tr.gcs_heartbeat_msg())
        assert drain(ac, 1)[0].get_srcSystem() == 255
        assert ac.stats.tx_packets == 1 and gcs.stats.rx_packets == 1


def test_udpin_routes_replies_by_sysid() -> None:
    with links.open_link("udpin:127.0.0.1:0", 255, 190) as gcs:
        port = gcs.local_address[1]
        a1 = links.open_link(f"udpout:127.0.0.1:{port}", 1, 1)
        a2 = links.open_link(f"udpout:127.0.0.1:{port}", 2, 1)
        try:
            a1.send(tr.heartbeat_msg(15, True))
            a2.send(tr.heartbeat_msg(15, True))
            got = drain(gcs, 2)
            assert sorted(m.get_srcSystem() for m in got) == [1, 2]
            assert gcs.peers[1] != gcs.peers[2]
            gcs.send(tr.heading_command_long(2, 1.0, 10.0))  # target_system 2 only
            gcs.send(tr.gcs_heartbeat_msg())  # no target: to everyone
            r2 = drain(a2, 2)
            assert [m.get_type() for m in r2] == ["COMMAND_LONG", "HEARTBEAT"]
            r1 = drain(a1, 1)
            time.sleep(0.05)
            r1 += a1.recv()
            assert [m.get_type() for m in r1] == ["HEARTBEAT"]
        finally:
            a1.close()
            a2.close()


def test_udp_recv_says_whether_it_read_everything(monkeypatch: pytest.MonkeyPatch) -> None:
    """A read that stops at its batch limit leaves ``drained`` False until one reads up."""
    monkeypatch.setattr(transport, "RECV_BATCH", 4)  # as UdpLink reads it
    with links.open_link("udpin:127.0.0.1:0", 255, 190) as gcs:
        a1 = links.open_link(f"udpout:127.0.0.1:{gcs.local_address[1]}", 1, 1)
        try:
            for _ in range(6):
                a1.send(tr.heartbeat_msg(15, True))
            transport.wait_readable([gcs], 2.0)
            time.sleep(0.05)  # loopback: all six are queued on the socket by now
            assert len(gcs.recv()) == 4
            assert not gcs.drained
            assert len(gcs.recv()) == 2
            assert gcs.drained
        finally:
            a1.close()


def test_udpin_without_peers_counts_drop() -> None:
    with links.open_link("udpin:127.0.0.1:0") as gcs:
        gcs.send(tr.gcs_heartbeat_msg())
        assert gcs.stats.tx_dropped == 1


def test_parser_counts_each_kind_of_bad_input() -> None:
    stats = framing.LinkStats()
    p = framing.FrameParser(stats)
    good = _frame(tr.heartbeat_msg(15, True))
    assert len(p.feed(good, datagram=True)) == 1
    # junk, then a good frame in one datagram
    assert len(p.feed(b"\x00\x11junk" + good, datagram=True)) == 1
    assert stats.junk_bytes == 6
    # bad CRC, then a good frame behind it: the good one survives the resync
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    assert len(p.feed(bytes(bad) + good, datagram=True)) == 1
    assert stats.bad_crc == 1
    # truncated
    assert p.feed(good[:-4], datagram=True) == []
    assert stats.truncated == 1
    # unknown id 60999 (valid framing, unknown to our dialect)
    unk = bytearray(good)
    unk[7:10] = (60999).to_bytes(3, "little")
    assert p.feed(bytes(unk), datagram=True) == []
    assert stats.unknown_id == 1
    # oversized: a HEARTBEAT payload with 5 extra bytes and a correct CRC
    payload = bytes(good[10:-2]) + b"\x01\x02\x03\x04\x05"
    hdr = bytes([0xFD, len(payload)]) + bytes(good[2:10])
    from pymavlink.generator.mavcrc import x25crc

    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([MAV.MAVLink_heartbeat_message.crc_extra]))
    assert p.feed(hdr + payload + struct.pack("<H", crc.crc), datagram=True) == []
    assert stats.oversized == 1
    assert stats.rx_packets == 3
    assert stats.rejected == 4


def test_stream_frames_may_span_reads() -> None:
    p = framing.FrameParser(framing.LinkStats())
    data = b"".join(_frame(tr.statustext_msg(f"m{i}")) for i in range(5))
    out = []
    for i in range(0, len(data), 7):
        out += p.feed(data[i : i + 7], datagram=False)
    assert [rx.event_from_msg(m).text for m in out] == [f"m{i}" for i in range(5)]


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600), st.booleans())
def test_parser_never_raises(data: bytes, datagram: bool) -> None:
    stats = framing.LinkStats()
    p = framing.FrameParser(stats)
    good = _frame(tr.heartbeat_msg(12, False))
    out = p.feed(data + good, datagram=datagram)
    if datagram:
        # Whatever precedes it, a whole good frame at the end of a datagram is found,
        # unless the junk ends in a start marker whose claimed frame covers it.
        assert len(out) >= 1 or stats.truncated + stats.rejected >= 1
    assert all(m.get_type() != "BAD_DATA" for m in out)


def test_tcp_client_against_local_server() -> None:
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    received: list[bytes] = []

    def serve() -> None:
        conn, _ = srv.accept()
        with conn:
            data = b"".join(_frame(tr.statustext_msg(f"t{i}")) for i in range(3))
            for i in range(0, len(data), 5):  # split frames on purpose
                conn.sendall(data[i : i + 5])
            conn.settimeout(2.0)
            received.append(conn.recv(4096))

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        with links.open_link(f"tcp:127.0.0.1:{port}", 255, 190) as link:
            got = drain(link, 3)
            assert [rx.event_from_msg(m).text for m in got] == ["t0", "t1", "t2"]
            link.send(tr.gcs_heartbeat_msg())
            th.join(3.0)
        assert received and received[0][0] == 0xFD
    finally:
        srv.close()


def test_tlog_writer_reader_and_pymavlink(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    url = _bus()
    t_us = [1_000_000]
    with framing.TlogWriter(path, flush_interval_s=0.0) as log, \
            links.open_link(url, 255, 190) as gcs, links.open_link(url, 1, 1) as ac:
        gcs.log_to(log, lambda: t_us[0])
        ac.send(tr.heartbeat_msg(15, True))
        t_us[0] = 2_000_003  # direction bits are overwritten
        assert len(drain(gcs, 1)) == 1
        t_us[0] = 3_000_000
        gcs.send(tr.gcs_heartbeat_msg())
        assert path.stat().st_size > 0  # flushed while open
    recs = list(local_links.read_tlog(path))
    assert [(t, s, m.get_srcSystem()) for t, s, m in recs] == [
        (2_000_000, False, 1),
        (3_000_000, True, 255),
    ]
    raw = path.read_bytes()
    assert struct.unpack(">Q", raw[:8])[0] & 3 == 0
    # Same file through the tlog: URL and through pymavlink.
    with links.open_link(f"tlog:{path}") as rd:
        first = rd.recv()
        assert first[0]._timestamp == 2.0
        with pytest.raises(framing.LinkError):
            rd.send(tr.gcs_heartbeat_msg())
    try:
        conn = mavutil.mavlink_connection(str(path), dialect="muav")
        types = []
        while (m := conn.recv_msg()) is not None:
            types.append((m.get_type(), m.get_srcSystem()))
        conn.close()
    finally:
        mavutil.set_dialect("ardupilotmega")
    assert types == [("HEARTBEAT", 1), ("HEARTBEAT", 255)]


def test_cork_holds_a_burst_in_few_datagrams_in_order() -> None:
    url = _bus()
    with links.open_link(url, 255, 190) as gcs, links.open_link(url, 1, 1) as ac:
        ac.cork()
        for k in range(60):  # 40 bytes each: more than one datagram's worth
            ac.send(MAV.MAVLink_attitude_message(k, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5))
        per = framing.MAX_DATAGRAM_BYTES // 40
        assert ac.stats.tx_datagrams == 60 // per  # only full datagrams left while corked
        early = drain(gcs, per)
        assert gcs.recv() == []  # the rest is held
        ac.uncork()
        ac.uncork()  # idempotent
        got = early + drain(gcs, 60 - per)
        assert [m.time_boot_ms for m in got] == list(range(60))
        assert [m.get_seq() for m in got] == list(range(60))
        assert ac.stats.tx_packets == 60
        assert ac.stats.tx_datagrams == -(-60 // per)
        ac.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))  # uncorked: at once
        assert drain(gcs, 1)[0].get_type() == "HEARTBEAT"


def test_link_budget_counts_wire_bytes_per_aircraft_second(tmp_path: Path) -> None:
    from muav_core.mavlink import budget

    path = tmp_path / "b.tlog"
    hb = [_frame(tr.heartbeat_msg(15, True), s) for s in (1, 2)]
    cmd = bytes(tr.heading_command_long(1, 1.0, 10.0).pack(MAV.MAVLink(None, 255, 190)))
    with framing.TlogWriter(path) as log:
        for k in range(11):  # 10 s: one HEARTBEAT a second from each aircraft
            for f in hb:
                log.write(k * 1_000_000, f, sent=False)
            log.write(k * 1_000_000 + 10, cmd, sent=True)
            log.write(k * 1_000_000 + 20, cmd, sent=True)  # the same frame again: counted once
    b = budget.measure(path)
    assert b.span_s == pytest.approx(10.0, abs=1e-4) and b.aircraft == [1, 2]
    assert b.down["HEARTBEAT"] == (22, 22 * len(hb[0]))
    assert b.up["COMMAND_LONG"] == (11, 11 * len(cmd))
    down, up = b.per_aircraft_bytes_per_s()
    assert down == pytest.approx(11 * len(hb[0]) / 10.0, rel=1e-6)
    assert up == pytest.approx(11 * len(cmd) / 10.0 / 2, rel=1e-6)
    text = budget.report(b, 57600, [2, 4])
    assert "of 5760 B/s at 57600 baud" in text and "4 aircraft" in text
