"""Benchmarks of the ground station over loopback UDP (printed, not timed tests).

``python -m muav.gcs_bench lockstep``
    The paper's 900 s closed loop in lockstep: wall time of the ground station
    (``gcs_wall_s``, from its start, so the fleet process's start-up included),
    of the closed loop itself (``loop_wall_s``, first step planned to last) and
    of the fleet, and the CPU time of both. Both processes share one CPU, as
    under ``muav demo`` in lockstep (``--no-pin``: free).
``python -m muav.gcs_bench team --n 64,128,250 --repeats 3 --duration 60``
    N aircraft in real time (10 Hz telemetry, 1 Hz radar), each N ``--repeats``
    times: radar received against sent and used in plans, stale measurements,
    drops (aircraft the station gave up on, and datagrams the kernel dropped
    at either end for a full receive buffer), command retries, command latency
    (from reading an epoch's last measurement off the socket to its last
    set-point handed to the kernel), the same from the arrival of that
    measurement's datagram in the station's socket (the kernel's time stamp: the
    wait in the socket queue included), the CPU share of the ground station and
    of the fleet, the telemetry each aircraft got through, and two references of
    the machine's speed at the time: one epoch's EKF update and plan for that
    team in process just before the run (:func:`reference_tick_ms`), and the
    share of CPU time the hypervisor gave to other guests during it (``steal``,
    from ``/proc/stat``). The station writes
    its tlog as ``muav gcs`` does (``--no-tlog``: not). Prints a table with the
    range over the repeats (``--json FILE``: every run's row as well).

Both take ``--clutter N`` (mean false alarms per receiver and epoch) and
``--p-detect P`` (the probability that a receiver detects the target), written
into the scenario as ``[radar] clutter_per_epoch`` and ``p_detect``: the fleet
then sends each receiver's epoch as a scan of that many detections, and the
station associates them (PDA). ``radar recv`` counts radar messages (a scan of
k detections is k messages, an empty scan one), ``used`` the receivers planned
on and ``sent`` the scans (one per aircraft and epoch); ``det/scan`` is the
detections per scan the station planned on (1 without clutter, about
``P + N`` with it).

The fleet runs as a separate ``muav vehicles`` process, as in ``muav demo``.
"""

from __future__ import annotations

import argparse
import dataclasses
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

from ground_station.loop import GroundStation, RunOptions
from ground_station.runner import StationRunner
from muav.demo import fleet_command, share_one_cpu
from muav_core.cliargs import Parser, float_in, positive_float, positive_int
from muav_core.mavlink.framing import TlogWriter
from muav_core.mavlink.links import open_link
from muav_core.mavlink.selective_udp import SelectiveUdpLink
from muav_core.progress import Progress
from muav_core.sources import load_scenario


def _paper_toml() -> str:
    return (Path(__file__).resolve().parent.parent / "muav_core" / "scenarios"
            / "paper.toml").read_text()  # fmt: skip


def with_detection(text: str, p_detect: float = 1.0, clutter_per_epoch: float = 0.0) -> str:
    """Scenario ``text`` with ``[radar] p_detect`` and ``clutter_per_epoch`` set.

    The keys go at the top of the scenario's ``[radar]`` table, which must hold neither
    yet; with the defaults (1, 0: every receiver detects the target, no false alarm)
    the text is returned as it is.
    """
    if p_detect == 1.0 and clutter_per_epoch == 0.0:
        return text
    lines = text.splitlines(keepends=True)
    at = [i for i, ln in enumerate(lines) if ln.split("#")[0].strip() == "[radar]"]
    if len(at) != 1:
        raise ValueError("the scenario has no single [radar] table to set detection in")
    keys = ("p_detect", "clutter_per_epoch")
    if any(ln.split("=")[0].strip() in keys for ln in lines):
        raise ValueError("the scenario sets p_detect or clutter_per_epoch already")
    # repr: the shortest text that reads back as the same float (valid TOML).
    added = f"p_detect = {float(p_detect)!r}\nclutter_per_epoch = {float(clutter_per_epoch)!r}\n"
    return "".join(lines[: at[0] + 1]) + added + "".join(lines[at[0] + 1 :])


def team_scenario_toml(
    n: int, radius_m: float = 3000.0, p_detect: float = 1.0, clutter_per_epoch: float = 0.0
) -> str:
    """The paper scenario with ``n`` aircraft on a ring about the base, headings tangential,
    and the radar's detection probability and false alarms (:func:`with_detection`)."""
    text = with_detection(_paper_toml(), p_detect, clutter_per_epoch)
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


