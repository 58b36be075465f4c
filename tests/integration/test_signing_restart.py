"""Signing across restarts: a captured frame replayed into a restarted receiver is refused.

The MAVLink spec lets a receiver accept a stream it does not know if its
timestamp is within a minute of its clock, so without persisted state a frame
captured just before a restart would be accepted again. These tests capture
signed frames, restart the receiver (cleanly, and by SIGKILL between two writes
of its state file) and replay them well within that minute.
"""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import time
from pathlib import Path

from gcs_helpers import free_udp_port, muav_cmd

from muav_core.mavlink import links, transport
from muav_core.mavlink import translate as tr
from muav_core.mavlink.links import open_link
from muav_core.mavlink.signing import load_key
from muav_core.mavlink.signing_state import SAVE_INTERVAL_S, open_state, state_path

SLACK_S = SAVE_INTERVAL_S + 1.0  # interval + margin: the restart's start point
GCS_STREAM = "0/255/190"  # link id 0, sysid 255, component 190


def _state(path: Path) -> dict:
    return json.loads(path.read_text())


def _stream_ts(path: Path, link_prefix: str, stream: str) -> int:
    for name, ent in _state(path)["links"].items():
        if name.startswith(link_prefix):
            return int(ent["streams"].get(stream, 0))
    return 0


def _signature_ts(frame: bytes) -> int:
    return int.from_bytes(frame[-12:-6], "little")


class Gcs:
    """The ground-station side of one aircraft: signed commands, unsigned heartbeats.

    Heartbeats go unsigned (the aircraft runs with --allow-unsigned-heartbeat) so
    that every signed frame the aircraft sees is one this test chose to send.
    """

    def __init__(self, key: bytes) -> None:
        self.link = links.open_link("udpin:127.0.0.1:0", 255, 190)
        self.link.setup_signing(key)
        self.port = int(self.link.local_address[1])  # type: ignore[index]
        self._plain = tr.mav.MAVLink(None, 255, 190)
        self._next_hb = 0.0

    def pump(self, timeout_s: float, want: int | None = None) -> list:
        """Send heartbeats, collect COMMAND_ACKs from sysid 1 for ``timeout_s`` (or ``want``)."""
        acks: list = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and (want is None or len(acks) < want):
            if time.monotonic() >= self._next_hb:
                self._next_hb = time.monotonic() + 0.2
                hb = tr.mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
                self.link.send_bytes(bytes(hb.pack(self._plain)))
            transport.wait_readable([self.link], 0.05)
            acks += [m for m in self.link.recv()
                     if m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == 1]
        return acks

    def wait_for_aircraft(self, proc: subprocess.Popen[str], timeout_s: float = 30.0) -> None:
        """Until the (re)started aircraft is heard from its new address."""
        self.link.peers.pop(1, None)
        deadline = time.monotonic() + timeout_s
        while 1 not in self.link.peers:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "the aircraft never spoke"
            self.pump(0.1)

    def command(self) -> bytes:
        """A fresh signed heading command for sysid 1 (the bytes, as captured on the air)."""
        return self.link.pack(tr.heading_command_long(1, 1.0, 10.0))

    def send(self, frame: bytes) -> None:
        self.link.send_bytes(frame, 1)


def _start(port: int, key_file: Path) -> subprocess.Popen[str]:
    cmd = muav_cmd("vehicles", "--scenario", "paper", "--gcs", f"udpout:127.0.0.1:{port}",
                   "--clock", "realtime", "--only", "1", "--duration", "600", "--quiet",
                   "--start-timeout", "30", "--signing-key", str(key_file),
                   "--allow-unsigned-heartbeat")  # fmt: skip
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(proc: subprocess.Popen[str]) -> dict:
    """SIGTERM; the aircraft's JSON report."""
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=20)
    return json.loads(out.strip().splitlines()[-1])["aircraft"]["1"]


def _start_point_s(state_file: Path) -> float:
    """When a restart from ``state_file`` accepts fresh frames again (UNIX s)."""
    doc = _state(state_file)
    return float(doc["saved_unix_s"]) + (0.0 if doc.get("clean_exit") else SLACK_S + 0.2)


def _accepted_after_start(gcs: Gcs, state_file: Path) -> None:
    """A fresh command is acknowledged once the restart's start point has passed."""
    gcs.pump(max(0.0, _start_point_s(state_file) - time.time()))
    gcs.send(gcs.command())
    assert len(gcs.pump(3.0, want=1) + gcs.pump(0.2)) == 1


