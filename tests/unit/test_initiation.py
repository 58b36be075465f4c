"""Single-epoch initiation: every state an epoch allows, the truth among them, or none."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from muav_core import measurement
from muav_core.initiation import chi2_quantile, search_box, solutions
from muav_core.types import RadarMeasurement

SR = SD = float(np.sqrt(10.0))


def _meas(x, pos, vel, rng=None):
    r, rd = measurement.predict(x, pos, vel)
    out = []
    for i in range(len(pos)):
        nr, nd = (rng.normal(size=2) if rng is not None else (0.0, 0.0))
        out.append(RadarMeasurement(5.0, i + 1, r[i] + SR * nr, rd[i] + SD * nd, SR, SD,
                                    pos[i][0], pos[i][1], vel[i][0], vel[i][1]))
    return out


def _scene(seed, n_rx):
    rng = np.random.default_rng(seed)
    x = np.r_[rng.uniform(-5000, 5000, 2), rng.normal(0, 20, 2)]
    pos = rng.uniform(-5000, 5000, (n_rx, 2))
    vel = rng.normal(0, 10, (n_rx, 2))
    return x, pos, vel, _meas(x, pos, vel, rng)


def _solve(ms):
    c, h = search_box(ms)
    return solutions(ms, c, h, 50.0)


def _mahalanobis2(xe, P, x):
    d = xe - x
    return float(d @ np.linalg.solve(P, d))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_four_receivers_best_solution_is_the_truth(seed):
    # Four ranges over-determine the position: the best fit is the truth (a second,
    # worse one may pass the test where three receivers nearly coincide).
    x, pos, vel, ms = _scene(seed, 4)
    sols = _solve(ms)
    assert len(sols) >= 1
    best = sols[0]
    assert np.all(np.linalg.eigvalsh(best.P) > 0)
    # chi-square with 4 dof: P(> 40) ~ 5e-8; nonlinearity adds a little.
    assert _mahalanobis2(best.x, best.P, x) < 40.0  # the best fit is the truth


def test_two_receivers_find_the_truth_among_the_solutions():
    """With two receivers the ellipses meet in two (or four) points; on exact measurements
    the truth is one. Over 300 random geometries the search finds it in all but at most 3,
    and each it misses is one where the ellipses are nearly tangent (the target nearly in
    line with the base and a receiver): the two solutions then lie within a few hundred
    metres and the search returns the one beside the truth (the track manager's integrity
    test and watch carry such a track). Every solution fits the measurements."""
    limit = chi2_quantile(4, 0.9999)
    missed = []
    for seed in range(300):
        x, pos, vel, _ = _scene(seed, 2)
        sols = _solve(_meas(x, pos, vel))
        assert sols and all(s.chi2 <= limit for s in sols)
        assert [s.chi2 for s in sols] == sorted(s.chi2 for s in sols)
        d = [float(np.hypot(*(s.x[:2] - x[:2]))) for s in sols]
        if min(d) > 10.0:
            missed.append(seed)
            assert min(d) < 500.0, (seed, d)
    assert len(missed) <= 3, missed


def test_the_paper_geometry_has_the_target_and_its_mirror():
    x = np.array([1000.0, -1000.0, 0.0, 20.0])
    pos = np.array([[1500.0, 50.0], [-2000.0, -2000.0]])
    vel = np.array([[10.0, 0.0], [10.0, 0.0]])
    sols = _solve(_meas(x, pos, vel))
    assert len(sols) == 2
    d = sorted(float(np.hypot(*(s.x[:2] - x[:2]))) for s in sols)
    assert d[0] < 1.0 and d[1] > 500.0
    for s in sols:  # both exact: as many measurements as unknowns
        r, rd = measurement.predict(s.x, pos, vel)
        assert np.all(np.abs(r - measurement.predict(x, pos, vel)[0]) < 0.5)


def test_search_box_and_area():
    x = np.array([1000.0, -1000.0, 0.0, 20.0])
    pos = np.array([[1500.0, 50.0], [-2000.0, -2000.0]])
    ms = _meas(x, pos, np.zeros((2, 2)))
    c, h = search_box(ms)
    bound = min((m.range_m + math.hypot(m.rx_north_m, m.rx_east_m)) / 2 for m in ms)
    np.testing.assert_allclose(c, [0.0, 0.0])
    np.testing.assert_allclose(h, [bound, bound])
    # A search area that leaves out the target finds no solution there.
    c2, h2 = search_box(ms, (-3000.0, -2000.0, 2000.0, 3000.0))
    assert all(abs(s.x[0] - x[0]) > 100.0 for s in solutions(ms, c2, h2, 50.0))


def test_nothing_for_one_receiver_and_bad_input():
    x = np.array([1000.0, -1000.0, 0.0, 20.0])
    pos = np.array([[1500.0, 50.0], [-2000.0, -2000.0]])
    ms = _meas(x, pos, np.zeros((2, 2)))
    c, h = search_box(ms)
    assert solutions(ms[:1], c, h, 50.0) == []
    assert solutions([ms[0], ms[0]], c, h, 50.0) == []  # the same receiver twice is one
    assert solutions([], c, h, 50.0) == []
    bad = ms[0]._replace(range_std_m=0.0) if hasattr(ms[0], "_replace") else None
    if bad is not None:
        assert solutions([bad, ms[1]], c, h, 50.0) == []
    assert solutions(ms, np.full(2, np.nan), h, 50.0) == []
    assert len(solutions(ms, c, h, 50.0)) == 2


def test_chi2_quantile_is_close_to_the_tables():
    # 0.999 quantiles from the chi-square tables.
    for dof, q in ((2, 13.816), (4, 18.467), (10, 29.588), (40, 73.402), (100, 149.449)):
        assert abs(chi2_quantile(dof, 0.999) - q) / q < 1e-4
