"""Forged packets into the ground station's receive path must not steer it.

A clean realtime run of the paper team (positions at 10 Hz, SYSTEM_TIME and radar
each epoch, host clock at 10x) is synthesised once and fed to
:meth:`GroundStation.receive`; each test injects forged frames and compares with
the clean run: every step is planned, the tracking error stays within 1.2x, no
unknown system is planned on, and ``forged_summary()`` says what was rejected.
The aircraft fly open loop (the run does not depend on the commands), so the
two runs see the same genuine traffic. In-process, no sockets: about 15 s.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gcs_helpers import Wire, radar_msg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ground_station.loop import GroundStation, RunOptions
from muav_core import config, world
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr

MAV = tr.mav
PAPER = config.paper_scenario()
O = PAPER.base.origin
STEPS = 14
SPEEDUP = 10.0
HOSTILE = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
Frame = tuple[float, int, Any]  # (vehicle t, sysid, message)


def _genuine() -> list[Frame]:
    """The clean traffic: (vehicle time, sysid, message), in sending order."""
    truth = world.make_truth(PAPER, 0)
    out: list[Frame] = []
    for k in range(STEPS):
        for j in range(10):
            t = k + 0.1 * j
            for i, v in enumerate(PAPER.vehicles):  # straight and level, open loop
                hd = np.radians(v.heading_deg)
                vn, ve = v.speed_mps * np.cos(hd), v.speed_mps * np.sin(hd)
                n, e = v.north_m + vn * t, v.east_m + ve * t
                if j == 0:
                    out.append((t, i + 1, tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)))
                out.append((t, i + 1, tm.global_position_msg(t, n, e, -100.0, vn, ve, 0.0, O)))
                if j == 0:
                    out.append((t, i + 1, tm.system_time_msg(t, 0)))
                    out.append((t, i + 1, radar_msg(PAPER, i + 1, k, n, e, vn, ve, truth=truth,
                                                    lockstep=False)))
    return out


GENUINE = _genuine()


def _run(forged: list[tuple[int, int, Any]]) -> GroundStation:
    """Feed the clean run, and each ``(after frame i, sysid, msg)`` of ``forged``."""
    wire = Wire()
    gs = GroundStation(PAPER, RunOptions(), truth=world.make_truth(PAPER, 0, extra_steps=2))
    extra: dict[int, list[tuple[int, Any]]] = {}
    for i, sysid, msg in forged:
        extra.setdefault(i, []).append((sysid, msg))
    for i, (t, sysid, msg) in enumerate(GENUINE):
        host = 100.0 + t / SPEEDUP
        gs.receive(wire.from_(sysid, msg), None, host)
        for fs, fm in extra.get(i, ()):
            gs.receive(wire.from_(fs, fm), None, host + 0.001)
        gs.poll(host)
    return gs


def _err(gs: GroundStation, after_s: float) -> float:
    e = [float(np.hypot(*(r.x[:2] - r.truth[:2]))) for r in gs.records if r.t_s >= after_s]
    return float(np.mean(e))


CLEAN = _run([])


def _check(gs: GroundStation, after_s: float) -> None:
    assert gs.counters.steps >= CLEAN.counters.steps - 1
    assert len(gs.records) >= len(CLEAN.records) - 1
    assert gs.counters.stale <= CLEAN.counters.stale + 1
    assert _err(gs, after_s) <= 1.2 * _err(CLEAN, after_s) + 1e-9
    assert all(set(r.receiver_ids) <= {1, 2} for r in gs.records)


def _at(t_s: float) -> int:
    return next(i for i, f in enumerate(GENUINE) if f[0] >= t_s)


def test_the_clean_run_plans_every_step_and_rejects_nothing() -> None:
    assert CLEAN.counters.steps >= STEPS - 1 and CLEAN.forged_summary()["rejected_times"] == {}


def _radar_at(usec: int, sysid: int = 1) -> Any:
    m = radar_msg(PAPER, sysid, 0, 1500.0, 50.0, 10.0, 0.0, lockstep=False)
    m.time_usec = usec
    return m


FORGERIES: dict[str, Any] = {
    "radar_future": lambda: _radar_at(10**13),
    "radar_past": lambda: _radar_at(1_000_000),
    "position_4e9": lambda: tm.global_position_msg(4e6, 0.0, 0.0, -100.0, 0.0, 0.0, 0.0, O),
    "system_time_ahead": lambda: MAV.MAVLink_system_time_message(0, 4_000_000_000),
    "timesync_ahead": lambda: MAV.MAVLink_timesync_message(0, 4 * 10**18),
    "fake_reboot": lambda: tm.global_position_msg(0.2, 1500.0, 50.0, -100.0, 10.0, 0.0, 0.0, O),
}


@HOSTILE
@given(kind=st.sampled_from(sorted(FORGERIES)), t=st.floats(3.0, STEPS - 6.0),
       sysid=st.sampled_from([1, 2]))
def test_one_forged_time_changes_nothing_dropping_it_would_not(kind: str, t: float,
                                                                sysid: int) -> None:
    gs = _run([(_at(t), sysid, FORGERIES[kind]())])
    _check(gs, t)
    rejected = gs.forged_summary()["rejected_times"]
    if kind != "radar_past":  # a radar of a planned epoch is counted stale instead
        assert sum(n for by in rejected.values() for n in by.values()) >= 1, rejected
    else:
        c, c0 = gs.counters, CLEAN.counters
        assert c.stale + c.duplicates == c0.stale + c0.duplicates + 1


def test_the_reported_attack_one_radar_at_1e13_no_longer_stops_tracking() -> None:
    gs = _run([(_at(5.0), 1, _radar_at(10**13))])
    _check(gs, 5.0)
    assert gs.forged_summary()["rejected_times"] == {"time_ahead": {"1": 1}}


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ids=st.lists(st.integers(3, 254), min_size=20, max_size=60))
def test_a_flood_of_unknown_systems_is_counted_never_planned_or_greeted(ids: list[int]) -> None:
    start = _at(4.0)
    forged = []
    for j, s in enumerate(ids):
        forged.append((start + j, s, tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)))
        forged.append((start + j, s, _radar_at(4_000_000 + 1_000_000 * (j % 5), s)))
    gs = _run(forged)
    _check(gs, 4.0)
    unk = gs.forged_summary()["unknown_systems"]
    assert unk["count"] == len(set(ids)) and unk["packets"] == 2 * len(ids)
    assert len(unk["sysids"]) <= 8 and unk["following"] <= 16
    assert set(gs.team.aircraft) == {1, 2}  # never registered, so never greeted or commanded
