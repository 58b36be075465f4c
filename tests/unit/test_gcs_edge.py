"""The ground station translates each received message once, at its edge, and reads events only.

Two streams go through :meth:`GroundStation.receive`: the recorded ArduPlane SITL
traffic in ``tests/data`` and a synthesised one (an emulated ArduPlane brought up
from the ground by the station, then radar epochs, plus a TIMESYNC, a STATUSTEXT,
an invalid radar measurement, undecoded frames and another ground station). A probe
counts the calls of ``events.event_from_msg``, flags any wire reader called
outside it, and hands the station each message sealed: reading it anywhere but in
the edge function is recorded. About 2 s in all.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from gcs_helpers import radar_msg

from ground_station.loop import GroundStation, Outbound, RunOptions
from muav_core import vehicle
from muav_core.config import FleetConfig, paper_scenario
from muav_core.mavlink import events as rx
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink.local_links import read_tlog
from muav_core.mavlink.outbound import encode
from muav_core.mavlink.selective_udp import RawFrame
from sim_vehicles.profiles import make_aircraft
from tests.fleet_helpers import heard, wire

TLOG = Path(__file__).resolve().parent.parent / "data" / "sitl_heading_steps.tlog"
MAV = tr.mav
# Every function of translate that reads a received message's fields.
READERS = ["radar_from_msg", "param_name"]
"""The wire readers besides the edge (which calls them)."""


class Sealed:
    """A received message that notes every read of it made outside the edge function."""

    def __init__(self, msg: Any, probe: EdgeProbe) -> None:
        self.__dict__.update(_msg=msg, _probe=probe)

    def __getattr__(self, name: str) -> Any:
        if not self._probe.inside:
            self._probe.outside.append(f"{self._msg.get_type()}.{name}")
        return getattr(self._msg, name)


class EdgeProbe:
    """Counts edge translations per message; records wire reads the station makes outside them."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.station = False  # in a call of the station (the emulated aircraft parses too)
        self.inside = False
        self.translated: dict[int, int] = {}  # id(sealed message) -> calls
        self.outside: list[str] = []
        self.fed: list[Sealed] = []  # kept alive: ids stay unique
        edge = rx.event_from_msg

        def counted(msg: Any) -> rx.Event:
            if self.station:  # the station's edge (the emulated aircraft has its own)
                self.translated[id(msg)] = self.translated.get(id(msg), 0) + 1
            self.inside = True
            try:
                return edge(msg)
            finally:
                self.inside = False

        monkeypatch.setattr(rx, "event_from_msg", counted)
        for name in READERS:
            monkeypatch.setattr(tr, name, self._guarded(name, getattr(tr, name)))

    def _guarded(self, name: str, f: Any) -> Any:
        def reader(*args: Any, **kw: Any) -> Any:
            if self.station and not self.inside:
                self.outside.append(f"translate.{name}")
            return f(*args, **kw)

        return reader

    def receive(self, st: GroundStation, msg: Any, host_s: float | None) -> list[Outbound]:
        sealed = Sealed(msg, self)
        self.fed.append(sealed)
        self.station = True
        try:
            return st.receive(sealed, None, host_s)
        finally:
            self.station = False

    def poll(self, st: GroundStation, host_s: float | None) -> list[Outbound]:
        self.station = True
        try:
            return st.poll(host_s)
        finally:
            self.station = False

    def check(self) -> None:
        assert self.outside == [], f"read outside the edge: {sorted(set(self.outside))}"
        calls = Counter(self.translated.get(id(m), 0) for m in self.fed)
        assert calls == {1: len(self.fed)}, f"messages by edge calls: {dict(calls)}"


