"""`muav montecarlo`: identical per-run results with 1 and 2 workers and on a Dask LocalCluster."""

from __future__ import annotations

import csv
import math

import pytest

from muav import cli
from muav_core.experiments import montecarlo as mc

RUNS, DURATION, SEED = 4, 30.0, 11


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        va, vb = a[k], b[k]
        if isinstance(va, float) and math.isnan(va):
            assert isinstance(vb, float) and math.isnan(vb), k
        else:
            assert va == vb, k


@pytest.fixture(scope="module")
def serial_rows():
    tasks = [mc.Task(SEED, i, DURATION) for i in range(RUNS)]
    return [mc.deterministic_columns(r) for r in mc.run_all(tasks, workers=1)]


def test_rows_are_complete_and_finite(serial_rows):
    assert [r["run"] for r in serial_rows] == list(range(RUNS))
    for r in serial_rows:
        assert r["errors"] == ""
        for cost in ("trace", "info", "entropy"):
            for planner in ("brute", "ml", "guarded"):
                assert math.isfinite(r[f"{cost}_{planner}_criterion_mean"])
                assert r[f"{cost}_{planner}_min_sep_m"] > 0
            assert math.isfinite(r[f"{cost}_ml_excess"])


def test_two_workers_give_identical_rows(serial_rows):
    tasks = [mc.Task(SEED, i, DURATION) for i in range(RUNS)]
    rows = [mc.deterministic_columns(r) for r in mc.run_all(tasks, workers=2)]
    for a, b in zip(serial_rows, rows, strict=True):
        _same(a, b)


def test_dask_local_cluster_gives_identical_rows(serial_rows, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        out = tmp_path / "mc"
        code = cli.main(
            [
                "montecarlo",
                "--runs",
                str(RUNS),
                "--duration",
                str(DURATION),
                "--seed",
                str(SEED),
                "--dask",
                cluster.scheduler_address,
                "--no-progress",
                "--out",
                str(out),
            ]
        )
    assert code == 0
    with open(out / "runs.csv", newline="") as f:
        read = list(csv.DictReader(f))
    assert len(read) == RUNS
    for a, b in zip(serial_rows, read, strict=True):
        for k, v in a.items():
            if isinstance(v, float):
                assert float(b[k]) == v or (math.isnan(v) and math.isnan(float(b[k]))), k
            else:
                assert b[k] == str(v), k
    for name in ("report.md", "failures.png", "excess.png", "failure_rates.csv", "summary.json"):
        assert (out / name).stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "dask at" in report and "Wilson" in report and "12%" in report


def test_different_seed_gives_different_runs(serial_rows):
    other = mc.run_all([mc.Task(SEED + 1, 0, DURATION)], workers=1)[0]
    assert other["target_north_m"] != serial_rows[0]["target_north_m"]
    assert other["trace_brute_criterion_mean"] != serial_rows[0]["trace_brute_criterion_mean"]


def test_diagnose_replays_failing_runs_exactly(serial_rows):
    row = dict(serial_rows[0])
    for cost in ("trace", "info", "entropy"):
        for planner in ("ml", "guarded"):
            row[f"{cost}_{planner}_excess"] = 0.0
    row["trace_ml_excess"] = 0.5  # pretend ML failed this run for the trace cost
    diag = mc.diagnose([row], DURATION)
    assert len(diag) == 1
    d = diag[0]
    assert (d["run"], d["cost"], d["planner"]) == (0, "trace", "ml")
    assert d["reproduced"] is True  # the replay is the recorded run, bit for bit
    # Brute force is the 1 degree grid optimum: ML (continuous headings) can beat it by
    # at most the grid's discretisation, never by a percent.
    assert d["max_regret"] > -0.01 and d["mean_regret"] > -0.01
    assert 0 <= d["steps_regret_over_1pct"] <= int(DURATION)
