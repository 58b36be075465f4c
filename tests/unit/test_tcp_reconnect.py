"""tcp: waits for its peer and reconnects; tcpin: accepts clients. Real sockets on 127.0.0.1."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

import pytest

from muav_core.mavlink import events as rx
from muav_core.mavlink import framing, links, stream_link, transport
from muav_core.mavlink import translate as tr

MAV = tr.mav


def _frame(msg: object, sysid: int = 1) -> bytes:
    return bytes(msg.pack(MAV.MAVLink(None, sysid, 1)))  # type: ignore[attr-defined]


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listen(port: int) -> socket.socket:
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", port))
    srv.listen(4)
    return srv


def _poll(link: transport.Link, until: Callable[[], bool], timeout_s: float = 5.0) -> list[object]:
    """Drive ``link`` as a command's loop does until ``until()``; returns what it read."""
    got: list[object] = []
    deadline = time.monotonic() + timeout_s
    while not until() and time.monotonic() < deadline:
        transport.wait_readable([link], 0.1)
        got += link.recv()
    return got


def _texts(msgs: list[object]) -> list[str]:
    return [rx.event_from_msg(m).text for m in msgs if m.get_type() == "STATUSTEXT"]  # type: ignore[attr-defined]


def test_tcp_waits_for_a_peer_that_is_not_listening_yet_then_connects() -> None:
    port = _free_tcp_port()
    url = f"tcp:127.0.0.1:{port}"
    events: list[str] = []
    link = links.open_link(url)  # nothing listens: must not raise
    link.on_event = events.append
    srv: socket.socket | None = None
    try:
        t0 = time.monotonic()
        loops = 0
        while time.monotonic() - t0 < 2.5:  # several refused retries at 0.5, 1, 2 s
            transport.wait_readable([link], 0.5)
            loops += 1
            assert link.recv() == []
        # The wait is not a busy loop: bounded by the caller's timeout and the retries.
        assert loops <= 12, loops
        link.send(tr.gcs_heartbeat_msg())
        assert link.stats.tx_dropped == 1 and link.stats.tx_packets == 0
        assert events == [f"{url}: waiting for the peer (connection refused); retrying"]
        srv = _listen(port)
        _poll(link, lambda: bool(link.stats.connects))
        assert events[1:] == [f"{url}: connected"]
        conn, _ = srv.accept()
        conn.sendall(_frame(tr.statustext_msg("hello")))
        assert _texts(_poll(link, lambda: link.stats.rx_packets >= 1)) == ["hello"]
        link.send(tr.gcs_heartbeat_msg())
        conn.settimeout(2.0)
        assert conn.recv(4096)[:1] == b"\xfd"
        conn.close()
    finally:
        link.close()
        if srv is not None:
            srv.close()


def test_tcp_reconnects_across_a_peer_restart_and_drops_the_partial_frame() -> None:
    port = _free_tcp_port()
    url = f"tcp:127.0.0.1:{port}"
    srv = _listen(port)
    events: list[str] = []
    link = links.open_link(url)
    link.on_event = events.append
    try:
        _poll(link, lambda: link.stats.connects == 1)
        conn, _ = srv.accept()
        whole = _frame(tr.statustext_msg("before"))
        cut = _frame(tr.statustext_msg("cut short"))
        conn.sendall(whole + cut[:9])  # the peer dies mid-frame
        _poll(link, lambda: link.stats.rx_packets >= 1, 2.0)
        conn.close()
        srv.close()  # the peer is down: refusals while it restarts
        _poll(link, lambda: link.stats.disconnects == 1)
        assert events == [f"{url}: connected", f"{url}: peer closed the connection; reconnecting"]
        assert link.stats.truncated == 1
        assert isinstance(link, stream_link.StreamLink) and not link.connected
        assert link.recv() == []
        time.sleep(1.0)
        link.recv()
        srv = _listen(port)  # restarted
        _poll(link, lambda: link.stats.connects == 2)
        conn, _ = srv.accept()
        # The rest of the cut frame must not glue onto the new connection's bytes.
        conn.sendall(cut[9:] + _frame(tr.statustext_msg("after")))
        got = _poll(link, lambda: link.stats.rx_packets >= 2, 3.0)
        assert _texts(got) == ["after"]
        assert link.stats.bad_crc == 0
        assert events[2:] == [f"{url}: connected"]  # the refusals in between said nothing more
        conn.close()
    finally:
        link.close()
        srv.close()


