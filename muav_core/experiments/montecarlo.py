"""``muav montecarlo``: the paper's random-scenario study (section V), on a pool or Dask.

Scenarios (our reading of section V; the paper gives only the area):

- the target and every aircraft start uniformly in the square
  ``[0, area] x [0, area]`` (north, east) with ``area = 1000 m``; the base
  station (transmitter, origin of the frame) sits at its south-west corner;
- every heading (the aircraft's and the target's course) is uniform in
  ``[0, 360)`` degrees; the target flies at the paper's 20 m/s, the aircraft at
  10 m/s, ``alpha_psi = 1/s``;
- the tracker's innovation gate is off (``filter.gate_probability = 1``), as
  in the paper's EKF: the simulated measurements have no clutter, and with the
  gate on a 100 m prior near the base occasionally rejects a good measurement,
  which leaves a one-receiver team for which the ``info`` criterion is undefined;
- everything else is the paper preset (``Q = R = 10 I``, dt = 1 s, prior
  ``truth + N(0, diag(100^2, 100^2, 10^2, 10^2))``, no wind, truth without
  process noise), brute force on the 1 degree joint grid (``--brute-grid-deg``
  changes it, and the report says so).

Run ``i`` of master seed ``S`` draws its geometry and its simulation seed from
``numpy.random.default_rng([S, i])`` only, and every planner of a run shares
that simulation seed (common random numbers). So a run's figures depend on
``(S, i, duration)`` only: never on the number of workers, the engine or the
order in which runs finish. Timing columns (names containing ``_ms_``:
planner times and ``cpu_ms_run``, the run's CPU time) are measurements and the
only columns that vary between repetitions.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from muav_core import costs, simulate, sources
from muav_core.config import COSTS, Scenario
from muav_core.experiments import metrics, stats
from muav_core.report import StepRecord

F64 = NDArray[np.float64]

MC_PLANNERS = ("brute", "ml", "guarded")
TESTED = ("ml", "guarded")


@dataclass(frozen=True)
class Task:
    """One Monte Carlo run: everything its result depends on."""

    master_seed: int
    index: int
    duration_s: float
    area_m: float = sources.MC_AREA_M
    target_speed_mps: float = sources.MC_TARGET_SPEED_MPS
    n_uav: int = sources.MC_N_UAV
    brute_grid_deg: float = 1.0  # planner.grid_step_deg of the brute-force reference
    # Also fly brute force on this grid and judge it like ml and guarded (check_name):
    # a planner that is brute force too, to within a grid step, measures the criterion.
    check_grid_deg: float | None = None
    check_offset_deg: float = 0.0  # heading of that grid's first point
    filter_iterations: int = 1  # filter.iterations: 1 is the paper's EKF, more the iterated EKF
    regret: bool = False  # also record each judged planner's one-step regret at every decision


def check_name(grid_deg: float, offset_deg: float = 0.0) -> str:
    """Planner label of the ``--check-grid-deg`` brute force: ``brute2``, ``brute1+0.5``."""
    return f"brute{grid_deg:g}" + (f"{offset_deg:+g}" if offset_deg else "")


def tested_planners(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The planners judged against brute force in ``rows``: ml, guarded and any check."""
    found = dict.fromkeys(k.split("_")[1] for k in (rows[0] if rows else {}) if
                          k.endswith("_excess"))  # fmt: skip
    return [*TESTED, *(p for p in found if p not in TESTED)]


def random_scenario(task: Task, base: Scenario | None = None) -> tuple[Scenario, dict[str, Any]]:
    """The random scenario of ``task`` and its initial geometry (module docstring).

    :func:`muav_core.sources.random_scenario` with the task's settings: the same
    scenario ``--scenario mc:SEED:RUN`` flies.

    Returns
    -------
    scenario : Scenario
    geometry : dict
        ``sim_seed``, target position and course, aircraft positions and
        headings, and the initial smallest aircraft separation.
    """
    return sources.random_scenario(
        task.master_seed,
        task.index,
        task.duration_s,
        area_m=task.area_m,
        target_speed_mps=task.target_speed_mps,
        n_uav=task.n_uav,
        brute_grid_deg=task.brute_grid_deg,
        filter_iterations=task.filter_iterations,
        base=base,
    )


REGRET_THRESHOLD = 0.01
"""``--regret``: a run fails per decision when a command is this much worse than brute force's."""


