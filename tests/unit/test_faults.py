"""The pure fault model, and the ground station's handling of late, reordered, duplicated radar."""

from __future__ import annotations

import numpy as np
import pytest
from gcs_helpers import Wire, radar_msg

from ground_station.loop import GroundStation, RunOptions
from ground_station.ticks import RealtimeTicks
from muav_core import world
from muav_core.config import Scenario
from muav_core.mavlink.faults import FaultModel, FaultSpec, parse_pair, specs_from_flags


def test_flag_syntax_both_ways_or_up_down() -> None:
    assert parse_pair("0.2") == (0.2, 0.2)
    assert parse_pair("0.2:0.1") == (0.2, 0.1)
    up, down = specs_from_flags(loss="0.2:0", jitter_ms="100", delay_ms="0:30")
    assert (up.loss, down.loss) == (0.2, 0.0)
    assert up.jitter_s == down.jitter_s == pytest.approx(0.1)
    assert (up.delay_s, down.delay_s) == (0.0, pytest.approx(0.03))
    for bad in ("", "1:2:3", "x", ":0.1"):
        with pytest.raises(ValueError):
            parse_pair(bad)
    with pytest.raises(ValueError):
        FaultSpec(loss=1.5)
    with pytest.raises(ValueError):
        FaultSpec(jitter_s=-1.0)


def _run(spec: FaultSpec, n: int, seed: int = 0) -> tuple[FaultModel, list[tuple[float, int]]]:
    m = FaultModel(spec, (seed, 1, 0))
    out = []
    for i in range(n):
        for at, d in m.plan(i * 0.01, i.to_bytes(4, "little") + bytes(20)):
            out.append((at, int.from_bytes(d[:4], "little")))
    return m, out


def test_seeded_and_rates_match() -> None:
    spec = FaultSpec(loss=0.2, duplicate=0.1, corrupt=0.0)
    m1, a = _run(spec, 20000)
    _m2, b = _run(spec, 20000)
    assert a == b  # same seed, same fate
    _m3, c = _run(spec, 20000, seed=1)
    assert a != c
    assert m1.counts.lost / 20000 == pytest.approx(0.2, abs=0.01)
    assert m1.counts.duplicated / (20000 - m1.counts.lost) == pytest.approx(0.1, abs=0.01)
    assert len(a) == 20000 - m1.counts.lost + m1.counts.duplicated


def test_jitter_keeps_fifo_order_reorder_breaks_it() -> None:
    _m, fifo = _run(FaultSpec(delay_s=0.05, jitter_s=0.1), 2000)
    times = [t for t, _ in fifo]
    assert times == sorted(times) and [i for _, i in fifo] == list(range(2000))
    assert all(t >= i * 0.01 + 0.05 for (t, i) in fifo)
    m, mixed = _run(FaultSpec(jitter_s=0.1, reorder=0.2), 2000)
    order = [i for _, i in sorted(mixed)]
    assert order != sorted(order) and m.counts.reordered > 300


def test_corruption_flips_one_bit() -> None:
    m = FaultModel(FaultSpec(corrupt=1.0), 3)
    data = bytes(range(64))
    for _ in range(100):
        ((_, out),) = m.plan(0.0, data)
        diff = [a ^ b for a, b in zip(data, out, strict=True) if a != b]
        assert len(diff) == 1 and bin(diff[0]).count("1") == 1


def _feed(paper: Scenario, order: list[tuple[int, int]]) -> GroundStation:
    """Radar of the listed (epoch, sysid) pairs, in that order, to a realtime station."""
    truth = world.make_truth(paper, 0)
    wire = Wire()
    gs = GroundStation(paper, RunOptions(), ticks=RealtimeTicks(wait_host_s=1e9))
    for k, sysid in order:
        v = paper.vehicles[sysid - 1]
        m = radar_msg(paper, sysid, k, v.north_m, v.east_m, v.speed_mps, 0.0, lockstep=False,
                      truth=truth)
        gs.receive(wire.from_(sysid, m), None, None)
    return gs


def test_duplicates_applied_once_reordered_in_time_order_late_ones_rejected(
    paper: Scenario,
) -> None:
    clean = [(k, s) for k in range(8) for s in (1, 2)] + [(8, 1)]
    ref = _feed(paper, clean)
    # The same measurements duplicated, and swapped within their epoch (a measurement of
    # t_{k+1} closes t_k in realtime: later than that is late, below).
    noisy = [(0, 2), (0, 1), (0, 2), (1, 2), (1, 1), (2, 2), (2, 1), (2, 1), (3, 2), (3, 1),
             (4, 1), (4, 2), (4, 2), (5, 2), (5, 1), (6, 1), (6, 2), (7, 2), (7, 1), (8, 1)]
    gs = _feed(paper, noisy)
    assert gs.counters.duplicates == 3 and gs.counters.stale == 0
    assert len(gs.records) == len(ref.records) == 8
    for a, b in zip(gs.records, ref.records, strict=True):
        assert a.receiver_ids == b.receiver_ids
        np.testing.assert_array_equal(a.x, b.x)  # exactly as if nothing had happened
        np.testing.assert_array_equal(a.P, b.P)
    # Later than its epoch's tick (its own aircraft's clock moved 0.5 s past it, the next
    # epoch's measurement overtaking it): rejected, counted, and the track is what it would
    # be had that measurement been lost.
    late = [(k, s) for k in range(3) for s in (1, 2)] + [(3, 1), (4, 1), (4, 2), (3, 2), (5, 1)]
    lost = [(k, s) for k in range(3) for s in (1, 2)] + [(3, 1), (4, 1), (4, 2), (5, 1)]
    a_, b_ = _feed(paper, late), _feed(paper, lost)
    assert a_.counters.stale == 1 and a_.rejected()["stale"] == 1
    assert [r.receiver_ids for r in a_.records] == [r.receiver_ids for r in b_.records]
    np.testing.assert_array_equal(a_.records[-1].x, b_.records[-1].x)
