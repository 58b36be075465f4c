"""One forged packet into the emulated aircraft, the lockstep world or the radar payload.

Each test compares a run with the packet against the same run without it: what
the packet may change must stay within what dropping it gives (identical
measurements, trajectory and mode), and the report's ``rejected`` must say
what was dropped. The ``arduplane`` profile also gets packets from the station's
own system id (an unsigned link cannot tell them from the station's): one with a
value ArduPlane refuses changes nothing but the ack, and any sequence of any
values keeps it flying within its envelope. In-process (the lockstep world on a
``mem:`` bus), bounded for CI: each property at most 60 examples; about 4 s in all.
"""

from __future__ import annotations

import itertools
import math
import os
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from muav_core import config, vehicle
from muav_core.mavlink import links, local_links
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from sim_vehicles import profiles as base_profiles
from sim_vehicles.aircraft import Aircraft
from sim_vehicles.fleet import Fleet, FleetOptions
from sim_vehicles.payload import RadarPayload
from sim_vehicles.profiles import make_aircraft
from tests.fleet_helpers import FleetThread, acks, heard

MAV = tr.mav
H = tr.CMD_GUIDED_CHANGE_HEADING
PAPER = config.paper_scenario()
O = PAPER.base.origin
NT = PAPER.replace(fleet=config.FleetConfig(profile="arduplane"))
HOSTILE = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
_bus = itertools.count()

# ----------------------------------------------------------------------------- payload

N_SAMPLES = 45  # 4.5 s of 10 Hz positions: epochs 0..4
HOST0_S = 1000.0


def _genuine(i: int) -> tuple[float, float, float, float]:
    """Sample i of aircraft 1: (boot t, host t, north, east), flying east at 10 m/s."""
    t = 0.1 * i
    return t, HOST0_S + t, 1500.0, 10.0 * t


def _gpi(t_s: float, n: float, e: float, vn: float = 0.0, ve: float = 10.0,
         sysid: int = 1) -> Any:  # fmt: skip
    return heard(tm.global_position_msg(t_s, n, e, -100.0, vn, ve, 0.0, O), sysid, 1)


def _run_payload(forged: tuple[int, Any, float] | None) -> tuple[list[Any], RadarPayload]:
    """Feed the genuine stream, and ``forged = (after_index, msg, host_s)`` if given."""
    pl = RadarPayload(PAPER, seed=0)
    out: list[Any] = []
    for i in range(N_SAMPLES):
        t, h, n, e = _genuine(i)
        out += [(m, msg.to_dict()) for m, msg in pl.on_position(_gpi(t, n, e), h)]
        if forged is not None and forged[0] == i:
            out += [(m, msg.to_dict()) for m, msg in pl.on_position(forged[1], forged[2])]
    return out, pl


CLEAN, _ = _run_payload(None)


@st.composite
def _forgery(draw: st.DrawFn) -> tuple[str, tuple[int, Any, float]]:
    kind = draw(st.sampled_from(["ahead", "back", "reboot", "far", "fast", "sysid", "repeat"]))
    j = draw(st.integers(16, N_SAMPLES - 2))  # t >= 1.6 s, and a genuine sample follows
    t, h, n, e = _genuine(j)
    h += 0.05  # between two genuine samples
    if kind == "ahead":  # beyond 0.05 s x 20 + 1 s, up to uint32 ms
        msg = _gpi(t + draw(st.floats(2.5, 4.2e6)), n, e)
    elif kind == "back":
        msg = _gpi(draw(st.floats(0.0, t - 1.5)), n, e)
    elif kind == "reboot":  # boot time near zero, position anywhere near
        msg = _gpi(draw(st.floats(0.0, 0.5)), n + draw(st.floats(-20, 20)), e)
    elif kind == "far":  # plausible time, a position it cannot have flown to
        d, a = draw(st.floats(200.0, 5e5)), draw(st.floats(0.0, 2 * math.pi))
        msg = _gpi(t + 0.05, n + d * math.cos(a), e + d * math.sin(a))
    elif kind == "fast":  # plausible time and place, an impossible velocity
        msg = _gpi(t + 0.05, n, e + 0.5, vn=draw(st.floats(100.0, 320.0)))
    elif kind == "sysid":
        msg = _gpi(t + 0.05, n, e, sysid=draw(st.integers(len(PAPER.vehicles) + 1, 250)))
    else:  # an older time within the slack: a duplicate or a reordered datagram
        msg = _gpi(t - draw(st.floats(0.0, 0.9)), n, e)
    return kind, (j, msg, h)


