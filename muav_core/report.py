"""Run outputs shared by ``muav simulate`` and the ground station.

``write_run`` leaves in a directory:

- ``summary.json``: scenario, planner, cost, seed, dt_s, steps, n_vehicles,
  mean_trace_P, final_trace_P, mean_cost, pos_rmse_m, vel_rmse_mps, nees_mean,
  sqrt_pcrlb_pos_m, heading_reversals (per aircraft), planner_ms_mean, planner_ms_p99,
  wall_s (plus what the caller adds to ``meta``). Error figures are ``null`` where the
  truth is unknown.
- ``steps.csv``: one row per planning step (columns in :func:`csv_header`),
  floats written with 17 significant digits so every row can be re-planned
  exactly from its own columns.
- ``trajectories.png`` and ``criterion.png``.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from muav_core import metrics, motion, pcrlb
from muav_core.config import Scenario

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class StepRecord:
    """One planning step: the state at the decision and what it commanded.

    Arrays over receivers follow ``receiver_ids`` (MAVLink sysids, 1..N).
    ``x, P`` are the ``x_{k|k}, P_{k|k}`` the decision used; ``truth`` is NaN
    where unknown (e.g. real or SITL aircraft).
    """

    t_s: float
    receiver_ids: tuple[int, ...]
    uav_pos_m: F64
    uav_vel_mps: F64
    uav_heading_rad: F64
    uav_airspeed_mps: F64
    prev_cmd_rad: F64
    cmd_heading_rad: F64
    x: F64
    P: F64
    truth: F64
    cost: float
    planner_ms: float


_UAV_FIELDS = (
    "north_m",
    "east_m",
    "heading_rad",
    "cmd_heading_rad",
    "prev_cmd_rad",
    "airspeed_mps",
    "vn_mps",
    "ve_mps",
)


def csv_header(n_vehicles: int) -> list[str]:
    cols = ["t_s"]
    for i in range(1, n_vehicles + 1):
        cols += [f"uav{i}_{f}" for f in _UAV_FIELDS]
    cols += ["est_north_m", "est_east_m", "est_vn_mps", "est_ve_mps"]
    cols += [f"P{r}{c}" for r in range(4) for c in range(4)]
    cols += ["true_north_m", "true_east_m", "true_vn_mps", "true_ve_mps", "cost", "planner_ms"]
    return cols


def _row(rec: StepRecord, n_vehicles: int) -> list[float]:
    row = [rec.t_s]
    where = {rid: j for j, rid in enumerate(rec.receiver_ids)}
    for i in range(1, n_vehicles + 1):
        j = where.get(i)
        if j is None:
            row += [math.nan] * len(_UAV_FIELDS)
        else:
            row += [
                rec.uav_pos_m[j, 0],
                rec.uav_pos_m[j, 1],
                rec.uav_heading_rad[j],
                rec.cmd_heading_rad[j],
                rec.prev_cmd_rad[j],
                rec.uav_airspeed_mps[j],
                rec.uav_vel_mps[j, 0],
                rec.uav_vel_mps[j, 1],
            ]
    row += list(rec.x) + list(rec.P.reshape(16)) + list(rec.truth) + [rec.cost, rec.planner_ms]
    return [float(v) for v in row]


def read_steps(path: str | Path) -> list[dict[str, float]]:
    """Read a steps.csv back as dicts of floats."""
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def heading_reversals(records: Sequence[StepRecord]) -> dict[str, int]:
    """Per aircraft: consecutive commands more than 150 degrees apart
    (:func:`muav_core.metrics.count_reversals`; a step without it breaks the sequence)."""
    ids = sorted({rid for r in records for rid in r.receiver_ids})
    cmds = {rid: np.full(len(records), np.nan) for rid in ids}
    for k, r in enumerate(records):
        for rid, c in zip(r.receiver_ids, r.cmd_heading_rad, strict=True):
            cmds[rid][k] = c
    return {str(rid): metrics.count_reversals(cmds[rid]) for rid in ids}


def summarize(scenario: Scenario, records: Sequence[StepRecord]) -> dict[str, Any]:
    """The summary figures of a run (see the module docstring)."""
    x = np.array([r.x for r in records])
    P = np.array([r.P for r in records])
    truth = np.array([r.truth for r in records])
    tr = np.trace(P, axis1=1, axis2=2)
    cost = np.array([r.cost for r in records])
    pms = np.array([r.planner_ms for r in records])
    out: dict[str, Any] = {
        "mean_trace_P": float(tr.mean()),
        "final_trace_P": float(tr[-1]),
        # NaN marks steps that could not be planned (too few receivers): not averaged.
        "mean_cost": float(np.nanmean(cost)) if np.isfinite(cost).any() else None,
        "unplannable_steps": int(np.count_nonzero(~np.isfinite(cost))),
        "planner_ms_mean": float(pms.mean()),
        "planner_ms_p99": float(np.percentile(pms, 99)),
        "pos_rmse_m": None,
        "vel_rmse_mps": None,
        "nees_mean": None,
        "sqrt_pcrlb_pos_m": None,
        "heading_reversals": heading_reversals(records),
    }
    known = np.all(np.isfinite(truth), axis=1)
    if known.all():
        e = x - truth
        out["pos_rmse_m"] = float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1))))
        out["vel_rmse_mps"] = float(np.sqrt(np.mean(np.sum(e[:, 2:] ** 2, axis=1))))
        out["nees_mean"] = float(np.mean(np.einsum("ki,kij,kj->k", e, np.linalg.inv(P), e)))
        pn = scenario.process_noise
        Q = motion.process_noise(pn, scenario.dt_s) if pn.in_truth else np.zeros((4, 4))
        bound = pcrlb.pcrlb_sequence(
            np.diag(np.asarray(scenario.filter.initial_std) ** 2),
            motion.transition(scenario.dt_s),
            Q,
            truth,
            [r.uav_pos_m for r in records],
            [r.uav_vel_mps for r in records],
            scenario.radar.range_var_m2,
            scenario.radar.range_rate_var_m2ps2,
        )
        out["sqrt_pcrlb_pos_m"] = float(np.sqrt(np.mean(bound[:, 0, 0] + bound[:, 1, 1])))
    return out


def write_run(
    out_dir: str | Path,
    scenario: Scenario,
    meta: Mapping[str, Any],
    records: Sequence[StepRecord],
    figures: bool = True,
) -> dict[str, Any]:
    """Write summary.json, steps.csv and the figures; return the summary."""
    if not records:
        raise ValueError("no planning steps to report")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "dt_s": scenario.dt_s,
        "steps": len(records),
        "n_vehicles": scenario.n_vehicles,
    }
    summary.update(meta)
    summary.update(summarize(scenario, records))
    n = scenario.n_vehicles
    with open(out / "steps.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(csv_header(n))
        for rec in records:
            w.writerow([repr(v) for v in _row(rec, n)])
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if figures:
        plot_run(out, scenario, records, summary)
    return summary


def plot_run(
    out: Path, scenario: Scenario, records: Sequence[StepRecord], summary: Mapping[str, Any]
) -> None:
    """trajectories.png (base, aircraft, truth, estimate) and criterion.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    title = f"{scenario.name}: {summary.get('planner')} / {summary.get('cost')}"
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(0, 0, "ko", ms=9, label="base (transmitter)")
    ids = sorted({rid for r in records for rid in r.receiver_ids})
    for rid in ids:
        pts = np.array(
            [r.uav_pos_m[r.receiver_ids.index(rid)] for r in records if rid in r.receiver_ids]
        )
        (line,) = ax.plot(pts[:, 1], pts[:, 0], "-", lw=1.2, label=f"UAV {rid}")
        ax.plot(pts[0, 1], pts[0, 0], "o", ms=10, mfc="none", color=line.get_color())
    truth = np.array([r.truth for r in records])
    est = np.array([r.x for r in records])
    if np.isfinite(truth).all():
        ax.plot(truth[:, 1], truth[:, 0], "k--", lw=1, label="target truth")
        ax.plot(truth[0, 1], truth[0, 0], "kD", ms=9)
    ax.plot(est[:, 1], est[:, 0], "r:", lw=1.2, label="target estimate")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "trajectories.png", dpi=110)
    plt.close(fig)

    t = np.array([r.t_s for r in records])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    a1.plot(t, [r.cost for r in records])
    a1.set_ylabel(f"criterion ({summary.get('cost')})")
    a1.set_title(title)
    a2.plot(t, [float(np.trace(r.P)) for r in records])
    a2.set_ylabel("trace P_k|k")
    a2.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "criterion.png", dpi=110)
    plt.close(fig)
