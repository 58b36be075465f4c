"""Forged packets sent over UDP to a real ``muav gcs``, or to its aircraft, do not steer it.

``muav gcs --listen udpin:127.0.0.1:P`` (unsigned, realtime) flies the emulated paper
team (``muav vehicles`` at 10x) for 40 steps, twice: once clean, once with, about
15 s into the run, the attacks found from outside sent from another socket: one
MUAV_RADAR_MEASUREMENT of aircraft 1 with ``time_usec = 1e13``, one
GLOBAL_POSITION_INT with ``time_boot_ms = 4e9``, one SYSTEM_TIME far in the future,
and a flood of heartbeats from 200 systems that do not exist. Both runs must plan
every step, the attacked one's position RMSE must be within 1.2x the clean one's,
only the scenario's two aircraft may be in the plan, and ``summary.json`` must say
what was rejected. Two realtime runs of 4 s each plus start-up: about 15 s.

The emulated ArduPlanes (``fleet.profile = "arduplane"``, with ``muav radar`` and
``muav gcs`` as in the README's tour, realtime at 20x) are flown twice the same way:
once clean, once with every aircraft's socket flooded from another socket for the
whole run: commands from the station's own system id (an unsigned link cannot tell)
with values ArduPlane refuses (a heading outside [0, 360), a height far above the
troposphere at any climb rate, below home or not a number, speeds outside
AIRSPEED_MIN..MAX, modes that do not exist), valid-looking steering from other
systems, and junk. The fleet must fly on to the end, refuse all of it, and the
station's tracking error stay within 1.2x the clean run's. The error is the position
RMSE after the first 10 tracked steps: the track's initiation from one epoch's
measurements varies from run to run whatever the traffic (a first-step error of 8 to
316 m in six clean runs, so a whole-run RMSE of 2.3 to 41 m), while the settled
tracking does not (1.69 to 1.86 m). About 20 s.
"""

from __future__ import annotations

import csv
import json
import math
import os
import random
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from muav_core import config
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from tests.gcs_helpers import fleet_process, free_udp_port, muav_cmd, radar_msg, stop_process

STEPS = 40
PAPER = config.paper_scenario()


def _frame(sysid: int, msg: Any, compid: int = 1) -> bytes:
    return bytes(msg.pack(tr.mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)))


def _attack(port: int) -> None:
    """The single-packet attacks and the flood, from a socket of their own."""
    v = PAPER.vehicles[0]
    radar = radar_msg(PAPER, 1, 15, v.north_m, v.east_m, 0.0, v.speed_mps, lockstep=False)
    radar.time_usec = int(1e13)  # type: ignore[attr-defined]
    pos = tm.global_position_msg(15.0, v.north_m, v.east_m, -100.0, 0.0, v.speed_mps, 0.0,
                                 PAPER.base.origin)  # fmt: skip
    pos.time_boot_ms = 4_000_000_000
    systime = tm.system_time_msg(3.0e6, 0)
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


# ----------------------------------------------------------------------------- arduplane

AP_STEPS = 60
REPO = Path(__file__).resolve().parents[2]
AP_SCENARIO = str(REPO / "scenarios" / "arduplane.toml")


