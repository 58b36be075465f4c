"""The ground station in lockstep with aircraft still in their bring-up (sans-I/O).

A lockstep world waits for every aircraft's MUAV_STEP, but no epoch is planned on an
aircraft that is not ready: the station releases such an aircraft at its radar, so a team
that takes off (the emulated ``px4`` profile) is not held a lockstep timeout per epoch.
"""

from __future__ import annotations

from pathlib import Path

from ground_station.loop import GroundStation, Outbound, RunOptions
from muav_core.mavlink import px4
from muav_core.orders import Step
from muav_core.sources import load_scenario
from tests.fleet_helpers import wire
from tests.gcs_helpers import radar_msg

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "px4-pair.toml"


def _steps(out: list[Outbound]) -> list[tuple[int | None, int]]:
    return [(o.sysid, o.order.time_usec) for o in out if isinstance(o.order, Step)]


def test_an_aircraft_in_its_bring_up_is_released_at_its_radar() -> None:
    sc = load_scenario(str(SCENARIO))
    st = GroundStation(sc, RunOptions(seed=sc.seed))
    for sysid in (1, 2):
        st.receive(wire(px4.heartbeat_msg(px4.HOLD, armed=False), sysid, 1), None, 0.0)
    assert st.bringing_up and not st.ready(1)
    for k in range(3):
        for sysid in (1, 2):
            msg = radar_msg(sc, sysid, k, 500.0, 700.0, 0.0, 0.0, seed=sc.seed)
            out = st.receive(wire(msg, sysid, 1), None, 0.1 * k)
            assert _steps(out) == [(sysid, k * 1_000_000)]  # at once, with nothing planned
    assert st.counters.steps == 0 and st.counters.not_ready == 6


def test_a_realtime_radar_of_an_aircraft_in_its_bring_up_releases_nothing() -> None:
    sc = load_scenario(str(SCENARIO))
    st = GroundStation(sc, RunOptions(seed=sc.seed))
    st.receive(wire(px4.heartbeat_msg(px4.HOLD, armed=False), 1, 1), None, 0.0)
    msg = radar_msg(sc, 1, 0, 500.0, 700.0, 0.0, 0.0, seed=sc.seed, lockstep=False)
    assert _steps(st.receive(wire(msg, 1, 1), None, 0.0)) == []
