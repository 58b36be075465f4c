"""serial: links over pseudo-terminals, and a tracked run over an emulated 57600-baud radio.

A pseudo-terminal moves bytes as fast as they are written, so the radio's
throughput (57600 baud 8N1: 5760 bytes/s) is enforced by
:class:`sim_vehicles.radiolink.RadioLink`, which relays between two pty pairs
at that byte rate with a 2 KiB buffer per direction and drops what overflows.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from muav_core import simulate
from muav_core.config import from_toml
from muav_core.mavlink import events as rx
from muav_core.mavlink import framing, links, transport
from muav_core.mavlink import translate as tr
from muav_core.report import write_run
from sim_vehicles.radiolink import RadioLink

REPO = Path(__file__).resolve().parents[2]
MAV = tr.mav


def _frame(msg: object, sysid: int = 1) -> bytes:
    return bytes(msg.pack(MAV.MAVLink(None, sysid, 1)))  # type: ignore[attr-defined]


def _poll(
    lks: list[transport.Link], until: Callable[[], bool], timeout_s: float = 3.0
) -> list[object]:
    got: list[object] = []
    deadline = time.monotonic() + timeout_s
    while not until() and time.monotonic() < deadline:
        for lk in transport.wait_readable(lks, 0.1):
            got += lk.recv()
    return got


def _read_all(fd: int, want: int, timeout_s: float = 2.0) -> bytes:
    out = b""
    deadline = time.monotonic() + timeout_s
    while len(out) < want and time.monotonic() < deadline:
        try:
            out += os.read(fd, 4096)
        except BlockingIOError:
            time.sleep(0.01)
    return out


def test_serial_is_raw_8n1_both_ways_over_a_pty() -> None:
    master, slave = os.openpty()
    os.set_blocking(master, False)
    dev = os.ttyname(slave)
    link = links.open_link(f"serial:{dev}:57600", 255, 190)
    try:
        # Bytes a cooked terminal would eat or translate: CR, LF, XON, XOFF, ^C, ^D, ^Z.
        text = "a\r\nb\x11\x13\x03\x04\x1a"
        os.write(master, _frame(tr.statustext_msg(text)))
        got = _poll([link], lambda: link.stats.rx_packets >= 1)
        assert [rx.event_from_msg(m).text for m in got] == [text]  # type: ignore[arg-type]
        sent = tr.statustext_msg(text)
        link.send(sent)
        raw = _read_all(master, 20)
        p = framing.FrameParser(framing.LinkStats())
        back = p.feed(raw, False)
        assert [rx.event_from_msg(m).text for m in back] == [text]  # no echo, no translation
        assert link.stats.junk_bytes == 0 and link.stats.rejected == 0
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_bad_serial_device_fails_in_one_clear_line(tmp_path: Path) -> None:
    for url, words in (
        ("serial:/nonexistent/ttyUSB9:57600", "no such file or directory"),
        ("serial:/dev/null:57600", "not a serial device"),
        ("serial:/dev/null:12345", "unsupported baud rate"),
        ("serial:/dev/ttyUSB0", "expected serial:DEVICE:BAUD"),
    ):
        with pytest.raises(framing.LinkError, match=words):
            links.open_link(url)
    r = subprocess.run(
        [sys.executable, "-m", "muav.cli", "gcs", "--vehicle",
         "serial:/nonexistent/ttyUSB9:57600", "--out", str(tmp_path / "o"), "--quiet"],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "muav gcs: error: argument --vehicle: serial:/nonexistent/ttyUSB9:57600: cannot open "
        "/nonexistent/ttyUSB9: no such file or directory"
    ]


def test_serial_device_unplugged_then_replugged_is_reopened(tmp_path: Path) -> None:
    """Like a USB radio behind a /dev/serial/by-id symlink: gone, then back as another tty."""
    by_id = tmp_path / "usb-radio"
    m1, s1 = os.openpty()
    os.symlink(os.ttyname(s1), by_id)
    url = f"serial:{by_id}:57600"
    events: list[str] = []
    link = links.open_link(url)
    link.on_event = events.append
    m2 = s2 = -1
    try:
        os.write(m1, _frame(tr.statustext_msg("one")) + _frame(tr.statustext_msg("cut"))[:8])
        _poll([link], lambda: link.stats.rx_packets >= 1)
        os.close(m1)  # unplugged
        os.close(s1)
        _poll([link], lambda: link.stats.disconnects == 1)
        assert events == [f"{url}: device lost (hang-up); reopening"]
        assert link.stats.truncated == 1
        link.send(tr.gcs_heartbeat_msg())
        assert link.stats.tx_dropped == 1
        m2, s2 = os.openpty()  # plugged back in, under another name
        os.unlink(by_id)
        os.symlink(os.ttyname(s2), by_id)
        _poll([link], lambda: link.stats.connects == 2, 5.0)
        assert events[1:] == [f"{url}: device reopened"]
        os.write(m2, _frame(tr.statustext_msg("two")))
        got = _poll([link], lambda: link.stats.rx_packets >= 2)
        assert [rx.event_from_msg(m).text for m in got] == ["two"]  # type: ignore[arg-type]
    finally:
        link.close()
        for fd in (m2, s2):
            if fd >= 0:
                os.close(fd)


def test_one_device_opened_by_several_aircraft_is_shared() -> None:
    """The emulated fleet opens one link per aircraft on the same URL: each hears everything."""
    master, slave = os.openpty()
    dev = os.ttyname(slave)
    a = links.open_link(f"serial:{dev}:57600", 1, 1)
    b = links.open_link(f"serial:{dev}:57600", 2, 1)
    try:
        with pytest.raises(framing.LinkError, match="already open at 57600"):
            links.open_link(f"serial:{dev}:115200", 3, 1)
        os.write(master, _frame(tr.gcs_heartbeat_msg(), 255))
        _poll([a, b], lambda: a.stats.rx_packets >= 1 and b.stats.rx_packets >= 1)
        assert a.stats.rx_packets == b.stats.rx_packets == 1
        assert a.fileno() != b.fileno()
        a.send(tr.heartbeat_msg(15, True))
        b.send(tr.heartbeat_msg(15, True))
        os.set_blocking(master, False)
        raw = _read_all(master, 2 * 21)
        p = framing.FrameParser(framing.LinkStats())
        assert sorted(m.get_srcSystem() for m in p.feed(raw, False)) == [1, 2]
    finally:
        a.close()
        b.close()
        os.close(master)
        os.close(slave)


def test_radiolink_enforces_the_57600_byte_rate_and_drops_overflow() -> None:
    with RadioLink(57600, buffer_bytes=2048) as radio:
        fa = os.open(radio.device_a, os.O_RDWR | os.O_NOCTTY)
        fb = os.open(radio.device_b, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            os.write(fa, bytes(1000))  # fits the buffer: all of it arrives
            time.sleep(0.5)
            assert len(_read_all(fb, 1000, 1.0)) == 1000
            t0 = time.monotonic()
            got = 0
            while time.monotonic() - t0 < 2.0:  # offered 3x what the radio carries
                os.write(fa, bytes(172))
                time.sleep(0.01)
                with contextlib.suppress(BlockingIOError):
                    got += len(os.read(fb, 65536))
            rate = got / (time.monotonic() - t0)
            assert 0.8 * 5760 <= rate <= 1.1 * 5760, rate
            assert radio.a_to_b.bytes_dropped > 0 and radio.a_to_b.peak_buffer_bytes == 2048
        finally:
            os.close(fa)
            os.close(fb)


_SPEEDUP = 2.0
_DURATION_S = 90.0


def test_tracked_run_over_an_emulated_57600_radio(tmp_path: Path) -> None:
    """``muav vehicles`` and ``muav gcs`` on either end of the radio, 90 steps at 2x.

    The radio's byte rate is not scaled by the speed-up: at 2x the two aircraft's
    streams must fit half of it. The scenario is the paper's with the emulated
    telemetry at 2 Hz (``fleet.telemetry_hz``), what docs/links.md recommends
    for a 57600 radio; at the default 10 Hz two aircraft need more than the
    radio carries at 2x (see docs/links.md).
    """
    spec = tmp_path / "radio.toml"
    spec.write_text((REPO / "scenarios" / "paper.toml").read_text()
                    + "\n[fleet]\ntelemetry_hz = 2.0\n")  # fmt: skip
    scenario = from_toml(spec)
    out = tmp_path / "gcs"
    steps = int(_DURATION_S)
    with RadioLink(57600, buffer_bytes=2048) as radio:
        air = f"serial:{radio.device_a}:57600"
        ground = f"serial:{radio.device_b}:57600"
        gcs = subprocess.Popen(
            [sys.executable, "-m", "muav.cli", "gcs", "--scenario", str(spec),
             "--vehicle", ground, "--duration", str(_DURATION_S), "--out", str(out),
             "--no-figures", "--quiet", "--max-wall", "150"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
        )  # fmt: skip
        fleet = subprocess.Popen(
            [sys.executable, "-m", "muav.cli", "vehicles", "--scenario", str(spec),
             "--gcs", air, "--clock", "realtime", "--speedup", str(_SPEEDUP),
             "--duration", str(_DURATION_S + 5), "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
        )  # fmt: skip
        try:
            g_out, g_err = gcs.communicate(timeout=200)
        finally:
            for p in (fleet, gcs):
                if p.poll() is None:
                    p.terminate()
                    p.wait(10)
            f_out, f_err = fleet.communicate()
        report = radio.report()
    assert gcs.returncode == 0, (g_err[-2000:], f_err[-2000:])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == steps and summary["unplanned_steps"] == 0, summary
    assert summary["ended"] == "done"
    # The radio kept up: nothing dropped, so no frame may be rejected, but for one cut
    # where a side opened its end while the other was already sending (joined mid-frame).
    assert report["a_to_b_bytes_dropped"] == 0 and report["b_to_a_bytes_dropped"] == 0, report
    stats = summary["links"][ground]
    bad = sum(stats[k] for k in ("bad_crc", "truncated", "unknown_id", "oversized", "bad_other"))
    assert bad <= 1 and stats["junk_bytes"] <= 280, stats
    # The aircraft's side of the radio: commands arrived whole and were accepted (the
    # same allowance for joining mid-frame).
    fleet_report = json.loads(f_out.strip().splitlines()[-1])
    for sysid, ac in fleet_report["aircraft"].items():
        assert ac["accepted"] >= steps - 2 and ac["denied"] == ac["failed"] == 0, (sysid, ac)
        assert ac["link_bad_crc"] + ac["link_truncated"] <= 1, (sysid, ac)
        assert ac["link_junk_bytes"] <= 280, (sysid, ac)
    # The same run in lockstep (what a UDP run reproduces exactly): the radio costs no accuracy.
    ls = write_run(tmp_path / "ls", scenario, {},
                   simulate.run(scenario, "ml", "trace", scenario.seed, _DURATION_S),
                   figures=False)  # fmt: skip
    assert summary["pos_rmse_m"] <= 1.5 * ls["pos_rmse_m"] + 1.0, (
        summary["pos_rmse_m"], ls["pos_rmse_m"])  # fmt: skip
    # What went over the air, per wall second, stayed well inside 5760 B/s.
    wall_s = summary["wall_s"]
    assert report["a_to_b_bytes_out"] / wall_s < 0.7 * 5760, report
