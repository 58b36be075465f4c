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

The tracker's update runs :func:`sequential_pda`: the same arithmetic as
:func:`_receiver_terms`, :func:`weights` and :func:`pda_update` in Python floats, since
each receiver's update is linearised where the previous one left the estimate (no batch
over receivers) and numpy's per-call cost on 2x2 and 4x4 arrays is what a receiver costs.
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
    for m in meas:  # each receiver's in the order given, as a stable sort keeps them
        rid = m.receiver_id
        group = out.get(rid)
        if group is None:
            out[rid] = [m]
        else:
            group.append(m)
    return {rid: out[rid] for rid in sorted(out)}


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
    xs: list[float] = [float(v) for v in x]
    Ps: list[list[float]] = [[float(v) for v in row] for row in P]
    for dets in by_receiver(meas).values():
        try:
            total += _scalar_log_likelihood(xs, Ps, dets, p_detect, p_gate, gate,
                                            clutter_density)  # fmt: skip
        except (ArithmeticError, ValueError):  # not a covariance, or near the float64 limit
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                _H, nu, S, _R = _receiver_terms(x, P, dets)
                total += receiver_log_likelihood(nu, S, p_detect, p_gate, gate,
                                                 clutter_density)  # fmt: skip
    return total if math.isfinite(total) else -math.inf


def _scalar_log_likelihood(
    x: list[float], P: list[list[float]], dets: Sequence[RadarMeasurement], p_detect: float,
    p_gate: float, gate: float, clutter_density: float,
) -> float:
    """:func:`receiver_log_likelihood` of a non-empty scan, in Python floats."""
    _a, _b, _s, det, _nus, d2 = _scalar_terms(x, P, dets)
    miss = 1.0 - p_detect * p_gate
    norm = -0.5 * (math.log(det) + 2.0 * _LOG_2PI)
    log_n = [-0.5 * q + norm for q in d2 if q <= gate]
    if not log_n:
        return math.log(miss) if miss > 0 else -math.inf
    if clutter_density <= 0.0:
        parts = log_n
        shift = math.log(p_detect)
    else:
        shift = 0.0
        lead = math.log(p_detect) - math.log(clutter_density)
        parts = ([math.log(miss)] if miss > 0 else []) + [lead + v for v in log_n]
    top = max(parts)
    return shift + top + math.log(math.fsum(math.exp(v - top) for v in parts))


@dataclass(frozen=True)
class ReceiverOutcome:
    """What :func:`sequential_pda` did with one receiver's scan.

    ``validated``: per detection, inside the gate (all False when ``S`` was not a
    covariance); ``d2_min``: the smallest validated ``d2`` (NaN when none was).
    """

    receiver_id: int
    validated: tuple[bool, ...]
    d2_min: float

    @property
    def applied(self) -> bool:
        return any(self.validated)