MAX_AIRCRAFT = 250
"""muav's aircraft are MAVLink systems 1-250 (251: the mirrored target, 254: the radar
payload's requests, 255: the ground station). A system id is one byte and 0 addresses all,
so no MAVLink network holds more than 254 aircraft beside a ground station."""


def _percentiles(name: str, values: list[float]) -> dict[str, float | None]:
    v = np.asarray(values)
    return {f"{name}_{q}": (round(float(np.percentile(v, p)), 3) if v.size else None)
            for q, p in (("p50", 50), ("p99", 99), ("max", 100))}  # fmt: skip


def reference_tick_ms(scenario_spec: str, repeats: int = 15) -> float:
    """How fast this machine is now: the median time of one epoch's EKF update and ML plan
    for the scenario's team, in process, without any I/O [ms].

    A shared VM's speed can drift by 2x within minutes; the latency figures of runs are
    comparable only with this beside them. The scenario's detection is set to the paper's
    (every receiver detects the target, no false alarm), so that the reference is the same
    work whatever ``--clutter`` and ``--p-detect`` ask of the run.
    """
    from muav_core.simulate import decide, initial_commands
    from muav_core.trackmanager import TrackManager
    from muav_core.world import make_truth, synthesize

    scenario = load_scenario(scenario_spec)
    scenario = scenario.replace(
        radar=dataclasses.replace(scenario.radar, p_detect=1.0, clutter_per_epoch=0.0)
    )
    truth = make_truth(scenario, scenario.seed)
    prev = initial_commands(scenario)
    # The prior trusted at every k: one EKF update and plan, never an initiation.
    ekf_only = scenario.replace(track=dataclasses.replace(scenario.track, initiate_pos_std_m=1e6))
    times = []
    for k in range(1, repeats + 1):
        track = TrackManager(ekf_only, scenario.seed)
        meas = [synthesize(scenario, scenario.seed, truth, float(k), i + 1, v.north_m, v.east_m,
                           0.0, 10.0)
                for i, v in enumerate(scenario.vehicles)]  # fmt: skip
        t0 = time.perf_counter()
        decide(track, meas, prev, "ml", "trace", scenario)
        times.append(time.perf_counter() - t0)
    return round(float(np.median(times)) * 1e3, 3)


def _udp_drops(inodes: set[int]) -> int | None:
    """Datagrams the kernel dropped on these sockets (``/proc/net/udp``); None off Linux."""
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    total = 0
    for line in lines:
        f = line.split()
        if len(f) >= 13 and int(f[9]) in inodes:
            total += int(f[-1])
    return total


def _socket_inodes(pid: int) -> set[int]:
    """Inodes of the sockets process ``pid`` holds open."""
    out: set[int] = set()
    try:
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                out.add(int(target[8:-1]))
    except OSError:
        pass
    return out


def _rcvbuf_errors() -> int | None:
    """The host's UDP receive-buffer overflows so far (all sockets, ``/proc/net/snmp``)."""
    try:
        rows = [ln.split() for ln in Path("/proc/net/snmp").read_text().splitlines()
                if ln.startswith("Udp:")]  # fmt: skip
        return int(rows[1][rows[0].index("RcvbufErrors")])
    except (OSError, ValueError, IndexError):
        return None


