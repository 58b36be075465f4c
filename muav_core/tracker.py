r"""The target tracker: filterpy's ExtendedKalmanFilter on the CV model (eqs. 5-10).

The filter of one target hypothesis (:mod:`muav_core.trackmanager` keeps one per
hypothesis and decides between them). Time is passed in: ``predict(t_s)``
builds :math:`A(\Delta_t)` and :math:`Q(\Delta_t)` for the actual interval, and
``update`` applies any subset of receivers' measurements taken at one epoch,
each linearised at its own receiver position and velocity.

With ``iterations = 1`` (the paper's filter) the update is filterpy's EKF
update: for up to :data:`JOINT_MAX_RECEIVERS` receivers exactly that, which
inverts the :math:`2N \times 2N` innovation covariance (eq. 9). For a larger team
that inversion (:math:`O(N^3)`: ~13 ms at 250 receivers, several times that on a
busy CPU) would hold up the epoch's commands, and the same update is computed in
information form (:func:`_information_update`), which only solves a 4 x 4 system:

.. math::

    P^+ = (P^{-1} + H^T R^{-1} H)^{-1} = (I + P H^T R^{-1} H)^{-1} P, \qquad
    \hat x^+ = \hat x + P^+ H^T R^{-1} (z - h(\hat x)),

algebraically the same posterior as eqs. 8-10 (matrix inversion lemma). In floating
point the two agree to ~1e-12 where the joint covariance is well conditioned; where it
is not (a wide prior over many receivers: rank 4 plus a small diagonal) the
information form is the accurate one. With ``iterations = n > 1`` it is the iterated
EKF (Bell and Cathey, 1993): Gauss-Newton on the update's MAP problem, relinearising
at the iterate,

.. math::

    x^{(i+1)} = \hat x + K_i \left(z - h(x^{(i)}) - H_i (\hat x - x^{(i)})\right),
    \quad K_i = P H_i^T (H_i P H_i^T + R)^{-1},

from :math:`x^{(0)} = \hat x = x_{k+1|k}`, at most ``n`` times, stopping
early once a step moves less than 1 mm or 1 mm/s. The covariance is the Joseph
form at the last linearisation. The bistatic range and Doppler are strongly
nonlinear in the target position when the prior is hundreds of metres off, and
there the single linearisation of the EKF can lose the track.

Rejection, never silent: before the joint update every measurement is checked
and, if bad, counted by reason in :attr:`Tracker.rejected` and reported:

``non_finite``
    any non-finite field, a non-positive noise standard deviation, or one whose
    variance overflows;
``duplicate``
    a second measurement from the same receiver at the same epoch;
``stale``
    a time of validity before the tracker's current time;
``gate``
    the receiver's 2-dof innovation :math:`y_i^T S_i^{-1} y_i` exceeds the
    chi-square quantile :math:`-2\ln(1-p)` of the configured gate probability.

Detection as it is (``[radar] p_detect < 1`` or ``clutter_per_epoch > 0``): a
receiver's epoch is a scan of any number of detections, none of them a
``duplicate``; each receiver's scan is associated by PDA and applied receiver after
receiver (:mod:`muav_core.association`). With the defaults (every receiver detects
the target, no clutter) the update above runs, unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from muav_core import association, measurement, motion, world
from muav_core.config import ProcessNoise, Scenario
from muav_core.types import FloatArray, RadarMeasurement, TargetEstimate

REJECT_REASONS = ("non_finite", "duplicate", "stale", "gate")
_TIME_EPS_S = 1e-9


def chi2_gate_2dof(probability: float) -> float:
    """Chi-square quantile with 2 degrees of freedom (closed form); inf for p = 1."""
    return math.inf if probability >= 1.0 else -2.0 * math.log1p(-probability)


@dataclass(frozen=True)
class UpdateReport:
    """What one :meth:`Tracker.update` did: receivers applied and rejections with reasons."""

    t_s: float
    applied: tuple[int, ...]
    rejected: tuple[tuple[int, str], ...] = field(default=())
    # (receiver, y_i^T S_i^-1 y_i) of every measurement the gate tested, applied or not:
    # the innovations a track-integrity test reads.
    gate_d2: tuple[tuple[int, float], ...] = field(default=())
    # Scans (PDA): receivers that reported detections of which none passed the gate; their
    # entries in gate_d2 are absent, those of the others are their best detection's.
    missed: tuple[int, ...] = field(default=())
    # Receivers whose measurements were valid but deliberately not applied: a stale prior
    # waiting for an epoch it can be initiated from (trackmanager). They are still planned.
    held: tuple[int, ...] = field(default=())


def is_finite_measurement(m: RadarMeasurement) -> bool:
    """Every number of ``m`` finite, both variances finite, both standard deviations > 0."""
    sr, sd = m.range_std_m, m.range_rate_std_mps
    # x * 0.0 is 0.0 for a finite x and NaN for an infinite or NaN one, so the sum is 0.0
    # exactly when all are finite (it cannot overflow). Variances by multiplication:
    # float ** raises OverflowError where * gives inf. Asked for every measurement.
    zero = (
        m.t_s * 0.0 + m.range_m * 0.0 + m.range_rate_mps * 0.0 + sr * 0.0 + sd * 0.0
        + m.rx_north_m * 0.0 + m.rx_east_m * 0.0 + m.rx_vn_mps * 0.0 + m.rx_ve_mps * 0.0
        + (sr * sr) * 0.0 + (sd * sd) * 0.0
    )  # fmt: skip
    return zero == 0.0 and sr > 0 and sd > 0


JOINT_MAX_RECEIVERS = 32
"""Largest team whose update inverts the joint innovation covariance (module docstring).

