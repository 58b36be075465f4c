"""Costs against filterpy's own update, eq. (14)'s block form and direct formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from muav_core import costs, measurement, motion


def _geometry(problem, headings):
    V = problem.airspeed_mps
    vel = np.stack([V * np.cos(headings), V * np.sin(headings)], axis=-1) + problem.wind_mps
    pos = problem.pos_m + problem.dt_s * vel
    return pos, vel


def _filterpy_posterior(paper, est, problem, headings):
    pos, vel = _geometry(problem, headings)
    H = measurement.jacobian(problem.x_pred, pos, vel)
    n = len(headings)
    kf = KalmanFilter(dim_x=4, dim_z=2 * n)
    kf.x = est.x.copy()
    kf.P = est.P.copy()
    kf.F = motion.transition(paper.dt_s)
    kf.Q = motion.process_noise(paper.process_noise, paper.dt_s)
    kf.predict()
    P_pred = kf.P.copy()
    kf.H = H
    kf.R = np.diag([paper.radar.range_var_m2] * n + [paper.radar.range_rate_var_m2ps2] * n)
    kf.update(measurement.measure(problem.x_pred, pos, vel))
    return kf.P, P_pred, H, kf.R


@pytest.fixture
def candidates(rng):
    return rng.uniform(-math.pi, math.pi, (16, 2))


def test_trace_equals_filterpy_update(paper, paper_tracker, paper_team, candidates):
    est = paper_tracker.estimate
    problem = costs.make_problem(est, paper_team.pos_m, paper_team.airspeed_mps, paper, "trace")
    got = costs.evaluate(problem, candidates)
    assert got.shape == (16,)
    for k, h in enumerate(candidates):
        P, *_ = _filterpy_posterior(paper, est, problem, h)
        assert got[k] == pytest.approx(np.trace(P), rel=1e-10)


def test_entropy_equals_filterpy_and_block_form(paper, paper_tracker, paper_team, candidates):
    est = paper_tracker.estimate
    problem = costs.make_problem(est, paper_team.pos_m, paper_team.airspeed_mps, paper, "entropy")
    got = costs.evaluate(problem, candidates)
    for k, h in enumerate(candidates):
        P, P_pred, H, R = _filterpy_posterior(paper, est, problem, h)
        c = 4 * math.log(2 * math.pi * math.e)
        assert got[k] == pytest.approx(0.5 * (c + np.linalg.slogdet(P)[1]), rel=1e-10)
        # Eq. (14): H(x|y) = 1/2 log((2 pi e)^4 |Sigma| / |H P H^T + R|).
        S = H @ P_pred @ H.T + R
        Sigma = np.block([[P_pred, P_pred @ H.T], [H @ P_pred, S]])
        block = 0.5 * (c + np.linalg.slogdet(Sigma)[1] - np.linalg.slogdet(S)[1])
        assert got[k] == pytest.approx(block, rel=1e-9)


@pytest.mark.parametrize("horizon", [1, 3])
def test_info_is_logdet_of_received_information(
    paper, paper_tracker, paper_team, candidates, horizon
):
    scen = paper.replace(planner=paper.planner.__class__(info_horizon=horizon))
    est = paper_tracker.estimate
    problem = costs.make_problem(est, paper_team.pos_m, paper_team.airspeed_mps, scen, "info")
    got = costs.evaluate(problem, candidates)
    A = motion.transition(paper.dt_s)
    Rinv = np.diag([1 / 10.0] * 2 + [1 / 10.0] * 2)
    for k, h in enumerate(candidates):
        V = problem.airspeed_mps
        vel = np.stack([V * np.cos(h), V * np.sin(h)], axis=-1)
        J = np.zeros((4, 4))
        for j in range(1, horizon + 1):
            xj = np.linalg.matrix_power(A, j) @ est.x
            Hj = measurement.jacobian(xj, paper_team.pos_m + j * paper.dt_s * vel, vel)
            Ainv = np.linalg.inv(np.linalg.matrix_power(A, j))
            J += Ainv.T @ Hj.T @ Rinv @ Hj @ Ainv  # eq. (13)
        assert got[k] == pytest.approx(np.linalg.slogdet(J)[1], rel=1e-10)


def test_info_needs_two_receivers(paper, paper_tracker):
    with pytest.raises(ValueError, match="at least 2"):
        costs.make_problem(paper_tracker.estimate, [[0.0, 0.0]], [10.0], paper, "info")


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_spd4_kernels_match_numpy(seed):
    r = np.random.default_rng(seed)
    B = r.normal(size=(8, 4, 4))
    M = B @ np.swapaxes(B, 1, 2) + 1e-3 * np.eye(4)
    d, ld = costs.spd4_inverse_diag_logdet(costs.pack(M))
    np.testing.assert_allclose(d, np.diagonal(np.linalg.inv(M), axis1=1, axis2=2), rtol=1e-8)
    np.testing.assert_allclose(ld, np.linalg.slogdet(M)[1], rtol=1e-10, atol=1e-10)


def test_not_positive_definite_gives_inf_not_nan():
    M = np.diag([1.0, 1.0, 0.0, 1.0])
    d, ld = costs.spd4_inverse_diag_logdet(costs.pack(M))
    assert np.all(np.isinf(d)) and ld == -np.inf
