"""Run metrics: heading-command reversals and the late position error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from muav_core import metrics


def test_count_reversals_takes_the_short_way_round():
    deg = [0.0, 10.0, 170.0, -170.0, 20.0, 20.0, -140.0]
    # 10 -> 170 is 160 (counts); 170 -> -170 is 20 across the wrap (does not);
    # -170 -> 20 is 170 (counts); 20 -> -140 is 160 (counts).
    assert metrics.count_reversals(np.radians(deg)) == 3
    assert metrics.count_reversals(np.radians(deg), threshold_deg=165.0) == 1
    assert metrics.count_reversals(np.radians([0.0])) == 0
    assert metrics.count_reversals([]) == 0


def test_a_step_without_the_aircraft_breaks_the_sequence():
    c = np.radians([0.0, math.nan, 180.0, 0.0])
    assert metrics.count_reversals(c) == 1  # only 180 -> 0; nothing across the gap


def _row(i, err_m, cmd1_rad):
    return {
        "est_north_m": 100.0 + err_m, "est_east_m": 5.0, "true_north_m": 100.0,
        "true_east_m": 5.0, "uav1_cmd_heading_rad": cmd1_rad,
    }  # fmt: skip


def test_steps_csv_columns():
    rows = [_row(i, 50.0 if i < 100 else 2.0, 0.0 if i % 2 else math.pi) for i in range(150)]
    assert metrics.position_rmse_after(rows, 100) == pytest.approx(2.0)
    assert metrics.position_rmse_after(rows, 0) > 2.0
    assert math.isnan(metrics.position_rmse_after(rows, 150))
    assert metrics.reversals_per_aircraft(rows, 1) == {1: 149}
    rows[120]["true_north_m"] = math.nan  # truth unknown: no figure rather than a wrong one
    assert math.isnan(metrics.position_rmse_after(rows, 100))