def test_tcp_fileno_is_stable_across_reconnects_and_select_sees_data() -> None:
    port = _free_tcp_port()
    srv = _listen(port)
    link = links.open_link(f"tcp:127.0.0.1:{port}")
    link.on_event = None
    fd = link.fileno()
    try:
        for round_ in range(2):
            _poll(link, lambda r=round_: link.stats.connects == r + 1)  # type: ignore[misc]
            conn, _ = srv.accept()
            conn.sendall(_frame(tr.statustext_msg(f"r{round_}")))
            ready = transport.wait_readable([link], 2.0)
            assert ready == [link] and link.fileno() == fd
            assert _texts(link.recv()) == [f"r{round_}"]
            conn.close()
            _poll(link, lambda r=round_: link.stats.disconnects == r + 1)  # type: ignore[misc]
    finally:
        link.close()
        srv.close()


def test_bad_tcp_urls_still_fail_at_once() -> None:
    for url in ("tcp:127.0.0.1", "tcp:127.0.0.1:x", "tcp::5760", "tcpin:127.0.0.1:99999"):
        with pytest.raises(framing.LinkError):
            links.open_link(url)


def test_default_event_hook_prints_one_line_to_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_tcp_port()
    link = links.open_link(f"tcp:127.0.0.1:{port}")
    try:
        _poll(link, lambda: bool(link.events), 2.0)
    finally:
        link.close()
    err = capsys.readouterr().err
    assert err == f"tcp:127.0.0.1:{port}: waiting for the peer (connection refused); retrying\n"


def test_tcpin_serves_several_clients_and_routes_by_sysid() -> None:
    events: list[str] = []
    link = links.open_link("tcpin:127.0.0.1:0", 255, 190)
    link.on_event = events.append
    port = link.local_address[1]  # type: ignore[index]
    a = socket.create_connection(("127.0.0.1", port))
    b = socket.create_connection(("127.0.0.1", port))
    try:
        _poll(link, lambda: link.stats.connects == 2)
        assert len(events) == 2 and all(e.endswith(" connected") for e in events)
        fa, fb = _frame(tr.statustext_msg("from 1"), 1), _frame(tr.statustext_msg("from 2"), 2)
        # Interleaved halves: each client is its own stream with its own parser.
        a.sendall(fa[:10])
        b.sendall(fb[:7])
        _poll(link, lambda: False, 0.2)
        a.sendall(fa[10:])
        b.sendall(fb[7:])
        got = _poll(link, lambda: link.stats.rx_packets >= 2)
        assert sorted(_texts(got)) == ["from 1", "from 2"]
        assert link.stats.bad_crc == 0 and link.stats.junk_bytes == 0
        link.send(tr.heading_command_long(2, 1.5, 10.0))  # targeted: only where sysid 2 spoke
        link.send(tr.gcs_heartbeat_msg())  # broadcast: every client
        for s in (a, b):
            s.settimeout(2.0)
        time.sleep(0.2)
        rx_a, rx_b = a.recv(4096), b.recv(4096)
        pa = framing.FrameParser(framing.LinkStats())
        pb = framing.FrameParser(framing.LinkStats())
        assert [m.get_type() for m in pa.feed(rx_a, False)] == ["HEARTBEAT"]
        assert sorted(m.get_type() for m in pb.feed(rx_b, False)) == ["COMMAND_LONG", "HEARTBEAT"]
        a.close()
        _poll(link, lambda: link.stats.disconnects == 1)
        assert "disconnected (peer closed the connection)" in events[-1]
        link.send(tr.gcs_heartbeat_msg())
        assert link.stats.tx_dropped == 0  # b still there
    finally:
        a.close()
        b.close()
        link.close()


def test_tcpin_opened_twice_in_one_process_is_shared_and_closes_with_the_last() -> None:
    port = _free_tcp_port()
    one = links.open_link(f"tcpin:127.0.0.1:{port}", 1, 1)
    two = links.open_link(f"tcpin:127.0.0.1:{port}", 2, 1)  # the fleet: one link per aircraft
    for lk in (one, two):
        lk.on_event = None
    c = socket.create_connection(("127.0.0.1", port))
    try:
        c.sendall(_frame(tr.gcs_heartbeat_msg(), 255))
        for lk in (one, two):
            assert [m.get_type() for m in _poll(lk, lambda lk=lk: lk.stats.rx_packets >= 1)] == [
                "HEARTBEAT"
            ]  # type: ignore[misc]
        assert one.fileno() != two.fileno()
        one.close()
        two.send(tr.heartbeat_msg(15, True))
        c.settimeout(2.0)
        assert c.recv(4096)[:1] == b"\xfd"
        two.close()
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
    finally:
        c.close()
        one.close()
        two.close()