Up to here the joint inversion costs no more than the information form (~0.1 ms); the
paper's teams, and every figure computed with them, go through filterpy unchanged.
"""


def _information_update(
    x: FloatArray,
    P: FloatArray,
    z: FloatArray,
    r_var: FloatArray,
    rx_pos: FloatArray,
    rx_vel: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """EKF measurement update (eqs. 8-10) in information form; returns ``(x, P)``.

    Parameters
    ----------
    x, P : ndarray
        Predicted state (4,) and covariance (4, 4).
    z : ndarray, shape (2N,)
        Ranges then range rates, as :func:`muav_core.measurement.measure` stacks them.
    r_var : ndarray, shape (2N,)
        The diagonal of ``R``: the measurements' noise variances, in the same order.
    rx_pos, rx_vel : ndarray, shape (N, 2)
        Receiver positions and ground velocities.

    Notes
    -----
    ``P+ = (I + P M)^-1 P`` with ``M = H^T R^-1 H`` never inverts ``P`` (a stale
    prior's may be near singular), and ``I + P M`` is always invertible (the
    eigenvalues of ``P M``, a product of two positive semi-definite matrices, are
    non-negative). The gain is ``K = P+ H^T R^-1``, so ``K y = P+ (H^T R^-1 y)``.
    """
    H = measurement.jacobian(x, rx_pos, rx_vel)
    y = z - measurement.measure(x, rx_pos, rx_vel)
    Hw = H / r_var[:, None]  # R^-1 H, R diagonal
    P_post = np.asarray(np.linalg.solve(np.eye(4) + P @ (H.T @ Hw), P), dtype=np.float64)
    x_post: FloatArray = x + P_post @ (Hw.T @ y)
    return x_post, P_post


_LOG_2PI = math.log(2.0 * math.pi)


def log_likelihood(
    estimate: TargetEstimate, measurements: Sequence[RadarMeasurement]
) -> float:
    r"""Joint predictive log-likelihood :math:`\log N(z; h(x), HPH^T + R)`.

    ``estimate`` is the prediction to the measurements' epoch; the measurements are
    screened already (finite, one per receiver). Information form: no
    :math:`2N \times 2N` matrix is built (:mod:`muav_core.trackmanager`, "Scoring").
    """
    if not measurements:
        return 0.0
    cols = np.array(
        [(m.range_m, m.range_rate_mps, m.range_std_m, m.range_rate_std_mps,
          m.rx_north_m, m.rx_east_m, m.rx_vn_mps, m.rx_ve_mps) for m in measurements],
        dtype=np.float64,
    )  # fmt: skip
    pos, vel = cols[:, 4:6], cols[:, 6:8]
    z = np.concatenate([cols[:, 0], cols[:, 1]])
    r_var = np.concatenate([cols[:, 2] ** 2, cols[:, 3] ** 2])
    x, P = estimate.x, estimate.P
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        H = measurement.jacobian(x, pos, vel)
        y = z - measurement.measure(x, pos, vel)
        Hw = H / r_var[:, None]
        B = np.eye(4) + P @ (H.T @ Hw)
        sign, logdet_b = np.linalg.slogdet(B)
        if not sign > 0:
            return -math.inf
        try:
            P_post = np.linalg.solve(B, P)
        except np.linalg.LinAlgError:
            return -math.inf
        b = Hw.T @ y
        q = float(y @ (y / r_var) - b @ P_post @ b)
        ll = -0.5 * (q + float(np.sum(np.log(r_var))) + logdet_b + z.size * _LOG_2PI)
    return ll if math.isfinite(ll) else -math.inf


_IEKF_STEP_TOL = 1e-3  # m and m/s: an iterate moving less than this has converged


def _iterated_update(
    x_pred: FloatArray,
    P: FloatArray,
    z: FloatArray,
    R: FloatArray,
    rx_pos: FloatArray,
    rx_vel: FloatArray,
    iterations: int,
) -> tuple[FloatArray, FloatArray]:
    """Iterated-EKF measurement update (module docstring); returns ``(x, P)``."""
    xi = x_pred
    for _ in range(iterations):
        H = measurement.jacobian(xi, rx_pos, rx_vel)
        PHt = P @ H.T
        K = np.linalg.solve(H @ PHt + R, PHt.T).T  # S is symmetric
        nxt = x_pred + K @ (z - measurement.measure(xi, rx_pos, rx_vel) - H @ (x_pred - xi))
        step = float(np.max(np.abs(nxt - xi)))
        xi = nxt
        if step < _IEKF_STEP_TOL:
            break
    H = measurement.jacobian(xi, rx_pos, rx_vel)
    PHt = P @ H.T
    K = np.linalg.solve(H @ PHt + R, PHt.T).T
    I_KH = np.eye(P.shape[0]) - K @ H
    return xi, I_KH @ P @ I_KH.T + K @ R @ K.T


class Tracker:
    """EKF tracker of one constant-velocity target from bistatic range / range rate.

    Parameters
    ----------
    x0 : array_like, shape (4,)
        Prior mean ``[n, e, vn, ve]`` at ``t0_s``.
    P0 : array_like, shape (4, 4)
        Prior covariance.
    t0_s : float
        Time of the prior on the vehicles' clock [s].
    process_noise : ProcessNoise
        Model used to build ``Q(dt)`` on every prediction.
    gate_probability : float
        Per-receiver chi-square gate probability (2 dof); 1.0 disables gating.
    iterations : int
        Linearisations per measurement update: 1 is the EKF, more the iterated
        EKF (module docstring).
    p_detect, clutter_density : float
        Detection probability and false alarms per unit of delay/Doppler window
        [1/(m m/s)]; other than 1 and 0, every epoch is associated by PDA.
    """

    def __init__(
        self,
        x0: FloatArray,
        P0: FloatArray,
        t0_s: float,
        process_noise: ProcessNoise,
        gate_probability: float = 0.9999,
        iterations: int = 1,
        p_detect: float = 1.0,
        clutter_density: float = 0.0,
    ) -> None:
        x = np.asarray(x0, dtype=np.float64).reshape(4)
        P = np.asarray(P0, dtype=np.float64).reshape(4, 4)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            raise ValueError("prior must be finite")
        self._ekf = ExtendedKalmanFilter(dim_x=4, dim_z=2)
        self._ekf.x = x.copy()
        self._ekf.P = P.copy()
        self._t_s = float(t0_s)
        self._process_noise = process_noise
        self._gate = chi2_gate_2dof(gate_probability)
        if iterations < 1:
            raise ValueError("iterations must be at least 1")
        self._iterations = int(iterations)
        self._p_gate = float(gate_probability)
        self._p_detect = float(p_detect)
        self._clutter_density = float(clutter_density)
        self.pda = self._p_detect < 1.0 or self._clutter_density > 0.0
        self.rejected: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
        self.applied = 0

    @classmethod
    def from_scenario(cls, scenario: Scenario, seed: int, t0_s: float = 0.0) -> Tracker:
        """Tracker with the scenario's seeded prior (:func:`muav_core.world.initial_prior`)."""
        x0, P0 = world.initial_prior(scenario, seed)
        f, r = scenario.filter, scenario.radar
        return cls(x0, P0, t0_s, scenario.process_noise, f.gate_probability, f.iterations,
                   r.p_detect, r.clutter_density)  # fmt: skip

    @property
    def t_s(self) -> float:
        """Time of the current estimate [s]."""
        return self._t_s

    @property
    def estimate(self) -> TargetEstimate:
        """A copy of the current posterior."""
        return TargetEstimate(
            t_s=self._t_s, x=np.array(self._ekf.x, dtype=np.float64), P=np.array(self._ekf.P)
        )

    def predict(self, t_s: float) -> None:
        """Time update to ``t_s`` (eqs. 6-7) with ``A`` and ``Q`` for the actual interval."""
        dt = t_s - self._t_s
        if dt < -_TIME_EPS_S:
            raise ValueError(f"cannot predict backwards from {self._t_s} s to {t_s} s")
        if dt <= _TIME_EPS_S:
            return
        self._ekf.F = motion.transition(dt)
        self._ekf.Q = motion.process_noise(self._process_noise, dt)
        self._ekf.predict()
        # Keep P exactly symmetric: asymmetry accumulates over thousands of steps.
        self._ekf.P = 0.5 * (self._ekf.P + self._ekf.P.T)
        self._t_s = float(t_s)

    def predicted(self, t_s: float) -> TargetEstimate:
        """The estimate predicted to ``t_s`` (eqs. 6-7), without changing the tracker."""
        dt = t_s - self._t_s
        if dt <= _TIME_EPS_S:
            return self.estimate
        A = motion.transition(dt)
        x = A @ np.asarray(self._ekf.x, dtype=np.float64)
        P = A @ np.asarray(self._ekf.P, dtype=np.float64) @ A.T
        P = P + motion.process_noise(self._process_noise, dt)
        return TargetEstimate(t_s=float(t_s), x=x, P=0.5 * (P + P.T))

    def score(self, t_s: float, measurements: Sequence[RadarMeasurement]) -> float:
        """Log-likelihood of an epoch's screened measurements at the prediction to ``t_s``.

        :func:`log_likelihood` (the joint Gaussian) with perfect detection, the PDA scan
        likelihood (:func:`muav_core.association.scan_log_likelihood`) otherwise.
        """
        pred = self.predicted(t_s)
        if not self.pda:
            return log_likelihood(pred, measurements)
        return association.scan_log_likelihood(
            pred.x, pred.P, measurements, self._p_detect, self._p_gate, self._gate,
            self._clutter_density,
        )

    def set_state(self, x: FloatArray, P: FloatArray) -> None:
        """Replace the posterior (an IMM's mixing step does)."""
        self._ekf.x = np.array(x, dtype=np.float64)
        self._ekf.P = np.array(P, dtype=np.float64)

    def _update_pda(
        self, finite: list[RadarMeasurement], rejected: list[tuple[int, str]]
    ) -> UpdateReport:
        """Each receiver's scan by PDA, receiver after receiver (module docstring)."""
        applied: list[int] = []
        missed: list[int] = []
        gate_d2: list[tuple[int, float]] = []
        groups = association.by_receiver(finite)
        x, P, outcomes = association.sequential_pda(
            np.asarray(self._ekf.x, dtype=np.float64), np.asarray(self._ekf.P, dtype=np.float64),
            groups, self._p_detect, self._p_gate, self._gate, self._clutter_density,
        )  # fmt: skip
        for o in outcomes:
            for m, ok in zip(groups[o.receiver_id], o.validated, strict=True):
                if not ok:
                    self._reject(rejected, m, "gate")
            if o.applied:
                applied.append(o.receiver_id)
                gate_d2.append((o.receiver_id, o.d2_min))
            else:
                missed.append(o.receiver_id)
        self._ekf.x, self._ekf.P = x, P
        self.applied += len(applied)
        return UpdateReport(t_s=self._t_s, applied=tuple(applied), rejected=tuple(rejected),
                            gate_d2=tuple(gate_d2), missed=tuple(missed))  # fmt: skip

    def _reject(self, out: list[tuple[int, str]], m: RadarMeasurement, reason: str) -> None:
        self.rejected[reason] += 1
        out.append((m.receiver_id, reason))

    def update(self, measurements: Sequence[RadarMeasurement]) -> UpdateReport:
        """Measurement update (eqs. 8-10) with all measurements of one epoch.

        The tracker first predicts to the epoch. Measurements are screened (see the
        module docstring); the survivors are applied jointly in one EKF update.

        Raises
        ------
        ValueError
            If the measurements are not all of one epoch.
        """
        rejected: list[tuple[int, str]] = []
        if not measurements:
            return UpdateReport(t_s=self._t_s, applied=())
        finite = []
        for m in measurements:
            if is_finite_measurement(m):
                finite.append(m)
            else:
                self._reject(rejected, m, "non_finite")
        if not finite:
            return UpdateReport(t_s=self._t_s, applied=(), rejected=tuple(rejected))
        t_s = finite[0].t_s
        if any(abs(m.t_s - t_s) > _TIME_EPS_S for m in finite):
            raise ValueError("update() takes the measurements of one epoch")
        if t_s < self._t_s - _TIME_EPS_S:
            for m in finite:
                self._reject(rejected, m, "stale")
            return UpdateReport(t_s=self._t_s, applied=(), rejected=tuple(rejected))
        self.predict(t_s)
        if self.pda:
            return self._update_pda(finite, rejected)

        x = np.asarray(self._ekf.x, dtype=np.float64)
        P = np.asarray(self._ekf.P, dtype=np.float64)
        seen: set[int] = set()
        unique: list[RadarMeasurement] = []
        for m in finite:
            if m.receiver_id in seen:
                self._reject(rejected, m, "duplicate")
            else:
                seen.add(m.receiver_id)
                unique.append(m)
        # One array of every number the update reads, a row per receiver (one pass over the
        # measurements; the same float64 values as reading the fields one by one).
        cols = np.array(
            [
                (m.range_m, m.range_rate_mps, m.range_std_m, m.range_rate_std_mps,
                 m.rx_north_m, m.rx_east_m, m.rx_vn_mps, m.rx_ve_mps)
                for m in unique
            ],
            dtype=np.float64,
        )  # fmt: skip
        pos = np.ascontiguousarray(cols[:, 4:6])
        vel = np.ascontiguousarray(cols[:, 6:8])
        # Per-receiver chi-square gate, all receivers at once: y_i^T S_i^{-1} y_i with the
        # 2x2 innovation covariance S_i = H_i P H_i^T + R_i of receiver i alone.
        # Extreme (finite) values may overflow to inf or NaN here: the gate rejects both.
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            var_r = cols[:, 2] * cols[:, 2]
            var_d = cols[:, 3] * cols[:, 3]
            g, h = measurement.jacobian_rows(x, pos, vel)
            r_hat, rdot_hat = measurement.predict(x, pos, vel)
            y_r = cols[:, 0] - r_hat
            y_d = cols[:, 1] - rdot_hat
            gP, hP = g @ P, h @ P
            s_rr = np.einsum("ij,ij->i", gP, g) + var_r
            s_rd = np.einsum("ij,ij->i", gP, h)
            s_dd = np.einsum("ij,ij->i", hP, h) + var_d
            det = s_rr * s_dd - s_rd * s_rd
            d2 = (s_dd * y_r * y_r - 2.0 * s_rd * y_r * y_d + s_rr * y_d * y_d) / det
        keep = d2 <= self._gate  # NaN (degenerate S) fails the test too
        gate_d2 = tuple(zip([m.receiver_id for m in unique], d2.tolist(), strict=True))
        accepted: list[RadarMeasurement] = []
        for m, ok in zip(unique, keep.tolist(), strict=True):
            if ok:
                accepted.append(m)
            else:
                self._reject(rejected, m, "gate")
        if not accepted:
            return UpdateReport(t_s=self._t_s, applied=(), rejected=tuple(rejected),
                                gate_d2=gate_d2)

        pos, vel = pos[keep], vel[keep]
        z = np.concatenate([cols[keep, 0], cols[keep, 1]])
        r_var = np.concatenate([var_r[keep], var_d[keep]])
        if self._iterations == 1 and len(accepted) > JOINT_MAX_RECEIVERS:
            self._ekf.x, self._ekf.P = _information_update(x, P, z, r_var, pos, vel)
        elif self._iterations == 1:
            R = np.diag(r_var)
            self._ekf.update(
                z,
                HJacobian=measurement.jacobian,
                Hx=measurement.measure,
                R=R,
                args=(pos, vel),
                hx_args=(pos, vel),
            )
        else:
            self._ekf.x, self._ekf.P = _iterated_update(
                x, P, z, np.diag(r_var), pos, vel, self._iterations
            )
        self._ekf.P = 0.5 * (self._ekf.P + self._ekf.P.T)
        self.applied += len(accepted)
        return UpdateReport(
            t_s=self._t_s,
            applied=tuple(m.receiver_id for m in accepted),
            rejected=tuple(rejected),
            gate_d2=gate_d2,
        )