def regret_series(reference: Scenario, cost: str, records: Sequence[StepRecord]) -> F64:
    """One-step regret at every decision of a flown loop.

    At each record's state (estimate, team, previous commands) brute force plans
    on ``reference``'s grid; the regret is :func:`stats.relative_excess` of the
    criterion at the loop's command over brute force's optimum: 0 for brute
    force's own command, negative where a planner beats the grid.
    """
    from muav_core import planners
    from muav_core.types import TargetEstimate

    reg = np.empty(len(records))
    for k, r in enumerate(records):
        team = planners.Team(
            r.receiver_ids, r.uav_pos_m, r.uav_heading_rad, r.uav_airspeed_mps, r.prev_cmd_rad
        )
        best = planners.plan("brute", cost, TargetEstimate(r.t_s, r.x, r.P), team, reference)
        reg[k] = float(stats.relative_excess(r.cost, best.cost, costs.SENSE[cost]))
    return reg


def _fly(
    scenario: Scenario, planner: str, cost: str, label: str, row: dict[str, Any],
    errors: list[str], regret_reference: Scenario | None = None,
) -> dict[str, float]:
    """One closed loop's figures, also written to ``row`` as ``{cost}_{label}_{figure}``.

    With ``regret_reference`` also ``{cost}_{label}_max_regret`` and
    ``_mean_regret`` (:func:`regret_series` against that scenario's brute force).
    A loop that raises gives NaN figures and an entry in ``errors``.
    """
    regret = (math.nan, math.nan)
    try:
        records = simulate.run(scenario, planner, cost)
        figs = metrics.run_figures(scenario, cost, records)
        if regret_reference is not None:
            reg = regret_series(regret_reference, cost, records)
            regret = (float(reg.max()), float(reg.mean()))
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        errors.append(f"{cost}/{label}: {exc}")
        figs = dict.fromkeys(metrics.FIGURES, math.nan)
    for key, value in figs.items():
        row[f"{cost}_{label}_{key}"] = value
    if regret_reference is not None:
        row[f"{cost}_{label}_max_regret"], row[f"{cost}_{label}_mean_regret"] = regret
    return figs


def run_task(task: Task) -> dict[str, Any]:
    """Run one random scenario under every cost and planner; one CSV row.

    Columns: ``run``, ``master_seed``, the geometry of :func:`random_scenario`,
    then ``{cost}_{planner}_{figure}`` for the figures of
    :func:`muav_core.experiments.metrics.run_figures`, and
    ``{cost}_{planner}_excess`` (relative excess of the time-averaged criterion
    over brute force's, :func:`muav_core.experiments.stats.relative_excess`)
    for ``ml`` and ``guarded``; with ``task.regret`` also their
    ``{cost}_{planner}_max_regret`` and ``_mean_regret`` (:func:`regret_series`).
    A run that raises is not dropped: its figures are NaN (a NaN excess counts
    as a failure) and ``errors`` says why.
    """
    cpu0 = time.process_time()  # measurement for the report only (column cpu_ms_run)
    scenario, geometry = random_scenario(task)
    row: dict[str, Any] = {"run": task.index, "master_seed": task.master_seed}
    row.update(geometry)
    errors: list[str] = []
    for cost in COSTS:
        ref = scenario if task.regret else None
        figs = {
            p: _fly(scenario, p, cost, p, row, errors, ref if p in TESTED else None)
            for p in MC_PLANNERS
        }
        judged = list(TESTED)
        if task.check_grid_deg is not None:
            name = check_name(task.check_grid_deg, task.check_offset_deg)
            judged.append(name)
            check = scenario.replace(
                planner=dataclasses.replace(
                    scenario.planner,
                    grid_step_deg=task.check_grid_deg,
                    grid_offset_deg=task.check_offset_deg,
                )
            )
            figs[name] = _fly(check, "brute", cost, name, row, errors, ref)
        brute_mean = figs["brute"]["criterion_mean"]
        for planner in judged:
            row[f"{cost}_{planner}_excess"] = float(
                stats.relative_excess(
                    figs[planner]["criterion_mean"], brute_mean, costs.SENSE[cost]
                )
            )
    row["errors"] = "; ".join(errors)
    row["cpu_ms_run"] = (time.process_time() - cpu0) * 1e3
    return row


def one_step_regret(scenario: Scenario, cost: str, planner: str) -> dict[str, Any]:
    """Replay ``planner``'s closed loop and plan brute force at each of its decisions.

    Separates the two ways a planner can end up worse than brute force over a
    run: a *planning* failure (its command is worse than the 1 degree grid
    optimum at the same state: a large one-step regret) and a *closed-loop
    divergence* (near-optimal commands at every step, but a different branch of
    the greedy one-step trajectory, which brute force follows only by
    construction).

    Returns
    -------
    dict
        ``criterion_mean`` of the replayed run, ``max_regret`` and
        ``mean_regret`` (relative, :func:`stats.relative_excess` of the planner's
        criterion at its command over brute force's at the same state) and
        ``steps_regret_over_1pct``.
    """
    records = simulate.run(scenario, planner, cost)
    reg = regret_series(scenario, cost, records)
    return {
        "criterion_mean": metrics.time_averaged(cost, records),
        "max_regret": float(reg.max()),
        "mean_regret": float(reg.mean()),
        "steps_regret_over_1pct": int((reg > 0.01).sum()),
    }


