"""Manoeuvring targets, scans with missed detections and clutter, PDA and the IMM, in process."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from muav_core import config, costs, report, simulate, world
from muav_core.imm import ImmTracker
from muav_core.tracker import Tracker

REPO = Path(__file__).resolve().parents[2]
PAPER = config.paper_scenario()


def _with_target(**target: object) -> dict[str, object]:
    data = tomllib.loads((REPO / "scenarios" / "paper.toml").read_text("utf-8"))
    data["target"] = {**data["target"], **target}
    return data


@pytest.mark.parametrize("tables, says", [
    ([{"t_s": 10.0}], "[[target.manoeuvre]] #1 duration_s: required key missing"),
    ([{"t_s": 10.0, "duration_s": 5.0, "turn_rate_dps": 91.0}],
     "[[target.manoeuvre]] #1 turn_rate_dps = 91.0: must be in [-90, 90]"),
    ([{"t_s": 10.0, "duration_s": 5.0, "accel_mps2": math.nan}],
     "[[target.manoeuvre]] #1 accel_mps2 = nan: must be a finite number"),
    ([{"t_s": 10.0, "duration_s": 20.0}, {"t_s": 25.0, "duration_s": 5.0}],
     "[[target.manoeuvre]] #2 t_s = 25.0: must be at least 30 s"),
    ([{"t_s": 10.0, "duration_s": 20.0, "accel_mps2": -2.0}],
     "[[target.manoeuvre]] #1 accel_mps2 = -2.0: the speed would fall below 0"),
    ([{"t_s": 10.0, "duration_s": 2.0, "turn": 3.0}],
     "[[target.manoeuvre]] #1 turn: unknown key (known: t_s, duration_s, turn_rate_dps"),
])  # fmt: skip
def test_a_bad_manoeuvre_is_one_line_naming_its_key(tables, says):
    with pytest.raises(config.ConfigError) as err:
        config.from_mapping(_with_target(manoeuvre=tables))
    assert str(err.value).startswith(says), str(err.value)


def test_the_shipped_manoeuvre_scenarios_load():
    for name in ("manoeuvre.toml", "manoeuvre-clutter.toml"):
        sc = config.from_toml(REPO / "scenarios" / name)
        assert sc.target.manoeuvre and sc.filter.motion == "imm"
    assert config.from_toml(REPO / "scenarios" / "manoeuvre-clutter.toml").radar.p_detect < 1


def _integrate(x0: np.ndarray, t1: float, man: tuple[config.Manoeuvre, ...]) -> np.ndarray:
    """Midpoint integration of speed and heading at 1e-3 s (independent of the closed form)."""
    n, e = x0[0], x0[1]
    v, psi = math.hypot(x0[2], x0[3]), math.atan2(x0[3], x0[2])
    dt = 1e-3
    for i in range(int(round(t1 / dt))):
        tm = (i + 0.5) * dt
        seg = next((m for m in man if m.t_s <= tm < m.end_s), None)
        w = math.radians(seg.turn_rate_dps) if seg else 0.0
        a = seg.accel_mps2 if seg else 0.0
        vm, pm = v + 0.5 * a * dt, psi + 0.5 * w * dt
        n += vm * math.cos(pm) * dt
        e += vm * math.sin(pm) * dt
        v += a * dt
        psi += w * dt
    return np.array([n, e, v * math.cos(psi), v * math.sin(psi)])


def test_the_truth_follows_each_segment_in_closed_form():
    man = (config.Manoeuvre(5.0, 10.0, 9.0, 0.5), config.Manoeuvre(20.0, 4.0, -20.0, 0.0))
    x0 = np.array([1000.0, -1000.0, 0.0, 20.0])
    got = world.propagate(x0, 0.0, 30.0, man)
    assert np.allclose(got, _integrate(x0, 30.0, man), atol=1e-6)
    # a 90 degree right turn from east ends heading south, speed changed by a t
    end = world.propagate(x0, 0.0, 15.0, (config.Manoeuvre(5.0, 10.0, 9.0, 0.5),))
    assert math.isclose(math.degrees(math.atan2(end[3], end[2])), 180.0, abs_tol=1e-9)
    assert math.isclose(math.hypot(end[2], end[3]), 25.0, rel_tol=1e-12)
    # composition: stepping through any split point gives the same state
    mid = world.propagate(x0, 0.0, 12.345, man)
    assert np.allclose(world.propagate(mid, 12.345, 30.0, man), got, atol=1e-9)


def test_without_manoeuvres_or_clutter_the_world_is_todays():
    truth = world.make_truth(PAPER, 3)
    assert not truth.manoeuvres
    A = np.eye(4)
    A[0, 2] = A[1, 3] = PAPER.dt_s
    assert np.array_equal(truth.states[5], A @ truth.states[4])
    one = world.scan(PAPER, 3, truth, 4.0, 1, 100.0, 200.0, 10.0, 0.0)
    assert one == [world.synthesize(PAPER, 3, truth, 4.0, 1, 100.0, 200.0, 10.0, 0.0)]


def test_a_scan_misses_and_clutters_at_the_configured_rates():
    sc = PAPER.replace(radar=dataclasses.replace(PAPER.radar, p_detect=0.7,
                                                 clutter_per_epoch=1.5))  # fmt: skip
    truth = world.make_truth(sc, 1)
    true_n, false_n, epochs = 0, 0, 400
    for k in range(epochs):
        true = world.synthesize(sc, 1, truth, float(k), 2, 500.0, 0.0, 0.0, 10.0)
        dets = world.scan(sc, 1, truth, float(k), 2, 500.0, 0.0, 0.0, 10.0)
        true_n += sum(1 for d in dets if d == true)
        false_n += sum(1 for d in dets if d != true)
        for d in dets:
            assert abs(d.range_m - true.range_m) < sc.radar.window_range_m
    assert abs(true_n / epochs - 0.7) < 4 * math.sqrt(0.21 / epochs)
    assert abs(false_n / epochs - 1.5) < 4 * math.sqrt(1.5 / epochs)


def test_the_planners_information_is_scaled_by_p_detect():
    est = simulate.TargetEstimate(0.0, np.array([1000.0, -1000.0, 0.0, 20.0]), np.eye(4) * 50)
    pos, v = np.array([[1500.0, 50.0], [-2000.0, -2000.0]]), np.array([10.0, 10.0])
    pd = PAPER.replace(radar=dataclasses.replace(PAPER.radar, p_detect=0.8))
    p1 = costs.make_problem(est, pos, v, PAPER, "trace")
    p8 = costs.make_problem(est, pos, v, pd, "trace")
    hd = np.array([[0.3, -1.2], [2.0, 0.1]])
    i1, i8 = costs.uav_information(p1, hd), costs.uav_information(p8, hd)
    assert np.allclose(i8, costs.detection_scaled_information(i1, [0.8, 0.8]), rtol=1e-12)
    assert p1.inv_var_range == 1.0 / PAPER.radar.range_var_m2  # the paper's, to the bit


def _imm_scenario(**radar: float) -> config.Scenario:
    return PAPER.replace(
        duration_s=200.0,
        target=dataclasses.replace(PAPER.target,
                                   manoeuvre=(config.Manoeuvre(100.0, 10.0, 9.0, 0.0),)),
        process_noise=config.ProcessNoise("wna", 0.5),
        filter=dataclasses.replace(PAPER.filter, motion="imm"),
        radar=dataclasses.replace(PAPER.radar, **radar),
    )  # fmt: skip


def test_the_imm_holds_a_turn_and_reports_its_models(tmp_path):
    sc = _imm_scenario()
    loop = simulate.run_loop(sc, "ml", "trace", 0)
    assert loop.track.losses == 0 and loop.track.status == "confirmed"
    mp = np.array([r.model_probabilities for r in loop.records])
    assert np.allclose(mp.sum(axis=1), 1.0)
    t = np.array([r.t_s for r in loop.records])
    # the manoeuvre model takes over in the turn, and gives it back after
    assert mp[(t >= 103) & (t < 112), 1].max() > 0.5
    assert mp[t > 180, 1].max() < 0.5
    err = np.hypot(*np.array([(r.x - r.truth)[:2] for r in loop.records]).T)
    assert err[t > 150].max() < 30.0
    summary = report.write_run(tmp_path, sc, {"cost": "trace"}, loop.records, figures=False)
    assert set(summary["model_probability_mean"]) == {"cv", "manoeuvre"}
    rows = report.read_steps(tmp_path / "steps.csv")
    assert "p_model_manoeuvre" in rows[0] and len(rows) == len(loop.records)


def test_old_steps_files_have_no_model_columns_and_still_read(tmp_path):
    loop = simulate.run_loop(PAPER.replace(duration_s=5.0), "ml", "trace", 0)
    report.write_run(tmp_path, PAPER, {"cost": "trace"}, loop.records, figures=False)
    header = (tmp_path / "steps.csv").read_text().splitlines()[0].split(",")
    assert header == report.csv_header(PAPER.n_vehicles)
    assert report.read_steps(tmp_path / "steps.csv")[0]["hypotheses"] == 1.0


def test_with_clutter_the_track_is_held_by_pda():
    sc = _imm_scenario(p_detect=0.8, clutter_per_epoch=2.0)
    loop = simulate.run_loop(sc, "ml", "trace", 1)
    assert loop.track.losses == 0 and loop.track.status == "confirmed"
    err = np.hypot(*np.array([(r.x - r.truth)[:2] for r in loop.records]).T)
    assert err[-50:].max() < 30.0
    assert loop.track.rejected["gate"] > 0  # clutter was there, and gated out


def test_a_single_detection_without_clutter_is_the_ekf_update():
    """PDA with P_D < 1, no clutter and one detection per receiver: the sequential EKF."""
    x = np.array([1000.0, -1000.0, 0.0, 20.0])
    P = np.diag([400.0, 400.0, 9.0, 9.0])
    truth = world.make_truth(PAPER, 0)
    m = world.synthesize(PAPER, 0, truth, 0.0, 1, 1500.0, 50.0, 0.0, 10.0)
    a = Tracker(x, P, 0.0, PAPER.process_noise, 1.0)
    b = Tracker(x, P, 0.0, PAPER.process_noise, 1.0, p_detect=0.5)
    a.update([m])
    b.update([m])
    assert np.allclose(a.estimate.x, b.estimate.x, atol=1e-9)
    assert np.allclose(a.estimate.P, b.estimate.P, atol=1e-9)


def test_an_imm_hypothesis_scores_its_mixture():
    x, P = np.array([1000.0, -1000.0, 0.0, 20.0]), np.diag([400.0, 400.0, 9.0, 9.0])
    imm = ImmTracker(x, P, 0.0, PAPER.process_noise, 20.0, 0.05, 1.0)
    truth = world.make_truth(PAPER, 0)
    meas = [world.synthesize(PAPER, 0, truth, 1.0, 1, 1500.0, 50.0, 0.0, 10.0),
            world.synthesize(PAPER, 0, truth, 1.0, 2, -2000.0, -2000.0, 0.0, 10.0)]
    s = imm.score(1.0, meas)
    assert imm.t_s == 0.0  # scoring does not move the filter
    imm.predict(1.0)
    lls = [m.tracker.score(1.0, meas) for m in imm._models]
    assert math.isclose(s, float(np.logaddexp.reduce(np.array(lls) + np.log(imm._imm.cbar))),
                        rel_tol=1e-12)  # fmt: skip


def test_noise_three_times_the_assumed_warns_without_a_false_loss():
    sc = PAPER.replace(duration_s=300.0, process_noise=config.ProcessNoise("wna", 0.5),
                       radar=dataclasses.replace(PAPER.radar, range_var_m2=90.0,
                                                 range_rate_var_m2ps2=90.0))  # fmt: skip

    def understate(meas):  # type: ignore[no-untyped-def]
        return [dataclasses.replace(m, range_std_m=m.range_std_m / 3,
                                    range_rate_std_mps=m.range_rate_std_mps / 3) for m in meas]

    loop = simulate.run_loop(sc, "ml", "trace", 0, perturb=understate)
    assert loop.track.inconsistent_epochs > 0
    assert [w for _t, w in loop.track.warnings] and loop.track.warnings[0][1] == "inconsistent"
    assert loop.track.losses == 0
    clean = simulate.run_loop(sc.replace(radar=PAPER.radar), "ml", "trace", 0)
    assert clean.track.inconsistent_epochs == 0


@pytest.mark.parametrize("seed", [0, 1])
def test_a_cv_filter_losing_a_turn_is_called_lost_while_it_happens(seed):
    """q = 0.5 with the CV filter in a 90 degree turn at 9 deg/s: lost within the turn's
    10 s, said so (not as inconsistent), and found again from the measurements."""
    sc = PAPER.replace(
        duration_s=200.0,
        target=dataclasses.replace(PAPER.target,
                                   manoeuvre=(config.Manoeuvre(100.0, 10.0, 9.0, 0.0),)),
        process_noise=config.ProcessNoise("wna", 0.5),
    )  # fmt: skip
    loop = simulate.run_loop(sc, "ml", "trace", seed)
    lost = [t for t, s in loop.track.history if s == "lost"]
    assert lost and 100.0 < lost[0] <= 110.0
    assert loop.track.status == "confirmed"
    last = loop.records[-1]
    assert np.hypot(*(last.x - last.truth)[:2]) < 30.0


def test_without_a_prior_a_track_is_initiated_from_scans_with_clutter():
    """The receivers that reported exactly one detection initiate; clutter does not stop it."""
    sc0 = config.from_toml(REPO / "scenarios" / "no-prior.toml")
    sc = sc0.replace(duration_s=120.0, radar=dataclasses.replace(
        sc0.radar, p_detect=0.8, clutter_per_epoch=2.0))  # fmt: skip
    loop = simulate.run_loop(sc, "ml", "trace", 1)
    assert loop.track.status == "confirmed" and loop.track.initiations >= 1
    last = loop.records[-1]
    assert np.hypot(*(last.x - last.truth)[:2]) < 30.0


def test_the_experiment_calls_a_loss_false_only_when_the_truth_held_the_track():
    """``held``: the NEES before the loss over the noise variance ratio within its 99.99%
    quantile, and the error within 100 m; a loss at the first step is not judged."""
    from muav_core.experiments.targets import held

    t = np.arange(5.0)
    err = np.array([5.0, 5.0, 5.0, 150.0, 5.0])
    nees = np.array([1.0, 100.0, 3.0, 3.0, 1.0])
    assert held(t, err, nees, 3.0, 1.0)  # judged at t = 2: NEES 3, 5 m
    assert not held(t, err, nees, 2.0, 1.0)  # NEES 100 at t = 1: the truth is outside
    assert held(t, err, nees, 2.0, 3.0)  # ... unless the noise is 3x: 100 / 9 within
    assert not held(t, err, nees, 4.0, 3.0)  # 150 m off: lost whatever the NEES
    assert not held(t, err, nees, 0.0, 1.0)  # nothing before the first step
