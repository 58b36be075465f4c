r"""The three planning criteria of paper section III, batched over candidate headings.

Every function is pure and vectorised: candidates are arrays of heading vectors
with shape (K, N) (or any leading shape), and no Python loop runs over them.

Set-up, shared by all costs (paper eq. 16 plus wind). From the
posterior :math:`x_{k|k}, P_{k|k}` and candidate headings :math:`\psi`:

.. math::

    x_{k+1|k} = A x_{k|k}, \qquad P_{k+1|k} = A P_{k|k} A^T + Q \qquad \text{(eqs. 6-7)}

    p_i(k+1) = p_i + \Delta_t (V_i [\cos\psi_i, \sin\psi_i] + w), \qquad
    u_i = V_i [\cos\psi_i, \sin\psi_i] + w \qquad \text{(eq. 16)}

Receiver :math:`i` contributes the information
:math:`I_i(\psi_i) = g_i g_i^T / \sigma_r^2 + h_i h_i^T / \sigma_{\dot r}^2`, with
:math:`g_i, h_i` its range and range-rate Jacobian rows at :math:`x_{k+1|k}`
(:mod:`muav_core.measurement`). Information is additive over receivers
(eq. 12), which is what makes the ML-phase planner separable:

(a) ``trace``: :math:`\mathrm{tr}\, W \hat P_{k+1|k+1}`,
    :math:`\hat P_{k+1|k+1} = (P_{k+1|k}^{-1} + \sum_i I_i)^{-1}` (eqs. 10-12, 11);
    :math:`W` = diag(``trace_weights``), identity as in the paper. Minimised.
(b) ``info``: :math:`\log\det \mathcal{J}_{k+n,k}`, with
    :math:`\mathcal{J}_{k+n,k} = \sum_{j=1}^{n} A^{-jT} \hat H_{k+j}^T R^{-1}
    \hat H_{k+j} A^{-j}` (eq. 13; the receivers fly their candidate headings
    straight for n steps and the target is propagated by the CV model). The paper
    writes argmin; its text says maximise the information: **maximised**. Since
    :math:`\det A = 1` the :math:`A^{-j}` factors leave the n = 1 determinant
    unchanged. Needs N >= 2 receivers for a non-singular :math:`\mathcal{J}`.
(c) ``entropy``: :math:`H(x|y) = \tfrac12 \log((2\pi e)^4 \det \hat P_{k+1|k+1})`,
    eq. (14) by the Schur complement; equal to the explicit block form (tested).
    Minimised.

Numerics: every cost is float64. The 4x4 symmetric positive-definite kernels are
written out (Cholesky by hand), which is both stable and ~50x faster than
batched LAPACK calls on millions of tiny matrices. A matrix that is not positive
definite yields ``+inf`` objective (never NaN).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from muav_core import measurement, motion
from muav_core.config import COSTS, Scenario
from muav_core.types import TargetEstimate

F64 = NDArray[np.float64]

# Packed storage of a symmetric 4x4: the 10 entries (i, j) with i >= j.
PACK_I = np.array([0, 1, 2, 3, 1, 2, 3, 2, 3, 3])
PACK_J = np.array([0, 0, 0, 0, 1, 1, 1, 2, 2, 3])
_LOG_2PIE = math.log(2.0 * math.pi * math.e)

SENSE = {"trace": 1.0, "info": -1.0, "entropy": 1.0}
"""Objective = SENSE * value is always minimised (info is maximised)."""


def pack(M: ArrayLike) -> F64:
    """Symmetric (..., 4, 4) -> packed (..., 10)."""
    a = np.asarray(M, dtype=np.float64)
    return np.asarray(a[..., PACK_I, PACK_J], dtype=np.float64)


def unpack(p: ArrayLike) -> F64:
    """Packed (..., 10) -> symmetric (..., 4, 4)."""
    a = np.asarray(p, dtype=np.float64)
    M = np.empty(a.shape[:-1] + (4, 4))
    M[..., PACK_I, PACK_J] = a
    M[..., PACK_J, PACK_I] = a
    return M


def _spd4_cholesky(p: F64) -> tuple[F64, ...]:
    """Cholesky factor entries of packed 4x4 SPD matrices, components on axis 0."""
    a00, a10, a20, a30, a11, a21, a31, a22, a32, a33 = p
    l00 = np.sqrt(a00)
    l10 = a10 / l00
    l20 = a20 / l00
    l30 = a30 / l00
    l11 = np.sqrt(a11 - l10 * l10)
    l21 = (a21 - l20 * l10) / l11
    l31 = (a31 - l30 * l10) / l11
    l22 = np.sqrt(a22 - l20 * l20 - l21 * l21)
    l32 = (a32 - l30 * l20 - l31 * l21) / l22
    l33 = np.sqrt(a33 - l30 * l30 - l31 * l31 - l32 * l32)
    return l00, l10, l20, l30, l11, l21, l31, l22, l32, l33


def _spd4_inverse_factor(pt: F64) -> tuple[tuple[F64, ...], F64]:
    """Entries of ``M = L^{-1}`` (lower triangular) and the product of L's pivots.

    ``M`` is returned as (m00, m10, m20, m30, m11, m21, m31, m22, m32, m33); the
    inverse of the matrix is ``M^T M``. Callers hold ``np.errstate``.
    """
    l00, l10, l20, l30, l11, l21, l31, l22, l32, l33 = _spd4_cholesky(pt)
    m00, m11, m22, m33 = 1.0 / l00, 1.0 / l11, 1.0 / l22, 1.0 / l33
    m10 = -l10 * m00 * m11
    m21 = -l21 * m11 * m22
    m20 = -(l20 * m00 + l21 * m10) * m22
    m32 = -l32 * m22 * m33
    m31 = -(l31 * m11 + l32 * m21) * m33
    m30 = -(l30 * m00 + l31 * m10 + l32 * m20) * m33
    return (m00, m10, m20, m30, m11, m21, m31, m22, m32, m33), l00 * l11 * l22 * l33


def spd4_logdet_t(pt: F64) -> F64:
    """``log det`` of packed SPD matrices given component-first, shape (10, ...).

    ``-inf`` where the matrix is not positive definite.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        l00, _, _, _, l11, _, _, l22, _, l33 = _spd4_cholesky(pt)
        logdet = np.log(l00 * l11 * l22 * l33) * 2.0
    return np.asarray(np.where(np.isnan(logdet), -np.inf, logdet), dtype=np.float64)


