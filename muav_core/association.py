r"""Probabilistic data association (PDA) of one receiver's scan, and a scan's likelihood.

With ``[radar] p_detect < 1`` or ``clutter_per_epoch > 0`` a receiver's epoch is a scan
of zero, one or several detections of which at most one is the target. Each receiver's
scan is associated on its own (Bar-Shalom and Tse's PDA), receiver after receiver, each
update linearised at the estimate the previous receivers left (sequential EKF).

For receiver :math:`i` with predicted measurement :math:`\hat z`, innovation covariance
:math:`S = H P H^T + R` and gate :math:`\gamma` (the chi-square quantile of the gate
probability :math:`P_G`), the detections :math:`z_j` with
:math:`\nu_j^T S^{-1} \nu_j \le \gamma` (:math:`\nu_j = z_j - \hat z`) are validated and

.. math::

    \ell_j = \frac{P_D\, N(\nu_j; 0, S)}{\lambda}, \qquad
    \beta_0 = \frac{1 - P_D P_G}{1 - P_D P_G + \sum_j \ell_j}, \qquad
    \beta_j = \frac{\ell_j}{1 - P_D P_G + \sum_j \ell_j},

with :math:`\lambda` the clutter density per unit of delay/Doppler window
(``clutter_per_epoch / (window_range_m window_range_rate_mps)``). The posterior is the
moment-matched mixture of "none is the target" (the prediction, weight
:math:`\beta_0`) and the EKF update on each :math:`z_j`:

.. math::

    \hat x^+ = \hat x + K \nu, \quad \nu = \textstyle\sum_j \beta_j \nu_j, \quad
    K = P H^T S^{-1},

    P^+ = \beta_0 P + (1 - \beta_0)(P - K S K^T)
          + K \left(\textstyle\sum_j \beta_j \nu_j \nu_j^T - \nu \nu^T\right) K^T.

Without clutter (:math:`\lambda = 0`) a validated detection is the target
(:math:`\beta_0 = 0`). The scan's likelihood (a hypothesis' or an IMM model's score)
is, per receiver and relative to all-clutter, :math:`1 - P_D P_G + \sum_j \ell_j`, at
the prediction (:func:`scan_log_likelihood`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from muav_core import measurement
from muav_core.types import FloatArray, RadarMeasurement

_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class Association:
    """One receiver's PDA: the weights and what they were computed from.

    ``d2``: every detection's :math:`\\nu^T S^{-1} \\nu`; ``validated``: inside the
    gate; ``beta``: :math:`\\beta_0` (none is the target) then one weight per validated
    detection, in the order of the detections.
    """

    d2: FloatArray
    validated: np.ndarray
    beta: FloatArray


def by_receiver(meas: Sequence[RadarMeasurement]) -> dict[int, list[RadarMeasurement]]:
    """The detections of an epoch grouped by receiver, receivers in id order."""
    out: dict[int, list[RadarMeasurement]] = {}
    for m in sorted(meas, key=lambda m: m.receiver_id):
        out.setdefault(m.receiver_id, []).append(m)
    return out


def _receiver_terms(
    x: FloatArray, P: FloatArray, dets: Sequence[RadarMeasurement]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``H`` (2, 4), innovations (m, 2), ``S`` (2, 2) and ``R`` (2, 2) of one receiver."""
    m0 = dets[0]
    pos = np.array([[m0.rx_north_m, m0.rx_east_m]])
    vel = np.array([[m0.rx_vn_mps, m0.rx_ve_mps]])
    g, h = measurement.jacobian_rows(x, pos, vel)
    H = np.vstack([g[0], h[0]])
    r_hat, rdot_hat = measurement.predict(x, pos, vel)
    z = np.array([(d.range_m, d.range_rate_mps) for d in dets], dtype=np.float64)
    nu = z - np.array([r_hat[0], rdot_hat[0]])
    R = np.diag([m0.range_std_m**2, m0.range_rate_std_mps**2])
    S = H @ P @ H.T + R
    return H, nu, S, R


