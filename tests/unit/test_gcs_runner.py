"""The real-time adapter: timeouts judged only on traffic read; an epoch's radar first."""

from __future__ import annotations

import dataclasses
import gc
import math
import time
from pathlib import Path

from ground_station.loop import GroundStation, RunOptions
from ground_station.runner import StationRunner
from muav_core import world
from muav_core.config import Scenario
from muav_core.mavlink import framing, links, local_links, transport
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink.links import open_link
from muav_core.orders import HeadingSetpoint

_SETPOINT = HeadingSetpoint(math.radians(10.0), 1.0)


def test_no_retry_while_the_ack_may_be_unread(paper: Scenario) -> None:
    """An overdue set-point is not retransmitted while a read stopped at its batch limit."""
    url = "mem:test-gcs-runner-backlog"
    with links.open_link(url, 255, 190) as gcs, links.open_link(url, 1, 1) as aircraft:
        st = GroundStation(paper, RunOptions())
        runner = StationRunner(st, [gcs])
        aircraft.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
        assert runner.step(0.0) == 1
        st.team.sent(st.team.aircraft[1], _SETPOINT, 0.0)
        gcs.drained = False  # as after a read of a full batch: its ack may be queued
        runner.step(0.6)  # 0.35 s past the ack timeout
        assert st.commander.retries == 0
        gcs.drained = True  # read up: the ack is not there
        runner.step(0.7)
        assert st.commander.retries == 1


def test_poll_is_deferred_at_most_max_poll_defer_s(paper: Scenario) -> None:
    """However far behind the reads are, the timers (heartbeats, retries) still run."""
    url = "mem:test-gcs-runner-defer"
    with links.open_link(url, 255, 190) as gcs, links.open_link(url, 1, 1) as aircraft:
        st = GroundStation(paper, RunOptions())
        runner = StationRunner(st, [gcs])
        aircraft.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
        runner.step(0.0)
        st.team.sent(st.team.aircraft[1], _SETPOINT, 0.0)
        gcs.drained = False
        runner.step(0.9)
        assert st.commander.retries == 0
        runner.step(runner.max_poll_defer_s + 0.01)
        assert st.commander.retries == 1


def test_a_new_aircraft_is_greeted_alone(paper: Scenario) -> None:
    """The greeting HEARTBEAT of a newly heard aircraft goes to it, not to the whole team."""
    with links.open_link("udpin:127.0.0.1:0", 255, 190) as gcs:
        port = gcs.local_address[1]
        a1 = links.open_link(f"udpout:127.0.0.1:{port}", 1, 1)
        a2 = links.open_link(f"udpout:127.0.0.1:{port}", 2, 1)
        try:
            st = GroundStation(paper, RunOptions())
            runner = StationRunner(st, [gcs])
            a1.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
            transport.wait_readable([gcs], 2.0)
            runner.step(0.0)  # aircraft 1: its greeting (and the first team heartbeat)
            transport.wait_readable([a1], 2.0)
            assert [m.get_type() for m in a1.recv()][:1] == ["HEARTBEAT"]
            a2.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
            transport.wait_readable([gcs], 2.0)
            runner.step(0.1)  # aircraft 2 greeted; no team heartbeat due yet
            transport.wait_readable([a2], 2.0)
            assert [m.get_type() for m in a2.recv()][:1] == ["HEARTBEAT"]
            time.sleep(0.05)
            assert a1.recv() == []
        finally:
            a1.close()
            a2.close()


def _position(paper: Scenario, t_s: float, sysid: int) -> object:
    v = paper.vehicles[sysid - 1]
    return tm.global_position_msg(t_s, v.north_m, v.east_m, -100.0, 10.0, 0.0, 0.0,
                                  paper.base.origin)  # fmt: skip


