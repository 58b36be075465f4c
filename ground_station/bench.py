"""Benchmarks of the ground station over loopback UDP (printed, not timed tests).

``python -m ground_station.bench lockstep``
    The paper's 900 s closed loop in lockstep: wall time of the ground station
    (``gcs_wall_s``, from its start, so the fleet process's start-up included),
    of the closed loop itself (``loop_wall_s``, first step planned to last) and
    of the fleet, and the CPU time of both. Both processes share one CPU, as
    under ``muav demo`` in lockstep (``--no-pin``: free).
``python -m ground_station.bench team --n 64 --duration 30``
    N aircraft in real time (10 Hz telemetry, 1 Hz radar): radar received
    against sent, stale measurements, command latency (from reading an epoch's
    last measurement off the socket to its last set-point handed to the
    kernel), CPU share of the ground station.

The fleet runs as a separate ``muav vehicles`` process, as in ``muav demo``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ground_station.cli import fleet_command, share_one_cpu
from ground_station.fastlink import open_gcs_link
from ground_station.loop import GroundStation, StationConfig
from ground_station.runner import StationRunner
from muav_core.progress import Progress
from muav_core.sources import load_scenario


def team_scenario_toml(n: int, radius_m: float = 3000.0) -> str:
    """The paper scenario with ``n`` aircraft on a ring about the base, headings tangential."""
    paper = (Path(__file__).resolve().parent.parent / "muav_core" / "scenarios" / "paper.toml")
    text = paper.read_text()
    head = text.split("[[vehicle]]")[0].replace('name = "paper"', f'name = "ring{n}"')
    parts = [head]
    for i in range(n):
        a = 2.0 * math.pi * i / n
        parts.append(
            "[[vehicle]]\n"
            f"north_m = {radius_m * math.cos(a):.3f}\n"
            f"east_m = {radius_m * math.sin(a):.3f}\n"
            f"heading_deg = {math.degrees(a + math.pi / 2) % 360.0:.3f}\n"
            "speed_mps = 10.0\nalpha_psi = 1.0\n\n"
        )
    return "".join(parts)


def _run(
    scenario_spec: str, clock: str, duration_s: float, speedup: float, pin: bool = False
) -> dict[str, Any]:
    scenario = load_scenario(scenario_spec)
    cpu = share_one_cpu() if pin else None  # as muav demo does in lockstep
    steps = int(round(duration_s / scenario.dt_s))
    link = open_gcs_link("udpin:127.0.0.1:0")
    port = link.local_address[1]
    cmd = fleet_command(scenario_spec, port, clock, scenario.seed, speedup)
    cmd += ["--duration", str(duration_s), "--quiet"]
    fleet = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    st = GroundStation(scenario, StationConfig())
    runner = StationRunner(st, [link])
    first_step_s: list[float] = []
    bar = Progress("python -m ground_station.bench", steps, "steps")

    def done(s: GroundStation) -> bool:
        if s.counters.steps and not first_step_s:
            first_step_s.append(time.monotonic())
        if s.counters.steps > bar.done:  # a line every few seconds on stderr
            bar.step(s.counters.steps - bar.done)
        return s.counters.steps >= steps

    try:
        c0 = time.process_time()
        res = runner.run(done, max_wall_s=duration_s / speedup * 3 + 60, idle_timeout_s=10.0)
        end_s = time.monotonic()
        gcs_cpu = time.process_time() - c0
        out, _ = fleet.communicate(timeout=60)
    finally:
        if fleet.poll() is None:
            fleet.kill()
            fleet.wait()
        link.close()
    rep = json.loads(out) if out.strip() else {}
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)  # the fleet, start-up included
    fleet_cpu = round(ru.ru_utime + ru.ru_stime, 3)
    lat = np.asarray(runner.tick_latency_ms)
    radar_sent = steps * scenario.n_vehicles
    radar_used = sum(len(r.receiver_ids) for r in st.records)
    return {
        "scenario": scenario.name,
        "clock": clock,
        "n_vehicles": scenario.n_vehicles,
        "steps_planned": len(st.records),
        "one_cpu": cpu,
        "gcs_wall_s": round(res.wall_s, 3),
        # The closed loop itself: from the first step's commands to the last step's,
        # without the fleet process's start-up (which gcs_wall_s includes).
        "loop_wall_s": round(end_s - first_step_s[0], 3) if first_step_s else None,
        "fleet_wall_s": rep.get("wall_s"),
        "gcs_cpu_s": round(gcs_cpu, 3),
        "gcs_cpu_share": round(gcs_cpu / res.wall_s, 3) if res.wall_s > 0 else None,
        "fleet_cpu_s_incl_startup": fleet_cpu,
        "radar_received": st.counters.radar,
        "radar_expected": radar_sent,
        "radar_used_in_plans": radar_used,
        "stale": st.counters.stale,
        "rejected": st.rejected(),
        "undecoded_frames": getattr(link, "skipped", 0),
        "link_rejected": link.stats.rejected,
        "command_latency_ms_p50": round(float(np.percentile(lat, 50)), 3) if lat.size else None,
        "command_latency_ms_p99": round(float(np.percentile(lat, 99)), 3) if lat.size else None,
        "command_latency_ms_max": round(float(lat.max()), 3) if lat.size else None,
        "planner_ms_mean": round(float(np.mean([r.planner_ms for r in st.records])), 3),
        "ended": res.reason,
    }


def main(argv: list[str] | None = None) -> int:
    """Run one benchmark and print its JSON row."""
    ap = argparse.ArgumentParser(prog="python -m ground_station.bench")
    sub = ap.add_subparsers(dest="which", required=True)
    ls = sub.add_parser("lockstep", help="the paper's 900 s closed loop in lockstep")
    ls.add_argument("--duration", type=float, default=900.0)
    ls.add_argument("--no-pin", dest="pin", action="store_false",
                    help="leave the two processes free to run on any CPU (muav demo --no-pin)")
    tm = sub.add_parser("team", help="N aircraft in real time")
    tm.add_argument("--n", type=int, default=64)
    tm.add_argument("--duration", type=float, default=30.0)
    tm.add_argument("--speedup", type=float, default=1.0)
    args = ap.parse_args(argv)
    machine = f"{os.cpu_count()} CPUs, {os.uname().machine}, Python {sys.version.split()[0]}"
    if args.which == "lockstep":
        row = _run("paper", "lockstep", args.duration, 1.0, pin=args.pin)
    else:
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / f"ring{args.n}.toml"
            path.write_text(team_scenario_toml(args.n))
            row = _run(str(path), "realtime", args.duration, args.speedup)
    row["date"] = time.strftime("%Y-%m-%d")
    row["machine"] = machine
    print(json.dumps(row, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
