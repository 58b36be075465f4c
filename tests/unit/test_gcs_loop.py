"""The ground station's protocol core, fed real MAVLink bytes without sockets."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from gcs_helpers import Wire, radar_msg

from ground_station.loop import GroundStation, Outbound, Planned, RunOptions, TicksChosen
from ground_station.ticks import LockstepTicks, RealtimeTicks
from muav_core import simulate, vehicle, world
from muav_core.config import Scenario
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.orders import FlightMode, HeadingSetpoint, SetMode, Step

P1 = (1500.0, 50.0, 10.0, 0.0)  # aircraft 1 at t = 0: north, east, vn, ve
P2 = (-2000.0, -2000.0, 10.0, 0.0)


def _kinds(out: list[Outbound]) -> list[type]:
    return [type(o.order) for o in out]


def _headings(out: list[Outbound]) -> dict[int, float]:
    """First transmissions of heading set-points (not retries), by sysid [rad]."""
    return {
        o.sysid: o.order.heading_rad
        for o in out
        if isinstance(o.order, HeadingSetpoint) and o.order.attempt == 0 and o.sysid is not None
    }


def _setpoints(out: list[Outbound]) -> list[Outbound]:
    return [o for o in out if isinstance(o.order, HeadingSetpoint | SetMode)]


@pytest.fixture
def wire() -> Wire:
    return Wire()


def test_lockstep_tick_waits_for_the_team_and_matches_simulate(
    paper: Scenario, wire: Wire
) -> None:
    truth = world.make_truth(paper, 0)
    st = GroundStation(paper, RunOptions(), truth=truth)
    out = st.receive(wire.from_(1, radar_msg(paper, 1, 0, *P1, truth=truth)), None, 0.0)
    assert st.counters.steps == 0 and _headings(out) == {}  # aircraft 2 is expected too
    out = st.receive(wire.from_(2, radar_msg(paper, 2, 0, *P2, truth=truth)), None, 0.0)
    assert st.counters.steps == 1 and isinstance(st.ticks, LockstepTicks)
    ref = simulate.run(paper, "ml", "trace", 0, duration_s=1.0)[0]
    expected = {i + 1: float(c) for i, c in enumerate(ref.cmd_heading_rad)}
    assert _headings(out) == expected
    steps = [o for o in out if isinstance(o.order, Step)]
    assert sorted(o.sysid for o in steps if o.sysid is not None) == [1, 2]
    assert all(isinstance(o.order, Step) and o.order.time_usec == 0 for o in steps)
    # Commands first, then the handshake that lets the world advance.
    kinds = [t for t in _kinds(out) if t in (HeadingSetpoint, Step)]
    assert kinds == [HeadingSetpoint, HeadingSetpoint, Step, Step]
    assert [type(h) for h in st.happenings()] == [TicksChosen, Planned]
    np.testing.assert_allclose(st.records[0].x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(st.records[0].truth, truth.at(0.0))
    assert st.records[0].t_s == 0.0


def test_late_measurement_is_stale_and_never_applied(paper: Scenario, wire: Wire) -> None:
    st = GroundStation(paper, RunOptions())
    st.receive(wire.from_(1, radar_msg(paper, 1, 0, *P1)), None, 0.0)
    st.receive(wire.from_(2, radar_msg(paper, 2, 0, *P2)), None, 0.0)
    x_before = st.track.estimate.x
    st.receive(wire.from_(2, radar_msg(paper, 2, 0, *P2)), None, 0.1)
    # The very measurement again after its epoch was planned: a duplicate (counted
    # apart from late ones; tests/unit/test_faults.py has a late one), never applied.
    assert st.counters.duplicates == 1 and st.rejected()["duplicate"] == 1
    assert st.counters.stale == 0
    np.testing.assert_array_equal(st.track.estimate.x, x_before)


def test_lockstep_timeout_drops_the_missing_aircraft_and_it_rejoins(
    paper: Scenario, wire: Wire
) -> None:
    st = GroundStation(paper, RunOptions(), ticks=LockstepTicks(wait_host_s=0.5))
    for k in range(2):
        for sysid, p in ((1, P1), (2, P2)):
            st.receive(wire.from_(sysid, radar_msg(paper, sysid, k, *p)), None, float(k))
    assert st.counters.steps == 2
    st.receive(wire.from_(1, radar_msg(paper, 1, 2, *P1)), None, 2.0)
    assert st.poll(2.2) == [] or st.counters.steps == 2  # not yet: within the wait
    assert st.counters.steps == 2
    out = st.poll(2.6)
    assert st.counters.steps == 3 and st.team.live_ids() == [1]
    assert _headings(out).keys() == {1}
    assert [o.sysid for o in out if isinstance(o.order, Step)] == [1]
    assert st.records[-1].receiver_ids == (1,)
    # Aircraft 2 comes back at the next epoch: readmitted, its last set-point restated.
    last_cmd_2 = st.team.aircraft[2].last_cmd_rad
    out = st.receive(wire.from_(2, radar_msg(paper, 2, 3, *P2)), None, 3.0)
    assert st.team.aircraft[2].rejoins == 1
    assert _headings(out) == {2: last_cmd_2}
    out = st.receive(wire.from_(1, radar_msg(paper, 1, 3, *P1)), None, 3.0)
    assert st.records[-1].receiver_ids == (1, 2)


def test_realtime_ticks_on_vehicle_time_without_dropping(paper: Scenario, wire: Wire) -> None:
    st = GroundStation(paper, RunOptions(), ticks=RealtimeTicks(grace_s=0.5))
    st.receive(wire.from_(2, tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)), None, None)
    st.receive(wire.from_(1, radar_msg(paper, 1, 0, *P1, lockstep=False)), None, None)
    gpi = tm.global_position_msg(0.4, 1504.0, 50.0, -100.0, 10.0, 0.0, 0.0, paper.base.origin)
    st.receive(wire.from_(1, gpi), None, None)
    assert st.counters.steps == 0
    gpi = tm.global_position_msg(0.6, 1506.0, 50.0, -100.0, 10.0, 0.0, 0.0, paper.base.origin)
    out = st.receive(wire.from_(1, gpi), None, None)
    assert st.counters.steps == 1 and _headings(out).keys() == {1}
    assert not [o for o in out if isinstance(o.order, Step)]  # realtime: no handshake
    assert st.team.live_ids() == [1, 2]  # a missing datagram is not a lost aircraft
    st.receive(wire.from_(2, radar_msg(paper, 2, 0, *P2, lockstep=False)), None, None)
    assert st.counters.stale == 1


def test_mode_change_restores_guided_and_restates_the_heading(
    paper: Scenario, wire: Wire
) -> None:
    st = GroundStation(paper, RunOptions())
    for sysid in (1, 2):
        st.receive(wire.from_(sysid, tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)), None, 0.0)
    st.receive(wire.from_(1, radar_msg(paper, 1, 0, *P1)), None, 0.0)
    st.receive(wire.from_(2, radar_msg(paper, 2, 0, *P2)), None, 0.0)
    cmd1 = st.team.aircraft[1].last_cmd_rad
    assert cmd1 is not None
    # A failsafe put aircraft 1 in LOITER: ask for GUIDED ...
    out = st.receive(wire.from_(1, tr.heartbeat_msg(tr.PlaneMode.LOITER, True)), None, 0.5)
    assert [o.order for o in _setpoints(out)] == [SetMode(FlightMode.GUIDED)]
    assert st.team.aircraft[1].mode_name == "LOITER"
    # ... and once back in GUIDED, restate the set-point (the mode change dropped it).
    out = st.receive(wire.from_(1, tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)), None, 0.6)
    assert _headings(out) == {1: cmd1}


def test_failed_heading_ack_asks_for_guided(paper: Scenario, wire: Wire) -> None:
    st = GroundStation(paper, RunOptions())
    st.receive(wire.from_(1, radar_msg(paper, 1, 0, *P1)), None, 0.0)
    st.receive(wire.from_(2, radar_msg(paper, 2, 0, *P2)), None, 0.0)
    ack = tr.command_ack_msg(tr.CMD_GUIDED_CHANGE_HEADING, tr.RESULT_FAILED, 255, 190)
    out = st.receive(wire.from_(2, ack), None, 0.1)
    assert [(o.sysid, o.order) for o in _setpoints(out)] == [(2, SetMode(FlightMode.GUIDED))]
    assert st.team.aircraft[2].acks == {tr.RESULT_FAILED: 1}


def test_unacknowledged_command_is_retried_with_confirmation(
    paper: Scenario, wire: Wire
) -> None:
    st = GroundStation(paper.replace(gcs=replace(paper.gcs, ack_timeout_s=0.2, max_retries=1)),
                       RunOptions())
    st.receive(wire.from_(1, radar_msg(paper, 1, 0, *P1)), None, 0.0)
    st.receive(wire.from_(2, radar_msg(paper, 2, 0, *P2)), None, 0.0)
    ack = tr.command_ack_msg(tr.CMD_GUIDED_CHANGE_HEADING, tr.RESULT_ACCEPTED, 255, 190)
    st.receive(wire.from_(1, ack), None, 0.05)
    retry = _setpoints(st.poll(0.3))
    assert [(o.sysid, o.order.attempt) for o in retry] == [(2, 1)]
    assert st.poll(0.6) == [] or not st.team.aircraft[2].pending
    assert st.team.aircraft[2].degraded and not st.team.aircraft[1].degraded
    assert "2:GUIDED!" in st.status_line() or "2:?!" in st.status_line()


def test_truth_is_nan_when_the_radar_is_not_simulated(paper: Scenario, wire: Wire) -> None:
    truth = world.make_truth(paper, 0)
    st = GroundStation(paper, RunOptions(), truth=truth)
    for sysid, p in ((1, P1), (2, P2)):
        msg = radar_msg(paper, sysid, 0, *p)
        msg.flags &= ~tr.RADAR_FLAG_SIMULATED
        st.receive(wire.from_(sysid, msg), None, 0.0)
    assert st.counters.steps == 1 and np.all(np.isnan(st.records[0].truth))


def test_non_finite_radar_is_counted_not_applied(paper: Scenario, wire: Wire) -> None:
    st = GroundStation(paper, RunOptions())
    msg = radar_msg(paper, 1, 0, *P1)
    msg.delay = math.nan
    st.receive(wire.from_(1, msg), None, 0.0)
    assert st.counters.bad_radar == 1 and st.rejected()["bad_wire"] == 1
    assert st.open_epochs == 0


def test_initial_previous_command_is_the_scenario_heading(paper: Scenario) -> None:
    st = GroundStation(paper, RunOptions())
    assert st.prev_cmd == {1: 0.0, 2: 0.0}
    assert vehicle.command_on_wire(st.prev_cmd[1]) == 0.0


def test_another_ground_station_is_never_a_team_member(paper: Scenario, wire: Wire) -> None:
    st = GroundStation(paper, RunOptions())
    assert st.receive(wire.from_(200, tr.gcs_heartbeat_msg()), None, 0.0) == []
    st.receive(wire.from_(200, tr.statustext_msg("hello")), None, 0.0)
    assert 200 not in st.team.aircraft and st.team.live_ids() == []
    st.receive(wire.from_(1, radar_msg(paper, 1, 0, *P1)), None, 0.0)
    st.receive(wire.from_(2, radar_msg(paper, 2, 0, *P2)), None, 0.0)
    assert st.counters.steps == 1 and st.team.live_ids() == [1, 2]


def test_track_loss_is_called_and_recovered_by_initiation(paper: Scenario, wire: Wire) -> None:
    """When the target the team measures is suddenly 1.5 km from the track (as after a
    missed manoeuvre), the integrity test calls the track lost within a few epochs, the
    next epoch initiates it again from the measurements alone, and one of the new
    hypotheses is the target."""
    truth = world.make_truth(paper, 0)
    jumped = world.Truth(dt_s=truth.dt_s, states=truth.states + np.array([1500.0, 0, 0, 0]))
    st = GroundStation(paper, RunOptions(), truth=jumped)
    statuses = []
    for k in range(12):
        src = truth if k < 4 else jumped
        for sysid, (n, e, vn, ve) in ((1, P1), (2, P2)):
            # Receivers held where they start: the geometry is not what this tests.
            st.receive(wire.from_(sysid, radar_msg(paper, sysid, k, n, e, vn, ve, truth=src)),
                       None, float(k))  # fmt: skip
        statuses.append(st.track.status)
    assert statuses[3] == "confirmed"
    lost_at = statuses.index("lost")
    assert 4 <= lost_at <= 6  # two or three wholly gated epochs fail the 20-epoch window
    assert st.counters.track_initiations == 1
    assert st.rejected()["gate"] == 2 * (lost_at - 3)  # both receivers, every gated epoch
    t = st.track.t_s
    errs = [np.hypot(*(h.estimate.x[:2] - jumped.at(t)[:2])) for h in st.track.hypotheses()]
    assert min(errs) < 30.0  # re-acquired: within a few sigma of the new truth
    assert st.counters.steps == 12


def test_payload_radar_before_its_autopilot_is_heard_is_not_planned(paper: Scenario) -> None:
    # A radar payload (its own component) may speak before the autopilot's first
    # HEARTBEAT; until that says whether the aircraft needs a bring-up, nothing is
    # planned or commanded (a set-point to an aircraft on the ground races its bring-up).
    wire = Wire()
    st = GroundStation(paper, RunOptions(), truth=None)
    payload = tr.COMP_ID_PERIPHERAL
    for sysid, (n, e) in ((1, (1500.0, 50.0)), (2, (-2000.0, -2000.0))):
        out = st.receive(wire.from_(sysid, radar_msg(paper, sysid, 0, n, e, 10.0, 0.0), payload),
                         None, 0.0)  # fmt: skip
        assert not _setpoints(out)
    assert st.counters.not_ready == 2 and st.counters.steps == 0
    for sysid in (1, 2):  # now the autopilots: airborne in GUIDED, no bring-up needed
        st.receive(wire.from_(sysid, tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)), None, 0.1)
    out: list[Outbound] = []
    for sysid, (n, e) in ((1, (1510.0, 50.0)), (2, (-1990.0, -2000.0))):
        out += st.receive(wire.from_(sysid, radar_msg(paper, sysid, 1, n, e, 10.0, 0.0), payload),
                          None, 1.0)  # fmt: skip
    assert st.counters.steps == 1 and st.counters.not_ready == 2
    assert {o.sysid for o in _setpoints(out)} == {1, 2}


def test_a_stale_prior_is_initiated_once_two_aircraft_report(paper: Scenario, wire: Wire) -> None:
    # The first aircraft up plans alone: one receiver cannot initiate a track, so the
    # stale-prior check waits for the first epoch that can, instead of giving up.
    from dataclasses import replace

    sc = replace(paper, track=replace(paper.track, initiate_pos_std_m=50.0))  # 100 m: stale
    truth = world.make_truth(sc, 0)
    st = GroundStation(sc, RunOptions(expect_scenario_team=False), ticks=LockstepTicks(),
                       truth=truth)  # fmt: skip
    st.receive(wire.from_(1, radar_msg(sc, 1, 0, *P1, truth=truth)), None, 0.0)
    assert st.counters.steps == 1 and st.counters.track_initiations == 0
    st.receive(wire.from_(2, radar_msg(sc, 2, 1, *P2, truth=truth)), None, 1.0)  # joins
    st.receive(wire.from_(1, radar_msg(sc, 1, 1, *P1, truth=truth)), None, 1.0)
    assert st.counters.steps == 2 and st.counters.track_initiations == 1


def _scan_msgs(scenario: Scenario, truth: world.Truth, seed: int, k: int, sysid: int,
               rx_state: tuple[float, float, float, float]) -> list[object]:  # fmt: skip
    """Receiver ``sysid``'s scan at epoch ``k`` as the emulated fleet sends it."""
    dets = world.scan(scenario, seed, truth, k * scenario.dt_s, sysid, *rx_state)
    rec = dets[0] if dets else world.synthesize(scenario, seed, truth, k * scenario.dt_s,
                                                sysid, *rx_state)  # fmt: skip
    flags = tr.RADAR_FLAG_SIMULATED | tr.RADAR_FLAG_RX_POSITION_VALID
    flags |= tr.RADAR_FLAG_RX_VELOCITY_VALID | tr.RADAR_FLAG_LOCKSTEP
    return tr.radar_scan_to_msgs(dets, rec, scenario.radar.carrier_hz, scenario.base.origin,
                                 flags=flags)  # fmt: skip


