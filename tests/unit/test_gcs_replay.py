"""Replay without sockets: a tlog from an in-memory closed loop, compared and re-sent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gcs_helpers import Wire, radar_msg

from ground_station.loop import GroundStation, Outbound, RunOptions
from ground_station.replay import SetPoint, _compare, check, resend
from ground_station.ticks import LockstepTicks, RealtimeTicks
from muav_core import simulate, vehicle, world
from muav_core.config import Scenario
from muav_core.mavlink import translate as tr
from muav_core.mavlink.framing import TlogWriter
from muav_core.mavlink.outbound import encode, log_only_frame
from muav_core.orders import HeadingSetpoint, TickMark
from muav_core.sources import load_scenario


def _logged_run(paper: Scenario, path: Path, steps: int) -> GroundStation:
    """A lockstep run fed through real MAVLink bytes, logged like the runner logs it."""
    wire = Wire()
    packer = tr.mav.MAVLink(None, srcSystem=255, srcComponent=190)
    truth = world.make_truth(paper, 0)
    states = simulate.initial_states(paper)
    cmd = {i + 1: c for i, c in enumerate(simulate.initial_commands(paper).values())}
    st = GroundStation(paper, RunOptions(), ticks=LockstepTicks())
    with TlogWriter(path) as log:
        for k in range(steps):
            for i, s in enumerate(states):
                vn, ve = vehicle.ground_velocity(s, 0.0, 0.0)
                m = wire.from_(i + 1, radar_msg(paper, i + 1, k, s.north_m, s.east_m, vn, ve,
                                                truth=truth))
                log.write(k * 1_000_000, bytes(m.get_msgbuf()), sent=False)
                for o in st.receive(m, None, float(k)):
                    msg = encode(o.sysid, o.order)
                    log.write(k * 1_000_000, bytes(msg.pack(packer)), sent=True)
                    if isinstance(o.order, HeadingSetpoint):
                        cmd[o.sysid] = tr.decode_heading_rad(msg.param2)  # what it flies
            for i, v in enumerate(paper.vehicles):
                states[i] = vehicle.advance(states[i], cmd[i + 1], v.alpha_psi, paper.dt_s)
    return st


def test_replay_recomputes_every_logged_set_point(paper: Scenario, tmp_path: Path) -> None:
    st = _logged_run(paper, tmp_path / "run.tlog", steps=15)
    res = check(tmp_path / "run.tlog", paper, RunOptions())
    assert res.ok, res.mismatch
    assert len(res.logged) == len(res.recomputed) == 30
    assert [p.k for p in res.recomputed] == [k for k in range(15) for _ in (1, 2)]
    for a, b in zip(res.station.records, st.records, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.cmd_heading_rad, b.cmd_heading_rad)


def test_replay_with_another_planner_mismatches_at_step_0(paper: Scenario, tmp_path: Path) -> None:
    _logged_run(paper, tmp_path / "run.tlog", steps=3)
    res = check(tmp_path / "run.tlog", paper, RunOptions(planner="straight"))
    assert not res.ok and res.mismatch is not None
    assert res.mismatch.startswith("first mismatch at step 0")


def test_compare_reports_missing_and_empty() -> None:
    a = [SetPoint(-1, 1, (10.0,)), SetPoint(-1, 2, (20.0,))]
    assert _compare(a, [SetPoint(0, 1, (10.0,)), SetPoint(0, 2, (20.0,))]) is None
    assert "did not decide" in str(_compare(a, [SetPoint(0, 1, (10.0,))]))
    assert "no heading set-points" in str(_compare([], []))
    assert "step 4" in str(_compare(a, [SetPoint(4, 1, (11.0,)), SetPoint(4, 2, (20.0,))]))


def test_resend_keeps_the_logged_timing_scaled(paper: Scenario, tmp_path: Path) -> None:
    _logged_run(paper, tmp_path / "run.tlog", steps=5)

    class Sink:
        def __init__(self) -> None:
            self.sent: list[tuple[float, bytes]] = []

        def send_bytes(self, data: bytes, target_system: int = 0) -> None:
            self.sent.append((clock[0], data))

    clock = [0.0]

    def sleep(s: float) -> None:
        clock[0] += s

    sink = Sink()
    n = resend(tmp_path / "run.tlog", sink, speed=2.0, sleep=sleep,  # type: ignore[arg-type]
               monotonic=lambda: clock[0])
    assert n == 10  # the aircraft's radar messages only, never our own commands
    assert all(data[5] in (1, 2) for _, data in sink.sent)
    # 4 s of vehicle time at 2x: the last packet goes out 2 s after the first.
    assert sink.sent[-1][0] - sink.sent[0][0] == pytest.approx(2.0)
    with pytest.raises(ValueError):
        resend(tmp_path / "run.tlog", sink, speed=0.0)  # type: ignore[arg-type]


FIRST_K = 3


def _realtime_run_with_a_late_radar(scenario: Scenario, path: Path, steps: int,
                                    marks: bool = True) -> GroundStation:
    """A realtime run, logged like the runner logs it, where aircraft 2's first radar comes
    after the host timeout has planned its epoch on aircraft 1's alone (no track yet: the tick
    sends nothing). ``marks=False`` leaves the tick marks out of the log."""
    wire = Wire()
    packer = tr.mav.MAVLink(None, srcSystem=255, srcComponent=190)
    truth = world.make_truth(scenario, 0)
    states = simulate.initial_states(scenario)
    cmd = {i + 1: c for i, c in enumerate(simulate.initial_commands(scenario).values())}
    st = GroundStation(scenario, RunOptions(), ticks=RealtimeTicks())

    def log_out(out: list[Outbound], t_us: int) -> None:
        for o in out:
            if isinstance(o.order, TickMark):
                if marks:
                    log.write(t_us, log_only_frame(o.order, 255, 190), sent=True)
                continue
            msg = encode(o.sysid, o.order)
            log.write(t_us, bytes(msg.pack(packer)), sent=True)
            if isinstance(o.order, HeadingSetpoint):
                cmd[o.sysid] = tr.decode_heading_rad(msg.param2)

    def radar(i: int, k: int) -> object:
        s = states[i]
        vn, ve = vehicle.ground_velocity(s, 0.0, 0.0)
        return wire.from_(i + 1, radar_msg(scenario, i + 1, k, s.north_m, s.east_m, vn, ve,
                                           lockstep=False, truth=truth))

    with TlogWriter(path) as log:

        def feed(m: object, host_s: float) -> None:
            t_us = int(host_s * 1e6)
            log.write(t_us, bytes(m.get_msgbuf()), sent=False)  # type: ignore[attr-defined]
            log_out(st.receive(m, None, host_s), t_us)

        for k in range(steps):
            feed(radar(0, k), float(k))
            if k < FIRST_K:  # aircraft 2 not heard yet: the epoch waits 1 s, then goes alone
                log_out(st.poll(k + 1.05), int((k + 1.05) * 1e6))
            if k >= FIRST_K - 1:
                # Aircraft 2's radar: from epoch FIRST_K - 1 on, 1.1 s after aircraft 1's,
                # so that its first comes after its epoch was planned (alone, sending nothing).
                feed(radar(1, k), k + 1.1)
            for i, v in enumerate(scenario.vehicles):
                states[i] = vehicle.advance(states[i], cmd[i + 1], v.alpha_psi, scenario.dt_s)
    return st


def test_a_realtime_replay_ticks_where_the_run_did_even_when_it_sent_nothing(
    tmp_path: Path,
) -> None:
    scenario = load_scenario("scenarios/no-prior.toml")
    st = _realtime_run_with_a_late_radar(scenario, tmp_path / "run.tlog", steps=8)
    assert st.counters.stale == 1  # the late radar came after its epoch was planned
    res = check(tmp_path / "run.tlog", scenario, RunOptions())
    assert res.ok, res.mismatch
    assert res.station.counters.stale == 1 and len(res.logged) == len(res.recomputed) == 10
    # Without the marks the replay holds epoch 0 open for the late radar, and initiates from it.
    _realtime_run_with_a_late_radar(scenario, tmp_path / "bare.tlog", steps=8, marks=False)
    bare = check(tmp_path / "bare.tlog", scenario, RunOptions())
    assert not bare.ok and bare.station.counters.stale == 0
