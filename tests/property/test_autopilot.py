"""The emulated aircraft's heading: eq. 3 (exponential convergence, the short way round) and
the bank-limited turn (never faster than its rate limit, the short way round, settling)."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from muav_core import vehicle
from muav_core.config import VehicleInit, paper_scenario
from muav_core.geometry import wrap_pi_scalar
from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from muav_core.types import VehicleState
from sim_vehicles.aircraft import MSG_VFR_HUD, Aircraft
from tests.fleet_helpers import heard

deg = st.floats(0.0, 359.999)


def _aircraft(heading_deg: float, alpha: float, speed: float = 10.0) -> Aircraft:
    sc = paper_scenario()
    init = VehicleInit(north_m=0.0, east_m=0.0, heading_deg=heading_deg, speed_mps=speed,
                       alpha_psi=alpha)
    return Aircraft(1, init, sc.replace(vehicles=(init,)), lockstep=False)


def _command(ac: Aircraft, cmd_deg: float) -> float:
    ac.handle(heard(tr.heading_command_long(1, math.radians(cmd_deg), 10.0)), 0.0)
    return ac.command_rad


@settings(max_examples=200, deadline=None)
@given(h0=deg, c=deg, alpha=st.floats(0.1, 3.0), t=st.floats(0.0, 1.0))
def test_heading_is_exact_solution_of_eq3(h0: float, c: float, alpha: float, t: float) -> None:
    ac = _aircraft(h0, alpha)
    cmd = _command(ac, c)
    psi0 = ac.state.heading_rad
    got = ac.state_at(t).heading_rad
    want = wrap_pi_scalar(cmd + wrap_pi_scalar(psi0 - cmd) * math.exp(-alpha * t))
    assert abs(wrap_pi_scalar(got - want)) < 1e-12


@settings(max_examples=100, deadline=None)
@given(h0=deg, c=deg, alpha=st.floats(0.2, 2.0))
def test_turns_the_short_way_and_converges(h0: float, c: float, alpha: float) -> None:
    ac = _aircraft(h0, alpha)
    cmd = _command(ac, c)
    e0 = wrap_pi_scalar(ac.state.heading_rad - cmd)
    prev = abs(e0)
    for k in range(1, 31):
        for j in range(1, 10):
            e = wrap_pi_scalar(ac.state_at((k - 1) + j * 0.1).heading_rad - cmd)
            # Same side of the command (never the long way), shrinking.
            assert abs(e) <= prev + 1e-12
            assert e == 0.0 or e0 == 0.0 or (e > 0) == (e0 > 0) or abs(e) < 1e-9
            prev = abs(e)
        ac.begin_epoch(k)
    assert abs(wrap_pi_scalar(ac.state.heading_rad - cmd)) <= abs(e0) * math.exp(-30 * alpha) + 1e-9


def test_across_north_goes_through_north() -> None:
    ac = _aircraft(350.0, 1.0)
    cmd = _command(ac, 10.0)
    seen = []
    for j in range(0, 60):
        seen.append(math.degrees(ac.state_at(j * 0.05 if j < 20 else 1.0).heading_rad))
        if j == 19:
            ac.begin_epoch(1)
    # Headings run from -10 up through 0 to +10 degrees; none near 180.
    assert all(-10.0 - 1e-9 <= h <= 10.0 + 1e-9 for h in seen)
    assert min(seen) < 0.0 < max(seen)
    assert abs(ac.state.heading_rad - cmd) < math.radians(20) * math.exp(-1.0) + 1e-9


@settings(max_examples=50, deadline=None)
@given(h0=deg, c=deg, alpha=st.floats(0.3, 2.0), speed=st.floats(5.0, 30.0))
def test_position_is_the_integral_of_eq3(h0: float, c: float, alpha: float, speed: float) -> None:
    ac = _aircraft(h0, alpha, speed)
    cmd = _command(ac, c)
    psi0 = ac.state.heading_rad
    n = e = 0.0
    steps = 4000
    h = 1.0 / steps
    for i in range(steps):  # midpoint rule on the exact heading
        psi = vehicle.heading_after(psi0, cmd, alpha, (i + 0.5) * h)
        n += speed * math.cos(psi) * h
        e += speed * math.sin(psi) * h
    ac.begin_epoch(1)
    # Simpson on 0.1 s panels (muav_core.vehicle): bound ~ n h^5 V (alpha pi)^4 / 1440.
    assert math.hypot(ac.state.north_m - n, ac.state.east_m - e) < 1e-5 * speed * alpha**4 + 1e-7


@settings(max_examples=60, deadline=None)
@given(h0=deg, c=deg)
def test_hud_reaches_command_within_eq3_time(h0: float, c: float) -> None:
    ac = _aircraft(h0, 1.0)
    cmd = _command(ac, c)
    t_reach = vehicle.time_to_within(ac.state.heading_rad, cmd, 1.0, math.radians(1.5))
    k = math.ceil(t_reach)
    for i in range(1, k + 1):
        ac.begin_epoch(i)
    hud = heard(ac.message(MSG_VFR_HUD, float(k)), 1)
    assert isinstance(hud, rx.HudEvent)
    assert abs(wrap_pi_scalar(hud.heading_rad - math.radians(c))) <= math.radians(2.0)


@settings(max_examples=150, deadline=None)
@given(h0=deg, c=deg, speed=st.floats(8.0, 40.0), accel=st.floats(0.5, 30.0),
       roll=st.floats(10.0, 80.0))  # fmt: skip
def test_bank_limited_turn_is_rate_limited_short_way_and_settles(
    h0: float, c: float, speed: float, accel: float, roll: float
) -> None:
    model = vehicle.TurnModel(kind="bank-limited", lateral_accel_mps2=accel, roll_limit_deg=roll)
    S: VehicleState = VehicleState(0.0, 0.0, wrap_pi_scalar(math.radians(h0)), speed)
    cmd = wrap_pi_scalar(math.radians(c))
    e0 = wrap_pi_scalar(cmd - S.heading_rad)
    assume(abs(e0) < math.radians(179.0))  # an exact reversal may go either way
    r_max = vehicle.max_turn_rate_rad_s(speed, accel, roll)
    assert r_max == pytest.approx(
        0.75 * min(accel, 9.80665 * math.tan(math.radians(roll))) / speed)  # fmt: skip
    prev = abs(e0)
    dt = 0.5
    n = math.ceil((abs(e0) / r_max + 40.0) / dt)
    for i in range(1, n + 1):
        S = vehicle.advance_bank_limited(S, cmd, model, dt)
        assert abs(vehicle.turn_rate_of(S)) <= r_max * (1 + 1e-12)
        e = wrap_pi_scalar(cmd - S.heading_rad)
        # Never faster than r_max (a turn, not a jump), the short way, without overshoot.
        assert abs(e) >= abs(e0) - r_max * i * dt - 1e-9
        assert abs(e) <= prev + 1e-12 and (e * e0 >= 0 or abs(e) < 1e-9)
        prev = abs(e)
    assert prev < 1e-3


@settings(max_examples=50, deadline=None)
@given(h0=deg, c=deg, alpha=st.floats(0.1, 3.0), t=st.floats(0.0, 2.0))
def test_first_order_model_is_eq3_bit_for_bit(h0: float, c: float, alpha: float, t: float) -> None:
    S = VehicleState(1.0, -2.0, wrap_pi_scalar(math.radians(h0)), 10.0)
    cmd = wrap_pi_scalar(math.radians(c))
    model = vehicle.TurnModel(kind="first-order", alpha_psi=alpha)
    assert vehicle.advance_model(S, cmd, model, t, 0.5, -1.0) == vehicle.advance(
        S, cmd, alpha, t, 0.5, -1.0)  # fmt: skip


def test_roll_limit_caps_the_lateral_acceleration() -> None:
    # p3 = 30 m/s^2 asks for 72 deg of bank; ROLL_LIMIT_DEG 65 caps it at g tan(65) = 21 m/s^2.
    capped = vehicle.max_turn_rate_rad_s(25.0, 30.0, 65.0, efficiency=1.0)
    assert capped == pytest.approx(9.80665 * math.tan(math.radians(65.0)) / 25.0)
    assert vehicle.max_turn_rate_rad_s(25.0, 10.0, 65.0, efficiency=1.0) == pytest.approx(0.4)