def _scalar_terms(
    x: list[float], P: list[list[float]], dets: Sequence[RadarMeasurement]
) -> tuple[list[float], list[float], tuple[float, float, float, float], float,
           list[tuple[float, float]], list[float]]:  # fmt: skip
    """:func:`_receiver_terms` and the gate distances in Python floats: ``P H^T`` as its two
    columns ``a`` (range row) and ``b`` (rate row), ``S`` as ``(s00, s01, s10, s11)``, its
    determinant, the innovations and their ``d2``. Raises :class:`_NotCovarianceError`
    when ``S`` is not a finite positive-definite matrix."""
    sn, se, vn, ve = x
    m0 = dets[0]
    # Python floats throughout (a field may hold a numpy scalar, slower and warning
    # instead of raising on overflow).
    dn, de = sn - float(m0.rx_north_m), se - float(m0.rx_east_m)
    wn, we = vn - float(m0.rx_vn_mps), ve - float(m0.rx_ve_mps)
    rb0, ri0 = math.hypot(sn, se), math.hypot(dn, de)
    rb, ri = max(rb0, measurement.MIN_RANGE_M), max(ri0, measurement.MIN_RANGE_M)
    r_hat = rb0 + ri0
    rdot_hat = (sn * vn + se * ve) / rb + (dn * wn + de * we) / ri
    ebn, ebe, ein, eie = sn / rb, se / rb, dn / ri, de / ri
    pb, pi = ebn * vn + ebe * ve, ein * wn + eie * we
    g0, g1 = ebn + ein, ebe + eie
    h0 = (vn - pb * ebn) / rb + (wn - pi * ein) / ri
    h1 = (ve - pb * ebe) / rb + (we - pi * eie) / ri
    # P H^T: column a for the range row g = (g0, g1, 0, 0), b for the rate row (h0, h1, g0, g1).
    (p00, p01, p02, p03), (p10, p11, p12, p13), (p20, p21, p22, p23), (p30, p31, p32, p33) = P
    a0, a1, a2, a3 = p00 * g0 + p01 * g1, p10 * g0 + p11 * g1, p20 * g0 + p21 * g1, \
        p30 * g0 + p31 * g1
    b0 = p00 * h0 + p01 * h1 + p02 * g0 + p03 * g1
    b1 = p10 * h0 + p11 * h1 + p12 * g0 + p13 * g1
    b2 = p20 * h0 + p21 * h1 + p22 * g0 + p23 * g1
    b3 = p30 * h0 + p31 * h1 + p32 * g0 + p33 * g1
    a, b = [a0, a1, a2, a3], [b0, b1, b2, b3]
    s00 = g0 * a0 + g1 * a1 + float(m0.range_std_m) ** 2
    s01 = g0 * b0 + g1 * b1
    s10 = h0 * a0 + h1 * a1 + g0 * a2 + g1 * a3
    s11 = h0 * b0 + h1 * b1 + g0 * b2 + g1 * b3 + float(m0.range_rate_std_mps) ** 2
    det = s00 * s11 - s01 * s10
    if not (math.isfinite(s00) and math.isfinite(s01) and math.isfinite(s10)
            and math.isfinite(s11) and det > 0.0 and math.isfinite(det)):  # fmt: skip
        raise _NotCovarianceError
    i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
    nus = [(float(d.range_m) - r_hat, float(d.range_rate_mps) - rdot_hat) for d in dets]
    d2 = [u * (i00 * u + i01 * v) + v * (i10 * u + i11 * v) for u, v in nus]
    return a, b, (s00, s01, s10, s11), det, nus, d2


