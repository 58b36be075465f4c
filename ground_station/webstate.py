"""The live page's messages: pure functions from the station's state to JSON-ready values.

:func:`hello_message`, :func:`state_message`, :func:`step_entry` and :func:`cost_curves`
build what :class:`ground_station.web.WebFeed` pushes to the page; the stream (schema
:data:`SCHEMA`, every field and unit) is described in ``docs/web.md``. What is only drawn
is rounded to what a screen shows.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from muav_core import costs, planners
from muav_core.config import Scenario
from muav_core.geometry import TWO_PI
from muav_core.imm import MODEL_NAMES
from muav_core.report import StepRecord, criterion
from muav_core.types import TargetEstimate

if TYPE_CHECKING:
    from ground_station.loop import GroundStation
    from ground_station.snapshot import Snapshot
    from muav_core.mavlink.transport import Link

F64 = NDArray[np.float64]

SCHEMA = "muav.web/1"
"""Version of the message stream; every message carries it as ``schema``."""

CHI2_95_2DOF = 5.991
"""95% quantile of the chi-square distribution with 2 degrees of freedom."""

COST_GRID_N = 72
"""Headings of each cost curve: 0, 5, ..., 355 degrees."""
CURVE_RESOLUTION = 1e-5
"""Each cost curve's values are rounded to this fraction of the curve's own range."""
POS_DECIMALS = 2
"""Positions [m] to 0.01 m."""
ANGLE_DECIMALS = 4
"""Angles [rad] to 1e-4 rad (0.006 degree)."""
SIG_DIGITS = 6
"""Significant digits of covariances and traces."""

Json = dict[str, Any]


# ---------------------------------------------------------------------------- pure messages
def _f(x: float, nd: int | None = None) -> float | None:
    """A JSON number (None for NaN/inf), rounded to ``nd`` decimals when given."""
    v = float(x)
    if not math.isfinite(v):
        return None
    return round(v, nd) if nd is not None else v


def _fl(a: Any, nd: int | None = None) -> list[float | None]:
    return [_f(v, nd) for v in np.asarray(a, dtype=np.float64).reshape(-1)]


def _g(x: float, sig: int = SIG_DIGITS) -> float | None:
    """A JSON number to ``sig`` significant digits (None for NaN/inf)."""
    v = float(x)
    return float(f"{v:.{sig}g}") if math.isfinite(v) else None


def curve_values(values: Any, resolution: float = CURVE_RESOLUTION) -> list[float | None]:
    """A curve's values rounded to ``resolution`` of its own range (what a plot can show).

    A curve whose range is a small fraction of its level (one aircraft's share
    of a 64-aircraft criterion) keeps the digits that make its shape; a flat
    curve keeps ``SIG_DIGITS`` significant digits of its level.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    fin = v[np.isfinite(v)]
    if fin.size == 0:
        return [None] * v.size
    span = float(fin.max() - fin.min())
    scale = span * resolution if span > 0 else float(np.abs(fin).max()) * 10.0**-SIG_DIGITS
    if scale <= 0:
        return [_f(x) for x in v]
    nd = int(math.ceil(-math.log10(scale)))
    return [_f(x, nd) for x in v]


def ellipse95(P: Any) -> Json:
    """The 95% position ellipse of a covariance (its north-east block; chi-square 2 dof).

    Returns ``semi_major_m``, ``semi_minor_m`` (``sqrt(5.991 lambda)`` of the
    block's eigenvalues) and ``orientation_rad``, the major axis's direction
    from north towards east, in [0, pi).
    """
    S = np.asarray(P, dtype=np.float64)[:2, :2]
    S = 0.5 * (S + S.T)
    if not np.all(np.isfinite(S)):
        return {"semi_major_m": None, "semi_minor_m": None, "orientation_rad": None}
    w, V = np.linalg.eigh(S)
    w = np.maximum(w, 0.0)
    major = V[:, 1]
    ang = math.atan2(float(major[1]), float(major[0])) % math.pi
    return {
        "semi_major_m": _g(math.sqrt(CHI2_95_2DOF * w[1]), 5),
        "semi_minor_m": _g(math.sqrt(CHI2_95_2DOF * w[0]), 5),
        "orientation_rad": _f(ang, ANGLE_DECIMALS),
    }


