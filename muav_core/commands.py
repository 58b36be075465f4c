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
    int_in,
    make_dir,
    non_negative_int,
    output_dir,
    positive_float,
    positive_int,
    scenario_spec,
)
from muav_core.config import AMBIGUOUS_PLANS, COSTS, PLANNERS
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
        "(brute force: 2 and 3), one whole epoch (track manager and plan: 'track+ml' "
        "with one hypothesis at 2 and 64 receivers, 'track+discriminate' with two) and "
        "the search of an epoch's solutions ('initiation', 'watch'), and print the median "
        "and 90th percentile per row; progress goes to stderr.",
    )
    b.add_argument("--json", action="store_true", help="print a JSON list of rows on stdout")
    b.add_argument("--repeats", type=positive_int, default=50,
                   help=default_help("timed decisions per row (brute force with 3: 2)"))
    b.add_argument("--scenario", default="paper", type=scenario_spec,
                   help=default_help(SCENARIO_HELP + " (its prior and planner options)"))
    b.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    b.set_defaults(func=run_bench)  # fmt: skip

    t = sub.add_parser(
        "tracks",
        help="sweep track initiation without a prior and after restarts: wrong, flagged, time",
        description="Fly random geometries (the Monte Carlo study's) and the paper's scenario "
        "in process, the track found without a prior and after a restart without the log, "
        "with 2 and 3 receivers; report how many runs end on a wrong track, whether the "
        "track manager flagged each one, the time to confirmation and false calls on "
        "correct tracks, with 95% confidence intervals. Writes rows.csv and report.md to "
        "--out; progress goes to stderr.",
    )
    t.add_argument("--out", required=True, type=output_dir, metavar="DIR",
                   help="output directory, created if missing (required)")
    t.add_argument("--runs", type=positive_int, default=300,
                   help=default_help("random geometries per team size and start"))
    t.add_argument("--paper-seeds", type=non_negative_int, default=20,
                   help=default_help("paper-scenario seeds, each restarted at 7 times "
                                     "(0: none)"))
    t.add_argument("--after", type=positive_float, default=180.0, metavar="S",
                   help=default_help("seconds flown after the start or restart"))
    t.add_argument("--starts", choices=("all", "none", "restarts"), default="all",
                   help=default_help("which starts: no prior, restarts, or both"))
    t.add_argument("--receivers", type=int_in(2, 250), nargs="+", default=[2, 3],
                   metavar="N", help=default_help("team sizes of the random geometries"))
    t.add_argument("--workers", type=int_in(1, 64), default=2,
                   help=default_help("processes"))
    t.add_argument("--ambiguous-plan", choices=AMBIGUOUS_PLANS, default=None,
                   help="what to plan on while ambiguous (default: the scenario's, "
                   "discriminate)")
    t.set_defaults(func=run_tracks)  # fmt: skip


def run_simulate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    check_duration(args.duration, scenario.dt_s)
    make_dir(args.out, "--out")
    from muav_core import planners, simulate  # after the checks: they take a second
    from muav_core.report import write_run

    seed = scenario.seed if args.seed is None else args.seed
    t0 = time.perf_counter()
    try:
        loop = simulate.run_loop(scenario, args.planner, args.cost, seed, args.duration)
    except planners.PlannerError as exc:
        print(f"muav simulate: {exc}", file=sys.stderr)
        return 2
    records = loop.records
    wall = time.perf_counter() - t0
    meta: dict[str, Any] = {"planner": args.planner, "cost": args.cost, "seed": seed,
                            "wall_s": wall, "track": loop.track.summary()}  # fmt: skip
    if not records:
        print(f"muav simulate: run failed: {track_unconfirmed(meta['track'])}", file=sys.stderr)
        return 1
    limits = simulate.scenario_turn_limits(scenario)
    meta["reach"] = simulate.reach_summary(scenario, limits, records, {})
    summary = write_run(args.out, scenario, meta, records, figures=not args.no_figures)
    failure = track_lost(summary) or track_unconfirmed(summary["track"])
    missing = [] if args.no_figures else missing_outputs(
        args.out, ("trajectories.png", "criterion.png"))  # fmt: skip
    if failure is None and missing:
        failure = "not written: " + ", ".join(missing)
    print(json.dumps(summary, indent=2))
    print(f"outputs in {args.out}/ (summary.json, steps.csv, trajectories.png, criterion.png)")
    if summary["track"].get("inconsistent_epochs"):
        first = summary["track"]["warnings"][0]["t_s"]
        print(f"muav simulate: warning: track inconsistent in "
              f"{summary['track']['inconsistent_epochs']} epochs from t = {first:g} s: its "
              "innovations are too large for the noise model while the track is held "
              "(is the measurement noise wrong?)", file=sys.stderr)  # fmt: skip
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