def weights(
    nu: FloatArray,
    S: FloatArray,
    p_detect: float,
    p_gate: float,
    gate: float,
    clutter_density: float,
) -> Association:
    """PDA weights of one receiver's innovations ``nu`` (m, 2) under ``S`` (module docstring)."""
    Si = np.linalg.inv(S)
    d2 = np.einsum("ij,jk,ik->i", nu, Si, nu) if len(nu) else np.zeros(0)
    ok = d2 <= gate
    logdet = float(np.log(np.linalg.det(S)))
    log_n = -0.5 * (d2[ok] + logdet + 2.0 * _LOG_2PI)
    b = 1.0 - p_detect * p_gate
    if not np.any(ok):
        return Association(d2=d2, validated=ok, beta=np.ones(1))
    if clutter_density <= 0.0:
        # No clutter: a validated detection is the target; several (not drawn without
        # clutter) share by their densities.
        w = np.exp(log_n - np.max(log_n))
        return Association(d2=d2, validated=ok, beta=np.concatenate([[0.0], w / np.sum(w)]))
    log_l = math.log(p_detect) - math.log(clutter_density) + log_n
    top = max(float(np.max(log_l)), math.log(b) if b > 0 else -math.inf)
    terms = np.concatenate([[b * math.exp(-top) if b > 0 else 0.0], np.exp(log_l - top)])
    return Association(d2=d2, validated=ok, beta=terms / np.sum(terms))


def pda_update(
    x: FloatArray, P: FloatArray, H: FloatArray, nu: FloatArray, S: FloatArray,
    assoc: Association,
) -> tuple[FloatArray, FloatArray]:
    """The moment-matched PDA posterior ``(x, P)`` of one receiver (module docstring)."""
    beta0 = float(assoc.beta[0])
    bj = assoc.beta[1:]
    nv = nu[assoc.validated]
    K = np.linalg.solve(S, H @ P).T  # P H^T S^-1 (S symmetric)
    nu_c = bj @ nv
    spread = (nv * bj[:, None]).T @ nv - np.outer(nu_c, nu_c)
    x_post: FloatArray = x + K @ nu_c
    P_post: FloatArray = beta0 * P + (1.0 - beta0) * (P - K @ S @ K.T) + K @ spread @ K.T
    return x_post, 0.5 * (P_post + P_post.T)


def receiver_log_likelihood(
    nu: FloatArray, S: FloatArray, p_detect: float, p_gate: float, gate: float,
    clutter_density: float,
) -> float:
    """Log of one receiver's scan likelihood relative to all-clutter (module docstring).

    Without clutter the all-clutter reference is void: a scan with a validated detection
    scores ``log(P_D N(nu; 0, S))``, an empty one ``log(1 - P_D P_G)``.
    """
    b = 1.0 - p_detect * p_gate
    if len(nu) == 0:
        return math.log(b) if b > 0 else -math.inf
    Si = np.linalg.inv(S)
    d2 = np.einsum("ij,jk,ik->i", nu, Si, nu)
    ok = d2 <= gate
    log_n = -0.5 * (d2[ok] + float(np.log(np.linalg.det(S))) + 2.0 * _LOG_2PI)
    if not np.any(ok):
        return math.log(b) if b > 0 else -math.inf
    if clutter_density <= 0.0:
        return math.log(p_detect) + float(np.logaddexp.reduce(log_n))
    log_l = math.log(p_detect) - math.log(clutter_density) + log_n
    parts = np.concatenate([[math.log(b)] if b > 0 else [], log_l])
    return float(np.logaddexp.reduce(parts))


def scan_log_likelihood(
    x: FloatArray,
    P: FloatArray,
    meas: Sequence[RadarMeasurement],
    p_detect: float,
    p_gate: float,
    gate: float,
    clutter_density: float,
) -> float:
    """Sum over receivers of :func:`receiver_log_likelihood` at the prediction ``x, P``."""
    total = 0.0
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for dets in by_receiver(meas).values():
            _H, nu, S, _R = _receiver_terms(x, P, dets)
            total += receiver_log_likelihood(nu, S, p_detect, p_gate, gate, clutter_density)
    return total if math.isfinite(total) else -math.inf
