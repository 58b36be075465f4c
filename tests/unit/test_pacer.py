"""The mixed team's clock pacer: ArduPlane's speed-up steered onto PX4's clock."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muav.pacer import Pacer, PacerConfig
from muav_core import orders as o
from muav_core.mavlink import events as rx
from muav_core.mavlink import outbound
from muav_core.mavlink import translate as tr


def fly(
    pacer: Pacer,
    ref_rate: float | Callable[[float], float],
    start_gap_s: float,
    host_end_s: float,
    lag_s: float = 0.0,
    ref_jitter_s: float = 0.0,
) -> list[tuple[float, float]]:
    """Run a PX4-like reference and an ArduPlane that runs at the speed-up last set.

    ``lag_s`` delays every setting (the link and SITL taking it); returns the
    (host s, gap s) series, the gap being the reference time minus the follower's.
    """
    dt = 0.05
    t_ref, t_ap, speed = start_gap_s, 0.0, pacer.config.speedup
    pending: list[tuple[float, float]] = []
    gaps = []
    n = int(host_end_s / dt)
    for k in range(n):
        h = k * dt
        t_ref += (ref_rate(h) if callable(ref_rate) else ref_rate) * dt
        while pending and pending[0][0] <= h:
            speed = pending.pop(0)[1]
        t_ap += speed * dt
        jitter = ref_jitter_s * math.sin(7.3 * k)  # arrival noise, deterministic
        if k % 2 == 0:
            pacer.reference(2, t_ref + jitter, h)
        if k % 5 == 0:
            pacer.follower(1, t_ap, h)
        for sysid, s in pacer.due(h):
            assert sysid == 1
            pending.append((h + lag_s, s))
        gaps.append((h, t_ref - t_ap))
    return gaps


def test_the_arduplane_catches_up_with_px4_and_then_runs_on_its_clock() -> None:
    pacer = Pacer(PacerConfig(speedup=2.0))
    # PX4 booted 6 s of its time earlier and reaches 1.9 of the 2 asked.
    gaps = fly(pacer, ref_rate=1.9, start_gap_s=6.0, host_end_s=300.0, lag_s=0.1)
    assert gaps[0][1] == pytest.approx(6.0, abs=0.2)
    after = [abs(g) for h, g in gaps if h >= 40.0]
    assert max(after) < 0.1
    rep = pacer.report()
    assert rep["locked"] is True
    f = rep["followers"]["1"]
    assert f["speedup_max"] == pytest.approx(2.9, abs=0.01)  # clamped: r + 0.5 S
    assert f["speedup_min"] < 1.95
    assert rep["reference_rates"]["2"] == pytest.approx(1.9, rel=1e-3)


def test_a_load_spike_on_px4_keeps_the_clocks_within_the_station_grace() -> None:
    # PX4 falls from 1.9 to 1.5 of real time at once (another job takes the CPU), and back.
    pacer = Pacer(PacerConfig(speedup=2.0))
    gaps = fly(pacer, lambda h: 1.5 if 100.0 <= h < 160.0 else 1.9, 0.0, 220.0, lag_s=0.1)
    assert max(abs(g) for h, g in gaps if h >= 30.0) < 0.5  # the station's 0.5 s grace


def test_nothing_is_sent_before_the_px4_rate_is_known() -> None:
    pacer = Pacer(PacerConfig(speedup=2.0))
    pacer.follower(1, 10.0, 0.0)
    assert pacer.due(0.0) == []
    pacer.reference(2, 12.0, 0.0)
    pacer.reference(2, 13.9, 1.0)  # one host second: shorter than min_span_s
    assert pacer.due(1.0) == []
    pacer.reference(2, 17.7, 3.0)
    (sysid, s), = pacer.due(3.0)
    # PX4 at 1.9; the ArduPlane, heard once, assumed at the asked 2: 16 s, 1.7 s behind.
    assert sysid == 1 and s == pytest.approx(1.9 + 0.5 * 1.7)


def test_the_slowest_px4_is_the_reference() -> None:
    pacer = Pacer(PacerConfig(speedup=2.0))
    for h in range(0, 11):
        pacer.reference(2, 1.9 * h, float(h))
        pacer.reference(3, 1.8 * h, float(h))
        pacer.follower(1, 1.8 * h, float(h))
    (_, s), = pacer.due(10.0)
    assert s == pytest.approx(1.8, abs=1e-9)  # already on the slower clock: its rate


def test_a_restarted_simulator_starts_its_rate_over() -> None:
    pacer = Pacer(PacerConfig(speedup=2.0))
    for h in range(0, 5):
        pacer.reference(2, 100.0 + 2.0 * h, float(h))
    pacer.reference(2, 0.5, 5.0)  # the clock went back: a new boot
    pacer.follower(1, 0.0, 5.0)
    assert pacer.due(5.0) == []


def test_settings_are_resent_and_bounded() -> None:
    pacer = Pacer(PacerConfig(speedup=2.0))
    sent = []
    for k in range(0, 200):
        h = 0.1 * k
        pacer.reference(2, 1.9 * h, h)
        pacer.follower(1, 1.9 * h - 100.0, h)  # far behind: clamped high
        sent += [(h, s) for _, s in pacer.due(h)]
    assert all(s == pytest.approx(2.9) for _, s in sent)
    gaps = [b[0] - a[0] for a, b in zip(sent, sent[1:], strict=False)]
    assert gaps and max(gaps) <= 2.0 + 1e-9


@settings(max_examples=40, deadline=None)
@given(ref_rate=st.floats(0.8, 2.0), start_gap_s=st.floats(-5.0, 15.0),
       lag_s=st.floats(0.0, 0.3), jitter_s=st.floats(0.0, 0.05))  # fmt: skip
def test_the_gap_always_closes(ref_rate: float, start_gap_s: float, lag_s: float,
                               jitter_s: float) -> None:
    pacer = Pacer(PacerConfig(speedup=2.0))
    gaps = fly(pacer, ref_rate, start_gap_s, 120.0, lag_s=lag_s, ref_jitter_s=jitter_s)
    assert max(abs(g) for h, g in gaps if h >= 90.0) < 0.25


def test_the_clock_messages_on_the_wire() -> None:
    msg = tr.mav.MAVLink_hil_actuator_controls_message(
        123_456_000, [0.0] * 16, 0, 0)
    ev = rx.event_from_msg(msg)
    assert isinstance(ev, rx.SimClockEvent) and ev.time_s == pytest.approx(123.456)
    rate = outbound.encode(1, o.MessageRate(o.Telemetry.CLOCK, 0.25))
    assert rate.get_type() == "COMMAND_LONG"
    assert (rate.command, rate.param1, rate.param2) == (511, 2.0, 250000.0)
    ps = outbound.encode(1, o.ParamSet("SIM_SPEEDUP", 1.93))
    assert ps.get_type() == "PARAM_SET" and ps.param_id == "SIM_SPEEDUP"
    assert ps.param_value == pytest.approx(1.93)
