"""The ground station's aircraft registry: discovery, silence, rejoin, acks and retries."""

from __future__ import annotations

import pytest

from ground_station.team import LinkState, TeamRegistry
from muav_core.mavlink.translate import (
    CMD_GUIDED_CHANGE_HEADING,
    RESULT_ACCEPTED,
    RESULT_IN_PROGRESS,
)
from muav_core.orders import HeadingSetpoint, ParamRequest

SETPOINT = HeadingSetpoint(1.5, 10.0)


def test_discovery_and_silence_on_the_vehicle_clock() -> None:
    reg = TeamRegistry(silent_after_s=3.0, host_silent_after_s=1e9)
    a1 = reg.heard(1, "addr1", host_s=0.0)
    a2 = reg.heard(2, "addr2", host_s=0.0)
    reg.timed(a1, 0.0)
    reg.timed(a2, 0.0)
    assert reg.live_ids() == [1, 2]
    # Aircraft 1 keeps talking; 2 falls quiet. Nothing happens until 3 s of vehicle time.
    for t in (1.0, 2.0, 3.0):
        reg.timed(reg.heard(1, "addr1", host_s=t), t)
        assert reg.check_silence(None) == []
    reg.timed(reg.heard(1, "addr1", host_s=3.5), 3.5)
    assert [a.sysid for a in reg.check_silence(None)] == [2]
    assert reg.live_ids() == [1]
    assert a2.state is LinkState.SILENT and a2.drops == 1
    # Any packet readmits it, counted as a rejoin, with its new route.
    reg.heard(2, "addr2b", host_s=4.0)
    assert reg.live_ids() == [1, 2]
    assert a2.rejoins == 1 and a2.route == "addr2b"
    reasons = [e.reason for e in reg.events]
    assert reasons == ["discovered", "discovered", "silent (vehicle clock)", "rejoined"]


def test_newly_heard_aircraft_is_not_silent_before_its_first_timed_message() -> None:
    reg = TeamRegistry(silent_after_s=3.0)
    reg.timed(reg.heard(1, None, 0.0), 100.0)
    reg.heard(2, None, 0.0)  # a HEARTBEAT: no time of its own
    assert reg.check_silence(None) == []


def test_host_clock_silence_catches_a_stopped_world() -> None:
    reg = TeamRegistry(silent_after_s=3.0, host_silent_after_s=2.0)
    reg.timed(reg.heard(1, None, host_s=10.0), 5.0)
    assert reg.check_silence(11.9) == []
    assert [a.sysid for a in reg.check_silence(12.1)] == [1]


def test_ack_settles_and_retries_are_bounded_then_degraded() -> None:
    reg = TeamRegistry(ack_timeout_s=0.25, max_retries=2)
    ac = reg.heard(1, None, 0.0)
    reg.sent(ac, SETPOINT, host_s=0.0)
    assert reg.due_retries(0.1) == []
    first = reg.due_retries(0.3)
    assert [(a.sysid, p.attempts) for a, p in first] == [(1, 2)]
    assert first[0][1].retry() == HeadingSetpoint(1.5, 10.0, attempt=1)
    assert [p.attempts for _, p in reg.due_retries(0.6)] == [3]
    assert not ac.degraded
    assert reg.due_retries(0.9) == []  # out of retries: dropped, aircraft degraded
    assert ac.degraded and ac.retries == 2 and not ac.pending
    # A later accepted command clears the degraded mark.
    reg.sent(ac, SETPOINT, host_s=1.0)
    assert reg.ack(ac, CMD_GUIDED_CHANGE_HEADING, RESULT_IN_PROGRESS) is None  # still pending
    settled = reg.ack(ac, CMD_GUIDED_CHANGE_HEADING, RESULT_ACCEPTED)
    assert settled is not None and settled.order == SETPOINT
    assert not ac.degraded and not ac.pending
    assert ac.acks == {RESULT_IN_PROGRESS: 1, RESULT_ACCEPTED: 1}


def test_give_up_registers_a_never_heard_aircraft_as_silent() -> None:
    reg = TeamRegistry()
    reg.give_up(3, "never heard")
    assert reg.live_ids() == []
    reg.heard(3, None, 0.0)
    assert reg.live_ids() == [3] and reg.aircraft[3].rejoins == 1
    assert "3:" in reg.status()