def test_a_first_scan_of_many_detections_is_held_whole_until_its_clock_starts(
    paper: Scenario, wire: Wire
) -> None:
    """With clutter an aircraft's first scan is several detections of one instant, all
    arriving before its clock is confirmed: they are held and planned whole. (Held four at
    most, the rest were refused: the first epoch of a large team had incomplete scans,
    taken for missed detections, and the track was called lost at once.)"""
    sc = replace(paper, radar=replace(paper.radar, clutter_per_epoch=5.0))
    wn, we = sc.wind.vn_mps, sc.wind.ve_mps
    states = simulate.initial_states(sc)
    rxs = [(s.north_m, s.east_m, *vehicle.ground_velocity(s, wn, we)) for s in states]
    flags = tr.RADAR_FLAG_SIMULATED | tr.RADAR_FLAG_RX_POSITION_VALID
    flags |= tr.RADAR_FLAG_RX_VELOCITY_VALID  # realtime: no lockstep flag
    seed = next(s for s in range(200)
                if len(world.scan(sc, s, world.make_truth(sc, s), 0.0, 1, *rxs[0])) >= 7)
    truth = world.make_truth(sc, seed)
    st = GroundStation(sc, RunOptions(), ticks=RealtimeTicks(grace_s=0.5))
    for sysid in (1, 2):
        st.receive(wire.from_(sysid, tr.heartbeat_msg(tr.PlaneMode.GUIDED, True)), None, 0.0)
    sizes = []
    for sysid, rx_state in ((1, rxs[0]), (2, rxs[1])):
        dets = world.scan(sc, seed, truth, 0.0, sysid, *rx_state)
        rec = dets[0] if dets else world.synthesize(sc, seed, truth, 0.0, sysid, *rx_state)
        msgs = tr.radar_scan_to_msgs(dets, rec, sc.radar.carrier_hz, sc.base.origin,
                                     flags=flags)  # fmt: skip
        sizes.append(len(dets))
        for m in msgs:
            st.receive(wire.from_(sysid, m, tr.COMP_ID_AUTOPILOT), None, 0.01)
    assert sizes[0] >= 7 and st.counters.steps == 0
    for sysid, (n, e, vn, ve) in ((1, rxs[0]), (2, rxs[1])):
        gpi = tm.global_position_msg(0.6, n + 0.6 * vn, e + 0.6 * ve, -100.0, vn, ve, 0.0,
                                     sc.base.origin)  # fmt: skip
        st.receive(wire.from_(sysid, gpi), None, 0.6)
    assert st.counters.steps == 1
    assert st.counters.incomplete_scans == 0 and st.counters.lost_scan_parts == 0
    assert st.epochs.planned_detections == sum(sizes)
    assert st.track.status != "lost"


