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
from pathlib import Path

import numpy as np
import pytest
from gcs_helpers import Wire, radar_msg

from ground_station.loop import GroundStation, StationConfig
from ground_station.web import (
    CHI2_95_2DOF,
    SCHEMA,
    WebError,
    WebFeed,
    WebServer,
    cost_curves,
    ellipse95,
    hello_message,
    parse_web_address,
    replay_pacer,
)
from muav_core import world
from muav_core.config import Scenario
from muav_core.planners import ml_minimiser

P1 = (1500.0, 50.0, 10.0, 0.0)
P2 = (-2000.0, -2000.0, 10.0, 0.0)


@pytest.fixture
def station(paper: Scenario) -> GroundStation:
    """A station that planned epoch 0 of the paper scenario from two aircraft."""
    truth = world.make_truth(paper, 0)
    st = GroundStation(paper, StationConfig(), truth=truth)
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
    assert e["semi_major_m"] == pytest.approx(math.sqrt(CHI2_95_2DOF * 9.0), abs=1e-3)
    assert e["semi_minor_m"] == pytest.approx(math.sqrt(CHI2_95_2DOF * 4.0), abs=1e-3)
    assert e["orientation_rad"] == pytest.approx(0.0, abs=1e-6)
    a = math.radians(30.0)  # major axis 30 degrees east of north
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    P2 = np.eye(4)
    P2[:2, :2] = R @ np.diag([25.0, 1.0]) @ R.T
    e2 = ellipse95(P2)
    assert e2["orientation_rad"] == pytest.approx(a, abs=1e-6)
    assert e2["semi_major_m"] == pytest.approx(math.sqrt(CHI2_95_2DOF * 25.0), abs=1e-3)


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
        # The samples lie on the curve (grid points 0, 90, 180, 270 degrees).
        np.testing.assert_allclose(np.array(a["value"])[[0, 18, 36, 54]], J, rtol=1e-12)
        # The fit is eq. 17's: its minimiser pi - theta is the command, and it misses the
        # four samples only by their second harmonic (+h, -h, +h, -h).
        f = a["fit"]
        t = np.array(a["samples"]["heading_rad"])
        fitted = f["alpha"] * np.cos(t + f["theta_rad"]) + f["beta"]
        h = (J[0] - J[1] + J[2] - J[3]) / 4.0
        np.testing.assert_allclose(J - fitted, [h, -h, h, -h], atol=1e-9 * abs(f["beta"]))
        assert math.remainder(math.pi - f["theta_rad"] - psi, 2 * math.pi) == pytest.approx(
            0.0, abs=1e-5)
        curve = np.array(a["value"])
        assert a["chosen_value"] <= curve.max() and a["chosen_value"] >= curve.min() - 1e-6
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
    a1 = snap["aircraft"][0]
    assert a1["north_m"] == pytest.approx(rec.uav_pos_m[0, 0], abs=0.01)
    assert a1["cmd_heading_rad"] == pytest.approx(rec.cmd_heading_rad[0], abs=1e-5)
    est = snap["estimate"]
    assert est["k"] == 0 and est["north_m"] == pytest.approx(rec.x[0], abs=1e-3)
    assert est["ellipse95"] == ellipse95(rec.P)
    assert est["truth"]["north_m"] == pytest.approx(rec.truth[0], abs=1e-3)
    assert snap["cost_curves"]["k"] == 0 and len(snap["cost_curves"]["aircraft"]) == 2
    assert [s["k"] for s in steps] == [0]
    assert steps[0]["criterion"] == rec.cost
    assert steps[0]["uav"]["sysid"] == [1, 2]
    hello = hello_message(station.scenario, "ml", "trace", "demo", True, 4.0)
    assert hello["criterion_better"] == "lower" and hello["schema"] == SCHEMA


def test_feed_is_coalesced_and_sends_each_step_once(paper: Scenario) -> None:
    truth = world.make_truth(paper, 0)
    st = GroundStation(paper, StationConfig(), truth=truth)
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


def _muav(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "muav_core.cli", *args], capture_output=True,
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
    tlog.write_bytes(b"")
    r = _muav("replay", str(tlog), "--web", "0", "--to", "udpout:127.0.0.1:9")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert r.stderr.startswith("muav replay: error: argument --web: not with --to")
