"""The ground station's ``udpin``: frames held undecoded until the station reads them."""

from __future__ import annotations

import socket
import sys
import time
from collections.abc import Iterator

import pytest

from muav_core.mavlink import dialect
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink.selective_udp import HeldFrame, RawFrame, SelectiveUdpLink
from muav_core.mavlink.transport import wait_readable

MAV = dialect.load()
ORIGIN = (40.0, -105.0, 1600.0)
ADDR = ("127.0.0.1", 9)
KEY = bytes(range(32))


def _frame(msg: object, sysid: int = 1, compid: int = 1, key: bytes | None = None) -> bytes:
    mav = MAV.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = 0
        mav.signing.timestamp = int((time.time() - 1_420_070_400) * 1e5)  # MAVLink's epoch
        mav.signing.sign_outgoing = True
    return bytes(msg.pack(mav))  # type: ignore[attr-defined]


def _position(t_s: float) -> object:
    return tm.global_position_msg(t_s, 100.0, 200.0, -50.0, 10.0, 0.0, 0.0, ORIGIN)


@pytest.fixture
def link() -> Iterator[SelectiveUdpLink]:
    lk = SelectiveUdpLink("127.0.0.1", 0)
    lk.held = True
    lk.peers[1] = ADDR  # a known system
    try:
        yield lk
    finally:
        lk.close()


def test_a_known_system_s_frames_wait_undecoded_and_decode_on_release(
    link: SelectiveUdpLink,
) -> None:
    hb = tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)
    link._ingest(_frame(hb) + _frame(_position(12.5)), ("127.0.0.1", 7))
    got = link.recv()
    assert [type(m) for m in got] == [HeldFrame, HeldFrame]
    assert [m.get_msgId() for m in got] == [0, 33]
    assert link.peers[1] == ADDR  # routed only once decoded
    msgs = [link.release(h) for h in got]
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "GLOBAL_POSITION_INT"]
    assert msgs[1].time_boot_ms == 12500 and msgs[1].vx == 1000
    assert link.peers[1] == ("127.0.0.1", 7)
    assert link.stats.rx_packets == 2


def test_skipped_telemetry_still_travels_raw(link: SelectiveUdpLink) -> None:
    att = tr.mav.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    link._ingest(_frame(att) + _frame(att), ADDR)
    got = link.recv()
    assert len(got) == 1 and isinstance(got[0], RawFrame) and got[0].frames == 2


def test_an_unknown_system_is_decoded_on_arrival(link: SelectiveUdpLink) -> None:
    link._ingest(_frame(_position(1.0), sysid=7), ADDR)
    got = link.recv()
    assert [m.get_type() for m in got] == ["GLOBAL_POSITION_INT"]  # a parsed, CRC-checked one


def test_a_corrupt_held_frame_is_counted_and_dropped_on_release(link: SelectiveUdpLink) -> None:
    bad = bytearray(_frame(_position(1.0)))
    bad[-1] ^= 0xFF  # the CRC
    link._ingest(bytes(bad), ADDR)
    (h,) = link.recv()
    assert isinstance(h, HeldFrame)
    assert link.release(h) is None
    # Counted as the parser counts the same frame from a system not yet known.
    with SelectiveUdpLink("127.0.0.1", 0) as fresh:
        fresh._ingest(bytes(bad), ADDR)
        assert fresh.recv() == []
        assert link.stats == fresh.stats
    assert link.stats.rx_packets == 0


def test_signatures_are_checked_on_arrival_in_order(link: SelectiveUdpLink) -> None:
    link.setup_signing(KEY)
    signed = _frame(_position(1.0), key=KEY)
    link._ingest(_frame(_position(1.0)), ADDR)  # unsigned: refused at once
    link._ingest(signed, ADDR)
    link._ingest(signed, ADDR)  # the same frame again: a replay
    got = link.recv()
    assert len(got) == 1 and isinstance(got[0], HeldFrame)
    assert link.stats.unsigned == 1 and link.stats.replay == 1
    assert link.release(got[0]).get_type() == "GLOBAL_POSITION_INT"


def test_without_held_every_frame_is_decoded(link: SelectiveUdpLink) -> None:
    link.held = False
    link._ingest(_frame(_position(1.0)), ADDR)
    assert [m.get_type() for m in link.recv()] == ["GLOBAL_POSITION_INT"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_TIMESTAMPNS is Linux's")
def test_arrivals_are_stamped_by_the_kernel_when_asked(link: SelectiveUdpLink) -> None:
    assert link.stamp_arrivals()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        before = time.time()
        tx.sendto(_frame(_position(1.0)), link.local_address)
        wait_readable([link], 2.0)
        (h,) = link.recv()
    assert isinstance(h, HeldFrame) and h.rx_unix_s is not None
    assert before - 0.01 <= h.rx_unix_s <= time.time() + 0.01
