"""Planners: the ML closed form, brute force, order invariance, turn limits."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muav_core import costs, planners, vehicle
from muav_core.config import PlannerConfig
from muav_core.geometry import wrap_pi


@settings(max_examples=200, deadline=None)
@given(
    alpha=st.floats(1e-6, 1e3).flatmap(lambda a: st.sampled_from([a, -a])),
    theta=st.floats(-math.pi, math.pi),
    beta=st.floats(-1e4, 1e4),
    m=st.integers(3, 12),
)
def test_ml_recovers_phase_of_pure_sinusoid(alpha, theta, beta, m):
    t = np.arange(m) * 2 * math.pi / m
    J = alpha * np.cos(t + theta) + beta
    psi = float(planners.ml_minimiser(J[:, None], np.zeros(1))[0])
    # The true minimiser of alpha cos(psi + theta) + beta:
    true = float(wrap_pi(math.pi - theta if alpha > 0 else -theta))
    assert abs(float(wrap_pi(psi - true))) < 1e-6 * max(1.0, abs(beta) / abs(alpha))


def test_ml_flat_keeps_previous():
    psi = planners.ml_minimiser(np.full((4, 2), 3.0), np.array([0.1, -0.2]))
    np.testing.assert_allclose(psi, [0.1, -0.2])


def test_joint_grid_argmin_finds_known_minimum():
    G, N = 36, 3
    grid = np.arange(G) * 2 * math.pi / G
    target = np.array([5, 17, 30])
    # Additive terms whose sum is minimal exactly at `target`.
    tables = np.stack([(1 - np.cos(grid - grid[d]))[None, :] for d in target])  # (N, 1, G)
    idx, val = planners.joint_grid_argmin(tables, lambda s: s[0], chunk=1000)
    digits = (idx // G ** np.arange(N - 1, -1, -1)) % G
    np.testing.assert_array_equal(digits, target)
    assert val == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("cost", ["trace", "info", "entropy"])
def test_brute_is_grid_optimum(paper, paper_tracker, paper_team, cost):
    scen = paper.replace(planner=PlannerConfig(grid_step_deg=10.0))
    res = planners.plan("brute", cost, paper_tracker.estimate, paper_team, scen)
    problem = costs.make_problem(
        paper_tracker.estimate, paper_team.pos_m, paper_team.airspeed_mps, scen, cost
    )
    g = np.radians(np.arange(36) * 10.0)
    a, b = np.meshgrid(g, g, indexing="ij")
    obj = costs.objective(problem, np.stack([a.ravel(), b.ravel()], axis=1))
    assert costs.SENSE[cost] * res.cost == pytest.approx(obj.min(), rel=1e-12)
    assert res.evaluations == 36**2


@pytest.mark.parametrize("cost", ["trace", "info"])
def test_brute_grid_offset_shifts_every_candidate(paper, paper_tracker, paper_team, cost):
    # A grid starting at 5 degrees is a different set of headings at the same resolution:
    # the commands are on it and optimal over it.
    scen = paper.replace(planner=PlannerConfig(grid_step_deg=10.0, grid_offset_deg=5.0))
    res = planners.plan("brute", cost, paper_tracker.estimate, paper_team, scen)
    deg = np.degrees(res.cmd_rad) % 10.0
    np.testing.assert_allclose(deg, 5.0, atol=1e-9)
    problem = costs.make_problem(
        paper_tracker.estimate, paper_team.pos_m, paper_team.airspeed_mps, scen, cost
    )
    g = np.radians(5.0 + np.arange(36) * 10.0)
    a, b = np.meshgrid(g, g, indexing="ij")
    obj = costs.objective(problem, np.stack([a.ravel(), b.ravel()], axis=1))
    assert costs.SENSE[cost] * res.cost == pytest.approx(obj.min(), rel=1e-12)


def test_brute_refuses_large_grid(paper, paper_tracker, paper_team):
    scen = paper.replace(planner=PlannerConfig(max_candidates=1000))
    with pytest.raises(planners.PlannerError, match="max_candidates"):
        planners.plan("brute", "trace", paper_tracker.estimate, paper_team, scen)


@pytest.mark.parametrize("cost", ["trace", "info", "entropy"])
def test_ml_close_to_brute_on_paper_geometry(paper, paper_tracker, paper_team, cost):
    est = paper_tracker.estimate
    b = planners.plan("brute", cost, est, paper_team, paper)
    m = planners.plan("ml", cost, est, paper_team, paper)
    g = planners.plan("guarded", cost, est, paper_team, paper)
    s = planners.plan("straight", cost, est, paper_team, paper)
    sense = costs.SENSE[cost]
    assert sense * b.cost <= sense * g.cost <= sense * m.cost + 1e-12
    assert sense * m.cost < sense * s.cost
    assert abs(m.cost - b.cost) <= 1e-4 * abs(b.cost)


def _random_team(n, seed):
    r = np.random.default_rng(seed)
    h = r.uniform(-math.pi, math.pi, n)
    return planners.Team(
        receiver_ids=tuple(range(1, n + 1)),
        pos_m=r.uniform(-2000, 2000, (n, 2)),
        heading_rad=h,
        airspeed_mps=np.full(n, 10.0),
        prev_cmd_rad=r.uniform(-math.pi, math.pi, n),
    )


def _permute(team, perm):
    return planners.Team(
        receiver_ids=tuple(team.receiver_ids[i] for i in perm),
        pos_m=team.pos_m[perm],
        heading_rad=team.heading_rad[perm],
        airspeed_mps=team.airspeed_mps[perm],
        prev_cmd_rad=team.prev_cmd_rad[perm],
    )


@pytest.mark.parametrize("planner, n", [("ml", 5), ("guarded", 5), ("straight", 5), ("brute", 2)])
@pytest.mark.parametrize("cost", ["trace", "info", "entropy"])
def test_planners_invariant_to_order(paper, paper_tracker, planner, n, cost):
    scen = paper.replace(planner=PlannerConfig(grid_step_deg=5.0))
    team = _random_team(n, 7)
    perm = np.random.default_rng(1).permutation(n) if n > 2 else np.array([1, 0])
    a = planners.plan(planner, cost, paper_tracker.estimate, team, scen)
    b = planners.plan(planner, cost, paper_tracker.estimate, _permute(team, perm), scen)
    np.testing.assert_allclose(wrap_pi(b.cmd_rad - a.cmd_rad[perm]), 0.0, atol=1e-9)
    assert b.cost == pytest.approx(a.cost, rel=1e-12)


@pytest.mark.parametrize("planner", ["brute", "ml", "guarded", "straight"])
def test_max_turn_is_honoured(paper, paper_tracker, planner):
    scen = paper.replace(planner=PlannerConfig(max_turn_deg=7.5))
    team = _random_team(2, 3)
    res = planners.plan(planner, "trace", paper_tracker.estimate, team, scen)
    assert np.all(np.abs(wrap_pi(res.cmd_rad - team.heading_rad)) <= math.radians(7.5) + 1e-12)


def test_ml_decomposition_equals_direct_evaluation(paper, paper_tracker):
    """The per-aircraft information split used by ml/guarded is exact."""
    team = _random_team(6, 11)
    problem = costs.make_problem(
        paper_tracker.estimate, team.pos_m, team.airspeed_mps, paper, "trace"
    )
    base = team.prev_cmd_rad
    info = costs.uav_information(problem, base)
    cand = base.copy()
    cand[3] = 1.234
    swapped = info.sum(axis=0) - info[3] + costs.uav_information(problem, cand)[3]
    direct = costs.objective(problem, cand[None])[0]
    assert costs.objective_from_information(problem, swapped) == pytest.approx(direct, rel=1e-12)


def test_team_from_measurements_recovers_heading(paper):
    from muav_core.types import RadarMeasurement

    m = RadarMeasurement(
        0.0, 1, 1.0, 0.0, 1.0, 1.0, 5.0, 6.0, 10 * math.cos(0.3) + 1, 10 * math.sin(0.3) - 2
    )
    team = planners.Team.from_measurements([m], [0.0], 1.0, -2.0)
    assert team.heading_rad[0] == pytest.approx(0.3, abs=1e-12)
    assert team.airspeed_mps[0] == pytest.approx(10.0)
    assert dataclasses.is_dataclass(team)


@pytest.mark.parametrize("planner", ["brute", "ml", "guarded", "straight"])
def test_team_too_small_for_the_cost_holds_previous_commands(paper, paper_tracker, planner):
    one = _random_team(1, 5)
    res = planners.plan(planner, "info", paper_tracker.estimate, one, paper)
    np.testing.assert_array_equal(res.cmd_rad, one.prev_cmd_rad)
    assert math.isnan(res.cost) and res.evaluations == 0
    # The other costs plan a single receiver normally.
    assert math.isfinite(planners.plan(planner, "trace", paper_tracker.estimate, one, paper).cost)
    empty = _random_team(0, 5)
    assert planners.plan(planner, "trace", paper_tracker.estimate, empty, paper).cmd_rad.size == 0


# A decision of Monte Carlo run 37 (seed 0), trace cost, on guarded's path without
# the pair start: the two aircraft should swap sides of the target, a mode that no
# single-aircraft change from the ML command reaches (each change alone is worse).
_SWAP_X = np.array([130.5923547907768, 264.2770704731765, -25.201531102161542,
                    7.3233494440478335])  # fmt: skip
_SWAP_P = np.array([
    [555.771405564085, 883.312386011642, 104.83874884435818, 125.00323632362759],
    [883.312386011642, 1548.5379182478405, 163.5635502000249, 220.5914961121482],
    [104.83874884435818, 163.5635502000249, 39.68416657339615, 29.717338138653698],
    [125.00323632362759, 220.5914961121482, 29.717338138653698, 61.35133245266382],
])  # fmt: skip
_SWAP_TEAM = planners.Team(
    (1, 2),
    np.array([[249.09951241103317, 447.731109885232], [603.3671050575931, 823.0045550424722]]),
    np.array([-2.4558788881389564, -0.7510101849382318]),
    np.array([10.0, 10.0]),
    np.array([2.770710187540999, -0.7054445452271225]),
)


def test_guarded_pair_start_finds_the_two_aircraft_swap(paper):
    from muav_core.types import TargetEstimate

    est = TargetEstimate(16.0, _SWAP_X, _SWAP_P)
    no_pair = dataclasses.replace(
        paper, planner=dataclasses.replace(paper.planner, guarded_pair_max_candidates=0)
    )
    best = planners.plan("brute", "trace", est, _SWAP_TEAM, paper)
    with_pair = planners.plan("guarded", "trace", est, _SWAP_TEAM, paper)
    without = planners.plan("guarded", "trace", est, _SWAP_TEAM, no_pair)

    def gap_deg(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.degrees(np.max(np.abs(wrap_pi(a - b)))))

    # Brute force: (-46, 138) deg. Coordinate refinement alone stays in the other
    # mode (142, -40), 0.25% worse; with the pair start guarded finds brute's mode.
    assert gap_deg(without.cmd_rad, best.cmd_rad) > 90.0
    assert without.cost > best.cost * 1.002
    assert gap_deg(with_pair.cmd_rad, best.cmd_rad) < 2.0
    assert with_pair.cost < best.cost * 1.0001
    assert with_pair.evaluations > without.evaluations


@pytest.mark.parametrize("cost", ["trace", "info", "entropy"])
@pytest.mark.parametrize("n", [2, 4])
def test_pair_start_is_the_best_two_aircraft_change(paper, paper_tracker, cost, n):
    # Reference: every pair, every grid heading for both, the rest held, one at a time.
    team = _random_team(n, 11)
    problem = costs.make_problem(paper_tracker.estimate, team.pos_m, team.airspeed_mps, paper,
                                 cost)  # fmt: skip
    base = team.prev_cmd_rad.copy()
    cand, value, evaluations = planners._pair_start(problem, team, paper.planner, base)
    grid = np.radians(np.arange(0.0, 360.0, paper.planner.guarded_pair_grid_deg))
    best = math.inf
    for i in range(n - 1):
        for j in range(i + 1, n):
            for a in grid:
                for b in grid:
                    h = base.copy()
                    h[i], h[j] = a, b
                    best = min(best, float(costs.objective(problem, h[None, :])[0]))
    assert value == pytest.approx(best, rel=1e-12)
    assert float(costs.objective(problem, cand[None, :])[0]) == pytest.approx(value, rel=1e-12)
    assert int(np.sum(np.abs(wrap_pi(cand - base)) > 1e-12)) <= 2  # at most two aircraft moved
    assert evaluations == n * (n - 1) // 2 * len(grid) ** 2
    over = paper.planner.__class__(guarded_pair_max_candidates=evaluations - 1)
    assert planners._pair_start(problem, team, over, base)[0] is None  # over budget: skipped


# ----------------------------------------------------------------------------- one-step reach


@functools.cache
def _paper_decision():
    """The paper scenario and its posterior after the first update (as ``paper_tracker``)."""
    from muav_core import world
    from muav_core.config import paper_scenario
    from muav_core.tracker import Tracker

    paper = paper_scenario()
    tracker = Tracker.from_scenario(paper, 0)
    truth = world.make_truth(paper, 0)
    tracker.update([world.synthesize(paper, 0, truth, 0.0, 1, 1500.0, 50.0, 10.0, 0.0),
                    world.synthesize(paper, 0, truth, 0.0, 2, -2000.0, -2000.0, 10.0, 0.0)])
    return paper, tracker.estimate


def _with_reach(team, reach_rad):
    return dataclasses.replace(team, max_turn_rad=np.asarray(reach_rad, dtype=np.float64))


@pytest.mark.parametrize("planner", ["brute", "ml", "guarded", "straight"])
@pytest.mark.parametrize("cost", ["trace", "info"])
def test_per_aircraft_reach_is_honoured(paper, paper_tracker, planner, cost):
    scen = paper.replace(planner=PlannerConfig(grid_step_deg=2.0))
    n = 2 if planner == "brute" else 3
    team = _with_reach(_random_team(n, 3), [math.radians(12.0), math.radians(40.0), math.inf][:n])
    res = planners.plan(planner, cost, paper_tracker.estimate, team, scen)
    turn = np.abs(wrap_pi(res.cmd_rad - team.heading_rad))
    assert np.all(turn <= team.max_turn_rad + 1e-12)


def test_unlimited_reach_changes_nothing(paper, paper_tracker):
    # NaN, inf and pi all mean "anywhere": the paper's plan, bit for bit.
    team = _random_team(4, 9)
    for reach in ([math.nan] * 4, [math.inf] * 4, [math.pi, math.inf, math.nan, 4.0]):
        for planner in ("ml", "guarded", "straight"):
            a = planners.plan(planner, "trace", paper_tracker.estimate, team, paper)
            b = planners.plan(planner, "trace", paper_tracker.estimate, _with_reach(team, reach),
                              paper)  # fmt: skip
            np.testing.assert_array_equal(a.cmd_rad, b.cmd_rad)
            assert a.cost == b.cost


def test_brute_searches_each_aircraft_arc_only(paper, paper_tracker):
    # Aircraft 1 reaches 25 deg (grid -25, -20..20, 25: 7 points), aircraft 2 anywhere
    # (36 points); the joint optimum over that product is brute force's answer.
    scen = paper.replace(planner=PlannerConfig(grid_step_deg=10.0))
    team = _with_reach(_random_team(2, 4), [math.radians(25.0), math.inf])
    res = planners.plan("brute", "trace", paper_tracker.estimate, team, scen)
    problem = costs.make_problem(paper_tracker.estimate, team.pos_m, team.airspeed_mps, scen,
                                 "trace")  # fmt: skip
    arc = team.heading_rad[0] + np.radians([-25.0, -20.0, -10.0, 0.0, 10.0, 20.0, 25.0])
    anywhere = np.radians(np.arange(36) * 10.0)
    a, b = np.meshgrid(arc, anywhere, indexing="ij")
    obj = costs.objective(problem, np.stack([a.ravel(), b.ravel()], axis=1))
    assert res.cost == pytest.approx(obj.min(), rel=1e-12)
    k = int(np.argmin(obj))
    np.testing.assert_allclose(wrap_pi(res.cmd_rad - [a.ravel()[k], b.ravel()[k]]), 0.0,
                               atol=1e-12)  # fmt: skip
    assert res.evaluations == 36**2  # rows padded to the widest (repeats never win)


@settings(max_examples=200, deadline=None)
@given(
    alpha=st.floats(1e-3, 1e3),
    theta=st.floats(-math.pi, math.pi),
    center=st.floats(-math.pi, math.pi),
    half_deg=st.floats(0.5, 179.0),
)
def test_constrained_ml_minimiser_is_the_arc_minimum(alpha, theta, center, half_deg):
    # Eq. 17's closed form clipped to the arc is the minimum of the sinusoid over the arc.
    half = math.radians(half_deg)
    t = np.arange(4) * math.pi / 2
    J = alpha * np.cos(t + theta)
    psi = planners.ml_minimiser(J[:, None], np.zeros(1))
    got = float(planners._clamp_to_arc(psi, np.array([center]), np.array([half]))[0])
    dense = center + np.linspace(-half, half, 200_001)
    best = float(np.min(alpha * np.cos(dense + theta)))
    assert abs(float(wrap_pi(got - center))) <= half + 1e-12
    assert alpha * math.cos(got + theta) <= best + 1e-9 * alpha


@settings(max_examples=25, deadline=None)
@given(
    heading=st.lists(st.floats(-math.pi, math.pi), min_size=2, max_size=2),
    reach_deg=st.lists(st.floats(3.0, 60.0), min_size=2, max_size=2),
    cost=st.sampled_from(["trace", "entropy", "info"]),
)
def test_constrained_ml_and_guarded_match_constrained_brute(heading, reach_deg, cost):
    # The paper's geometry (receivers 1.5-3 km from the target, 10 m per step): the cost is
    # close to a separable sinusoid, where the ML method is valid. Within a reach, ml and
    # guarded come within 1e-4 of brute force's 0.5 degree grid on the same arcs.
    team = planners.Team(
        receiver_ids=(1, 2),
        pos_m=np.array([[1500.0, 50.0], [-2000.0, -2000.0]]),
        heading_rad=np.array(heading),
        airspeed_mps=np.full(2, 10.0),
        prev_cmd_rad=np.array(heading),
        max_turn_rad=np.radians(reach_deg),
    )
    paper, est = _paper_decision()
    scen = paper.replace(planner=PlannerConfig(grid_step_deg=0.5))
    b = planners.plan("brute", cost, est, team, scen)
    sense = costs.SENSE[cost]
    for name in ("ml", "guarded"):
        r = planners.plan(name, cost, est, team, scen)
        assert np.all(np.abs(wrap_pi(r.cmd_rad - team.heading_rad)) <= team.max_turn_rad + 1e-12)
        assert sense * r.cost <= sense * b.cost + 1e-4 * abs(b.cost)


def test_team_reach_from_the_turn_limit(paper):
    from muav_core.types import RadarMeasurement

    def meas(rid, speed):
        return RadarMeasurement(0.0, rid, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, speed, 0.0)

    lim = planners.TurnLimit(lateral_accel_mps2=10.0, roll_limit_deg=65.0)
    low_roll = planners.TurnLimit(lateral_accel_mps2=10.0, roll_limit_deg=30.0, min_speed_mps=22.0)
    team = planners.Team.from_measurements(
        [meas(1, 25.0), meas(2, 20.0), meas(3, 10.0), meas(4, 0.5)],
        [0.0] * 4, 0.0, 0.0, [lim, low_roll, None, lim], dt_s=2.0,
    )  # fmt: skip
    g = vehicle.GRAVITY_MPS2
    # p3 binds below the roll limit (g tan 65 = 21 m/s^2); tan 30 binds it at 5.7 m/s^2,
    # at the cruise speed 22 m/s rather than the slower 20 m/s measured.
    assert team.max_turn_rad[0] == pytest.approx(10.0 / 25.0 * 2.0)
    assert team.max_turn_rad[1] == pytest.approx(g * math.tan(math.radians(30.0)) / 22.0 * 2.0)
    assert math.isinf(team.max_turn_rad[2])
    assert team.max_turn_rad[3] == pytest.approx(math.pi)  # 40 rad per step: bounded by pi
    assert planners.Team.from_measurements([meas(1, 25.0)], [0.0], 0.0, 0.0).max_turn_rad is None


def test_simulate_plans_bank_limited_vehicles_within_their_reach(paper):
    from muav_core import simulate

    bank = tuple(dataclasses.replace(v, turn_model="bank-limited", speed_mps=25.0,
                                     roll_limit_deg=20.0) for v in paper.vehicles)  # fmt: skip
    scen = paper.replace(vehicles=bank)
    records = simulate.run(scen, "ml", "trace", duration_s=30.0)
    v = bank[0]
    # g tan 20 deg = 3.6 m/s^2 binds below p3 = 10: eta 3.6 / 25 rad per 1 s step.
    rate = vehicle.max_turn_rate_rad_s(25.0, 10.0, 20.0, v.turn_efficiency)
    turns = np.array([np.abs(wrap_pi(r.cmd_heading_rad - r.uav_heading_rad)) for r in records])
    assert turns.max() <= rate * scen.dt_s + 1e-9
    assert np.isclose(turns, rate * scen.dt_s, atol=1e-9).any()  # it binds: ML clipped to the arc
    summary = simulate.reach_summary(scen, simulate.scenario_turn_limits(scen), records, {})
    assert summary["1"]["source"] == "scenario"
    assert summary["1"]["max_turn_rate_dps"] == pytest.approx(math.degrees(rate))
    # First-order vehicles (the paper's) plan without a limit.
    first = simulate.reach_summary(paper, simulate.scenario_turn_limits(paper), records, {})
    assert first["2"]["max_turn_rate_dps"] is None


def test_sinusoid_fit_recovers_the_sampled_sinusoid_and_its_minimiser() -> None:
    """Eq. 17's fit: samples of alpha cos(psi + theta) + beta give the three back."""
    m = 4
    t = np.arange(m) * (2.0 * np.pi / m)
    for alpha, theta, beta in ((2.5, 0.7, 10.0), (0.01, -2.9, -3.0), (1.0, 3.0, 0.0)):
        J = alpha * np.cos(t + theta) + beta
        a, th, b = planners.sinusoid_fit(J)
        assert (a, th, b) == pytest.approx((alpha, theta, beta), abs=1e-12)
        # The planner's closed-form command is the fitted sinusoid's minimiser.
        cmd = float(planners.ml_minimiser(J, 0.0))
        assert np.cos(cmd - (np.pi - th)) == pytest.approx(1.0, abs=1e-12)