def diagnose(
    rows: Sequence[Mapping[str, Any]],
    duration_s: float,
    threshold: float = 0.10,
    grid_deg: float = 1.0,
    filter_iterations: int = 1,
) -> list[dict[str, Any]]:
    """One-step regret of every failing (run, cost, planner) at ``threshold``.

    Rows may come from :func:`run_task` or from ``runs.csv`` (strings): a run is
    rebuilt from its master seed and index, so ``reproduced`` checks that the
    replay gives the run's recorded criterion exactly.
    """
    out = []
    for r in rows:
        task = Task(
            int(r["master_seed"]),
            int(r["run"]),
            duration_s,
            brute_grid_deg=grid_deg,
            filter_iterations=filter_iterations,
        )
        for cost in COSTS:
            for planner in TESTED:
                excess = float(r[f"{cost}_{planner}_excess"])
                if not stats.classify(excess, (threshold,))[0]:
                    continue
                scenario, _ = random_scenario(task)
                d = one_step_regret(scenario, cost, planner)
                recorded = float(r[f"{cost}_{planner}_criterion_mean"])
                out.append(
                    {
                        "run": task.index,
                        "cost": cost,
                        "planner": planner,
                        "excess": excess,
                        "reproduced": d.pop("criterion_mean") == recorded,
                        **d,
                    }
                )
    return out


def diagnosis_lines(diag: Sequence[Mapping[str, Any]]) -> list[str]:
    """Markdown table of :func:`diagnose`."""
    lines = [
        "| run | cost | planner | excess over brute (run) | max one-step regret | "
        "mean one-step regret | steps with regret > 1% | replay identical |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for d in diag:
        lines.append(
            f"| {d['run']} | {d['cost']} | {d['planner']} | {_fmt_pct(d['excess'])} | "
            f"{100 * d['max_regret']:.3f}% | {100 * d['mean_regret']:.4f}% | "
            f"{d['steps_regret_over_1pct']} | {d['reproduced']} |"
        )
    return lines


# --------------------------------------------------------------------------- engines

ProgressFn = Callable[[int], None]


@contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """Child processes started inside inherit one BLAS thread each (no oversubscription)."""
    names = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {n: os.environ.get(n) for n in names}
    for n in names:
        os.environ[n] = "1"
    try:
        yield
    finally:
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


T = TypeVar("T")


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C, SIGTERM or SIGHUP during the sweep, with the runs that had finished.

    Parameters
    ----------
    rows : list of dict
        The finished runs' rows, in task order.
    """

    def __init__(self, rows: list[dict[str, Any]]) -> None:
        super().__init__()
        self.rows = rows


def _in_order(tasks: Sequence[Task], results: Mapping[int, dict[str, Any]]) -> list[dict[str, Any]]:
    return [results[t.index] for t in tasks if t.index in results]


def run_pool(
    fn: Callable[[T], dict[str, Any]], tasks: Sequence[T], workers: int, progress: ProgressFn
) -> list[dict[str, Any]]:
    """``fn`` over ``tasks`` in this process (``workers == 1``) or a spawned process pool;
    the rows in task order.

    Raises
    ------
    SweepInterrupted
        On an interrupt, with the finished rows; the runs not started are cancelled.
    """
    results: dict[int, dict[str, Any]] = {}

    def in_order() -> list[dict[str, Any]]:
        return [results[i] for i in range(len(tasks)) if i in results]

    if workers <= 1:
        try:
            for i, t in enumerate(tasks):
                results[i] = fn(t)
                progress(1)
        except KeyboardInterrupt:
            raise SweepInterrupted(in_order()) from None
        return in_order()
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    with _single_threaded_blas(), ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        futures = {ex.submit(fn, t): i for i, t in enumerate(tasks)}
        try:
            for f in as_completed(futures):
                results[futures[f]] = f.result()
                progress(1)
        except KeyboardInterrupt:
            # Leaving the pool would otherwise wait for every queued and running run: the
            # queued ones are cancelled, the workers stopped. The pool keeps its workers
            # privately, and forgets them on shutdown.
            workers_left = list((getattr(ex, "_processes", None) or {}).values())
            ex.shutdown(wait=False, cancel_futures=True)
            for proc in workers_left:
                proc.terminate()
            raise SweepInterrupted(in_order()) from None
    return in_order()


def run_local(tasks: Sequence[Task], workers: int, progress: ProgressFn) -> list[dict[str, Any]]:
    """Run the study's tasks in this process or a spawned pool (:func:`run_pool`)."""
    return run_pool(run_task, tasks, workers, progress)


DASK_CONNECT_S = 10.0
"""How long ``muav montecarlo --dask`` waits for its scheduler to answer before the sweep."""


def check_dask(address: str, timeout_s: float = DASK_CONNECT_S) -> None:
    """Connect to the scheduler at ``address`` once, before any run is submitted.

    Raises
    ------
    ArgError
        Nothing answered there within ``timeout_s``: the ``--dask`` argument's error.
    """
    from distributed import Client

    from muav_core.cliargs import ArgError

    try:
        Client(address, timeout=timeout_s).close()  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError) as exc:
        why = "" if isinstance(exc, TimeoutError) or "Timed out" in str(exc) else f" ({exc})"
        raise ArgError(f"argument --dask: {address}: no Dask scheduler answered within "
                       f"{timeout_s:g} s{why}; is it running there?") from None  # fmt: skip


