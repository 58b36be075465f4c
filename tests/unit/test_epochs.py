"""The epoch book holds scans: complete on all parts or an empty scan; parts screened."""

from __future__ import annotations

import math

from ground_station.epochs import EpochBook, Verdict
from muav_core.types import RadarMeasurement


def _m(sysid: int, t_s: float, range_m: float = 1.0e4) -> RadarMeasurement:
    return RadarMeasurement(t_s=t_s, receiver_id=sysid, range_m=range_m, range_rate_mps=0.5,
                            range_std_m=3.0, range_rate_std_mps=3.0, rx_north_m=0.0,
                            rx_east_m=0.0, rx_vn_mps=20.0, rx_ve_mps=0.0)  # fmt: skip


def _empty(sysid: int, t_s: float) -> RadarMeasurement:
    return _m(sysid, t_s, math.nan)


def test_an_empty_scan_completes_its_receiver_at_once() -> None:
    book = EpochBook(1.0)
    assert book.add(_empty(2, 3.0), 3_000_000, True, None, 0, 0) is Verdict.HELD
    ep = book.oldest()
    assert ep is not None and ep.k == 3 and ep.complete_ids == {2}
    assert ep.detections() == [] and ep.scans[2].missing == 0
    # The same empty scan again is a copy, not a second report.
    assert book.add(_empty(2, 3.0), 3_000_000, True, None, 0, 0) is Verdict.DUPLICATE


def test_a_scan_is_complete_with_all_its_parts_in_any_order() -> None:
    book = EpochBook(1.0)
    usec = 5_000_000
    assert book.add(_m(1, 5.0, 300.0), usec, False, 10.0, 3, 2) is Verdict.HELD
    assert book.add(_m(1, 5.0, 100.0), usec, False, 10.0, 3, 0) is Verdict.HELD
    ep = book.oldest()
    assert ep is not None and ep.complete_ids == set() and ep.scans[1].missing == 1
    assert book.add(_m(1, 5.0, 100.0), usec, False, 10.0, 3, 0) is Verdict.DUPLICATE
    assert book.add(_m(2, 5.0, 50.0), usec, False, 10.0, 1, 0) is Verdict.HELD
    assert ep.complete_ids == {2}
    assert book.add(_m(1, 5.0, 200.0), usec, False, 10.0, 3, 1) is Verdict.HELD
    assert ep.complete_ids == {1, 2}
    # By receiver, each receiver's in scan order: what the in-process loop hands over.
    assert [(m.receiver_id, m.range_m) for m in ep.detections()] == [
        (1, 100.0), (1, 200.0), (1, 300.0), (2, 50.0)]


def test_a_part_that_contradicts_its_scan_size_is_refused() -> None:
    book = EpochBook(1.0)
    assert book.add(_m(1, 1.0), 1_000_000, False, None, 2, 0) is Verdict.HELD
    assert book.add(_m(1, 1.0), 1_000_000, False, None, 3, 1) is Verdict.INCONSISTENT
    assert book.add(_empty(1, 1.0), 1_000_000, False, None, 0, 0) is Verdict.INCONSISTENT
    ep = book.oldest()
    assert ep is not None and ep.scans[1].size == 2 and len(ep.scans[1].parts) == 1


def test_after_the_tick_a_held_part_is_a_duplicate_and_a_new_one_stale() -> None:
    book = EpochBook(1.0)
    book.add(_m(1, 2.0), 2_000_000, True, None, 2, 0)
    book.add(_empty(2, 2.0), 2_000_000, True, None, 0, 0)
    ep = book.oldest()
    assert ep is not None
    assert book.close(ep) == 0
    assert book.add(_m(1, 2.0), 2_000_000, True, None, 2, 0) is Verdict.DUPLICATE
    assert book.add(_empty(2, 2.0), 2_000_000, True, None, 0, 0) is Verdict.DUPLICATE
    # The part lost on the way, arriving after its tick: late, not a copy.
    assert book.add(_m(1, 2.0), 2_000_000, True, None, 2, 1) is Verdict.STALE
    assert book.add(_m(3, 2.0), 2_000_000, True, None, 1, 0) is Verdict.STALE
    assert book.add(_m(1, 1.0), 1_000_000, True, None, 1, 0) is Verdict.STALE


def test_closing_an_epoch_makes_the_parts_of_older_ones_stale() -> None:
    book = EpochBook(1.0)
    book.add(_m(1, 1.0), 1_000_000, False, None, 2, 0)
    book.add(_m(1, 1.0), 1_000_000, False, None, 2, 1)
    book.add(_empty(2, 1.0), 1_000_000, False, None, 0, 0)
    book.add(_m(1, 2.0), 2_000_000, False, None, 1, 0)
    newer = book.open[2_000_000]
    assert book.close(newer) == 3  # two detections and one empty scan
    assert not book.open and book.last_planned_k == 2
