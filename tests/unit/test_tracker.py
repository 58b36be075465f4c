"""The EKF tracker: prediction in time, joint updates, rejection with reasons."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from muav_core import measurement, motion, world
from muav_core import tracker as tracker_mod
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


def _far_prior_update(paper, iterations):
    """One update from a prior 400 m off in a nonlinear geometry; (tracker, meas, prior)."""
    truth = world.make_truth(paper, 0)
    x0 = np.array(paper.target.state) + np.array([400.0, -300.0, 5.0, -5.0])
    P0 = np.diag(np.square(paper.filter.initial_std) * 16.0)
    tr = Tracker(x0, P0, 0.0, paper.process_noise, 1.0, iterations)
    ms = [
        world.synthesize(paper, 0, truth, 0.0, 1, 1200.0, -600.0, 0.0, 10.0),
        world.synthesize(paper, 0, truth, 0.0, 2, 600.0, -1400.0, 10.0, 0.0),
    ]
    tr.update(ms)
    return tr, ms, x0, P0


def _map_gradient(x, x0, P0, ms):
    """Gradient of the update's MAP cost (x-x0)' P0^-1 (x-x0) + |z - h(x)|^2_R^-1, halved."""
    pos = np.array([[m.rx_north_m, m.rx_east_m] for m in ms])
    vel = np.array([[m.rx_vn_mps, m.rx_ve_mps] for m in ms])
    z = np.concatenate([[m.range_m for m in ms], [m.range_rate_mps for m in ms]])
    R = np.diag([m.range_std_m**2 for m in ms] + [m.range_rate_std_mps**2 for m in ms])
    H = measurement.jacobian(x, pos, vel)
    resid = z - measurement.measure(x, pos, vel)
    prior_term = np.linalg.solve(P0, x - x0)
    return prior_term - H.T @ np.linalg.solve(R, resid), np.abs(prior_term).max()


def test_iterated_update_reaches_the_map_stationary_point(paper):
    # The iterated EKF is Gauss-Newton on the update's MAP cost: at its fixed point the
    # gradient vanishes. The single EKF linearisation, from a far prior, does not get there.
    ekf, ms, x0, P0 = _far_prior_update(paper, 1)
    iekf, _, _, _ = _far_prior_update(paper, 50)
    g_ekf, scale = _map_gradient(ekf.estimate.x, x0, P0, ms)
    g_iekf, _ = _map_gradient(iekf.estimate.x, x0, P0, ms)
    assert np.abs(g_iekf).max() < 1e-6 * scale
    assert np.abs(g_ekf).max() > 1e-2 * scale
    P = iekf.estimate.P
    np.testing.assert_array_equal(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0


def test_iterated_ekf_keeps_a_track_the_ekf_loses():
    # Monte Carlo run 20 of seed 0, aircraft flying straight for 60 s: the EKF loses
    # the track (the track manager sees it and finds the target again), the iterated
    # EKF never does.
    from muav_core import simulate
    from muav_core.experiments import montecarlo as mc

    losses, err = {}, {}
    for iterations in (1, 10):
        sc, _ = mc.random_scenario(mc.Task(0, 20, 60.0, filter_iterations=iterations))
        sc = sc.replace(track=dataclasses.replace(sc.track, integrity=True))
        run = simulate.run_loop(sc, "straight", "trace")
        last = run.records[-1]
        losses[iterations] = run.track.losses
        err[iterations] = float(np.linalg.norm(last.x[:2] - last.truth[:2]))
    assert losses[1] >= 1 and losses[10] == 0
    assert err[10] < 30.0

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


def test_predicted_does_not_mutate(paper):
    tr = Tracker.from_scenario(paper, 0)
    before = tr.estimate
    pred = tr.predicted(10.0)
    assert tr.t_s == before.t_s and np.array_equal(tr.estimate.x, before.x)
    ref = Tracker.from_scenario(paper, 0)
    ref.predict(10.0)
    np.testing.assert_allclose(pred.x, ref.estimate.x)
    np.testing.assert_allclose(pred.P, ref.estimate.P)


def _ring_epoch(n, t_s, x, rng, wide=False):
    """``n`` receivers on a ring measuring the target at ``x`` (noise-free plus a jitter)."""
    from muav_core.types import RadarMeasurement

    out = []
    for i in range(n):
        a = 2.0 * math.pi * i / n
        p = np.array([3000.0 * math.cos(a), 3000.0 * math.sin(a)])
        u = np.array([-10.0 * math.sin(a), 10.0 * math.cos(a)])
        r, rd = measurement.predict(x, p[None], u[None])
        out.append(RadarMeasurement(
            t_s=t_s, receiver_id=i + 1,
            range_m=float(r[0]) + rng.normal() * (50.0 if wide else 5.0),
            range_rate_mps=float(rd[0]) + rng.normal() * 0.5,
            range_std_m=5.0 + (i % 3), range_rate_std_mps=0.5,
            rx_north_m=float(p[0]), rx_east_m=float(p[1]),
            rx_vn_mps=float(u[0]), rx_ve_mps=float(u[1]),
        ))  # fmt: skip
    return out


def _joint_reference(x, P, ms):
    """filterpy's joint update (the 2N x 2N innovation covariance inverted) on ``ms``."""
    ref = ExtendedKalmanFilter(dim_x=4, dim_z=2 * len(ms))
    ref.x, ref.P = x.copy(), P.copy()
    pos = np.array([[m.rx_north_m, m.rx_east_m] for m in ms])
    vel = np.array([[m.rx_vn_mps, m.rx_ve_mps] for m in ms])
    z = np.array([m.range_m for m in ms] + [m.range_rate_mps for m in ms])
    R = np.diag([m.range_std_m**2 for m in ms] + [m.range_rate_std_mps**2 for m in ms])
    ref.update(z, measurement.jacobian, measurement.measure, R=R, args=(pos, vel),
               hx_args=(pos, vel))  # fmt: skip
    return ref.x, 0.5 * (ref.P + ref.P.T)