def _cpu_times() -> list[int] | None:
    """The host's CPU time counters (``/proc/stat``, all CPUs); None off Linux."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return [int(v) for v in fields[1:9]]  # user nice system idle iowait irq softirq steal
    except (OSError, ValueError):
        return None


def _steal_pct(t0: list[int] | None, t1: list[int] | None) -> float | None:
    """Share of the host's CPU time a hypervisor gave to others between two readings [%]."""
    if t0 is None or t1 is None or len(t0) < 8 or len(t1) < 8:
        return None
    total = sum(t1) - sum(t0)
    return round(100.0 * (t1[7] - t0[7]) / total, 1) if total > 0 else None


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _run(
    scenario_spec: str,
    clock: str,
    duration_s: float,
    speedup: float,
    pin: bool = False,
    tlog_path: Path | None = None,
) -> dict[str, Any]:
    scenario = load_scenario(scenario_spec)
    cpu = share_one_cpu() if pin else None  # as muav demo does in lockstep
    steps = int(round(duration_s / scenario.dt_s))
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    assert isinstance(link, SelectiveUdpLink) and link.local_address is not None  # a udpin
    link.stamp_arrivals()  # the latency from arrival too (Linux)
    port = link.local_address[1]
    cmd = fleet_command(scenario_spec, port, clock, scenario.seed, speedup)
    cmd += ["--duration", str(duration_s), "--quiet"]
    children_cpu0 = _children_cpu_s()
    rcvbuf0 = _rcvbuf_errors()
    cpu0 = _cpu_times()
    fleet = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    st = GroundStation(scenario, RunOptions())
    tlog = TlogWriter(tlog_path) if tlog_path is not None else None
    runner = StationRunner(st, [link], tlog=tlog)
    first_step_s: list[float] = []
    fleet_sockets: set[int] = set()
    fleet_drops: list[int | None] = [None]
    bar = Progress("python -m muav.gcs_bench", steps, "steps")

    def done(s: GroundStation) -> bool:
        if s.counters.steps and not first_step_s:
            first_step_s.append(time.monotonic())
            fleet_sockets.update(_socket_inodes(fleet.pid))  # every aircraft's is open by now
        if s.counters.steps > bar.done:  # a line every few seconds on stderr
            bar.step(s.counters.steps - bar.done)
        finished = s.counters.steps >= steps
        if finished:  # before the fleet exits and its sockets go
            fleet_drops[0] = _udp_drops(fleet_sockets) if fleet_sockets else None
        return finished

    try:
        c0 = time.process_time()
        res = runner.run(done, max_wall_s=duration_s / speedup * 3 + 60, idle_timeout_s=10.0)
        end_s = time.monotonic()
        gcs_cpu = time.process_time() - c0
        gcs_drops = _udp_drops({os.fstat(link.fileno()).st_ino})
        out, _ = fleet.communicate(timeout=60)
    finally:
        if fleet.poll() is None:
            fleet.kill()
            fleet.wait()
        link.close()
        if tlog is not None:
            tlog.close()
    rep = json.loads(out) if out.strip() else {}
    fleet_cpu = round(_children_cpu_s() - children_cpu0, 3)  # the fleet, start-up included
    rcvbuf1 = _rcvbuf_errors()
    steal = _steal_pct(cpu0, _cpu_times())
    loop_wall_s = end_s - first_step_s[0] if first_step_s else math.nan
    fleet_wall_s = rep.get("wall_s")
    # What each aircraft got through to the station (all of its messages, per second of the
    # run): the fleet keeps its rates, or the benchmark measures the fleet.
    packets = [ac.packets for sid, ac in st.team.aircraft.items() if sid <= scenario.n_vehicles]
    radar_sent = steps * scenario.n_vehicles  # scans: one per aircraft and epoch
    radar_used = sum(len(r.receiver_ids) for r in st.records)
    book = st.epochs
    return {
        "scenario": scenario.name,
        "clock": clock,
        "n_vehicles": scenario.n_vehicles,
        # As the scenario the fleet and the station loaded says (not as asked).
        "p_detect": scenario.radar.p_detect,
        "clutter_per_epoch": scenario.radar.clutter_per_epoch,
        "steps_planned": len(st.records),
        "one_cpu": cpu,
        "gcs_wall_s": round(res.wall_s, 3),
        # The closed loop itself: from the first step's commands to the last step's,
        # without the fleet process's start-up (which gcs_wall_s includes).
        "loop_wall_s": round(loop_wall_s, 3) if first_step_s else None,
        "fleet_wall_s": fleet_wall_s,
        "gcs_cpu_s": round(gcs_cpu, 3),
        "gcs_cpu_share": round(gcs_cpu / res.wall_s, 3) if res.wall_s > 0 else None,
        "fleet_cpu_s_incl_startup": fleet_cpu,
        "fleet_cpu_share": round(fleet_cpu / fleet_wall_s, 3) if fleet_wall_s else None,
        "radar_received": st.counters.radar,
        "radar_expected": radar_sent,
        "radar_used_in_plans": radar_used,
        # What the scans on the wire carried, as the station planned them.
        "scans_planned": book.planned_scans,
        "detections_planned": book.planned_detections,
        "detections_per_scan": (round(book.planned_detections / book.planned_scans, 3)
                                if book.planned_scans else None),  # fmt: skip
        "stale": st.counters.stale,
        "commands": st.commander.sent,
        "command_retries": st.commander.retries,
        "aircraft_dropped": sum(ac.drops for ac in st.team.aircraft.values()),
        "udp_drops_gcs": gcs_drops,
        "udp_drops_fleet": fleet_drops[0],
        "udp_rcvbuf_errors_host": (rcvbuf1 - rcvbuf0
                                   if rcvbuf0 is not None and rcvbuf1 is not None
                                   else None),  # fmt: skip
        "packets_per_aircraft_s_min": (round(min(packets) / res.wall_s, 1)
                                       if packets and res.wall_s > 0 else None),  # fmt: skip
        "packets_per_aircraft_s_median": (round(float(np.median(packets)) / res.wall_s, 1)
                                          if packets and res.wall_s > 0 else None),  # fmt: skip
        "rejected": st.rejected(),
        "undecoded_frames": getattr(link, "skipped", 0),
        "link_rejected": link.stats.rejected,
        **_percentiles("command_latency_ms", runner.tick_latency_ms),
        "planner_ms_mean": round(float(np.mean([r.planner_ms for r in st.records])), 3),
        # From the arrival of the epoch's last measurement in the station's socket (the
        # kernel's time stamp): the wait in the socket queue included.
        **_percentiles("arrival_latency_ms", runner.arrival_latency_ms),
        # CPU time the hypervisor gave to other guests during the run: on a shared VM the
        # latency tail follows it.
        "host_steal_pct": steal,
        "ended": res.reason,
        "tlog_records": tlog.records if tlog is not None else None,
    }