_REASON = {"ahead": "time_ahead", "back": "time_back", "reboot": "time_back",
           "far": "position_jump", "fast": "velocity_implausible",
           "sysid": "unknown_system"}  # fmt: skip


@HOSTILE
@given(f=_forgery())
def test_payload_measurements_unchanged_by_one_forged_position(
    f: tuple[str, tuple[int, Any, float]],
) -> None:
    kind, forged = f
    got, pl = _run_payload(forged)
    assert got == CLEAN  # as if the packet had been dropped
    tk = pl.tracks[1]
    assert tk.reboots == 0 and tk.resyncs == 0 and tk.gaps == 0
    if kind == "repeat":
        assert pl.rejected() == {} and tk.repeats == 1
    else:
        assert pl.rejected() == {_REASON[kind]: 1}
        assert pl.report()["1"]["rejected"] == ({} if kind == "sysid" else {_REASON[kind]: 1})


def test_payload_forged_first_sample_and_a_real_reboot() -> None:
    # A forged first sample (46 days of uptime) neither pins the clock nor emits.
    forged = (-1, _gpi(4.0e6, 1500.0, 0.0), HOST0_S - 0.05)
    pl = RadarPayload(PAPER, seed=0)
    got = [(m, msg.to_dict()) for m, msg in pl.on_position(forged[1], forged[2])]
    for i in range(N_SAMPLES):
        t, h, n, e = _genuine(i)
        got += [(m, msg.to_dict()) for m, msg in pl.on_position(_gpi(t, n, e), h)]
    assert got == CLEAN and pl.rejected() == {"time_unconfirmed": 1}
    # A real reboot (boot time back near zero, then advancing) starts the track over:
    # what follows is what a fresh payload makes of the new boot.
    fresh = RadarPayload(PAPER, seed=0)
    after: list[Any] = []
    ref: list[Any] = []
    for i in range(25):
        t, _h, n, e = _genuine(i)
        h = HOST0_S + 10.0 + t
        after += [m for m, _ in pl.on_position(_gpi(t, n + 300.0, e), h)]
        ref += [m for m, _ in fresh.on_position(_gpi(t, n + 300.0, e), h)]
    assert pl.tracks[1].reboots == 1 and after == ref and [m.t_s for m in ref] == [0.0, 1.0, 2.0]


# ----------------------------------------------------------------------------- aircraft


def _fly(ac: Aircraft, forged: Any | None, at_s: float) -> list[Any]:
    """A fixed script of genuine traffic over 3 epochs; ``forged`` arrives at ``at_s``."""
    trace: list[Any] = []
    gcs = [(0.2, tr.gcs_heartbeat_msg()), (0.6, tr.heading_command_long(ac.sysid, 1.0, 10.0)),
           (1.4, tr.heading_command_long(ac.sysid, -2.0, 10.0))]  # fmt: skip
    events = sorted([*gcs, *([(at_s, forged)] if forged is not None else [])],
                    key=lambda x: x[0])  # fmt: skip
    k = 0

    def epoch() -> None:
        nonlocal k
        k += 1
        ac.begin_epoch(k)
        trace.append((ac.state, ac.state_at(k * ac.dt_s + 0.5), ac.mode, ac.armed, ac.segments,
                      {i: s.interval_s for i, s in ac.streams.items()}))  # fmt: skip

    for t_s, m in events:
        while (k + 1) * ac.dt_s <= t_s:
            epoch()
        replies = ac.handle(m if m is forged else heard(m), t_s)
        if m is forged:
            assert replies == []  # ignored without an answer
    while k < 4:
        epoch()
    params = getattr(ac, "params", None)
    return [*trace, dict(params) if params else None, getattr(ac, "mission", None)]


_steer = st.sampled_from(["heading", "mode", "set_mode", "disarm", "step", "stream_off",
                          "param", "mission"])  # fmt: skip


def _steering(kind: str, tgt: int, x: float) -> Any:
    if kind == "heading":
        return tr.heading_command_long(tgt, x, 10.0)
    if kind == "mode":
        return tr.do_set_mode_command(tgt, tr.PlaneMode.RTL)
    if kind == "set_mode":
        return tr.set_mode_msg(tgt, tr.PlaneMode.CIRCLE)
    if kind == "disarm":
        return tr.command_long(tgt, tr.CMD_ARM_DISARM, (0.0, 21196.0))
    if kind == "step":
        return tr.step_msg(tgt, 0)
    if kind == "stream_off":
        return tr.set_message_interval_command(tgt, 33, None)
    if kind == "param":
        return tr.param_set_msg(tgt, "TKOFF_ALT", 500.0)
    return tr.mission_count_msg(tgt, 0)