def spd4_inverse_diag_t(pt: F64) -> F64:
    """Diagonal of the inverse of packed SPD matrices, component-first (10, ...) -> (4, ...).

    ``inf`` where the matrix is not positive definite.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        (m00, m10, m20, m30, m11, m21, m31, m22, m32, m33), _ = _spd4_inverse_factor(pt)
        d = np.stack(
            [
                m00 * m00 + m10 * m10 + m20 * m20 + m30 * m30,
                m11 * m11 + m21 * m21 + m31 * m31,
                m22 * m22 + m32 * m32,
                m33 * m33,
            ]
        )
    return np.asarray(np.where(np.isfinite(d).all(axis=0), d, np.inf), dtype=np.float64)


def spd4_inverse_t(pt: F64) -> tuple[F64, F64]:
    """Packed inverse and log-determinant of packed SPD matrices, component-first.

    Returns ``(inv (10, ...), logdet (...))``; NaN-free only for positive-definite input
    (callers check ``logdet``).
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        (m00, m10, m20, m30, m11, m21, m31, m22, m32, m33), pivots = _spd4_inverse_factor(pt)
        # inv = M^T M with M = L^{-1} lower triangular; packed order (i >= j).
        inv = np.stack(
            [
                m00 * m00 + m10 * m10 + m20 * m20 + m30 * m30,
                m11 * m10 + m21 * m20 + m31 * m30,
                m22 * m20 + m32 * m30,
                m33 * m30,
                m11 * m11 + m21 * m21 + m31 * m31,
                m22 * m21 + m32 * m31,
                m33 * m31,
                m22 * m22 + m32 * m32,
                m33 * m32,
                m33 * m33,
            ]
        )
        logdet = np.log(pivots) * 2.0
    return inv, np.asarray(np.where(np.isnan(logdet), -np.inf, logdet), dtype=np.float64)


