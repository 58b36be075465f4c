"""Wilson intervals, relative excess and failure classification of the Monte Carlo study."""

from __future__ import annotations

import math

import numpy as np
import pytest

from muav_core.experiments import montecarlo as mc
from muav_core.experiments import stats


def test_wilson_matches_scipy_and_hand_values():
    scipy_stats = pytest.importorskip("scipy.stats")
    for k, n in ((24, 200), (0, 200), (1, 200), (7, 30), (200, 200), (3, 4)):
        ci = scipy_stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        lo, hi = stats.wilson_interval(k, n)
        assert lo == pytest.approx(ci.low, abs=1e-9)
        assert hi == pytest.approx(ci.high, abs=1e-9)
    # By hand: p = 0.12, n = 200 -> (0.1296 -+ 0.04605) / 1.01921.
    lo, hi = stats.wilson_interval(24, 200)
    assert lo == pytest.approx(0.0820, abs=1e-4)
    assert hi == pytest.approx(0.1723, abs=1e-4)


def test_wilson_edges_and_rule_of_three():
    lo, hi = stats.wilson_interval(0, 200)
    assert lo == 0.0
    # Zero failures in 200: the upper bound is near 3.84 / (n + 3.84), below the rule of three.
    assert hi == pytest.approx(3.8415 / 203.8415, rel=1e-3)
    assert stats.wilson_interval(10, 10)[1] == 1.0
    lo5, hi5 = stats.wilson_interval(5, 10)
    assert lo5 < 0.5 < hi5 and 0.5 - lo5 == pytest.approx(hi5 - 0.5)


def test_wilson_rejects_bad_counts():
    with pytest.raises(ValueError):
        stats.wilson_interval(1, 0)
    with pytest.raises(ValueError):
        stats.wilson_interval(3, 2)


def test_wilson_covers_at_nominal_rate():
    # Coverage by simulation: Wilson is near 95% for moderate n.
    rng = np.random.default_rng(3)
    p, n = 0.12, 200
    k = rng.binomial(n, p, size=4000)
    cover = np.mean([lo <= p <= hi for lo, hi in (stats.wilson_interval(int(x), n) for x in k)])
    assert 0.93 < cover < 0.97


def test_relative_excess_follows_the_sense():
    # Minimised (trace, entropy): higher is worse.
    assert stats.relative_excess(110.0, 100.0, 1.0) == pytest.approx(0.10)
    assert stats.relative_excess(90.0, 100.0, 1.0) == pytest.approx(-0.10)
    # Maximised (info): lower is worse.
    assert stats.relative_excess(0.8, 1.0, -1.0) == pytest.approx(0.2)
    assert stats.relative_excess(1.2, 1.0, -1.0) == pytest.approx(-0.2)
    # Relative to |reference| for a negative reference (an entropy below zero).
    assert stats.relative_excess(-0.9, -1.0, 1.0) == pytest.approx(0.1)
    assert stats.relative_excess(0.0, 0.0, 1.0) == 0.0


def test_classify_thresholds_strict_and_nan_fails():
    ex = np.array([0.05, 0.10, 0.1000001, 0.3, 0.6, np.nan, -0.5])
    flags = stats.classify(ex)
    assert flags.shape == (7, 3)
    expected = [
        [False, False, False],
        [False, False, False],  # exactly 10% is not "more than 10%"
        [True, False, False],
        [True, True, False],
        [True, True, True],
        [True, True, True],  # a planner without a finite criterion fails
        [False, False, False],
    ]
    assert flags.tolist() == expected


def _row(excess):
    row = {}
    for cost in ("trace", "info", "entropy"):
        for planner in ("ml", "guarded"):
            row[f"{cost}_{planner}_excess"] = excess.get((cost, planner), 0.0)
    return row


def test_failure_table_counts_and_intervals():
    rows = [_row({("trace", "ml"): 0.2}), _row({("trace", "ml"): 0.6}), _row({}), _row({})]
    table = mc.failure_table(rows)
    get = {(t["cost"], t["planner"], t["threshold"]): t for t in table}
    assert get[("trace", "ml", 0.10)]["failures"] == 2
    assert get[("trace", "ml", 0.25)]["failures"] == 1
    assert get[("trace", "ml", 0.50)]["failures"] == 1
    assert get[("info", "ml", 0.10)]["failures"] == 0
    t = get[("trace", "ml", 0.10)]
    assert (t["ci_low"], t["ci_high"]) == stats.wilson_interval(2, 4)
    assert mc.any_cost_failures(rows, "ml", 0.10) == 2
    assert mc.any_cost_failures(rows, "guarded", 0.10) == 0