@HOSTILE
@given(kind=_steer, src=st.integers(1, 254), at_s=st.floats(0.0, 2.5), x=st.floats(-3.0, 3.0),
       profile=st.sampled_from(["guided", "arduplane"]), broadcast=st.booleans())
def test_aircraft_unchanged_by_steering_from_another_system(
    kind: str, src: int, at_s: float, x: float, profile: str, broadcast: bool,
) -> None:
    sc = PAPER if profile == "guided" else NT
    if src == 2:
        src = 7  # the aircraft's own system id may steer (its components)
    forged = heard(_steering(kind, 0 if broadcast and kind == "step" else 2, x), src, 1)
    clean = _fly(make_aircraft(2, sc.vehicles[1], sc, lockstep=False), None, at_s)
    ac = make_aircraft(2, sc.vehicles[1], sc, lockstep=False)
    assert _fly(ac, forged, at_s) == clean
    if kind in ("param", "mission") and profile == "guided":
        assert ac.rejected == {} and ac.counters["ignored_type"] == 1  # not read at all
    else:
        assert ac.rejected == {"not_gcs": 1}


# ------------------------------------------------------- arduplane: the station's sysid, unsigned

AP = PAPER.replace(fleet=config.FleetConfig(profile="arduplane"))
_SPEED_CMDS = (int(MAV.MAV_CMD_GUIDED_CHANGE_SPEED), int(MAV.MAV_CMD_DO_CHANGE_SPEED))


def _airborne_arduplane() -> tuple[Aircraft, int]:
    """An arduplane-profile aircraft armed, taken off to 100 m and in GUIDED; its epoch."""
    ac = make_aircraft(1, AP.vehicles[0], AP, lockstep=False)
    ac.handle(heard(tr.gcs_heartbeat_msg()), 0.0)
    k = 0
    while k < 24:
        k += 1
        ac.begin_epoch(k)
    ac.handle(heard(tr.arm_command(1, True)), k)
    ac.handle(heard(tr.set_mode_msg(1, tr.PlaneMode.TAKEOFF)), k)
    while ac.height_at(k) < ac.params["TKOFF_ALT"]:
        k += 1
        ac.begin_epoch(k)
    ac.handle(heard(tr.set_mode_msg(1, tr.PlaneMode.GUIDED)), k)
    assert ac.airborne and ac.mode == tr.PlaneMode.GUIDED
    return ac, k


def _fly_ap(forged: Any | None, at_s: float) -> tuple[list[Any], list[Any]]:
    """Four epochs of genuine station traffic; ``forged`` (from the station's sysid) at
    ``at_s`` after the first. Returns the trace and the forged frame's replies."""
    ac, k0 = _airborne_arduplane()
    script = [(0.3, tr.heading_command_long(1, 1.0, 10.0)), (1.6, tr.gcs_heartbeat_msg()),
              (2.2, tr.heading_command_int(1, -2.0, 10.0))]  # fmt: skip
    if forged is not None:
        script.append((at_s, forged))
    script.sort(key=lambda x: x[0])
    trace: list[Any] = []
    replies: list[Any] = []
    k = k0
    for dt, m in script:
        while k + 1 <= k0 + dt:
            k += 1
            ac.begin_epoch(k)
            trace.append((ac.state, ac.alt_m, ac.mode, ac.segments, ac.message(74, k).to_dict()))
        got = ac.handle(heard(m), k0 + dt)
        if m is forged:
            replies = got
    while k < k0 + 4:
        k += 1
        ac.begin_epoch(k)
        trace.append((ac.state, ac.alt_m, ac.mode, ac.segments, ac.message(74, k).to_dict()))
    return [*trace, dict(ac.params), ac.guided_heading_rad], replies


AP_CLEAN, _ = _fly_ap(None, 0.0)
# Exactly representable bounds just outside the ranges: the wire carries float32.
_off_heading = st.one_of(st.floats(max_value=-(2.0**-20), width=32),
                         st.floats(min_value=360.0, width=32), st.just(math.nan))  # fmt: skip
_off_speed = st.one_of(st.floats(max_value=9.9375, width=32),  # AIRSPEED_MIN..MAX: 10..30
                       st.floats(min_value=30.0625, width=32), st.just(math.nan))  # fmt: skip
_any = st.floats(allow_nan=True, allow_infinity=True, width=32)
_CEILING_M = base_profiles.CEILING_AMSL_M - AP.base.origin[2]  # above home


