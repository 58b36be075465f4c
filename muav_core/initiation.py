r"""Single-epoch track initiation from bistatic range / range rate: every state an epoch allows.

When a track has to be found from the measurements alone (no prior, a stale prior after
a restart, a lost track), :func:`solutions` solves the epoch's measurements directly and
returns every state consistent with them; :mod:`muav_core.trackmanager` makes each one a
hypothesis.

Position. With the transmitter at the origin of the local frame and receiver :math:`i`
at :math:`p_i`, each bistatic range :math:`r_i = \lVert s \rVert + \lVert s - p_i \rVert`
puts the target on an ellipse with foci :math:`0` and :math:`p_i`. Two ellipses meet in
up to four points. The misfit, with a weak prior :math:`(\bar s, \bar P_{ss})` that only
keeps the problem well posed,

.. math::

    J(s) = \sum_i \frac{(r_i - \lVert s \rVert - \lVert s - p_i \rVert)^2}{\sigma_{r,i}^2}
         + (s - \bar s)^T \bar P_{ss}^{-1} (s - \bar s)

is evaluated on a coarse grid over the region the target can be in
(:func:`search_box`); the best local minima of the grid are refined by damped
Gauss-Newton (Levenberg-Marquardt) on :math:`J`; each then gets its velocity and the
joint refinement below, and every one whose residual passes a chi-square test is a
solution.

Velocity. Given :math:`s`, the range rates are linear in :math:`v`:

.. math::

    \dot r_i = (e_b + e_i)^T v - e_i^T u_i, \qquad
    e_b = s / \lVert s \rVert,\; e_i = (s - p_i) / \lVert s - p_i \rVert,

solved by weighted least squares with the weak prior's velocity information
:math:`\bar P_{vv}^{-1}` added (so two parallel bisectors never make it singular).

Joint refinement and covariance. A few Gauss-Newton steps on the full state then
minimise all residuals (ranges and rates) plus the full prior term
:math:`(x - \bar x)^T \bar P^{-1} (x - \bar x)`, accepted only while they lower it, and the
covariance is the inverse Fisher information at the solution,

.. math::

    P = \left(H^T R^{-1} H + \bar P^{-1}\right)^{-1},

with :math:`H` the stacked Jacobian of :mod:`muav_core.measurement` (never singular thanks
to the prior information). Everything is pure numpy; no clock is read.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
from numpy.typing import ArrayLike, NDArray

from muav_core import measurement
from muav_core.types import RadarMeasurement

F64 = NDArray[np.float64]

MAX_HALF_EXTENT_M = 20_000.0
"""The search region never reaches further than this from the base (per axis) [m]."""


def _inv_spd(a: F64) -> F64 | None:
    """Inverse of a symmetric positive-definite matrix, or None if it is not one."""
    if not np.all(np.isfinite(a)):
        return None
    try:
        c = np.linalg.cholesky(0.5 * (a + a.T))
    except np.linalg.LinAlgError:
        return None
    ci = np.linalg.inv(c)
    out: F64 = ci.T @ ci
    return out if np.all(np.isfinite(out)) else None


def range_cost(
    s: ArrayLike, r: F64, rx_pos: F64, w_r: F64, prior_s: F64, info_ss: F64
) -> F64:
    r"""The position cost :math:`J(s)` of the module docstring, batched over ``s``.

    Parameters
    ----------
    s : array_like, shape (..., 2)
        Candidate target positions [m].
    r : ndarray, shape (N,)
        Measured bistatic ranges [m].
    rx_pos : ndarray, shape (N, 2)
        Receiver positions [m].
    w_r : ndarray, shape (N,)
        Range weights :math:`1 / \sigma_{r,i}^2`.
    prior_s, info_ss : ndarray, shapes (2,), (2, 2)
        Prior position mean and information :math:`\bar P_{ss}^{-1}`.

    Returns
    -------
    ndarray, shape (...)
    """
    sa = np.asarray(s, dtype=np.float64)
    sn, se = sa[..., 0, None], sa[..., 1, None]
    rb = np.hypot(sn, se)
    ri = np.hypot(sn - rx_pos[:, 0], se - rx_pos[:, 1])
    res = r - rb - ri
    d = sa - prior_s
    prior = np.einsum("...i,ij,...j->...", d, info_ss, d)
    out: F64 = np.sum(w_r * res * res, axis=-1) + prior
    return out


def _grid_minima(cost: F64, k: int) -> list[tuple[int, int]]:
    """Indices of the ``k`` lowest local minima (3x3 neighbourhood) of a 2-D grid."""
    pad = np.pad(cost, 1, mode="constant", constant_values=np.inf)
    centre = pad[1:-1, 1:-1]
    is_min = np.ones(cost.shape, dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                nb = pad[1 + di : pad.shape[0] - 1 + di, 1 + dj : pad.shape[1] - 1 + dj]
                is_min &= centre <= nb
    idx = np.flatnonzero(is_min & np.isfinite(cost))
    if idx.size == 0:
        idx = np.array([int(np.argmin(cost))])
    best = idx[np.argsort(cost.ravel()[idx])[:k]]
    return [(int(i), int(j)) for i, j in zip(*np.unravel_index(best, cost.shape), strict=True)]


def _refine_position(
    s0: F64, r: F64, rx_pos: F64, w_r: F64, prior_s: F64, info_ss: F64, iters: int = 30
) -> tuple[F64, float]:
    """Levenberg-Marquardt on :math:`J(s)` from ``s0``; returns (s, J(s))."""
    s = s0.astype(np.float64).copy()
    j = float(range_cost(s, r, rx_pos, w_r, prior_s, info_ss))
    lam = 1e-3
    zero_v = np.zeros((rx_pos.shape[0], 2))
    for _ in range(iters):
        g, _h = measurement.jacobian_rows(np.array([s[0], s[1], 0.0, 0.0]), rx_pos, zero_v)
        gs = g[:, :2]
        r_hat, _ = measurement.predict(np.array([s[0], s[1], 0.0, 0.0]), rx_pos, zero_v)
        res = r - r_hat
        a = gs.T @ (w_r[:, None] * gs) + info_ss
        b = gs.T @ (w_r * res) - info_ss @ (s - prior_s)
        improved = False
        for _try in range(10):
            try:
                step = np.linalg.solve(a + lam * np.diag(np.diag(a)), b)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            s_new = s + step
            j_new = float(range_cost(s_new, r, rx_pos, w_r, prior_s, info_ss))
            if np.isfinite(j_new) and j_new <= j:
                s, lam = s_new, max(lam / 10.0, 1e-9)
                improved = j - j_new > 1e-12 * max(j, 1.0)
                j = j_new
                break
            lam *= 10.0
        if not improved:
            break
    return s, j


def _velocity(
    s: F64,
    rdot: F64,
    rx_pos: F64,
    rx_vel: F64,
    w_d: F64,
    prior_v: F64,
    info_vv: F64,
) -> F64 | None:
    """Weighted linear least squares for ``v`` given ``s`` (module docstring)."""
    eb = s / max(float(np.hypot(s[0], s[1])), measurement.MIN_RANGE_M)
    d = s - rx_pos
    ei = d / np.maximum(np.hypot(d[:, 0], d[:, 1]), measurement.MIN_RANGE_M)[:, None]
    a = eb + ei  # (N, 2)
    y = rdot + np.einsum("ij,ij->i", ei, rx_vel)
    info = a.T @ (w_d[:, None] * a) + info_vv
    try:
        v: F64 = np.linalg.solve(info, a.T @ (w_d * y) + info_vv @ prior_v)
    except np.linalg.LinAlgError:
        return None
    return v if np.all(np.isfinite(v)) else None


def _full_cost(x: F64, z: F64, pos: F64, vel: F64, w: F64, prior_x: F64, info: F64) -> float:
    res = z - measurement.measure(x, pos, vel)
    d = x - prior_x
    return float(np.sum(w * res * res) + d @ info @ d)


def _joint_refine(
    x: F64, z: F64, pos: F64, vel: F64, w: F64, px: F64, info: F64
) -> tuple[F64, float]:
    """Gauss-Newton on every residual plus the full prior, while it lowers the cost."""
    jx = _full_cost(x, z, pos, vel, w, px, info)
    for _ in range(10):
        H = measurement.jacobian(x, pos, vel)
        res = z - measurement.measure(x, pos, vel)
        a = H.T @ (w[:, None] * H) + info
        try:
            x_new = x + np.linalg.solve(a, H.T @ (w * res) - info @ (x - px))
        except np.linalg.LinAlgError:
            break
        j_new = _full_cost(x_new, z, pos, vel, w, px, info)
        if not (np.isfinite(j_new) and j_new < jx):
            break
        done = jx - j_new <= 1e-10 * max(jx, 1.0)
        x, jx = x_new, j_new
        if done:
            break
    return x, jx


@dataclass(frozen=True)
class _Epoch:
    """One epoch's first measurement of each receiver, as arrays (N receivers)."""

    pos: F64  # (N, 2) receiver positions [m]
    vel: F64  # (N, 2) receiver ground velocities [m/s]
    r: F64  # bistatic ranges [m]
    rdot: F64  # bistatic range rates [m/s]
    w_r: F64  # 1 / range variance
    w_d: F64  # 1 / range-rate variance


