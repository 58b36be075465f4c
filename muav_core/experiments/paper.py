"""``muav paper``: the paper's section V scenario under every cost and planner.

Writes ``report.md`` with the table (mean and final trace P, RMSE, sqrt PCRLB,
NEES, ratio to brute force, planner times) and the figures that correspond to
the paper's:

- ``fig2_info_surface.png``: the n = 10 received-information surface over
  (psi1, psi2) and its psi2 = 0 slice (we plot ``ln det J_{k+10,k}`` on the
  surface and ``det J / max det J`` on the slice, the paper's own quantity on a
  linear axis), maxima marked;
- ``fig3_trace.png``, ``fig4_info.png``, ``fig5_entropy.png``: trajectories
  (left); right, each planner's criterion over time and its difference to brute
  force in %, on the axes :mod:`muav_core.plotting` chooses (log where the
  values span decades; a spike clipped, marked at the edge and counted);
- ``fig6_surfaces.png``: the three one-step criteria over (psi1, psi2), each
  with its best heading pair marked.

Every panel names its quantity's unit and whether lower or higher is better
(:func:`muav_core.report.criterion`).

The surfaces are taken at the first decision of the paper scenario (t = 0,
the posterior after the first measurement update, the aircraft at their
initial positions). Each run's ``steps.csv`` and ``summary.json`` are kept in
``runs/{cost}_{planner}/``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray

from muav_core import costs, simulate
from muav_core.config import COSTS, PLANNERS, Scenario, paper_scenario
from muav_core.experiments import metrics
from muav_core.report import StepRecord, pcrlb_definition, write_run
from muav_core.types import TargetEstimate

F64 = NDArray[np.float64]
FIGURE_FILES = (
    "fig2_info_surface.png",
    "fig3_trace.png",
    "fig4_info.png",
    "fig5_entropy.png",
    "fig6_surfaces.png",
)
_FIG_OF_COST = {"trace": "fig3_trace.png", "info": "fig4_info.png", "entropy": "fig5_entropy.png"}


def surface(
    scenario: Scenario, cost: str, record: StepRecord, step_deg: float = 1.0
) -> tuple[F64, F64]:
    """Natural criterion value over a (psi1, psi2) grid at one decision.

    Parameters
    ----------
    scenario : Scenario
        Supplies the cost options (``planner.info_horizon`` for ``info``).
    cost : str
    record : StepRecord
        The decision: its posterior and the two aircraft's positions and airspeeds.
    step_deg : float
        Grid step.

    Returns
    -------
    psi_deg : ndarray, shape (G,)
        Grid headings in [0, 360).
    values : ndarray, shape (G, G)
        ``values[i, j]`` at ``psi1 = psi_deg[i]``, ``psi2 = psi_deg[j]``
        (:func:`muav_core.costs.evaluate`: trace, log det J or entropy).
    """
    est = TargetEstimate(t_s=record.t_s, x=record.x, P=record.P)
    problem = costs.make_problem(est, record.uav_pos_m, record.uav_airspeed_mps, scenario, cost)
    psi_deg = np.arange(0.0, 360.0, step_deg)
    p1, p2 = np.meshgrid(np.radians(psi_deg), np.radians(psi_deg), indexing="ij")
    cand = np.stack([p1.ravel(), p2.ravel()], axis=-1)
    vals = costs.evaluate(problem, cand).reshape(p1.shape)
    return psi_deg, np.asarray(vals, dtype=np.float64)


def max_separation_m(a: Sequence[StepRecord], b: Sequence[StepRecord]) -> float:
    """Largest distance between the same aircraft in two runs at the same step."""
    n = min(len(a), len(b))
    pa = np.array([r.uav_pos_m for r in a[:n]])
    pb = np.array([r.uav_pos_m for r in b[:n]])
    return float(np.sqrt(((pa - pb) ** 2).sum(axis=-1)).max())


def run_all(
    scenario: Scenario, seed: int, duration_s: float | None
) -> dict[tuple[str, str], list[StepRecord]]:
    """Every (cost, planner) closed loop on the paper scenario."""
    return {(c, p): simulate.run(scenario, p, c, seed, duration_s) for c in COSTS for p in PLANNERS}


def table_rows(
    scenario: Scenario, runs: Mapping[tuple[str, str], Sequence[StepRecord]]
) -> list[dict[str, Any]]:
    """One row of figures per (cost, planner), with the ratio to brute force."""
    rows = []
    for cost in COSTS:
        ref = metrics.time_averaged(cost, runs[(cost, "brute")])
        for planner in PLANNERS:
            f = metrics.run_figures(scenario, cost, runs[(cost, planner)])
            f.update(cost=cost, planner=planner, ratio_to_brute=f["criterion_mean"] / ref)
            rows.append(f)
    return rows


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# The plotted comparison value of each cost (metrics.criterion_series) and its unit.
_COMPARISON = {
    "trace": ("tr $P_{k+1|k+1}$", "m² + (m/s)²"),
    "info": ("det $J_{k+1,k}$", "s⁴/m⁸"),
    "entropy": ("H(x|y)", "nats"),
}
_BETTER = {c: ("higher" if costs.SENSE[c] < 0 else "lower") for c in COSTS}
_STYLES = {"brute": "-", "ml": "--", "guarded": ":"}


def plot_cost_figure(
    path: Path, cost: str, runs: Mapping[tuple[str, str], Sequence[StepRecord]]
) -> None:
    """Write Figs. 3-5 (:func:`cost_figure`)."""
    plt = _plt()
    fig = cost_figure(cost, runs)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def cost_figure(cost: str, runs: Mapping[tuple[str, str], Sequence[StepRecord]]) -> Any:
    """Figs. 3-5: trajectories (left), criterion over time ML against brute force (right).

    The right-hand panels follow :mod:`muav_core.plotting`: a log axis where the
    criterion spans decades, and the difference to brute force on a robust range
    (a spike is clipped, drawn as a triangle at the edge and counted in the panel).
    """
    from muav_core import plotting

    plt = _plt()
    fig = plt.figure(figsize=(14, 6.4))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(0, 0, "ko", ms=10, label="base (transmitter)")
    for planner, ls in _STYLES.items():
        recs = runs[(cost, planner)]
        pos = np.array([r.uav_pos_m for r in recs])
        for i in range(pos.shape[1]):
            ax.plot(
                pos[:, i, 1],
                pos[:, i, 0],
                ls,
                lw=1.2,
                color=f"C{i}",
                label=f"UAV {i + 1} ({planner})",
            )
            ax.plot(pos[0, i, 1], pos[0, i, 0], "o", ms=12, mfc="none", color=f"C{i}")
    truth = np.array([r.truth for r in runs[(cost, "brute")]])
    ax.plot(truth[:, 1], truth[:, 0], "k-", lw=0.8, label="target")
    ax.plot(truth[0, 1], truth[0, 0], "kD", ms=10, label="target start")
    ax.plot([], [], "o", ms=12, mfc="none", color="0.4", label="UAV start")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"{cost}: trajectories (brute solid, ml dashed, guarded dotted)", fontsize=10)
    t = np.array([r.t_s for r in runs[(cost, "brute")]])
    a1 = fig.add_subplot(2, 2, 2)
    a2 = fig.add_subplot(2, 2, 4, sharex=a1)
    ref = metrics.criterion_series(cost, runs[(cost, "brute")])
    crit: list[tuple[F64, F64, str]] = []
    diff: list[tuple[F64, F64, str]] = []
    for j, (planner, ls) in enumerate(_STYLES.items()):
        y = metrics.criterion_series(cost, runs[(cost, planner)])
        n = min(y.size, ref.size)
        d = 100.0 * (y[:n] - ref[:n]) / np.abs(ref[:n])
        a1.plot(t[: y.size], y, ls, color=f"C{j}", label=planner)
        a2.plot(t[:n], d, ls, color=f"C{j}", label=planner)
        crit.append((t[: y.size], y, f"C{j}"))
        diff.append((t[:n], d, f"C{j}"))
    symbol, unit = _COMPARISON[cost]
    better = _BETTER[cost]
    plotting.draw_range(a1, plotting.axis_range([y for _, y, _ in crit]), crit)
    a1.set_ylabel(f"{symbol} [{unit}]")
    a1.legend(fontsize=8, loc="lower right" if better == "higher" else "upper left")
    a1.set_title(f"{cost}: {symbol} of each planner's own command, {better} is better", fontsize=10)
    a1.grid(True, which="both", alpha=0.3)
    r2 = plotting.axis_range([d for _, d, _ in diff], log=False, include=(0.0,))
    plotting.draw_range(a2, r2, diff)
    a2.axhline(0.0, color="0.3", lw=0.8)
    a2.set_ylabel("difference to brute force [%]")
    a2.set_xlabel("t [s]")
    side = "above" if better == "higher" else "below"
    a2.set_title(f"100 (planner - brute) / |brute|: {side} 0 beats brute force", fontsize=10)
    a2.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def _mark_best(ax: Any, psi: F64, values: F64, better: str) -> str:
    """Mark the best (psi1, psi2) of a surface on a 3-D axes; its description."""
    flat = np.argmax(values) if better == "higher" else np.argmin(values)
    i, j = np.unravel_index(flat, values.shape)
    ax.scatter([psi[i]], [psi[j]], [values[i, j]], color="red", s=50, depthshade=False, zorder=5)
    word = "max" if better == "higher" else "min"
    return f"{word} (red) at psi1 = {psi[i]:.0f}, psi2 = {psi[j]:.0f} deg"


def plot_fig2(path: Path, psi: F64, logdet: F64) -> None:
    """Write Fig. 2 (:func:`fig2_figure`)."""
    plt = _plt()
    fig = fig2_figure(psi, logdet)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def fig2_figure(psi: F64, logdet: F64) -> Any:
    """Fig. 2: n = 10 information surface (ln det) and its psi2 = 0 slice (det / max)."""
    plt = _plt()
    fig = plt.figure(figsize=(13, 5.4))
    ax = fig.add_subplot(1, 2, 1, projection="3d", computed_zorder=False)
    s = max(1, int(round(3.0 / (psi[1] - psi[0]))))
    g1, g2 = np.meshgrid(psi[::s], psi[::s], indexing="ij")
    ax.plot_surface(g1, g2, logdet[::s, ::s], cmap="viridis", linewidth=0, alpha=0.9)
    best = _mark_best(ax, psi, logdet, "higher")
    ax.ticklabel_format(axis="z", useOffset=False)
    ax.set_xlabel("psi1 [deg]")
    ax.set_ylabel("psi2 [deg]")
    ax.set_zlabel("ln det $J_{k+10,k}$ [ln(s⁴/m⁸)]", labelpad=10)
    ax.set_title(f"(a) received information, n = 10: higher is better\n{best}", fontsize=10)
    b = fig.add_subplot(1, 2, 2)
    sl = logdet[:, 0]
    b.plot(psi, np.exp(sl - sl.max()))
    b.axvline(psi[int(np.argmax(sl))], color="red", ls=":", lw=1)
    b.set_xlabel("psi1 [deg]")
    b.set_ylabel("det $J_{k+10,k}$ / its max on the slice [-]")
    b.set_title("(b) slice psi2 = 0: higher is better (max dotted red)", fontsize=10)
    b.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def plot_fig6(path: Path, psi: F64, surfaces: Mapping[str, F64]) -> None:
    """Write Fig. 6 (:func:`fig6_figure`)."""
    plt = _plt()
    fig = fig6_figure(psi, surfaces)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def fig6_figure(psi: F64, surfaces: Mapping[str, F64]) -> Any:
    """Fig. 6: the three one-step criteria over (psi1, psi2), each with its best heading pair."""
    plt = _plt()
    fig = plt.figure(figsize=(16, 5.6))
    labels = {
        "trace": ("tr $P_{k+1|k+1}$", "m² + (m/s)²"),
        "info": ("ln det $J_{k+1,k}$", "ln(s⁴/m⁸)"),
        "entropy": ("H(x|y)", "nats"),
    }
    s = max(1, int(round(3.0 / (psi[1] - psi[0]))))
    g1, g2 = np.meshgrid(psi[::s], psi[::s], indexing="ij")
    for i, cost in enumerate(COSTS):
        ax = fig.add_subplot(1, 3, i + 1, projection="3d", computed_zorder=False)
        v = surfaces[cost]
        ax.plot_surface(g1, g2, v[::s, ::s], cmap="viridis", linewidth=0, alpha=0.9)
        best = _mark_best(ax, psi, v, _BETTER[cost])
        # The one-step span is tiny: plain tick values read better than an offset.
        ax.ticklabel_format(axis="z", useOffset=False)
        ax.set_xlabel("psi1 [deg]")
        ax.set_ylabel("psi2 [deg]")
        symbol, unit = labels[cost]
        ax.set_title(f"{symbol} [{unit}], {_BETTER[cost]} is better\n{best}", fontsize=10)
    fig.tight_layout()
    return fig


def _relative_span(v: F64) -> float:
    """Peak-to-peak variation relative to the mean magnitude."""
    return float((v.max() - v.min()) / np.abs(v).mean())


def _f(x: Any, fmt: str = ".3g") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def report_markdown(
    scenario: Scenario,
    rows: Sequence[Mapping[str, Any]],
    runs: Mapping[tuple[str, str], Sequence[StepRecord]],
    surf: Mapping[str, Any],
    meta: Mapping[str, Any],
) -> str:
    """The paper-reproduction report (markdown)."""
    steps = len(runs[(COSTS[0], PLANNERS[0])])
    lines = [
        "# muav: reproduction of Casbeer, Zhan & Swindlehurst, section V",
        "",
        f"Paper scenario, {steps} steps of {scenario.dt_s:g} s, seed {meta['seed']}; "
        f"brute force on the {scenario.planner.grid_step_deg:g} degree joint grid; "
        f"wall time {meta['wall_s']:.1f} s. Conventions: docs/conventions.md.",
        "",
        "The criterion column is the time average of the planner's own criterion at its "
        "commands, the number Figs. 3-5 plot (state in SI units: north, east in m; vn, ve "
        "in m/s):",
        "",
        "- trace: tr P_{k+1|k+1} in m^2 + (m/s)^2 (position plus velocity variances), "
        "minimised: lower is better;",
        "- info: det J_{k+1,k} in s^4/m^8, the received information, maximised: higher is "
        "better (the planners record ln det J, so a run's `mean_cost` is the mean log);",
        "- entropy: H(x|y) in nats, minimised: lower is better.",
        "",
        "The ratio is that average over brute force's: below 1 beats brute force for trace "
        "and entropy, above 1 for info. Each run's summary.json states the same in "
        "`criterion_definition` and `criterion_better`.",
        "",
        "sqrt PCRLB pos [m]: " + pcrlb_definition(scenario).split(": ", 1)[1],
        "",
        "| cost | planner | criterion | ratio to brute | mean tr P | final tr P | "
        "pos RMSE [m] | vel RMSE [m/s] | sqrt PCRLB pos [m] | NEES | planner ms mean | p99 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['cost']} | {r['planner']} | {_f(r['criterion_mean'], '.5g')} | "
            f"{_f(r['ratio_to_brute'], '.4f')} | {_f(r['mean_trace_P'], '.4g')} | "
            f"{_f(r['final_trace_P'], '.4g')} | {_f(r['pos_rmse_m'])} | "
            f"{_f(r['vel_rmse_mps'])} | {_f(r['sqrt_pcrlb_pos_m'])} | {_f(r['nees_mean'])} | "
            f"{_f(r['planner_ms_mean'], '.2f')} | {_f(r['planner_ms_p99'], '.2f')} |"
        )
    lines += ["", "## Figures", ""]
    lines += [
        "Fig. 2 (n = 10 received information over (psi1, psi2), and the psi2 = 0 slice): "
        "the surface is ln det J_{k+10,k}; the slice is det J / max det J on the slice. "
        "Higher is better; the red marks are the maxima.",
        "",
        "![fig2](fig2_info_surface.png)",
        "",
    ]
    for cost, fig in _FIG_OF_COST.items():
        sense = _BETTER[cost]
        side = "above" if sense == "higher" else "below"
        lines += [
            f"Fig. {fig[3]} ({cost}): trajectories (left); each planner's criterion over time "
            f"({sense} is better; a log axis where it spans a decade or more) and its "
            f"difference to brute force in % ({side} 0 beats brute force). The difference "
            "axis is robust: a spike beyond it is drawn as a triangle at the edge, and the "
            "panel says how many points were clipped.",
            "",
        ]
        lines += [f"![{fig}]({fig})", ""]
    lines += [
        "Fig. 6 (the three one-step criteria at the same decision; the red dot is each "
        "criterion's best heading pair, the minimum of trace and entropy, the maximum of "
        "ln det J):",
        "",
    ]
    lines += ["![fig6](fig6_surfaces.png)", ""]
    lines += ["## Where we differ from the paper", ""]
    for cost in COSTS:
        d = max_separation_m(runs[(cost, "brute")], runs[(cost, "ml")])
        ratio = next(
            r["ratio_to_brute"] for r in rows if r["cost"] == cost and r["planner"] == "ml"
        )
        lines.append(
            f"- {cost}: ML / brute time-averaged criterion {ratio:.4f}; the ML and brute-force "
            f"trajectories are at most {d:.0f} m apart (the paper: 'the difference in "
            "trajectories ... was minimal')."
        )
    span10 = surf["span_info10"]
    lines += [
        f"- Fig. 2: over the whole (psi1, psi2) grid det J_{{k+10,k}} varies by a factor "
        f"{surf['det_ratio_info10']:.4f} (max / min); on the psi2 = 0 slice det J varies by "
        f"{100 * span10:.3f}% peak to peak relative to its mean. The paper's figure shows the "
        "shape (sinusoidal in each heading) without a legible scale, so we compare the shape "
        "only: ours is sinusoidal in psi1 on the slice, as the ML-phase model assumes. Over "
        "one step (n = 1, Fig. 6 row below) the variation is far smaller, because one 1 s step "
        "at 10 m/s barely moves the aircraft relative to ranges of kilometres: "
        "every cost evaluation must be float64 without cancellation.",
        f"- Fig. 6: one-step relative span of trace {100 * surf['span_trace']:.4f}%, "
        f"log det J {100 * surf['span_info']:.4f}% and H(x|y) {100 * surf['span_entropy']:.5f}%"
        " over the grid.",
        "- The paper does not give dt, the target's course, the initial headings or the prior;"
        " we choose dt = 1 s, the target due east, both aircraft heading north and a"
        " 100 m / 10 m/s prior (docs/conventions.md, 'The paper scenario'). Its "
        "eq. (13) writes argmin of the information; we maximise it (its text).",
        "- The Monte Carlo comparison (the paper's 12% failure rate) is `muav montecarlo`;"
        " the README's experiments section reports the measured run.",
        "",
    ]
    return "\n".join(lines)


def reproduce(
    out: Path,
    seed: int | None = None,
    duration_s: float | None = None,
    progress: TextIO | None = None,
) -> dict[str, Any]:
    """Run everything and write ``report.md``, the figures and the per-run outputs.

    ``progress`` gets one line per run and per figure (``muav paper`` passes stderr).
    """
    from muav_core.progress import Progress

    scenario = paper_scenario()
    seed = scenario.seed if seed is None else seed
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()  # wall time for the report only
    steps = Progress("muav paper", len(COSTS) * len(PLANNERS) + len(FIGURE_FILES), "steps",
                     every_s=0.0, stream=progress)  # fmt: skip
    runs = {}
    for c in COSTS:  # run_all's loop, a line after each run
        for p in PLANNERS:
            runs[(c, p)] = simulate.run(scenario, p, c, seed, duration_s)
            steps.step(label=f"run {c} {p}")
    wall = time.perf_counter() - t0
    for (cost, planner), recs in runs.items():
        meta = {"planner": planner, "cost": cost, "seed": seed}
        write_run(out / "runs" / f"{cost}_{planner}", scenario, meta, recs, figures=False)
    rows = table_rows(scenario, runs)
    first = runs[("trace", "brute")][0]
    sc10 = scenario.replace(planner=replace(scenario.planner, info_horizon=10))
    psi, info10 = surface(sc10, "info", first)
    surfaces = {c: surface(scenario, c, first)[1] for c in COSTS}
    plot_fig2(out / "fig2_info_surface.png", psi, info10)
    steps.step(label="figure fig2_info_surface.png")
    plot_fig6(out / "fig6_surfaces.png", psi, surfaces)
    steps.step(label="figure fig6_surfaces.png")
    for cost in COSTS:
        plot_cost_figure(out / _FIG_OF_COST[cost], cost, runs)
        steps.step(label=f"figure {_FIG_OF_COST[cost]}")
    slice_det = np.exp(info10[:, 0] - info10[:, 0].max())
    surf = {
        "det_ratio_info10": float(np.exp(info10.max() - info10.min())),
        "span_info10": _relative_span(slice_det),
        "span_trace": _relative_span(surfaces["trace"]),
        "span_info": _relative_span(surfaces["info"]),
        "span_entropy": _relative_span(surfaces["entropy"]),
    }
    report = report_markdown(scenario, rows, runs, surf, {"seed": seed, "wall_s": wall})
    (out / "report.md").write_text(report)
    return {"rows": rows, "surfaces": surf, "wall_s": wall}


def run_paper_cli(args: argparse.Namespace) -> int:
    """``muav paper``."""
    import sys

    from muav_core.cliargs import check_duration, make_dir

    check_duration(args.duration, paper_scenario().dt_s)
    make_dir(Path(args.out), "--out")
    res = reproduce(Path(args.out), args.seed, args.duration, progress=sys.stderr)
    for r in res["rows"]:
        print(
            f"{r['cost']:8} {r['planner']:8} criterion {r['criterion_mean']:.6g} "
            f"ratio {r['ratio_to_brute']:.4f} mean trP {r['mean_trace_P']:.4g}"
        )
    print(f"wall {res['wall_s']:.1f} s; report in {args.out}/report.md")
    return 0
