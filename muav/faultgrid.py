"""How well the closed loop tracks through a bad link: a grid of loss and jitter.

``python -m muav.faultgrid [--loss 0,0.1,0.2,0.4] [--jitter-ms 0,100,300]
[--duration 300] [--speedup 20] [--seed 0]`` runs, for every pair, ``muav vehicles``
in realtime in its own process with ``--loss L --jitter-ms J`` (both directions)
against an in-process ground station on 127.0.0.1, and prints one row per pair:
steps planned, radar used / sent, stale and duplicate measurements, command
retries, pos RMSE and its ratio to the lossless reference (the same scenario,
planner and seed in process: exactly what a lossless lockstep loop reproduces).
``--json`` prints the rows as JSON instead of a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from typing import Any

from ground_station.loop import GroundStation, RunOptions
from ground_station.runner import StationRunner
from muav.demo import fleet_command
from muav_core import simulate, world
from muav_core.config import Scenario
from muav_core.mavlink.links import open_link
from muav_core.report import summarize
from muav_core.sources import load_scenario


def run_cell(
    scenario_spec: str,
    loss: float,
    jitter_ms: float,
    duration_s: float,
    speedup: float,
    seed: int,
    extra: list[str] | None = None,
) -> dict[str, Any]:
    """One closed-loop run through the faulty link; its figures."""
    scenario = load_scenario(scenario_spec)
    steps = int(round(duration_s / scenario.dt_s))
    link = open_link("udpin:127.0.0.1:0", hold_frames=True)
    assert link.local_address is not None  # a udpin link is bound
    port = link.local_address[1]
    cmd = fleet_command(scenario_spec, port, "realtime", seed, speedup)
    cmd += ["--duration", str(duration_s), "--quiet", "--loss", str(loss),
            "--jitter-ms", str(jitter_ms), *(extra or [])]  # fmt: skip
    truth = world.make_truth(scenario, seed, extra_steps=max(2, steps))
    st = GroundStation(scenario, RunOptions(seed=seed), truth=truth)
    fleet = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        # Epochs whose every measurement was lost never open: stop when the fleet ends.
        res = StationRunner(st, [link]).run(
            lambda s: s.counters.steps >= steps - 1 or fleet.poll() is not None,
            max_wall_s=duration_s / speedup + 30.0,
            idle_timeout_s=3.0,
        )
        out, _ = fleet.communicate(timeout=duration_s / speedup + 30.0)
    finally:
        if fleet.poll() is None:
            fleet.kill()
            fleet.wait()
        link.close()
    rep = json.loads(out) if out.strip() else {}
    summ = summarize(scenario, st.records)
    used = sum(len(r.receiver_ids) for r in st.records)
    lost_down = sum(a.get("fault_down_lost", 0) for a in rep.get("aircraft", {}).values())
    lost_up = sum(a.get("fault_up_lost", 0) for a in rep.get("aircraft", {}).values())
    return {
        "loss": loss,
        "jitter_ms": jitter_ms,
        "steps_planned": len(st.records),
        "radar_used": used,
        "radar_sent": steps * scenario.n_vehicles,
        "stale": st.counters.stale,
        "duplicates": st.counters.duplicates,
        "retries": st.commander.retries,
        "datagrams_lost_up": lost_up,
        "datagrams_lost_down": lost_down,
        "link_rejected": link.stats.rejected,
        "pos_rmse_m": summ["pos_rmse_m"],
        "ended": res.reason,
    }


def reference_rmse(scenario: Scenario, seed: int, duration_s: float) -> float:
    """pos RMSE of the lossless loop (in process, same planner and seed)."""
    recs = simulate.run(scenario, "ml", "trace", seed, duration_s=duration_s)
    return float(summarize(scenario, recs)["pos_rmse_m"])


def main(argv: list[str] | None = None) -> int:
    """Run the grid and print the table."""
    ap = argparse.ArgumentParser(prog="python -m muav.faultgrid")
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--loss", default="0,0.1,0.2,0.4", help="comma-separated probabilities")
    ap.add_argument("--jitter-ms", default="0,100,300", help="comma-separated, vehicle ms")
    ap.add_argument("--duration", type=float, default=300.0, help="vehicle seconds per run")
    ap.add_argument("--speedup", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario)
    ref = reference_rmse(scenario, args.seed, args.duration)
    rows = []
    for loss in (float(x) for x in args.loss.split(",")):
        for jit in (float(x) for x in args.jitter_ms.split(",")):
            row = run_cell(args.scenario, loss, jit, args.duration, args.speedup, args.seed)
            row["rmse_ratio"] = (row["pos_rmse_m"] / ref) if row["pos_rmse_m"] else None
            rows.append(row)
            if not args.json:
                print(f"  ... loss {loss:g} jitter {jit:g} ms: pos RMSE {row['pos_rmse_m']:.2f} m",
                      file=sys.stderr)
    machine = f"{os.cpu_count()} CPUs, {os.uname().machine}, Python {sys.version.split()[0]}"
    if args.json:
        print(json.dumps({"reference_pos_rmse_m": ref, "rows": rows, "machine": machine,
                          "date": time.strftime("%Y-%m-%d")}, indent=2))
        return 0
    print(f"{args.scenario}, {args.duration:g} s at {args.speedup:g}x realtime, seed {args.seed}, "
          f"faults both ways; lossless reference pos RMSE {ref:.2f} m; "
          f"{time.strftime('%Y-%m-%d')}, {machine}")
    print()
    print("| loss | jitter ms | steps planned | radar used / sent | stale | dup | retries "
          "| pos RMSE m | x lossless |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['loss']:g} | {r['jitter_ms']:g} | {r['steps_planned']} | "
              f"{r['radar_used']} / {r['radar_sent']} | {r['stale']} | {r['duplicates']} | "
              f"{r['retries']} | {r['pos_rmse_m']:.2f} | {r['rmse_ratio']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