def _clutter_epoch0(paper: Scenario) -> tuple[Scenario, int, list[tuple[float, ...]]]:
    """Paper geometry with p_detect 0.5 and clutter: a seed whose epoch 0 has several
    detections from aircraft 1 and an empty scan from aircraft 2."""
    sc = replace(paper, radar=replace(paper.radar, p_detect=0.5, clutter_per_epoch=1.5))
    wn, we = sc.wind.vn_mps, sc.wind.ve_mps
    states = simulate.initial_states(sc)
    rx_states = [(s.north_m, s.east_m, *vehicle.ground_velocity(s, wn, we)) for s in states]
    for seed in range(200):
        truth = world.make_truth(sc, seed)
        n1 = len(world.scan(sc, seed, truth, 0.0, 1, *rx_states[0]))
        n2 = len(world.scan(sc, seed, truth, 0.0, 2, *rx_states[1]))
        if n1 >= 2 and n2 == 0:
            return sc, seed, rx_states
    raise AssertionError("no such seed in 200")


def test_an_empty_scan_closes_the_epoch_and_the_scans_plan_as_in_process(
    paper: Scenario, wire: Wire
) -> None:
    sc, seed, rxs = _clutter_epoch0(paper)
    truth = world.make_truth(sc, seed)
    st = GroundStation(sc, RunOptions(seed=seed), truth=truth)
    msgs1 = _scan_msgs(sc, truth, seed, 0, 1, rxs[0])
    for m in msgs1:
        st.receive(wire.from_(1, m), None, 0.0)
    assert st.counters.steps == 0  # aircraft 2 has said nothing yet
    (empty,) = _scan_msgs(sc, truth, seed, 0, 2, rxs[1])
    out = st.receive(wire.from_(2, empty), None, 0.0)
    # Planned on the empty scan's arrival: nobody waits for a detection that will not come.
    assert st.counters.steps == 1 and st.counters.empty_scans == 1
    assert st.scan_summary() == {"empty_scans": 1, "incomplete_scans": 0, "lost_scan_parts": 0,
                                 "absent_scans": 0, "inconsistent_scans": 0}
    # Every detection of aircraft 1 went to the track manager, as muav simulate hands them.
    ref = simulate.run(sc, "ml", "trace", seed, duration_s=1.0)[0]
    assert st.records[0].receiver_ids == ref.receiver_ids == (1,)
    np.testing.assert_allclose(st.records[0].x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(st.records[0].P, ref.P, rtol=1e-12, atol=1e-9)
    h = _headings(out)
    assert h.keys() == {1} and h[1] == pytest.approx(float(ref.cmd_heading_rad[0]), abs=1e-9)
    # Both aircraft are released: the one with the empty scan flies its last command.
    assert sorted(o.sysid for o in out if isinstance(o.order, Step)) == [1, 2]


def test_a_scan_missing_a_part_waits_and_is_counted_as_a_lost_packet(
    paper: Scenario, wire: Wire
) -> None:
    sc, seed, rxs = _clutter_epoch0(paper)
    truth = world.make_truth(sc, seed)
    st = GroundStation(sc, RunOptions(seed=seed), truth=truth)
    msgs1 = _scan_msgs(sc, truth, seed, 0, 1, rxs[0])
    for m in msgs1[:-1]:  # the last part is lost on the link
        st.receive(wire.from_(1, m), None, 0.0)
    st.receive(wire.from_(2, _scan_msgs(sc, truth, seed, 0, 2, rxs[1])[0]), None, 0.0)
    assert st.counters.steps == 0  # aircraft 1's scan is incomplete: the epoch waits
    st.force_tick()
    c = st.counters
    assert (c.steps, c.empty_scans, c.incomplete_scans, c.lost_scan_parts) == (1, 1, 1, 1)
    assert c.absent_scans == 0 and st.team.live_ids() == [1, 2]  # nobody given up
    # The lost part arriving after the tick is late; a copy of a planned part is a duplicate.
    st.receive(wire.from_(1, msgs1[-1]), None, 0.1)
    st.receive(wire.from_(1, msgs1[0]), None, 0.1)
    assert (st.counters.stale, st.counters.duplicates) == (1, 1)