def _state4(x: Any) -> list[float | None]:
    """[n, e, vn, ve]: positions to 0.01 m, velocities to 0.001 m/s."""
    v = np.asarray(x, dtype=np.float64)
    return [_f(v[0], POS_DECIMALS), _f(v[1], POS_DECIMALS), _f(v[2], 3), _f(v[3], 3)]


def step_entry(k: int, rec: StepRecord) -> Json:
    """One planning step as the page's history keeps it (trails, criterion series).

    The criterion is sent exactly (the page's series is the ``cost`` column of
    ``steps.csv``); what is only drawn is rounded to what a screen can show.
    ``model_p`` holds the IMM's model probabilities (the ``p_model_*`` columns, to
    1e-4) or None with one motion model.
    """
    return {
        "k": k,
        "t_s": _f(rec.t_s, 6),
        "criterion": _f(rec.cost),
        "trace_P": _g(float(np.trace(rec.P))),
        "est": _state4(rec.x),
        "truth": _state4(rec.truth) if np.all(np.isfinite(rec.truth)) else None,
        "model_p": _fl(rec.model_probabilities, 4) if rec.model_probabilities else None,
        "uav": {
            "sysid": [int(s) for s in rec.receiver_ids],
            "north_m": _fl(rec.uav_pos_m[:, 0], POS_DECIMALS),
            "east_m": _fl(rec.uav_pos_m[:, 1], POS_DECIMALS),
            "heading_rad": _fl(rec.uav_heading_rad, ANGLE_DECIMALS),
            "cmd_heading_rad": _fl(rec.cmd_heading_rad, ANGLE_DECIMALS),
        },
    }


def cost_curves(
    rec: StepRecord, scenario: Scenario, cost: str, planner: str, grid_n: int = COST_GRID_N
) -> Json:
    """Each aircraft's criterion over its own heading, the others held (eqs. 16-17).

    At the step ``rec`` decided, aircraft ``i``'s curve is the criterion with
    every other aircraft at its previous command (``rec.prev_cmd_rad``, what the
    ML planner holds them at) and ``i`` at each of ``grid_n`` headings, from the
    pure batched costs of :mod:`muav_core.costs` on the step's posterior. The ML
    planner's ``m = planner.ml_samples`` samples at ``t_j = 2 pi j / m`` and the
    sinusoid fitted to them (``alpha cos(psi + theta) + beta``, eq. 17; for
    ``info``, which fits ``det J`` rather than its log, no fit is given) come
    with it, and the heading the step commanded with its value, others held.
    Values are the criterion's natural value (``criterion_better`` says whether
    lower or higher is better). The curve is rounded to :data:`CURVE_RESOLUTION`
    of its range (:func:`curve_values`); the samples, the fit and the value at the
    chosen heading are exact (the samples give the planner's command back).
    ``sysids`` lists the aircraft that have a curve (the server sends a client
    the curves of the aircraft it selected, ``aircraft`` being all of them here).
    """
    n = len(rec.receiver_ids)
    grid = np.arange(grid_n) * (TWO_PI / grid_n)
    m = scenario.planner.ml_samples
    t = np.arange(m) * (TWO_PI / m)
    sense = costs.SENSE[cost]
    out: Json = {
        "t_s": _f(rec.t_s, 6),
        "heading_grid_rad": _fl(grid, 6),
        "sysids": [],
        "aircraft": [],
    }
    if n == 0 or (cost == "info" and n < 2):
        return out
    est = TargetEstimate(t_s=rec.t_s, x=rec.x, P=rec.P)
    problem = costs.make_problem(est, rec.uav_pos_m, rec.uav_airspeed_mps, scenario, cost)
    base = np.asarray(rec.prev_cmd_rad, dtype=np.float64)
    chosen = np.asarray(rec.cmd_heading_rad, dtype=np.float64)
    # Rows: the held headings, the grid, the ML samples, each aircraft's chosen heading.
    rows = np.empty((1 + grid_n + m + 1, n))
    rows[0] = base
    rows[1 : 1 + grid_n] = grid[:, None]
    rows[1 + grid_n : 1 + grid_n + m] = t[:, None]
    rows[-1] = chosen
    info = costs.uav_information(problem, rows)  # (R, N, 10)
    held = info[0]
    total = held.sum(axis=0)
    value = sense * costs.objective_from_information(
        problem, total[None, None, :] - held[None, :, :] + info[1:]
    )  # (R - 1, N): aircraft i at the row's heading, the others held
    curve, samples, at_chosen = value[:grid_n], value[grid_n : grid_n + m], value[-1]
    for i, sysid in enumerate(rec.receiver_ids):
        fit: Json | None = None
        if planner == "ml" and cost != "info" and np.all(np.isfinite(samples[:, i])):
            alpha, theta, beta = planners.sinusoid_fit(samples[:, i])
            fit = {"alpha": _f(float(alpha)), "theta_rad": _f(float(theta), 6),
                   "beta": _f(float(beta))}  # fmt: skip
        out["aircraft"].append({
            "sysid": int(sysid),
            "held_rad": _f(base[i], 6),
            "value": curve_values(curve[:, i]),
            "samples": (
                {"heading_rad": _fl(t, 6), "value": _fl(samples[:, i])} if planner == "ml" else None
            ),
            "fit": fit,
            "chosen_rad": _f(chosen[i], 6),
            "chosen_value": _f(at_chosen[i]),
        })
    out["sysids"] = [a["sysid"] for a in out["aircraft"]]
    return out