def test_replayed_command_is_refused_by_a_restarted_aircraft(tmp_path: Path) -> None:
    key_file = tmp_path / "team.key"
    key_file.write_bytes(hashlib.sha256(b"restart test").digest())
    state_file = state_path(key_file, "aircraft1")
    gcs = Gcs(load_key(key_file))
    procs: list[subprocess.Popen[str]] = []
    try:
        # 1. Accepted, then SIGKILL between two writes of the state file: the frame
        # was accepted after the last write, so the file does not hold it.
        for _attempt in range(3):
            procs.append(proc := _start(gcs.port, key_file))
            gcs.wait_for_aircraft(proc)
            mtime, deadline = state_file.stat().st_mtime_ns, time.monotonic() + 10.0
            while state_file.stat().st_mtime_ns == mtime:  # until a write just happened
                assert time.monotonic() < deadline, "the aircraft never saved its state"
                gcs.pump(0.02)
            f1 = gcs.command()
            gcs.send(f1)
            assert len(gcs.pump(2.0, want=1)) == 1
            proc.kill()
            proc.wait(10)
            if _stream_ts(state_file, "1/1 ", GCS_STREAM) < _signature_ts(f1):
                break  # else this machine was too slow to kill inside the window: again
        else:
            raise AssertionError("could not kill the aircraft between two state writes")

        procs.append(proc := _start(gcs.port, key_file))
        gcs.wait_for_aircraft(proc)
        gcs.send(f1)  # replayed within seconds: inside the spec's one-minute window
        assert gcs.pump(0.6) == []
        _accepted_after_start(gcs, state_file)
        f2 = gcs.command()
        gcs.send(f2)
        assert len(gcs.pump(3.0, want=1) + gcs.pump(0.2)) == 1
        report = _stop(proc)
        assert report["link_replay"] == 1 and report["link_unsigned"] == 0
        assert report["link_bad_signature"] == 0

        # 2. A clean restart (SIGTERM: the exit write): both captured frames refused.
        assert _state(state_file)["clean_exit"] is True
        procs.append(proc := _start(gcs.port, key_file))
        gcs.wait_for_aircraft(proc)
        gcs.send(f2)
        gcs.send(f1)
        assert gcs.pump(0.6) == []
        _accepted_after_start(gcs, state_file)
        report = _stop(proc)
        assert report["link_replay"] == 2 and report["accepted"] == 1
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate(timeout=10)
        gcs.link.close()


def test_replayed_aircraft_frame_is_refused_by_a_restarted_ground_station(
    tmp_path: Path,
) -> None:
    """The ground station's link and fast path, set up as ``muav gcs`` does, restarted."""
    key_file = tmp_path / "team.key"
    key_file.write_text("a shared passphrase\n")
    key = load_key(key_file)
    port = free_udp_port()
    state_file = state_path(key_file, "gcs")
    aircraft = links.open_link(f"udpout:127.0.0.1:{port}", 1, 1)
    aircraft.setup_signing(key)
    hb = tr.mav.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)
    status = tr.mav.MAVLink_sys_status_message(0, 0, 0, 500, 12000, -1, 90, 0, 0, 0, 0, 0, 0)

    def station() -> transport.Link:
        lk = open_link(f"udpin:127.0.0.1:{port}", hold_frames=True)
        lk.setup_signing(key, link_id=0, state=open_state(key_file, "gcs"))
        return lk

    def heard(lk: transport.Link, frames: bytes) -> list[str]:
        aircraft.send_bytes(frames)
        got: list[str] = []
        deadline = time.monotonic() + 0.2
        while time.monotonic() < deadline:
            transport.wait_readable([lk], 0.05)
            got += [m.get_type() for m in lk.recv()]
        return got

    def after_start_point() -> None:
        time.sleep(max(0.0, _start_point_s(state_file) - time.time()))

    gcs = station()
    try:
        assert heard(gcs, aircraft.pack(hb)) == ["HEARTBEAT"]  # the first write
        # Captured: a heartbeat and a SYS_STATUS (which the fast path passes undecoded).
        c1 = [aircraft.pack(hb), aircraft.pack(status)]
        assert heard(gcs, b"".join(c1)) == ["HEARTBEAT", "RAW:SYS_STATUS"]
        # A SIGKILL now leaves the file as it is: without the captured frames.
        on_disk = state_file.read_bytes()
        assert _stream_ts(state_file, "255/190 ", "0/1/1") < _signature_ts(c1[0])
        gcs.close()
        state_file.write_bytes(on_disk)

        gcs = station()  # restarted after the crash
        for frame in c1:
            assert heard(gcs, frame) == []
        assert gcs.stats.replay == 2
        after_start_point()
        c2 = [aircraft.pack(hb), aircraft.pack(status)]
        assert heard(gcs, b"".join(c2)) == ["HEARTBEAT", "RAW:SYS_STATUS"]
        gcs.close()  # a clean exit
        assert _state(state_file)["clean_exit"] is True

        gcs = station()
        for frame in c1 + c2:
            assert heard(gcs, frame) == []
        after_start_point()
        assert heard(gcs, aircraft.pack(hb)) == ["HEARTBEAT"]
        assert heard(gcs, c2[1]) == []  # through the fast path, the aircraft now known
        assert heard(gcs, aircraft.pack(status)) == ["RAW:SYS_STATUS"]
        assert gcs.stats.replay == 5 and gcs.stats.bad_signature == 0
        assert gcs.stats.unsigned == 0
    finally:
        gcs.close()
        aircraft.close()
