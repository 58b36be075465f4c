"""Angles, frames, the CV model and the shared world."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from muav_core import geometry, motion, world
from muav_core.config import ProcessNoise


@given(st.floats(-1e4, 1e4))
def test_wrap_ranges(a):
    w = float(geometry.wrap_pi(a))
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    w2 = float(geometry.wrap_2pi(a))
    assert 0.0 <= w2 < 2 * math.pi


@given(st.floats(-20000, 20000), st.floats(-20000, 20000), st.floats(-500, 500))
def test_ned_geodetic_round_trip(n, e, d):
    origin = (40.2469, -111.6493, 1400.0)
    lat, lon, alt = geometry.ned_to_geodetic(n, e, d, origin)
    back = geometry.geodetic_to_ned(lat, lon, alt, origin)
    np.testing.assert_allclose(back, (n, e, d), atol=1e-6)


def test_ned_axes_point_north_and_east():
    origin = (40.0, -111.0, 1000.0)
    lat, lon, _ = geometry.ned_to_geodetic(1000.0, 0.0, 0.0, origin)
    assert lat > 40.0 and lon == pytest.approx(-111.0, abs=1e-9)
    lat, lon, _ = geometry.ned_to_geodetic(0.0, 1000.0, 0.0, origin)
    assert lon > -111.0 and lat == pytest.approx(40.0, abs=1e-4)


def test_process_noise_models():
    paper = motion.process_noise(ProcessNoise("paper", 10.0), 1.0)
    np.testing.assert_array_equal(paper, 10.0 * np.eye(4))
    wna = motion.process_noise(ProcessNoise("wna", 2.0), 0.5)
    assert wna[0, 0] == pytest.approx(2.0 * 0.5**3 / 3) and wna[0, 2] == pytest.approx(0.25)
    assert np.all(np.linalg.eigvalsh(wna) > 0)


def test_transition_composes():
    np.testing.assert_allclose(
        motion.transition(0.3) @ motion.transition(0.7), motion.transition(1.0)
    )


def test_truth_between_steps_is_cv(paper):
    truth = world.make_truth(paper, 0)
    x = truth.at(10.5)
    np.testing.assert_allclose(x, [1000.0, -1000.0 + 20.0 * 10.5, 0.0, 20.0])


def test_measurement_noise_is_counter_based(paper):
    truth = world.make_truth(paper, 3)
    a = world.synthesize(paper, 3, truth, 5.0, 2, 100.0, 200.0, 10.0, 0.0)
    b = world.synthesize(paper, 3, truth, 5.0, 2, 100.0, 200.0, 10.0, 0.0)
    c = world.synthesize(paper, 3, truth, 5.0, 1, 100.0, 200.0, 10.0, 0.0)
    assert a == b and a.range_m != c.range_m
