"""The live page's message adapter and server (``ground_station.web``), without a browser.

A ground station is fed one real lockstep epoch (two aircraft, as in test_gcs_loop);
the messages built from it are checked against its record and the planner; the
server is started on a free loopback port and read with aiohttp's client. Cost:
about 2 s (two ``muav`` processes for the command-line errors).
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from gcs_helpers import Wire, radar_msg

from ground_station.loop import GroundStation, RunOptions
from ground_station.web import WebError, WebFeed, WebServer, parse_web_address, replay_pacer
from ground_station.webstate import (
    CHI2_95_2DOF,
    CURVE_RESOLUTION,
    SCHEMA,
    cost_curves,
    curve_values,
    ellipse95,
    hello_message,
    parse_select,
    select_costs,
)
from muav_core import simulate, vehicle, world
from muav_core.config import Scenario, from_toml
from muav_core.mavlink import translate as tr
from muav_core.mavlink.framing import TlogWriter
from muav_core.mavlink.links import open_link
from muav_core.planners import ml_minimiser

P1 = (1500.0, 50.0, 10.0, 0.0)
P2 = (-2000.0, -2000.0, 10.0, 0.0)
SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture
def station(paper: Scenario) -> GroundStation:
    """A station that planned epoch 0 of the paper scenario from two aircraft."""
    truth = world.make_truth(paper, 0)
    st = GroundStation(paper, RunOptions(), truth=truth)
    wire = Wire()
    st.receive(wire.from_(1, radar_msg(paper, 1, 0, *P1, truth=truth)), None, 0.0)
    st.receive(wire.from_(2, radar_msg(paper, 2, 0, *P2, truth=truth)), None, 0.0)
    assert len(st.records) == 1
    return st


@pytest.mark.parametrize(
    ("text", "expected"),
    [("8080", ("127.0.0.1", 8080)), (":8080", ("127.0.0.1", 8080)),
     ("0.0.0.0:80", ("0.0.0.0", 80)), ("[::1]:9000", ("::1", 9000)),
     ("localhost:0", ("localhost", 0))],
)  # fmt: skip
def test_web_address_defaults_to_loopback(text: str, expected: tuple[str, int]) -> None:
    assert parse_web_address(text) == expected


@pytest.mark.parametrize("text", ["", "host:80", "127.0.0.1:http", "127.0.0.1:70000",
                                  "[::1]9000", "1.2.3:80"])  # fmt: skip
def test_bad_web_address_is_refused(text: str) -> None:
    with pytest.raises(ValueError):
        parse_web_address(text)


def test_ellipse95_axes_and_orientation() -> None:
    P = np.diag([9.0, 4.0, 1.0, 1.0])  # north variance larger: major axis north (0 rad)
    e = ellipse95(P)
    # Axes to 5 significant digits, the orientation to 1e-4 rad (what a screen shows).
    assert e["semi_major_m"] == pytest.approx(math.sqrt(CHI2_95_2DOF * 9.0), rel=5e-5)
    assert e["semi_minor_m"] == pytest.approx(math.sqrt(CHI2_95_2DOF * 4.0), rel=5e-5)
    assert e["orientation_rad"] == pytest.approx(0.0, abs=5e-5)
    a = math.radians(30.0)  # major axis 30 degrees east of north
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    P2 = np.eye(4)
    P2[:2, :2] = R @ np.diag([25.0, 1.0]) @ R.T
    e2 = ellipse95(P2)
    assert e2["orientation_rad"] == pytest.approx(a, abs=5e-5)
    assert e2["semi_major_m"] == pytest.approx(math.sqrt(CHI2_95_2DOF * 25.0), rel=5e-5)
    small = ellipse95(np.diag([1e-6, 4e-6, 1.0, 1.0]))  # millimetres: still 5 digits, not 0
    assert small["semi_major_m"] == pytest.approx(math.sqrt(CHI2_95_2DOF * 4e-6), rel=5e-5)
    assert small["orientation_rad"] == pytest.approx(math.pi / 2, abs=5e-5)


def test_curve_values_keep_the_shape_a_plot_shows() -> None:
    # One aircraft's share of a 64-aircraft criterion: a range of 2e-4 on a level of 0.72.
    psi = np.arange(72) * (2 * math.pi / 72)
    exact = 0.72 + 1e-4 * np.cos(psi + 0.3) + 1e-6 * np.cos(2 * psi)
    got = np.array(curve_values(exact))
    span = float(exact.max() - exact.min())
    assert np.max(np.abs(got - exact)) <= 0.5 * CURVE_RESOLUTION * span
    assert int(np.argmin(got)) == int(np.argmin(exact))
    assert len(json.dumps(curve_values(exact))) < 0.7 * len(json.dumps(exact.tolist()))
    # Large values: the same relative resolution, rounded to whole units.
    big = 3.2e7 + 4e5 * np.cos(psi)
    assert np.max(np.abs(np.array(curve_values(big)) - big)) <= 0.5 * CURVE_RESOLUTION * 8e5
    flat = curve_values(np.full(4, 21.123456789))
    assert flat == [21.12346] * 4  # no range: 6 significant digits of the level
    assert curve_values([1.0, math.nan, 3.0]) == [1.0, None, 3.0]
    assert curve_values([math.inf]) == [None]


def test_cost_curves_are_what_the_ml_planner_sampled(station: GroundStation) -> None:
    rec = station.records[0]
    cc = cost_curves(rec, station.scenario, "trace", "ml")
    assert len(cc["heading_grid_rad"]) == 72
    for i, a in enumerate(cc["aircraft"]):
        assert a["sysid"] == rec.receiver_ids[i]
        J = np.array(a["samples"]["value"])
        # The page's samples give the planner's command back through eq. 17.
        psi = float(ml_minimiser(J[:, None], np.array([a["held_rad"]]))[0])
        assert psi == pytest.approx(float(rec.cmd_heading_rad[i]), abs=1e-9)
        assert a["chosen_rad"] == pytest.approx(float(rec.cmd_heading_rad[i]), abs=1e-6)
        # The samples lie on the curve (grid points 0, 90, 180, 270 degrees), which is
        # rounded to CURVE_RESOLUTION of its range; the samples are exact.
        curve = np.array(a["value"])
        np.testing.assert_allclose(curve[[0, 18, 36, 54]], J, rtol=0, atol=0.5 * CURVE_RESOLUTION
                                   * float(curve.max() - curve.min()) * (1 + 1e-9))  # fmt: skip
        # The fit is eq. 17's: its minimiser pi - theta is the command, and it misses the
        # four samples only by their second harmonic (+h, -h, +h, -h).
        f = a["fit"]
        t = np.array(a["samples"]["heading_rad"])
        fitted = f["alpha"] * np.cos(t + f["theta_rad"]) + f["beta"]
        h = (J[0] - J[1] + J[2] - J[3]) / 4.0
        np.testing.assert_allclose(J - fitted, [h, -h, h, -h], atol=1e-9 * abs(f["beta"]))
        assert math.remainder(math.pi - f["theta_rad"] - psi, 2 * math.pi) == pytest.approx(
            0.0, abs=1e-5)
        assert a["chosen_value"] <= curve.max() and a["chosen_value"] >= curve.min() - 1e-6
    assert cc["sysids"] == [a["sysid"] for a in cc["aircraft"]] == list(rec.receiver_ids)
    info = cost_curves(rec, station.scenario, "info", "ml")
    assert all(a["fit"] is None for a in info["aircraft"])  # ML fits det J there, not its log
    assert cost_curves(rec, station.scenario, "trace", "brute")["aircraft"][0]["samples"] is None


def test_state_message_describes_the_station(station: GroundStation) -> None:
    rec = station.records[0]
    feed = WebFeed(None, [])
    feed.publish(station, 10.0)
    snap, steps = feed.sent[-1]
    text = json.dumps(snap, allow_nan=False)  # valid JSON: no NaN anywhere
    assert json.loads(text)["schema"] == SCHEMA and snap["type"] == "state"
    assert [a["sysid"] for a in snap["aircraft"]] == [1, 2]
    # What is only drawn is rounded: positions to 0.01 m, angles to 1e-4 rad, P to 6 digits.
    a1 = snap["aircraft"][0]
    assert a1["north_m"] == round(float(rec.uav_pos_m[0, 0]), 2)
    assert a1["cmd_heading_rad"] == round(float(rec.cmd_heading_rad[0]), 4)
    est = snap["estimate"]
    assert est["k"] == 0 and est["north_m"] == round(float(rec.x[0]), 2)
    np.testing.assert_allclose(est["P"], rec.P, rtol=5e-6, atol=0)
    assert est["ellipse95"] == ellipse95(rec.P)
    assert est["truth"]["north_m"] == round(float(rec.truth[0]), 2)
    assert snap["cost_curves"]["k"] == 0 and len(snap["cost_curves"]["aircraft"]) == 2
    assert [s["k"] for s in steps] == [0]
    assert steps[0]["criterion"] == rec.cost  # exact: the page's series is steps.csv's cost
    assert steps[0]["uav"]["heading_rad"] == [round(float(h), 4) for h in rec.uav_heading_rad]
    assert steps[0]["est"][:2] == [round(float(v), 2) for v in rec.x[:2]]
    assert steps[0]["uav"]["sysid"] == [1, 2]
    hello = hello_message(station.scenario, "ml", "trace", "demo", True, 4.0)
    assert hello["criterion_better"] == "lower" and hello["schema"] == SCHEMA


@pytest.mark.parametrize("url", ["udpin:127.0.0.1:0", "tcpin:127.0.0.1:0"])
def test_links_show_the_port_in_use(station: GroundStation, url: str) -> None:
    # A listening link opened on port 0 is shown with the port it bound (where a peer must
    # send), not with 0. Nothing is sent or received: the sockets are only bound, on loopback.
    lk = open_link(url)
    try:
        bound = lk.local_address
        assert bound is not None and bound[1] != 0
        feed = WebFeed(None, [lk])
        feed.publish(station, 10.0)
        snap, _ = feed.sent[-1]
        assert snap["links"][0]["url"] == f"{url.split(':')[0]}:127.0.0.1:{bound[1]}"
    finally:
        lk.close()


def test_links_to_a_peer_keep_their_url(station: GroundStation) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:  # bound, never read
        peer.bind(("127.0.0.1", 0))
        url = f"udpout:127.0.0.1:{peer.getsockname()[1]}"
        lk = open_link(url)
        try:
            feed = WebFeed(None, [lk])
            feed.publish(station, 10.0)
            assert feed.sent[-1][0]["links"][0]["url"] == url  # the peer's port, not ours
        finally:
            lk.close()


def test_feed_is_coalesced_and_sends_each_step_once(paper: Scenario) -> None:
    truth = world.make_truth(paper, 0)
    st = GroundStation(paper, RunOptions(), truth=truth)
    wire = Wire()
    feed = WebFeed(None, [], rate_hz=4.0)
    pos = {1: P1, 2: P2}
    host_s = 0.0
    for k in range(40):  # 40 epochs in 1 s of host time: 4-5 snapshots, not 40
        for sysid in (1, 2):
            n, e, vn, ve = pos[sysid]
            m = radar_msg(paper, sysid, k, n + vn * k, e, vn, ve, truth=truth)
            st.receive(wire.from_(sysid, m), None, host_s)
        host_s += 0.025
        feed.update(st, host_s)
    assert len(st.records) == 40
    assert 4 <= len(feed.sent) <= 5
    ks = [s["k"] for _snap, steps in feed.sent for s in steps]
    feed.publish(st, host_s)
    ks += [s["k"] for s in feed.sent[-1][1]]
    assert ks == list(range(40))


def test_replay_pacer_keeps_the_log_timing_over_speed(station: GroundStation) -> None:
    now = [100.0]
    slept: list[float] = []

    def sleep(s: float) -> None:
        slept.append(s)
        now[0] += s

    feed = WebFeed(None, [], rate_hz=4.0)
    before = replay_pacer(feed, speed=2.0, sleep=sleep, monotonic=lambda: now[0])
    for t_us in (5_000_000, 5_000_000, 6_000_000, 9_000_000):
        before(t_us, station)
    assert now[0] == pytest.approx(100.0 + 4.0 / 2.0)  # 4 s of log at x2
    assert max(slept) <= 0.25 + 1e-12  # slept in slices: the page kept its rate
    assert len(feed.sent) >= 8


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_server_streams_hello_state_and_end(station: GroundStation) -> None:
    aiohttp = pytest.importorskip("aiohttp")
    hello = hello_message(station.scenario, "ml", "trace", "gcs", True, 4.0)
    server = WebServer("127.0.0.1", 0, hello)
    server.start()
    try:
        assert server.port > 0
        feed = WebFeed(server, [])
        feed.publish(station, 1.0)

        async def read() -> list[dict[str, object]]:
            async with aiohttp.ClientSession() as s:
                async with s.get(server.url) as r:
                    assert r.status == 200 and "muav" in await r.text()
                async with s.get(server.url + "static/app.js") as r:
                    assert r.status == 200
                async with s.ws_connect(server.url + "ws") as ws:
                    got = [json.loads((await ws.receive(timeout=5)).data) for _ in range(2)]
                    server.finish("done")
                    got.append(json.loads((await ws.receive(timeout=5)).data))
                    return got

        msgs = asyncio.run(read())
        assert [m["type"] for m in msgs] == ["hello", "state", "end"]
        assert all(m["schema"] == SCHEMA for m in msgs)
        assert msgs[1]["first_k"] == 0 and len(msgs[1]["steps"]) == 1  # type: ignore[arg-type]
        # A second server on the same port is refused with one line.
        other = WebServer("127.0.0.1", server.port, hello)
        with pytest.raises(WebError, match="port already in use"):
            other.start()
    finally:
        server.close(linger_s=0.0)


@pytest.mark.parametrize(
    ("text", "expected"),
    [('{"type": "select", "cost_sysids": [3, 1]}', {1, 3}),
     ('{"schema": "muav.web/1", "type": "select", "cost_sysids": []}', set()),
     ('{"type": "select", "cost_sysids": null}', None)],
)  # fmt: skip
def test_select_message(text: str, expected: set[int] | None) -> None:
    assert parse_select(text) == expected


@pytest.mark.parametrize("text", ["", "[1]", '{"type": "hello"}', '{"type": "select"}',
                                  '{"type": "select", "cost_sysids": "1"}',
                                  '{"type": "select", "cost_sysids": [1.5]}',
                                  '{"type": "select", "cost_sysids": [true]}'])  # fmt: skip
def test_malformed_select_is_refused(text: str) -> None:
    with pytest.raises(ValueError):
        parse_select(text)


def test_server_sends_each_client_the_curves_it_selected(station: GroundStation) -> None:
    aiohttp = pytest.importorskip("aiohttp")
    hello = hello_message(station.scenario, "ml", "trace", "gcs", True, 4.0)
    server = WebServer("127.0.0.1", 0, hello)
    server.start()
    feed = WebFeed(server, [])
    feed.publish(station, 1.0)

    def curves(m: dict[str, object]) -> list[int]:
        return [a["sysid"] for a in m["cost_curves"]["aircraft"]]  # type: ignore[index]

    async def read() -> list[dict[str, object]]:
        async with aiohttp.ClientSession() as s, s.ws_connect(server.url + "ws") as ws:
            got = [json.loads((await ws.receive(timeout=5)).data) for _ in range(2)]
            # The latest snapshot comes again at once with only the selected curve.
            await ws.send_str('{"type": "select", "cost_sysids": [2]}')
            got.append(json.loads((await ws.receive(timeout=5)).data))
            await ws.send_str("not json")  # ignored, as a bad selection is
            await ws.send_str('{"type": "select", "cost_sysids": "all"}')
            await asyncio.to_thread(feed.publish, station, 2.0)
            got.append(json.loads((await ws.receive(timeout=5)).data))
            # The last snapshot carries every curve, so the page can still switch.
            done = asyncio.ensure_future(asyncio.to_thread(feed.finish, station, 3.0, "done"))
            got += [json.loads((await ws.receive(timeout=5)).data) for _ in range(2)]
            await done
            return got

    try:
        msgs = asyncio.run(read())
    finally:
        server.close(linger_s=0.0)
    assert [m["type"] for m in msgs] == ["hello", "state", "state", "state", "state", "end"]
    assert [curves(m) for m in msgs[1:5]] == [[1, 2], [2], [2], [1, 2]]
    assert all(m["cost_curves"]["sysids"] == [1, 2] for m in msgs[1:5])  # type: ignore[index]
    assert [len(m["steps"]) for m in msgs[1:5]] == [1, 0, 0, 0]  # type: ignore[arg-type]
    # A selection leaves the snapshot it was cut from whole (other clients get it).
    local = WebFeed(None, [])
    local.publish(station, 1.0)
    snap = local.sent[-1][0]
    assert curves(select_costs(snap, {2})) == [2] and curves(snap) == [1, 2]
    assert select_costs(snap, None) == snap


def _muav(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "muav.cli", *args], capture_output=True,
                          text=True, timeout=60)  # fmt: skip


def test_web_port_in_use_or_bad_address_exits_2_with_one_line(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = _muav("demo", "--web", f"127.0.0.1:{port}", "--out", f"{tmp_path}/d", "--quiet")
    assert r.returncode == 2
    assert r.stderr == (f"muav demo: error: argument --web: 127.0.0.1:{port}: cannot listen: "
                        "port already in use\n")  # fmt: skip
    r = _muav("gcs", "--web", "nowhere:80", "--out", f"{tmp_path}/g")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert r.stderr.startswith("muav gcs: error: argument --web: host must be an IP address")
    tlog = tmp_path / "run.tlog"
    packer = tr.mav.MAVLink(None, srcSystem=1, srcComponent=1)
    with TlogWriter(tlog) as log:  # a tlog: its argument is checked first
        log.write(1_000_000, bytes(packer.heartbeat_encode(1, 3, 0, 0, 4).pack(packer)),
                  sent=False)
    r = _muav("replay", str(tlog), "--web", "0", "--to", "udpout:127.0.0.1:9")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert r.stderr.startswith("muav replay: error: argument --web: not with --to")


# ---------------------------------------------------------------- manoeuvres, IMM, scans
def test_hello_carries_the_manoeuvres_the_imm_and_the_detection_model(paper: Scenario) -> None:
    sc = from_toml(SCENARIOS / "manoeuvre-clutter.toml")
    h = hello_message(sc, "ml", "trace", "demo", True, 4.0)
    json.dumps(h, allow_nan=False)
    assert h["manoeuvres"] == [
        {"t_s": 300.0, "duration_s": 10.0, "end_s": 310.0, "turn_rate_dps": 9.0,
         "accel_mps2": 0.0},
        {"t_s": 400.0, "duration_s": 20.0, "end_s": 420.0, "turn_rate_dps": 0.0,
         "accel_mps2": 0.5},
    ]  # fmt: skip
    assert [m["name"] for m in h["imm"]["models"]] == ["cv", "manoeuvre"]
    assert [m["process_noise"] for m in h["imm"]["models"]] == [
        {"model": "wna", "q": 0.5}, {"model": "wna", "q": sc.filter.imm_q_high}]
    assert h["imm"]["switch_probability"] == sc.filter.imm_switch_probability
    assert h["detection"] == {"p_detect": 0.8, "clutter_per_epoch": 2.0, "perfect": False}
    # The paper's run has none of them: the page shows no panel for them.
    hp = hello_message(paper, "ml", "trace", "demo", True, 4.0)
    assert hp["manoeuvres"] == [] and hp["imm"] is None and hp["detection"]["perfect"] is True


def test_state_carries_the_imm_model_probabilities_of_each_step(
    station: GroundStation, paper: Scenario
) -> None:
    sc = from_toml(SCENARIOS / "manoeuvre.toml")
    truth = world.make_truth(sc, 0)
    st = GroundStation(sc, RunOptions(), truth=truth)
    wire = Wire()
    feed = WebFeed(None, [])
    for k in range(5):
        for sysid, (n, e, vn, ve) in ((1, P1), (2, P2)):
            st.receive(wire.from_(sysid, radar_msg(sc, sysid, k, n + vn * k, e, vn, ve,
                                                   truth=truth)), None, float(k))  # fmt: skip
        if k in (1, 4):
            feed.publish(st, float(k))
    assert len(st.records) == 5
    steps = [s for _snap, ss in feed.sent for s in ss]
    assert [s["k"] for s in steps] == list(range(5))
    for s, rec in zip(steps, st.records, strict=True):
        assert len(rec.model_probabilities) == 2
        assert s["model_p"] == [round(float(p), 4) for p in rec.model_probabilities]
        assert sum(s["model_p"]) == pytest.approx(1.0, abs=2e-4)
    imm = feed.sent[-1][0]["imm"]
    assert imm["k"] == 4 and imm["t_s"] == pytest.approx(4.0)
    assert imm["p"] == steps[-1]["model_p"]
    # The probabilities moved from the prior's 0.9 / 0.1: they are the filter's, not a constant.
    assert steps[-1]["model_p"] != [0.9, 0.1]
    # One motion model: no IMM in the state and none in the steps.
    cv = WebFeed(None, [])
    cv.publish(station, 1.0)
    snap, cv_steps = cv.sent[-1]
    assert snap["imm"] is None and cv_steps[0]["model_p"] is None


def test_scan_counters_tell_missed_detections_from_lost_packets(paper: Scenario) -> None:
    # Epoch 0: aircraft 1 reports several detections and loses one on the link, aircraft 2
    # an empty scan. Epoch 1: aircraft 1's whole scan, nothing at all of aircraft 2's.
    sc = replace(paper, radar=replace(paper.radar, p_detect=0.5, clutter_per_epoch=1.5))
    wn, we = sc.wind.vn_mps, sc.wind.ve_mps
    rxs = [(s.north_m, s.east_m, *vehicle.ground_velocity(s, wn, we))
           for s in simulate.initial_states(sc)]  # fmt: skip
    for seed in range(200):
        truth = world.make_truth(sc, seed)
        n = [len(world.scan(sc, seed, truth, 0.0, i + 1, *rxs[i])) for i in (0, 1)]
        if n[0] >= 2 and n[1] == 0 and world.scan(sc, seed, truth, 1.0, 1, *rxs[0]):
            break
    else:
        raise AssertionError("no such seed in 200")
    st = GroundStation(sc, RunOptions(seed=seed), truth=truth)
    wire = Wire()

    def scan(k: int, sysid: int) -> list[object]:
        dets = world.scan(sc, seed, truth, float(k), sysid, *rxs[sysid - 1])
        rec = dets[0] if dets else world.synthesize(sc, seed, truth, float(k), sysid,
                                                    *rxs[sysid - 1])  # fmt: skip
        flags = (tr.RADAR_FLAG_SIMULATED | tr.RADAR_FLAG_RX_POSITION_VALID
                 | tr.RADAR_FLAG_RX_VELOCITY_VALID | tr.RADAR_FLAG_LOCKSTEP)  # fmt: skip
        return tr.radar_scan_to_msgs(dets, rec, sc.radar.carrier_hz, sc.base.origin,
                                     flags=flags)  # fmt: skip

    s0 = scan(0, 1)
    for m in s0[:-1]:
        st.receive(wire.from_(1, m), None, 0.0)
    st.receive(wire.from_(2, scan(0, 2)[0]), None, 0.0)
    st.force_tick()
    s1 = scan(1, 1)
    for m in s1:
        st.receive(wire.from_(1, m), None, 1.0)
    st.force_tick()  # a lockstep epoch: aircraft 2, missing, is given up
    assert st.counters.steps == 2
    feed = WebFeed(None, [])
    feed.publish(st, 2.0)
    got = feed.sent[-1][0]["scans"]
    # Columns over the receivers, as a step's "uav".
    assert got["receivers"] == {
        "sysid": [1, 2], "scans": [2, 1], "empty": [0, 1],
        "detections": [len(s0) - 1 + len(s1), 0], "incomplete": [1, 0], "lost_parts": [1, 0],
        "absent": [0, 1],
    }  # fmt: skip
    total = got["total"]
    assert total == {"scans": 3, "empty": 1, "detections": len(s0) - 1 + len(s1),
                     "incomplete": 1, "lost_parts": 1, "absent": 1, "inconsistent": 0}
    # In all, what summary.json's "scans" says.
    s = st.scan_summary()
    assert (total["empty"], total["incomplete"], total["lost_parts"], total["absent"],
            total["inconsistent"]) == (s["empty_scans"], s["incomplete_scans"],
                                       s["lost_scan_parts"], s["absent_scans"],
                                       s["inconsistent_scans"])  # fmt: skip
