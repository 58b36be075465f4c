"""Per-run figures shared by ``muav paper`` and ``muav montecarlo``.

The *comparison value* of a criterion is the quantity the paper plots in
Figs. 3-5 (right): ``trace P_{k+1|k+1}``, the received information
``det J_{k+1,k}`` (our planners record its log, we exponentiate it) and the
conditional entropy ``H(x|y)``. Its time average over a run is what the
failure definition and the ML/brute ratio compare.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from muav_core import measurement, report
from muav_core.config import Scenario
from muav_core.report import StepRecord

F64 = NDArray[np.float64]

COMPARISON_LABEL = {
    "trace": "trace P_{k+1|k+1}",
    "info": "det J_{k+1,k}",
    "entropy": "H(x|y) [nats]",
}


FIGURES = (
    "criterion_mean",
    "mean_trace_P",
    "final_trace_P",
    "pos_rmse_m",
    "vel_rmse_mps",
    "nees_mean",
    "sqrt_pcrlb_pos_m",
    "min_sep_m",
    "log10_worst_cond_HtH",
    "planner_ms_mean",
    "planner_ms_p99",
)
"""Keys of :func:`run_figures`, in order."""


def criterion_series(cost: str, records: Sequence[StepRecord]) -> F64:
    """Comparison value of the planner's own criterion at every step (module docstring)."""
    c = np.array([r.cost for r in records], dtype=np.float64)
    if cost == "info":
        return np.asarray(np.exp(c), dtype=np.float64)
    return c


def time_averaged(cost: str, records: Sequence[StepRecord]) -> float:
    """Time average of :func:`criterion_series`."""
    return float(np.mean(criterion_series(cost, records)))


def min_separation_m(records: Sequence[StepRecord]) -> float:
    """Smallest distance between any two aircraft over the run (inf for one aircraft)."""
    best = math.inf
    for r in records:
        p = r.uav_pos_m
        if p.shape[0] < 2:
            continue
        d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=-1))
        iu = np.triu_indices(p.shape[0], 1)
        best = min(best, float(d[iu].min()))
    return best


def hth_condition(records: Sequence[StepRecord]) -> F64:
    """Condition number of ``H^T H`` at every step.

    ``H`` is the stacked range / range-rate Jacobian at the estimate the decision
    used and the receivers' positions and velocities at that epoch
    (:func:`muav_core.measurement.jacobian`). Range rows are in m/m and
    range-rate rows mix 1/s and m/m, so the number depends on units; it is
    compared between runs, never against an absolute threshold. ``inf`` where
    ``H^T H`` is singular.
    """
    out = np.empty(len(records))
    for k, r in enumerate(records):
        H = measurement.jacobian(r.x, r.uav_pos_m, r.uav_vel_mps)
        s = np.linalg.svd(H, compute_uv=False)
        out[k] = math.inf if s[-1] <= 0.0 else float((s[0] / s[-1]) ** 2)
    return out


def run_figures(scenario: Scenario, cost: str, records: Sequence[StepRecord]) -> dict[str, Any]:
    """Everything the reports tabulate about one closed-loop run."""
    s = report.summarize(scenario, records)
    cond = hth_condition(records)
    return {
        "criterion_mean": time_averaged(cost, records),
        "mean_trace_P": s["mean_trace_P"],
        "final_trace_P": s["final_trace_P"],
        "pos_rmse_m": s["pos_rmse_m"],
        "vel_rmse_mps": s["vel_rmse_mps"],
        "nees_mean": s["nees_mean"],
        "sqrt_pcrlb_pos_m": s["sqrt_pcrlb_pos_m"],
        "min_sep_m": min_separation_m(records),
        "log10_worst_cond_HtH": float(np.log10(np.max(cond))),
        "planner_ms_mean": s["planner_ms_mean"],
        "planner_ms_p99": s["planner_ms_p99"],
    }
