"""The paper scenario end to end in process, and the outputs users read."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from muav_core import costs, planners, report, simulate
from muav_core.config import ProcessNoise
from muav_core.geometry import wrap_pi
from muav_core.types import TargetEstimate

COSTS = ["trace", "info", "entropy"]


@pytest.fixture(scope="module")
def paper_runs():
    from muav_core.config import paper_scenario

    s = paper_scenario()
    out = {}
    for cost in COSTS:
        for p in ("brute", "ml", "straight"):
            out[(cost, p)] = report.summarize(s, simulate.run(s, p, cost))["mean_trace_P"]
    return out


@pytest.mark.parametrize("cost", COSTS)
def test_ml_tracks_brute_and_beats_straight(paper_runs, cost):
    brute, ml, straight = (paper_runs[(cost, p)] for p in ("brute", "ml", "straight"))
    assert abs(ml - brute) <= 0.01 * brute
    assert brute < 0.3 * straight and ml < 0.3 * straight


def test_trace_cost_matches_independent_check(paper_runs):
    # docs/conventions.md, "The paper scenario": mean trace P about 21.6 (trace cost) against
    # about 102 flying straight.
    assert paper_runs[("trace", "brute")] == pytest.approx(21.6, rel=0.02)
    assert paper_runs[("trace", "straight")] == pytest.approx(102.0, rel=0.03)


def _run_cli(out: Path, *args: str) -> dict:
    res = subprocess.run(
        [sys.executable, "-m", "muav.cli", "simulate", "--out", str(out), *args],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    return json.loads((out / "summary.json").read_text())


REQUIRED = [
    "scenario",
    "planner",
    "cost",
    "seed",
    "dt_s",
    "steps",
    "n_vehicles",
    "mean_trace_P",
    "final_trace_P",
    "mean_cost",
    "pos_rmse_m",
    "vel_rmse_mps",
    "nees_mean",
    "sqrt_pcrlb_pos_m",
    "planner_ms_mean",
    "planner_ms_p99",
    "wall_s",
]


def _estimate(row):
    x = np.array([row[k] for k in ("est_north_m", "est_east_m", "est_vn_mps", "est_ve_mps")])
    P = np.array([[row[f"P{r}{c}"] for c in range(4)] for r in range(4)])
    return TargetEstimate(t_s=row["t_s"], x=x, P=P)


def _team(row, n):
    ids = range(1, n + 1)
    return planners.Team(
        receiver_ids=tuple(ids),
        pos_m=np.array([[row[f"uav{i}_north_m"], row[f"uav{i}_east_m"]] for i in ids]),
        heading_rad=np.array([row[f"uav{i}_heading_rad"] for i in ids]),
        airspeed_mps=np.array([row[f"uav{i}_airspeed_mps"] for i in ids]),
        prev_cmd_rad=np.array([row[f"uav{i}_prev_cmd_rad"] for i in ids]),
    )


def test_ml_rows_replan_exactly(tmp_path, paper):
    out = tmp_path / "ml"
    summary = _run_cli(out, "--planner", "ml", "--cost", "trace")
    assert set(REQUIRED) <= set(summary)
    assert summary["steps"] == 900 and summary["n_vehicles"] == 2
    for f in ("steps.csv", "trajectories.png", "criterion.png"):
        assert (out / f).stat().st_size > 0
    rows = report.read_steps(out / "steps.csv")
    assert len(rows) == 900
    assert rows[0]["uav1_prev_cmd_rad"] == 0.0  # the initial heading at the first step
    for row in rows[::37]:
        res = planners.plan("ml", "trace", _estimate(row), _team(row, 2), paper)
        cmd = np.array([row["uav1_cmd_heading_rad"], row["uav2_cmd_heading_rad"]])
        assert np.max(np.abs(wrap_pi(res.cmd_rad - cmd))) < 1e-6
        assert res.cost == pytest.approx(row["cost"], rel=1e-12)


@pytest.mark.parametrize("cost", ["trace", "info"])
def test_brute_rows_are_grid_optima(tmp_path, paper, cost):
    out = tmp_path / f"brute-{cost}"
    _run_cli(out, "--planner", "brute", "--cost", cost, "--duration", "120", "--no-figures")
    rows = report.read_steps(out / "steps.csv")
    g = np.radians(np.arange(360.0))
    a, b = np.meshgrid(g, g, indexing="ij")
    grid = np.stack([a.ravel(), b.ravel()], axis=1)
    for row in rows[::23]:
        team = _team(row, 2)
        problem = costs.make_problem(_estimate(row), team.pos_m, team.airspeed_mps, paper, cost)
        best = float(costs.evaluate(problem, grid)[np.argmin(costs.objective(problem, grid))])
        assert abs(row["cost"] - best) <= 1e-9 * abs(best)
        cmd = np.array([row["uav1_cmd_heading_rad"], row["uav2_cmd_heading_rad"]])
        chosen = float(costs.evaluate(problem, cmd[None])[0])
        assert abs(chosen - best) <= 1e-9 * abs(best)


@pytest.mark.parametrize("model, q", [("paper", 10.0), ("wna", 0.1)])
def test_rmse_attains_pcrlb_with_matched_process_noise(paper, model, q):
    s = paper.replace(process_noise=ProcessNoise(model, q, True))
    summary = report.summarize(s, simulate.run(s, "ml", "trace"))
    ratio = summary["pos_rmse_m"] / summary["sqrt_pcrlb_pos_m"]
    assert 0.8 <= ratio <= 1.3
    assert 3.0 <= summary["nees_mean"] <= 5.0  # consistent: E[NEES] = 4


def test_simulation_is_reproducible_from_seed(paper):
    a = simulate.run(paper, "ml", "entropy", seed=5, duration_s=60)
    b = simulate.run(paper, "ml", "entropy", seed=5, duration_s=60)
    c = simulate.run(paper, "ml", "entropy", seed=6, duration_s=60)
    assert all(np.array_equal(r.x, s.x) for r, s in zip(a, b, strict=True))
    assert not np.array_equal(a[-1].x, c[-1].x)


def test_wind_moves_the_aircraft(paper):
    from muav_core.config import Wind

    s = paper.replace(wind=Wind(vn_mps=3.0, ve_mps=0.0))
    recs = simulate.run(s, "straight", "trace", duration_s=11)
    # Straight north at 10 m/s airspeed plus 3 m/s tailwind for 10 s.
    assert recs[-1].uav_pos_m[0, 0] - recs[0].uav_pos_m[0, 0] == pytest.approx(130.0, rel=1e-9)
    assert math.isclose(recs[-1].uav_heading_rad[0], 0.0, abs_tol=1e-12)


def test_gated_receiver_under_info_cost_keeps_the_run_going(paper):
    from muav_core.config import FilterConfig

    # A gate so tight that receivers are rejected: info with < 2 receivers cannot be planned.
    s = paper.replace(filter=FilterConfig(gate_probability=0.5))
    recs = simulate.run(s, "ml", "info", duration_s=60)
    assert len(recs) == 60
    summary = report.summarize(s, recs)
    assert summary["unplannable_steps"] > 0
    assert summary["mean_cost"] is not None and math.isfinite(summary["mean_cost"])