def _udp_ports(pid: int) -> list[int]:
    """The local ports of process ``pid``'s IPv4 UDP sockets (Linux /proc)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue  # closed meanwhile
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = []
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        cols = line.split()
        if cols[9] in inodes:
            ports.append(int(cols[1].split(":")[1], 16))
    return sorted(ports)


def _flood_frames(sysid: int) -> list[bytes]:
    """One round of the flood at aircraft ``sysid`` (module docstring)."""
    station = 255
    refused: list[Any] = [
        tr.command_long(sysid, tr.CMD_GUIDED_CHANGE_HEADING, (1.0, 400.0, 10.0)),
        tr.command_long(sysid, tr.CMD_GUIDED_CHANGE_HEADING, (1.0, -30.0, 1e30)),
        tr.command_long(sysid, tr.CMD_GUIDED_CHANGE_HEADING, (0.0, float("nan"), 10.0)),
        tr.command_long(sysid, tr.CMD_GUIDED_CHANGE_ALTITUDE, (0, 0, 1e30, 0, 0, 0, 1e6)),
        tr.change_altitude_command_int(sysid, 5e4, 1e30),  # above the troposphere, at once
        tr.change_altitude_command_int(sysid, -300.0),
        tr.change_altitude_command_int(sysid, float("nan")),
        tr.command_long(sysid, int(tr.mav.MAV_CMD_GUIDED_CHANGE_SPEED), (0.0, 500.0)),
        tr.command_long(sysid, int(tr.mav.MAV_CMD_GUIDED_CHANGE_SPEED), (0.0, 1.0)),
        tr.command_long(sysid, int(tr.mav.MAV_CMD_DO_CHANGE_SPEED), (0.0, 1e4, 0.0)),
        tr.set_mode_msg(sysid, 99),
        tr.command_long(sysid, tr.CMD_DO_SET_MODE, (1.0, 1e9)),
    ]
    others: list[Any] = [
        tr.heading_command_long(sysid, 1.0, 10.0),
        tr.set_mode_msg(sysid, tr.PlaneMode.RTL),
        tr.change_altitude_command_int(sysid, 500.0),
        tr.param_set_msg(sysid, "TKOFF_ALT", 3000.0),
        tr.command_long(sysid, tr.CMD_ARM_DISARM, (0.0, 21196.0)),
    ]
    frames = [_frame(station, m, 190) for m in refused]
    frames += [_frame(sid, m, 1) for sid in (7, 200) for m in others]
    rng = random.Random(sysid)
    frames += [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280))) for _ in range(4)]
    return frames


def _fly_arduplanes(out: Path, flood: bool) -> tuple[dict[str, Any], dict[str, Any], int]:
    """The README's three ArduPlane processes; returns the summary, the fleet's report
    and the number of frames flooded."""
    gcs_port, payload_port = free_udp_port(), free_udp_port()
    common = ("--scenario", AP_SCENARIO, "--quiet")
    gcs = subprocess.Popen(
        muav_cmd("gcs", "--listen", f"udpin:127.0.0.1:{gcs_port}", "--duration", str(AP_STEPS),
                 "--out", str(out), "--no-figures", "--max-wall", "60", *common),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    radar = subprocess.Popen(
        muav_cmd("radar", "--vehicle", f"udpin:127.0.0.1:{payload_port}", "--out-link",
                 f"udpout:127.0.0.1:{gcs_port}", "--max-wall", "60", *common),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    fleet = subprocess.Popen(
        muav_cmd("vehicles", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--payload",
                 f"udpout:127.0.0.1:{payload_port}", "--clock", "realtime", "--speedup", "20",
                 "--duration", "400", *common),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    done = threading.Event()
    sent = [0]

    def flood_all() -> None:
        deadline = time.monotonic() + 10.0
        ports: list[int] = []
        while len(ports) < 2 and time.monotonic() < deadline and not done.is_set():
            time.sleep(0.05)
            ports = _udp_ports(fleet.pid)  # one socket per aircraft, sysid order
        # Both aircraft's frames to every socket: each aircraft ignores the other's.
        frames = [*_flood_frames(1), *_flood_frames(2)]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            # Until the station ends, about 1000 frames a second; at most 40 s and 40,000.
            t_end = time.monotonic() + 40.0
            while not done.is_set() and time.monotonic() < t_end and sent[0] < 40_000:
                for port in ports:
                    for data in frames:
                        s.sendto(data, ("127.0.0.1", port))
                        sent[0] += 1
                time.sleep(0.1)

    flooder = threading.Thread(target=flood_all, daemon=True)
    try:
        if flood:
            flooder.start()
        g_out, _ = gcs.communicate(timeout=90)
        fleet_alive = fleet.poll() is None
    finally:
        done.set()
        if flood:
            flooder.join(5.0)
        stop_process(gcs)
        stop_process(radar)
        f_out = stop_process(fleet)
    assert gcs.returncode == 0, (g_out or "")[-3000:]
    assert fleet_alive, "the fleet ended before the station"
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return summary, json.loads(f_out.splitlines()[-1]), sent[0]


def _settled_rmse_m(out: Path, skip: int = 10) -> float:
    """Position RMSE of the estimate over the tracked steps after the first ``skip``."""
    with (out / "steps.csv").open() as f:
        rows = list(csv.DictReader(f))[skip:]
    assert len(rows) >= AP_STEPS - skip - 1, len(rows)
    sq = [(float(r["est_north_m"]) - float(r["true_north_m"])) ** 2
          + (float(r["est_east_m"]) - float(r["true_east_m"])) ** 2 for r in rows]  # fmt: skip
    return math.sqrt(sum(sq) / len(sq))


def test_a_flood_of_refused_and_forged_commands_does_not_bring_down_the_arduplanes(
    tmp_path: Path,
) -> None:
    clean, clean_fleet, _ = _fly_arduplanes(tmp_path / "clean", flood=False)
    hit, hit_fleet, n_sent = _fly_arduplanes(tmp_path / "flooded", flood=True)
    for s in (clean, hit):
        assert s["steps"] == AP_STEPS and s["unplanned_steps"] == 0, s["failure"]
    err, err0 = _settled_rmse_m(tmp_path / "flooded"), _settled_rmse_m(tmp_path / "clean")
    assert err <= 1.2 * err0, (err, err0)
    assert n_sent >= 2000, n_sent
    for sysid in ("1", "2"):
        ac, ac0 = hit_fleet["aircraft"][sysid], clean_fleet["aircraft"][sysid]
        assert ac["mode"] == "GUIDED" and ac["failsafe"] is False
        # Refused as ArduPlane refuses them, far more than a clean run's few refusals.
        assert ac["denied"] + ac["failed"] >= ac0["denied"] + ac0["failed"] + 100, ac
        assert ac["rejected"].get("not_gcs", 0) >= 100, ac["rejected"]