def spd4_inverse_diag_logdet(p: F64) -> tuple[F64, F64]:
    """Diagonal of the inverse and log-determinant of packed 4x4 SPD matrices.

    Parameters
    ----------
    p : ndarray, shape (..., 10)
        Packed symmetric matrices (see :func:`pack`).

    Returns
    -------
    inv_diag : ndarray, shape (..., 4)
        Diagonal of ``M^{-1}``; ``inf`` where ``M`` is not positive definite.
    logdet : ndarray, shape (...)
        ``log det M``; ``-inf`` where ``M`` is not positive definite.
    """
    pt = np.moveaxis(np.asarray(p, dtype=np.float64), -1, 0)
    return np.moveaxis(spd4_inverse_diag_t(pt), 0, -1), spd4_logdet_t(pt)


@dataclass(frozen=True)
class Problem:
    """Everything a cost needs at one decision, independent of the candidate headings.

    Build it with :func:`make_problem`. Arrays are length N in the team's order.
    """

    cost: str
    dt_s: float
    x_pred: F64  # x_{k+1|k}, (4,)
    Y_pred_packed: F64  # P_{k+1|k}^{-1}, packed (10,)
    pos_m: F64  # (N, 2) receiver positions at the decision
    airspeed_mps: F64  # (N,)
    wind_mps: F64  # (2,)
    inv_var_range: float
    inv_var_rate: float
    horizon: int
    weights: F64  # (4,)
    x_horizon: F64  # (n, 4): x_{k+j|k}, j = 1..n (info cost)
    A_inv_powers: F64  # (n, 4, 4): A^{-j}, j = 1..n (info cost)

    @property
    def n_uav(self) -> int:
        return int(self.pos_m.shape[0])


def make_problem(
    estimate: TargetEstimate,
    pos_m: ArrayLike,
    airspeed_mps: ArrayLike,
    scenario: Scenario,
    cost: str,
) -> Problem:
    """Prepare the candidate-independent part of a decision (eqs. 6-7, 16)."""
    if cost not in COSTS:
        raise ValueError(f"unknown cost {cost!r}; choose one of {', '.join(COSTS)}")
    pos = np.asarray(pos_m, dtype=np.float64).reshape(-1, 2)
    if cost == "info" and pos.shape[0] < 2:
        raise ValueError("the info cost needs at least 2 receivers (det J is 0 for one)")
    dt = scenario.dt_s
    A = motion.transition(dt)
    Q = motion.process_noise(scenario.process_noise, dt)
    x_pred = A @ estimate.x
    P_pred = A @ estimate.P @ A.T + Q
    Y_pred = np.linalg.inv(0.5 * (P_pred + P_pred.T))
    n = scenario.planner.info_horizon if cost == "info" else 1
    A_inv = np.linalg.inv(A)
    x_h = np.empty((n, 4))
    A_inv_pows = np.empty((n, 4, 4))
    xj, Aj = np.asarray(estimate.x, dtype=np.float64), np.eye(4)
    for j in range(n):
        xj = A @ xj
        Aj = Aj @ A_inv
        x_h[j] = xj
        A_inv_pows[j] = Aj
    return Problem(
        cost=cost,
        dt_s=dt,
        x_pred=x_pred,
        Y_pred_packed=pack(0.5 * (Y_pred + Y_pred.T)),
        pos_m=pos,
        airspeed_mps=np.asarray(airspeed_mps, dtype=np.float64).reshape(-1),
        wind_mps=np.array([scenario.wind.vn_mps, scenario.wind.ve_mps]),
        # With missed detections each receiver's information is its expectation,
        # p_detect I_i (detection_scaled_information): exactly 1 / var with p_detect = 1.
        inv_var_range=scenario.radar.p_detect / scenario.radar.range_var_m2,
        inv_var_rate=scenario.radar.p_detect / scenario.radar.range_rate_var_m2ps2,
        horizon=n,
        weights=np.asarray(scenario.planner.trace_weights, dtype=np.float64),
        x_horizon=x_h,
        A_inv_powers=A_inv_pows,
    )


