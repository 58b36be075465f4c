"""The emulated fleet end to end over UDP on 127.0.0.1 (and the in-memory bus), bounded runs."""

from __future__ import annotations

import itertools
import json
import logging
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from muav_core import measurement, vehicle
from muav_core.config import FleetConfig, paper_scenario
from muav_core.geometry import geodetic_to_ned, wrap_pi_scalar
from muav_core.mavlink import events as rx
from muav_core.mavlink import links, local_links, transport
from muav_core.mavlink import translate as tr
from sim_vehicles.fleet import Fleet, FleetOptions
from sim_vehicles.radar import RadarSynth
from tests.fleet_helpers import FleetThread, ScriptedGcs, pump

_bus = itertools.count()


def _policy(sysid: int, k: int, _m: object) -> float:
    """A deterministic, turning command sequence."""
    return math.radians((37.0 * k + 100.0 * sysid) % 360.0)


def _gcs() -> transport.Link:
    return links.open_link("udpin:127.0.0.1:0", 255, 190)


def test_cli_realtime_done_when() -> None:
    """The fleet as a user runs it: heartbeats, >= 9 Hz positions, radar, heading 90, NaN."""
    gcs = _gcs()
    port = gcs.local_address[1]
    env = dict(os.environ)
    proc = subprocess.Popen(
        [sys.executable, "-m", "muav.cli", "vehicles", "--scenario", "paper", "--gcs",
         f"udpout:127.0.0.1:{port}", "--clock", "realtime", "--duration", "60", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        hb: set[int] = set()
        gpi: dict[int, list[float]] = {1: [], 2: []}
        radar: list[tr.RadarMeasurement] = []

        def on(m: object) -> None:
            typ = m.get_type()  # type: ignore[attr-defined]
            sid = m.get_srcSystem()  # type: ignore[attr-defined]
            if typ == "HEARTBEAT":
                if sid not in hb:  # the fleet starts its clock once it hears us
                    gcs.send(tr.gcs_heartbeat_msg())
                hb.add(sid)
            elif typ == "GLOBAL_POSITION_INT":
                gpi[sid].append(time.monotonic())
            elif typ == "MUAV_RADAR_MEASUREMENT":
                radar.append(tr.radar_from_msg(m))

        # Within 3 s of launch (the process start-up included): both aircraft and radar.
        assert pump(gcs, lambda: hb == {1, 2} and len(radar) >= 2, 3.0, on)
        pump(gcs, lambda: min(len(v) for v in gpi.values()) >= 21, 3.0, on)
        for sid in (1, 2):
            ts = gpi[sid][:21]
            assert len(ts) == 21
            rate_hz = (len(ts) - 1) / (ts[-1] - ts[0])
            assert rate_hz >= 9.0, (sid, rate_hz)
        assert {m.receiver_id for m in radar} == {1, 2}

        # Heading 90 for sysid 2: accepted, VFR_HUD reaches 90 +- 2 within eq. 3's time.
        acks: list[tuple[int, int]] = []
        hud: list[tuple[float, int]] = []

        def on2(m: object) -> None:
            typ = m.get_type()  # type: ignore[attr-defined]
            if typ == "COMMAND_ACK":
                acks.append((m.get_srcSystem(), m.result))  # type: ignore[attr-defined]
            elif typ == "VFR_HUD" and m.get_srcSystem() == 2:  # type: ignore[attr-defined]
                hud.append((time.monotonic(), m.heading))  # type: ignore[attr-defined]

        gcs.send(tr.heading_command_long(2, math.radians(90.0), 10.0))
        t_cmd = time.monotonic()
        t_pred = vehicle.time_to_within(0.0, math.radians(90.0), 1.0, math.radians(2.0))
        reached = pump(gcs, lambda: bool(hud) and abs(hud[-1][1] - 90) <= 2, t_pred + 1.5, on2)
        assert (2, tr.RESULT_ACCEPTED) in acks
        assert reached, hud[-5:]
        t_reach = hud[-1][0] - t_cmd
        assert t_reach <= t_pred + 1.0  # + network, the 10 Hz stream and VFR_HUD's integer degrees
        assert t_reach >= t_pred - 1.0  # not faster than eq. 3 allows

        # A NaN heading is not accepted and the aircraft keeps flying.
        acks.clear()
        nan_cmd = tr.command_long(2, tr.CMD_GUIDED_CHANGE_HEADING, (1.0, math.nan, 10.0))
        gcs.send(nan_cmd)
        n_before = len(gpi[2])
        pump(gcs, lambda: bool(acks) and len(gpi[2]) > n_before + 5, 3.0,
             lambda m: (on(m), on2(m)))  # fmt: skip
        assert acks and all(r != tr.RESULT_ACCEPTED for _, r in acks)
        assert len(gpi[2]) > n_before + 5
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        gcs.close()
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["aircraft"]["2"]["accepted"] == 1
    assert summary["aircraft"]["2"]["non_finite"] == 1


def test_radar_agrees_with_telemetry_within_noise() -> None:
    sc = paper_scenario()
    gcs = _gcs()
    fleet = Fleet(sc, f"udpout:127.0.0.1:{gcs.local_address[1]}",
                  FleetOptions(speedup=20.0, duration_s=80.0, seed=7))  # fmt: skip
    radar: list[tuple[int, object]] = []
    pos: dict[tuple[int, int], tuple[float, float, float, float]] = {}  # n, e, vn, ve

    def on(m: object) -> None:
        typ = m.get_type()  # type: ignore[attr-defined]
        if typ == "HEARTBEAT" and not radar:
            gcs.send(tr.gcs_heartbeat_msg())  # the fleet starts its clock once it hears us
        if typ == "MUAV_RADAR_MEASUREMENT":
            radar.append((m.get_srcSystem(), m))  # type: ignore[attr-defined]
        elif typ == "GLOBAL_POSITION_INT":
            gp = rx.event_from_msg(m)
            assert isinstance(gp, rx.PositionEvent)
            n, e, _d = geodetic_to_ned(gp.lat_deg, gp.lon_deg, gp.alt_m, sc.base.origin)
            pos[(gp.sysid, m.time_boot_ms)] = (n, e, gp.vn_mps, gp.ve_mps)  # type: ignore[attr-defined]

    with FleetThread(fleet):
        pump(gcs, lambda: len(radar) >= 120, 8.0, on)
    gcs.close()
    assert len(radar) >= 100
    truth = RadarSynth(sc, 7).truth
    z = []
    for sid, m in radar:
        meas = tr.radar_from_msg(m)
        rx_state = pos.get((sid, int(round(meas.t_s * 1000))))
        if rx_state is None:
            continue
        n, e, vn, ve = rx_state
        # The measurement's own receiver state agrees with the telemetry (degE7 ~ 1 cm).
        assert math.hypot(n - meas.rx_north_m, e - meas.rx_east_m) < 0.03
        r, rdot = measurement.predict(truth.at(meas.t_s), [[n, e]], [[vn, ve]])
        z.append(((meas.range_m - r[0]) / meas.range_std_m,
                  (meas.range_rate_mps - rdot[0]) / meas.range_rate_std_mps))  # fmt: skip
    za = np.array(z)
    assert len(za) >= 80
    assert np.all(np.abs(za) < 5.0)
    assert 0.6 < za[:, 0].std() < 1.5 and 0.6 < za[:, 1].std() < 1.5
    assert abs(za.mean()) < 0.4


def _lockstep_run(seed: int, steps: int, url: str | None = None, **opts: object):
    sc = paper_scenario()
    gcs = links.open_link(url, 255, 190) if url else _gcs()
    fleet_url = url if url else f"udpout:127.0.0.1:{gcs.local_address[1]}"
    fleet = Fleet(sc, fleet_url, FleetOptions(clock="lockstep", seed=seed, duration_s=steps * 1.0,
                                              start_timeout_s=10.0, **opts))  # type: ignore[arg-type]
    g = ScriptedGcs(gcs, 2, sc.dt_s, _policy)
    with FleetThread(fleet) as ft:
        assert g.run(steps, 30.0)
        ft.join(10.0)
    gcs.close()
    return fleet, g


def test_lockstep_repeats_exactly_over_udp() -> None:
    f1, g1 = _lockstep_run(3, 25)
    f2, g2 = _lockstep_run(3, 25)
    assert f1.report.lockstep_timeouts == 0 == f2.report.lockstep_timeouts
    key = lambda r: (r[0], r[1])  # noqa: E731
    # Sequence numbers differ with the traffic interleaving; payloads must not.
    p1 = [(k, s, b[10:-2]) for k, s, b in sorted(g1.radar, key=key)]
    p2 = [(k, s, b[10:-2]) for k, s, b in sorted(g2.radar, key=key)]
    assert len(p1) == 50 and p1 == p2
    _, g3 = _lockstep_run(4, 25)
    assert [b for *_, b in sorted(g3.radar, key=key)] != [b for *_, b in p1]


def test_lockstep_chain_matches_in_process_bit_for_bit(tmp_path) -> None:
    steps = 30
    tlog = tmp_path / "fleet.tlog"
    fleet, g = _lockstep_run(0, steps, url=f"mem:fleet-{os.getpid()}-{next(_bus)}",
                             record_states=True, tlog_path=str(tlog))  # fmt: skip
    # The tlog is stamped with vehicle time (lockstep: UNIX epoch unknown = 0).
    recs = list(local_links.read_tlog(tlog))
    sent_radar = [(t, m.time_usec) for t, sent, m in recs
                  if sent and m.get_type() == "MUAV_RADAR_MEASUREMENT"]  # fmt: skip
    assert len(sent_radar) == 2 * steps and all(t == tu for t, tu in sent_radar)
    assert any(not sent and m.get_type() == "MUAV_STEP" for _, sent, m in recs)
    sc = paper_scenario()
    synth = RadarSynth(sc, 0, steps * 1.0)
    states = [vehicle.VehicleState(v.north_m, v.east_m, wrap_pi_scalar(math.radians(v.heading_deg)),
                                   v.speed_mps) for v in sc.vehicles]  # fmt: skip
    hist = {(r.k, r.sysid): r for r in fleet.history}
    got = {(tr.usec_to_step(tr.t_to_usec(m.t_s), 1.0), m.receiver_id): m for m in g.measurements}
    for k in range(steps):
        for i, v in enumerate(sc.vehicles):
            sid = i + 1
            assert hist[(k, sid)].state == states[i], (k, sid)  # bit for bit
            want = synth.measure(k * 1.0, sid, states[i])
            m = got[(k, sid)]
            assert (m.rx_north_m, m.rx_east_m, m.rx_vn_mps, m.rx_ve_mps) == (
                want.rx_north_m, want.rx_east_m, want.rx_vn_mps, want.rx_ve_mps)
            assert abs(m.range_m - want.range_m) <= math.ulp(want.range_m)
            assert abs(m.range_rate_mps - want.range_rate_mps) <= math.ulp(want.range_rate_mps)
            cmd = vehicle.command_on_wire(_policy(sid, k, None))
            states[i] = vehicle.advance(states[i], cmd, v.alpha_psi, sc.dt_s)


def test_lockstep_timeout_holds_last_command() -> None:
    sc = paper_scenario()
    gcs = _gcs()
    fleet = Fleet(sc, f"udpout:127.0.0.1:{gcs.local_address[1]}",
                  FleetOptions(clock="lockstep", duration_s=4.0, lockstep_timeout_s=0.2,
                               start_timeout_s=10.0, record_states=True))  # fmt: skip
    seen: set[tuple[int, int]] = set()  # (sysid, epoch): sysid 2's radar comes twice

    def on(m: object) -> None:
        if m.get_type() == "HEARTBEAT":  # type: ignore[attr-defined]
            gcs.send(tr.gcs_heartbeat_msg())
        if m.get_type() == "MUAV_RADAR_MEASUREMENT":  # type: ignore[attr-defined]
            seen.add((m.get_srcSystem(), m.time_usec))  # type: ignore[attr-defined]
            if m.get_srcSystem() == 1:  # type: ignore[attr-defined]
                gcs.send(tr.step_msg(1, m.time_usec))  # type: ignore[attr-defined]

    with FleetThread(fleet) as ft:
        pump(gcs, lambda: len(seen) >= 8, 10.0, on)
        ft.join(5.0)
    gcs.close()
    assert fleet.report.lockstep_timeouts == 4  # sysid 2, every step
    h0 = sc.vehicles[1].heading_deg
    assert all(r.segments == ((0.0, math.radians(h0)),) for r in fleet.history if r.sysid == 2)


def test_lockstep_resends_an_epochs_radar_that_got_no_step() -> None:
    # The first datagram lost (a router that started the world before it forwarded
    # anything): the radar comes again every fifth of the timeout, and the step goes on.
    sc = paper_scenario()
    gcs = _gcs()
    fleet = Fleet(sc, f"udpout:127.0.0.1:{gcs.local_address[1]}",
                  FleetOptions(clock="lockstep", duration_s=3.0, lockstep_timeout_s=1.0,
                               start_timeout_s=10.0))  # fmt: skip
    got: list[tuple[int, int]] = []

    def on(m: object) -> None:
        if m.get_type() == "HEARTBEAT":  # type: ignore[attr-defined]
            gcs.send(tr.gcs_heartbeat_msg())
        if m.get_type() == "MUAV_RADAR_MEASUREMENT":  # type: ignore[attr-defined]
            sysid, usec = m.get_srcSystem(), m.time_usec  # type: ignore[attr-defined]
            got.append((sysid, usec))
            if got.count((sysid, usec)) == 2 or usec > 0:  # epoch 0: only its second copy
                gcs.send(tr.step_msg(sysid, usec))

    with FleetThread(fleet) as ft:
        pump(gcs, lambda: len(set(got)) >= 6, 10.0, on)
        ft.join(5.0)
    gcs.close()
    assert fleet.report.lockstep_timeouts == 0
    assert fleet.report.lockstep_resends == 2  # each aircraft's epoch 0, until answered
    assert sorted(got) == sorted([(1, 0), (2, 0)] * 2 + [(s, k * 1_000_000) for k in (1, 2)
                                                          for s in (1, 2)])  # fmt: skip


def test_bad_input_is_counted_and_visible(caplog: pytest.LogCaptureFixture) -> None:
    sc = paper_scenario()
    gcs = _gcs()
    fleet = Fleet(sc, f"udpout:127.0.0.1:{gcs.local_address[1]}",
                  FleetOptions(speedup=10.0, duration_s=200.0))  # fmt: skip
    good = bytes(tr.heading_command_long(1, 1.0, 10.0).pack(tr.mav.MAVLink(None, 255, 190)))
    bad_crc = bytearray(good)
    bad_crc[-2] ^= 0x55
    unknown = bytearray(good)
    unknown[7:10] = (60500).to_bytes(3, "little")
    status: list[rx.SysStatusEvent] = []
    texts: list[str] = []
    gpi_after: list[int] = []

    def on(m: object) -> None:
        typ = m.get_type()  # type: ignore[attr-defined]
        if typ == "HEARTBEAT":  # a live ground station: the clock starts, no failsafe
            gcs.send(tr.gcs_heartbeat_msg())
        if m.get_srcSystem() != 1:  # type: ignore[attr-defined]
            return
        if typ == "SYS_STATUS":
            ev = rx.event_from_msg(m)
            assert isinstance(ev, rx.SysStatusEvent)
            status.append(ev)
        elif typ == "STATUSTEXT":
            texts.append(rx.event_from_msg(m).text)
        elif typ == "GLOBAL_POSITION_INT" and texts:
            gpi_after.append(1)

    caplog.set_level(logging.WARNING, logger="muav.vehicles")
    with FleetThread(fleet):
        assert pump(gcs, lambda: bool(status), 3.0, on)
        for junk in (b"\x00" * 50, bytes(bad_crc), bytes(unknown), good[:-5],
                     os.urandom(300), b"\xfd\xff" + b"\x00" * 20):
            gcs.send_bytes(junk, 1)
        nan = tr.command_long(1, tr.CMD_GUIDED_CHANGE_HEADING, (1.0, math.inf, 10.0))
        gcs.send(nan)
        assert pump(gcs, lambda: bool(status) and status[-1].errors_count[0] >= 1
                    and status[-1].errors_count[3] >= 1, 3.0, on)  # fmt: skip
        gcs.send(tr.request_message_command(1, 253))
        assert pump(gcs, lambda: len(gpi_after) > 10, 4.0, on)  # still flying afterwards
        pump(gcs, lambda: any("bad input" in r.message for r in caplog.records), 2.0, on)
    gcs.close()
    s = status[-1]
    assert s.errors_count[0] >= 1  # bad CRC
    assert s.errors_count[1] >= 1  # unknown id
    assert s.errors_count[2] >= 1  # truncated
    assert s.errors_comm >= 3
    assert any(t.startswith("rx bad crc") for t in texts)
    assert any("bad input" in r.message for r in caplog.records)


def test_gcs_failsafe_over_udp() -> None:
    sc = paper_scenario().replace(fleet=FleetConfig(gcs_timeout_s=2.0))
    gcs = _gcs()
    fleet = Fleet(sc, f"udpout:127.0.0.1:{gcs.local_address[1]}",
                  FleetOptions(speedup=10.0, duration_s=100.0))  # fmt: skip
    modes: dict[int, int] = {}
    texts: list[tuple[int, str]] = []

    def on(m: object) -> None:
        typ = m.get_type()  # type: ignore[attr-defined]
        if typ == "HEARTBEAT":
            modes[m.get_srcSystem()] = m.custom_mode  # type: ignore[attr-defined]
        elif typ == "STATUSTEXT":
            texts.append((m.get_srcSystem(), rx.event_from_msg(m).text))  # type: ignore[attr-defined]

    with FleetThread(fleet):
        assert pump(gcs, lambda: len(gcs.peers) == 2, 3.0, on)
        time.sleep(0.5)  # no GCS heartbeat yet: the failsafe is not armed
        assert modes == {1: 15, 2: 15}
        gcs.send(tr.gcs_heartbeat_msg())  # one heartbeat arms it, then silence
        t0 = time.monotonic()
        assert pump(gcs, lambda: modes.get(1) == 12 and modes.get(2) == 12, 3.0, on)
        assert time.monotonic() - t0 >= 0.15  # 2 s of vehicle time at 10x
    gcs.close()
    assert {sid for sid, t in texts if "GCS" in t} == {1, 2}


def test_bench_smoke() -> None:
    from muav.fleet_bench import run_bench

    r = run_bench(4, 2.0, warmup_s=2.5)
    assert r["aircraft"] == 4
    assert float(r["gpi_hz_min"]) >= 9.0  # type: ignore[arg-type]
    assert float(r["radar_hz_min"]) >= 0.5  # type: ignore[arg-type]
    # CPU is counted in 10 ms clock ticks: 2 s of 4 aircraft may take less than one tick.
    assert 0.0 <= float(r["fleet_cpu_pct_of_one_core"]) < 100.0  # type: ignore[arg-type]


def _two_free_consecutive_udp_ports() -> int:
    import socket

    for _ in range(50):
        a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        a.bind(("127.0.0.1", 0))
        p = a.getsockname()[1]
        b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            b.bind(("127.0.0.1", p + 1))
        except OSError:
            continue
        finally:
            a.close()
            b.close()
        return int(p)
    raise RuntimeError("no two consecutive free UDP ports")


def test_udpin_fleet_listens_one_port_per_aircraft() -> None:
    base = _two_free_consecutive_udp_ports()
    fleet = Fleet(paper_scenario(), f"udpin:127.0.0.1:{base}", FleetOptions(duration_s=60.0))
    with FleetThread(fleet):
        outs = [links.open_link(f"udpout:127.0.0.1:{base + i}") for i in range(2)]
        try:
            for sid, out in enumerate(outs, start=1):
                got: set[int] = set()
                out.send(tr.gcs_heartbeat_msg())  # like SITL, it answers once it hears us
                assert pump(out, lambda g=got: bool(g), 3.0,
                            lambda m, g=got: g.add(m.get_srcSystem()))  # fmt: skip
                assert got == {sid}
        finally:
            for out in outs:
                out.close()


# ------------------------------------------------------------------ the start race

_RACE_S = 30  # vehicle seconds: 1.5 s of wall time at 20x


def _fleet_cli(port: int, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "muav.cli", "vehicles", "--scenario", "paper", "--gcs",
         f"udpout:127.0.0.1:{port}", "--clock", "realtime", "--speedup", "20",
         "--duration", str(_RACE_S), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _gcs_cli(port: int, out: str, duration_s: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "muav.cli", "gcs", "--listen", f"udpin:127.0.0.1:{port}",
         "--scenario", "paper", "--duration", f"{duration_s:g}", "--out", out, "--no-figures",
         "--quiet", "--idle-timeout", "5", "--max-wall", "60"],
        capture_output=True, text=True, timeout=90,
    )  # fmt: skip


def _finish(proc: subprocess.Popen[str]) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


def _summary(out: str) -> dict:
    with open(os.path.join(out, "summary.json")) as f:
        return dict(json.load(f))


def test_fleet_started_first_waits_for_its_ground_station(tmp_path) -> None:
    """Fleet first, station 3 s later (60 s of vehicle time at 20x): every step planned."""
    from tests.gcs_helpers import free_udp_port

    port = free_udp_port()
    fleet = _fleet_cli(port)
    try:
        time.sleep(3.0)  # without the wait the fleet would have flown its whole run by now
        assert fleet.poll() is None
        gcs = _gcs_cli(port, str(tmp_path / "gcs"), _RACE_S)
    finally:
        code, out, err = _finish(fleet)
    assert gcs.returncode == 0, gcs.stderr[-2000:]
    summary = _summary(str(tmp_path / "gcs"))
    assert summary["steps"] == _RACE_S and summary["ended"] == "done"
    assert code == 0, err
    assert f"waiting for the ground station on udpout:127.0.0.1:{port}" in err
    assert err.count("waiting for the ground station") == 1  # one line, not one a second
    report = json.loads(out.strip().splitlines()[-1])
    assert report["steps"] == _RACE_S + 1 and report["t_end_s"] == _RACE_S  # epochs 0..30


def test_station_started_first_plans_up_to_the_fleets_last_epoch(tmp_path) -> None:
    """Station first: it plans the fleet's last epoch (t = duration) too, then ends 'done'."""
    from tests.gcs_helpers import free_udp_port

    port = free_udp_port()
    gcs_proc = subprocess.Popen(
        [sys.executable, "-m", "muav.cli", "gcs", "--listen", f"udpin:127.0.0.1:{port}",
         "--scenario", "paper", "--duration", str(_RACE_S + 1), "--out", str(tmp_path / "gcs"),
         "--no-figures", "--quiet", "--idle-timeout", "5", "--max-wall", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    fleet = None
    try:
        time.sleep(1.0)  # it binds its port
        fleet = _fleet_cli(port)
        gcs_code, _, gcs_err = _finish(gcs_proc)
    finally:
        if gcs_proc.poll() is None:
            gcs_proc.kill()
        code, _, err = _finish(fleet) if fleet is not None else (0, "", "")
    assert gcs_code == 0, gcs_err[-2000:]
    summary = _summary(str(tmp_path / "gcs"))
    # Epochs 0..30 of a 30 s fleet: exactly the 31 steps asked for, not "no traffic".
    assert summary["steps"] == _RACE_S + 1 and summary["ended"] == "done"
    assert code == 0, err


def test_no_wait_gcs_starts_at_once_and_start_timeout_fails_clearly() -> None:
    from tests.gcs_helpers import free_udp_port

    port = free_udp_port()  # nobody listens there
    code, out, err = _finish(_fleet_cli(port, "--no-wait-gcs", "--quiet"))
    assert json.loads(out.strip().splitlines()[-1])["steps"] == _RACE_S + 1  # flew alone
    assert code == 1  # ... which is not what a fleet is for: it says so
    last = err.strip().splitlines()[-1]
    assert last.startswith("muav vehicles: nothing received from the ground station in "), last
    assert f" s on udpout:127.0.0.1:{port} (is it running and sending here?)" in last
    code, out, err = _finish(_fleet_cli(port, "--start-timeout", "1", "--quiet"))
    assert code == 1  # it ran and failed (README, exit codes): no "error:", that is bad input
    assert err.strip().splitlines()[-1] == (
        f"muav vehicles: nothing received from the ground station in 1 s on "
        f"udpout:127.0.0.1:{port} (is it running and sending here?); gave up after "
        "--start-timeout 1 s"
    )
    assert json.loads(out.strip().splitlines()[-1])["steps"] == 0


def test_realtime_fleet_ends_when_its_station_goes_silent() -> None:
    url = f"mem:lost-{os.getpid()}-{next(_bus)}"
    gcs = links.open_link(url, 255, 190)
    fleet = Fleet(paper_scenario(), url, FleetOptions(clock="realtime", duration_s=600.0,
                                                      start_timeout_s=5.0,
                                                      gcs_lost_timeout_s=0.5))  # fmt: skip
    try:
        gcs.send(tr.gcs_heartbeat_msg())  # heard once, then never again
        t0 = time.monotonic()
        with FleetThread(fleet) as ft:
            ft.join(5.0)
            wall_s = time.monotonic() - t0
    finally:
        gcs.close()
    rep = fleet.report
    assert rep.started and wall_s < 2.0, wall_s  # not the 5 s join, nor the 600 s duration
    assert rep.failure == (f"nothing received from the ground station in 0.5 s on {url} since "
                           "vehicle t = 0.0 s (it stopped, or the link is down)")  # fmt: skip
