"""``muav simulate`` and ``muav bench``: the core's subcommands."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from muav_core.cliargs import (
    check_duration,
    default_help,
    make_dir,
    non_negative_int,
    output_dir,
    positive_float,
    positive_int,
    scenario_spec,
)
from muav_core.config import COSTS, PLANNERS
from muav_core.progress import Progress
from muav_core.sources import SCENARIO_HELP, load_scenario

# The engine (filterpy, scipy, matplotlib) is imported inside the commands, not here: every
# `muav` invocation builds the whole parser, and `muav vehicles` must start in well under 3 s.


def register(sub: Any) -> None:
    p = sub.add_parser(
        "simulate",
        help="run the closed loop in process (no MAVLink)",
        description="Fly the scenario's closed loop (truth, radar, EKF, planner) in this "
        "process with no MAVLink, and write summary.json, steps.csv and the figures to --out.",
    )
    p.add_argument("--scenario", default="paper", type=scenario_spec,
                   help=default_help(SCENARIO_HELP))
    p.add_argument("--planner", choices=PLANNERS, default="ml",
                   help=default_help("heading planner"))
    p.add_argument("--cost", choices=COSTS, default="trace",
                   help=default_help("planning criterion"))
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="truth and noise seed (default: the scenario's)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="seconds to fly, at least one step (default: the scenario's)")
    p.add_argument("--out", required=True, type=output_dir, metavar="DIR",
                   help="output directory, created if missing (required)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=run_simulate)

    b = sub.add_parser(
        "bench",
        help="measure planner decision times",
        description="Time one decision of every planner and cost for team sizes 2 to 64 "
        "(brute force: 2 and 3) and print the median and 90th percentile per row; progress "
        "goes to stderr.",
    )
    b.add_argument("--json", action="store_true", help="print a JSON list of rows on stdout")
    b.add_argument("--repeats", type=positive_int, default=50,
                   help=default_help("timed decisions per row (brute force with 3: 2)"))
    b.add_argument("--scenario", default="paper", type=scenario_spec,
                   help=default_help(SCENARIO_HELP + " (its prior and planner options)"))
    b.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    b.set_defaults(func=run_bench)  # fmt: skip


def run_simulate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    check_duration(args.duration, scenario.dt_s)
    make_dir(args.out, "--out")
    from muav_core import planners, simulate  # after the checks: they take a second
    from muav_core.report import write_run

    seed = scenario.seed if args.seed is None else args.seed
    t0 = time.perf_counter()
    try:
        records = simulate.run(scenario, args.planner, args.cost, seed, args.duration)
    except planners.PlannerError as exc:
        print(f"muav simulate: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    meta: dict[str, Any] = {"planner": args.planner, "cost": args.cost, "seed": seed,
                            "wall_s": wall}  # fmt: skip
    limits = simulate.scenario_turn_limits(scenario)
    meta["reach"] = simulate.reach_summary(scenario, limits, records, {})
    summary = write_run(args.out, scenario, meta, records, figures=not args.no_figures)
    failure = track_lost(summary)
    missing = [] if args.no_figures else missing_outputs(
        args.out, ("trajectories.png", "criterion.png"))  # fmt: skip
    if failure is None and missing:
        failure = "not written: " + ", ".join(missing)
    print(json.dumps(summary, indent=2))
    print(f"outputs in {args.out}/ (summary.json, steps.csv, trajectories.png, criterion.png)")
    if failure is not None:
        print(f"muav simulate: run failed: {failure}", file=sys.stderr)
        return 1
    return 0


TRACK_LOST_NEES = 50.0
"""Mean NEES above this (4 for a consistent filter) with a known truth: the track was lost."""


def track_lost(summary: dict[str, Any]) -> str | None:
    """``track lost: ...`` when a run's mean NEES says the filter lost the target, else None."""
    nees = summary.get("nees_mean")
    if nees is not None and not nees <= TRACK_LOST_NEES:
        return (f"track lost: mean NEES {nees:.3g} > {TRACK_LOST_NEES:g} (position RMSE "
                f"{summary.get('pos_rmse_m', float('nan')):.1f} m)")  # fmt: skip
    return None


def missing_outputs(out: Any, names: tuple[str, ...]) -> list[str]:
    """The files of ``names`` not written (or empty) in folder ``out``."""
    from pathlib import Path

    paths = [(n, Path(out) / n) for n in names]
    return [n for n, p in paths if not p.is_file() or p.stat().st_size == 0]


def _team(n: int, rng: Any) -> Any:
    import numpy as np

    from muav_core import planners

    pos = rng.uniform(-2000.0, 2000.0, (n, 2))
    hdg = rng.uniform(-np.pi, np.pi, n)
    return planners.Team(
        receiver_ids=tuple(range(1, n + 1)),
        pos_m=pos,
        heading_rad=hdg,
        airspeed_mps=np.full(n, 10.0),
        prev_cmd_rad=hdg.copy(),
    )


def bench_rows(
    scenario_spec: str, repeats: int, progress: Progress | None = None
) -> list[dict[str, Any]]:
    """Median and p90 decision time per planner, cost and team size.

    ``progress`` (its ``total`` set here) is stepped once per row.
    """
    import numpy as np

    from muav_core import planners
    from muav_core.tracker import Tracker

    scenario = load_scenario(scenario_spec)
    estimate = Tracker.from_scenario(scenario, scenario.seed).estimate
    sizes = {"brute": (2, 3), "ml": (2, 4, 8, 16, 32, 64), "guarded": (2, 4, 8, 16, 32, 64)}
    if progress is not None:
        progress.total = len(COSTS) * sum(len(ns) for ns in sizes.values())
    rows = []
    for cost in COSTS:
        for name, ns in sizes.items():
            for n in ns:
                reps = repeats if not (name == "brute" and n >= 3) else 2
                team = _team(n, np.random.default_rng(n))
                planners.plan(name, cost, estimate, team, scenario)  # warm-up
                times = []
                for _ in range(reps):
                    t0 = time.perf_counter()
                    planners.plan(name, cost, estimate, team, scenario)
                    times.append((time.perf_counter() - t0) * 1e3)
                rows.append(
                    {
                        "planner": name,
                        "cost": cost,
                        "n": n,
                        "median_ms": round(float(np.median(times)), 4),
                        "p90_ms": round(float(np.percentile(times, 90)), 4),
                    }
                )
                if progress is not None:
                    progress.step(label=f"{name} {cost} n={n}")
    return rows


def run_bench(args: argparse.Namespace) -> int:
    progress = Progress("muav bench", 0, "rows", stream=None if args.no_progress else sys.stderr)
    rows = bench_rows(args.scenario, args.repeats, progress)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'planner':8} {'cost':8} {'n':>3} {'median_ms':>10} {'p90_ms':>10}")
    for r in rows:
        cells = f"{r['planner']:8} {r['cost']:8} {r['n']:>3}"
        print(f"{cells} {r['median_ms']:>10.4f} {r['p90_ms']:>10.4f}")
    return 0
