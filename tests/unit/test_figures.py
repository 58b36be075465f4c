"""The figures read at a glance: units, which way is better, axes that show the data.

The axis decisions (:mod:`muav_core.plotting`) are tested as pure functions; the
figures of ``muav simulate``/``demo``/``gcs``, ``muav paper`` and ``muav montecarlo``
are built unsaved from a few 5 s closed loops and inspected (about 5 s in all).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterator
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from muav_core import plotting, report, simulate  # noqa: E402
from muav_core.config import COSTS, PLANNERS, paper_scenario  # noqa: E402
from muav_core.experiments import montecarlo, paper  # noqa: E402

# --------------------------------------------------------------------------- axis decisions


def test_a_spike_is_clipped_and_counted() -> None:
    rng = np.random.default_rng(1)
    y = rng.normal(0.0, 1.0, 300)
    y[150] = 1000.0
    r = plotting.axis_range(y)
    assert (r.n_above, r.n_below) == (1, 0)
    assert r.hi < 100.0  # the spike no longer sets the scale
    rest = np.delete(y, 150)
    assert r.lo <= rest.min() and r.hi >= rest.max()  # everything else is shown


def test_a_smooth_series_is_shown_whole() -> None:
    y = np.linspace(-3.0, 40.0, 500)
    r = plotting.axis_range(y)
    assert r.n_clipped == 0 and not r.log
    assert r.lo < -3.0 and r.hi > 40.0


def test_a_sustained_excursion_is_not_a_spike() -> None:
    # 10% of the steps far off the rest: real behaviour, not an outlier to hide.
    y = np.r_[np.zeros(270), np.full(30, -50.0)]
    assert plotting.axis_range(y).n_clipped == 0


def test_data_spanning_decades_get_a_log_axis() -> None:
    decay = 2e4 * np.exp(-np.arange(300) / 20.0) + 12.0  # a covariance trace settling
    assert plotting.spans_decades(decay)
    r = plotting.axis_range(decay)
    assert r.log and r.n_clipped == 0 and r.lo < 12.0 and r.hi > 2e4
    assert not plotting.spans_decades(np.linspace(13.0, 30.0, 50))
    assert not plotting.spans_decades(np.array([-1.0, 10.0, 1e4]))  # not all positive
    assert not plotting.spans_decades([np.array([1.0, 2.0]), np.array([3.0])])


def test_a_log_axis_clips_in_decades() -> None:
    y = np.geomspace(100.0, 10.0, 200)
    y[100] = 1e9
    r = plotting.axis_range(y)
    assert r.log and r.n_above == 1 and r.hi < 1e6 and r.lo < 10.0


def test_range_includes_requested_values_and_counts_infinities() -> None:
    r = plotting.axis_range(np.array([5.0, 6.0, 7.0]), include=(0.0,))
    assert r.lo < 0.0 < r.hi
    y = np.array([1.0, 2.0, np.inf, np.nan, 3.0, -np.inf])
    r = plotting.axis_range(y, reach=math.inf)
    assert (r.n_above, r.n_below) == (1, 1)  # NaN is not drawn, so never clipped
    assert r.lo <= 1.0 and r.hi >= 3.0


def test_several_series_share_one_range() -> None:
    r = plotting.axis_range([np.zeros(100), np.r_[np.zeros(99), 500.0]])
    assert r.n_above == 1
    assert r.counted(np.zeros(100)).n_clipped == 0  # the same limits, another panel's count


def test_a_short_series_still_clips_its_one_spike() -> None:
    y = np.array([0.1, 0.3, 0.2, 400.0, 0.25, 0.15, 0.0, 0.2])
    r = plotting.axis_range(y)
    assert r.n_above == 1 and r.hi < 10.0
    assert plotting.axis_range(np.array([0.1, 0.3, 0.2, 0.5, 0.25])).n_clipped == 0


def test_flat_and_empty_series_get_a_usable_range() -> None:
    for y in (np.full(50, 7.0), np.zeros(50), np.array([np.nan])):
        r = plotting.axis_range(y)
        assert r.hi > r.lo and r.n_clipped == 0


def test_clipped_note() -> None:
    assert plotting.clipped_note(0) == ""
    assert plotting.clipped_note(1).startswith("1 point clipped")
    assert plotting.clipped_note(3, "runs").startswith("3 runs clipped")


def _texts(fig: Any) -> str:
    parts = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        parts += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
        parts += [t.get_text() for t in ax.texts]
        if hasattr(ax, "get_zlabel"):
            parts.append(ax.get_zlabel())
    return "\n".join(parts)


def test_draw_range_marks_the_clipped_point_at_the_edge() -> None:
    t = np.arange(100.0)
    y = np.sin(t / 10.0)
    y[40] = -500.0
    fig, ax = plt.subplots()
    ax.plot(t, y)
    r = plotting.axis_range(y)
    plotting.draw_range(ax, r, [(t, y, "C0")])
    assert ax.get_ylim() == pytest.approx((r.lo, r.hi))
    marks = [ln for ln in ax.lines if ln.get_marker() == "v"]
    assert len(marks) == 1
    assert list(marks[0].get_xdata()) == [40.0] and list(marks[0].get_ydata()) == [r.lo]
    assert "1 point clipped" in _texts(fig)
    plt.close(fig)


# --------------------------------------------------------------------------- run figures


@pytest.fixture(scope="module")
def runs() -> Iterator[dict[tuple[str, str], list[report.StepRecord]]]:
    sc = paper_scenario()
    yield {(c, p): simulate.run(sc, p, c, 0, 5.0) for c in COSTS for p in PLANNERS}
    plt.close("all")


def _summary(cost: str, recs: list[report.StepRecord]) -> dict[str, Any]:
    sc = paper_scenario()
    s: dict[str, Any] = {"planner": "ml", "cost": cost}
    s.update(report.summarize(sc, recs))
    return s


@pytest.mark.parametrize("cost", COSTS)
def test_run_figures_carry_units_and_sense(cost: str, runs: Any) -> None:
    recs = runs[(cost, "ml")]
    figs = report.run_figures(paper_scenario(), recs, _summary(cost, recs))
    traj = figs["trajectories.png"].axes[0]
    assert (traj.get_xlabel(), traj.get_ylabel()) == ("east [m]", "north [m]")
    assert "lower is better" in traj.get_title() and " m" in traj.get_title()
    crit = figs["criterion.png"]
    a1, a2, a3 = crit.axes
    better = "higher" if cost == "info" else "lower"
    assert f"{better} is better" in a1.get_title()
    unit = {"trace": "m² + (m/s)²", "info": "ln(s⁴/m⁸)", "entropy": "nats"}[cost]
    assert f"[{unit}]" in a1.get_ylabel()
    assert "[m², (m/s)²]" in a2.get_ylabel() and "lower is better" in a2.get_title()
    assert a3.get_ylabel() == "position [m]" and "noiseless truth" in a3.get_title()
    assert a3.get_xlabel() == "t [s]"
    for fig in figs.values():
        plt.close(fig)


def test_the_trace_cost_does_not_draw_its_curve_twice(runs: Any) -> None:
    recs = runs[("trace", "ml")]
    crit = report.run_figures(paper_scenario(), recs, _summary("trace", recs))["criterion.png"]
    curves = [np.asarray(ln.get_ydata(), float) for ax in crit.axes for ln in ax.lines]
    curves = [c for c in curves if c.size == len(recs)]
    assert len(curves) >= 5
    for i, a in enumerate(curves):
        for b in curves[i + 1 :]:
            assert not np.allclose(a, b, rtol=1e-3), "two panels show the same curve"
    plt.close(crit)


def test_unknown_truth_drops_the_error_panel(runs: Any) -> None:
    nan = np.full(4, np.nan)
    recs = [dataclasses.replace(r, truth=nan) for r in runs[("entropy", "ml")]]
    figs = report.run_figures(paper_scenario(), recs, _summary("entropy", recs))
    assert len(figs["criterion.png"].axes) == 2
    assert "truth unknown" in figs["trajectories.png"].axes[0].get_title()
    for fig in figs.values():
        plt.close(fig)


def test_summary_defines_the_criterion_and_the_bound(tmp_path: Any, runs: Any) -> None:
    sc = paper_scenario()
    for cost, better in (("trace", "lower"), ("info", "higher"), ("entropy", "lower")):
        s = report.write_run(tmp_path / cost, sc, {"cost": cost}, runs[(cost, "ml")], False)
        on_disk = json.loads((tmp_path / cost / "summary.json").read_text())
        assert on_disk["criterion_better"] == better
        assert f"{better} is better" in on_disk["criterion_definition"]
        assert on_disk["criterion_definition"].startswith(cost)
        assert "noiseless truth" in on_disk["sqrt_pcrlb_pos_definition"]
        assert s["sqrt_pcrlb_pos_m"] < s["pos_rmse_m"]
    assert "maximised" in report.criterion("info", sc).definition.lower()
    noisy = sc.replace(process_noise=dataclasses.replace(sc.process_noise, in_truth=True))
    assert "noiseless" not in report.pcrlb_definition(noisy)
    with pytest.raises(ValueError):
        report.criterion("volume", sc)


# --------------------------------------------------------------------------- muav paper


@pytest.mark.parametrize("cost", COSTS)
def test_paper_cost_figure_titles_and_units(cost: str, runs: Any) -> None:
    fig = paper.cost_figure(cost, runs)
    _, a1, a2 = fig.axes
    better = "higher" if cost == "info" else "lower"
    assert f"{better} is better" in a1.get_title()
    assert "[" in a1.get_ylabel() and a2.get_ylabel() == "difference to brute force [%]"
    side = "above" if cost == "info" else "below"
    assert f"{side} 0 beats brute force" in a2.get_title()
    assert a2.get_xlabel() == "t [s]"
    plt.close(fig)


def test_paper_difference_panel_clips_a_spike(runs: Any) -> None:
    r = dict(runs)
    ml = list(r[("entropy", "ml")])
    ml[2] = dataclasses.replace(ml[2], cost=ml[2].cost * 5.0)  # a 400% spike
    r[("entropy", "ml")] = ml
    fig = paper.cost_figure("entropy", r)
    a2 = fig.axes[2]
    assert a2.get_ylim()[1] < 100.0
    assert "1 point clipped" in _texts(fig)
    plt.close(fig)


def test_paper_surfaces_say_which_way_is_better() -> None:
    psi = np.arange(0.0, 360.0, 30.0)
    g1, g2 = np.meshgrid(np.radians(psi), np.radians(psi), indexing="ij")
    surf = 8.0 + 0.01 * np.cos(g1 - 1.0) + 0.005 * np.sin(g2)
    fig = paper.fig2_figure(psi, surf)
    text = _texts(fig)
    assert "higher is better" in text and "ln(s⁴/m⁸)" in text and "max (red)" in text
    plt.close(fig)
    fig = paper.fig6_figure(psi, {"trace": surf + 5.0, "info": -surf, "entropy": surf})
    titles = [ax.get_title() for ax in fig.axes]
    assert "lower is better" in titles[0] and "m² + (m/s)²" in titles[0]
    assert "higher is better" in titles[1] and "max (red)" in titles[1]
    assert "[nats], lower is better" in titles[2]
    plt.close(fig)


def test_paper_report_explains_the_bound_and_the_senses(runs: Any) -> None:
    sc = paper_scenario()
    rows = paper.table_rows(sc, runs)
    surf = dict.fromkeys(("det_ratio_info10", "span_info10", "span_trace", "span_info"), 0.1)
    surf["span_entropy"] = 0.1
    md = paper.report_markdown(sc, rows, runs, surf, {"seed": 0, "wall_s": 1.0})
    assert "noiseless truth trajectory" in md and "below pos_rmse_m by design" in md
    assert "higher is better" in md and "lower is better" in md
    assert "clipped" in md


# --------------------------------------------------------------------------- muav montecarlo


def _mc_rows(n: int = 30) -> list[dict[str, Any]]:
    rng = np.random.default_rng(4)
    rows = []
    for i in range(n):
        row: dict[str, Any] = {}
        for c in COSTS:
            for p in montecarlo.TESTED:
                row[f"{c}_{p}_excess"] = float(rng.choice([0.0, -1e-3, rng.uniform(0, 0.8)]))
                row[f"{c}_{p}_min_sep_m"] = float(rng.uniform(50.0, 1500.0))
                row[f"{c}_{p}_log10_worst_cond_HtH"] = math.inf if i == 0 else rng.uniform(1, 9)
        rows.append(row)
    return rows


def test_montecarlo_figures_say_what_is_better() -> None:
    rows = _mc_rows()
    fig = montecarlo.failures_figure(rows)
    text = _texts(fig)
    assert "fewer is better" in text and "[m]" in fig.axes[0].get_xlabel()
    assert "1 run clipped" in text  # the singular H^T H, drawn at the top edge
    plt.close(fig)
    fig = montecarlo.excess_figure(rows)
    ax = fig.axes[0]
    assert "better" in ax.get_title() and "[%]" in ax.get_xlabel()
    n_edge = sum(float(r["trace_ml_excess"]) <= montecarlo.EXCESS_FLOOR for r in rows)
    assert f"ml {n_edge}" in _texts(fig)
    plt.close(fig)