@st.composite
def _out_of_range(draw: st.DrawFn) -> tuple[Any, int, int]:
    """(a command from the station with a value ArduPlane refuses, its command id, the ack)."""
    kind = draw(st.sampled_from(["heading", "heading_int", "altitude", "speed", "do_speed",
                                 "mode", "set_mode"]))  # fmt: skip
    if kind in ("heading", "heading_int"):
        p2, p3 = draw(_off_heading), draw(_any)
        msg: Any = tr.command_long(1, H, (1.0, p2, p3))
        if kind == "heading_int":
            msg = tr.heading_command_int(1, 0.0, 10.0)
            msg.param2, msg.param3 = p2, p3
        return msg, H, tr.RESULT_DENIED
    if kind == "altitude":  # below home, above the ceiling, or not a number
        z = draw(st.one_of(st.floats(max_value=-(2.0**-10), width=32),
                           st.floats(min_value=_CEILING_M + 0.5, width=32),
                           st.sampled_from([0.0, math.nan, math.inf])))  # fmt: skip
        msg = tr.change_altitude_command_int(1, 100.0, draw(_any))
        msg.z = z
        return msg, tr.CMD_GUIDED_CHANGE_ALTITUDE, tr.RESULT_DENIED
    if kind == "speed":
        return (tr.command_long(1, _SPEED_CMDS[0], (0.0, draw(_off_speed), draw(_any))),
                _SPEED_CMDS[0], tr.RESULT_DENIED)  # fmt: skip
    if kind == "do_speed":  # an airspeed out of range and no throttle: FAILED (ArduPlane)
        p2 = draw(_off_speed.filter(lambda v: v != -2.0))
        p3 = draw(st.one_of(st.floats(max_value=0.0, width=32), st.just(math.nan)))
        return tr.command_long(1, _SPEED_CMDS[1], (0.0, p2, p3)), _SPEED_CMDS[1], tr.RESULT_FAILED
    modes = {int(m) for m in tr.PlaneMode}
    mode = draw(st.integers(0, 2**32 - 1).filter(lambda m: m not in modes))
    if kind == "mode":
        return tr.do_set_mode_command(1, mode), tr.CMD_DO_SET_MODE, tr.RESULT_FAILED
    return tr.set_mode_msg(1, mode), 11, tr.RESULT_FAILED


@HOSTILE
@given(f=_out_of_range(), at_s=st.floats(0.0, 3.5))
def test_arduplane_refuses_out_of_range_station_commands_and_flies_on_unchanged(
    f: tuple[Any, int, int], at_s: float,
) -> None:
    """Unsigned, anyone can send as the station: values ArduPlane refuses change nothing."""
    msg, command, result = f
    trace, replies = _fly_ap(msg, at_s)
    assert acks(replies) == [(command, result)]
    assert trace == AP_CLEAN


_ANY_CMDS = (H, tr.CMD_GUIDED_CHANGE_ALTITUDE, *_SPEED_CMDS, tr.CMD_DO_SET_MODE,
             tr.CMD_ARM_DISARM, tr.CMD_SET_MESSAGE_INTERVAL, tr.CMD_REQUEST_MESSAGE)  # fmt: skip


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cmds=st.lists(st.tuples(st.sampled_from(_ANY_CMDS), st.lists(_any, min_size=7,
                                                                    max_size=7)),
                     min_size=1, max_size=12),
       params=st.lists(st.tuples(st.sampled_from(sorted(base_profiles.PARAM_TYPES)), _any),
                       max_size=4))  # fmt: skip
def test_arduplane_flies_within_its_envelope_whatever_the_station_sends(
    cmds: list[tuple[int, list[float]]], params: list[tuple[str, float]],
) -> None:
    """Any values at all: no exception, and it stays where its atmosphere and telemetry go."""
    ac, k = _airborne_arduplane()
    t = float(k)
    for name, value in params:
        ac.handle(heard(tr.param_set_msg(1, name, value)), t)
    for command, p in cmds:
        ac.handle(heard(tr.command_long(1, command, tuple(p))), t)
        t += 0.25
    for _ in range(30):  # long enough to climb or speed to any edge it was allowed to
        k += 1
        ac.begin_epoch(k)
        for mid in (0, 1, 2, 30, 33, 74):
            ac.message(mid, k + 0.5)
        h = ac.height_at(k)
        assert 0.0 <= h <= _CEILING_M
        top = base_profiles.AIRFRAME_EAS_MPS[1] / vehicle.isa_density_ratio(
            base_profiles.CEILING_AMSL_M)  # fmt: skip
        assert math.isfinite(ac.state.north_m) and 0.0 <= ac.state.airspeed_mps <= top


@HOSTILE
@given(ahead_usec=st.integers(1, 2**64 - 1 - 3_000_000), k=st.integers(0, 2),
       src=st.sampled_from([255, 2]))