def _receiver_step(
    x: list[float], P: list[list[float]], dets: Sequence[RadarMeasurement], p_detect: float,
    p_gate: float, gate: float, clutter_density: float,
) -> tuple[list[float], list[list[float]], tuple[bool, ...], float]:
    """One receiver's PDA update in scalar arithmetic: the arithmetic of
    :func:`_receiver_terms`, :func:`weights` and :func:`pda_update` written out for the
    4-state, 2-measurement case (a 2x2 ``S``), without an array per operation: at a
    few hundred receivers an epoch the per-call cost of numpy's small arrays is the
    whole cost. Returns ``(x, P, validated, d2_min)``; ``x, P`` unchanged when no
    detection is validated.

    Written out element by element, in the order of operations of the formulas (a
    sum of one term is that term, as ``math.fsum`` of one float is that float), so
    that every receiver of a team of 250 costs what its arithmetic does.
    """
    a, b, (s00, s01, s10, s11), det, nus, d2 = _scalar_terms(x, P, dets)
    i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
    ok = tuple(q <= gate for q in d2)
    n_ok = ok.count(True)
    if not n_ok:
        return x, P, ok, math.nan
    norm = -0.5 * (math.log(det) + 2.0 * _LOG_2PI)
    miss = 1.0 - p_detect * p_gate
    if n_ok == 1:
        # The usual scan: the target's detection in the gate, the false alarms outside.
        j = ok.index(True)
        q = d2[j]
        u, v = nus[j]
        log_n = -0.5 * q + norm
        if clutter_density <= 0.0:
            beta0, bj = 0.0, 1.0  # exp(0) / fsum([exp(0)])
        else:
            log_l = math.log(p_detect) - math.log(clutter_density) + log_n
            top = max(log_l, math.log(miss) if miss > 0 else -math.inf)
            t0 = miss * math.exp(-top) if miss > 0 else 0.0
            t1 = math.exp(log_l - top)
            total = t0 + t1  # fsum of two floats: their correctly rounded sum
            beta0, bj = t0 / total, t1 / total
        cu, cv = bj * u, bj * v
        q00 = bj * u * u - cu * cu
        q01 = bj * u * v - cu * cv
        q11 = bj * v * v - cv * cv
        d2_min = q
    else:
        log_ns = [-0.5 * q + norm for q, k in zip(d2, ok, strict=True) if k]
        nv = [w for w, k in zip(nus, ok, strict=True) if k]
        if clutter_density <= 0.0:
            top = max(log_ns)
            w = [math.exp(v - top) for v in log_ns]
            beta0, beta = 0.0, [v / math.fsum(w) for v in w]
        else:
            shift = math.log(p_detect) - math.log(clutter_density)
            log_ls = [shift + v for v in log_ns]
            top = max(max(log_ls), math.log(miss) if miss > 0 else -math.inf)
            terms = [miss * math.exp(-top) if miss > 0 else 0.0]
            terms += [math.exp(v - top) for v in log_ls]
            total = math.fsum(terms)
            beta0, beta = terms[0] / total, [t / total for t in terms[1:]]
        cu = math.fsum(bj * u for bj, (u, _v) in zip(beta, nv, strict=True))
        cv = math.fsum(bj * v for bj, (_u, v) in zip(beta, nv, strict=True))
        # spread = sum_j beta_j nu_j nu_j^T - nu nu^T (symmetric)
        q00 = math.fsum(bj * u * u for bj, (u, _v) in zip(beta, nv, strict=True)) - cu * cu
        q01 = math.fsum(bj * u * v for bj, (u, v) in zip(beta, nv, strict=True)) - cu * cv
        q11 = math.fsum(bj * v * v for bj, (_u, v) in zip(beta, nv, strict=True)) - cv * cv
        d2_min = min(q for q, k in zip(d2, ok, strict=True) if k)
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    # K = P H^T (S^-1)^T, as numpy's solve(S, H P).T: its columns k0 (range), k1 (rate).
    k00, k01, k02, k03 = a0 * i00 + b0 * i01, a1 * i00 + b1 * i01, a2 * i00 + b2 * i01, \
        a3 * i00 + b3 * i01
    k10, k11, k12, k13 = a0 * i10 + b0 * i11, a1 * i10 + b1 * i11, a2 * i10 + b2 * i11, \
        a3 * i10 + b3 * i11
    x0, x1, x2, x3 = x
    x_post = [x0 + k00 * cu + k10 * cv, x1 + k01 * cu + k11 * cv,
              x2 + k02 * cu + k12 * cv, x3 + k03 * cu + k13 * cv]  # fmt: skip
    # K (beta0 ... ): P+ = P - (1 - beta0) K S K^T + K spread K^T = P - K M K^T,
    # M = (1 - beta0) S - spread.
    c = 1.0 - beta0
    m00, m01, m10, m11 = c * s00 - q00, c * s01 - q01, c * s10 - q01, c * s11 - q11
    e0, e1, e2, e3 = k00 * m00 + k10 * m10, k01 * m00 + k11 * m10, k02 * m00 + k12 * m10, \
        k03 * m00 + k13 * m10  # (K M) column 0
    f0, f1, f2, f3 = k00 * m01 + k10 * m11, k01 * m01 + k11 * m11, k02 * m01 + k12 * m11, \
        k03 * m01 + k13 * m11  # (K M) column 1
    (p00, p01, p02, p03), (p10, p11, p12, p13), (p20, p21, p22, p23), (p30, p31, p32, p33) = P
    # P+ made exactly symmetric, (U + U^T) / 2 of U = P - K M K^T; U's (i, j) and (j, i)
    # both enter, as the sum is the same either way round.
    u00 = p00 - (e0 * k00 + f0 * k10)
    u11 = p11 - (e1 * k01 + f1 * k11)
    u22 = p22 - (e2 * k02 + f2 * k12)
    u33 = p33 - (e3 * k03 + f3 * k13)
    s_01 = 0.5 * ((p01 - (e0 * k01 + f0 * k11)) + (p10 - (e1 * k00 + f1 * k10)))
    s_02 = 0.5 * ((p02 - (e0 * k02 + f0 * k12)) + (p20 - (e2 * k00 + f2 * k10)))
    s_03 = 0.5 * ((p03 - (e0 * k03 + f0 * k13)) + (p30 - (e3 * k00 + f3 * k10)))
    s_12 = 0.5 * ((p12 - (e1 * k02 + f1 * k12)) + (p21 - (e2 * k01 + f2 * k11)))
    s_13 = 0.5 * ((p13 - (e1 * k03 + f1 * k13)) + (p31 - (e3 * k01 + f3 * k11)))
    s_23 = 0.5 * ((p23 - (e2 * k03 + f2 * k13)) + (p32 - (e3 * k02 + f3 * k12)))
    P_post = [[0.5 * (u00 + u00), s_01, s_02, s_03],
              [s_01, 0.5 * (u11 + u11), s_12, s_13],
              [s_02, s_12, 0.5 * (u22 + u22), s_23],
              [s_03, s_13, s_23, 0.5 * (u33 + u33)]]  # fmt: skip
    return x_post, P_post, ok, d2_min


