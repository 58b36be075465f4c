"""Run outputs shared by ``muav simulate`` and the ground station.

``write_run`` leaves in a directory:

- ``summary.json``: scenario, planner, cost, seed, dt_s, steps, n_vehicles,
  mean_trace_P, final_trace_P, mean_cost, pos_rmse_m, vel_rmse_mps, nees_mean,
  sqrt_pcrlb_pos_m, heading_reversals (per aircraft), planner_ms_mean, planner_ms_p99,
  ambiguous_steps (steps planned while the track was ambiguous; the error figures are over
  the others),
  wall_s (plus what the caller adds to ``meta``). Error figures are ``null`` where the
  truth is unknown. Three keys say what two of those numbers are
  (:func:`explanations`): ``criterion_definition`` and ``criterion_better``
  (``"lower"`` or ``"higher"``) for ``mean_cost`` and the step ``cost`` column,
  and ``sqrt_pcrlb_pos_definition`` (the bound's assumptions, which put it below
  ``pos_rmse_m`` by design).
- ``steps.csv``: one row per planning step (columns in :func:`csv_header`),
  floats written with 17 significant digits so every row can be re-planned
  exactly from its own columns.
- ``trajectories.png`` (aircraft, target truth and estimate, north up) and
  ``criterion.png`` (:func:`run_figures`).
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
from muav_core.config import COSTS, Scenario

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
    track_status: str = "confirmed"  # muav_core.trackmanager.TRACK_STATUSES
    hypotheses: int = 1  # live target hypotheses after the step
    p_lead: float = 1.0  # probability of the leading one, whose x, P these are
    # IMM model probabilities of the leading hypothesis (muav_core.imm.MODEL_NAMES order);
    # empty with the CV filter, and then steps.csv has no p_model_* columns.
    model_probabilities: tuple[float, ...] = ()


_TEXT_COLUMNS = ("track_status",)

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


def model_columns(records: Sequence[StepRecord]) -> list[str]:
    """``p_model_cv``, ``p_model_manoeuvre`` with an IMM (:mod:`muav_core.imm`), else none."""
    from muav_core.imm import MODEL_NAMES

    n = max((len(r.model_probabilities) for r in records), default=0)
    return [f"p_model_{name}" for name in MODEL_NAMES[:n]]


def csv_header(n_vehicles: int, models: Sequence[str] = ()) -> list[str]:
    """The steps.csv columns; ``models`` (:func:`model_columns`) come after the text one."""
    cols = ["t_s"]
    for i in range(1, n_vehicles + 1):
        cols += [f"uav{i}_{f}" for f in _UAV_FIELDS]
    cols += ["est_north_m", "est_east_m", "est_vn_mps", "est_ve_mps"]
    cols += [f"P{r}{c}" for r in range(4) for c in range(4)]
    cols += ["true_north_m", "true_east_m", "true_vn_mps", "true_ve_mps", "cost", "planner_ms"]
    cols += ["hypotheses", "p_lead", *_TEXT_COLUMNS, *models]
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
    row += [rec.hypotheses, rec.p_lead]
    return [float(v) for v in row]


def read_steps(path: str | Path) -> list[dict[str, float]]:
    """Read a steps.csv back as dicts of floats (its text column ``track_status`` left out)."""
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in r.items() if k not in _TEXT_COLUMNS}
                for r in csv.DictReader(f)]  # fmt: skip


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
    # Error figures judge the track the station held: an ambiguous step's estimate is one of
    # several hypotheses (the planner does not act on it alone), so those steps are counted
    # apart, not averaged (a run with a prior has none).
    judged = np.array([r.track_status != "ambiguous" for r in records], dtype=bool)
    out["ambiguous_steps"] = int(np.count_nonzero(~judged))
    mp = [r.model_probabilities for r in records if r.model_probabilities]
    if mp:
        from muav_core.imm import MODEL_NAMES

        arr = np.array(mp)
        out["model_probability_mean"] = {
            name: float(arr[:, j].mean()) for j, name in enumerate(MODEL_NAMES[: arr.shape[1]])
        }
        out["manoeuvre_model_steps"] = int(np.count_nonzero(arr[:, -1] > 0.5))
    known = np.all(np.isfinite(truth), axis=1)
    if known.all() and judged.any():
        x, truth, P = x[judged], truth[judged], P[judged]
        records = [r for r, j in zip(records, judged, strict=True) if j]
        e = x - truth
        out["pos_rmse_m"] = float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1))))
        out["vel_rmse_mps"] = float(np.sqrt(np.mean(np.sum(e[:, 2:] ** 2, axis=1))))
        out["nees_mean"] = float(np.mean(np.einsum("ki,kij,kj->k", e, np.linalg.inv(P), e)))
        bound = pcrlb_bound(scenario, records)
        out["sqrt_pcrlb_pos_m"] = float(np.sqrt(np.mean(bound[:, 0, 0] + bound[:, 1, 1])))
    return out


def pcrlb_bound(scenario: Scenario, records: Sequence[StepRecord]) -> F64:
    """PCRLB ``J_k^{-1}`` (K, 4, 4) along the records' truth and the aircraft's paths.

    The truth's own process noise: none unless ``process_noise.in_truth``
    (:func:`muav_core.pcrlb.pcrlb_sequence`). The truth must be known at every step.
    """
    truth = np.array([r.truth for r in records])
    pn = scenario.process_noise
    Q = motion.process_noise(pn, scenario.dt_s) if pn.in_truth else np.zeros((4, 4))
    return pcrlb.pcrlb_sequence(
        np.diag(np.asarray(scenario.filter.initial_std) ** 2),
        motion.transition(scenario.dt_s),
        Q,
        truth,
        [r.uav_pos_m for r in records],
        [r.uav_vel_mps for r in records],
        scenario.radar.range_var_m2,
        scenario.radar.range_rate_var_m2ps2,
    )


@dataclass(frozen=True)
class Criterion:
    """What a cost's recorded value (``cost`` column, ``mean_cost``) is.

    ``symbol`` (matplotlib mathtext) and ``unit`` label plots; ``better`` is
    ``"lower"`` or ``"higher"``.
    """

    symbol: str
    unit: str
    better: str
    definition: str


def criterion(cost: str, scenario: Scenario) -> Criterion:
    """The natural value of ``cost`` a planner records at its command (paper section III).

    ``trace`` and ``entropy`` are minimised, ``info`` (a log-determinant) maximised:
    the planners minimise :data:`muav_core.costs.SENSE` times this value.
    """
    if cost == "trace":
        w = ", ".join(f"{x:g}" for x in scenario.planner.trace_weights)
        return Criterion(
            symbol="tr $P_{k+1|k+1}$",
            unit="m² + (m/s)²",
            better="lower",
            definition=(
                "trace: tr(W P_{k+1|k+1}), the covariance the planner predicts after the next "
                "measurement from its commanded headings (paper eqs. 10-12), "
                f"W = diag(planner.trace_weights) = diag({w}); position variances in m^2 plus "
                "velocity variances in (m/s)^2. Minimised: lower is better."
            ),
        )
    if cost == "info":
        n = scenario.planner.info_horizon
        return Criterion(
            symbol=f"ln det $J_{{k+{n},k}}$",
            unit="ln(s⁴/m⁸)",
            better="higher",
            definition=(
                f"info: ln det J_{{k+{n},k}} (natural log), the information the commanded "
                f"headings receive over the next n = {n} step(s) (paper eq. 13, "
                "n = planner.info_horizon), J in the state's SI units (north, east in m; "
                "vn, ve in m/s), so det J is in s^4/m^8 and its log is usually negative. "
                "Maximised: higher is better (muav paper plots det J itself)."
            ),
        )
    if cost == "entropy":
        return Criterion(
            symbol="H(x|y)",
            unit="nats",
            better="lower",
            definition=(
                "entropy: H(x|y) = 0.5 ln((2 pi e)^4 det P_{k+1|k+1}) in nats (paper eq. 14), "
                "the differential entropy of the covariance the planner predicts after the "
                "next measurement from its commanded headings, P in the state's SI units. "
                "Minimised: lower is better."
            ),
        )
    raise ValueError(f"unknown cost {cost!r}")


def pcrlb_definition(scenario: Scenario) -> str:
    """What ``sqrt_pcrlb_pos_m`` is, and why it lies below ``pos_rmse_m``."""
    head = (
        "sqrt_pcrlb_pos_m: square root of the time average of the position part "
        "(P_nn + P_ee, m^2) of the posterior Cramer-Rao lower bound, evaluated along the true "
        "target trajectory and the aircraft's realised paths (Tichavsky recursion, prior "
        "filter.initial_std). "
    )
    if scenario.process_noise.in_truth:
        return head + (
            "It uses the truth's own process noise (process_noise.in_truth = true), the Q "
            "the filter assumes: pos_rmse_m above it is what the EKF loses."
        )
    return head + (
        "It assumes a noiseless truth trajectory, as this scenario's truth is "
        "(process_noise.in_truth = false), while the filter assumes process noise Q and keeps "
        "discounting old measurements: the bound keeps falling, so it lies below pos_rmse_m "
        "by design and is not a level the EKF can reach."
    )


def explanations(scenario: Scenario, cost: str | None) -> dict[str, str]:
    """The summary keys that define ``mean_cost`` and ``sqrt_pcrlb_pos_m`` (module docstring)."""
    out: dict[str, str] = {}
    if cost is not None:
        c = criterion(cost, scenario)
        out["criterion_definition"] = (
            c.definition + " mean_cost is its average over the plannable steps."
        )
        out["criterion_better"] = c.better
    out["sqrt_pcrlb_pos_definition"] = pcrlb_definition(scenario)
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
    cost = meta.get("cost")
    summary.update(explanations(scenario, cost if cost in COSTS else None))
    n = scenario.n_vehicles
    models = model_columns(records)
    with open(out / "steps.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(csv_header(n, models))
        for rec in records:
            extra = [repr(float(v)) for v in rec.model_probabilities]
            extra += ["nan"] * (len(models) - len(extra))
            w.writerow([repr(v) for v in _row(rec, n)] + [rec.track_status] + extra)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if figures:
        plot_run(out, scenario, records, summary)
    return summary


def plot_run(
    out: Path, scenario: Scenario, records: Sequence[StepRecord], summary: Mapping[str, Any]
) -> None:
    """Write trajectories.png and criterion.png (:func:`run_figures`)."""
    figures = run_figures(scenario, records, summary)  # selects the Agg backend
    import matplotlib.pyplot as plt

    for name, fig in figures.items():
        fig.savefig(out / name, dpi=110)
        plt.close(fig)


def run_figures(
    scenario: Scenario, records: Sequence[StepRecord], summary: Mapping[str, Any]
) -> dict[str, Any]:
    """The run's figures by file name, unsaved.

    ``trajectories.png``: base, aircraft (circle at the start), target truth
    (diamond at the start; its ``[[target.manoeuvre]]`` segments drawn over it) and
    estimate, in metres north and east.

    ``criterion.png``, over time: (1) the criterion at each command
    (:func:`criterion`, its sense in the title); (2) the filter's ``P_{k|k}``
    split into its position (m^2) and velocity ((m/s)^2) variances, so the trace
    cost's panel (1) is not repeated; (3) where the truth is known, the position
    error beside the filter's own ``sqrt(P_nn + P_ee)`` and the PCRLB
    (:func:`pcrlb_definition`); the target's manoeuvres shaded. Axes follow
    :mod:`muav_core.plotting`: log where values span decades, spikes clipped and counted.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from muav_core import plotting

    cost = summary.get("cost")
    crit = criterion(cost, scenario) if cost in COSTS else None
    where = f"{scenario.name}: planner {summary.get('planner')}, cost {cost}"
    truth = np.array([r.truth for r in records])
    est = np.array([r.x for r in records])
    known = bool(np.isfinite(truth).all())
    rmse = summary.get("pos_rmse_m")

    fig, ax = plt.subplots(figsize=(7, 6.4))
    ax.plot(0, 0, "ko", ms=9, label="base (transmitter)")
    ids = sorted({rid for r in records for rid in r.receiver_ids})
    for rid in ids:
        pts = np.array(
            [r.uav_pos_m[r.receiver_ids.index(rid)] for r in records if rid in r.receiver_ids]
        )
        (line,) = ax.plot(pts[:, 1], pts[:, 0], "-", lw=1.2, label=f"UAV {rid}")
        ax.plot(pts[0, 1], pts[0, 0], "o", ms=10, mfc="none", color=line.get_color())
    ax.plot([], [], "o", ms=10, mfc="none", color="0.4", label="start of each UAV")
    t_rec = np.array([r.t_s for r in records])
    manoeuvres = scenario.target.manoeuvre
    if known:
        ax.plot(truth[:, 1], truth[:, 0], "k--", lw=1, label="target truth")
        ax.plot(truth[0, 1], truth[0, 0], "kD", ms=9, label="target start")
        for j, m in enumerate(manoeuvres):
            seg = (t_rec >= m.t_s) & (t_rec <= m.end_s)
            if np.any(seg):
                ax.plot(truth[seg, 1], truth[seg, 0], "-", color="C1", lw=4, alpha=0.6,
                        label="target manoeuvre" if j == 0 else None)  # fmt: skip
    ax.plot(est[:, 1], est[:, 0], "r:", lw=1.2, label="target estimate")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    sub = (
        f"estimate (red) should lie on the truth (black): position RMSE {rmse:.3g} m, "
        "lower is better"
        if known and rmse is not None
        else "truth unknown: estimate only"
    )
    ax.set_title(f"{where}\n{sub}", fontsize=10)
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    figures: dict[str, Any] = {"trajectories.png": fig}

    t = np.array([r.t_s for r in records])
    c = np.array([r.cost for r in records], dtype=np.float64)
    P = np.array([r.P for r in records])
    var_pos = P[:, 0, 0] + P[:, 1, 1]
    var_vel = P[:, 2, 2] + P[:, 3, 3]
    n_panels = 3 if known else 2
    fig, axes = plt.subplots(n_panels, 1, figsize=(8, 3.0 * n_panels + 0.6), sharex=True)
    a1, a2 = axes[0], axes[1]
    a1.plot(t, c, color="C0")
    r1 = plotting.axis_range(c)
    plotting.draw_range(a1, r1, [(t, c, "C0")])
    if crit is None:
        a1.set_ylabel("criterion")
        a1.set_title("criterion at each command")
    else:
        a1.set_ylabel(f"{crit.symbol} [{crit.unit}]")
        a1.set_title(
            f"criterion at each command: {crit.symbol}, {crit.better} is better", fontsize=10
        )
    n_nan = int(np.count_nonzero(np.isnan(c)))
    if n_nan:
        note = f"{n_nan} unplannable step(s): no value"
        a1.text(0.01, 0.03, note, transform=a1.transAxes, fontsize=8)
    a2.plot(t, var_pos, color="C1", label="position: $P_{nn} + P_{ee}$ [m²]")
    a2.plot(t, var_vel, color="C2", label="velocity: $P_{vn,vn} + P_{ve,ve}$ [(m/s)²]")
    r2 = plotting.axis_range([var_pos, var_vel])
    plotting.draw_range(a2, r2, [(t, var_pos, "C1"), (t, var_vel, "C2")])
    a2.set_ylabel("variance [m², (m/s)²]")
    a2.set_title("filter covariance $P_{k|k}$ after each update, lower is better", fontsize=10)
    a2.legend(fontsize=8, loc="upper left")
    if known:
        a3 = axes[2]
        err = np.hypot(*(est[:, :2] - truth[:, :2]).T)
        sd = np.sqrt(var_pos)
        bound = pcrlb_bound(scenario, records)
        sb = np.sqrt(bound[:, 0, 0] + bound[:, 1, 1])
        a3.plot(t, err, color="C3", lw=0.8, alpha=0.7, label=f"position error (RMSE {rmse:.3g} m)")
        a3.plot(t, sd, color="C1", ls="--", label="filter's $\\sqrt{P_{nn} + P_{ee}}$")
        a3.plot(
            t,
            sb,
            color="k",
            ls=":",
            label=f"sqrt PCRLB, noiseless truth (RMS {summary.get('sqrt_pcrlb_pos_m'):.3g} m)"
            if not scenario.process_noise.in_truth
            else f"sqrt PCRLB (RMS {summary.get('sqrt_pcrlb_pos_m'):.3g} m)",
        )
        r3 = plotting.axis_range([err, sd, sb])
        plotting.draw_range(a3, r3, [(t, err, "C3"), (t, sd, "C1"), (t, sb, "k")])
        a3.set_ylabel("position [m]")
        bound_note = (
            "the bound assumes a noiseless truth trajectory: below the error by design"
            if not scenario.process_noise.in_truth
            else "the bound uses the truth's own process noise"
        )
        a3.set_title(f"position error, lower is better\n({bound_note})", fontsize=10)
        a3.legend(fontsize=8, loc="best", framealpha=0.85)
    for a in axes:
        a.grid(True, which="both", alpha=0.3)
        for j, m in enumerate(manoeuvres):  # the target's manoeuvres, shaded
            a.axvspan(m.t_s, m.end_s, color="C1", alpha=0.15,
                      label="target manoeuvre" if j == 0 and a is axes[-1] else None)
    if manoeuvres:
        axes[-1].legend(fontsize=8, loc="best", framealpha=0.85)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(where, fontsize=11)
    fig.tight_layout()
    figures["criterion.png"] = fig
    return figures
