"""Stone Soup as the oracle: its EKF update and its PDA against muav's, on the same numbers.

The bistatic measurement model is muav's (``muav_core.measurement``) wrapped as a Stone
Soup non-linear Gaussian model, Jacobian included, so what is compared is the update and
the association, not the model: Stone Soup's ``ExtendedKalmanUpdater`` against
:class:`muav_core.tracker.Tracker` (to 1e-9), and its ``PDAHypothesiser`` + ``PDA`` with
the moment-matched mixture against :mod:`muav_core.association` on one receiver's gated
detections (to 1e-6). Skipped when Stone Soup (the ``test`` extra) is not installed.
"""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pytest

from muav_core import association, measurement
from muav_core.config import ProcessNoise
from muav_core.tracker import Tracker, chi2_gate_2dof
from muav_core.types import RadarMeasurement

ss = pytest.importorskip("stonesoup")

from stonesoup.base import Property  # noqa: E402
from stonesoup.dataassociator.probability import PDA  # noqa: E402
from stonesoup.functions import gm_reduce_single  # noqa: E402
from stonesoup.hypothesiser.probability import PDAHypothesiser  # noqa: E402
from stonesoup.models.measurement.nonlinear import NonLinearGaussianMeasurement  # noqa: E402
from stonesoup.models.transition.linear import (  # noqa: E402
    CombinedLinearGaussianTransitionModel,
    ConstantVelocity,
)
from stonesoup.predictor.kalman import ExtendedKalmanPredictor  # noqa: E402
from stonesoup.types.array import StateVector, StateVectors  # noqa: E402
from stonesoup.types.detection import Detection  # noqa: E402
from stonesoup.types.hypothesis import SingleHypothesis  # noqa: E402
from stonesoup.types.prediction import GaussianStatePrediction  # noqa: E402
from stonesoup.types.state import GaussianState  # noqa: E402
from stonesoup.types.track import Track  # noqa: E402
from stonesoup.updater.kalman import ExtendedKalmanUpdater  # noqa: E402

T0 = dt.datetime(2026, 1, 1)


class Bistatic(NonLinearGaussianMeasurement):  # type: ignore[misc]
    """muav's stacked bistatic range / range rate of N receivers, as Stone Soup sees it."""

    rx_pos: np.ndarray = Property(doc="receiver positions (N, 2)")
    rx_vel: np.ndarray = Property(doc="receiver ground velocities (N, 2)")

    @property
    def ndim_meas(self) -> int:
        return 2 * len(self.rx_pos)

    def function(self, state, noise=False, **kwargs):  # type: ignore[no-untyped-def]
        x = np.asarray(state.state_vector, dtype=np.float64).reshape(4)
        return StateVector(measurement.measure(x, self.rx_pos, self.rx_vel))

    def jacobian(self, state, **kwargs):  # type: ignore[no-untyped-def]
        x = np.asarray(state.state_vector, dtype=np.float64).reshape(4)
        return measurement.jacobian(x, self.rx_pos, self.rx_vel)


Arrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _case(rng: np.random.Generator, n: int) -> Arrays:
    x = np.array([rng.uniform(-3000, 3000), rng.uniform(-3000, 3000),
                  rng.uniform(-20, 20), rng.uniform(-20, 20)])  # fmt: skip
    A = rng.normal(size=(4, 4))
    P = A @ A.T * 50.0 + np.diag([100.0, 100.0, 4.0, 4.0])
    pos = rng.uniform(-4000, 4000, (n, 2))
    vel = rng.uniform(-15, 15, (n, 2))
    return x, P, pos, vel


def _meas(t_s: float, rid: int, z: tuple[float, float], pos: np.ndarray, vel: np.ndarray,
          sr: float, sd: float) -> RadarMeasurement:
    return RadarMeasurement(t_s, rid, z[0], z[1], sr, sd, float(pos[0]), float(pos[1]),
                            float(vel[0]), float(vel[1]))  # fmt: skip


