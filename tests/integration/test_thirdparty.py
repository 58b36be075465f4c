"""Real third-party MAVLink clients against the emulated fleet, on 127.0.0.1, bounded."""

from __future__ import annotations

import asyncio
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from muav_core.config import paper_scenario
from muav_core.mavlink import dialect, links
from muav_core.mavlink import translate as tr
from sim_vehicles.fleet import Fleet, FleetOptions
from tests.fleet_helpers import FleetThread, pump
from tests.gcs_helpers import free_udp_port, stop_process

TYPES = {"HEARTBEAT", "SYS_STATUS", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "SYSTEM_TIME",
         "MUAV_RADAR_MEASUREMENT"}  # fmt: skip


def _fleet(port: int, **opts: object) -> Fleet:
    return Fleet(paper_scenario(), f"udpout:127.0.0.1:{port}",
                 FleetOptions(duration_s=120.0, **opts))  # type: ignore[arg-type]  # fmt: skip


def test_plain_pymavlink_client_decodes_everything() -> None:
    dialect.load()
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="muav", source_system=255)
    try:
        port = conn.port.getsockname()[1]
        seen: dict[int, set[str]] = {1: set(), 2: set()}
        with FleetThread(_fleet(port)):
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and not all(v >= TYPES for v in seen.values()):
                m = conn.recv_match(blocking=True, timeout=0.2)
                if m is None or m.get_type() == "BAD_DATA":
                    continue
                if m.get_type() == "HEARTBEAT":  # a ground station's answer starts the clock
                    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                            mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                seen.setdefault(m.get_srcSystem(), set()).add(m.get_type())
                if m.get_type() == "MUAV_RADAR_MEASUREMENT":
                    meas = tr.radar_from_msg(m)
                    assert meas.range_m > 0 and math.isfinite(meas.range_rate_mps)
        assert seen[1] >= TYPES and seen[2] >= TYPES, seen
        assert conn.messages["HEARTBEAT"].type == mavutil.mavlink.MAV_TYPE_FIXED_WING
        assert conn.flightmode == "GUIDED"  # pymavlink maps custom_mode 15 for a plane
    finally:
        conn.close()
        mavutil.set_dialect("ardupilotmega")


@pytest.mark.skipif(shutil.which("mavproxy.py") is None and not
                    (Path(sys.executable).parent / "mavproxy.py").exists(),
                    reason="MAVProxy not installed (pip install --no-deps mavproxy pyserial)")
def test_mavproxy_detects_both_and_routes_radar(tmp_path: Path) -> None:
    mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    out = links.open_link("udpin:127.0.0.1:0")
    master_port = free_udp_port()
    proc = subprocess.Popen(
        [sys.executable, mavproxy, f"--master=udpin:127.0.0.1:{master_port}",
         f"--out=udpout:127.0.0.1:{out.local_address[1]}", "--non-interactive",
         f"--state-basedir={tmp_path}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
    )  # fmt: skip
    counts: dict[tuple[int, str], int] = {}

    def on(m: object) -> None:
        key = (m.get_srcSystem(), m.get_type())  # type: ignore[attr-defined]
        counts[key] = counts.get(key, 0) + 1

    try:
        time.sleep(1.0)  # MAVProxy binds its master port
        with FleetThread(_fleet(master_port)):
            ok = pump(out, lambda: all(counts.get((s, "MUAV_RADAR_MEASUREMENT"), 0) >= 2
                                       and counts.get((s, "GLOBAL_POSITION_INT"), 0) >= 10
                                       for s in (1, 2)), 10.0, on)  # fmt: skip
    finally:
        text = stop_process(proc)
        out.close()
    assert ok, counts
    assert "Detected vehicle 1:1" in text and "Detected vehicle 2:1" in text
    # MAVProxy's own tlog, read back with our dialect through the documented wrapper.
    tlog = tmp_path / "mav.tlog"
    assert tlog.exists()
    dump = subprocess.run(
        [sys.executable, "-m", "muav_core.mavlink.dialect", "run", "mavlogdump.py",
         "--dialect=muav", "--types=MUAV_RADAR_MEASUREMENT", str(tlog)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert dump.returncode == 0, dump.stderr
    assert "MUAV_RADAR_MEASUREMENT" in dump.stdout and "delay" in dump.stdout


def test_mavsdk_reports_position_and_heading() -> None:
    mavsdk = pytest.importorskip("mavsdk.asyncio", reason="mavsdk 4 not installed")
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    port = free_udp_port()
    sc = paper_scenario()

    async def client() -> tuple[list[int], object, object, str]:
        # As the team's ground station: the aircraft hear MAV_GCS_SYSID (255) only, as ArduPilot.
        cfg = mavsdk.Configuration.create_manual(255, 190, True)
        async with mavsdk.Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await m.first_autopilot(timeout_s=5.0)
            assert system is not None
            t0 = time.monotonic()
            while await m.system_count() < 2 and time.monotonic() - t0 < 3.0:
                await asyncio.sleep(0.1)
            ids = sorted([await s.get_system_id() for s in await m.get_systems()])
            tel = TelemetryAsync(system)
            pos = hdg = None
            async for p in tel.subscribe_position():
                pos = p
                break
            async for h in tel.subscribe_heading():
                hdg = h
                break
            md = MavlinkDirectAsync(system)
            await md.load_custom_xml(dialect.standalone_xml())

            async def radar() -> str:
                async for msg in md.subscribe_message("MUAV_RADAR_MEASUREMENT"):
                    return str(msg.fields_json)
                return ""

            fields = await asyncio.wait_for(radar(), 3.0)
            return ids, pos, hdg, fields

    with FleetThread(_fleet(port)) as ft:
        ids, pos, hdg, fields = asyncio.run(asyncio.wait_for(client(), 20.0))
        sysid = 1
        ac = ft.fleet.aircraft[sysid - 1]
    assert ids == [1, 2]
    lat, lon, _ = tr.ned_to_geodetic(ac.init.north_m, ac.init.east_m, -ac.alt_m, sc.base.origin)
    assert abs(pos.latitude_deg - lat) < 5e-4 and abs(pos.longitude_deg - lon) < 5e-4  # type: ignore[attr-defined]
    assert pos.relative_altitude_m == pytest.approx(ac.alt_m, abs=0.5)  # type: ignore[attr-defined]
    assert min(hdg.heading_deg % 360.0, 360.0 - hdg.heading_deg % 360.0) < 2.0  # type: ignore[attr-defined]
    assert '"delay"' in fields and '"carrier_freq":1000000000' in fields