def test_future_step_releases_nothing_and_commands_still_fly_from_t_k(
    ahead_usec: int, k: int, src: int,
) -> None:
    def run(forge: bool) -> tuple[Any, ...]:
        ac = Aircraft(2, PAPER.vehicles[1], PAPER, lockstep=True)
        for kk in range(1, k + 1):
            ac.begin_epoch(kk)
        t_k = k * PAPER.dt_s
        now_usec = tr.t_to_usec(t_k)
        if forge:
            assert ac.handle(heard(tr.step_msg(2, now_usec + ahead_usec), src, 1), t_k) == []
            assert not ac.released_for(now_usec) and not ac.gcs_seen
        ac.handle(heard(tr.heading_command_long(2, 1.0, 10.0)), t_k + 0.01)  # before the step
        ac.handle(heard(tr.step_msg(2, now_usec)), t_k + 0.02)
        assert ac.released_for(now_usec) and not ac.released_for(now_usec + 1)
        ac.begin_epoch(k + 1)
        return ac.state, ac.segments, ac.released_usec, dict(ac.counters), dict(ac.rejected)

    st_c, seg_c, rel_c, cnt_c, rej_c = run(False)
    st_f, seg_f, rel_f, cnt_f, rej_f = run(True)
    assert (st_f, seg_f, rel_f, cnt_f) == (st_c, seg_c, rel_c, cnt_c)
    assert rej_c == {} and rej_f == {"step_ahead": 1}


def test_lockstep_world_waits_for_every_step_after_a_forged_future_step() -> None:
    """Without the rule one MUAV_STEP(2^63) released the whole run: no step ever waited."""
    url = f"mem:hostile-{os.getpid()}-{next(_bus)}"
    gcs = links.open_link(url, 255, 190)
    steps = 3
    fleet = Fleet(PAPER, url, FleetOptions(clock="lockstep", duration_s=steps * PAPER.dt_s,
                                           lockstep_timeout_s=0.15, start_timeout_s=5.0))
    try:
        gcs.send(tr.gcs_heartbeat_msg())
        gcs.send(tr.step_msg(0, 2**63))  # from the ground station's sysid, far ahead
        stranger = links.open_link(url, 9, 1)
        stranger.send(tr.heading_command_long(1, 2.0, 10.0))  # not the ground station
        stranger.close()
        with FleetThread(fleet) as ft:
            ft.join(10.0)
        rep = fleet.report
        assert rep.steps == steps
        assert rep.lockstep_timeouts == steps * len(PAPER.vehicles)  # every step waited
        assert rep.aircraft[1]["rejected"] == {"not_gcs": 1, "step_ahead": 1}
        assert rep.aircraft[2]["rejected"] == {"step_ahead": 1}
    finally:
        gcs.close()


def test_payload_loop_is_not_stopped_by_a_forged_far_future_time() -> None:
    """``--duration`` ends on a boot clock the payload accepted, never on a forged one."""
    import threading
    import time

    from sim_vehicles import payload

    veh, out = (f"mem:hostile-{w}-{os.getpid()}-{next(_bus)}" for w in ("veh", "out"))
    gcs = links.open_link(out, 255, 190)
    rejected: dict[str, int] = {}
    result: dict[str, Any] = {}
    th = threading.Thread(target=lambda: result.update(payload.run(
        PAPER, [veh], out, 0, max_wall_s=1.5, duration_s=2.0, rejected=rejected)))  # fmt: skip
    th.start()
    deadline = time.monotonic() + 5.0
    while not local_links._MemBus.buses.get(veh[4:]) and time.monotonic() < deadline:
        time.sleep(0.01)  # the payload's end of the bus is open: nothing sent is lost
    autopilot = links.open_link(veh, 1, 1)
    try:
        t0 = time.monotonic()
        for i in range(24):  # 2.3 s of boot time, paced at 0.01 s per 0.1 s (10x)
            t, _h, n, e = _genuine(i)
            autopilot.send(tm.global_position_msg(t, n, e, -100.0, 0.0, 10.0, 0.0, O))
            if i == 5:
                autopilot.send(tm.global_position_msg(4.0e6, n, e, -100.0, 0.0, 10.0, 0.0, O))
            time.sleep(0.01)
        th.join(5.0)
        assert not th.is_alive()
        elapsed = time.monotonic() - t0
    finally:
        autopilot.close()
        gcs.close()
    assert result["1"]["emitted"] == 3  # epochs 0, 1, 2: ended by the genuine 2.0 s
    assert rejected == {"time_ahead": 1} and result["1"]["rejected"] == {"time_ahead": 1}
    assert elapsed < 1.4  # the duration ended it, not the wall limit
