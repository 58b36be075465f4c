"""The EKF tracker: prediction in time, joint updates, rejection with reasons."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from muav_core import measurement, motion, world
from muav_core.tracker import Tracker, chi2_gate_2dof


def _meas(paper, t_s, seed=0):
    truth = world.make_truth(paper, seed)
    return [
        world.synthesize(paper, seed, truth, t_s, 1, 1500.0, 50.0 + 10 * t_s, 0.0, 10.0),
        world.synthesize(paper, seed, truth, t_s, 2, -2000.0 + 10 * t_s, -2000.0, 10.0, 0.0),
    ]


def test_update_equals_plain_filterpy_ekf(paper):
    tr = Tracker.from_scenario(paper, 0)
    x0, P0 = world.initial_prior(paper, 0)
    ref = ExtendedKalmanFilter(dim_x=4, dim_z=4)
    ref.x, ref.P = x0.copy(), P0.copy()
    for k in range(5):
        ms = _meas(paper, 2.0 * k)
        if k:
            ref.F = motion.transition(2.0)
            ref.Q = motion.process_noise(paper.process_noise, 2.0)
            ref.predict()
        pos = np.array([[m.rx_north_m, m.rx_east_m] for m in ms])
        vel = np.array([[m.rx_vn_mps, m.rx_ve_mps] for m in ms])
        z = np.array([ms[0].range_m, ms[1].range_m, ms[0].range_rate_mps, ms[1].range_rate_mps])
        ref.update(
            z,
            measurement.jacobian,
            measurement.measure,
            R=10.0 * np.eye(4),
            args=(pos, vel),
            hx_args=(pos, vel),
        )
        rep = tr.update(ms)
        assert rep.applied == (1, 2)
    np.testing.assert_allclose(tr.estimate.x, ref.x, rtol=1e-12)
    np.testing.assert_allclose(tr.estimate.P, ref.P, rtol=1e-9)
    assert tr.t_s == 8.0


def test_subset_of_receivers(paper):
    tr = Tracker.from_scenario(paper, 0)
    rep = tr.update(_meas(paper, 0.0)[1:])
    assert rep.applied == (2,)


def test_rejects_non_finite_and_counts(paper):
    tr = Tracker.from_scenario(paper, 0)
    good, other = _meas(paper, 0.0)
    bad = dataclasses.replace(other, range_m=math.nan)
    x_before = tr.estimate.x
    rep = tr.update([bad])
    assert rep.applied == () and rep.rejected == ((2, "non_finite"),)
    np.testing.assert_array_equal(tr.estimate.x, x_before)
    rep = tr.update([good, dataclasses.replace(other, rx_ve_mps=math.inf)])
    assert rep.applied == (1,)
    assert tr.rejected["non_finite"] == 2


def test_gates_outliers_with_reason(paper):
    tr = Tracker.from_scenario(paper, 0)
    tr.update(_meas(paper, 0.0))
    good, other = _meas(paper, 1.0)
    outlier = dataclasses.replace(other, range_m=other.range_m + 5000.0)
    P_before = tr.estimate.P
    rep = tr.update([good, outlier])
    assert rep.applied == (1,) and rep.rejected == ((2, "gate"),)
    assert tr.rejected["gate"] == 1
    assert np.trace(tr.estimate.P) < np.trace(P_before) + 40.0  # the good one was applied


def test_stale_and_duplicate(paper):
    tr = Tracker.from_scenario(paper, 0)
    tr.update(_meas(paper, 3.0))
    rep = tr.update(_meas(paper, 2.0))
    assert rep.applied == () and {r for _, r in rep.rejected} == {"stale"}
    ms = _meas(paper, 4.0)
    rep = tr.update([ms[0], ms[0]])
    assert rep.applied == (1,) and rep.rejected == ((1, "duplicate"),)
    with pytest.raises(ValueError):
        tr.predict(1.0)


def test_mixed_epochs_refused(paper):
    tr = Tracker.from_scenario(paper, 0)
    with pytest.raises(ValueError, match="one epoch"):
        tr.update([_meas(paper, 0.0)[0], _meas(paper, 1.0)[1]])


def test_chi2_gate_quantile():
    # P(chi2_2 <= q) = 1 - exp(-q/2)
    q = chi2_gate_2dof(0.99)
    assert 1 - math.exp(-q / 2) == pytest.approx(0.99)
    assert chi2_gate_2dof(1.0) == math.inf


def test_overflowing_noise_is_rejected_not_raised(paper):
    tr = Tracker.from_scenario(paper, 0)
    good, other = _meas(paper, 0.0)
    huge = dataclasses.replace(other, range_std_m=1e200)
    rep = tr.update([good, huge])
    assert rep.applied == (1,) and rep.rejected == ((2, "non_finite"),)


def test_reinitialize_resets_state_and_predicted_does_not_mutate(paper):
    tr = Tracker.from_scenario(paper, 0)
    before = tr.estimate
    pred = tr.predicted(10.0)
    assert tr.t_s == before.t_s and np.array_equal(tr.estimate.x, before.x)
    ref = Tracker.from_scenario(paper, 0)
    ref.predict(10.0)
    np.testing.assert_allclose(pred.x, ref.estimate.x)
    np.testing.assert_allclose(pred.P, ref.estimate.P)
    x = np.array([1.0, 2.0, 3.0, 4.0])
    tr.reinitialize(x, 5.0 * np.eye(4), 20.0)
    assert tr.t_s == 20.0 and tr.reinitialized == 1
    np.testing.assert_array_equal(tr.estimate.x, x)
    with pytest.raises(ValueError):
        tr.reinitialize(np.full(4, np.nan), np.eye(4), 21.0)