def hello_message(
    scenario: Scenario,
    planner: str,
    cost: str,
    command: str,
    truth: bool,
    rate_hz: float,
    speed: float | None = None,
) -> Json:
    """The first message to every client: what the run is."""
    crit = criterion(cost, scenario)
    lat, lon, alt = scenario.base.origin
    return {
        "schema": SCHEMA,
        "type": "hello",
        "command": command,
        "scenario": scenario.name,
        "dt_s": scenario.dt_s,
        "n_vehicles": scenario.n_vehicles,
        "base": {"north_m": 0.0, "east_m": 0.0, "lat_deg": lat, "lon_deg": lon, "alt_m": alt},
        "planner": planner,
        "cost": cost,
        "criterion_symbol": crit.symbol,
        "criterion_unit": crit.unit,
        "criterion_better": crit.better,
        "truth": truth,
        "rate_hz": rate_hz,
        "speed": speed,
        "chi2_95": CHI2_95_2DOF,
        "manoeuvres": manoeuvres(scenario),
        "imm": imm_models(scenario),
        "detection": detection(scenario),
    }


def manoeuvres(scenario: Scenario) -> list[Json]:
    """The scenario's ``[[target.manoeuvre]]`` segments of the truth target, in time order."""
    return [
        {"t_s": m.t_s, "duration_s": m.duration_s, "end_s": m.end_s,
         "turn_rate_dps": m.turn_rate_dps, "accel_mps2": m.accel_mps2}
        for m in sorted(scenario.target.manoeuvre, key=lambda m: m.t_s)
    ]  # fmt: skip


def imm_models(scenario: Scenario) -> Json | None:
    """The IMM's models (``[filter] motion = "imm"``), or None for one motion model.

    ``models`` in :data:`muav_core.imm.MODEL_NAMES` order (the order of every
    ``model_p``), each with its process noise; ``switch_probability`` per epoch.
    """
    f = scenario.filter
    if f.motion != "imm":
        return None
    pn = scenario.process_noise
    noise = [{"model": pn.model, "q": pn.q}, {"model": "wna", "q": f.imm_q_high}]
    return {
        "models": [{"name": n, "process_noise": q} for n, q in zip(MODEL_NAMES, noise,
                                                                    strict=True)],
        "switch_probability": f.imm_switch_probability,
    }  # fmt: skip


def detection(scenario: Scenario) -> Json:
    """The radar's detection model: ``p_detect``, ``clutter_per_epoch`` and ``perfect``
    (every receiver detects the target every epoch and nothing else: one detection a scan)."""
    r = scenario.radar
    return {"p_detect": r.p_detect, "clutter_per_epoch": r.clutter_per_epoch,
            "perfect": r.detection_is_perfect}  # fmt: skip


LISTENING_SCHEMES = ("udpin", "tcpin")
"""Link schemes whose URL names a local address (port 0 there binds any free port)."""


def link_url_in_use(lk: Link) -> str:
    """The link's URL with the port it is bound to, for a listening link.

    ``udpin:127.0.0.1:0`` is shown as, for example, ``udpin:127.0.0.1:40123``:
    the port a peer must send to. Other links keep their URL (``udpout``'s and
    ``tcp``'s name the peer, not this end).
    """
    scheme, _, rest = lk.url.partition(":")
    bound = lk.local_address
    if scheme not in LISTENING_SCHEMES or bound is None or ":" not in rest:
        return lk.url
    host, _, _port = rest.rpartition(":")
    return f"{scheme}:{host}:{bound[1]}"


