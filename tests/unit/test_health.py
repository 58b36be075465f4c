"""Realtime ticks judged on each aircraft's own clock; drift and stale radar measured."""

from __future__ import annotations

import math

from ground_station.health import RunHealth
from ground_station.ticks import EpochView, RealtimeTicks


def _view(team_s: float, missing_s: float) -> EpochView:
    return EpochView(t_s=10.0, reported=frozenset({1}), expected=frozenset({1, 2}),
                     vehicle_s=team_s, opened_host_s=0.0,
                     missing_clock=lambda: missing_s)  # fmt: skip


def test_a_lagging_aircraft_is_waited_for_on_its_own_clock() -> None:
    ticks = RealtimeTicks(grace_s=0.5, wait_host_s=1.0, max_lag_s=2.0)
    # The team's clock (aircraft 1) is past t_k + grace, aircraft 2's is 0.3 s behind it:
    # its measurement of t_k may still be on its way.
    assert not ticks.ready(_view(10.6, 10.3), host_s=0.05)
    assert ticks.ready(_view(10.8, 10.5), host_s=0.06)  # its own clock passed t_k + grace
    assert ticks.ready(_view(12.5, 9.0), host_s=0.07)  # too far behind: plan without it
    assert ticks.ready(_view(10.6, 10.3), host_s=1.0)  # host timeout, the last resort
    done = EpochView(t_s=10.0, reported=frozenset({1, 2}), expected=frozenset({1, 2}),
                     vehicle_s=10.0, opened_host_s=0.0)  # fmt: skip
    assert ticks.ready(done, host_s=0.0)


def test_drift_between_aircraft_clocks_is_measured_and_warned_once() -> None:
    h = RunHealth(drift_warn_s=0.5, period_s=0.5)
    # Two aircraft at 10x; aircraft 2 runs 0.8 s behind aircraft 1, and 3 s behind while
    # neither is planned on yet (a bring-up: no epoch waits for them, nothing is judged).
    for i in range(90):
        host = i * 0.05
        behind = 3.0 if i < 30 else 0.8
        h.observe(1, 10 * host, host)
        h.observe(2, 10 * host - behind, host)
        if i >= 30:
            for sysid, clock_s in ((1, 10 * host), (2, 10 * host - behind)):
                h.radar(sysid, clock_s)
                h.flying(sysid, clock_s)
        if h.due(host):
            h.sample(host, stale=0, radar=0)
    assert math.isclose(h.max_drift_s, 0.8, abs_tol=0.05)
    assert math.isclose(h.rate(1), 10.0, rel_tol=1e-6)
    warned = h.new_warnings()
    assert len(warned) == 1 and "0.80 s apart" in warned[0]
    assert h.new_warnings() == []
    s = h.summary()
    assert s["speedup_achieved"]["1"] == 10.0  # (aircraft 2 closed a 2.2 s gap meanwhile)


def test_stale_fraction_over_the_window_warns_and_clears() -> None:
    h = RunHealth(stale_warn_fraction=0.05, window_s=5.0, period_s=0.5)
    stale = radar = 0
    lines = []
    for i in range(40):
        host = i * 0.5
        radar += 20
        stale += 4 if 5 <= i < 12 else 0  # 20% stale for a while, then none
        h.sample(host, stale, radar)
        lines += h.new_warnings()
    assert len(lines) == 2
    assert "arrived after their epoch was planned" in lines[0]
    assert lines[1] == "stale radar cleared"


def test_an_aircraft_flying_without_radar_is_reported_once_and_when_it_resumes() -> None:
    h = RunHealth(radar_silence_warn_s=10.0)
    for t in range(0, 30):
        h.flying(1, float(t))  # no radar at all: its payload is not running
    h.radar(1, 30.0)
    h.flying(1, 31.0)
    lines = h.new_warnings()
    assert len(lines) == 2
    assert lines[0].startswith("aircraft 1 is flying but sent no radar for 11 s")
    assert lines[1] == "radar from aircraft 1 again"


def test_rejected_frames_are_said_as_they_happen_once_per_interval() -> None:
    from muav_core.mavlink.framing import LinkStats

    h = RunHealth()
    s = LinkStats()
    stats = {"udpin:127.0.0.1:14550": s}
    h.sample_links(0.0, stats)
    assert h.new_warnings() == []
    s.bad_signature = 12
    s.rx_bytes = 12 * 60
    h.sample_links(1.0, stats)
    assert h.new_warnings() == [
        "12 frames from the aircraft rejected: bad signature (check --signing-key: both ends "
        "need the same key); nothing accepted yet"
    ]
    s.bad_signature = 20
    h.sample_links(2.0, stats)  # still growing, but said a second ago
    assert h.new_warnings() == []
    h.sample_links(11.5, stats)  # repeat_s later: said again with the new total
    assert [w.split(" rejected")[0] for w in h.new_warnings()] == ["20 frames from the aircraft"]
    assert h.links.failure() == (
        "20 frames rejected: bad signature (check --signing-key: both ends need the same key); "
        "nothing accepted from the aircraft"
    )
    assert h.links.summary()["rejected"] == {"bad_signature": 20}
    s.rx_packets = 5  # a good frame at last: the link is not failed
    h.sample_links(12.0, stats)
    assert h.links.failure() is None


def test_a_silent_link_is_said_once_with_what_to_check() -> None:
    from muav_core.mavlink.framing import LinkStats
    from muav_core.mavlink.linkwatch import LinkWatch

    s = LinkStats(tx_dropped=40)
    w = LinkWatch("the ground station", quiet_warn_s=5.0, where="udp:127.0.0.1:14550")
    assert w.sample(0.0, {"aircraft 1": s}) == []
    assert w.sample(4.0, {"aircraft 1": s}) == []
    (line,) = w.sample(5.0, {"aircraft 1": s})
    assert line.startswith("nothing received from the ground station in 5 s on "
                           "udp:127.0.0.1:14550; all 40 sends dropped: nobody to send to")
    assert w.sample(9.0, {"aircraft 1": s}) == []  # once
    assert w.failure() is not None and "nothing received" in str(w.failure())
    unsigned = LinkStats(unsigned=3, rx_bytes=90)
    w2 = LinkWatch("the aircraft")
    w2.sample(0.0, {"a": unsigned, "b": LinkStats(rx_packets=9)})
    assert w2.failure() == ("3 frames rejected: unsigned on a signed link (does the sender "
                            "have --signing-key?); nothing accepted from the aircraft on a")


def test_a_few_unknown_message_ids_are_counted_but_not_said() -> None:
    """An autopilot newer than the dialect sends a few unknown ids: counted, no warning; a
    link where most frames are unknown (another dialect) is warned about."""
    from muav_core.mavlink.framing import LinkStats
    from muav_core.mavlink.linkwatch import LinkWatch

    watch = LinkWatch("the aircraft")
    few = LinkStats()
    few.rx_packets, few.rx_bytes, few.unknown_id = 1000, 40_000, 6
    assert watch.sample(0.0, {"udpout:127.0.0.1:18570": few}) == []
    assert watch.totals()["unknown_id"] == 6
    most = LinkStats()
    most.rx_packets, most.rx_bytes, most.unknown_id = 10, 400, 90
    (line,) = LinkWatch("the aircraft").sample(0.0, {"udpin:127.0.0.1:14550": most})
    assert "90 frames from the aircraft rejected: unknown message id" in line