@pytest.mark.parametrize("n", [tracker_mod.JOINT_MAX_RECEIVERS + 1, 64, 250])
def test_large_team_update_is_the_joint_update(paper, n):
    """Above JOINT_MAX_RECEIVERS the information form gives filterpy's joint posterior."""
    rng = np.random.default_rng(n)
    x = np.array([1000.0, -1000.0, 0.0, 20.0])
    P = np.diag([400.0, 300.0, 4.0, 9.0]) + 10.0  # correlated
    tr = Tracker(x, P, 0.0, paper.process_noise, gate_probability=1.0)
    ms = _ring_epoch(n, 0.0, x + np.array([15.0, -10.0, 1.0, -0.5]), rng)
    rep = tr.update(ms)
    assert len(rep.applied) == n
    x_ref, P_ref = _joint_reference(x, P, ms)
    sigma = np.sqrt(np.diag(P_ref))
    assert np.max(np.abs(tr.estimate.x - x_ref) / sigma) < 1e-8
    np.testing.assert_allclose(tr.estimate.P, P_ref, rtol=1e-8, atol=1e-12)


def test_small_team_update_is_filterpys_to_the_bit(paper):
    """Up to JOINT_MAX_RECEIVERS the update is filterpy's own: the same bits, not just close."""
    rng = np.random.default_rng(3)
    x = np.array([1000.0, -1000.0, 0.0, 20.0])
    P = np.diag([400.0, 300.0, 4.0, 9.0]) + 10.0
    n = tracker_mod.JOINT_MAX_RECEIVERS
    tr = Tracker(x, P, 0.0, paper.process_noise, gate_probability=1.0)
    ms = _ring_epoch(n, 0.0, x + np.array([15.0, -10.0, 1.0, -0.5]), rng)
    tr.update(ms)
    x_ref, P_ref = _joint_reference(x, P, ms)
    assert np.array_equal(tr.estimate.x, x_ref)
    assert np.array_equal(tr.estimate.P, P_ref)


def test_large_team_gate_and_rejections(paper):
    """The gate screens a large team as it does a small one; only the survivors are applied."""
    rng = np.random.default_rng(7)
    x = np.array([1000.0, -1000.0, 0.0, 20.0])
    P = np.diag([100.0, 100.0, 1.0, 1.0])
    tr = Tracker(x, P, 0.0, paper.process_noise)
    ms = _ring_epoch(100, 0.0, x, rng)
    ms[10] = dataclasses.replace(ms[10], range_m=ms[10].range_m + 5000.0)
    ms[20] = dataclasses.replace(ms[20], range_m=math.nan)
    rep = tr.update(ms)
    assert dict(rep.rejected) == {11: "gate", 21: "non_finite"}
    kept = [m for m in ms if m.receiver_id not in (11, 21)]
    x_ref, P_ref = _joint_reference(x, P, kept)
    assert np.max(np.abs(tr.estimate.x - x_ref) / np.sqrt(np.diag(P_ref))) < 1e-8
