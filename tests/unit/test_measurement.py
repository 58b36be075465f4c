"""Measurement model: Jacobian, batching, conversions, degenerate geometry."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muav_core import measurement
from muav_core.config import SPEED_OF_LIGHT_MPS
from muav_core.mavlink import translate as tr

coord = st.floats(-5000.0, 5000.0)
speed = st.floats(-40.0, 40.0)


@settings(max_examples=200, deadline=None)
@given(
    x=st.tuples(coord, coord, speed, speed),
    rx=st.lists(st.tuples(coord, coord, speed, speed), min_size=1, max_size=4),
)
def test_jacobian_matches_central_differences(x, rx):
    xa = np.array(x)
    pos = np.array([r[:2] for r in rx])
    vel = np.array([r[2:] for r in rx])
    # Keep away from the degenerate points where the model is not differentiable.
    if np.linalg.norm(xa[:2]) < 50 or np.min(np.linalg.norm(pos - xa[:2], axis=1)) < 50:
        return
    H = measurement.jacobian(xa, pos, vel)
    assert H.shape == (2 * len(rx), 4)
    step = np.array([1e-3, 1e-3, 1e-4, 1e-4])
    for j in range(4):
        d = np.zeros(4)
        d[j] = step[j]
        fd = (measurement.measure(xa + d, pos, vel) - measurement.measure(xa - d, pos, vel)) / (
            2 * step[j]
        )
        np.testing.assert_allclose(H[:, j], fd, rtol=1e-5, atol=1e-7)


def test_range_and_rate_by_hand():
    # Target at (3, 4) moving north at 5 m/s; receiver at (3, 0) at rest.
    r, rdot = measurement.predict([3.0, 4.0, 5.0, 0.0], [[3.0, 0.0]], [[0.0, 0.0]])
    assert r[0] == pytest.approx(5.0 + 4.0)
    # d R_b/dt = (s . v)/R_b = 15/5 = 3; d R_i/dt = ((0,4) . (5,0))/4 = 0
    assert rdot[0] == pytest.approx(3.0)
    # A receiver moving with the target removes its leg's rate.
    _, rdot2 = measurement.predict([3.0, 4.0, 5.0, 0.0], [[0.0, 4.0]], [[5.0, 0.0]])
    assert rdot2[0] == pytest.approx(3.0)


def test_batched_over_leading_axes(rng):
    x = rng.normal(0, 1000, (3, 5, 4))
    pos = rng.normal(0, 1000, (3, 5, 2, 2))
    vel = rng.normal(0, 10, (3, 5, 2, 2))
    H = measurement.jacobian(x, pos, vel)
    z = measurement.measure(x, pos, vel)
    assert H.shape == (3, 5, 4, 4) and z.shape == (3, 5, 4)
    np.testing.assert_allclose(H[1, 2], measurement.jacobian(x[1, 2], pos[1, 2], vel[1, 2]))
    np.testing.assert_allclose(z[2, 4], measurement.measure(x[2, 4], pos[2, 4], vel[2, 4]))


@pytest.mark.parametrize(
    "x, pos",
    [
        ([0.0, 0.0, 10.0, 0.0], [[500.0, 0.0]]),  # target on the base
        ([500.0, 0.0, 10.0, 0.0], [[500.0, 0.0]]),  # target on the receiver
        ([0.0, 0.0, 0.0, 0.0], [[0.0, 0.0]]),  # everything at one point
    ],
)
def test_degenerate_geometry_is_finite(x, pos):
    z = measurement.measure(x, pos, [[3.0, 4.0]])
    H = measurement.jacobian(x, pos, [[3.0, 4.0]])
    assert np.all(np.isfinite(z)) and np.all(np.isfinite(H))
    # The range stays exact: R_b + R_i.
    expected = np.linalg.norm(x[:2]) + np.linalg.norm(np.array(x[:2]) - pos[0])
    assert z[0] == pytest.approx(expected)


@given(st.floats(0.0, 1e-3), st.floats(1e6, 1e11), st.floats(-1e5, 1e5))
def test_conversions_round_trip(delay_s, carrier_hz, doppler_hz):
    # The wire's delay and Doppler (eqs. 1-2), converted in one place: the MAVLink layer.
    assert tr.range_to_delay_s(tr.delay_to_range_m(delay_s)) == pytest.approx(
        delay_s, rel=1e-15, abs=1e-30
    )
    rr = tr.doppler_to_range_rate_mps(doppler_hz, carrier_hz)
    back = tr.range_rate_to_doppler_hz(rr, carrier_hz)
    assert back == pytest.approx(doppler_hz, rel=1e-14, abs=1e-12)


def test_conversion_constants():
    assert tr.delay_to_range_m(1e-6) == pytest.approx(SPEED_OF_LIGHT_MPS * 1e-6)
    # Closing target (negative range rate) gives positive Doppler: f_D = -(f_c / c) rdot.
    assert tr.range_rate_to_doppler_hz(-SPEED_OF_LIGHT_MPS / 1e9, 1e9) == pytest.approx(1.0)
