"""Process faults: an aircraft process killed and restarted; the ground station SIGKILLed.

Everything on 127.0.0.1, realtime at 10x, bounded in wall time; every process
started here is killed in ``finally``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from gcs_helpers import free_udp_port

from ground_station.loop import GroundStation, RunOptions
from ground_station.runner import StationRunner
from muav_core.config import Scenario
from muav_core.mavlink import dialect
from muav_core.mavlink.links import open_link
from muav_core.mavlink.local_links import read_tlog

SPEEDUP = 10.0


def _vehicles(port: int, start_unix: float, only: str | None, duration_s: float,
              quiet: bool = True) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "muav.cli", "vehicles", "--scenario", "paper",
           "--gcs", f"udpout:127.0.0.1:{port}", "--clock", "realtime",
           "--speedup", str(SPEEDUP), "--duration", str(duration_s),
           "--start-unix", repr(start_unix)]
    if only:
        cmd += ["--only", only]
    if quiet:
        cmd += ["--quiet"]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _gcs_cmd(port: int) -> list[str]:
    """A ground station listening on ``port``, bounded in wall time and idle time."""
    return [sys.executable, "-m", "muav.cli", "gcs", "--listen", f"udpin:127.0.0.1:{port}",
            "--no-figures", "--quiet", "--max-wall", "25", "--idle-timeout", "5"]


def _stop(*procs: subprocess.Popen[str] | None) -> None:
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()


def test_aircraft_process_killed_and_restarted_is_dropped_and_rejoins(paper: Scenario) -> None:
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    port = link.local_address[1]
    start = time.time() + 1.0  # both processes share the vehicle clock from here
    st = GroundStation(paper.replace(gcs=replace(paper.gcs, silent_after_s=2.0)), RunOptions())
    runner = StationRunner(st, [link])
    a1 = a2 = a2b = None
    try:
        a1 = _vehicles(port, start, "1", 120.0)
        a2 = _vehicles(port, start, "2", 120.0)
        deadline = time.monotonic() + 30.0

        def run_until(cond, limit_s: float) -> None:  # type: ignore[no-untyped-def]
            t_end = min(deadline, time.monotonic() + limit_s)
            while time.monotonic() < t_end and not cond():
                runner.step(time.monotonic())
                time.sleep(0.002)

        run_until(lambda: len(st.records) >= 10 and st.records[-1].receiver_ids == (1, 2), 15.0)
        assert st.records and st.records[-1].receiver_ids == (1, 2)
        a2.send_signal(signal.SIGKILL)
        a2.wait()
        n_kill = len(st.records)
        run_until(lambda: not st.team.aircraft[2].live and len(st.records) > n_kill + 3, 5.0)
        assert not st.team.aircraft[2].live  # dropped ...
        assert st.records[-1].receiver_ids == (1,)  # ... and planning goes on without it
        a2b = _vehicles(port, start, "2", 120.0)  # restarted, on the same vehicle clock
        n_restart = len(st.records)
        run_until(lambda: len(st.records) > n_restart + 3
                  and st.records[-1].receiver_ids == (1, 2), 15.0)
    finally:
        _stop(a1, a2, a2b)
        link.close()
    ids = [r.receiver_ids for r in st.records]
    assert ids[-1] == (1, 2), ids[-10:]
    ac2 = st.team.aircraft[2]
    assert ac2.drops >= 1 and ac2.rejoins >= 1 and ac2.live
    t = [r.t_s for r in st.records]
    assert t == sorted(t) and len(set(t)) == len(t)  # one tick per epoch, in time order


def test_ground_station_sigkill_failsafe_readable_tlog_and_restart(tmp_path: Path) -> None:
    dialect.load()
    port = free_udp_port()
    start = time.time() + 1.0
    fleet = gcs1 = gcs2 = None
    gcs_cmd = _gcs_cmd(port)
    try:
        gcs1 = subprocess.Popen([*gcs_cmd, "--out", str(tmp_path / "a")],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(1.0)  # it binds its port
        fleet = _vehicles(port, start, None, 200.0, quiet=False)
        time.sleep(4.0)  # ~30 s of flight under the first ground station
        gcs1.send_signal(signal.SIGKILL)
        killed_unix = time.time()
        gcs1.wait()
        time.sleep(1.5)  # 15 s of vehicle time: beyond the 5 s GCS failsafe
        gcs2 = subprocess.run([*gcs_cmd, "--out", str(tmp_path / "b"), "--duration", "20",
                               "--resume", str(tmp_path / "a" / "gcs.tlog")],
                              capture_output=True, text=True, timeout=40)
    finally:
        _stop(gcs1, fleet)
        err = fleet.communicate(timeout=10)[1] if fleet is not None else ""
    # The aircraft noticed and loitered.
    assert "GCS failsafe" in err and "mode LOITER" in err, err[-2000:]
    # The killed station's tlog reads back, up to about its last (flushed) second.
    recs = list(read_tlog(tmp_path / "a" / "gcs.tlog"))
    radar = [m for _t, sent, m in recs if not sent and m.get_type() == "MUAV_RADAR_MEASUREMENT"]
    assert len(radar) > 20
    t_kill_vehicle = (killed_unix - start) * SPEEDUP
    assert t_kill_vehicle - radar[-1].time_usec / 1e6 <= 1.5 * SPEEDUP + 1.0
    # A restarted station re-acquires the team (asks for GUIDED again) and tracks.
    assert gcs2.returncode == 0, gcs2.stderr[-2000:]
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["steps"] >= 20
    assert {a["mode"] for a in summary["aircraft"].values()} == {"GUIDED"}
    # Comparable to an uninterrupted track: within 3x `muav simulate`'s pos RMSE (the
    # restarted team flies a different, loiter-perturbed geometry, hence the margin).
    ref = subprocess.run([sys.executable, "-m", "muav.cli", "simulate", "--scenario",
                          "paper", "--out", str(tmp_path / "ref"), "--no-figures"],
                         capture_output=True, text=True, timeout=60)
    assert ref.returncode == 0, ref.stderr[-2000:]
    ref_rmse = json.loads((tmp_path / "ref" / "summary.json").read_text())["pos_rmse_m"]
    assert summary["pos_rmse_m"] is not None and summary["pos_rmse_m"] < 3.0 * ref_rmse
    hb2 = [m for _t, sent, m in read_tlog(tmp_path / "b" / "gcs.tlog")
           if not sent and m.get_type() == "HEARTBEAT" and m.get_srcSystem() in (1, 2)]
    assert hb2 and hb2[0].custom_mode == 12  # it found them loitering
    assert os.path.getsize(tmp_path / "b" / "gcs.tlog") > 0


def test_ground_station_restarted_without_resume_initiates_a_track(tmp_path: Path) -> None:
    """SIGKILL the ground station, restart it with no tlog: it initiates and tracks."""
    dialect.load()
    port = free_udp_port()
    start = time.time() + 1.0
    fleet = gcs1 = None
    gcs_cmd = _gcs_cmd(port)
    try:
        gcs1 = subprocess.Popen([*gcs_cmd, "--out", str(tmp_path / "a")],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(1.0)
        fleet = _vehicles(port, start, None, 200.0)
        time.sleep(4.0)  # ~30 s of flight under the first ground station
        gcs1.send_signal(signal.SIGKILL)
        gcs1.wait()
        time.sleep(1.5)  # past the GCS failsafe: the prior at t = 0 is ~45 s stale
        gcs2 = subprocess.run([*gcs_cmd, "--out", str(tmp_path / "b"), "--duration", "20"],
                              capture_output=True, text=True, timeout=40)
    finally:
        _stop(gcs1, fleet)
    assert gcs2.returncode == 0, gcs2.stderr[-2000:]
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    print(json.dumps({k: summary.get(k) for k in ("steps", "unplanned_steps", "pos_rmse_m",
                                                   "track_initiations", "rejected")}))
    assert summary["track_initiations"] >= 1
    assert summary["steps"] >= 20 and summary["unplanned_steps"] <= 2
    assert {a["mode"] for a in summary["aircraft"].values()} == {"GUIDED"}
    assert summary["pos_rmse_m"] is not None and summary["pos_rmse_m"] < 50.0