def test_reach_from_the_aircraft_parameters_or_the_scenario() -> None:
    import dataclasses
    import math

    from ground_station.team import Reach
    from muav_core.config import paper_scenario
    from muav_core.mavlink import events as rx
    from muav_core.mavlink import translate as tr
    from tests.fleet_helpers import wire

    sc = paper_scenario()
    # Vehicle 2 is configured bank-limited at 30 degrees (it turns at 0.75 of a coordinated turn).
    v2 = dataclasses.replace(sc.vehicles[1], turn_model="bank-limited", roll_limit_deg=30.0,
                             turn_efficiency=0.75)  # fmt: skip
    sc = sc.replace(vehicles=(sc.vehicles[0], v2))
    reach = Reach(sc, retry_s=1.0)

    def _ev(msg: object, sysid: int, compid: int) -> rx.Event:
        return rx.event_from_msg(wire(msg, sysid, compid))

    hb = tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)
    assert [o.name for o in reach.on_event(_ev(hb, 1, 1), 0.0)] == [
        "AIRSPEED_CRUISE", "ROLL_LIMIT_DEG"]  # fmt: skip
    assert reach.on_event(_ev(hb, 1, 1), 0.1) == []  # asked once per aircraft
    reach.on_event(_ev(hb, 2, 1), 0.0)
    assert 1 not in reach.turn_limits()  # first-order, unanswered: no limit
    assert reach.source(1) == "telemetry"
    reach.on_event(_ev(tr.param_value_msg("ROLL_LIMIT_DEG", 65.0), 1, 1), 0.2)
    reach.on_event(_ev(tr.param_value_msg("AIRSPEED_CRUISE", 22.0), 1, 1), 0.2)
    lim = reach.turn_limits()[1]
    assert reach.source(1) == "params"
    # p3 = 10 m/s^2 binds (g tan 65 = 21); never computed below the cruise airspeed; the
    # fraction of a coordinated turn it achieves is the scenario vehicle's (paper: the default).
    eta = sc.vehicles[0].turn_efficiency
    assert lim.rate_rad_s(25.0) == pytest.approx(eta * 10.0 / 25.0)
    assert lim.rate_rad_s(15.0) == pytest.approx(eta * 10.0 / 22.0)
    # Aircraft 2 never answers: after the retries the scenario's limit stays, and says so.
    for t in (1.0, 2.0, 3.0, 4.0):
        reach.poll(t)
    assert reach.readers[2].gave_up
    summary = reach.summary([])
    assert summary["1"]["source"] == "params" and "note" not in summary["1"]
    assert summary["2"]["source"] == "telemetry" and "AIRSPEED_CRUISE" in summary["2"]["note"]
    lim2 = reach.turn_limits()[2]
    assert lim2.rate_rad_s(20.0) == pytest.approx(0.75 * 9.80665 * math.tan(math.radians(30)) / 20)


def test_station_plans_an_armed_aircraft_within_the_reach_its_parameters_give() -> None:
    import math

    from gcs_helpers import Wire, radar_msg

    from ground_station.loop import GroundStation, RunOptions
    from muav_core import world
    from muav_core.config import paper_scenario
    from muav_core.geometry import wrap_pi_scalar
    from muav_core.mavlink import translate as tr

    sc = paper_scenario()
    wire = Wire()
    st = GroundStation(sc, RunOptions())
    hb = tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)
    asked: dict[int, list[str]] = {}
    for sysid in (1, 2):  # first heard armed: no bring-up, but its parameters are asked for
        out = st.receive(wire.from_(sysid, hb), None, 0.0)
        asked[sysid] = [o.order.name for o in out
                        if isinstance(o.order, ParamRequest) and o.sysid == sysid]  # fmt: skip
    assert asked == {1: ["AIRSPEED_CRUISE", "ROLL_LIMIT_DEG"],
                     2: ["AIRSPEED_CRUISE", "ROLL_LIMIT_DEG"]}  # fmt: skip
    for name, value in (("AIRSPEED_CRUISE", 22.0), ("ROLL_LIMIT_DEG", 65.0)):
        st.receive(wire.from_(1, tr.param_value_msg(name, value)), None, 0.1)
    # Both fly 25 m/s, away from where the paper's first plan turns them.
    truth = world.make_truth(sc, 0)
    heading = {1: math.pi, 2: 0.0}
    pos = {1: (1500.0, 50.0), 2: (-2000.0, -2000.0)}
    out = []
    for sysid in (1, 2):
        vn, ve = 25.0 * math.cos(heading[sysid]), 25.0 * math.sin(heading[sysid])
        out += st.receive(wire.from_(sysid, radar_msg(sc, sysid, 0, *pos[sysid], vn, ve,
                                                      truth=truth)), None, 0.2)  # fmt: skip
    cmds = {o.sysid: o.order.heading_rad for o in out if isinstance(o.order, HeadingSetpoint)}
    assert set(cmds) == {1, 2}
    # eta p3 / V per 1 s step (g tan 65 deg = 21 m/s^2 does not bind)
    reach_1 = sc.vehicles[0].turn_efficiency * 10.0 / 25.0
    assert abs(wrap_pi_scalar(cmds[1] - heading[1])) <= reach_1 + 1e-6
    # Aircraft 2 never answered: a first-order scenario aircraft, planned without a limit.
    assert abs(wrap_pi_scalar(cmds[2] - heading[2])) > reach_1
    summary = st.reach.summary(st.records)
    assert summary["1"]["source"] == "params"
    assert summary["1"]["max_turn_rate_dps"] == pytest.approx(math.degrees(reach_1))
    assert summary["2"]["source"] == "telemetry" and summary["2"]["max_turn_rate_dps"] is None
