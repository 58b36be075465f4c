"""Signing end to end: the emulated aircraft and the ground station over real links."""

from __future__ import annotations

import hashlib
import itertools
import os
import time
from pathlib import Path

import numpy as np
from fleet_helpers import FleetThread
from gcs_helpers import fleet_process

from ground_station.loop import GroundStation, RunOptions
from ground_station.runner import StationRunner
from muav_core import simulate
from muav_core.config import Scenario
from muav_core.mavlink import links, transport
from muav_core.mavlink import translate as tr
from muav_core.mavlink.links import open_link
from sim_vehicles.fleet import Fleet, FleetOptions

KEY = hashlib.sha256(b"fleet key").digest()
_n = itertools.count()


def _acks(link: transport.Link, timeout_s: float) -> list:
    out: list = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        transport.wait_readable([link], 0.05)
        out += [m for m in link.recv() if m.get_type() == "COMMAND_ACK"]
    return out


def test_aircraft_accept_only_signed_fresh_commands(paper: Scenario) -> None:
    url = f"mem:signing-fleet-{os.getpid()}-{next(_n)}"
    fleet = Fleet(paper, url, FleetOptions(clock="realtime", speedup=1.0, duration_s=60.0,
                                           signing_key=KEY))
    gcs = links.open_link(url, 255, 190)
    try:
        with FleetThread(fleet):
            gcs.send(tr.heading_command_long(1, 1.0, 10.0))  # unsigned: no answer
            assert _acks(gcs, 0.5) == []
            wrong = links.open_link(url, 255, 190)
            wrong.setup_signing(hashlib.sha256(b"intruder").digest())
            wrong.send(tr.heading_command_long(1, 1.0, 10.0))  # wrong key: no answer
            wrong.close()
            assert _acks(gcs, 0.5) == []
            gcs.setup_signing(KEY)
            gcs.send(tr.heading_command_long(1, 1.0, 10.0))
            got = _acks(gcs, 1.0)
            assert [(a.get_srcSystem(), a.result) for a in got] == [(1, tr.RESULT_ACCEPTED)]
            # The aircraft's answer is signed too.
            assert bytes(got[0].get_msgbuf())[2] & 0x01
            replay = gcs.pack(tr.heading_command_long(1, 2.0, 10.0))
            gcs.send_bytes(replay)
            assert len(_acks(gcs, 1.0)) == 1
            gcs.send_bytes(replay)  # captured and replayed: rejected
            assert _acks(gcs, 0.5) == []
        ac1 = fleet.report.aircraft[1]
        assert ac1["accepted"] == 2
        assert ac1["link_unsigned"] >= 1 and ac1["link_bad_signature"] >= 1
        assert ac1["link_replay"] >= 1
    finally:
        gcs.close()


def test_signed_lockstep_over_udp_is_still_transparent(paper: Scenario, tmp_path: Path) -> None:
    """``muav vehicles --signing-key`` and a signing ground station: same run as in process."""
    key_file = tmp_path / "key.txt"
    key_file.write_text("a passphrase, as MAVProxy takes one\n")
    steps = 30
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    try:
        from muav_core.mavlink.signing import load_key

        link.setup_signing(load_key(key_file))
        port = link.local_address[1]
        st = GroundStation(paper, RunOptions())
        with fleet_process(port, "lockstep", duration_s=float(steps),
                           extra=["--signing-key", str(key_file)]):
            res = StationRunner(st, [link]).run(lambda s: s.counters.steps >= steps,
                                                max_wall_s=30.0)
        assert res.reason == "done"
    finally:
        link.close()
    ref = simulate.run(paper, "ml", "trace", 0, duration_s=float(steps))
    for a, b in zip(st.records, ref, strict=True):
        np.testing.assert_allclose(a.cmd_heading_rad, b.cmd_heading_rad, rtol=0, atol=1e-9)
    assert link.stats.rejected == 0 and link.stats.rx_packets > 0