_TABLE = (
    # (heading, row keys, format): one column of the team table
    ("radar recv/used/sent", ("radar_received", "radar_used_in_plans", "radar_expected"), "{}"),
    ("det/scan", ("detections_per_scan",), "{:.2f}"),
    ("stale", ("stale",), "{}"),
    ("dropped aircraft", ("aircraft_dropped",), "{}"),
    ("udp drops gcs/fleet", ("udp_drops_gcs", "udp_drops_fleet"), "{}"),
    ("retries", ("command_retries",), "{}"),
    ("p50 ms", ("command_latency_ms_p50",), "{:.1f}"),
    ("p99 ms", ("command_latency_ms_p99",), "{:.1f}"),
    ("max ms", ("command_latency_ms_max",), "{:.1f}"),
    ("from arrival p50/p99 ms", ("arrival_latency_ms_p50", "arrival_latency_ms_p99"),
     "{:.1f}"),
    ("ref tick ms", ("reference_tick_ms",), "{:.2f}"),
    ("steal %", ("host_steal_pct",), "{:.1f}"),
    ("gcs cpu %", ("gcs_cpu_share",), "pct"),
    ("fleet cpu %", ("fleet_cpu_share",), "pct"),
    ("pkt/s/aircraft min", ("packets_per_aircraft_s_min",), "{:.1f}"),
    ("load", ("load_1min",), "{:.2f}"),
)


def _span(values: list[Any], fmt: str) -> str:
    """``a-b`` over the runs (one value when they agree); ``-`` when not measured."""
    vals = [v for v in values if v is not None]
    if not vals:
        return "-"
    if fmt == "pct":
        vals, fmt = [100.0 * v for v in vals], "{:.1f}"
    lo, hi = fmt.format(min(vals)), fmt.format(max(vals))
    return lo if lo == hi else f"{lo}-{hi}"


def team_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table of team runs: one line per team size, each cell the range over its runs."""
    head = ["aircraft", "runs", *(h for h, _k, _f in _TABLE)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n in sorted({r["n_vehicles"] for r in rows}):
        runs = [r for r in rows if r["n_vehicles"] == n]
        cells = [str(n), str(len(runs))]
        for _h, keys, fmt in _TABLE:
            cells.append("/".join(_span([r.get(k) for r in runs], fmt) for k in keys))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _team_sizes(text: str) -> list[int]:
    try:
        ns = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of integers: {text!r}") from None
    if not ns or any(not 1 <= n <= MAX_AIRCRAFT for n in ns):
        raise argparse.ArgumentTypeError(
            f"{text!r}: each team size must be 1-{MAX_AIRCRAFT} (aircraft are MAVLink systems "
            f"1-{MAX_AIRCRAFT}; a system id is one byte)"
        )
    return ns


MAX_CLUTTER_PER_EPOCH = 1000.0
"""The scenario's bound on ``[radar] clutter_per_epoch`` (:mod:`muav_core.config`)."""


