"""Benchmark: N emulated aircraft in realtime, measured from a ground station's side.

``python -m muav.fleet_bench --aircraft 64 --seconds 20`` starts ``muav
vehicles`` as a separate process (N aircraft on a ring, one UDP socket each)
against a listener on 127.0.0.1 that behaves like a ground station (a GCS
HEARTBEAT every second, one heading command per aircraft per radar epoch). After
a warm-up it measures, per aircraft, the GLOBAL_POSITION_INT and radar rates
received, and the fleet process's CPU share (user + system time from
``/proc/<pid>/stat`` over the window, in % of one core). Prints a summary and,
with ``--json``, the figures as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from muav_core.mavlink import links, transport
from muav_core.mavlink import translate as tr
from muav_core.progress import Progress


def ring_scenario_toml(n: int, radius_m: float = 3000.0) -> str:
    """The paper scenario with ``n`` aircraft spread on a ring about the base."""
    lines = [
        'name = "bench"',
        "duration_s = 3600.0",
        "dt_s = 1.0",
        "[target]",
        "north_m = 1000.0",
        "east_m = -1000.0",
        "vn_mps = 0.0",
        "ve_mps = 20.0",
    ]
    for i in range(n):
        a = 2 * math.pi * i / n
        lines += [
            "[[vehicle]]",
            f"north_m = {radius_m * math.cos(a):.3f}",
            f"east_m = {radius_m * math.sin(a):.3f}",
            f"heading_deg = {math.degrees(a + math.pi / 2) % 360:.3f}",
            "speed_mps = 10.0",
        ]
    return "\n".join(lines) + "\n"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks  # utime + stime


def run_bench(n: int, seconds: float, warmup_s: float = 3.0, hz: float = 10.0) -> dict[str, object]:
    """Run the benchmark; returns the figures."""
    gcs = links.open_link("udpin:127.0.0.1:0", 255, 190)
    addr = gcs.local_address
    assert addr is not None
    with tempfile.TemporaryDirectory() as tmp:
        scen = Path(tmp) / "bench.toml"
        scen.write_text(ring_scenario_toml(n))
        proc = subprocess.Popen(
            [sys.executable, "-m", "muav.cli", "vehicles", "--scenario", str(scen),
             "--gcs", f"udpout:127.0.0.1:{addr[1]}", "--clock", "realtime",
             "--quiet"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            gpi: dict[int, int] = {}
            total = 0
            radar: dict[int, int] = {}
            t_end = time.monotonic() + warmup_s + seconds
            t_meas = time.monotonic() + warmup_s
            measuring = False
            cpu0 = wall0 = 0.0
            own0 = 0.0
            next_hb = 0.0
            bar = Progress("python -m muav.fleet_bench", int(math.ceil(seconds)), "s measured")
            print(f"python -m muav.fleet_bench: {n} aircraft, {warmup_s:g} s warm-up",
                  file=sys.stderr, flush=True)  # fmt: skip
            while (now := time.monotonic()) < t_end:
                if measuring and int(now - wall0) > bar.done:  # stderr, every few seconds
                    bar.step(min(int(now - wall0), bar.total) - bar.done)
                if not measuring and now >= t_meas:
                    measuring = True
                    cpu0, wall0, own0 = _cpu_s(proc.pid), now, time.process_time()
                    gpi.clear()
                    radar.clear()
                    total = 0
                if now >= next_hb:
                    next_hb = now + 1.0
                    gcs.send(tr.gcs_heartbeat_msg())
                transport.wait_readable([gcs], 0.05)
                got = gcs.recv()
                total += len(got)
                for m in got:
                    typ = m.get_type()
                    sid = m.get_srcSystem()
                    if typ == "GLOBAL_POSITION_INT":
                        gpi[sid] = gpi.get(sid, 0) + 1
                    elif typ == "MUAV_RADAR_MEASUREMENT":
                        radar[sid] = radar.get(sid, 0) + 1
                        # A ground station answers every epoch with a heading command.
                        cmd = math.radians((m.time_usec / 1e6 * 7.0 + sid * 5.0) % 360.0)
                        gcs.send(tr.heading_command_long(sid, cmd, 10.0))
            wall = time.monotonic() - wall0
            cpu = _cpu_s(proc.pid) - cpu0
            own = time.process_time() - own0
        finally:
            proc.terminate()
            try:
                proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
            gcs.close()
    gpi_hz = [gpi.get(s, 0) / wall for s in range(1, n + 1)]
    radar_hz = [radar.get(s, 0) / wall for s in range(1, n + 1)]
    return {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{_cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "aircraft": n,
        "window_s": round(wall, 2),
        "telemetry_hz_target": hz,
        "gpi_hz_min": round(min(gpi_hz), 2),
        "gpi_hz_median": round(statistics.median(gpi_hz), 2),
        "radar_hz_min": round(min(radar_hz), 3),
        "radar_hz_median": round(statistics.median(radar_hz), 3),
        "fleet_cpu_pct_of_one_core": round(100.0 * cpu / wall, 1),
        "listener_cpu_pct_of_one_core": round(100.0 * own / wall, 1),
        "packets_per_s_received": round(total / wall),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m muav.fleet_bench", description=__doc__)
    p.add_argument("--aircraft", type=int, default=64)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    r = run_bench(a.aircraft, a.seconds)
    if a.json:
        print(json.dumps(r, indent=2))
    else:
        print(f"{r['aircraft']} aircraft, realtime, {r['window_s']} s window ({r['date']}, "
              f"{r['machine']})")  # fmt: skip
        print(f"  GLOBAL_POSITION_INT per aircraft: min {r['gpi_hz_min']} Hz, "
              f"median {r['gpi_hz_median']} Hz (target {r['telemetry_hz_target']})")  # fmt: skip
        print(f"  radar per aircraft: min {r['radar_hz_min']} Hz, median {r['radar_hz_median']} Hz")
        print(f"  fleet process CPU: {r['fleet_cpu_pct_of_one_core']} % of one core; "
              f"listener {r['listener_cpu_pct_of_one_core']} %")  # fmt: skip
    ok = float(r["gpi_hz_min"]) >= 9.0 and float(r["radar_hz_min"]) >= 0.9  # type: ignore[arg-type]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