class _NotCovarianceError(ArithmeticError):
    """A receiver's ``S`` is not a finite positive-definite matrix."""


def sequential_pda(
    x: FloatArray, P: FloatArray, by_rx: dict[int, list[RadarMeasurement]], p_detect: float,
    p_gate: float, gate: float, clutter_density: float,
) -> tuple[FloatArray, FloatArray, list[ReceiverOutcome]]:
    """Every receiver's scan by PDA, receiver after receiver (module docstring).

    The same update as :func:`_receiver_terms`, :func:`weights` and :func:`pda_update`
    applied in turn (equal to rounding, 1e-12 relative), in scalar arithmetic; a receiver
    whose scalar arithmetic overflows (values near the float64 limit) is updated by those
    array functions instead, so their behaviour there is kept.
    """
    xs: list[float] = [float(v) for v in x]
    Ps: list[list[float]] = [[float(v) for v in row] for row in P]
    out: list[ReceiverOutcome] = []
    for rid, dets in by_rx.items():
        try:
            xs, Ps, ok, d2_min = _receiver_step(xs, Ps, dets, p_detect, p_gate, gate,
                                                clutter_density)  # fmt: skip
        except _NotCovarianceError:
            out.append(ReceiverOutcome(rid, tuple(False for _ in dets), math.nan))
            continue
        except (ArithmeticError, ValueError):
            xa, Pa = np.array(xs), np.array(Ps)
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                H, nu, S, _R = _receiver_terms(xa, Pa, dets)
                if not np.all(np.isfinite(S)) or not np.linalg.det(S) > 0:
                    out.append(ReceiverOutcome(rid, tuple(False for _ in dets), math.nan))
                    continue
                assoc = weights(nu, S, p_detect, p_gate, gate, clutter_density)
            ok = tuple(bool(v) for v in assoc.validated)
            d2_min = math.nan
            if any(ok):
                xa, Pa = pda_update(xa, Pa, H, nu, S, assoc)
                xs, Ps = xa.tolist(), Pa.tolist()
                d2_min = float(np.min(assoc.d2[assoc.validated]))
        out.append(ReceiverOutcome(rid, ok, d2_min))
    return np.array(xs, dtype=np.float64), np.array(Ps, dtype=np.float64), out