def track_unconfirmed(track: dict[str, Any]) -> str | None:
    """Why a run ended without a confirmed track (its ``summary.json`` ``track``), else None.

    Judged by the track manager from the measurements alone
    (:mod:`muav_core.trackmanager`), never from the truth.
    """
    status = track.get("status")
    if status == "confirmed":
        return None
    lead = track.get("leading_probability")
    if status == "ambiguous":
        return (f"no confirmed track at the end: ambiguous between {track.get('hypotheses')} "
                f"hypotheses (the leading one at probability {lead:.3f}); fly longer, or a "
                "third receiver removes the two-receiver mirror solutions")  # fmt: skip
    if status == "lost":
        return ("no confirmed track at the end: the track was lost (its innovations failed "
                "the integrity test) and not yet found again")
    if track.get("hypotheses"):
        return "no confirmed track at the end: the track is still tentative (too few epochs)"
    return ("no track at the end: no epoch had measurements from two receivers that a target "
            "could explain")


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


def track_rows(scenario_spec: str, repeats: int) -> list[dict[str, Any]]:
    """Median and p90 time of one whole epoch: the track manager's step and the plan.

    ``track+ml``: one confirmed hypothesis, the ML plan, at 2 and 64 receivers.
    ``track+discriminate``: two receivers without a prior, while the target and its
    mirror are both alive (the ambiguity is a two-receiver one), the discriminating plan.
    ``initiation`` (2 and 250 receivers) and ``watch`` (2): the search of an epoch's
    solutions (:func:`muav_core.initiation.solutions`) an initiation runs once and a
    confirmed two-receiver track every ``[track] watch_epochs``.
    """
    from dataclasses import replace

    import numpy as np

    from muav_core import simulate, world
    from muav_core.trackmanager import TrackManager

    base = load_scenario(scenario_spec)
    rows = []
    for label, n in (("track+ml", 2), ("track+ml", 64), ("track+discriminate", 2)):
        rng = np.random.default_rng(n)
        pos = rng.uniform(-2000.0, 2000.0, (n, 2))
        vel = np.column_stack([np.full(n, 10.0), np.zeros(n)])
        sc = base
        if label == "track+discriminate":
            sc = base.replace(filter=replace(base.filter, prior="none"),
                              track=replace(base.track, prune_probability=0.0,
                                            confirm_probability=1.0 - 1e-12))  # fmt: skip
        truth = world.make_truth(sc, sc.seed, extra_steps=repeats + 4)

        def epoch(k: int, sc: Any = sc, truth: Any = truth, pos: Any = pos,
                  vel: Any = vel) -> list[Any]:
            t = float(k)
            return [world.synthesize(sc, sc.seed, truth, t, i + 1, *(pos[i] + vel[i] * t),
                                     *vel[i]) for i in range(len(pos))]  # fmt: skip

        track = TrackManager(sc, sc.seed)
        prev = {i + 1: 0.0 for i in range(n)}
        for k in range(3):  # warm-up, and past the initiation
            simulate.decide(track, epoch(k), prev, "ml", "trace", sc)
        times = []
        for k in range(3, 3 + repeats):
            meas = epoch(k)
            t0 = time.perf_counter()
            simulate.decide(track, meas, prev, "ml", "trace", sc)
            times.append((time.perf_counter() - t0) * 1e3)
        rows.append({"planner": label, "cost": "trace", "n": n,
                     "median_ms": round(float(np.median(times)), 4),
                     "p90_ms": round(float(np.percentile(times, 90)), 4),
                     "hypotheses": len(track.hypotheses())})  # fmt: skip
    # The searches an initiation (and, every 5 epochs, a two-receiver watch) runs once.
    from muav_core import initiation

    for label, n, grid in (("initiation", 2, 201), ("initiation", 250, 201), ("watch", 2, 121)):
        rng = np.random.default_rng(n)
        pos = rng.uniform(-2000.0, 2000.0, (n, 2))
        truth = world.make_truth(base, base.seed)
        meas = [world.synthesize(base, base.seed, truth, 0.0, i + 1, float(pos[i, 0]),
                                 float(pos[i, 1]), 10.0, 0.0) for i in range(n)]  # fmt: skip
        centre, half = initiation.search_box(meas)
        starts = 24 if grid == 201 else 12
        times = []
        for _ in range(max(3, repeats // 5)):
            t0 = time.perf_counter()
            initiation.solutions(meas, centre, half, base.filter.speed_std_mps, grid_n=grid,
                                 n_starts=starts)  # fmt: skip
            times.append((time.perf_counter() - t0) * 1e3)
        rows.append({"planner": label, "cost": "-", "n": n,
                     "median_ms": round(float(np.median(times)), 4),
                     "p90_ms": round(float(np.percentile(times, 90)), 4)})  # fmt: skip
    return rows


def run_bench(args: argparse.Namespace) -> int:
    progress = Progress("muav bench", 0, "rows", stream=None if args.no_progress else sys.stderr)
    rows = bench_rows(args.scenario, args.repeats, progress)
    rows += track_rows(args.scenario, args.repeats)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'planner':18} {'cost':8} {'n':>3} {'median_ms':>10} {'p90_ms':>10}")
    for r in rows:
        cells = f"{r['planner']:18} {r['cost']:8} {r['n']:>3}"
        print(f"{cells} {r['median_ms']:>10.4f} {r['p90_ms']:>10.4f}")
    return 0


def run_tracks(args: argparse.Namespace) -> int:
    """``muav tracks``: the track-initiation sweep (:mod:`muav_core.experiments.tracksweep`)."""
    make_dir(args.out, "--out")
    from muav_core.experiments import tracksweep as ts

    kw: dict[str, Any] = {"after_s": args.after, "ambiguous_plan": args.ambiguous_plan}
    restarts = [f"restart@{t:g}" for t in ts.RESTART_TIMES_S]
    starts = {"all": ["none", *restarts], "none": ["none"], "restarts": restarts}[args.starts]
    tasks = ts.tasks_for("mc", args.runs, args.receivers, starts, **kw)
    if args.starts != "none":
        paper_restarts = [f"restart@{t:g}" for t in ts.PAPER_RESTART_TIMES_S]
        tasks += ts.tasks_for("paper", args.paper_seeds, (2,), paper_restarts, **kw)
    from muav_core.experiments.montecarlo import SweepInterrupted

    progress = Progress("muav tracks", len(tasks), "runs")
    t0 = time.perf_counter()
    try:
        rows = ts.run_tasks(tasks, args.workers, lambda n: progress.step(n))
    except SweepInterrupted as stop:
        if stop.rows:
            ts.write_csv(args.out / "rows.csv", stop.rows)
            print(f"muav tracks: interrupted after {len(stop.rows)} of {len(tasks)} runs; "
                  f"kept in {args.out}/: rows.csv", file=sys.stderr)  # fmt: skip
        else:
            print("muav tracks: interrupted; nothing written", file=sys.stderr)
        return 130
    wall = time.perf_counter() - t0
    ts.write_csv(args.out / "rows.csv", rows)
    lines = ["# Track initiation sweep", "",
             f"{len(rows)} runs in {wall:.0f} s; each flown {args.after:g} s after its start "
             "or restart; wrong: final error > 50 m; flagged: final status not confirmed.",
             "", *ts.summary_lines(rows)]  # fmt: skip
    (args.out / "report.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[4:]))
    print(f"outputs in {args.out}/ (rows.csv, report.md)")
    return 0
