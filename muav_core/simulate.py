"""The in-process closed loop: truth, measurements, tracker, planner.

One decision step (:func:`decide`) is shared with the ground station, so a run
over MAVLink in lockstep and a run in process make identical decisions. The
step sequence at epoch ``t_k = k dt``:

1. every aircraft measures the target from its own state ``S_k``;
2. the track manager (:mod:`muav_core.trackmanager`) predicts every target
   hypothesis to ``t_k`` and applies those measurements, or initiates the track
   from them when it has none;
3. the planner decides from the leading hypothesis' ``x_{k|k}, P_{k|k}`` (while
   the track is ambiguous, from all of them) and the team as the
   measurements describe it (:meth:`Team.from_measurements`), each aircraft
   within its one-step reach (:func:`scenario_turn_limits`: bank-limited
   vehicles have one, first-order ones none);
4. each aircraft flies the command as it arrives on the wire
   (:func:`muav_core.vehicle.command_on_wire`) for ``dt`` with its vehicle's
   turn model: ``S_{k+1} = advance_model(S_k, cmd_k, dt)``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from muav_core import vehicle, world
from muav_core.config import Scenario
from muav_core.geometry import wrap_pi_scalar
from muav_core.planners import PlanResult, Team, TurnLimit, plan, plan_discriminate, plan_mixture
from muav_core.report import StepRecord
from muav_core.tracker import UpdateReport
from muav_core.trackmanager import TrackManager, TrackStep
from muav_core.types import RadarMeasurement, TargetEstimate, VehicleState


@dataclass(frozen=True)
class Decision:
    """What one step decided, and from what.

    ``estimate`` is the leading hypothesis' posterior, None while there is no track
    (nothing planned: ``team`` is empty); ``track`` is the track manager's step.
    """

    estimate: TargetEstimate | None
    team: Team
    result: PlanResult
    planner_ms: float
    report: UpdateReport
    track: TrackStep


def initial_states(scenario: Scenario) -> list[VehicleState]:
    """Aircraft states at t = 0 from the scenario."""
    return [
        VehicleState(
            north_m=v.north_m,
            east_m=v.east_m,
            heading_rad=wrap_pi_scalar(math.radians(v.heading_deg)),
            airspeed_mps=v.speed_mps,
        )
        for v in scenario.vehicles
    ]


def initial_commands(scenario: Scenario) -> dict[int, float]:
    """Previous command of each receiver (sysid i + 1) before the first decision."""
    return {
        i + 1: wrap_pi_scalar(math.radians(v.heading_deg)) for i, v in enumerate(scenario.vehicles)
    }


BANK_LIMITED = "bank-limited"
"""``[[vehicle]] turn_model`` of an aircraft that turns at a bank-limited rate."""


def scenario_turn_limits(scenario: Scenario) -> dict[int, TurnLimit]:
    """Turn limits of the scenario's bank-limited vehicles, by receiver id (sysid i + 1).

    A bank-limited vehicle turns at most at
    ``turn_efficiency min(fleet.heading_accel_mps2, g tan(roll_limit_deg)) / V``
    (:func:`muav_core.vehicle.max_turn_rate_rad_s`; the heading command's p3 is
    that lateral acceleration); a first-order one (paper eq. 3) has no turn
    limit and is absent.
    """
    return {
        i + 1: TurnLimit(
            scenario.fleet.heading_accel_mps2, v.roll_limit_deg, efficiency=v.turn_efficiency
        )
        for i, v in enumerate(scenario.vehicles)
        if v.turn_model == BANK_LIMITED
    }


def reach_summary(
    scenario: Scenario,
    limits: Mapping[int, TurnLimit],
    records: Sequence[StepRecord],
    source: Mapping[int, str],
) -> dict[str, dict[str, Any]]:
    """What the planner used per aircraft, for summary.json (by sysid).

    ``speed_mps``: the median speed the aircraft's measurements gave the planner;
    ``max_turn_rate_dps``: its turn limit at that speed, with ``planner.max_turn_deg``
    (per ``dt_s``) on top, None when unlimited; ``source``: where they came from
    (``"scenario"``, ``"params"``, ``"telemetry"``).
    """
    speeds: dict[int, list[float]] = {}
    for r in records:
        for rid, v in zip(r.receiver_ids, r.uav_airspeed_mps, strict=True):
            speeds.setdefault(rid, []).append(float(v))
    cap = scenario.planner.max_turn_deg
    out: dict[str, dict[str, Any]] = {}
    for sysid in sorted(set(speeds) | set(source)):
        v = float(np.median(speeds[sysid])) if sysid in speeds else None
        rate = math.inf if cap is None else cap / scenario.dt_s
        lim = limits.get(sysid)
        if lim is not None and v is not None:
            rate = min(rate, math.degrees(lim.rate_rad_s(v)))
        out[str(sysid)] = {
            "speed_mps": v,
            "max_turn_rate_dps": rate if math.isfinite(rate) else None,
            "source": source.get(sysid, "scenario"),
        }
    return out


def first_per_receiver(measurements: Iterable[RadarMeasurement]) -> list[RadarMeasurement]:
    """One measurement per receiver (its first), by receiver id: a scan of several
    detections describes its receiver once."""
    out: dict[int, RadarMeasurement] = {}
    for m in measurements:
        out.setdefault(m.receiver_id, m)
    return [out[k] for k in sorted(out)]


def decide(
    track: TrackManager,
    measurements: Sequence[RadarMeasurement],
    prev_cmd_by_id: Mapping[int, float],
    planner: str,
    cost: str,
    scenario: Scenario,
    turn_limits: Mapping[int, TurnLimit] | None = None,
    incomplete: frozenset[int] = frozenset(),
) -> Decision:
    """Hand one epoch's measurements to the track manager and plan the next commands.

    Only receivers whose measurement the leading hypothesis applied (or held: a stale
    prior waiting for a second receiver) take part in the plan; the team is ordered by
    receiver id so the decision does not depend on arrival order. ``turn_limits`` (by
    receiver id; absent = unlimited) bound each aircraft's one-step reach at the speed
    its measurement reports. While the track
    is ambiguous (more than one hypothesis, none confirmed), and while a confirmed
    track's other hypotheses hold more than ``[track] challenge_probability``, the plan
    follows ``[track] ambiguous_plan`` (:func:`~muav_core.planners.plan_mixture`,
    :func:`~muav_core.planners.plan_discriminate`, or the leading hypothesis);
    otherwise it is the planner's on the leading hypothesis. ``incomplete``: receivers
    whose scans lost parts on the link (:meth:`TrackManager.step`).
    """
    step = track.step(measurements, incomplete)
    report = step.report
    estimate = track.estimate
    applied = set(report.applied) | set(report.held) if estimate is not None else set()
    used = first_per_receiver(m for m in measurements if m.receiver_id in applied)
    limits = turn_limits or {}
    team = Team.from_measurements(
        used,
        [prev_cmd_by_id[m.receiver_id] for m in used],
        scenario.wind.vn_mps,
        scenario.wind.ve_mps,
        [limits.get(m.receiver_id) for m in used] if limits else None,
        scenario.dt_s,
    )
    t0 = time.perf_counter()  # instrumentation only: model time is never read from a clock
    mode = scenario.track.ambiguous_plan
    if estimate is None:
        result = PlanResult(cmd_rad=team.prev_cmd_rad.copy(), cost=math.nan, evaluations=0)
    elif (len(step.hypotheses) < 2 or mode == "leading" or (
            step.status == "confirmed"
            and 1.0 - step.hypotheses[0].probability <= scenario.track.challenge_probability)):
        result = plan(planner, cost, estimate, team, scenario)
    else:
        ests = [h.estimate for h in step.hypotheses]
        probs = [h.probability for h in step.hypotheses]
        if mode == "discriminate":
            result = plan_discriminate(cost, ests, probs, team, scenario)
        else:
            result = plan_mixture(planner, cost, ests, probs, team, scenario)
    planner_ms = (time.perf_counter() - t0) * 1e3
    return Decision(estimate=estimate, team=team, result=result, planner_ms=planner_ms,
                    report=report, track=step)  # fmt: skip


def record_of(
    decision: Decision, truth_x: np.ndarray, used: Sequence[RadarMeasurement]
) -> StepRecord:
    """The steps.csv row of one decision (one with an estimate)."""
    if decision.estimate is None:
        raise ValueError("a decision without a track has no steps.csv row")
    return StepRecord(
        t_s=decision.estimate.t_s,
        receiver_ids=decision.team.receiver_ids,
        uav_pos_m=decision.team.pos_m,
        uav_vel_mps=np.array([[m.rx_vn_mps, m.rx_ve_mps] for m in used]).reshape(-1, 2),
        uav_heading_rad=decision.team.heading_rad,
        uav_airspeed_mps=decision.team.airspeed_mps,
        prev_cmd_rad=decision.team.prev_cmd_rad,
        cmd_heading_rad=decision.result.cmd_rad,
        x=decision.estimate.x,
        P=decision.estimate.P,
        truth=np.asarray(truth_x, dtype=np.float64),
        cost=decision.result.cost,
        planner_ms=decision.planner_ms,
        track_status=decision.track.status,
        hypotheses=len(decision.track.hypotheses),
        p_lead=decision.track.hypotheses[0].probability if decision.track.hypotheses else 0.0,
        model_probabilities=decision.track.model_probabilities,
    )


@dataclass
class Run:
    """A closed loop's step records and its track manager (as it ended)."""

    records: list[StepRecord]
    track: TrackManager


