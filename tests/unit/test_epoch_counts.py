"""The epoch book counts the scans and detections of the epochs it closed."""

from __future__ import annotations

import math

from ground_station.epochs import EpochBook, Verdict
from muav_core.types import RadarMeasurement


def _m(sysid: int, t_s: float, range_m: float = 1.0e4) -> RadarMeasurement:
    return RadarMeasurement(t_s=t_s, receiver_id=sysid, range_m=range_m, range_rate_mps=0.5,
                            range_std_m=3.0, range_rate_std_mps=3.0, rx_north_m=0.0,
                            rx_east_m=0.0, rx_vn_mps=20.0, rx_ve_mps=0.0)  # fmt: skip


def test_closed_epochs_count_their_scans_and_detections() -> None:
    book = EpochBook(1.0)
    # Epoch 1: a scan of three (target + 2 false alarms, one lost), one of one, one empty.
    assert book.add(_m(1, 1.0, 100.0), 1_000_000, False, None, 3, 0) is Verdict.HELD
    assert book.add(_m(1, 1.0, 300.0), 1_000_000, False, None, 3, 2) is Verdict.HELD
    assert book.add(_m(2, 1.0), 1_000_000, False, None, 1, 0) is Verdict.HELD
    assert book.add(_m(3, 1.0, math.nan), 1_000_000, False, None, 0, 0) is Verdict.HELD
    # Epoch 2, still open when epoch 3 closes: made stale, never counted as planned.
    assert book.add(_m(1, 2.0), 2_000_000, False, None, 1, 0) is Verdict.HELD
    assert book.add(_m(2, 3.0), 3_000_000, False, None, 1, 0) is Verdict.HELD
    assert (book.planned_scans, book.planned_detections) == (0, 0)
    ep = book.oldest()
    assert ep is not None and ep.k == 1
    book.close(ep)
    assert (book.planned_scans, book.planned_detections) == (3, 3)  # the parts held: 2 + 1
    last = book.open[3_000_000]
    assert book.close(last) == 1  # epoch 2's one part
    assert (book.planned_scans, book.planned_detections) == (4, 4)
    # A copy after the tick is screened out and counts nothing.
    assert book.add(_m(2, 3.0), 3_000_000, False, None, 1, 0) is Verdict.DUPLICATE
    assert (book.planned_scans, book.planned_detections) == (4, 4)