def test_recorded_arduplane_stream_is_translated_once_per_message(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    probe = EdgeProbe(monkeypatch)
    st = GroundStation(paper_scenario(), RunOptions())
    inbound = [m for _t, sent, m in read_tlog(TLOG) if not sent]
    types = {m.get_type() for m in inbound}
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "COMMAND_ACK", "PARAM_VALUE"} <= types
    for i, m in enumerate(inbound):
        probe.receive(st, m, 0.01 * i)
    probe.check()
    assert st.counters.received == len(inbound)
    ac = st.team.aircraft[1]
    assert ac.mode_name == "GUIDED" and ac.armed and sum(ac.acks.values()) == 16
    assert st.team.vehicle_s > 100.0  # GLOBAL_POSITION_INT boot times moved the team clock
    assert 1 in st.reach.readers  # its HEARTBEAT started the parameter reads


def test_synthesised_bringup_and_radar_stream_is_translated_once_per_message(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    probe = EdgeProbe(monkeypatch)
    sc = paper_scenario().replace(fleet=FleetConfig(profile="arduplane"))
    st = GroundStation(sc, RunOptions(expect_scenario_team=False))
    ac = make_aircraft(1, sc.vehicles[0], sc, lockstep=False)
    t = 0.0

    def deliver(out: list[Outbound]) -> None:
        """What the station sends, handled by the aircraft; its answers go back at once."""
        queue = list(out)
        while queue:
            o = queue.pop(0)
            if o.sysid in (None, 1):
                for r in ac.handle(heard(encode(o.sysid, o.order)), t):
                    queue += probe.receive(st, wire(r, 1, 1), t)

    def fly_to(t_end: float) -> None:
        nonlocal t
        while True:
            t_epoch = (ac.epoch_k + 1) * ac.dt_s
            t_next = min(t_epoch, ac.next_control_s(), ac.next_stream_s())
            if t_next > t_end + 1e-9:
                break
            t = t_next
            if t_epoch <= t + 1e-9:
                ac.begin_epoch(ac.epoch_k + 1)
                if st.ready(1) and ac.armed:
                    s = ac.state_at(t)
                    vn, ve = vehicle.ground_velocity(s, sc.wind.vn_mps, sc.wind.ve_mps)
                    msg = radar_msg(sc, 1, ac.epoch_k, s.north_m, s.east_m, vn, ve,
                                    lockstep=False)  # fmt: skip
                    deliver(probe.receive(st, wire(msg, 1, tr.COMP_ID_PERIPHERAL), t))
            ac.check_failsafe(t)
            if ac.next_control_s() <= t + 1e-9:
                ac.control(t)
            if ac.next_stream_s() <= t + 1e-9:
                for m in ac.due_streams(t):
                    deliver(probe.receive(st, wire(m, 1, 1), t))
            deliver(probe.poll(st, t))

    fly_to(90.0)
    assert st.bringups[1].ready, st.bringups[1].events
    # The rest of what a station may hear: a time sync, a text, an invalid measurement,
    # undecoded telemetry, another ground station.
    deliver(probe.receive(st, wire(MAV.MAVLink_timesync_message(0, int(t * 1e9)), 1, 1), t))
    deliver(probe.receive(st, wire(tr.statustext_msg("Mission: 1 Takeoff"), 1, 1), t))
    bad: Any = radar_msg(sc, 1, ac.epoch_k, 0.0, 0.0, 10.0, 0.0, lockstep=False)
    bad.carrier_freq = -1.0
    deliver(probe.receive(st, wire(bad, 1, tr.COMP_ID_PERIPHERAL), t))
    frame = bytes(tm.attitude_msg(t, 0.0, 0.0, 0.0, 0.0).pack(MAV.MAVLink(None, 1, 1)))
    deliver(probe.receive(st, RawFrame(frame, 1, 30), t))
    deliver(probe.receive(st, wire(tr.gcs_heartbeat_msg(), 7, 190), t))
    fly_to(t + 10.0)
    probe.check()
    assert st.counters.bad_radar == 1 and 7 in st.not_aircraft
    assert st.counters.steps >= 10 and st.commander.sent >= 10  # planned, commanded
    assert st.team.aircraft[1].acks.get(tr.RESULT_ACCEPTED, 0) >= 10
