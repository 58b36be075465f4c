"""Random Monte Carlo scenarios: seeded by (seed, run) only, inside the documented area."""

from __future__ import annotations

import math

import numpy as np

from muav_core import measurement, report
from muav_core.experiments import metrics
from muav_core.experiments import montecarlo as mc


def test_random_scenario_depends_on_seed_and_index_only():
    a, ga = mc.random_scenario(mc.Task(7, 3, 30.0))
    b, gb = mc.random_scenario(mc.Task(7, 3, 30.0))
    c, gc = mc.random_scenario(mc.Task(7, 4, 30.0))
    d, gd = mc.random_scenario(mc.Task(8, 3, 30.0))
    assert a == b and ga == gb
    assert ga != gc and ga != gd
    assert a.duration_s == 30.0 and a.seed == ga["sim_seed"]


def test_random_scenarios_fill_the_area_with_the_paper_speeds():
    geos = [mc.random_scenario(mc.Task(0, i, 10.0)) for i in range(200)]
    tn = np.array([g["target_north_m"] for _, g in geos])
    te = np.array([g["target_east_m"] for _, g in geos])
    for v in (tn, te):
        assert v.min() >= 0.0 and v.max() <= 1000.0
        assert v.min() < 100.0 and v.max() > 900.0  # uniform over the whole square
    courses = np.array([g["target_course_deg"] for _, g in geos])
    assert courses.min() < 30.0 and courses.max() > 330.0
    for s, g in geos[:10]:
        assert math.isclose(math.hypot(s.target.vn_mps, s.target.ve_mps), 20.0)
        assert s.planner.grid_step_deg == 1.0  # the 1 degree brute-force reference by default
        assert all(v.speed_mps == 10.0 for v in s.vehicles)
        assert s.filter.gate_probability == 1.0
        sep = math.hypot(
            s.vehicles[0].north_m - s.vehicles[1].north_m,
            s.vehicles[0].east_m - s.vehicles[1].east_m,
        )
        assert math.isclose(sep, g["init_sep_m"])


def _rec(pos, x):
    pos = np.asarray(pos, dtype=float)
    n = pos.shape[0]
    return report.StepRecord(
        t_s=0.0,
        receiver_ids=tuple(range(1, n + 1)),
        uav_pos_m=pos,
        uav_vel_mps=np.tile([10.0, 0.0], (n, 1)),
        uav_heading_rad=np.zeros(n),
        uav_airspeed_mps=np.full(n, 10.0),
        prev_cmd_rad=np.zeros(n),
        cmd_heading_rad=np.zeros(n),
        x=np.asarray(x, dtype=float),
        P=np.eye(4),
        truth=np.asarray(x, dtype=float),
        cost=math.log(2.0),
        planner_ms=0.1,
    )


def test_geometry_metrics():
    x = [1000.0, -1000.0, 0.0, 20.0]
    far = _rec([[1500.0, 50.0], [-2000.0, -2000.0]], x)
    near = _rec([[1500.0, 50.0], [1500.0, 55.0]], x)
    assert metrics.min_separation_m([far, near]) == 5.0
    cond = metrics.hth_condition([far, near])
    H = measurement.jacobian(x, far.uav_pos_m, far.uav_vel_mps)
    assert np.isclose(cond[0], np.linalg.cond(H.T @ H), rtol=1e-6)
    # Two receivers 5 m apart see almost the same measurements: H^T H nearly singular.
    assert cond[1] > 100.0 * cond[0]
    # info: the comparison value is det J itself (the planners record its log).
    assert metrics.criterion_series("info", [far])[0] == 2.0
    assert metrics.criterion_series("trace", [far])[0] == math.log(2.0)