def run(
    scenario: Scenario,
    planner: str,
    cost: str,
    seed: int | None = None,
    duration_s: float | None = None,
) -> list[StepRecord]:
    """Run the closed loop in process; one record per planning step with a track."""
    return run_loop(scenario, planner, cost, seed, duration_s).records


def run_loop(
    scenario: Scenario,
    planner: str,
    cost: str,
    seed: int | None = None,
    duration_s: float | None = None,
    restart_s: float | None = None,
    perturb: Callable[[list[RadarMeasurement]], list[RadarMeasurement]] | None = None,
) -> Run:
    """The closed loop of :func:`run`, with its track manager.

    ``perturb``: applied to each epoch's measurements before the track manager sees
    them (an experiment's wrong noise model: :mod:`muav_core.experiments.targets`).

    ``restart_s``: at that time the track manager is replaced by a new one holding
    only what a station restarted without its log has, the scenario's prior at t = 0
    (or none); the aircraft fly on from where they are.
    """
    seed = scenario.seed if seed is None else seed
    steps = scenario.steps if duration_s is None else int(round(duration_s / scenario.dt_s))
    truth = world.make_truth(scenario, seed, extra_steps=max(2, steps - scenario.steps + 2))
    track = TrackManager(scenario, seed)
    states = initial_states(scenario)
    prev = initial_commands(scenario)
    limits = scenario_turn_limits(scenario)
    wn, we = scenario.wind.vn_mps, scenario.wind.ve_mps
    records: list[StepRecord] = []
    for k in range(steps):
        t_s = k * scenario.dt_s
        if restart_s is not None and abs(t_s - restart_s) < 1e-9:
            track = TrackManager(scenario, seed)
        if scenario.radar.detection_is_perfect:
            meas = [
                world.synthesize(
                    scenario,
                    seed,
                    truth,
                    t_s,
                    i + 1,
                    st.north_m,
                    st.east_m,
                    *vehicle.ground_velocity(st, wn, we),
                )
                for i, st in enumerate(states)
            ]
        else:
            meas = [
                m
                for i, st in enumerate(states)
                for m in world.scan(scenario, seed, truth, t_s, i + 1, st.north_m, st.east_m,
                                    *vehicle.ground_velocity(st, wn, we))
            ]  # fmt: skip
        if perturb is not None:
            meas = perturb(meas)
        d = decide(track, meas, prev, planner, cost, scenario, limits)
        used = first_per_receiver(m for m in meas if m.receiver_id in d.team.receiver_ids)
        if d.estimate is not None:
            records.append(record_of(d, truth.at(t_s), used))
        for rid, c in zip(d.team.receiver_ids, d.result.cmd_rad, strict=True):
            prev[rid] = float(c)
        for i, v in enumerate(scenario.vehicles):
            states[i] = vehicle.advance_model(
                states[i], vehicle.command_on_wire(prev[i + 1]),
                vehicle.turn_model_for(v, scenario.fleet.heading_accel_mps2), scenario.dt_s, wn, we,
            )  # fmt: skip
    return Run(records=records, track=track)