def run_dask(tasks: Sequence[Task], address: str, progress: ProgressFn) -> list[dict[str, Any]]:
    """Run tasks on an existing Dask distributed scheduler at ``address``.

    The workers must be able to import ``muav_core`` (same environment).
    """
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise RuntimeError("--dask needs the 'dask' extra: pip install 'muav[dask]'") from exc
    results: dict[int, dict[str, Any]] = {}
    with Client(address) as client:  # type: ignore[no-untyped-call]
        futures = [client.submit(run_task, t, pure=False) for t in tasks]
        index = {f.key: t.index for f, t in zip(futures, tasks, strict=True)}
        try:
            for f in as_completed(futures):  # type: ignore[no-untyped-call]
                results[index[f.key]] = f.result()
                progress(1)
        except KeyboardInterrupt:
            client.cancel(futures)
            raise SweepInterrupted(_in_order(tasks, results)) from None
    return _in_order(tasks, results)


def run_all(
    tasks: Sequence[Task],
    workers: int = 1,
    dask_address: str | None = None,
    show_progress: bool = False,
) -> list[dict[str, Any]]:
    """Run every task on the chosen engine; progress lines on stderr if asked.

    Returns the rows in task order whatever the engine.
    """
    import sys

    from muav_core.progress import Progress

    bar = Progress("muav montecarlo", len(tasks), "runs",
                   stream=sys.stderr if show_progress else None)  # fmt: skip

    def progress(n: int) -> None:
        bar.step(n)

    if dask_address is not None:
        return run_dask(tasks, dask_address, progress)
    return run_local(tasks, workers, progress)


def deterministic_columns(row: Mapping[str, Any]) -> dict[str, Any]:
    """A row without its timing columns: what must not depend on the engine."""
    return {k: v for k, v in row.items() if "_ms_" not in k}


# --------------------------------------------------------------------------- outputs


def failure_table(
    rows: Sequence[Mapping[str, Any]],
    thresholds: Sequence[float] = stats.FAIL_THRESHOLDS,
) -> list[dict[str, Any]]:
    """Failure counts, rates and Wilson 95% intervals per cost, planner and threshold."""
    out = []
    n = len(rows)
    for cost in COSTS:
        for planner in tested_planners(rows):
            excess = np.array([float(r[f"{cost}_{planner}_excess"]) for r in rows])
            flags = stats.classify(excess, thresholds)
            for j, thr in enumerate(thresholds):
                k = int(flags[:, j].sum())
                lo, hi = stats.wilson_interval(k, n)
                out.append(
                    {
                        "cost": cost,
                        "planner": planner,
                        "threshold": thr,
                        "failures": k,
                        "runs": n,
                        "rate": k / n,
                        "ci_low": lo,
                        "ci_high": hi,
                    }
                )
    return out


