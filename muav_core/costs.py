r"""The three planning criteria of paper section III, batched over candidate headings.

Every function is pure and vectorised: candidates are arrays of heading vectors
with shape (K, N) (or any leading shape), and no Python loop runs over them.

Set-up, shared by all costs (issue 2 item 4, paper eq. 16 plus wind). From the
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
        l00, l10, l20, l30, l11, l21, l31, l22, l32, l33 = _spd4_cholesky(pt)
        m00, m11, m22, m33 = 1.0 / l00, 1.0 / l11, 1.0 / l22, 1.0 / l33
        m10 = -l10 * m00 * m11
        m21 = -l21 * m11 * m22
        m20 = -(l20 * m00 + l21 * m10) * m22
        m32 = -l32 * m22 * m33
        m31 = -(l31 * m11 + l32 * m21) * m33
        m30 = -(l30 * m00 + l31 * m10 + l32 * m20) * m33
        d = np.stack(
            [
                m00 * m00 + m10 * m10 + m20 * m20 + m30 * m30,
                m11 * m11 + m21 * m21 + m31 * m31,
                m22 * m22 + m32 * m32,
                m33 * m33,
            ]
        )
    return np.asarray(np.where(np.isfinite(d).all(axis=0), d, np.inf), dtype=np.float64)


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
        inv_var_range=1.0 / scenario.radar.range_var_m2,
        inv_var_rate=1.0 / scenario.radar.range_rate_var_m2ps2,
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


def objective(problem: Problem, headings_rad: ArrayLike) -> F64:
    """Objective for candidate heading vectors (..., N) -> (...)."""
    info = uav_information(problem, headings_rad).sum(axis=-2)
    return objective_from_information(problem, info)


def evaluate(problem: Problem, headings_rad: ArrayLike) -> F64:
    """The criterion's natural value (trace, log-det, entropy) for candidates (..., N)."""
    return SENSE[problem.cost] * objective(problem, headings_rad)


def posterior_covariance(problem: Problem, headings_rad: ArrayLike) -> F64:
    """Predicted posterior ``P_{k+1|k+1}`` (..., 4, 4) for candidates (..., N) (eq. 12)."""
    if problem.cost == "info":
        raise ValueError("the info cost has no posterior covariance")
    info = uav_information(problem, headings_rad).sum(axis=-2)
    return np.asarray(np.linalg.inv(unpack(info + problem.Y_pred_packed)), dtype=np.float64)