# ------------------------------------------------------------------ planning on hypotheses


def _mirror(est, shift=(-900.0, 1900.0, 15.0, -30.0)):
    from muav_core.types import TargetEstimate

    return TargetEstimate(est.t_s, est.x + np.array(shift), est.P * 4.0)


@pytest.mark.parametrize("planner", ["ml", "straight"])
@pytest.mark.parametrize("cost", ["trace", "info", "entropy"])
def test_mixture_of_one_hypothesis_is_the_planner_itself(paper, paper_team, paper_tracker,
                                                         planner, cost):
    est = paper_tracker.estimate
    one = planners.plan_mixture(planner, cost, [est], [1.0], paper_team, paper)
    ref = planners.plan(planner, cost, est, paper_team, paper)
    np.testing.assert_allclose(one.cmd_rad, ref.cmd_rad, rtol=0, atol=1e-12)
    assert one.cost == pytest.approx(ref.cost, rel=1e-12)


def test_mixture_minimises_the_weighted_criterion_like_brute_force(paper, paper_tracker):
    """One aircraft, two hypotheses: the closed form on the weighted samples lands within
    a degree of the weighted criterion's minimum on a 0.25 degree grid."""
    est = paper_tracker.estimate
    team = planners.Team((1,), np.array([[1500.0, 50.0]]), np.zeros(1), np.full(1, 10.0),
                         np.zeros(1))  # fmt: skip
    ests, w = [est, _mirror(est)], np.array([0.3, 0.7])
    got = planners.plan_mixture("ml", "trace", ests, w, team, paper)
    grid = np.radians(np.arange(0.0, 360.0, 0.25))[:, None]
    probs = [costs.make_problem(e, team.pos_m, team.airspeed_mps, paper, "trace") for e in ests]
    J = sum(wi * costs.evaluate(p, grid) for p, wi in zip(probs, w, strict=True))
    best = float(grid[int(np.argmin(J)), 0])
    assert abs(float(wrap_pi(got.cmd_rad[0] - best))) < math.radians(1.0)
    assert got.cost == pytest.approx(float(np.min(J)), rel=1e-4)