def _team_burst(paper: Scenario, t_s: float, sysids: list[int]) -> list[list[object]]:
    """Each aircraft's datagram at epoch ``t_s``: its position, then its radar measurement."""
    truth = world.make_truth(paper, 0)
    out = []
    for s in sysids:
        v = paper.vehicles[s - 1]
        meas = world.synthesize(paper, 0, truth, t_s, s, v.north_m, v.east_m, 10.0, 0.0)
        out.append([_position(paper, t_s, s),
                    tr.radar_to_msg(meas, paper.radar.carrier_hz, paper.base.origin)])
    return out


def _received_and_sent(path: Path) -> list[str]:
    """The tlog as the station saw it: ``in:TYPE:sysid`` / ``out:TYPE``, heartbeats left out."""
    rows = []
    for _t, sent, m in local_links.read_tlog(path):
        if m.get_type() == "HEARTBEAT":
            continue
        rows.append(f"out:{m.get_type()}" if sent else f"in:{m.get_type()}:{m.get_srcSystem()}")
    return rows


class _Team:
    """The paper's aircraft on their own ``udpout`` links to one station over loopback."""

    def __init__(self, paper: Scenario, tmp_path: Path) -> None:
        self.gcs = open_link("udpin:127.0.0.1:0", hold_frames=True)
        port = self.gcs.local_address[1]
        self.ids = list(range(1, paper.n_vehicles + 1))
        self.aircraft = [links.open_link(f"udpout:127.0.0.1:{port}", s, 1) for s in self.ids]
        self.tlog_path = tmp_path / "gcs.tlog"
        self.tlog = framing.TlogWriter(self.tlog_path)
        self.st = GroundStation(paper, RunOptions())
        self.runner = StationRunner(self.st, [self.gcs], tlog=self.tlog)

    def deliver(self, batches: list[list[object]], host_s: float) -> None:
        """Send each aircraft's batch as one datagram, then read them all in one pass."""
        for a, msgs in zip(self.aircraft, batches, strict=False):
            if msgs:
                a.send_batch(msgs)  # on loopback, queued at the station when this returns
        self.runner.step(host_s)
        assert self.gcs.drained

    def start(self, paper: Scenario) -> None:
        """Heard, then two positions each: every aircraft's clock runs."""
        self.deliver([[tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)] for _ in self.ids], 0.0)
        for t in (0.2, 0.4):
            self.deliver([[_position(paper, t, s)] for s in self.ids], t)
        assert set(self.st.team.aircraft) == set(self.ids)

    def close(self) -> None:
        for a in self.aircraft:
            a.close()
        self.gcs.close()
        self.tlog.close()


def test_an_epoch_s_radar_is_planned_before_the_telemetry_read_with_it(
    paper: Scenario, tmp_path: Path
) -> None:
    """Real time: once an epoch's radar has begun, the rest waits until its set-points left."""
    paper = _four(paper)
    team = _Team(paper, tmp_path)
    try:
        team.start(paper)
        team.deliver(_team_burst(paper, 1.0, team.ids), 1.0)
        assert team.st.counters.steps == 1
        assert not team.runner._deferred  # handed on at once after the plan
    finally:
        team.close()
    n = len(team.ids)
    rows = [r for r in _received_and_sent(team.tlog_path) if r.startswith(("in:", "out:COMMAND"))]
    rows = rows[2 * len(team.ids):]  # the start's positions
    first, rest = rows[:2], rows[2:]
    # The first datagram opens the epoch (its position came before any radar).
    assert first == ["in:GLOBAL_POSITION_INT:1", "in:MUAV_RADAR_MEASUREMENT:1"]
    assert rest[: n - 1] == [f"in:MUAV_RADAR_MEASUREMENT:{s}" for s in team.ids[1:]]
    assert rest[n - 1 : 2 * n - 1] == ["out:COMMAND_LONG"] * n
    assert rest[2 * n - 1 :] == [f"in:GLOBAL_POSITION_INT:{s}" for s in team.ids[1:]]


