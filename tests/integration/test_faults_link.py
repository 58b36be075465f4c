"""Tracking through injected link faults: ``muav vehicles --loss/--jitter-ms/...`` in realtime.

Bounded: the paper scenario shortened to 300 s at 20x (15 s of wall time) for the
done-when figure, 60 s at 20x for the duplicate/reorder/corrupt run.
"""

from __future__ import annotations

import math

from muav.faultgrid import reference_rmse, run_cell
from muav_core.config import Scenario


def test_20pct_loss_100ms_jitter_both_ways_tracks_within_2x_of_lossless(paper: Scenario) -> None:
    duration_s = 300.0
    row = run_cell("paper", 0.2, 100.0, duration_s, 20.0, 0)
    ref = reference_rmse(paper, 0, duration_s)
    assert row["datagrams_lost_up"] > 0 and row["datagrams_lost_down"] > 0  # faults happened
    assert row["radar_used"] < row["radar_sent"]  # some measurements really were lost
    assert row["steps_planned"] >= 0.9 * duration_s
    assert row["pos_rmse_m"] is not None and math.isfinite(row["pos_rmse_m"])
    assert row["pos_rmse_m"] <= 2.0 * ref, (row, ref)


def test_duplicated_reordered_corrupted_datagrams_are_counted_and_harmless(
    paper: Scenario,
) -> None:
    duration_s = 60.0
    row = run_cell("paper", 0.0, 50.0, duration_s, 20.0, 0,
                   extra=["--duplicate", "0.3", "--reorder", "0.1", "--corrupt", "0.05"])
    assert row["duplicates"] > 0  # copies of applied radar, counted and dropped
    assert row["link_rejected"] > 0  # corrupted frames caught by the CRC and counted
    ref = reference_rmse(paper, 0, duration_s)
    assert row["pos_rmse_m"] <= 2.0 * ref, (row, ref)
