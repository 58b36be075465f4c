"""Forged packets sent over UDP to a real ``muav gcs`` do not steer it.

``muav gcs --listen udpin:127.0.0.1:P`` (unsigned, realtime) flies the emulated paper
team (``muav vehicles`` at 10x) for 40 steps, twice: once clean, once with, about
15 s into the run, the attacks found from outside sent from another socket: one
MUAV_RADAR_MEASUREMENT of aircraft 1 with ``time_usec = 1e13``, one
GLOBAL_POSITION_INT with ``time_boot_ms = 4e9``, one SYSTEM_TIME far in the future,
and a flood of heartbeats from 200 systems that do not exist. Both runs must plan
every step, the attacked one's position RMSE must be within 1.2x the clean one's,
only the scenario's two aircraft may be in the plan, and ``summary.json`` must say
what was rejected. Two realtime runs of 4 s each plus start-up: about 15 s.
"""

from __future__ import annotations

import json
import random
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

from muav_core import config
from muav_core.mavlink import translate as tr
from tests.gcs_helpers import fleet_process, free_udp_port, muav_cmd, radar_msg

STEPS = 40
PAPER = config.paper_scenario()


def _frame(sysid: int, msg: Any, compid: int = 1) -> bytes:
    return bytes(msg.pack(tr.mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)))


def _attack(port: int) -> None:
    """The single-packet attacks and the flood, from a socket of their own."""
    v = PAPER.vehicles[0]
    radar = radar_msg(PAPER, 1, 15, v.north_m, v.east_m, 0.0, v.speed_mps, lockstep=False)
    radar.time_usec = int(1e13)  # type: ignore[attr-defined]
    pos = tr.global_position_msg(15.0, v.north_m, v.east_m, -100.0, 0.0, v.speed_mps, 0.0,
                                 PAPER.base.origin)  # fmt: skip
    pos.time_boot_ms = 4_000_000_000
    systime = tr.system_time_msg(3.0e6, 0)
    rng = random.Random(7)
    flood = [
        _frame(sid, tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
        for sid in rng.sample(range(3, 250), 200)
    ]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for data in (_frame(1, radar), _frame(1, pos), _frame(2, systime), *flood):
            s.sendto(data, ("127.0.0.1", port))
            time.sleep(0.001)


def _fly(out: Path, attack: bool) -> dict[str, Any]:
    port = free_udp_port()
    gcs = subprocess.Popen(
        muav_cmd("gcs", "--listen", f"udpin:127.0.0.1:{port}", "--clock", "realtime",
                 "--duration", str(STEPS), "--out", str(out), "--quiet", "--no-figures",
                 "--max-wall", "60"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not (out / "gcs.tlog").exists():
            time.sleep(0.05)
        with fleet_process(port, "realtime", duration_s=STEPS + 20, speedup=10.0):
            if attack:
                t0 = time.monotonic()
                while time.monotonic() - t0 < 20.0:  # until about 15 s are planned
                    time.sleep(0.1)
                    tlog = out / "gcs.tlog"
                    if tlog.exists() and tlog.stat().st_size > 60_000:
                        break
                _attack(port)
            _, err = gcs.communicate(timeout=60)
    finally:
        if gcs.poll() is None:
            gcs.kill()
            gcs.wait()
    assert gcs.returncode == 0, err[-3000:]
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return summary


def test_forged_times_and_phantom_systems_over_udp_do_not_steer_the_station(
    tmp_path: Path,
) -> None:
    clean = _fly(tmp_path / "clean", attack=False)
    hit = _fly(tmp_path / "attacked", attack=True)
    for s in (clean, hit):
        assert s["steps"] == STEPS and s["unplanned_steps"] == 0
        assert set(s["aircraft"]) == {"1", "2"}  # no phantom in the team
    assert hit["pos_rmse_m"] <= 1.2 * clean["pos_rmse_m"], (hit["pos_rmse_m"], clean["pos_rmse_m"])
    assert hit["rejected"]["stale"] == 0
    rejected_times = sum(
        n for by_sysid in hit["rejected_times"].values() for n in by_sysid.values()
    )
    assert rejected_times >= 3, hit["rejected_times"]  # radar, position and SYSTEM_TIME
    assert hit["unknown_systems"]["count"] == 200, hit["unknown_systems"]
