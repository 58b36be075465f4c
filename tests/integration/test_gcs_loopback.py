"""The ground station in closed loop over real UDP on 127.0.0.1, bounded in time.

Every test uses ephemeral ports and stops what it starts.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from gcs_helpers import MiniTeam, fleet_process, free_udp_port, run_muav

from ground_station.loop import GroundStation, RunOptions
from ground_station.runner import TARGET_SYSID, Mirror, StationRunner
from ground_station.ticks import LockstepTicks
from muav_core import simulate, world
from muav_core.config import Scenario
from muav_core.mavlink import dialect
from muav_core.mavlink.links import open_link
from muav_core.report import write_run
from sim_vehicles.fleet import Fleet, FleetOptions


def _run_station(
    st: GroundStation, link: object, steps: int, max_wall_s: float, mirror: Mirror | None = None
) -> None:
    runner = StationRunner(st, [link], mirror=mirror)  # type: ignore[list-item]
    res = runner.run(lambda s: s.counters.steps >= steps, max_wall_s=max_wall_s)
    assert res.reason == "done", (res, st.status_line())


def test_lockstep_over_udp_reproduces_muav_simulate(paper: Scenario) -> None:
    """Link transparency: same commands and estimates as the in-process loop, to 1e-9."""
    steps = 150
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    try:
        port = link.local_address[1]
        st = GroundStation(paper, RunOptions(planner="ml", cost="trace", seed=0))
        with fleet_process(port, "lockstep", duration_s=float(steps)) as fleet:
            _run_station(st, link, steps, max_wall_s=60.0)
            fleet.wait(timeout=20)
    finally:
        link.close()
    assert isinstance(st.ticks, LockstepTicks)
    ref = simulate.run(paper, "ml", "trace", 0, duration_s=float(steps))
    assert len(st.records) == len(ref) == steps
    for a, b in zip(st.records, ref, strict=True):
        assert a.t_s == b.t_s and a.receiver_ids == b.receiver_ids == (1, 2)
        np.testing.assert_allclose(a.cmd_heading_rad, b.cmd_heading_rad, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(a.uav_pos_m, b.uav_pos_m, rtol=0, atol=1e-9)
    assert st.counters.stale == 0 and st.commander.retries == 0
    assert all(a.degraded is False for a in st.team.aircraft.values())


def test_realtime_over_udp_tracks_like_lockstep(paper: Scenario, tmp_path: Path) -> None:
    """Realtime at 20x: every epoch planned with both aircraft, error close to lockstep."""
    duration_s = 60.0
    steps = int(duration_s)
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    truth = world.make_truth(paper, 0)
    try:
        port = link.local_address[1]
        st = GroundStation(paper, RunOptions(), truth=truth)
        with fleet_process(port, "realtime", duration_s=duration_s, speedup=20.0):
            _run_station(st, link, steps - 1, max_wall_s=30.0)
    finally:
        link.close()
    assert st.ticks is not None and st.ticks.name == "realtime"
    assert len(st.records) >= steps - 1
    assert all(r.receiver_ids == (1, 2) for r in st.records)
    acks = {k: v for a in st.team.aircraft.values() for k, v in a.acks.items()}
    assert set(acks) == {0}  # every set-point ACCEPTED
    rt = write_run(tmp_path / "rt", paper, {}, st.records, figures=False)
    ls = write_run(tmp_path / "ls", paper, {}, simulate.run(paper, "ml", "trace", 0, duration_s),
                   figures=False)
    assert rt["pos_rmse_m"] <= 1.5 * ls["pos_rmse_m"], (rt["pos_rmse_m"], ls["pos_rmse_m"])


def test_aircraft_silent_mid_run_is_dropped_and_rejoins(paper: Scenario) -> None:
    """Lockstep: aircraft 2 goes dark for steps 8..12; planning goes on without it."""
    steps = 22
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    port = link.local_address[1]
    team = MiniTeam(paper, f"udpout:127.0.0.1:{port}", steps=steps, outage={2: (8, 12)})
    st = GroundStation(paper, RunOptions(), ticks=LockstepTicks(wait_host_s=0.3))
    try:
        team.start()
        _run_station(st, link, steps, max_wall_s=30.0)
        team.join(10.0)
    finally:
        team.close()
        link.close()
    ids = [r.receiver_ids for r in st.records]
    assert ids[:8] == [(1, 2)] * 8
    assert ids[8:13] == [(1,)] * 5  # dropped: the rest keep flying the plan
    assert ids[13:] == [(1, 2)] * (steps - 13)
    ac2 = st.team.aircraft[2]
    assert ac2.drops == 1 and ac2.rejoins == 1 and ac2.live
    assert team.timeouts == 0  # the live aircraft were never kept waiting for the dead one
    assert len(team.commands[1]) == steps  # aircraft 1 commanded at every step


def test_fleet_aircraft_killed_mid_run_is_dropped_and_rejoins(paper: Scenario) -> None:
    """The real fleet in realtime (in-process thread): aircraft 2 stops for ~8 s."""
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    port = link.local_address[1]
    fleet = Fleet(paper, f"udpout:127.0.0.1:{port}",
                  FleetOptions(clock="realtime", speedup=10.0, duration_s=40.0))
    st = GroundStation(paper.replace(gcs=replace(paper.gcs, silent_after_s=2.0)), RunOptions())
    th = threading.Thread(target=fleet.run, daemon=True)

    def killer() -> None:
        time.sleep(1.0)  # ~10 s of vehicle time
        fleet.aircraft[1].alive = False
        time.sleep(0.8)
        fleet.aircraft[1].alive = True

    kt = threading.Thread(target=killer, daemon=True)
    try:
        th.start()
        kt.start()
        _run_station(st, link, 35, max_wall_s=20.0)
    finally:
        fleet.stop.set()
        th.join(5.0)
        kt.join(5.0)
        fleet.close()
        link.close()
    ids = [r.receiver_ids for r in st.records]
    assert (1,) in ids, ids  # planned without aircraft 2 while it was dark
    first_alone = ids.index((1,))
    assert (1, 2) in ids[first_alone:], ids  # and with it again once it came back
    ac2 = st.team.aircraft[2]
    assert ac2.drops >= 1 and ac2.rejoins >= 1 and ac2.live


def test_second_ground_station_on_a_busy_port_fails_clearly(tmp_path: Path) -> None:
    port = free_udp_port()
    first = subprocess.Popen(
        [sys.executable, "-m", "muav.cli", "gcs", "--listen", f"udpin:127.0.0.1:{port}",
         "--out", str(tmp_path / "a"), "--max-wall", "30", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:  # wait until the first one holds the port
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    break
            time.sleep(0.1)
        else:
            pytest.fail("first ground station never bound its port")
        second = run_muav(["gcs", "--listen", f"udpin:127.0.0.1:{port}",
                           "--out", str(tmp_path / "b"), "--quiet"], timeout_s=30.0)
        assert second.returncode != 0
        assert f"udpin:127.0.0.1:{port}" in second.stderr
        assert "in use" in second.stderr and "another ground station" in second.stderr
        assert "Traceback" not in second.stderr
        assert first.poll() is None  # the first instance is unaffected
    finally:
        first.kill()
        first.wait()


def test_mirror_shows_the_team_and_the_target_to_a_pymavlink_listener(paper: Scenario) -> None:
    from pymavlink import mavutil

    dialect.load()
    mport = free_udp_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{mport}", dialect="muav")
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    port = link.local_address[1]
    steps = 12
    team = MiniTeam(paper, f"udpout:127.0.0.1:{port}", steps=steps)
    mirror = Mirror(open_link(f"udpout:127.0.0.1:{mport}", source_system=TARGET_SYSID,
                              source_component=1), paper.base.origin)
    st = GroundStation(paper, RunOptions())
    try:
        team.start()
        _run_station(st, link, steps, max_wall_s=30.0, mirror=mirror)
        team.join(10.0)
        seen: dict[tuple[int, str], int] = {}
        target_fixes = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            m = listener.recv_match(blocking=True, timeout=0.2)
            if m is None:
                if (TARGET_SYSID, "GLOBAL_POSITION_INT") in seen and len(target_fixes) >= steps:
                    break
                continue
            key = (m.get_srcSystem(), m.get_type())
            seen[key] = seen.get(key, 0) + 1
            if key == (TARGET_SYSID, "GLOBAL_POSITION_INT"):
                target_fixes.append(m)
    finally:
        team.close()
        link.close()
        mirror.link.close()
        listener.close()
    for sysid in (1, 2):
        assert seen.get((sysid, "HEARTBEAT"), 0) >= 1
        assert seen.get((sysid, "MUAV_RADAR_MEASUREMENT"), 0) == steps
    assert seen.get((TARGET_SYSID, "HEARTBEAT"), 0) >= 1
    assert len(target_fixes) == steps
    # The last fix is the last estimate, at the scale GLOBAL_POSITION_INT carries (1e-7 deg).
    from muav_core.geometry import geodetic_to_ned

    last = target_fixes[-1]
    n, e, _ = geodetic_to_ned(last.lat * 1e-7, last.lon * 1e-7, last.alt * 1e-3, paper.base.origin)
    x = st.records[-1].x
    assert abs(n - x[0]) < 0.05 and abs(e - x[1]) < 0.05
    assert abs(last.vx / 100.0 - x[2]) <= 0.006 and abs(last.vy / 100.0 - x[3]) <= 0.006



def test_mirror_publishes_no_position_while_the_track_is_ambiguous() -> None:
    """No prior: while the target and its mirror are both alive the mirrored target says
    MAV_STATE_UNINIT and sends no position; once one is confirmed it is published."""
    from pymavlink import mavutil

    from muav_core.config import from_toml

    sc = from_toml(Path(__file__).resolve().parents[2] / "scenarios" / "no-prior.toml")
    dialect.load()
    mport = free_udp_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{mport}", dialect="muav")
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    steps = 12
    team = MiniTeam(sc, f"udpout:127.0.0.1:{link.local_address[1]}", steps=steps)
    mirror = Mirror(open_link(f"udpout:127.0.0.1:{mport}", source_system=TARGET_SYSID,
                              source_component=1), sc.base.origin)
    st = GroundStation(sc, RunOptions())
    states: list[int] = []
    fixes = 0
    try:
        team.start()
        _run_station(st, link, steps, max_wall_s=30.0, mirror=mirror)
        team.join(10.0)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            m = listener.recv_match(blocking=True, timeout=0.2)
            if m is None:
                if len(states) >= steps:
                    break
                continue
            if m.get_srcSystem() != TARGET_SYSID:
                continue
            if m.get_type() == "HEARTBEAT":
                states.append(int(m.system_status))
            elif m.get_type() == "GLOBAL_POSITION_INT":
                fixes += 1
    finally:
        team.close()
        link.close()
        mirror.link.close()
        listener.close()
    ambiguous = sum(r.track_status == "ambiguous" for r in st.records)
    assert ambiguous >= 1 and st.track.status == "confirmed"
    assert mirror.withheld == ambiguous and fixes == len(st.records) - ambiguous
    assert states.count(int(mavutil.mavlink.MAV_STATE_UNINIT)) == ambiguous
    assert states.count(int(mavutil.mavlink.MAV_STATE_ACTIVE)) == fixes


def test_one_link_per_aircraft_with_vehicle_urls(paper: Scenario) -> None:
    """``--vehicle udpout:...`` per aircraft: the aircraft listen, we speak first."""
    steps = 20
    base = free_udp_port()
    while True:  # the fleet listens on base and base + 1
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", base + 1))
            break
        except OSError:
            base = free_udp_port()
    links = [open_link(f"udpout:127.0.0.1:{base + i}", hold_frames=True) for i in range(2)]
    st = GroundStation(paper, RunOptions(announce=True))
    cmd = [sys.executable, "-m", "muav.cli", "vehicles", "--scenario", "paper",
           "--gcs", f"udpin:127.0.0.1:{base}", "--clock", "lockstep", "--duration", str(steps),
           "--quiet", "--start-timeout", "20"]
    fleet = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        runner = StationRunner(st, links)  # type: ignore[arg-type]
        res = runner.run(lambda s: s.counters.steps >= steps, max_wall_s=30.0)
        assert res.reason == "done", st.status_line()
    finally:
        fleet.kill()
        fleet.wait()
        for lk in links:
            lk.close()
    ref = simulate.run(paper, "ml", "trace", 0, duration_s=float(steps))
    for a, b in zip(st.records, ref, strict=True):
        np.testing.assert_allclose(a.cmd_heading_rad, b.cmd_heading_rad, rtol=0, atol=1e-9)
    assert {lk.peers.get(i + 1) is not None for i, lk in enumerate(links)} == {True}


def test_mavproxy_detects_the_mirrored_target_as_a_vehicle(paper: Scenario, tmp_path: Path) -> None:
    """A stock ground station (MAVProxy, headless) on the mirror sees aircraft and target."""
    mavproxy = Path(sys.executable).with_name("mavproxy.py")
    if not mavproxy.exists():
        pytest.skip("mavproxy.py not installed (test extra)")
    mport = free_udp_port()
    mp = subprocess.Popen(
        [sys.executable, "-m", "muav_core.mavlink.dialect", "run", str(mavproxy),
         "--dialect=muav", f"--master=udpin:127.0.0.1:{mport}", "--non-interactive",
         "--state-basedir", str(tmp_path)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    team = MiniTeam(paper, f"udpout:127.0.0.1:{link.local_address[1]}", steps=10,
                    step_timeout_s=5.0)
    mirror = Mirror(open_link(f"udpout:127.0.0.1:{mport}", source_system=TARGET_SYSID,
                              source_component=1), paper.base.origin)
    try:
        time.sleep(2.0)  # MAVProxy binds its port
        team.start()
        _run_station(GroundStation(paper, RunOptions()), link, 10, 30.0, mirror=mirror)
        time.sleep(1.0)
    finally:
        team.close()
        link.close()
        mirror.link.close()
        mp.kill()
        out = mp.communicate(timeout=10)[0]
    for sysid in (1, 2, TARGET_SYSID):
        assert f"Detected vehicle {sysid}:1" in out, out[-2000:]


def test_muav_gcs_writes_its_tlog_as_it_goes(tmp_path: Path) -> None:
    """``muav gcs`` against the fleet in real time: the tlog grows while the run is on."""
    port = free_udp_port()
    out = tmp_path / "run"
    gcs = subprocess.Popen(
        [sys.executable, "-m", "muav.cli", "gcs", "--listen", f"udpin:127.0.0.1:{port}",
         "--duration", "5", "--out", str(out), "--no-figures", "--max-wall", "40"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 20.0
        # Until the station is up: its tlog exists (the argument check only probes the port).
        while time.monotonic() < deadline and not (out / "gcs.tlog").exists():
            time.sleep(0.1)
        with fleet_process(port, "realtime", duration_s=6.0, speedup=1.0):
            sizes = []
            for _ in range(3):
                time.sleep(1.2)
                tlog = out / "gcs.tlog"
                sizes.append(tlog.stat().st_size if tlog.exists() else 0)
            stdout, stderr = gcs.communicate(timeout=30)
    finally:
        if gcs.poll() is None:
            gcs.kill()
            gcs.wait()
    assert gcs.returncode == 0, stderr
    assert 0 < sizes[0] < sizes[1] < sizes[2], sizes  # flushed at least once a second
    assert "step=" in stderr and "1:GUIDED 2:GUIDED" in stderr  # the live status line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 5 and summary["clock"] == "realtime"


def test_a_realtime_team_s_tlog_replays_to_the_same_set_points(tmp_path: Path) -> None:
    """16 aircraft in real time (10x): the station hands each epoch's radar on first, and
    the tlog, which holds the order it saw, replays to every set-point it sent."""
    from ground_station.replay import check
    from muav.gcs_bench import team_scenario_toml
    from muav_core.mavlink.framing import TlogWriter
    from muav_core.sources import load_scenario

    path = tmp_path / "ring16.toml"
    path.write_text(team_scenario_toml(16))
    scenario = load_scenario(str(path))
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    port = link.local_address[1]
    fleet = Fleet(scenario, f"udpout:127.0.0.1:{port}",
                  FleetOptions(clock="realtime", speedup=10.0, duration_s=25.0))
    st = GroundStation(scenario, RunOptions())
    tlog = TlogWriter(tmp_path / "gcs.tlog")
    runner = StationRunner(st, [link], tlog=tlog)
    held = []
    flush = runner._flush_deferred

    def counting_flush(host_s: float, limit: int | None = None) -> None:
        held.append(len(runner._deferred))
        flush(host_s, limit)

    runner._flush_deferred = counting_flush  # type: ignore[method-assign]
    th = threading.Thread(target=fleet.run, daemon=True)
    try:
        th.start()
        res = runner.run(lambda s: s.counters.steps >= 20, max_wall_s=30.0)
        assert res.reason == "done", (res, st.status_line())
    finally:
        fleet.stop.set()
        th.join(5.0)
        fleet.close()
        link.close()
        tlog.close()
    assert sum(held) > 0  # telemetry of the epochs' bursts waited for their plans
    rep = check(tmp_path / "gcs.tlog", scenario, RunOptions())
    assert rep.mismatch is None
    assert len(rep.logged) == len(rep.recomputed) >= 16 * 19