def _link_entry(lk: Link) -> Json:
    st = lk.stats
    return {
        "url": link_url_in_use(lk),
        "signing": bool(getattr(lk, "signing", False)),
        "rx_packets": st.rx_packets,
        "tx_packets": st.tx_packets,
        "rejected": {
            "bad_crc": st.bad_crc,
            "unknown_id": st.unknown_id,
            "truncated": st.truncated,
            "oversized": st.oversized,
            "bad_signature": st.bad_signature,
            "unsigned": st.unsigned,
            "replay": st.replay,
            "bad_other": st.bad_other,
        },
    }


PAGE_COUNTERS = ("received", "radar", "stale", "duplicates", "bad_radar", "not_ready", "commands",
                 "retries", "unplanned_steps", "gate_lost_epochs")  # fmt: skip
"""The station's counters the page shows."""


def state_message(
    station: GroundStation,
    links: Sequence[Link],
    rates_hz: Mapping[int, float],
    last_seen: Mapping[int, tuple[int, StepRecord, int]],
    with_costs: bool = True,
) -> Json:
    """The station's state now (without steps: :class:`WebFeed` adds those).

    Parameters
    ----------
    station : GroundStation
    links : sequence of Link
        The team links (their counters and signing state).
    rates_hz : mapping
        Packets per host second, by sysid, over the feed's last interval.
    last_seen : mapping
        sysid -> (step index, record, index in the record) of its latest
        planned position.
    with_costs : bool
        Include the cost curves of the latest step.
    """
    st = station
    snap = st.snapshot()
    c = snap.counters
    link_index = {id(lk): i for i, lk in enumerate(links)}
    aircraft = []
    for a in snap.aircraft:
        sysid = a.sysid
        seen = last_seen.get(sysid)
        pos: Json = {"k": None, "t_s": None, "north_m": None, "east_m": None,
                     "heading_rad": None, "cmd_heading_rad": None}  # fmt: skip
        if seen is not None:
            k, rec, j = seen
            pos = {
                "k": k,
                "t_s": _f(rec.t_s, 6),
                "north_m": _f(rec.uav_pos_m[j, 0], POS_DECIMALS),
                "east_m": _f(rec.uav_pos_m[j, 1], POS_DECIMALS),
                "heading_rad": _f(rec.uav_heading_rad[j], ANGLE_DECIMALS),
                "cmd_heading_rad": _f(rec.cmd_heading_rad[j], ANGLE_DECIMALS),
            }
        aircraft.append({
            "sysid": sysid,
            **pos,
            "live": a.live,
            "mode": a.mode,
            "armed": a.armed,
            "phase": a.phase,
            "degraded": a.degraded,
            "link": link_index.get(id(a.route), 0 if len(links) == 1 else None),
            "packets": a.packets,
            "rate_hz": _f(rates_hz.get(sysid, 0.0), 1),
            "radar": a.radar,
            "drops": a.drops,
            "rejoins": a.rejoins,
            "retries": a.retries,
        })
    estimate: Json | None = None
    costs_msg: Json | None = None
    if st.records:
        rec = st.records[-1]
        estimate = {
            "k": len(st.records) - 1,
            "t_s": _f(rec.t_s, 6),
            "north_m": _f(rec.x[0], POS_DECIMALS),
            "east_m": _f(rec.x[1], POS_DECIMALS),
            "vn_mps": _f(rec.x[2], 3),
            "ve_mps": _f(rec.x[3], 3),
            "P": [[_g(v) for v in row] for row in np.asarray(rec.P, dtype=np.float64)],
            "trace_P": _g(float(np.trace(rec.P))),
            "ellipse95": ellipse95(rec.P),
            "truth": (
                dict(zip(("north_m", "east_m", "vn_mps", "ve_mps"), _state4(rec.truth),
                         strict=True))
                if np.all(np.isfinite(rec.truth)) else None
            ),  # fmt: skip
        }
        if with_costs:
            cfg = st.config
            costs_msg = {"k": len(st.records) - 1,
                         **cost_curves(rec, st.scenario, cfg.cost, cfg.planner)}  # fmt: skip
    hyps = st.track.hypotheses()
    track = {
        "status": st.track.status,
        "hypotheses": [
            {"id": h.hid, "probability": _g(h.probability),
             "north_m": _f(h.estimate.x[0], POS_DECIMALS),
             "east_m": _f(h.estimate.x[1], POS_DECIMALS),
             "vn_mps": _f(h.estimate.x[2], 3), "ve_mps": _f(h.estimate.x[3], 3),
             "ellipse95": ellipse95(h.estimate.P)}
            for h in hyps
        ],
        "confirmed_at_s": st.track.confirmed_at_s(),
        "history": [[t, s_] for t, s_ in st.track.history[-10:]],
    }  # fmt: skip
    v = snap.vehicle_s
    return {
        "schema": SCHEMA,
        "type": "state",
        "vehicle_s": _f(v, 3),
        "steps_planned": c["steps"],
        "records": snap.records,
        "clock": snap.ticks,
        "planner_ms": _f(snap.planner_ms, 3),
        "estimate": estimate,
        "track": track,
        "aircraft": aircraft,
        "cost_curves": costs_msg,
        "links": [_link_entry(lk) for lk in links],
        "counters": {k: c[k] for k in PAGE_COUNTERS},
        "rejected": snap.rejected,
        "warnings": list(st.health.warnings[-5:]),
        "imm": imm_state(st),
        "scans": scan_counts(snap),
    }