def _clutter(text: str) -> float:
    """Mean false alarms per receiver and epoch: a number in [0, 1000], as the scenario key."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= v <= MAX_CLUTTER_PER_EPOCH:  # nan fails too
        raise argparse.ArgumentTypeError(
            f"must be in [0, {MAX_CLUTTER_PER_EPOCH:g}] false alarms per receiver and "
            f"epoch: {text!r}"
        )
    return v


def _add_detection_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--clutter", type=_clutter, default=0.0, metavar="N",
                   help="mean false alarms per receiver and epoch ([radar] clutter_per_epoch, "
                        "0-1000; default 0)")  # fmt: skip
    p.add_argument("--p-detect", type=float_in(0.0, 1.0), default=1.0, metavar="P",
                   help="probability that a receiver detects the target at an epoch "
                        "([radar] p_detect, (0, 1]; default 1)")  # fmt: skip


def _detection_text(p_detect: float, clutter_per_epoch: float) -> str:
    return f"clutter {clutter_per_epoch:g} per receiver and epoch, p_detect {p_detect:g}"


def main(argv: list[str] | None = None) -> int:
    """Run a benchmark; lockstep prints its JSON row, team its table."""
    ap = Parser(prog="python -m muav.gcs_bench")  # a bad value: one line, exit 2
    sub = ap.add_subparsers(dest="which", required=True)
    ls = sub.add_parser("lockstep", help="the paper's 900 s closed loop in lockstep")
    ls.add_argument("--duration", type=positive_float, default=900.0)
    ls.add_argument("--no-pin", dest="pin", action="store_false",
                    help="leave the two processes free to run on any CPU (muav demo --no-pin)")
    _add_detection_flags(ls)
    tm = sub.add_parser("team", help="N aircraft in real time (a table over team sizes)")
    tm.add_argument("--n", type=_team_sizes, default=[64],
                    help=f"team sizes, comma-separated (1-{MAX_AIRCRAFT}; default 64)")
    tm.add_argument("--repeats", type=positive_int, default=1, help="runs per team size")
    tm.add_argument("--duration", type=positive_float, default=30.0)
    tm.add_argument("--speedup", type=positive_float, default=1.0)
    tm.add_argument("--json", metavar="FILE", help="also write every run's row here (JSON)")
    tm.add_argument("--no-tlog", dest="tlog", action="store_false",
                    help="do not write the tlog (muav gcs always writes one)")
    _add_detection_flags(tm)
    args = ap.parse_args(argv)
    machine = f"{os.cpu_count()} CPUs, {os.uname().machine}, Python {sys.version.split()[0]}"
    detection = (args.p_detect, args.clutter)
    if args.which == "lockstep":
        print(f"python -m muav.gcs_bench lockstep: {_detection_text(*detection)}",
              file=sys.stderr, flush=True)  # fmt: skip
        with tempfile.TemporaryDirectory() as d:
            spec = "paper"
            if detection != (1.0, 0.0):
                path = Path(d) / "paper.toml"
                path.write_text(with_detection(_paper_toml(), *detection))
                spec = str(path)
            row = _run(spec, "lockstep", args.duration, 1.0, pin=args.pin)
        row["date"] = time.strftime("%Y-%m-%d")
        row["machine"] = machine
        print(json.dumps(row, indent=2))
        return 0
    rows: list[dict[str, Any]] = []
    for rep in range(args.repeats):
        for n in args.n:  # interleaved: a slow phase of the machine hits every size alike
            load0 = os.getloadavg()[0]
            with tempfile.TemporaryDirectory() as d:
                path = Path(d) / f"ring{n}.toml"
                path.write_text(team_scenario_toml(n, p_detect=args.p_detect,
                                                   clutter_per_epoch=args.clutter))  # fmt: skip
                tlog_path = Path(d) / "gcs.tlog" if args.tlog else None
                ref_ms = reference_tick_ms(str(path))
                row = _run(str(path), "realtime", args.duration, args.speedup,
                           tlog_path=tlog_path)  # fmt: skip
                row["reference_tick_ms"] = ref_ms
            row["load_1min"] = round(max(load0, os.getloadavg()[0]), 2)
            row["repeat"] = rep + 1
            row["date"] = time.strftime("%Y-%m-%d")
            row["machine"] = machine
            rows.append(row)
            print(f"python -m muav.gcs_bench: {n} aircraft, run {rep + 1}: p99 "
                  f"{row['command_latency_ms_p99']} ms, {row['command_retries']} retries, "
                  f"{row['detections_per_scan']} detections per scan, "
                  f"load {row['load_1min']}", file=sys.stderr, flush=True)  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    print(f"{time.strftime('%Y-%m-%d')}, {machine}, {args.duration:g} s per run, "
          f"{_detection_text(*detection)}, tlog {'written' if args.tlog else 'off'}, "
          f"1-min load {min(r['load_1min'] for r in rows):.2f}-"
          f"{max(r['load_1min'] for r in rows):.2f}")  # fmt: skip
    print(team_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
