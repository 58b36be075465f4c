"""``muav tracks``: how often the track manager ends on a wrong track, and whether it says so.

Each run flies one closed loop in process (:func:`muav_core.simulate.run_loop`) and
starts its track in one of two ways:

``none``
    ``[filter] prior = "none"``: the station knows nothing of the target and finds it
    from the measurements; the run lasts ``after_s``.
``restart@T``
    The scenario's prior, and at ``T`` s the track manager is replaced by a new one
    holding only that prior drawn at t = 0 (a station restarted without its log);
    the run lasts ``T + after_s``.

Geometries are the Monte Carlo study's (``mc:SEED:i``, :func:`muav_core.sources.random_scenario`)
or the paper's scenario with seed ``i``, flown with the innovation gate and the integrity
test on (the Monte Carlo study turns both off). The truth judges, after the run, and never
informs: a run *ends wrong* when the final estimate is more than ``wrong_m`` from the
truth, and is *flagged* when its final status is anything but ``confirmed`` (the exit
code 1 of ``muav simulate``). A *false call* is a change from ``confirmed`` to
``ambiguous`` or ``lost`` while the estimate was within ``wrong_m`` of the truth.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from muav_core.experiments.stats import wilson_interval

RESTART_TIMES_S = (10.0, 30.0, 60.0, 120.0)
"""Restart times of the random-geometry sweep [s]."""
PAPER_RESTART_TIMES_S = (10.0, 30.0, 60.0, 120.0, 240.0, 480.0, 720.0)
"""Restart times of the paper-scenario sweep [s]."""


@dataclass(frozen=True)
class SweepTask:
    """One run of the sweep (module docstring)."""

    geometry: str  # "mc" or "paper"
    index: int
    n_uav: int
    start: str  # "none" or "restart@T"
    master_seed: int = 0
    after_s: float = 180.0
    planner: str = "guarded"
    cost: str = "trace"
    wrong_m: float = 50.0
    ambiguous_plan: str | None = None  # [track] ambiguous_plan; None: the scenario's


def scenario_of(task: SweepTask) -> tuple[Any, int]:
    from muav_core import config, sources
    from muav_core.config import FilterConfig

    if task.geometry == "paper":
        sc = config.paper_scenario()
        seed = task.index
    else:
        sc, geo = sources.random_scenario(task.master_seed, task.index, 900.0, n_uav=task.n_uav)
        seed = sc.seed
    # The study judges the track manager as a station runs it: gate and integrity test on.
    sc = sc.replace(filter=replace(sc.filter, gate_probability=FilterConfig().gate_probability),
                    track=replace(sc.track, integrity=True))
    if task.start == "none":
        sc = sc.replace(filter=replace(sc.filter, prior="none"))
    if task.ambiguous_plan is not None:
        sc = sc.replace(track=replace(sc.track, ambiguous_plan=task.ambiguous_plan))
    return sc, seed


def run_task(task: SweepTask) -> dict[str, Any]:
    """One run's row: how it ended, by the truth and by the track manager."""
    from muav_core import simulate

    sc, seed = scenario_of(task)
    restart = None if task.start == "none" else float(task.start.split("@", 1)[1])
    t0 = restart or 0.0
    run = simulate.run_loop(sc, task.planner, task.cost, seed, t0 + task.after_s,
                            restart_s=restart)  # fmt: skip
    recs = [r for r in run.records if r.t_s >= t0 - 1e-9]
    err = {round(r.t_s, 6): float(np.hypot(*(r.x[:2] - r.truth[:2]))) for r in recs}
    final_err = err[max(err)] if err else math.inf
    track = run.track
    confirmed = next((t for t, s in track.history if s == "confirmed" and t >= t0 - 1e-9), None)
    false_calls = 0
    was_confirmed = False
    for t, s in track.history:
        if t < t0 - 1e-9:
            continue
        if s == "confirmed":
            was_confirmed = True
        elif was_confirmed and s in ("ambiguous", "lost"):
            # The call is judged by the track it was made on: the estimate of the epoch
            # before it, against the truth.
            before = [e for tt, e in err.items() if tt < t - 1e-9]
            if before and before[-1] <= task.wrong_m:
                false_calls += 1
    wrong = not final_err <= task.wrong_m
    return {
        "geometry": task.geometry, "index": task.index, "n_uav": task.n_uav,
        "start": task.start, "final_error_m": final_err, "final_status": track.status,
        "wrong": wrong, "flagged": track.status != "confirmed",
        "confirmed_after_s": None if confirmed is None else confirmed - t0,
        "false_calls": false_calls, "initiations": track.initiations,
        "max_hypotheses": track.max_hypotheses_seen,
    }  # fmt: skip


def tasks_for(
    geometry: str, runs: int, n_uavs: Sequence[int], starts: Sequence[str], **kw: Any
) -> list[SweepTask]:
    """Every (start, team size, geometry index) of a sweep."""
    return [SweepTask(geometry, i, n, s, **kw) for s in starts for n in n_uavs
            for i in range(runs)]  # fmt: skip


def run_tasks(
    tasks: Sequence[SweepTask], workers: int, progress: Callable[[int], None]
) -> list[dict[str, Any]]:
    """Run in this process (``workers == 1``) or a spawned pool; rows in task order.

    Raises
    ------
    muav_core.experiments.montecarlo.SweepInterrupted
        On an interrupt, with the finished rows.
    """
    from muav_core.experiments.montecarlo import run_pool

    return run_pool(run_task, tasks, workers, progress)


def _groups(rows: Sequence[Mapping[str, Any]]) -> Iterator[tuple[str, list[Mapping[str, Any]]]]:
    keys: dict[tuple[str, int, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        start = "restart" if str(r["start"]).startswith("restart") else "none"
        keys.setdefault((str(r["geometry"]), int(r["n_uav"]), start), []).append(r)
    for (g, n, s), group in sorted(keys.items()):
        yield f"{g} N={n} {'no prior' if s == 'none' else 'restarts'}", group


def _ci(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} ({100 * k / n:.1f}%, 95% CI {100 * lo:.1f}-{100 * hi:.1f}%)" if n else "-"


def summary_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """A markdown table: wrong, flagged, silent, confirmation times, false calls."""
    out = ["| runs | wrong at the end | of them flagged | silent wrong "
           "| confirmed (median / p90 s) | never confirmed | false calls (runs) |",
           "|---|---|---|---|---|---|---|"]
    for label, g in _groups(rows):
        n = len(g)
        wrong = [r for r in g if r["wrong"]]
        flagged = sum(1 for r in wrong if r["flagged"])
        silent = len(wrong) - flagged
        conf = [float(r["confirmed_after_s"]) for r in g if r["confirmed_after_s"] is not None]
        times = f"{np.median(conf):.0f} / {np.percentile(conf, 90):.0f}" if conf else "-"
        false = sum(1 for r in g if r["false_calls"] and not r["wrong"])
        correct = n - len(wrong)
        out.append(f"| {label}: {n} | {_ci(len(wrong), n)} | {flagged}/{len(wrong)} | "
                   f"{_ci(silent, n)} | {times} | {n - len(conf)} | {_ci(false, correct)} |")
    return out


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Every run's row."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