def test_check_planner_is_judged_and_equals_brute_on_brute_s_own_grid():
    # The --check-grid-deg brute force on the reference's own grid *is* the reference:
    # its excess is exactly 0 for every cost; on another grid it is a planner like ml.
    same = mc.run_task(mc.Task(0, 3, 8.0, brute_grid_deg=5.0, check_grid_deg=5.0))
    other = mc.run_task(mc.Task(0, 3, 8.0, brute_grid_deg=5.0, check_grid_deg=10.0))
    for cost in ("trace", "info", "entropy"):
        assert same[f"{cost}_brute5_excess"] == 0.0
        assert np.isfinite(other[f"{cost}_brute10_excess"])  # flown and judged
        assert other[f"{cost}_brute_criterion_mean"] == same[f"{cost}_brute_criterion_mean"]
    assert mc.tested_planners([other]) == ["ml", "guarded", "brute10"]
    assert mc.tested_planners([mc.run_task(mc.Task(0, 3, 3.0, brute_grid_deg=5.0))]) == [
        "ml", "guarded"]  # fmt: skip
    planners = {t["planner"] for t in mc.failure_table([other])}
    assert planners == {"ml", "guarded", "brute10"}
    # Same step, grid shifted by half of it: another brute force of the same resolution.
    shifted = mc.run_task(
        mc.Task(0, 3, 8.0, brute_grid_deg=5.0, check_grid_deg=5.0, check_offset_deg=2.5)
    )
    assert mc.tested_planners([shifted]) == ["ml", "guarded", "brute5+2.5"]
    assert any(shifted[f"{c}_brute5+2.5_excess"] != 0.0 for c in ("trace", "info", "entropy"))


def test_montecarlo_cli_refuses_a_check_on_the_reference_grid(tmp_path, capsys):
    from muav.cli import main

    argv = ["montecarlo", "--runs", "1", "--duration", "2", "--out", str(tmp_path / "o")]
    assert main([*argv, "--check-grid-deg", "1", "--check-offset-deg", "2"]) == 2
    assert "reference" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_report_counts_runs_whose_tracker_lost_the_target():
    row = mc.run_task(mc.Task(0, 3, 3.0, brute_grid_deg=5.0))
    lost = dict(row, run=1, trace_ml_nees_mean=500.0, info_guarded_nees_mean=math.nan)
    lines = mc._track_loss_lines([row, lost])
    table = {ln.split(" | ")[0].strip("| "): ln for ln in lines if ln.startswith("| ")}
    assert table["cost"] == "| cost | brute | ml | guarded |"
    ok = [
        float(row[f"{c}_{p}_nees_mean"]) <= mc.TRACK_LOST_NEES
        for c in ("trace", "info", "entropy")
        for p in mc.MC_PLANNERS
    ]
    assert all(ok)  # a 3 s run from the seeded prior is consistent
    assert table["trace"] == "| trace | 0/2 | 1/2 | 0/2 |"
    assert table["info"] == "| info | 0/2 | 0/2 | 1/2 |"  # no figures counts as lost
    assert table["entropy"] == "| entropy | 0/2 | 0/2 | 0/2 |"


def test_regret_columns_are_zero_for_brute_force_on_its_own_grid_and_reported():
    row = mc.run_task(
        mc.Task(0, 3, 8.0, brute_grid_deg=5.0, check_grid_deg=5.0, regret=True)
    )
    for cost in ("trace", "info", "entropy"):
        # The check is the reference: at every state of its loop it plans the same command.
        assert row[f"{cost}_brute5_max_regret"] == 0.0
        assert row[f"{cost}_brute5_mean_regret"] == 0.0
        for p in ("ml", "guarded"):
            mx, mean = row[f"{cost}_{p}_max_regret"], row[f"{cost}_{p}_mean_regret"]
            # Continuous headings beat the 5 degree grid by at most its discretisation.
            assert -0.01 < mean <= mx
        assert f"{cost}_brute_max_regret" not in row
    text = "\n".join(mc._regret_lines([row]))
    assert "| info | guarded | 0/1 = 0.0%" in text and "| trace | brute5 | 0/1 = 0.0%" in text
    assert mc._regret_lines([mc.run_task(mc.Task(0, 3, 3.0, brute_grid_deg=5.0))]) == []


def test_regret_fails_a_run_with_one_bad_decision():
    row = mc.run_task(mc.Task(0, 3, 3.0, brute_grid_deg=10.0, regret=True))
    bad = dict(row, trace_ml_max_regret=0.02)
    text = "\n".join(mc._regret_lines([row, bad]))
    assert "| trace | ml | 1/2 = 50.0%" in text
