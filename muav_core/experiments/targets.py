"""Manoeuvring targets, missed detections and clutter: the tracker's figures, in process.

``python -m muav_core.experiments.targets [--seeds 20] [--duration 600]
[--noiseless-truth]`` flies the paper's geometry (planner ``ml``, cost ``trace``) with a
white-noise-acceleration filter of ``q = 0.5`` (the truth driven by the same noise
unless ``--noiseless-truth``) under each condition of :data:`CONDITIONS` for every
seed, and prints a Markdown table (docs/tracking.md, "Manoeuvres, missed detections and clutter").

Judged by the truth after the run, never during it:

- *RMSE*: position RMSE over the steps from ``transient_s`` (100 s) on, median and
  worst over the seeds; *ratio*: the median's over the same filter's without the
  manoeuvre and with perfect detection;
- *NEES*: mean over the seeds and the steps from ``transient_s`` on outside the
  manoeuvres and the 30 s after each, and the share of those steps whose 20-seed mean
  NEES lies in its two-sided 95% band ``chi2(4 n, {0.025, 0.975}) / n``;
- *wrong*: the final position error above 100 m; *lost online*: runs in which the
  track manager called the track lost; *false lost*: runs in which it did so while the
  track was in fact held: at the epoch before the loss the truth lies within the
  estimate's 99.99% ellipsoid, its covariance scaled by the true-to-assumed noise
  variance (:func:`held`); *inconsistent*: runs it warned of a windowed NIS failing
  while holding the track, and the median time of the first warning.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from muav_core import config, simulate
from muav_core.initiation import chi2_quantile
from muav_core.types import RadarMeasurement

TURN = config.Manoeuvre(t_s=300.0, duration_s=10.0, turn_rate_dps=9.0)
ACCEL = config.Manoeuvre(t_s=400.0, duration_s=20.0, accel_mps2=0.5)
WRONG_M = 100.0
TRANSIENT_S = 100.0
SETTLE_S = 30.0  # after a manoeuvre, the steps left out of the NEES
HELD_LEVEL = 0.9999  # the truth within this ellipsoid of the estimate: the track is held


@dataclass(frozen=True)
class Condition:
    """One row: filter motion model, manoeuvres, detection, and the noise misstated."""

    label: str
    motion: str
    manoeuvres: tuple[config.Manoeuvre, ...] = ()
    p_detect: float = 1.0
    clutter_per_epoch: float = 0.0
    noise_scale: float = 1.0  # the measurement noise std, times the one the filter assumes
    reference: str = ""  # label of the row whose median RMSE the ratio divides by


CONDITIONS = (
    Condition("CV, constant velocity", "cv"),
    Condition("CV, turn + acceleration", "cv", (TURN, ACCEL), reference="CV, constant velocity"),
    Condition("CV, noise 3x", "cv", noise_scale=3.0, reference="CV, constant velocity"),
    Condition("IMM, constant velocity", "imm"),
    Condition("IMM, turn + acceleration", "imm", (TURN, ACCEL),
              reference="IMM, constant velocity"),
    Condition("IMM, p_detect 0.8 + clutter 2", "imm", (), 0.8, 2.0,
              reference="IMM, constant velocity"),
    Condition("IMM, both", "imm", (TURN, ACCEL), 0.8, 2.0, reference="IMM, constant velocity"),
    Condition("IMM, noise 3x", "imm", noise_scale=3.0, reference="IMM, constant velocity"),
)  # fmt: skip


def scenario_for(c: Condition, duration_s: float, truth_noise: bool = True) -> config.Scenario:
    """The paper's scenario with the condition's target, filter and radar.

    ``truth_noise``: the truth is driven by the filter's white-noise acceleration too
    (``in_truth``), so that a consistent filter's NEES is in its band; without it a
    ``q = 0.5`` filter of a straight-flying truth is conservative by construction.
    """
    base = config.paper_scenario()
    var = c.noise_scale**2
    return base.replace(
        duration_s=duration_s,
        target=dataclasses.replace(base.target, manoeuvre=c.manoeuvres),
        process_noise=config.ProcessNoise(model="wna", q=0.5, in_truth=truth_noise),
        filter=dataclasses.replace(base.filter, motion=c.motion),
        radar=dataclasses.replace(
            base.radar, range_var_m2=base.radar.range_var_m2 * var,
            range_rate_var_m2ps2=base.radar.range_rate_var_m2ps2 * var,
            p_detect=c.p_detect, clutter_per_epoch=c.clutter_per_epoch,
        ),
    )  # fmt: skip


def _understate(scale: float) -> Callable[[list[RadarMeasurement]], list[RadarMeasurement]]:
    """The measurements as a filter that assumes ``1 / scale`` of their noise std sees them."""

    def f(meas: list[RadarMeasurement]) -> list[RadarMeasurement]:
        return [dataclasses.replace(m, range_std_m=m.range_std_m / scale,
                                    range_rate_std_mps=m.range_rate_std_mps / scale)
                for m in meas]  # fmt: skip

    return f


@dataclass(frozen=True)
class Outcome:
    """One run, judged by the truth."""

    t_s: np.ndarray
    err_m: np.ndarray
    nees: np.ndarray
    lost_online: bool
    inconsistent: bool
    false_lost: bool = False
    first_warned_s: float = math.nan


def fly(c: Condition, seed: int, duration_s: float, truth_noise: bool = True) -> Outcome:
    """One closed loop of the condition."""
    sc = scenario_for(c, duration_s, truth_noise)
    perturb = _understate(c.noise_scale) if c.noise_scale != 1.0 else None
    loop = simulate.run_loop(sc, "ml", "trace", seed, perturb=perturb)
    recs = loop.records
    t = np.array([r.t_s for r in recs])
    e = np.array([r.x - r.truth for r in recs])
    nees = np.einsum("ki,kij,kj->k", e, np.linalg.inv(np.array([r.P for r in recs])), e)
    lost_at = [ts for ts, status in loop.track.history if status == "lost"]
    err_m = np.hypot(e[:, 0], e[:, 1])
    false_lost = any(held(t, err_m, nees, ts, c.noise_scale) for ts in lost_at)
    warned = [ts for ts, w in loop.track.warnings if w == "inconsistent"]
    return Outcome(t, err_m, nees, loop.track.losses > 0,
                   loop.track.inconsistent_epochs > 0, false_lost,
                   warned[0] if warned else math.nan)  # fmt: skip


def held(
    t_s: np.ndarray, err_m: np.ndarray, nees: np.ndarray, lost_t_s: float, noise_scale: float
) -> bool:
    """The truth says the track was held when it was called lost at ``lost_t_s``.

    At the last step before the loss the NEES, divided by the true-to-assumed noise
    variance (a filter told ``1 / noise_scale`` of the noise std has a covariance about
    ``1 / noise_scale**2`` of its error's, while its measurements are applied), is within
    the :data:`HELD_LEVEL` quantile of 4 degrees of freedom, and the position error
    ``err_m`` within :data:`WRONG_M` (a covariance grown over gated epochs can hold an
    error the final-wrong column calls wrong). A loss at the first step (nothing before
    it) is not judged.
    """
    before = np.flatnonzero(t_s < lost_t_s)
    if not before.size:
        return False
    i = before[-1]
    bound = chi2_quantile(4, HELD_LEVEL)
    return bool(nees[i] / noise_scale**2 <= bound and err_m[i] <= WRONG_M)


def _judged(t: np.ndarray, manoeuvres: Sequence[config.Manoeuvre]) -> np.ndarray:
    keep = t >= TRANSIENT_S
    for m in manoeuvres:
        keep &= ~((t >= m.t_s) & (t < m.end_s + SETTLE_S))
    return keep


def _band(seeds: int) -> tuple[float, float]:
    """Two-sided 95% band of the mean of ``seeds`` NEES of 4 degrees of freedom."""
    return (chi2_quantile(4 * seeds, 0.025) / seeds, chi2_quantile(4 * seeds, 0.975) / seeds)


def table(seeds: int, duration_s: float, truth_noise: bool = True, progress: bool = True) -> str:
    """The Markdown table of every condition over ``seeds`` seeds."""
    rows: list[tuple[Condition, float, float, int, int, int, int, float, float, float]] = []
    medians: dict[str, float] = {}
    for c in CONDITIONS:
        outs = [fly(c, s, duration_s, truth_noise) for s in range(seeds)]
        rmse = np.array([math.sqrt(float(np.mean(o.err_m[o.t_s >= TRANSIENT_S] ** 2)))
                         for o in outs])  # fmt: skip
        wrong = sum(1 for o in outs if o.err_m[-1] > WRONG_M)
        lost = sum(1 for o in outs if o.lost_online)
        false_lost = sum(1 for o in outs if o.false_lost)
        incons = sum(1 for o in outs if o.inconsistent)
        firsts = [o.first_warned_s for o in outs if not math.isnan(o.first_warned_s)]
        first = float(np.median(firsts)) if firsts else math.nan
        n = min(len(o.t_s) for o in outs)
        t = outs[0].t_s[:n]
        keep = _judged(t, c.manoeuvres)
        nees = np.mean([o.nees[:n] for o in outs], axis=0)[keep]
        lo, hi = _band(seeds)
        in_band = float(np.mean((nees >= lo) & (nees <= hi)))
        medians[c.label] = float(np.median(rmse))
        rows.append((c, float(np.median(rmse)), float(np.max(rmse)), wrong, lost, false_lost,
                     incons, first, float(np.mean(nees)), in_band))  # fmt: skip
        if progress:
            print(f"{c.label}: done", file=sys.stderr, flush=True)
    lines = [
        "| filter, condition | RMSE median (worst) | ratio | final wrong | lost online "
        "| false lost | inconsistent warned (first, median) | mean NEES outside manoeuvres "
        "| in 95% band |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c, med, worst, wrong, lost, false_lost, incons, first, nees_mean, band in rows:
        ratio = f"{med / medians[c.reference]:.2f}" if c.reference else "-"
        warned = f"{incons}/{seeds}" + (f" ({first:.0f} s)" if incons else "")
        lines.append(f"| {c.label} | {med:.2f} ({worst:.3g}) m | {ratio} | {wrong}/{seeds} "
                     f"| {lost}/{seeds} | {false_lost}/{seeds} | {warned} | {nees_mean:.2f} "
                     f"| {100 * band:.0f}% |")  # fmt: skip
    lo, hi = _band(seeds)
    lines.append("")
    lines.append(f"95% band of a {seeds}-seed mean NEES (4 dof): [{lo:.2f}, {hi:.2f}].")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table; ``--seeds`` and ``--duration`` as the module docstring says."""
    ap = argparse.ArgumentParser(prog="python -m muav_core.experiments.targets",
                                 description=__doc__.splitlines()[0])  # fmt: skip
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--noiseless-truth", action="store_true",
                    help="the truth flies straight between manoeuvres (no process noise)")
    args = ap.parse_args(argv)
    if args.seeds < 2 or not 500.0 <= args.duration <= 1e5:
        print("targets: --seeds must be >= 2 and --duration in [500, 1e5] s (the manoeuvres "
              "end at 420 s)", file=sys.stderr)  # fmt: skip
        return 2
    print(table(args.seeds, args.duration, not args.noiseless_truth))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