def uav_information(problem: Problem, headings_rad: ArrayLike, uav: ArrayLike | None = None) -> F64:
    """Packed information each receiver contributes for its candidate heading.

    Parameters
    ----------
    problem : Problem
    headings_rad : array_like, shape (..., M)
        Candidate headings of receivers ``uav`` (default: all N, so M = N).
    uav : array_like of int, shape (M,), optional
        Which receivers the last axis refers to.

    Returns
    -------
    ndarray, shape (..., M, 10)
        Packed :math:`I_i(\\psi_i)` for the trace / entropy costs (at k+1), or the
        receiver's term of :math:`\\mathcal{J}_{k+n,k}` for the info cost.
    """
    psi = np.asarray(headings_rad, dtype=np.float64)
    idx = np.arange(problem.n_uav) if uav is None else np.asarray(uav)
    V = problem.airspeed_mps[idx]
    vel = np.stack([V * np.cos(psi), V * np.sin(psi)], axis=-1) + problem.wind_mps
    p0 = problem.pos_m[idx]
    total: F64 | None = None
    for j in range(problem.horizon):
        pos = p0 + (j + 1) * problem.dt_s * vel
        g, h = measurement.jacobian_rows(problem.x_horizon[j], pos, vel)
        if problem.cost == "info":
            # Refer the information to time k: rows times A^{-(j+1)}.
            Ai = problem.A_inv_powers[j]
            g = g @ Ai
            h = h @ Ai
        term = (
            problem.inv_var_range * g[..., PACK_I] * g[..., PACK_J]
            + problem.inv_var_rate * h[..., PACK_I] * h[..., PACK_J]
        )
        total = term if total is None else total + term
    assert total is not None
    return total


def detection_scaled_information(info_packed: ArrayLike, p_detect: ArrayLike) -> F64:
    r"""Each receiver's expected information when it detects with probability ``p_detect``.

    The planner's criterion with missed detections is that of the expected posterior
    information (the modified Riccati recursion of Kalman filtering with intermittent
    observations):

    .. math::

        E[P_{k+1|k+1}^{-1}] = P_{k+1|k}^{-1} + \sum_i P_{D,i}\, I_i(\psi_i),

    so each receiver's information :math:`I_i` (:func:`uav_information`) is scaled by its
    :math:`P_{D,i}`. :func:`make_problem` folds the scenario's ``[radar] p_detect`` into
    ``inv_var_range`` and ``inv_var_rate`` (the same product, computed once per decision;
    exactly today's numbers at ``p_detect = 1``). Clutter is left out: PDA's further
    information-reduction factor depends on the clutter in the gate, which at the
    scenario's densities (a few hundredths of a false alarm per gate) is within a few
    percent of 1.

    Parameters
    ----------
    info_packed : array_like, shape (..., M, 10)
        Packed per-receiver information.
    p_detect : array_like, shape (M,) or scalar
        Detection probability of each receiver.

    Returns
    -------
    ndarray, shape (..., M, 10)
    """
    info = np.asarray(info_packed, dtype=np.float64)
    pd = np.asarray(p_detect, dtype=np.float64)
    out: F64 = info * pd[..., None] if pd.ndim else info * pd
    return out