def _four(paper: Scenario) -> Scenario:
    """The paper's team twice over, the second pair 500 m further north."""
    more = tuple(dataclasses.replace(v, north_m=v.north_m + 500.0) for v in paper.vehicles)
    return dataclasses.replace(paper, vehicles=paper.vehicles + more)


def test_held_telemetry_waits_at_most_max_defer_s_and_is_never_lost(
    paper: Scenario, tmp_path: Path
) -> None:
    """An epoch left open by a missing aircraft: read up, the held traffic goes on a chunk a
    pass; however busy, all of it once the oldest waited max_defer_s; what is still held when
    the run ends is handed on (and logged) then."""
    paper = _four(paper)
    team = _Team(paper, tmp_path)
    try:
        team.start(paper)
        team.runner.defer_chunk = 1
        burst = _team_burst(paper, 1.0, team.ids)
        burst[-1] = []  # the last aircraft's datagram is lost: the epoch stays open
        received = team.st.counters.received
        team.deliver(burst, 1.0)
        assert team.st.counters.steps == 0 and team.st.open_epochs == 1
        held = len(team.ids) - 2  # the positions after the epoch opened
        assert len(team.runner._deferred) == held - 1  # one went on: read up
        team.runner.step(1.01)
        assert not team.runner._deferred
        assert team.st.counters.received == received + 2 * (len(team.ids) - 1)
        # Never read up (a backlog): held until the oldest waited max_defer_s.
        team.runner.defer_chunk = 0
        team.deliver(_team_burst(paper, 2.0, team.ids[:1]) + [[_position(paper, 2.0, s)]
                                                             for s in team.ids[1:]], 2.0)
        assert len(team.runner._deferred) == len(team.ids)  # epoch 1 is still open
        oldest = team.runner._deferred[0][3]  # the host time it was held
        team.runner.step(oldest + team.runner.max_defer_s / 2)
        assert len(team.runner._deferred) == len(team.ids)
        team.runner.step(oldest + team.runner.max_defer_s)
        assert not team.runner._deferred
        # Again, and the run ends while they are held.
        team.deliver([[_position(paper, 2.1, s)] for s in team.ids], 2.1)
        assert len(team.runner._deferred) == len(team.ids)
        team.runner.run(lambda st: True)
        assert not team.runner._deferred
    finally:
        team.close()
    rows = _received_and_sent(team.tlog_path)
    n = len(team.ids)
    assert rows.count("in:GLOBAL_POSITION_INT:1") == 2 + 1 + 1 + 1
    assert sum(r.startswith("in:GLOBAL_POSITION_INT") for r in rows) == 2 * n + (n - 1) + 2 * n


def test_full_garbage_collection_waits_for_the_moment_after_a_plan(paper: Scenario) -> None:
    """Collected between passes, the full collection just after an epoch was planned; the
    interpreter's own collection is back as it was once run() returns."""
    url = "mem:test-gcs-runner-gc"
    with links.open_link(url, 255, 190) as gcs:
        st = GroundStation(paper, RunOptions())
        runner = StationRunner(st, [gcs], full_gc_period_s=10.0)
        try:
            runner.steps += 1  # an epoch planned
            runner._collect_garbage(100.0, idle=True)
            assert runner._last_full_gc_s == 100.0 and gc.get_freeze_count() > 0
            runner._collect_garbage(111.0, idle=True)  # period over, but mid-way to the next
            assert runner._last_full_gc_s == 100.0
            runner.steps += 1
            runner._collect_garbage(111.2, idle=False)  # just planned, but busy
            assert runner._last_full_gc_s == 100.0
            runner._collect_garbage(111.3, idle=True)
            assert runner._last_full_gc_s == 111.3
        finally:
            gc.unfreeze()
        assert gc.isenabled()
        runner.run(lambda s: True)
        assert gc.isenabled() and gc.get_freeze_count() == 0
