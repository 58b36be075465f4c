"""The track manager: initiation without a prior, hypothesis scoring, status, integrity.

The truth judges the outcomes here and never enters the manager (it gets measurements
only). In process, about 10 s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muav_core import config, initiation, measurement, simulate, world
from muav_core.tracker import Tracker
from muav_core.trackmanager import TRACK_STATUSES, TrackManager, log_likelihood
from muav_core.types import RadarMeasurement, TargetEstimate

PAPER = config.paper_scenario()
NO_PRIOR = PAPER.replace(filter=replace(PAPER.filter, prior="none"))
RX = ((1500.0, 50.0, 10.0, 0.0), (-2000.0, -2000.0, 10.0, 0.0), (3000.0, 2500.0, 0.0, 10.0))


def _epoch(sc: config.Scenario, truth: world.Truth, t_s: float, n: int = 2) -> list:
    return [world.synthesize(sc, sc.seed, truth, t_s, i + 1, rn + vn * t_s, re + ve * t_s,
                             vn, ve) for i, (rn, re, vn, ve) in enumerate(RX[:n])]  # fmt: skip


def test_with_the_paper_prior_it_is_the_bare_ekf_bit_for_bit():
    """One hypothesis from the prior: the same floats as the EKF alone, epoch by epoch."""
    truth = world.make_truth(PAPER, 0)
    tm, ekf = TrackManager(PAPER, 0), Tracker.from_scenario(PAPER, 0)
    for k in range(60):
        meas = _epoch(PAPER, truth, float(k))
        step, rep = tm.step(meas), ekf.update(meas)
        assert step.report.applied == rep.applied and not step.initiated
        assert tm.estimate is not None
        np.testing.assert_array_equal(tm.estimate.x, ekf.estimate.x)
        np.testing.assert_array_equal(tm.estimate.P, ekf.estimate.P)
    assert tm.initiations == 0 and len(tm.hypotheses()) == 1


def test_a_fresh_prior_is_tentative_then_confirmed_after_confirm_epochs():
    truth = world.make_truth(PAPER, 0)
    tm = TrackManager(PAPER, 0)
    seen = [tm.step(_epoch(PAPER, truth, float(k))).status for k in range(6)]
    n = PAPER.track.confirm_epochs
    assert seen[: n - 1] == ["tentative"] * (n - 1) and seen[n - 1 :] == ["confirmed"] * (7 - n)


def test_two_receivers_without_a_prior_hold_the_target_and_its_mirror():
    """Every solution of the first epoch is a hypothesis; one of them is the target."""
    truth = world.make_truth(NO_PRIOR, 0)
    tm = TrackManager(NO_PRIOR, 0)
    assert tm.estimate is None and tm.status == "tentative"
    step = tm.step(_epoch(NO_PRIOR, truth, 0.0))
    assert step.initiated and step.status == "ambiguous"
    errs = sorted(float(np.hypot(*(h.estimate.x[:2] - truth.at(0.0)[:2])))
                  for h in step.hypotheses)  # fmt: skip
    assert len(errs) >= 2 and errs[0] < 20.0 and errs[1] > 500.0
    assert math.isclose(sum(h.probability for h in step.hypotheses), 1.0)


def test_three_receivers_without_a_prior_find_one_solution_on_the_target():
    truth = world.make_truth(NO_PRIOR, 0)
    tm = TrackManager(NO_PRIOR, 0)
    step = tm.step(_epoch(NO_PRIOR, truth, 0.0, n=3))
    assert step.initiated and len(step.hypotheses) == 1
    assert float(np.hypot(*(step.hypotheses[0].estimate.x[:2] - truth.at(0.0)[:2]))) < 20.0


def test_one_receiver_cannot_initiate_and_nothing_is_estimated():
    truth = world.make_truth(NO_PRIOR, 0)
    tm = TrackManager(NO_PRIOR, 0)
    step = tm.step(_epoch(NO_PRIOR, truth, 0.0, n=1))
    assert not step.initiated and step.report.applied == () and tm.estimate is None


@pytest.mark.parametrize("seed", range(5))
def test_a_stale_prior_waits_unfiltered_while_one_receiver_reports_alone(seed: int) -> None:
    """The first aircraft up reports alone for 15 epochs, 30 s after the prior's time (as a
    team whose second aircraft takes off late): the prior is predicted, never filtered on
    by the lone receiver (one receiver's updates grow confident along its delay ellipse
    without being right, and were then confirmed), the track stays tentative, and the first
    epoch with both receivers initiates it, its leading hypothesis on the target. The truth
    judges (filtered on, seeds 1-4 were confirmed at NEES 100 to 400000)."""
    truth = world.make_truth(PAPER, seed)
    tm = TrackManager(PAPER, seed)
    for k in range(30, 45):
        step = tm.step(_epoch(PAPER, truth, float(k), n=1))
        assert step.status == "tentative" and step.report.applied == ()
        assert step.report.held == (1,)  # planned on, not applied
        est = tm.estimate
        assert est is not None and est.t_s == float(k)
        e = est.x - truth.at(float(k))
        assert float(e @ np.linalg.solve(est.P, e)) < 18.5  # chi-square 4 dof, 0.999
    step = tm.step(_epoch(PAPER, truth, 45.0))
    assert step.initiated and tm.initiations == 1 and step.report.applied == (1, 2)
    for k in range(46, 60):
        tm.step(_epoch(PAPER, truth, float(k)))
    # These two receivers fly straight (nothing plans them), so the mirror keeps its share
    # and the track stays ambiguous; the leading hypothesis is the target.
    assert tm.estimate is not None and tm.status in ("ambiguous", "confirmed")
    assert float(np.hypot(*(tm.estimate.x[:2] - truth.at(59.0)[:2]))) < 20.0


def test_a_scan_whose_target_part_was_lost_is_not_a_missed_detection():
    """Receiver 2's scans lose the packet that holds the target one epoch in three (its
    clutter arrives): said incomplete, the track is held; taken for missed detections
    (p_detect 1), the integrity test calls it lost. The truth judges which detection is
    the target."""
    sc = PAPER.replace(radar=replace(PAPER.radar, clutter_per_epoch=2.0))
    truth = world.make_truth(sc, 0)

    def epoch(t: float) -> list[RadarMeasurement]:
        out = []
        for i, (rn, re, vn, ve) in enumerate(RX[:3]):
            rid, pos = i + 1, (rn + vn * t, re + ve * t)
            dets = world.scan(sc, 0, truth, t, rid, *pos, vn, ve)
            if rid == 2 and int(t) % 3 == 0:
                z, _ = measurement.predict(truth.at(t), np.array([pos]), np.array([[vn, ve]]))
                dets.sort(key=lambda m: abs(m.range_m - float(z[0])))
                dets = dets[1:]  # the target's part is lost
            out += dets
        return out

    held, judged = TrackManager(sc, 0), TrackManager(sc, 0)
    lost_held = lost_judged = False
    for k in range(30):
        meas = epoch(float(k))
        lost_held |= held.step(meas, incomplete=frozenset({2})).status == "lost"
        lost_judged |= judged.step(meas).status == "lost"
    assert not lost_held and held.status == "confirmed" and held.estimate is not None
    assert float(np.hypot(*(held.estimate.x[:2] - truth.at(29.0)[:2]))) < 30.0
    assert lost_judged  # the same scans, counted as missed detections


def test_log_likelihood_is_the_joint_gaussian_density():
    """Information form against the explicit 2N x 2N innovation covariance."""
    truth = world.make_truth(PAPER, 0)
    meas = _epoch(PAPER, truth, 3.0, n=3)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = truth.at(3.0) + rng.normal(0, [50, 50, 5, 5])
        A = rng.normal(size=(4, 4))
        P = A @ A.T + np.diag([100.0, 100.0, 4.0, 4.0])
        pos = np.array([[m.rx_north_m, m.rx_east_m] for m in meas])
        vel = np.array([[m.rx_vn_mps, m.rx_ve_mps] for m in meas])
        z = np.array([m.range_m for m in meas] + [m.range_rate_mps for m in meas])
        R = np.diag([m.range_std_m**2 for m in meas] + [m.range_rate_std_mps**2 for m in meas])
        H = measurement.jacobian(x, pos, vel)
        S = H @ P @ H.T + R
        y = z - measurement.measure(x, pos, vel)
        ref = -0.5 * (y @ np.linalg.solve(S, y) + np.linalg.slogdet(S)[1] + 6 * np.log(2 * np.pi))
        got = log_likelihood(TargetEstimate(3.0, x, P), meas)
        assert got == pytest.approx(ref, rel=1e-9, abs=1e-9)


def test_the_same_measurements_give_the_same_decisions():
    truth = world.make_truth(NO_PRIOR, 0)
    a, b = TrackManager(NO_PRIOR, 0), TrackManager(NO_PRIOR, 0)
    for k in range(20):
        meas = _epoch(NO_PRIOR, truth, float(k))
        sa, sb = a.step(meas), b.step(meas)
        assert sa.status == sb.status and len(sa.hypotheses) == len(sb.hypotheses)
        for ha, hb in zip(sa.hypotheses, sb.hypotheses, strict=True):
            assert ha.probability == hb.probability
            np.testing.assert_array_equal(ha.estimate.x, hb.estimate.x)


@settings(max_examples=15, deadline=None)
@given(index=st.integers(0, 10_000), n_uav=st.sampled_from([2, 3]))
def test_hypotheses_stay_a_normalised_pruned_ordered_set(index, n_uav):
    """Whatever the geometry: probabilities sum to 1; the leading hypothesis first (the
    most probable, or a confirmed one that keeps keep_probability), the others most
    probable first; none under the prune floor but a newborn in its first updates; at
    most max_hypotheses; and the status is one of the four."""
    from muav_core.experiments.tracksweep import SweepTask, scenario_of

    sc, seed = scenario_of(SweepTask("mc", index, n_uav, "none"))
    cfg = sc.track
    run = simulate.run_loop(sc, "ml", "trace", seed, duration_s=40.0)
    hyps = run.track.hypotheses()
    assert run.track.status in TRACK_STATUSES
    assert len(hyps) <= cfg.max_hypotheses
    if hyps:
        p = [h.probability for h in hyps]
        assert math.isclose(sum(p), 1.0, rel_tol=1e-9)
        assert p[1:] == sorted(p[1:], reverse=True)
        assert p[0] == max(p) or (run.track.status == "confirmed"
                                  and p[0] >= cfg.keep_probability)
        assert all(h.probability >= cfg.prune_probability
                   or (h.born and h.updates < 2 * cfg.confirm_epochs) for h in hyps[1:])


def test_no_prior_random_geometries_confirm_fast_and_on_the_target():
    """Ten random geometries, two receivers, no prior, as a station flies them (gate and
    integrity test on): each confirmed within 15 s, each confirmed track within 50 m of the
    truth after 120 s (the truth judges after)."""
    from muav_core.experiments.tracksweep import SweepTask, scenario_of

    for index in range(10):
        sc, seed = scenario_of(SweepTask("mc", index, 2, "none"))
        assert sc.filter.prior == "none" and sc.track.integrity
        run = simulate.run_loop(sc, "guarded", "trace", seed, duration_s=120.0)
        at = run.track.confirmed_at_s()
        assert at is not None and at <= 15.0, (index, run.track.history)
        last = run.records[-1]
        assert run.track.status == "confirmed"
        assert float(np.hypot(*(last.x[:2] - last.truth[:2]))) < 50.0, index


def test_a_late_restart_initiates_instead_of_trusting_the_stale_prior():
    """Restarted at 240 s with the t = 0 prior: the track is initiated from the epoch
    (every solution weighted by the stale prior), confirmed, and on the target."""
    run = simulate.run_loop(PAPER, "ml", "trace", duration_s=240.0 + 120.0, restart_s=240.0)
    assert run.track.initiations == 1
    assert run.track.status == "confirmed"
    last = run.records[-1]
    assert float(np.hypot(*(last.x[:2] - last.truth[:2]))) < 50.0


def test_search_box_holds_every_point_the_ranges_allow():
    truth = world.make_truth(PAPER, 0)
    meas = _epoch(PAPER, truth, 0.0)
    c, h = initiation.search_box(meas)
    x = truth.at(0.0)
    assert np.all(np.abs(x[:2] - c) <= h)
    c2, h2 = initiation.search_box(meas, (0.0, 2000.0, -3000.0, 1000.0))
    np.testing.assert_array_equal(c2, [1000.0, -1000.0])
    np.testing.assert_array_equal(h2, [1000.0, 2000.0])


def test_the_bench_epoch_rows_measure_what_they_say():
    """``muav bench``'s epoch rows: one hypothesis at 2 and 64 receivers, two alive for the
    discriminating row, and the two searches, each timed."""
    from muav_core.commands import track_rows

    by = {(r["planner"], r["n"]): r for r in track_rows("paper", 3)}
    assert set(by) == {("track+ml", 2), ("track+ml", 64), ("track+discriminate", 2),
                       ("initiation", 2), ("initiation", 250), ("watch", 2)}
    assert by[("track+ml", 2)]["hypotheses"] == by[("track+ml", 64)]["hypotheses"] == 1
    assert by[("track+discriminate", 2)]["hypotheses"] == 2
    assert all(0 < r["median_ms"] <= r["p90_ms"] for r in by.values())


Perturb = Callable[[list[RadarMeasurement]], list[RadarMeasurement]]


def _understated(
    sc: config.Scenario, scale: float, motion: str = "cv"
) -> tuple[config.Scenario, Perturb]:
    """The experiment's noise-``scale`` case: the world's measurement noise std ``scale``
    times the one the filter is told (white-noise acceleration q = 0.5 in the truth)."""
    var = scale**2
    world_sc = sc.replace(
        process_noise=config.ProcessNoise("wna", 0.5, in_truth=True),
        filter=replace(sc.filter, motion=motion),
        radar=replace(sc.radar, range_var_m2=sc.radar.range_var_m2 * var,
                      range_rate_var_m2ps2=sc.radar.range_rate_var_m2ps2 * var),
    )  # fmt: skip

    def told(meas: list[RadarMeasurement]) -> list[RadarMeasurement]:
        return [replace(m, range_std_m=m.range_std_m / scale,
                        range_rate_std_mps=m.range_rate_std_mps / scale) for m in meas]

    return world_sc, told


@pytest.mark.parametrize("motion, seed", [("cv", 5), ("cv", 16), ("cv", 17), ("imm", 0)])
def test_noise_three_times_the_assumed_on_a_young_track_is_inconsistent_not_lost(motion, seed):
    """A held track whose first epochs have innovations 3x too large (seeds a 5-epoch
    window called lost): no loss, and warned ``inconsistent`` once its window is full.
    The truth judges after: the track was held all along."""
    sc, told = _understated(PAPER.replace(duration_s=40.0), 3.0, motion)
    loop = simulate.run_loop(sc, "ml", "trace", seed, perturb=told)
    assert loop.track.losses == 0, loop.track.history
    assert loop.track.warnings and loop.track.warnings[0][1] == "inconsistent"
    assert loop.track.warnings[0][0] <= PAPER.track.integrity_window
    assert loop.track.inconsistent and loop.track.status == "confirmed"
    err = [float(np.hypot(*(r.x - r.truth)[:2])) for r in loop.records]
    assert max(err) < 30.0


def test_a_young_track_whose_target_jumps_is_lost_at_the_jump():
    """Two epochs after a fresh prior the measured target is 1.5 km away: both receivers'
    innovations are beyond the wide gate, more than any held track gives, and the track
    is lost at that epoch (the gated test, which a young track waits for, is not needed)."""
    truth = world.make_truth(PAPER, 0)
    jumped = world.Truth(dt_s=truth.dt_s, states=truth.states + np.array([1500.0, 0, 0, 0]))
    tm = TrackManager(PAPER, 0)
    statuses = [tm.step(_epoch(PAPER, truth if k < 2 else jumped, float(k))).status
                for k in range(4)]  # fmt: skip
    assert statuses[:2] == ["tentative", "tentative"] and statuses[2] == "lost"
    assert tm.losses == 1 and tm.initiations == 1  # and initiated again at the next epoch


def test_a_wrong_mirror_lock_is_called_lost_while_it_happens():
    """A Monte Carlo geometry (seed 0, run 20) in which the EKF slides onto the mirror
    branch: called lost within its first 10 s, when the truth is more than 100 m away,
    and found again (the truth judges after)."""
    from muav_core.experiments import montecarlo as mc

    sc, _ = mc.random_scenario(mc.Task(0, 20, 60.0))
    sc = sc.replace(track=replace(sc.track, integrity=True))
    run = simulate.run_loop(sc, "straight", "trace")
    lost = [t for t, s in run.track.history if s == "lost"]
    assert lost and lost[0] <= 10.0
    before = [r for r in run.records if r.t_s < lost[0]][-1]
    assert float(np.hypot(*(before.x - before.truth)[:2])) > 100.0
    last = run.records[-1]
    assert run.track.status == "confirmed" and float(np.hypot(*(last.x - last.truth)[:2])) < 30.0
