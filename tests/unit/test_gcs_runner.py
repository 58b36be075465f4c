"""The real-time adapter: timeouts are judged only on traffic that has been read."""

from __future__ import annotations

import time

from ground_station.loop import GroundStation, StationConfig
from ground_station.runner import StationRunner
from muav_core.config import Scenario
from muav_core.mavlink import links
from muav_core.mavlink import translate as tr

_PARAMS = (float(tr.HEADING_TYPE_HEADING), 10.0, 1.0, 0.0, 0.0, 0.0, 0.0)


def test_no_retry_while_the_ack_may_be_unread(paper: Scenario) -> None:
    """An overdue set-point is not retransmitted while a read stopped at its batch limit."""
    url = "mem:test-gcs-runner-backlog"
    with links.open_link(url, 255, 190) as gcs, links.open_link(url, 1, 1) as aircraft:
        st = GroundStation(paper, StationConfig())
        runner = StationRunner(st, [gcs])
        aircraft.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
        assert runner.step(0.0) == 1
        st.team.sent(st.team.aircraft[1], tr.CMD_GUIDED_CHANGE_HEADING, _PARAMS, 0.0)
        gcs.drained = False  # as after a read of a full batch: its ack may be queued
        runner.step(0.6)  # 0.35 s past the ack timeout
        assert st.counters.retries == 0
        gcs.drained = True  # read up: the ack is not there
        runner.step(0.7)
        assert st.counters.retries == 1


def test_poll_is_deferred_at_most_max_poll_defer_s(paper: Scenario) -> None:
    """However far behind the reads are, the timers (heartbeats, retries) still run."""
    url = "mem:test-gcs-runner-defer"
    with links.open_link(url, 255, 190) as gcs, links.open_link(url, 1, 1) as aircraft:
        st = GroundStation(paper, StationConfig())
        runner = StationRunner(st, [gcs])
        aircraft.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
        runner.step(0.0)
        st.team.sent(st.team.aircraft[1], tr.CMD_GUIDED_CHANGE_HEADING, _PARAMS, 0.0)
        gcs.drained = False
        runner.step(0.9)
        assert st.counters.retries == 0
        runner.step(runner.max_poll_defer_s + 0.01)
        assert st.counters.retries == 1


def test_a_new_aircraft_is_greeted_alone(paper: Scenario) -> None:
    """The greeting HEARTBEAT of a newly heard aircraft goes to it, not to the whole team."""
    with links.open_link("udpin:127.0.0.1:0", 255, 190) as gcs:
        port = gcs.local_address[1]
        a1 = links.open_link(f"udpout:127.0.0.1:{port}", 1, 1)
        a2 = links.open_link(f"udpout:127.0.0.1:{port}", 2, 1)
        try:
            st = GroundStation(paper, StationConfig())
            runner = StationRunner(st, [gcs])
            a1.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
            links.wait_readable([gcs], 2.0)
            runner.step(0.0)  # aircraft 1: its greeting (and the first team heartbeat)
            links.wait_readable([a1], 2.0)
            assert [m.get_type() for m in a1.recv()][:1] == ["HEARTBEAT"]
            a2.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
            links.wait_readable([gcs], 2.0)
            runner.step(0.1)  # aircraft 2 greeted; no team heartbeat due yet
            links.wait_readable([a2], 2.0)
            assert [m.get_type() for m in a2.recv()][:1] == ["HEARTBEAT"]
            time.sleep(0.05)
            assert a1.recv() == []
        finally:
            a1.close()
            a2.close()