def objective_from_information_t(problem: Problem, info_t: F64) -> F64:
    """Objective from summed packed information given component-first, (10, ...) -> (...)."""
    if problem.cost == "info":
        return -spd4_logdet_t(info_t)
    Y = info_t + problem.Y_pred_packed.reshape((10,) + (1,) * (info_t.ndim - 1))
    if problem.cost == "trace":
        d = spd4_inverse_diag_t(Y)
        return np.asarray(np.tensordot(problem.weights, d, axes=1), dtype=np.float64)
    # entropy: 1/2 log((2 pi e)^4 det P) = 1/2 (4 log(2 pi e) - log det Y)
    return 0.5 * (4.0 * _LOG_2PIE - spd4_logdet_t(Y))


def objective_from_information(problem: Problem, info_packed: F64) -> F64:
    """Objective (always minimised) from the summed packed information (..., 10)."""
    return objective_from_information_t(problem, np.moveaxis(info_packed, -1, 0))


def uav_factors(problem: Problem, headings_rad: ArrayLike, uav: int) -> F64:
    """Square-root factors ``U = [g / sigma_r, h / sigma_rdot]`` of one receiver's information.

    ``I(psi) = U U^T``; shape (G, 4, 2) for G candidate headings. For the info cost
    (horizon 1 only) the rows are referred to time k (times ``A^{-1}``).
    """
    if problem.cost == "info" and problem.horizon != 1:
        raise ValueError("factors of the info cost exist for horizon 1 only")
    psi = np.asarray(headings_rad, dtype=np.float64)
    V = problem.airspeed_mps[uav]
    vel = np.stack([V * np.cos(psi), V * np.sin(psi)], axis=-1) + problem.wind_mps
    pos = problem.pos_m[uav] + problem.dt_s * vel
    g, h = measurement.jacobian_rows(problem.x_pred, pos[:, None, :], vel[:, None, :])
    if problem.cost == "info":
        g = g @ problem.A_inv_powers[0]
        h = h @ problem.A_inv_powers[0]
    return np.stack(
        [g[:, 0] * math.sqrt(problem.inv_var_range), h[:, 0] * math.sqrt(problem.inv_var_rate)],
        axis=-1,
    )


_ROW_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))


def info_logdet_pairs(U1: F64, U2: F64) -> F64:
    r"""``log det(U1 U1^T + U2 U2^T)`` for every pair of two receivers' candidates.

    With two receivers the received information is :math:`M M^T`, :math:`M = [U_1\ U_2]`
    (4 x 4), so :math:`\log\det = 2 \log|\det M|`; Laplace expansion of
    :math:`\det M` by complementary 2 x 2 minors makes all G1 x G2 pairs one
    matrix product.

    Parameters
    ----------
    U1, U2 : ndarray, shapes (G1, 4, 2) and (G2, 4, 2)

    Returns
    -------
    ndarray, shape (G1, G2); ``-inf`` where singular.
    """

    def minors(U: F64) -> F64:
        return np.stack(
            [U[:, r, 0] * U[:, q, 1] - U[:, q, 0] * U[:, r, 1] for r, q in _ROW_PAIRS], axis=-1
        )

    m1, m2 = minors(U1), minors(U2)
    # Complement of pair (r, q) and the sign of the permutation (r, q, complement).
    comp = [5, 4, 3, 2, 1, 0]
    sign = np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0])
    det = m1 @ (m2[:, comp] * sign).T
    with np.errstate(divide="ignore"):
        return np.asarray(2.0 * np.log(np.abs(det)), dtype=np.float64)


def packed_quadratic_coeffs(U: F64) -> F64:
    """Coefficients c with ``(U^T M U)_{kl} = sum_q M_packed[q] c[(k, l), q]``.

    U has shape (G, 4, 2); returns (3, 10, G) for (k, l) in (00, 01, 11).
    """
    G = U.shape[0]
    out = np.empty((3, 10, G))
    for q, (i, j) in enumerate(zip(PACK_I, PACK_J, strict=True)):
        for c, (k, l) in enumerate(((0, 0), (0, 1), (1, 1))):
            v = U[:, i, k] * U[:, j, l]
            if i != j:
                v = v + U[:, j, k] * U[:, i, l]
            out[c, q] = v
    return out


