"""The scalar sequential PDA against the array functions applied receiver after receiver."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from muav_core import association, world
from muav_core.config import Scenario
from muav_core.types import FloatArray, RadarMeasurement


def _reference(
    x: FloatArray, P: FloatArray, groups: dict[int, list[RadarMeasurement]], p_detect: float,
    p_gate: float, gate: float, lam: float,
) -> tuple[FloatArray, FloatArray, list[tuple[int, tuple[bool, ...], float]]]:
    """``_receiver_terms``, ``weights`` and ``pda_update`` in turn, on arrays."""
    out = []
    for rid, dets in groups.items():
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            H, nu, S, _R = association._receiver_terms(x, P, dets)
            if not np.all(np.isfinite(S)) or not np.linalg.det(S) > 0:
                out.append((rid, tuple(False for _ in dets), math.nan))
                continue
            a = association.weights(nu, S, p_detect, p_gate, gate, lam)
        ok = tuple(bool(v) for v in a.validated)
        if not any(ok):
            out.append((rid, ok, math.nan))
            continue
        x, P = association.pda_update(x, P, H, nu, S, a)
        out.append((rid, ok, float(np.min(a.d2[a.validated]))))
    return x, P, out


def _epoch(paper: Scenario, seed: int, k: int, n_rx: int, clutter: float,
           p_detect: float) -> tuple[Scenario, dict[int, list[RadarMeasurement]]]:  # fmt: skip
    radar = dataclasses.replace(paper.radar, p_detect=p_detect, clutter_per_epoch=clutter)
    sc = dataclasses.replace(paper, radar=radar)
    truth = world.make_truth(sc, seed)
    rng = np.random.default_rng([seed, k])
    meas = []
    for i in range(n_rx):
        a = 2.0 * math.pi * i / n_rx
        meas += world.scan(sc, seed, truth, float(k), i + 1, 3000.0 * math.cos(a),
                           3000.0 * math.sin(a), *(10.0 * rng.standard_normal(2)))  # fmt: skip
    return sc, association.by_receiver(meas)


@pytest.mark.parametrize(("n_rx", "clutter", "p_detect"),
                         [(2, 2.0, 0.8), (25, 2.0, 0.8), (250, 2.0, 1.0), (40, 0.0, 0.7),
                          (60, 6.0, 0.9)])  # fmt: skip
def test_the_scalar_update_is_the_array_update_to_rounding(
    paper: Scenario, n_rx: int, clutter: float, p_detect: float
) -> None:
    for seed in range(3):
        sc, groups = _epoch(paper, seed, 5 + seed, n_rx, clutter, p_detect)
        rng = np.random.default_rng(seed)
        # A prior off the truth by tens of metres, with a covariance that is not diagonal.
        x0 = world.make_truth(sc, seed).at(5.0 + seed) + rng.normal(0.0, [30, 30, 3, 3])
        A = rng.standard_normal((4, 4))
        P0 = np.diag([900.0, 900.0, 9.0, 9.0]) + 5.0 * A @ A.T
        lam = (clutter / (sc.radar.window_range_m * sc.radar.window_range_rate_mps)
               if clutter else 0.0)  # fmt: skip
        gate = 9.21  # chi-square(2) at 0.99
        xr, Pr, ref = _reference(x0, P0, groups, p_detect, 0.99, gate, lam)
        xs, Ps, got = association.sequential_pda(x0, P0, groups, p_detect, 0.99, gate, lam)
        assert [(o.receiver_id, o.validated) for o in got] == [(r, v) for r, v, _ in ref]
        for o, (_r, _v, d2) in zip(got, ref, strict=True):
            assert (math.isnan(o.d2_min) and math.isnan(d2)) or o.d2_min == pytest.approx(
                d2, rel=1e-12, abs=1e-12)
        assert any(o.applied for o in got)
        assert not clutter or any(not all(o.validated) for o in got)  # the gate did cut
        np.testing.assert_allclose(xs, xr, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(Ps, Pr, rtol=1e-12, atol=1e-9 * float(np.max(np.abs(Pr))))


def test_a_receiver_whose_innovation_covariance_is_not_one_is_missed(paper: Scenario) -> None:
    _sc, groups = _epoch(paper, 0, 3, 3, 1.0, 0.9)
    x0 = np.array([1000.0, -1000.0, 0.0, 20.0])
    P = np.full((4, 4), np.nan)  # no covariance at all: every receiver's S is NaN
    xs, Ps, got = association.sequential_pda(x0, P, groups, 0.9, 0.99, 9.21, 1e-4)
    assert all(not o.applied and math.isnan(o.d2_min) for o in got)
    np.testing.assert_array_equal(xs, x0)


def test_values_near_the_float64_limit_take_the_array_path(paper: Scenario) -> None:
    _sc, groups = _epoch(paper, 0, 3, 4, 1.0, 0.9)
    x0 = np.array([1e200, -1e200, 1e150, 20.0])
    P0 = np.eye(4) * 1e300
    xr, Pr, ref = _reference(x0, P0, groups, 0.9, 0.99, 9.21, 1e-4)
    xs, Ps, got = association.sequential_pda(x0, P0, groups, 0.9, 0.99, 9.21, 1e-4)
    assert [(o.receiver_id, o.validated) for o in got] == [(r, v) for r, v, _ in ref]
    np.testing.assert_array_equal(np.isfinite(xs), np.isfinite(xr))


@pytest.mark.parametrize(("n_rx", "clutter", "p_detect"), [(25, 2.0, 0.8), (250, 2.0, 1.0),
                                                          (40, 0.0, 0.7)])  # fmt: skip
def test_the_scan_likelihood_is_the_array_one_to_rounding(
    paper: Scenario, n_rx: int, clutter: float, p_detect: float
) -> None:
    for seed in range(3):
        sc, groups = _epoch(paper, seed, 7, n_rx, clutter, p_detect)
        x0 = world.make_truth(sc, seed).at(7.0) + np.array([20.0, -15.0, 1.0, -2.0])
        P0 = np.diag([400.0, 400.0, 4.0, 4.0])
        lam = (clutter / (sc.radar.window_range_m * sc.radar.window_range_rate_mps)
               if clutter else 0.0)  # fmt: skip
        ref = 0.0
        for dets in groups.values():
            _H, nu, S, _R = association._receiver_terms(x0, P0, dets)
            ref += association.receiver_log_likelihood(nu, S, p_detect, 0.99, 9.21, lam)
        meas = [m for dets in groups.values() for m in dets]
        got = association.scan_log_likelihood(x0, P0, meas, p_detect, 0.99, 9.21, lam)
        assert got == pytest.approx(ref, rel=1e-12, abs=1e-9)
