"""Single-epoch track initiation: truth recovered, ambiguity resolved by the prior, or None."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from muav_core import measurement
from muav_core.initiation import _full_cost, initiate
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


def _scene(seed, n_rx, prior_std_m):
    rng = np.random.default_rng(seed)
    x = np.r_[rng.uniform(-5000, 5000, 2), rng.normal(0, 20, 2)]
    pos = rng.uniform(-5000, 5000, (n_rx, 2))
    vel = rng.normal(0, 10, (n_rx, 2))
    P0 = np.diag([prior_std_m**2] * 2 + [30.0**2] * 2)
    px = x + rng.normal(size=4) * np.sqrt(np.diag(P0))
    return x, pos, vel, P0, px, _meas(x, pos, vel, rng)


def _mahalanobis2(xe, P, x):
    d = xe - x
    return float(d @ np.linalg.solve(P, d))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_four_receivers_recover_truth_within_a_few_sigma(seed):
    # Four ranges over-determine the position: no ambiguity left, even with a 1 km prior
    # (three can still be near-ambiguous in random geometry; two always may be, see below).
    x, pos, vel, P0, px, ms = _scene(seed, 4, 1000.0)
    out = initiate(ms, px, P0)
    assert out is not None
    xe, P = out
    assert np.all(np.linalg.eigvalsh(P) > 0)
    # chi-square with 4 dof: P(> 40) ~ 5e-8; nonlinearity adds a little.
    assert _mahalanobis2(xe, P, x) < 40.0


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_two_receivers_find_the_global_minimum(seed):
    # With two receivers the ellipses meet in several points: whatever it picks must be
    # at least as good as the truth under the cost it minimises (the search missed nothing).
    x, pos, vel, P0, px, ms = _scene(seed, 2, 1000.0)
    out = initiate(ms, px, P0)
    assert out is not None
    xe, _P = out
    z = np.r_[[m.range_m for m in ms], [m.range_rate_mps for m in ms]]
    w = np.full(4, 1.0 / SR**2)
    info = np.linalg.inv(P0)
    found = _full_cost(xe, z, pos, vel, w, px, info)
    assert found <= _full_cost(x, z, pos, vel, w, px, info) + 1e-6


def test_two_receivers_with_a_good_prior_recover_truth():
    # Paper-like geometry: the paper's UAV starts, target at its start, a 500 m prior.
    x = np.array([1000.0, -1000.0, 0.0, 20.0])
    pos = np.array([[1500.0, 50.0], [-2000.0, -2000.0]])
    vel = np.array([[10.0, 0.0], [10.0, 0.0]])
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(50):
        P0 = np.diag([500.0**2] * 2 + [50.0**2] * 2)
        px = x + rng.normal(size=4) * np.sqrt(np.diag(P0))
        xe, P = initiate(_meas(x, pos, vel, rng), px, P0)  # type: ignore[misc]
        hits += _mahalanobis2(xe, P, x) < 20.0
    assert hits >= 48


def test_picks_the_intersection_nearer_the_prior():
    x = np.array([1000.0, -1000.0, 5.0, 20.0])
    pos = np.array([[1500.0, 50.0], [-2000.0, -2000.0]])
    vel = np.array([[10.0, 0.0], [0.0, 10.0]])
    ms = _meas(x, pos, vel)
    broad = np.diag([3000.0**2] * 2 + [50.0**2] * 2)
    # Every position the two range ellipses share, found from many starting priors.
    sols = []
    for pn in np.linspace(-4000, 4000, 9):
        for pe in np.linspace(-4000, 4000, 9):
            out = initiate(ms, np.array([pn, pe, 0.0, 0.0]), broad)
            assert out is not None
            s = out[0][:2]
            r, _ = measurement.predict(out[0], pos, vel)
            if np.all(np.abs(r - [m.range_m for m in ms]) < 1.0) and not any(
                np.hypot(*(s - t)) < 50.0 for t in sols
            ):
                sols.append(s)
    assert len(sols) >= 2  # the ambiguity is real here
    assert any(np.hypot(*(s - x[:2])) < 1.0 for s in sols)
    for s in sols:
        prior = np.diag([400.0**2] * 2 + [50.0**2] * 2)
        offset = np.array([150.0, -150.0])
        out = initiate(ms, np.r_[s + offset, 0.0, 0.0], prior)
        assert out is not None
        assert np.hypot(*(out[0][:2] - s)) < 1.0


def test_none_for_one_receiver_and_bad_input():
    x = np.array([1000.0, -1000.0, 0.0, 20.0])
    pos = np.array([[1500.0, 50.0], [-2000.0, -2000.0]])
    vel = np.zeros((2, 2))
    ms = _meas(x, pos, vel)
    P0 = np.diag([500.0**2] * 2 + [50.0**2] * 2)
    assert initiate(ms[:1], x, P0) is None
    assert initiate([ms[0], ms[0]], x, P0) is None  # the same receiver twice is one
    assert initiate([], x, P0) is None
    assert initiate(ms, x, np.zeros((4, 4))) is None  # prior not positive definite
    assert initiate(ms, np.full(4, np.nan), P0) is None
    assert initiate(ms, x, P0) is not None