def _epoch(measurements: Sequence[RadarMeasurement]) -> _Epoch | None:
    """The epoch's arrays; None with fewer than two receivers or a non-finite or
    non-positive noise value."""
    seen: set[int] = set()
    ms: list[RadarMeasurement] = []
    for m in measurements:
        if m.receiver_id not in seen:
            seen.add(m.receiver_id)
            ms.append(m)
    if len(ms) < 2:
        return None
    cols = np.array([(m.rx_north_m, m.rx_east_m, m.rx_vn_mps, m.rx_ve_mps, m.range_m,
                      m.range_rate_mps, m.range_std_m, m.range_rate_std_mps) for m in ms],
                    dtype=np.float64)  # fmt: skip
    sr, sd = cols[:, 6], cols[:, 7]
    if not np.all(np.isfinite(cols)) or np.any(sr <= 0) or np.any(sd <= 0):
        return None
    return _Epoch(pos=cols[:, 0:2].copy(), vel=cols[:, 2:4].copy(), r=cols[:, 4].copy(),
                  rdot=cols[:, 5].copy(), w_r=1.0 / (sr * sr), w_d=1.0 / (sd * sd))


_EXACT_MAX_DOF = 200


def _chi2_sf_even(x: float, dof: int) -> float:
    """``P(chi2_dof > x)`` for an even ``dof``: the Poisson sum ``P(Poisson(x/2) < dof/2)``."""
    lam = 0.5 * x
    if lam <= 0.0:
        return 1.0
    logs = [-lam + j * math.log(lam) - math.lgamma(j + 1) for j in range(dof // 2)]
    top = max(logs)
    return math.exp(top) * math.fsum(math.exp(v - top) for v in logs)


@functools.lru_cache(maxsize=4096)
def chi2_quantile(dof: int, probability: float) -> float:
    r"""Chi-square quantile: exact for an even ``dof`` up to 200, else Wilson-Hilferty.

    Every test of muav's has an even number of degrees of freedom (2 per receiver). There
    the survival function is a finite Poisson sum, :math:`P(\chi^2_{2n} > x) =
    e^{-x/2} \sum_{j<n} (x/2)^j / j!`, and the quantile is found by bisection. Above
    200 degrees of freedom, and for an odd number,

    .. math:: \chi^2_k(p) \approx k \left(1 - \frac{2}{9k} + z_p \sqrt{\frac{2}{9k}}\right)^3

    with :math:`z_p` the standard normal quantile (within 0.2% there). Cached: the
    integrity test asks for the same few values every epoch.
    """
    if dof <= 0:
        return 0.0
    if probability >= 1.0:
        return math.inf
    if dof == 2:
        return -2.0 * math.log1p(-probability)
    z = NormalDist().inv_cdf(probability)
    a = 2.0 / (9.0 * dof)
    approx = float(dof * max(1.0 - a + z * math.sqrt(a), 0.0) ** 3)
    if dof % 2 or dof > _EXACT_MAX_DOF:
        return approx
    tail = 1.0 - probability
    lo, hi = 0.0, max(2.0 * approx, 1.0)
    while _chi2_sf_even(hi, dof) > tail:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if _chi2_sf_even(mid, dof) > tail:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-9 * hi:
            break
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class Solution:
    r"""One state consistent with an epoch: ``x``, its covariance ``P`` and fit ``chi2``.

    ``chi2`` is the measurements' own residual :math:`\sum_i w_i (z_i - h_i(x))^2`,
    without the prior's term.
    """

    x: F64
    P: F64
    chi2: float


GRID_RECEIVERS = 4
"""The coarse grid of :func:`solutions` scores the first this many receivers (a team of 250
would cost 60 times more for the same minima)."""

SOLUTION_PROBABILITY = 0.9999
"""A solution is kept while its residual chi-square is under this quantile (2N dof)."""


def search_box(
    measurements: Sequence[RadarMeasurement], area_m: Sequence[float] | None = None
) -> tuple[F64, F64]:
    r"""Centre and half-widths (north, east) of the region a target can be in [m].

    With ``area_m = (n_min, n_max, e_min, e_max)`` that box. Otherwise the box that
    holds every point the bistatic ranges allow: :math:`r_i = \lVert s \rVert +
    \lVert s - p_i \rVert \ge 2 \lVert s \rVert - \lVert p_i \rVert`, so
    :math:`\lVert s \rVert \le \min_i (r_i + \lVert p_i \rVert) / 2` around the base,
    capped at :data:`MAX_HALF_EXTENT_M`.
    """
    if area_m is not None:
        n0, n1, e0, e1 = (float(v) for v in area_m)
        return np.array([(n0 + n1) / 2, (e0 + e1) / 2]), np.array([(n1 - n0) / 2, (e1 - e0) / 2])
    bound = min(
        (m.range_m + math.hypot(m.rx_north_m, m.rx_east_m)) / 2.0 for m in measurements
    )
    half = min(max(bound, 1.0), MAX_HALF_EXTENT_M)
    return np.zeros(2), np.array([half, half])


def solutions(
    measurements: Sequence[RadarMeasurement],
    centre_m: ArrayLike,
    half_m: ArrayLike,
    speed_std_mps: float,
    *,
    grid_n: int = 201,
    n_starts: int = 24,
    probability: float = SOLUTION_PROBABILITY,
) -> list[Solution]:
    """Every state the epoch's measurements allow within a box (multi-hypothesis initiation).

    The position cost :math:`J(s)` of the module docstring is searched on a
    ``grid_n`` x ``grid_n`` grid over ``centre_m +- half_m``, with a prior so weak it
    only keeps the problem well posed (position std: the box's half-width; velocity
    zero with std ``speed_std_mps``). The ``n_starts`` best grid minima are refined
    (position, velocity, joint) as in :func:`initiate`; every refined state whose
    residual chi-square is within the ``probability`` quantile of 2N degrees of
    freedom is a solution. Solutions closer than 3 of their own standard deviations
    (Mahalanobis, position) are one. With two receivers there are as many measurements
    as unknowns, and the ellipse intersections give two (sometimes four) exact
    solutions: the truth and its mirror images.

    Returns
    -------
    list of Solution
        Best fit first; empty with fewer than two receivers or no consistent state.
    """
    ep = _epoch(measurements)
    c = np.asarray(centre_m, dtype=np.float64).reshape(2)
    h = np.maximum(np.asarray(half_m, dtype=np.float64).reshape(2), 1.0)
    if ep is None or not np.all(np.isfinite(np.concatenate([c, h]))):
        return []
    pos, vel, r, rdot, w_r, w_d = ep.pos, ep.vel, ep.r, ep.rdot, ep.w_r, ep.w_d
    n_rx = r.size
    px = np.array([c[0], c[1], 0.0, 0.0])
    info = np.diag(1.0 / np.array([h[0], h[1], speed_std_mps, speed_std_mps]) ** 2)
    info_ss, info_vv = info[:2, :2], info[2:, 2:]
    gn = np.linspace(c[0] - h[0], c[0] + h[0], grid_n)
    ge = np.linspace(c[1] - h[1], c[1] + h[1], grid_n)
    grid = np.stack(np.meshgrid(gn, ge, indexing="ij"), axis=-1)
    # The grid needs only a few receivers to show where the ellipses meet (with three the
    # meeting point is unique); every receiver enters the refinement and the test below.
    g = slice(0, min(n_rx, GRID_RECEIVERS))
    cost = range_cost(grid, r[g], pos[g], w_r[g], px[:2], info_ss)
    z = np.concatenate([r, rdot])
    w = np.concatenate([w_r, w_d])
    limit = chi2_quantile(2 * n_rx, probability)
    found: list[Solution] = []
    for i, j in _grid_minima(cost, n_starts):
        s, _jv = _refine_position(grid[i, j], r, pos, w_r, px[:2], info_ss)
        v = _velocity(s, rdot, pos, vel, w_d, px[2:], info_vv)
        if v is None:
            continue
        x, _jx = _joint_refine(np.concatenate([s, v]), z, pos, vel, w, px, info)
        res = z - measurement.measure(x, pos, vel)
        chi2 = float(np.sum(w * res * res))
        if not (np.all(np.isfinite(x)) and chi2 <= limit):
            continue
        H = measurement.jacobian(x, pos, vel)
        P = _inv_spd(H.T @ (w[:, None] * H) + info)
        if P is None:
            continue
        sol = Solution(x=x, P=0.5 * (P + P.T), chi2=chi2)
        same = False
        for k, other in enumerate(found):
            d = sol.x[:2] - other.x[:2]
            info_pos = _inv_spd(sol.P[:2, :2] + other.P[:2, :2])
            if info_pos is not None and float(d @ info_pos @ d) < 9.0:
                same = True
                if sol.chi2 < other.chi2:
                    found[k] = sol
                break
        if not same:
            found.append(sol)
    return sorted(found, key=lambda s_: s_.chi2)