def any_cost_failures(rows: Sequence[Mapping[str, Any]], planner: str, threshold: float) -> int:
    """Runs in which ``planner`` fails for at least one cost."""
    count = 0
    for r in rows:
        ex = np.array([float(r[f"{c}_{planner}_excess"]) for c in COSTS])
        count += int(stats.classify(ex, (threshold,)).any())
    return count


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Per-run CSV; floats with 17 significant digits."""
    cols = list(rows[0])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in cols])


def plot_failures(path: Path, rows: Sequence[Mapping[str, Any]], threshold: float = 0.10) -> None:
    """Write failures.png (:func:`failures_figure`)."""
    fig = failures_figure(rows, threshold)  # selects the Agg backend before pyplot is imported here
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)


def failures_figure(rows: Sequence[Mapping[str, Any]], threshold: float = 0.10) -> Any:
    """Failures of ``ml`` against its runs' smallest separation and worst H^T H conditioning.

    Every finite point is shown; a singular ``H^T H`` (infinite condition number) is
    drawn as a triangle at the top edge and counted (:mod:`muav_core.plotting`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from muav_core import plotting

    fig, axes = plt.subplots(1, len(COSTS), figsize=(15, 4.9), sharey=True)
    conds = [np.array([float(r[f"{c}_ml_log10_worst_cond_HtH"]) for r in rows]) for c in COSTS]
    y_rng = plotting.axis_range(conds, log=False, reach=math.inf)
    for ax, cost, cond in zip(axes, COSTS, conds, strict=True):
        sep = np.array([float(r[f"{cost}_ml_min_sep_m"]) for r in rows])
        ex = np.array([float(r[f"{cost}_ml_excess"]) for r in rows])
        fail = stats.classify(ex, (threshold,))[:, 0]
        ax.scatter(
            sep[~fail],
            cond[~fail],
            s=14,
            c="tab:blue",
            alpha=0.6,
            label=f"ml within {threshold:.0%} of brute force",
        )
        ax.scatter(
            sep[fail],
            cond[fail],
            s=40,
            c="tab:red",
            marker="x",
            label=f"ml fails (> {threshold:.0%} worse)",
        )
        x_rng = plotting.axis_range(sep, log=True, reach=math.inf)
        plotting.draw_range(ax, x_rng, [(cond, sep, "0.3")], axis="x", what="runs")
        marks = [(sep[~fail], cond[~fail], "tab:blue"), (sep[fail], cond[fail], "tab:red")]
        plotting.draw_range(ax, y_rng.counted(cond), marks, what="runs")
        ax.set_xlabel("smallest UAV separation over the ML run [m]")
        ax.set_title(
            f"{cost}: {int(fail.sum())}/{len(rows)} ml runs fail, fewer is better", fontsize=10
        )
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("log10 worst cond(H^T H) over the ML run [-]\n(higher: worse geometry)")
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle(
        f"ml failures (time-averaged criterion more than {threshold:.0%} worse than brute "
        "force's) against the geometry of the run",
        fontsize=11,
    )
    fig.tight_layout()
    return fig


EXCESS_FLOOR = 1e-6
"""Excess (relative) drawn at the left edge of excess.png: as good as brute force, or better."""


def plot_excess(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write excess.png (:func:`excess_figure`)."""
    fig = excess_figure(rows)  # selects the Agg backend before pyplot is imported here
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)


def excess_figure(rows: Sequence[Mapping[str, Any]]) -> Any:
    """Distribution of the relative excess over brute force, per cost and planner.

    A survival curve: the fraction of runs whose excess is at least x. Excess
    at or below :data:`EXCESS_FLOOR` (as good as brute force, or better) sits at the
    left edge and is counted; a NaN excess (no finite criterion) is not drawn, and
    counted too (it is a failure at every threshold).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    planners = tested_planners(rows)
    colors = {"ml": "tab:orange", "guarded": "tab:green"}
    fig, axes = plt.subplots(1, len(COSTS), figsize=(15, 4.8))
    for ax, cost in zip(axes, COSTS, strict=True):
        notes = []
        for j, planner in enumerate(planners):
            raw = np.array([float(r[f"{cost}_{planner}_excess"]) for r in rows])
            ex = np.sort(raw)
            frac = 1.0 - np.arange(ex.size) / ex.size
            color = colors.get(planner, f"C{4 + j}")
            x = np.maximum(ex, EXCESS_FLOOR) * 100
            ax.step(x, frac, where="post", color=color, label=planner)
            n_floor = int(np.count_nonzero(raw <= EXCESS_FLOOR))
            n_nan = int(np.count_nonzero(np.isnan(raw)))
            note = f"{planner} {n_floor}"
            notes.append(note + (f" ({n_nan} NaN, not drawn)" if n_nan else ""))
        for thr in stats.FAIL_THRESHOLDS:
            ax.axvline(thr * 100, color="grey", ls=":", lw=1)
            ax.text(thr * 100, 0.5, f"{thr:.0%} ", color="grey", fontsize=7, rotation=90,
                    ha="right", va="center", transform=ax.get_xaxis_transform())  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("x: excess of the time-averaged criterion over brute force [%]")
        notes.insert(0, f"runs at the left edge (<= {100 * EXCESS_FLOOR:g} %:")
        notes.insert(1, "as good as brute force or better):")
        ax.set_ylabel("fraction of runs with excess >= x [-]")
        ax.set_title(f"{cost}: lower and further left is better", fontsize=10)
        ax.text(
            0.02, 0.03, "\n".join(notes), transform=ax.transAxes, fontsize=8,
            bbox={"boxstyle": "round", "fc": "white", "ec": "0.6", "alpha": 0.9},
        )  # fmt: skip
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("excess over brute force per run (dotted: the failure thresholds)", fontsize=11)
    fig.tight_layout()
    return fig


def _fmt_pct(x: float) -> str:
    return f"{100.0 * x:.1f}%"


def report_markdown(
    rows: Sequence[Mapping[str, Any]],
    table: Sequence[Mapping[str, Any]],
    meta: Mapping[str, Any],
) -> str:
    """The Monte Carlo report (markdown): set-up, failure table, where we differ."""
    n = len(rows)
    iters = meta.get("filter_iterations", 1)
    filter_note = "" if iters == 1 else f"**iterated EKF, {iters} linearisations per update**; "
    offset = meta.get("check_offset_deg", 0.0)
    lines = [
        "# muav Monte Carlo: ML-phase and guarded planners against brute force",
        "",
        f"- runs: {n}, duration {meta['duration_s']:g} s each, master seed {meta['seed']}",
        f"- engine: {meta['engine']}; wall time {meta['wall_s']:.1f} s "
        f"({meta['wall_s'] / 60:.2f} min) on {meta['machine']}, {meta['date']}",
        "- scenario: target and 2 UAVs uniform in [0, 1000] x [0, 1000] m (north, east), "
        "base (transmitter) at the origin = the square's south-west corner; uniform headings; "
        "target 20 m/s, UAVs 10 m/s; paper preset Q = R = 10 I; innovation gate off; "
        + filter_note
        + f"brute force on the {meta.get('brute_grid_deg', 1.0):g} degree joint grid "
        f"({round(360 / meta.get('brute_grid_deg', 1.0))}^2 candidates per decision)"
        + (
            "."
            if meta.get("brute_grid_deg", 1.0) == 1.0
            else ": **coarser than the 1 degree reference of `muav paper`**."
        ),
        *(
            [
                f"- check: `{check_name(meta['check_grid_deg'], offset)}` is brute force itself"
                f" on a {meta['check_grid_deg']:g} degree grid starting at {offset:g} degrees,"
                " judged like ml and guarded: its "
                "failures are the criterion's sensitivity to a change of grid, not planning "
                "errors."
            ]
            if meta.get("check_grid_deg") is not None
            else []
        ),
        "- failure: a planner's time-averaged criterion (trace P_{k+1|k+1}; det J_{k+1,k}; "
        "H(x|y) in nats) worse than brute force's on the same scenario by more than "
        "10% / 25% / 50% of brute force's value. Each planner flies its own closed loop.",
        "",
        "## Failure rates (95% Wilson intervals)",
        "",
        "| cost | planner | > 10% | > 25% | > 50% |",
        "|---|---|---|---|---|",
    ]
    tested = tested_planners(rows)
    for cost in COSTS:
        for planner in tested:
            cells = []
            for thr in stats.FAIL_THRESHOLDS:
                e = next(
                    t
                    for t in table
                    if t["cost"] == cost and t["planner"] == planner and t["threshold"] == thr
                )
                cells.append(
                    f"{e['failures']}/{e['runs']} = {_fmt_pct(e['rate'])} "
                    f"[{_fmt_pct(e['ci_low'])}, {_fmt_pct(e['ci_high'])}]"
                )
            lines.append(f"| {cost} | {planner} | " + " | ".join(cells) + " |")
    lines += ["", "Runs failing for at least one of the three costs:", ""]
    for planner in tested:
        parts = []
        for thr in stats.FAIL_THRESHOLDS:
            k = any_cost_failures(rows, planner, thr)
            lo, hi = stats.wilson_interval(k, n)
            parts.append(f"> {thr:.0%}: {k}/{n} [{_fmt_pct(lo)}, {_fmt_pct(hi)}]")
        lines.append(f"- {planner}: " + "; ".join(parts))
    errs = [r for r in rows if r.get("errors")]
    lines += ["", f"Runs with a planner error (counted as failures): {len(errs)}."]
    lines += _regret_lines(rows)
    lines += ["", "## Excess over brute force", ""]
    lines += ["| cost | planner | median | 90th pct | 99th pct | max | runs better than brute |"]
    lines += ["|---|---|---|---|---|---|---|"]
    for cost in COSTS:
        for planner in tested:
            ex = np.array([float(r[f"{cost}_{planner}_excess"]) for r in rows])
            q = np.nanpercentile(ex, [50, 90, 99])
            lines.append(
                f"| {cost} | {planner} | {_fmt_pct(q[0])} | {_fmt_pct(q[1])} | "
                f"{_fmt_pct(q[2])} | {_fmt_pct(float(np.nanmax(ex)))} | "
                f"{int((ex < 0).sum())}/{n} |"
            )
    lines += [
        "",
        "![failures](failures.png)",
        "",
        "![excess](excess.png)",
        "",
        "## Failures against geometry",
        "",
    ]
    lines += _geometry_lines(rows)
    lines += ["", "## Runs in which the tracker lost the target", ""]
    lines += _track_loss_lines(rows)
    if meta.get("diagnosis") is not None:
        lines += [
            "",
            "## Why the failing runs fail (one-step regret, `--diagnose`)",
            "",
            "Each failing planner run is replayed and brute force is planned at each of its "
            "decisions. A small one-step regret with a large run excess means the planner "
            "chose (near-)optimal commands but the closed loop took another branch of the "
            "greedy trajectory: brute force is a greedy one-step planner, not a closed-loop "
            "optimum, and other planners beat it in many runs (table above).",
            "",
        ]
        lines += diagnosis_lines(meta["diagnosis"])
    lines += [
        "",
        "## Where we differ from the paper",
        "",
        "The paper reports that the closed-form (ML) method failed to perform like direct "
        "minimisation in 12% of random scenarios, consistently over the three costs, and "
        "attributes the failures to a low-rank H^T H (UAVs close together, or symmetric about "
        "the target's velocity). Our figures are in the tables above; the paper does not "
        "define 'failed to give similar performance', its run length, the base position or "
        "the target speed, so the comparison is of orders of magnitude, not of a number. "
        "See the README's experiments section for the discussion of the measured run.",
        "",
        "Files: `runs.csv` (one row per run: initial geometry, minimum UAV separation and worst "
        "log10 cond(H^T H) per planner run, every planner's figures and its excess over brute "
        "force), `failure_rates.csv`, `summary.json`, `failures.png`, `excess.png`.",
        "",
    ]
    return "\n".join(lines)


def _regret_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """``--regret`` table: per cost and planner, runs with a decision worse than brute's."""
    judged = [p for p in tested_planners(rows) if rows and f"trace_{p}_max_regret" in rows[0]]
    if not judged:
        return []
    out = [
        "",
        "## Per-decision regret (`--regret`)",
        "",
        "At every decision of a planner's own loop brute force plans from the same state; "
        "the one-step regret is how much worse the planner's command is than brute force's "
        "optimum there (negative: better than the grid). A run fails here when some decision "
        f"has a regret above {REGRET_THRESHOLD:.0%}: what the planner controls, free of the "
        "closed loop's divergence.",
        "",
        f"| cost | planner | runs with a regret > {REGRET_THRESHOLD:.0%} | median max regret | "
        "99th pct max regret | largest regret |",
        "|---|---|---|---|---|---|",
    ]
    n = len(rows)
    for cost in COSTS:
        for p in judged:
            mx = np.array([float(r[f"{cost}_{p}_max_regret"]) for r in rows])
            k = int(stats.classify(mx, (REGRET_THRESHOLD,))[:, 0].sum())
            lo, hi = stats.wilson_interval(k, n)
            out.append(
                f"| {cost} | {p} | {k}/{n} = {_fmt_pct(k / n)} [{_fmt_pct(lo)}, {_fmt_pct(hi)}]"
                f" | {100 * np.nanmedian(mx):.4f}% | {100 * np.nanpercentile(mx, 99):.4f}% | "
                f"{100 * np.nanmax(mx):.4f}% |"
            )
    return out


TRACK_LOST_NEES = 50.0
"""A run's mean NEES above this (its expectation is 4) counts as a lost track in the report."""


def _track_loss_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Per cost and planner: runs whose mean NEES exceeds :data:`TRACK_LOST_NEES`."""
    planners = [*MC_PLANNERS, *(p for p in tested_planners(rows) if p not in MC_PLANNERS)]
    out = [
        f"Mean NEES over the run above {TRACK_LOST_NEES:g} (4 for a consistent filter; a run "
        "with no figures counts too). A planner's criterion is then computed at a wrong "
        "estimate, so such a run says more about the tracker than about the planner.",
        "",
        "| cost | " + " | ".join(planners) + " |",
        "|---" * (len(planners) + 1) + "|",
    ]
    for cost in COSTS:
        cells = []
        for p in planners:
            nees = np.array([float(r[f"{cost}_{p}_nees_mean"]) for r in rows])
            cells.append(f"{int((~(nees <= TRACK_LOST_NEES)).sum())}/{len(rows)}")
        out.append(f"| {cost} | " + " | ".join(cells) + " |")
    return out


def _geometry_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Median separation and conditioning of failing against passing ML runs (10%)."""
    out = ["| cost | ml runs | median min sep [m] | median log10 worst cond(H^T H) |"]
    out.append("|---|---|---|---|")
    for cost in COSTS:
        ex = np.array([float(r[f"{cost}_ml_excess"]) for r in rows])
        fail = stats.classify(ex, (0.10,))[:, 0]
        sep = np.array([float(r[f"{cost}_ml_min_sep_m"]) for r in rows])
        cond = np.array([float(r[f"{cost}_ml_log10_worst_cond_HtH"]) for r in rows])
        for label, mask in (("failing (>10%)", fail), ("passing", ~fail)):
            if mask.any():
                out.append(
                    f"| {cost} | {label}: {int(mask.sum())} | {np.nanmedian(sep[mask]):.0f} | "
                    f"{np.nanmedian(cond[mask]):.2f} |"
                )
            else:
                out.append(f"| {cost} | {label}: 0 | - | - |")
    return out


def write_outputs(
    out: Path,
    rows: Sequence[Mapping[str, Any]],
    meta: Mapping[str, Any],
) -> list[dict[str, Any]]:
    """Write runs.csv, failure_rates.csv, summary.json, the figures and report.md."""
    import json

    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "runs.csv", rows)
    table = failure_table(rows)
    with open(out / "failure_rates.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    (out / "summary.json").write_text(
        json.dumps({"meta": dict(meta), "failure_rates": table}, indent=2) + "\n"
    )
    diag = meta.get("diagnosis")
    if diag:
        with open(out / "diagnosis.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(diag[0]))
            w.writeheader()
            w.writerows(diag)
    plot_failures(out / "failures.png", rows)
    plot_excess(out / "excess.png", rows)
    (out / "report.md").write_text(report_markdown(rows, table, meta))
    return table


def machine_description() -> str:
    """CPU model and count, for the report (reads /proc/cpuinfo where present)."""
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model} x {os.cpu_count()} logical CPUs"


def run_montecarlo_cli(args: Any) -> int:
    """``muav montecarlo``: run, then write the outputs; prints the failure table."""
    import datetime

    from muav_core.cliargs import ArgError, check_duration, make_dir
    from muav_core.config import paper_scenario

    if args.runs < 1:
        raise ArgError(f"argument --runs: must be at least 1, got {args.runs}")
    grid = float(args.brute_grid_deg)
    check_arg = getattr(args, "check_grid_deg", None)
    check = None if check_arg is None else float(check_arg)
    iters = int(getattr(args, "filter_iterations", 1))
    if not 1 <= iters <= 50:
        raise ArgError(f"argument --filter-iterations: must be in [1, 50], got {iters}")
    offset = float(getattr(args, "check_offset_deg", 0.0))
    if check is not None and check == grid and math.remainder(offset, grid) == 0.0:
        raise ArgError("argument --check-grid-deg: the check grid is the reference's (change "
                       "its step or --check-offset-deg)")  # fmt: skip
    check_duration(float(args.duration), paper_scenario().dt_s)  # the runs' base scenario
    if args.dask is not None:
        check_dask(args.dask)  # before --out is made: an address with no scheduler is bad input
    make_dir(Path(args.out), "--out")  # before the sweep: a path it cannot write fails now
    tasks = [
        Task(
            args.seed,
            i,
            float(args.duration),
            brute_grid_deg=grid,
            check_grid_deg=check,
            check_offset_deg=offset,
            filter_iterations=iters,
            regret=bool(getattr(args, "regret", False)),
        )
        for i in range(args.runs)
    ]
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    engine = f"dask at {args.dask}" if args.dask else f"local process pool, {workers} worker(s)"
    t0 = time.perf_counter()  # wall time for the report only
    try:
        rows = run_all(tasks, workers, args.dask, show_progress=not args.no_progress)
    except SweepInterrupted as stop:
        kept = "nothing written"
        if stop.rows:
            write_csv(Path(args.out) / "runs.csv", stop.rows)
            kept = f"kept in {args.out}/: runs.csv with the finished runs (no report)"
        print(f"muav montecarlo: interrupted after {len(stop.rows)} of {len(tasks)} runs; "
              f"{kept}", file=sys.stderr, flush=True)  # fmt: skip
        return 130
    wall = time.perf_counter() - t0
    meta = {
        "runs": args.runs,
        "duration_s": float(args.duration),
        "seed": args.seed,
        "engine": engine,
        "brute_grid_deg": grid,
        "check_grid_deg": check,
        "check_offset_deg": offset,
        "filter_iterations": iters,
        "regret": bool(getattr(args, "regret", False)),
        "wall_s": wall,
        "machine": machine_description(),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }
    if args.diagnose:
        diag = diagnose(rows, float(args.duration), grid_deg=grid, filter_iterations=iters)
        meta["diagnosis"] = diag
    table = write_outputs(Path(args.out), rows, meta)
    for t in table:
        print(
            f"{t['cost']:8} {t['planner']:8} >{t['threshold']:.0%}: {t['failures']:4d}/{t['runs']}"
            f" = {100 * t['rate']:5.1f}% [{100 * t['ci_low']:.1f}, {100 * t['ci_high']:.1f}]"
        )
    print(f"wall time {wall:.1f} s; outputs in {args.out}/ (report.md, runs.csv, failures.png)")
    return 0