def test_discriminate_takes_the_heading_that_separates_the_hypotheses_most(paper, paper_team,
                                                                            paper_tracker):
    """Against a direct loop: every heading of the 5 degree grid, each hypothesis' predicted
    measurement and innovation covariance from the full Jacobian, the weighted pair distance."""
    from muav_core import measurement, motion

    est = paper_tracker.estimate
    ests, w = [est, _mirror(est), _mirror(est, (700.0, -300.0, -5.0, 5.0))], [0.5, 0.3, 0.2]
    got = planners.plan_discriminate("trace", ests, w, paper_team, paper)
    A = motion.transition(paper.dt_s)
    Q = motion.process_noise(paper.process_noise, paper.dt_s)
    R = np.diag([paper.radar.range_var_m2, paper.radar.range_rate_var_m2ps2])
    heads = np.radians(np.arange(0.0, 360.0, planners.DISCRIMINATE_GRID_DEG))
    for i in range(paper_team.n):
        score = []
        for psi in heads:
            vel = paper_team.airspeed_mps[i] * np.array([[math.cos(psi), math.sin(psi)]])
            pos = paper_team.pos_m[i][None, :] + paper.dt_s * vel
            zs, Ss = [], []
            for e in ests:
                x, P = A @ e.x, A @ e.P @ A.T + Q
                H = measurement.jacobian(x, pos, vel)
                zs.append(measurement.measure(x, pos, vel))
                Ss.append(H @ P @ H.T + R)
            total = 0.0
            for a in range(3):
                for b in range(a + 1, 3):
                    d = zs[a] - zs[b]
                    total += w[a] * w[b] * float(d @ np.linalg.solve(Ss[a] + Ss[b], d))
            score.append(total)
        best = heads[int(np.argmax(score))]
        assert abs(float(wrap_pi(got.cmd_rad[i] - best))) < 1e-9