@pytest.mark.parametrize("n", [1, 2, 3, 8])
@pytest.mark.parametrize("case", range(5))
def test_the_ekf_update_is_stone_soups(n, case):
    rng = np.random.default_rng([22, n, case])
    x, P, pos, vel = _case(rng, n)
    sr, sd = 3.0, 2.0
    z_true = measurement.predict(x + rng.normal(size=4) * [30, 30, 2, 2], pos, vel)
    meas = [_meas(5.0, i + 1, (float(z_true[0][i]), float(z_true[1][i])), pos[i], vel[i], sr, sd)
            for i in range(n)]  # fmt: skip
    tr = Tracker(x, P, 5.0, ProcessNoise(), gate_probability=1.0)
    tr.update(meas)
    mine = tr.estimate

    model = Bistatic(ndim_state=4, mapping=(0, 1, 2, 3),
                     noise_covar=np.diag([sr**2] * n + [sd**2] * n), rx_pos=pos, rx_vel=vel)
    z = np.concatenate([[m.range_m for m in meas], [m.range_rate_mps for m in meas]])
    prediction = GaussianStatePrediction(StateVector(x), P, timestamp=T0)
    det = Detection(StateVector(z), timestamp=T0, measurement_model=model)
    post = ExtendedKalmanUpdater(model).update(SingleHypothesis(prediction, det))
    x_ss = np.asarray(post.state_vector, dtype=np.float64).reshape(4)
    P_ss = np.asarray(post.covar, dtype=np.float64)
    assert np.max(np.abs(mine.x - x_ss)) < 1e-9
    assert np.max(np.abs(mine.P - P_ss)) < 1e-9 * max(1.0, float(np.max(np.abs(P_ss))))


@pytest.mark.parametrize("case", range(8))
def test_the_pda_of_one_receiver_is_stone_soups(case):
    rng = np.random.default_rng([2022, case])
    x, P, pos, vel = _case(rng, 1)
    sr, sd = 3.0, 2.0
    R = np.diag([sr**2, sd**2])
    p_detect, p_gate, density = 0.8, 0.9999, 2.0 / (300.0 * 40.0)
    gate = chi2_gate_2dof(p_gate)
    r_hat, d_hat = measurement.predict(x, pos, vel)
    g, h = measurement.jacobian_rows(x, pos, vel)
    H = np.vstack([g[0], h[0]])
    S = H @ P @ H.T + R
    L = np.linalg.cholesky(S)
    # the target inside the gate, clutter near it (some in, some out of the gate)
    pts = [L @ rng.normal(size=2)] + [L @ rng.normal(size=2) * rng.uniform(1.0, 6.0)
                                      for _ in range(int(rng.integers(1, 5)))]  # fmt: skip
    zs = [(float(r_hat[0] + p[0]), float(d_hat[0] + p[1])) for p in pts]
    dets = [_meas(0.0, 1, zz, pos[0], vel[0], sr, sd) for zz in zs]

    H_m, nu, S_m, _ = association._receiver_terms(x, P, dets)
    a = association.weights(nu, S_m, p_detect, p_gate, gate, density)
    x_m, P_m = association.pda_update(x, P, H_m, nu, S_m, a)

    model = Bistatic(ndim_state=4, mapping=(0, 1, 2, 3), noise_covar=R, rx_pos=pos, rx_vel=vel)
    transition = CombinedLinearGaussianTransitionModel([ConstantVelocity(0.0),
                                                        ConstantVelocity(0.0)])  # fmt: skip
    predictor = ExtendedKalmanPredictor(transition)
    updater = ExtendedKalmanUpdater(model)
    hyp = PDAHypothesiser(predictor, updater, clutter_spatial_density=density,
                          prob_detect=p_detect, prob_gate=p_gate)  # fmt: skip
    track = Track([GaussianState(StateVector(x), P, timestamp=T0)])
    detections = {Detection(StateVector(zz), timestamp=T0, measurement_model=model)
                  for zz in zs}  # fmt: skip
    hypotheses = PDA(hyp).associate({track}, detections, T0)[track]

    # the weights: Stone Soup's missed-detection one and one per validated detection
    by_z = {(float(hh.measurement.state_vector[0]), float(hh.measurement.state_vector[1])):
            float(hh.probability) for hh in hypotheses if hh}  # fmt: skip
    miss = next(float(hh.probability) for hh in hypotheses if not hh)
    assert abs(miss - a.beta[0]) < 1e-6
    valid = [zz for zz, ok in zip(zs, a.validated.tolist(), strict=True) if ok]
    assert set(by_z) == set(valid)
    for zz, b in zip(valid, a.beta[1:].tolist(), strict=True):
        assert abs(by_z[zz] - b) < 1e-6

    # the posterior: the moment-matched mixture of the hypotheses' updates
    means, covars, w = [], [], []
    for hh in hypotheses:
        if hh:
            post = updater.update(hh)
            means.append(post.state_vector)
            covars.append(post.covar)
        else:
            means.append(hh.prediction.state_vector)
            covars.append(hh.prediction.covar)
        w.append(float(hh.probability))
    x_ss, P_ss = gm_reduce_single(StateVectors(means), np.stack(covars, axis=2), np.array(w))
    x_ss = np.asarray(x_ss, dtype=np.float64).reshape(4)
    assert np.max(np.abs(x_m - x_ss)) < 1e-6
    assert np.max(np.abs(P_m - np.asarray(P_ss))) < 1e-6 * max(1.0, float(np.max(np.abs(P_ss))))
    assert math.isclose(float(np.sum(a.beta)), 1.0, rel_tol=1e-12)
