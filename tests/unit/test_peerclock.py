"""A peer's boot clock judged against its history and the host clock (muav_core/peerclock.py)."""

from __future__ import annotations

import math

import pytest

from muav_core import peerclock as pc


def _feed(clock: pc.PeerClock[int], samples: list[tuple[float, float | None]]) -> list[str]:
    return [clock.observe(p, h, i).kind for i, (p, h) in enumerate(samples)]


def test_first_sample_is_held_until_the_next_confirms_it() -> None:
    c = pc.PeerClock[int]()
    assert c.observe(5.0, 100.0, 0).kind == pc.HELD and c.peer_s is None
    v = c.observe(5.1, 100.1, 1)
    assert v.kind == pc.START and v.replay == (0,) and v.use and c.peer_s == 5.1
    assert c.observe(5.2, 100.2, 2).kind == pc.ACCEPT


def test_a_forged_first_sample_cannot_pin_the_clock() -> None:
    c = pc.PeerClock[int]()
    assert c.observe(4.0e6, 100.0, 0).kind == pc.HELD  # 46 days of uptime, forged
    v = c.observe(30.0, 100.1, 1)  # genuine: refuses the forged one
    assert v.kind == pc.HELD and v.rejected == ("time_unconfirmed",)
    v = c.observe(30.1, 100.2, 2)
    assert v.kind == pc.START and v.replay == (1,) and c.peer_s == 30.1


def test_jump_ahead_beyond_host_rate_is_rejected_when_the_clock_goes_on() -> None:
    c = pc.PeerClock[int](pc.ClockLimits(max_speedup=10.0, slack_s=1.0))
    _feed(c, [(10.0, 0.0), (10.1, 0.1)])
    # 0.1 s of host time allows 0.1 * 10 + 1 = 2 s of boot time; 4e6 s is a forgery.
    assert c.observe(4.0e6, 0.2, 9).kind == pc.HELD
    v = c.observe(10.3, 0.3, 3)
    assert v.kind == pc.ACCEPT and v.rejected == (pc.AHEAD,) and c.peer_s == 10.3
    # Within the bound it is accepted: the bound is the host rate, not a guess.
    assert c.observe(12.2, 0.4, 4).kind == pc.ACCEPT
    # After a long silence the bound grows with the host time elapsed.
    assert c.observe(400.0, 40.0, 5).kind == pc.ACCEPT


def test_going_back_is_a_repeat_within_slack_else_held_and_rejected() -> None:
    c = pc.PeerClock[int]()
    _feed(c, [(50.0, 0.0), (50.1, 0.1)])
    assert c.observe(50.1, 0.15, 2).kind == pc.REPEAT  # duplicate
    assert c.observe(49.5, 0.2, 3).kind == pc.REPEAT  # reordered
    assert c.observe(0.3, 0.25, 4).kind == pc.HELD  # a fake reboot: one packet
    v = c.observe(50.3, 0.3, 5)
    assert v.kind == pc.ACCEPT and v.rejected == (pc.BACK,)


def test_a_real_reboot_is_recognised_from_two_samples() -> None:
    c = pc.PeerClock[int]()
    _feed(c, [(50.0, 0.0), (50.1, 0.1)])
    assert c.observe(0.2, 5.0, 2).kind == pc.HELD
    v = c.observe(0.3, 5.1, 3)
    assert v.kind == pc.REBOOT and v.replay == (2,) and c.peer_s == 0.3
    assert c.observe(0.4, 5.2, 4).kind == pc.ACCEPT


def test_two_consistent_samples_ahead_resync() -> None:
    c = pc.PeerClock[int]()
    _feed(c, [(1.0, 0.0), (1.1, 0.1)])
    assert [c.observe(p, h, 0).kind for p, h in ((100.0, 0.2), (100.1, 0.3))] == [
        pc.HELD, pc.RESYNC]  # fmt: skip


def test_invalid_times_and_no_host_clock() -> None:
    c = pc.PeerClock[int]()
    for bad in (math.nan, math.inf, -1.0):
        v = c.observe(bad, 0.0, 0)
        assert v.kind == pc.INVALID and v.rejected == (pc.INVALID,) and not v.use
    # Without a host clock (offline replay) any advance is accepted; going back still holds.
    assert _feed(c, [(1.0, None), (1.1, None), (5000.0, None), (2.0, None)]) == [
        pc.HELD, pc.START, pc.ACCEPT, pc.HELD]  # fmt: skip


def test_fits_vetoes_a_sample_like_a_bad_time() -> None:
    def fits(a: float, b: float, dt_s: float) -> str | None:
        return "position_jump" if abs(b - a) > 10.0 * dt_s + 1.0 else None

    c = pc.PeerClock[float](fits=fits)
    c.observe(0.0, 0.0, 0.0)
    c.observe(0.1, 0.1, 1.0)
    assert c.observe(0.2, 0.2, 5000.0).kind == pc.HELD
    v = c.observe(0.3, 0.3, 3.0)
    assert v.kind == pc.ACCEPT and v.rejected == ("position_jump",)


@pytest.mark.parametrize("kw", [{"max_speedup": 0.0}, {"max_speedup": math.inf},
                                {"slack_s": -1.0}, {"slack_s": math.nan}])  # fmt: skip
def test_limits_are_validated(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        pc.ClockLimits(**kw)