def objective_rank2_last(
    problem: Problem, prefix_info_t: F64, U_last: F64, coeffs: F64 | None = None
) -> F64:
    r"""Objective of every (prefix, last-receiver heading) pair by a rank-2 update.

    With ``C = Y_pred + sum of the prefix receivers' information`` and the last
    receiver's factor ``U`` (``I = U U^T``), the determinant lemma and Woodbury give

    .. math::

        \log\det(C + U U^T) = \log\det C + \log\det(I_2 + U^T C^{-1} U)

        \mathrm{tr}\,W (C + U U^T)^{-1} = \mathrm{tr}\,W C^{-1}
            - \mathrm{tr}\big[(I_2 + U^T C^{-1} U)^{-1} U^T C^{-1} W C^{-1} U\big]

    so the inner loop over the last receiver's G headings is one matrix product
    and a few 2x2 operations. Trace and entropy costs only.

    Parameters
    ----------
    prefix_info_t : ndarray, shape (10, P)
        Summed packed information of the other receivers, component-first.
    U_last : ndarray, shape (G, 4, 2)
        From :func:`uav_factors`.
    coeffs : ndarray, shape (3, 10, G), optional
        ``packed_quadratic_coeffs(U_last)``, to reuse across chunks of prefixes.

    Returns
    -------
    ndarray, shape (P, G)
    """
    C = prefix_info_t + problem.Y_pred_packed[:, None]
    Cinv, logdetC = spd4_inverse_t(C)  # (10, P), (P,)
    if coeffs is None:
        coeffs = packed_quadratic_coeffs(U_last)  # (3, 10, G)
    CinvT = Cinv.T  # (P, 10)
    # Components of W = U^T C^{-1} U as contiguous (P, G) arrays; the arithmetic below
    # runs in place because this is the inner loop of the brute-force search.
    w00 = CinvT @ coeffs[0]
    w01 = CinvT @ coeffs[1]
    w11 = CinvT @ coeffs[2]
    w00 += 1.0
    w11 += 1.0
    det2 = w00 * w11
    tmp = w01 * w01
    det2 -= tmp
    bad_prefix = ~np.isfinite(logdetC)
    if problem.cost == "entropy":
        with np.errstate(invalid="ignore", divide="ignore"):
            np.log(det2, out=det2)
        det2 += logdetC[:, None]  # log det (C + U U^T)
        det2 *= -0.5
        det2 += 2.0 * _LOG_2PIE
        out = det2
    else:
        Cm = unpack(CinvT)  # (P, 4, 4)
        Wt = problem.weights
        CWCT = pack(np.einsum("pij,j,pjk->pik", Cm, Wt, Cm))  # (P, 10)
        num = w11
        num *= CWCT @ coeffs[0]
        np.multiply(w01, CWCT @ coeffs[1], out=tmp)
        tmp *= 2.0
        num -= tmp
        np.multiply(w00, CWCT @ coeffs[2], out=tmp)
        num += tmp
        with np.errstate(invalid="ignore", divide="ignore"):
            num /= det2
        tr_c = np.einsum("j,pj->p", Wt, np.diagonal(Cm, axis1=1, axis2=2))
        np.subtract(tr_c[:, None], num, out=num)
        out = num
    out[np.isnan(out)] = np.inf
    if bad_prefix.any():
        out[bad_prefix] = np.inf
    result: F64 = out
    return result


def objective(problem: Problem, headings_rad: ArrayLike) -> F64:
    """Objective for candidate heading vectors (..., N) -> (...)."""
    info = uav_information(problem, headings_rad).sum(axis=-2)
    return objective_from_information(problem, info)


def evaluate(problem: Problem, headings_rad: ArrayLike) -> F64:
    """The criterion's natural value (trace, log-det, entropy) for candidates (..., N)."""
    return SENSE[problem.cost] * objective(problem, headings_rad)

