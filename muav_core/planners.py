r"""Heading planners: ``brute`` (reference), ``ml`` (the paper's), ``straight``, ``guarded``.

All planners are pure functions of one decision: the posterior, the team's
state and the scenario. Each returns commanded headings for the next step and
the criterion value of that command. All plan within each aircraft's one-step
reach: a maximum change of heading per step relative to its current heading,
``Team.max_turn_rad`` (per aircraft, from its speed and turn limits: see
:class:`TurnLimit`) and ``planner.max_turn_deg`` (one for all), whichever is
smaller; without either the reach is the whole circle (the paper's set-up).
docs/planner-reach.md describes the reach model.

``brute``
    Exhaustive joint grid over all N headings (``grid_step_deg``, default 1 deg),
    evaluated in chunks of ``chunk_candidates`` so memory stays bounded; a grid
    larger than ``max_candidates`` is refused with :class:`PlannerError`. Ties go
    to the first grid point. The reference the fast planners are tested against.
``ml``
    Paper section IV. For each aircraft i, with every other aircraft held at its
    previous commanded heading (its initial heading at the first step), sample
    the objective at :math:`t_j = 2\pi j / m` (eq. 17, m = ``ml_samples`` = 4),
    fit :math:`J(\psi_i) = \alpha\cos(\psi_i + \theta) + \beta` by

    .. math:: \hat\theta = \operatorname{atan2}\Big(-\sum_j J_j \sin t_j,\ \sum_j J_j \cos t_j\Big)

    and command the minimiser :math:`\psi_i = \pi - \hat\theta` (eq. 16-17; the objective
    is always minimised, so ``info`` -- maximised -- uses its negation, which is
    the paper's maximiser :math:`-\hat\theta`; for ``info`` the fitted samples
    are the paper's :math:`\det\mathcal{J}` itself, eq. 13). Samples are referred to their
    mean first (the cost varies by well under 1% over a turn). Within a reach
    :math:`|\psi_i - \psi_i^{now}| \le r_i` the constrained minimiser of the
    fitted sinusoid is still closed-form: the unconstrained minimiser if it lies on
    the arc, otherwise the end of the arc nearer to it (the fitted sinusoid grows
    monotonically with the angular distance from its minimiser), i.e. the clip of
    ``wrap(psi - psi_now)`` to ``[-r_i, r_i]``. A flat fit keeps the previous
    command (clipped the same way).
``straight``
    Hold the current heading: the no-control baseline.
``guarded``
    Our design, to remove the degenerate-geometry failures of ``ml`` (paper:
    12% of random scenarios, where :math:`H^T H` is near rank-deficient and the
    cost is far from a separable sinusoid). **Rule:** start from the ML command;
    then, for up to ``guarded_rounds`` rounds, evaluate the *true joint*
    objective for every single-aircraft change to each heading of a per-aircraft
    grid (``guarded_grid_deg``, plus +-1 and +-0.25 grid steps around the current
    choice), and move to the better of (a) all aircraft taking their individually
    best heading at once and (b) the single best one-aircraft change, only if it
    lowers the joint objective; stop when neither does. Then search every *pair*
    of aircraft jointly on a coarse grid (``guarded_pair_grid_deg``, default
    30 deg; the others at the refined command): single-aircraft moves cannot
    leave a mode in which two aircraft would have to turn at once, such as the
    two swapping sides of the target, where each change alone is worse. If the
    best pair candidate lies in another mode (a heading more than one pair-grid
    step from the refined command), refine it the same way. Finally keep
    whichever of {refined command(s), previous command} has the lowest joint
    objective (the refined command is never worse than the ML command it started
    from). So ``guarded`` is never worse than ``ml`` on the planning criterion,
    costs O(rounds * N * grid + N^2 / 2 * pair_grid^2) evaluations (the pair
    search is skipped above ``guarded_pair_max_candidates``, so at N = 64 it is
    the refinement alone), and is invariant to the order of the aircraft up to
    exact ties (it never sweeps in index order).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from muav_core import costs, vehicle
from muav_core.config import PLANNERS, PlannerConfig, Scenario
from muav_core.geometry import TWO_PI, wrap_pi
from muav_core.types import RadarMeasurement, TargetEstimate

F64 = NDArray[np.float64]


class PlannerError(ValueError):
    """A planner cannot run as configured (e.g. a brute-force grid that is too large)."""


@dataclass(frozen=True)
class Team:
    """The aircraft side of one decision; arrays of length N in ``receiver_ids`` order.

    Attributes
    ----------
    receiver_ids : tuple of int
    pos_m : ndarray, shape (N, 2)
        Positions at the decision [m].
    heading_rad : ndarray, shape (N,)
        Current headings [rad].
    airspeed_mps : ndarray, shape (N,)
    prev_cmd_rad : ndarray, shape (N,)
        Previous commanded headings (initial headings at the first step).
    max_turn_rad : ndarray, shape (N,), or None
        Each aircraft's one-step reach: the largest heading change it can make
        before the next decision [rad]; NaN, inf or >= pi is unlimited. None:
        every aircraft unlimited (``planner.max_turn_deg`` still applies).
    """

    receiver_ids: tuple[int, ...]
    pos_m: F64
    heading_rad: F64
    airspeed_mps: F64
    prev_cmd_rad: F64
    max_turn_rad: F64 | None = None

    @classmethod
    def from_measurements(
        cls,
        measurements: list[RadarMeasurement] | tuple[RadarMeasurement, ...],
        prev_cmd_rad: ArrayLike,
        wind_n_mps: float,
        wind_e_mps: float,
        turn_limits: Sequence[TurnLimit | None] | None = None,
        dt_s: float = 1.0,
    ) -> Team:
        """The team as its measurements describe it (receiver state at the epoch).

        Heading and airspeed come from the receiver's ground velocity less the
        wind: ``V [cos psi, sin psi] = u - w``. ``turn_limits`` (one per
        measurement, None = unlimited) give each aircraft's reach over ``dt_s``
        at that airspeed (:meth:`TurnLimit.max_turn_rad`).
        """
        air_n = np.array([m.rx_vn_mps - wind_n_mps for m in measurements])
        air_e = np.array([m.rx_ve_mps - wind_e_mps for m in measurements])
        speed = np.hypot(air_n, air_e)
        reach = None
        if turn_limits is not None and any(t is not None for t in turn_limits):
            reach = np.array(
                [
                    math.inf if t is None else t.max_turn_rad(float(v), dt_s)
                    for t, v in zip(turn_limits, speed, strict=True)
                ],
                dtype=np.float64,
            )
        return cls(
            receiver_ids=tuple(m.receiver_id for m in measurements),
            pos_m=np.array([[m.rx_north_m, m.rx_east_m] for m in measurements]).reshape(-1, 2),
            heading_rad=np.arctan2(air_e, air_n),
            airspeed_mps=speed,
            prev_cmd_rad=np.asarray(prev_cmd_rad, dtype=np.float64).reshape(-1),
            max_turn_rad=reach,
        )

    @property
    def n(self) -> int:
        return len(self.receiver_ids)


@dataclass(frozen=True)
class TurnLimit:
    """What bounds one aircraft's turn (a bank-limited fixed wing).

    Its steady turn rate is :func:`muav_core.vehicle.max_turn_rate_rad_s`,
    ``efficiency min(a, g tan(roll_limit)) / V``.

    Attributes
    ----------
    lateral_accel_mps2 : float
        Lateral acceleration it is allowed (the heading command's p3) [m/s^2].
    roll_limit_deg : float
        Its bank limit (ArduPlane ``ROLL_LIMIT_DEG``) [deg], in (0, 90).
    min_speed_mps : float
        The turn rate is computed at no less than this speed (e.g. the cruise
        airspeed), so a slow speed sample never promises a tighter turn [m/s].
    efficiency : float
        Fraction of the coordinated-turn rate the aircraft achieves (1: ideal).
    """

    lateral_accel_mps2: float
    roll_limit_deg: float
    min_speed_mps: float = 0.0
    efficiency: float = 1.0

    def rate_rad_s(self, speed_mps: float) -> float:
        """Largest turn rate at ``speed_mps`` (or ``min_speed_mps`` if larger) [rad/s].

        ``inf`` for a speed that is not positive: no limit the planner could use.
        """
        v = max(speed_mps, self.min_speed_mps)
        if not v > 0.0:
            return math.inf
        rate = vehicle.max_turn_rate_rad_s(
            v, self.lateral_accel_mps2, self.roll_limit_deg, self.efficiency
        )
        return max(rate, 0.0)

    def max_turn_rad(self, speed_mps: float, dt_s: float) -> float:
        """One-step reach: ``rate * dt``, bounded by pi [rad]."""
        return min(math.pi, self.rate_rad_s(speed_mps) * dt_s)


@dataclass(frozen=True)
class PlanResult:
    """Commanded headings (N,), the criterion value of that command, evaluations spent."""

    cmd_rad: F64
    cost: float
    evaluations: int


def _clamp_to_arc(psi: F64, center: F64, half_width: F64 | None) -> F64:
    """``psi`` moved onto the arc ``center +- half_width`` (the nearer end when off it).

    ``half_width`` broadcasts against ``psi``; where it is >= pi (or None) the
    heading is only wrapped.
    """
    if half_width is None:
        return np.asarray(wrap_pi(psi), dtype=np.float64)
    d = wrap_pi(psi - center)
    clamped = wrap_pi(center + np.clip(d, -half_width, half_width))
    return np.asarray(np.where(half_width >= math.pi, wrap_pi(psi), clamped), dtype=np.float64)


def reach_rad(team: Team, cfg: PlannerConfig) -> F64 | None:
    """Each aircraft's one-step reach [rad], shape (N,); None when none is limited.

    The smaller of ``team.max_turn_rad`` (NaN = unlimited) and
    ``planner.max_turn_deg``; inf where unlimited.
    """
    lim = np.full(team.n, math.inf)
    if team.max_turn_rad is not None:
        t = np.asarray(team.max_turn_rad, dtype=np.float64).reshape(-1)
        lim = np.where(np.isnan(t), math.inf, t)
    if cfg.max_turn_deg is not None:
        lim = np.minimum(lim, math.radians(cfg.max_turn_deg))
    if not np.any(lim < math.pi):
        return None
    return np.asarray(lim, dtype=np.float64)


def _per_uav_grid(team: Team, cfg: PlannerConfig, step_deg: float, offset_deg: float = 0.0) -> F64:
    """Candidate headings per aircraft, shape (N, G).

    Without a turn limit the grid is absolute, ``offset_deg + j step_deg``; an
    aircraft with a reach r < pi gets the grid ``heading + j step`` for
    ``|j step| <= r`` plus the arc's two ends (``offset_deg`` unused). Rows of
    different lengths are padded by repeating their last heading: a repeated
    candidate is never the first of equals, so it changes no result.
    """
    step = math.radians(step_deg)
    reach = reach_rad(team, cfg)
    G = max(1, int(round(360.0 / step_deg)))
    absolute = math.radians(offset_deg) + np.arange(G) * (TWO_PI / G)
    if reach is None:
        return np.asarray(wrap_pi(np.broadcast_to(absolute, (team.n, G))), dtype=np.float64)
    rows = []
    for i in range(team.n):
        turn = float(reach[i])
        if turn >= math.pi:
            rows.append(absolute)
            continue
        k = int(math.floor(turn / step + 1e-9))
        offsets = np.arange(-k, k + 1) * step
        if turn - k * step > 1e-12:  # include the exact limits
            offsets = np.concatenate([[-turn], offsets, [turn]])
        rows.append(team.heading_rad[i] + offsets)
    width = max((len(r) for r in rows), default=1)
    grid = np.stack([np.pad(r, (0, width - len(r)), mode="edge") for r in rows]).reshape(
        team.n, width
    )
    return np.asarray(wrap_pi(grid), dtype=np.float64)


def brute(problem: costs.Problem, team: Team, cfg: PlannerConfig) -> PlanResult:
    """Exhaustive joint grid search (the reference planner)."""
    grid = _per_uav_grid(team, cfg, cfg.grid_step_deg, cfg.grid_offset_deg)  # (N, G)
    N, G = grid.shape
    total = G**N
    if total > cfg.max_candidates:
        raise PlannerError(
            f"brute force grid of {G}^{N} = {total:,} candidates exceeds "
            f"planner.max_candidates = {cfg.max_candidates:,}; coarsen planner.grid_step_deg "
            f"or use the ml / guarded planner"
        )
    if problem.cost != "info":
        best_idx, best_val = _brute_rank2(problem, grid, cfg.chunk_candidates)
    elif N == 2 and problem.horizon == 1:
        obj = -costs.info_logdet_pairs(
            costs.uav_factors(problem, grid[0], 0), costs.uav_factors(problem, grid[1], 1)
        )
        best_idx = int(np.argmin(obj))
        best_val = float(obj.flat[best_idx])
    else:
        # Per-aircraft information tables, component-first: the joint information is their sum.
        tables = np.ascontiguousarray(costs.uav_information(problem, grid.T).transpose(1, 2, 0))
        best_idx, best_val = joint_grid_argmin(
            tables,
            lambda info: costs.objective_from_information_t(problem, info),
            cfg.chunk_candidates,
        )
    strides = G ** np.arange(N - 1, -1, -1)
    digits = (best_idx // strides) % G
    cmd = grid[np.arange(N), digits]
    return PlanResult(cmd_rad=cmd, cost=costs.SENSE[problem.cost] * best_val, evaluations=total)


def ml_minimiser(J: F64, fallback_rad: ArrayLike) -> F64:
    """Closed-form minimiser of a sinusoid sampled at ``t_j = 2 pi j / m`` (eq. 17).

    Parameters
    ----------
    J : ndarray, shape (m, ...)
        Objective samples at headings ``t_j``.
    fallback_rad : array_like, shape (...)
        Returned where the samples are flat or not finite.

    Returns
    -------
    ndarray, shape (...)
        ``pi - theta_ML`` wrapped to [-pi, pi), with
        ``theta_ML = atan2(-sum J sin t, sum J cos t)``.
    """
    s, c, _ = _phase_sums(J)
    theta = np.arctan2(s, c)
    flat = ~np.isfinite(J).all(axis=0) | (np.hypot(s, c) <= 1e-300)
    return np.asarray(wrap_pi(np.where(flat, fallback_rad, math.pi - theta)), dtype=np.float64)


def _phase_sums(J: F64) -> tuple[F64, F64, F64]:
    """``-sum J sin t_j``, ``sum J cos t_j`` (about the mean) and the mean, along axis 0."""
    m = J.shape[0]
    t = (np.arange(m) * (TWO_PI / m)).reshape((m,) + (1,) * (J.ndim - 1))
    mean = J.mean(axis=0, keepdims=True)
    Jr = J - mean  # refer to the mean: the variation is < 1%
    return -(Jr * np.sin(t)).sum(axis=0), (Jr * np.cos(t)).sum(axis=0), mean[0]


def sinusoid_fit(J: F64) -> tuple[F64, F64, F64]:
    """The sinusoid ``alpha cos(psi + theta) + beta`` through samples at ``t_j = 2 pi j / m``.

    The least-squares fit behind eq. 17 (what :func:`ml_minimiser` minimises in
    closed form: its minimiser is ``pi - theta``).

    Parameters
    ----------
    J : ndarray, shape (m, ...)
        Objective samples at headings ``t_j``.

    Returns
    -------
    alpha, theta, beta : ndarray, shape (...)
        Amplitude, phase [rad] and mean of the fitted sinusoid.
    """
    s, c, mean = _phase_sums(J)
    return 2.0 / J.shape[0] * np.hypot(s, c), np.arctan2(s, c), mean


def joint_grid_argmin(
    tables: F64, objective_t: Callable[[F64], F64], chunk: int
) -> tuple[int, float]:
    """Exhaustive minimum over the joint grid of additive per-aircraft terms.

    Parameters
    ----------
    tables : ndarray, shape (N, C, G)
        Per-aircraft terms (C components) for each of G grid headings; the
        joint candidate ``(d_1, ..., d_N)`` has the terms ``sum_i tables[i, :, d_i]``.
    objective_t : callable
        Maps summed terms (C, K) to K objective values.
    chunk : int
        Candidates evaluated at once (bounds memory).

    Returns
    -------
    flat_index, value : int, float
        Row-major index of the first minimal candidate and its objective.
    """
    N, _, G = tables.shape
    total = G**N
    strides = G ** np.arange(N - 1, -1, -1)
    best_val, best_idx = math.inf, 0
    for start in range(0, total, chunk):
        flat = np.arange(start, min(total, start + chunk))
        info = tables[0][:, (flat // strides[0]) % G]
        for i in range(1, N):
            info = info + tables[i][:, (flat // strides[i]) % G]
        obj = objective_t(info)
        j = int(np.argmin(obj))
        if obj[j] < best_val:
            best_val, best_idx = float(obj[j]), int(flat[j])
    return best_idx, best_val


def _brute_rank2(problem: costs.Problem, grid: F64, chunk: int) -> tuple[int, float]:
    """Joint grid minimum with the last aircraft handled by a rank-2 update (trace, entropy)."""
    N, G = grid.shape
    U_last = costs.uav_factors(problem, grid[N - 1], N - 1)
    coeffs = costs.packed_quadratic_coeffs(U_last)  # shared by every chunk
    if N == 1:
        obj = costs.objective_rank2_last(problem, np.zeros((10, 1)), U_last)[0]
        j = int(np.argmin(obj))
        return j, float(obj[j])
    tables = np.ascontiguousarray(
        costs.uav_information(problem, grid[: N - 1].T, np.arange(N - 1)).transpose(1, 2, 0)
    )  # (N-1, 10, G)
    n_prefix = G ** (N - 1)
    strides = G ** np.arange(N - 2, -1, -1)
    per_chunk = max(1, chunk // G)
    best_val, best_idx = math.inf, 0
    for start in range(0, n_prefix, per_chunk):
        flat = np.arange(start, min(n_prefix, start + per_chunk))
        info = tables[0][:, (flat // strides[0]) % G]
        for i in range(1, N - 1):
            info = info + tables[i][:, (flat // strides[i]) % G]
        obj = costs.objective_rank2_last(problem, info, U_last, coeffs)  # (P, G)
        j = int(np.argmin(obj))
        if obj.flat[j] < best_val:
            best_val, best_idx = float(obj.flat[j]), int(flat[j // G]) * G + j % G
    return best_idx, best_val


def _ml_samples(problem: costs.Problem, team: Team, cfg: PlannerConfig, base_cmd: F64) -> F64:
    """The fitted samples of eq. 17, shape (m, N): aircraft i at t_j, the others at base."""
    m = cfg.ml_samples
    t = np.arange(m) * (TWO_PI / m)
    N = team.n
    # One call for the held headings (row 0) and the m samples (rows 1..m).
    headings = np.empty((m + 1, N))
    headings[0] = base_cmd
    headings[1:] = t[:, None]
    both = costs.uav_information(problem, headings)  # (m + 1, N, 10)
    base_info, samples = both[0], both[1:]
    total = base_info.sum(axis=0)
    # Candidate j for aircraft i: all others at base, aircraft i at t_j.
    info = total[None, None, :] - base_info[None, :, :] + samples  # (m, N, 10)
    J = costs.objective_from_information(problem, info)  # (m, N)
    if problem.cost == "info":
        # Fit the paper's own criterion, det J (eq. 13), not its log: the sinusoid
        # model is of det J, and fitting it tracks brute force closer (docs/tracking.md).
        # Scaling by the best sample leaves the phase unchanged and avoids overflow.
        J = -np.exp(-(J - J.min(axis=0, keepdims=True)))
    return np.asarray(J, dtype=np.float64)


def _ml_headings(
    problem: costs.Problem, team: Team, cfg: PlannerConfig, base_cmd: F64
) -> tuple[F64, int]:
    J = _ml_samples(problem, team, cfg, base_cmd)
    psi = ml_minimiser(J, base_cmd)
    # Constrained minimiser of the fitted sinusoid over each reachable arc (module docstring).
    return _clamp_to_arc(psi, team.heading_rad, reach_rad(team, cfg)), cfg.ml_samples * team.n


def ml(problem: costs.Problem, team: Team, cfg: PlannerConfig) -> PlanResult:
    """The paper's closed-form ML-phase planner (section IV)."""
    cmd, n_eval = _ml_headings(problem, team, cfg, team.prev_cmd_rad)
    value = float(costs.evaluate(problem, cmd[None, :])[0])
    return PlanResult(cmd_rad=cmd, cost=value, evaluations=n_eval + 1)


def straight(problem: costs.Problem, team: Team, cfg: PlannerConfig) -> PlanResult:
    """Hold the current heading (no control)."""
    cmd = np.asarray(wrap_pi(team.heading_rad), dtype=np.float64)
    return PlanResult(
        cmd_rad=cmd, cost=float(costs.evaluate(problem, cmd[None, :])[0]), evaluations=1
    )


def _refine(
    problem: costs.Problem, team: Team, cfg: PlannerConfig, start: F64, grid: F64
) -> tuple[F64, float, int]:
    """Order-invariant joint refinement from ``start`` (rounds of the module docstring).

    Returns the refined command, its objective and the evaluations spent.
    """
    reach = reach_rad(team, cfg)
    turn = None if reach is None else reach[:, None]
    fine = math.radians(cfg.guarded_grid_deg) * np.array([-1.0, -0.25, 0.25, 1.0])
    N = team.n
    rows = np.arange(N)
    cur = start.copy()
    cur_info = costs.uav_information(problem, cur)  # (N, 10)
    cur_obj = float(costs.objective_from_information(problem, cur_info.sum(axis=0)))
    n_eval = 1
    for _ in range(cfg.guarded_rounds):
        local = _clamp_to_arc(cur[:, None] + fine[None, :], team.heading_rad[:, None], turn)
        cand = np.concatenate([grid, local], axis=1)  # (N, C)
        C = cand.shape[1]
        cand_info = costs.uav_information(problem, cand.T)  # (C, N, 10)
        total = cur_info.sum(axis=0)
        obj = costs.objective_from_information(
            problem, total[None, None, :] - cur_info[None, :, :] + cand_info
        )  # (C, N)
        n_eval += C * N
        best_c = np.argmin(obj, axis=0)  # per aircraft
        best_single = obj[best_c, rows]
        i_star = int(np.argmin(best_single))
        improve = best_single < cur_obj
        # Per-aircraft information is separable: the Jacobi move's comes from the table.
        jac_info = np.where(improve[:, None], cand_info[best_c, rows], cur_info)
        jac_obj = float(costs.objective_from_information(problem, jac_info.sum(axis=0)))
        n_eval += 1
        single_obj = float(best_single[i_star])
        if jac_obj < cur_obj and jac_obj <= single_obj:
            cur = np.where(improve, cand[rows, best_c], cur)
            cur_info, cur_obj = jac_info, jac_obj
        elif single_obj < cur_obj:
            cur = cur.copy()
            cur[i_star] = cand[i_star, best_c[i_star]]
            cur_info = cur_info.copy()
            cur_info[i_star] = cand_info[best_c[i_star], i_star]
            cur_obj = single_obj
        else:
            break
    return cur, cur_obj, n_eval


def _pair_start(
    problem: costs.Problem, team: Team, cfg: PlannerConfig, base: F64
) -> tuple[F64 | None, float, int]:
    """Best joint change of any two aircraft on the coarse pair grid, the rest at ``base``.

    Coordinate moves cannot leave a mode in which two aircraft would have to
    turn at once (two aircraft swapping sides of the target: each change alone
    is worse); this coarse two-aircraft search finds such a mode. Returns the
    candidate, its objective and the evaluations spent; skipped (None, inf) when
    ``N (N - 1) / 2 * G^2`` exceeds ``guarded_pair_max_candidates``.
    """
    N = team.n
    if N < 2:
        return None, math.inf, 0
    grid = _per_uav_grid(team, cfg, cfg.guarded_pair_grid_deg)  # (N, G)
    G = grid.shape[1]
    n_pairs = N * (N - 1) // 2
    if n_pairs * G * G > cfg.guarded_pair_max_candidates:
        return None, math.inf, 0
    tables = costs.uav_information(problem, grid.T).transpose(1, 0, 2)  # (N, G, 10)
    base_info = costs.uav_information(problem, base)  # (N, 10)
    total = base_info.sum(axis=0)
    pi, pj = np.triu_indices(N, 1)  # pairs in order (0, 1), (0, 2), ..., (N - 2, N - 1)
    rest = total - base_info[pi] - base_info[pj]  # (P, 10)
    info = rest[:, None, None, :] + tables[pi][:, :, None, :] + tables[pj][:, None, :, :]
    obj = costs.objective_from_information(problem, info.reshape(n_pairs * G * G, -1))
    k = int(np.argmin(obj))  # the first of equals, in pair order
    p, a, b = k // (G * G), (k // G) % G, k % G
    best = base.copy()
    best[pi[p]], best[pj[p]] = grid[pi[p], a], grid[pj[p], b]
    return best, float(obj[k]), n_pairs * G * G


def guarded(problem: costs.Problem, team: Team, cfg: PlannerConfig) -> PlanResult:
    """ML start refined, and a pair-grid start in another mode refined (module docstring)."""
    turn = reach_rad(team, cfg)
    ml_cmd, n_eval = _ml_headings(problem, team, cfg, team.prev_cmd_rad)
    grid = _per_uav_grid(team, cfg, cfg.guarded_grid_deg)  # (N, G)
    # Refinement only ever lowers the objective, so the refined command is never
    # worse than the ML command it starts from.
    refined, refined_obj, n = _refine(problem, team, cfg, ml_cmd, grid)
    n_eval += n
    prev = _clamp_to_arc(team.prev_cmd_rad, team.heading_rad, turn)
    options = [(refined_obj, refined), (float(costs.objective(problem, prev[None, :])[0]), prev)]
    n_eval += 1
    pair, _, n = _pair_start(problem, team, cfg, refined)
    n_eval += n
    if pair is not None and np.max(np.abs(wrap_pi(pair - refined))) > math.radians(
        cfg.guarded_pair_grid_deg
    ):
        # Another mode: refined, it may beat the first (two aircraft swapping sides).
        pair_refined, pair_obj, n = _refine(problem, team, cfg, pair, grid)
        options.append((pair_obj, pair_refined))
        n_eval += n
    best_obj, best_cmd = min(options, key=lambda o: o[0])  # first of equals
    return PlanResult(
        cmd_rad=best_cmd, cost=costs.SENSE[problem.cost] * best_obj, evaluations=n_eval
    )


_PLANNERS = {"brute": brute, "ml": ml, "straight": straight, "guarded": guarded}


def plan(
    planner: str, cost: str, estimate: TargetEstimate, team: Team, scenario: Scenario
) -> PlanResult:
    """Run one planner for one decision.

    Parameters
    ----------
    planner : {"brute", "ml", "straight", "guarded"}
    cost : {"trace", "info", "entropy"}
    estimate : TargetEstimate
        The posterior ``x_{k|k}, P_{k|k}`` the decision uses.
    team : Team
    scenario : Scenario
        Supplies dt, Q, R, wind and the planner options.

    Notes
    -----
    A team too small for the criterion (no receiver at all, or one receiver under
    ``info``, whose received information is then singular) cannot be planned for:
    every aircraft holds its previous command and the returned cost is NaN. This
    happens when the tracker rejects measurements (gate, non-finite) at an epoch.
    """
    if planner not in _PLANNERS:
        raise PlannerError(f"unknown planner {planner!r}; choose one of {', '.join(PLANNERS)}")
    if team.n == 0 or (cost == "info" and team.n < 2):
        return PlanResult(cmd_rad=team.prev_cmd_rad.copy(), cost=math.nan, evaluations=0)
    problem = costs.make_problem(estimate, team.pos_m, team.airspeed_mps, scenario, cost)
    return _PLANNERS[planner](problem, team, scenario.planner)


def _problems(
    estimates: Sequence[TargetEstimate], team: Team, scenario: Scenario, cost: str
) -> list[costs.Problem]:
    """One decision's problem per hypothesis."""
    return [costs.make_problem(e, team.pos_m, team.airspeed_mps, scenario, cost)
            for e in estimates]  # fmt: skip


def _mixture_value(problems: Sequence[costs.Problem], w: F64, cmd: F64) -> float:
    """The probability-weighted criterion of ``cmd`` over the hypotheses' problems."""
    return float(sum(wi * float(costs.evaluate(pr, cmd[None, :])[0])
                     for pr, wi in zip(problems, w, strict=True)))  # fmt: skip


def _check_mixture(
    planner: str, cost: str, estimates: Sequence[TargetEstimate], weights: ArrayLike
) -> F64:
    if planner not in _PLANNERS:
        raise PlannerError(f"unknown planner {planner!r}; choose one of {', '.join(PLANNERS)}")
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if len(estimates) != w.size or w.size == 0 or not np.all(w >= 0) or not w.sum() > 0:
        raise ValueError("one non-negative weight per hypothesis, not all zero")
    out: F64 = w / w.sum()
    return out


def plan_mixture(
    planner: str,
    cost: str,
    estimates: Sequence[TargetEstimate],
    weights: ArrayLike,
    team: Team,
    scenario: Scenario,
) -> PlanResult:
    r"""Plan on a mixture of hypotheses: the criterion weighted by their probabilities.

    .. math:: \bar J(\psi) = \sum_h \pi_h J_h(\psi)

    With the others held, each :math:`J_h` is a sinusoid in one aircraft's heading
    (eq. 17), and so is their weighted sum: the ML phase's closed form minimises
    :math:`\bar J` exactly as it minimises one :math:`J` (same samples, weighted),
    within each aircraft's reach. ``straight`` holds the current headings. The
    returned cost is :math:`\bar J` at the command, in the criterion's own sense.
    """
    w = _check_mixture(planner, cost, estimates, weights)
    if team.n == 0 or (cost == "info" and team.n < 2):
        return PlanResult(cmd_rad=team.prev_cmd_rad.copy(), cost=math.nan, evaluations=0)
    cfg = scenario.planner
    problems = _problems(estimates, team, scenario, cost)
    if planner == "straight":
        cmd = np.asarray(wrap_pi(team.heading_rad), dtype=np.float64)
        return PlanResult(cmd_rad=cmd, cost=_mixture_value(problems, w, cmd),
                          evaluations=len(problems))  # fmt: skip
    J = sum(wi * _ml_samples(pr, team, cfg, team.prev_cmd_rad)
            for pr, wi in zip(problems, w, strict=True))  # fmt: skip
    psi = ml_minimiser(np.asarray(J, dtype=np.float64), team.prev_cmd_rad)
    cmd = _clamp_to_arc(psi, team.heading_rad, reach_rad(team, cfg))
    n_eval = len(problems) * (cfg.ml_samples * team.n + 1)
    return PlanResult(cmd_rad=cmd, cost=_mixture_value(problems, w, cmd), evaluations=n_eval)


DISCRIMINATE_GRID_DEG = 5.0
"""Heading grid of :func:`plan_discriminate` [deg]."""


def plan_discriminate(
    cost: str,
    estimates: Sequence[TargetEstimate],
    weights: ArrayLike,
    team: Team,
    scenario: Scenario,
) -> PlanResult:
    r"""Plan the headings whose next measurements best tell the hypotheses apart.

    Each aircraft :math:`i` at heading :math:`\psi` is one step later at
    :math:`p_i' = p_i + \Delta_t (V_i [\cos\psi, \sin\psi] + w)` with ground velocity
    :math:`u_i'`; hypothesis :math:`h` predicts its measurement there,
    :math:`\hat z_{h,i}(\psi)`, with innovation covariance :math:`S_{h,i}(\psi)`. The
    command maximises the expected separation

    .. math::

        D_i(\psi) = \sum_{a < b} \pi_a \pi_b\, \delta^T (S_{a,i} + S_{b,i})^{-1} \delta,
        \qquad \delta = \hat z_{a,i}(\psi) - \hat z_{b,i}(\psi),

    separately for every aircraft (the receivers measure independently), on a
    :data:`DISCRIMINATE_GRID_DEG` grid within each aircraft's reach. The returned cost
    is the probability-weighted criterion ``cost`` at the command.
    """
    w = _check_mixture("ml", cost, estimates, weights)
    if team.n == 0 or (cost == "info" and team.n < 2):
        return PlanResult(cmd_rad=team.prev_cmd_rad.copy(), cost=math.nan, evaluations=0)
    from muav_core import measurement, motion

    cfg = scenario.planner
    dt = scenario.dt_s
    grid = _per_uav_grid(team, cfg, DISCRIMINATE_GRID_DEG)  # (N, G)
    wind = np.array([scenario.wind.vn_mps, scenario.wind.ve_mps])
    v = team.airspeed_mps[:, None]
    vel = np.stack([v * np.cos(grid), v * np.sin(grid)], axis=-1) + wind  # (N, G, 2)
    pos = team.pos_m[:, None, :] + dt * vel
    A = motion.transition(dt)
    Q = motion.process_noise(scenario.process_noise, dt)
    rv, dv = scenario.radar.range_var_m2, scenario.radar.range_rate_var_m2ps2
    z, S = [], []
    for e in estimates:
        x = A @ e.x
        P = A @ e.P @ A.T + Q
        r_hat, d_hat = measurement.predict(x, pos, vel)  # (N, G)
        g, h = measurement.jacobian_rows(x, pos, vel)  # (N, G, 4)
        gP, hP = g @ P, h @ P
        z.append(np.stack([r_hat, d_hat], axis=-1))
        S.append(np.stack([
            np.stack([np.einsum("...j,...j", gP, g) + rv, np.einsum("...j,...j", gP, h)], -1),
            np.stack([np.einsum("...j,...j", hP, g), np.einsum("...j,...j", hP, h) + dv], -1),
        ], axis=-2))  # fmt: skip
    score = np.zeros(grid.shape)
    for a in range(len(estimates)):
        for b in range(a + 1, len(estimates)):
            d = z[a] - z[b]
            score += w[a] * w[b] * np.einsum(
                "...i,...i", d, np.linalg.solve(S[a] + S[b], d[..., None])[..., 0]
            )
    best = np.argmax(np.where(np.isfinite(score), score, -np.inf), axis=1)  # first of equals
    cmd = np.asarray(wrap_pi(grid[np.arange(team.n), best]), dtype=np.float64)
    problems = _problems(estimates, team, scenario, cost)
    return PlanResult(cmd_rad=cmd, cost=_mixture_value(problems, w, cmd),
                      evaluations=int(grid.size) * len(estimates))  # fmt: skip