def imm_state(station: GroundStation) -> Json | None:
    """The IMM's model probabilities of the latest planned step's track (the leading
    hypothesis'), as steps.csv's ``p_model_*`` columns; None with one motion model."""
    if station.scenario.filter.motion != "imm":
        return None
    recs = station.records
    rec = recs[-1] if recs and recs[-1].model_probabilities else None
    return {
        "k": len(recs) - 1 if rec is not None else None,
        "t_s": _f(rec.t_s, 6) if rec is not None else None,
        "p": _fl(rec.model_probabilities, 4) if rec is not None else None,
    }


SCAN_FIELDS = ("scans", "empty", "detections", "incomplete", "lost_parts", "absent")
"""Each receiver's scan counters (:class:`ground_station.snapshot.ReceiverScans`)."""


def scan_counts(snap: Snapshot) -> Json:
    """The scan counters per receiver and in all, as the epoch book counts them.

    ``receivers``: columns over the receivers counted so far (as a step's ``uav``),
    ``sysid`` and :data:`SCAN_FIELDS`; ``total``: their sums, with ``inconsistent``
    (parts whose ``scan_size`` contradicted their scan's, dropped). The totals of
    ``empty``, ``incomplete``, ``lost_parts``, ``absent`` and ``inconsistent`` are
    ``summary.json``'s ``scans``.
    """
    cols: Json = {"sysid": [r.sysid for r in snap.scans]}
    cols.update({k: [getattr(r, k) for r in snap.scans] for k in SCAN_FIELDS})
    total: Json = {k: sum(cols[k]) for k in SCAN_FIELDS}
    total["inconsistent"] = snap.counters.get("inconsistent_scans", 0)
    return {"receivers": cols, "total": total}


def parse_select(text: str) -> set[int] | None:
    """A client's ``select`` message: the sysids whose cost curves it wants.

    ``{"type": "select", "cost_sysids": [3]}``; ``"cost_sysids": null`` asks for
    every curve again. Returns the set, or None for all. Raises ``ValueError``
    when the text is not a well-formed ``select`` (the server ignores it, as
    anything else a client sends).
    """
    m = json.loads(text)
    if not isinstance(m, dict) or m.get("type") != "select" or "cost_sysids" not in m:
        raise ValueError("not a select message")
    ids = m["cost_sysids"]
    if ids is None:
        return None
    if not isinstance(ids, list) or not all(isinstance(i, int) and not isinstance(i, bool)
                                            for i in ids):  # fmt: skip
        raise ValueError("cost_sysids must be a list of sysids or null")
    return {int(i) for i in ids}


def select_costs(snapshot: Json, want: set[int] | None) -> Json:
    """A shallow copy of ``snapshot`` whose cost curves are those of ``want`` (None: all)."""
    msg = dict(snapshot)
    cc = msg.get("cost_curves")
    if want is not None and cc is not None:
        msg["cost_curves"] = {**cc, "aircraft": [a for a in cc["aircraft"] if a["sysid"] in want]}
    return msg


def end_message(reason: str) -> Json:
    """The last message: the run is over (the page keeps what it drew)."""
    return {"schema": SCHEMA, "type": "end", "reason": reason}


