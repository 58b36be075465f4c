"""``muav gcs`` and ``muav replay``; ``muav demo`` (muav/demo.py) runs :func:`run_station`."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ground_station.ticks import LockstepTicks, RealtimeTicks, Ticks
from muav_core import cliargs as ca
from muav_core.config import COSTS, PLANNERS, Scenario
from muav_core.mavlink.framing import LinkError, TlogWriter
from muav_core.mavlink.links import open_link
from muav_core.mavlink.transport import Link
from muav_core.sources import SCENARIO_HELP, is_named_scenario, load_scenario

# The ground station (its estimator: filterpy, scipy) is imported when a command runs, not
# here: a bad argument is reported in a fraction of a second, --help too.
if TYPE_CHECKING:
    from ground_station.loop import GroundStation
    from ground_station.runner import RunResult

TARGET_SYSID_HELP = 251
"""``ground_station.runner.TARGET_SYSID``, for ``--mirror``'s help (tests/unit/test_cli.py)."""


def register_gcs(sub: Any) -> None:
    """Add ``gcs`` to the ``muav`` subparsers."""
    g = sub.add_parser(
        "gcs",
        help="ground station: track and command the team over MAVLink",
        description="Track the target from the aircraft's radar and command their headings "
        "over MAVLink until the scenario's steps are planned; write summary.json, steps.csv, "
        "the figures and a tlog to --out, and print the summary as JSON on stdout.",
    )
    common_args(g, out_required=True)
    src = g.add_mutually_exclusive_group()
    src.add_argument("--listen", default=None, metavar="URL", type=ca.link_url,
                     help="one socket for the whole team (default: udpin:0.0.0.0:14550)")
    src.add_argument("--vehicle", action="append", default=None, metavar="URL",
                     type=ca.link_url,
                     help="one link per aircraft (repeat), e.g. udpout:127.0.0.1:14551 "
                     "(default: --listen)")
    g.add_argument("--tlog", type=ca.output_file, default=None, metavar="FILE",
                   help="tlog file, its folder created if missing (default: OUT/gcs.tlog)")
    g.add_argument("--resume", type=ca.tlog_file, default=None, metavar="TLOG",
                   help="after a crash: replay a previous run's tlog and continue its track "
                   "(default: a fresh track)")
    g.add_argument("--max-wall", type=ca.positive_or_inf, default=math.inf, metavar="S",
                   help=ca.default_help("stop after S seconds of wall time"))
    g.add_argument("--idle-timeout", type=ca.positive_float, default=10.0, metavar="S",
                   help=ca.default_help("stop when no packet arrived for S wall seconds "
                                        "(after the first)"))
    g.set_defaults(func=run_gcs)


def register_replay(sub: Any) -> None:
    """Add ``replay`` to the ``muav`` subparsers."""
    r = sub.add_parser(
        "replay",
        help="re-check a tlog's decisions, or re-send its traffic",
        description="Feed a ground-station tlog's inbound traffic to a fresh ground station "
        "and check that it decides every logged heading set-point again (exit 1 on the first "
        "mismatch), or with --to re-send the aircraft traffic with its original timing.",
    )
    r.add_argument("tlog", type=ca.tlog_file,
                   help="a tlog written by muav gcs or muav demo (its sidecar TLOG.json names "
                   "the scenario, planner, cost and seed)")
    r.add_argument("--out", type=ca.output_dir, default=None, metavar="DIR",
                   help="write the recomputed run here, created if missing (default: nowhere)")
    r.add_argument("--to", default=None, metavar="URL", type=ca.link_url,
                   help="re-send the aircraft traffic to URL, e.g. udpout:127.0.0.1:14550 "
                   "(default: check the decisions instead); progress on stderr")
    r.add_argument("--speed", type=ca.positive_float, default=1.0,
                   help=ca.default_help("time scale for --to and --web"))
    r.add_argument("--web", default=None, metavar="HOST:PORT", type=_web_address,
                   help="watch the replay live: re-run the tlog through a fresh ground station "
                   "at its own timing / --speed and serve the page at http://HOST:PORT/ "
                   "(not with --to; default: off)")
    r.add_argument("--scenario", default=None, type=ca.scenario_spec,
                   help=f"override the sidecar's scenario: {SCENARIO_HELP} (default: the "
                   "sidecar's, else paper)")
    r.add_argument("--planner", choices=PLANNERS, default=None,
                   help="override the sidecar's planner (default: the sidecar's)")
    r.add_argument("--cost", choices=COSTS, default=None,
                   help="override the sidecar's cost (default: the sidecar's)")
    r.add_argument("--seed", type=ca.non_negative_int, default=None,
                   help="override the sidecar's seed (default: the sidecar's)")
    r.add_argument("--no-figures", action="store_true", help="with --out: skip the PNG figures")
    r.set_defaults(func=run_replay)


def common_args(
    p: argparse.ArgumentParser, out_required: bool = False, out_default: Path | None = None
) -> None:
    p.add_argument("--scenario", default="paper", type=ca.scenario_spec,
                   help=ca.default_help(SCENARIO_HELP))
    p.add_argument("--planner", choices=PLANNERS, default="ml",
                   help=ca.default_help("heading planner"))
    p.add_argument("--cost", choices=COSTS, default="trace",
                   help=ca.default_help("planning criterion"))
    p.add_argument("--seed", type=ca.non_negative_int, default=None,
                   help="truth and noise seed (default: the scenario's)")
    p.add_argument("--duration", type=ca.positive_float, default=None, metavar="S",
                   help="vehicle seconds to plan, at least one step (default: the scenario's "
                   "duration)")
    p.add_argument("--clock", choices=("auto", "lockstep", "realtime"), default="auto",
                   help=ca.default_help("auto follows the aircraft's LOCKSTEP flag"))
    if out_required:
        p.add_argument("--out", type=ca.output_dir, required=True, metavar="DIR",
                       help="output directory, created if missing (required)")
    else:
        p.add_argument("--out", type=ca.output_dir, default=None, metavar="DIR",
                       help=f"output directory, created if missing (default: {out_default})")
    p.add_argument("--mirror", default=None, metavar="URL", type=ca.link_url,
                   help=f"forward traffic and the target estimate (sysid {TARGET_SYSID_HELP}) to "
                   "URL (default: none)")
    p.add_argument("--web", default=None, metavar="HOST:PORT", type=_web_address,
                   help=WEB_HELP)
    p.add_argument("--no-truth", action="store_true",
                   help="never report error figures against the scenario's truth")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--signing-key", default=None, metavar="FILE", type=ca.signing_key_file,
                   help="MAVLink 2 signing on the team links: 32 raw bytes, or a passphrase "
                   "(SHA-256, as MAVProxy); unsigned / wrongly signed / replayed input is "
                   "rejected and counted (default: unsigned)")


def _ticks(name: str, scenario: Scenario) -> Ticks | None:
    if name == "lockstep":
        return LockstepTicks()
    if name == "realtime":
        return RealtimeTicks.lagging(scenario.gcs.max_clock_lag_s)
    return None


def scenario_spec_text(spec: str) -> str:
    """Scenario spec as stored in the sidecar: a built-in name or an absolute path."""
    return spec if is_named_scenario(spec) else str(Path(spec).resolve())


def open_or_explain(
    url: str,
    cmd: str,
    source_system: int = 255,
    gcs: bool = False,
    component: int = 190,
    arg: str = "",
) -> Link:
    """Open a link; one that cannot be opened is the argument ``arg``'s error (status 2)."""
    given = f"argument {arg}: " if arg else ""
    try:
        if gcs:
            return open_link(url, source_system=source_system, hold_frames=True)
        return open_link(url, source_system=source_system, source_component=component)
    except LinkError as exc:
        raise ca.ArgError(f"{given}{exc}") from exc
    except OSError as exc:
        hint = " (is another ground station using that port?)" if exc.errno == 98 else ""
        raise ca.ArgError(f"{given}{url}: cannot open: {exc.strerror}{hint}") from exc


WEB_HELP = ("serve the live page of the run at http://HOST:PORT/ (docs/web.md); HOST "
            "defaults to 127.0.0.1, anything else must be given, e.g. 0.0.0.0:8080 "
            "(default: off)")


def _web_address(text: str) -> tuple[str, int]:
    from ground_station.web import web_address  # only when --web is given

    return web_address(text)


def start_web(args: argparse.Namespace, scenario: Scenario, cmd: str, planner: str, cost: str,
               truth: bool, speed: float | None = None) -> Any:
    """``--web``: start the page's server before anything else (its errors exit 2)."""
    if getattr(args, "web", None) is None:
        return None
    from ground_station.web import DEFAULT_RATE_HZ, open_web
    from ground_station.webstate import hello_message

    hello = hello_message(scenario, planner, cost, cmd, truth, DEFAULT_RATE_HZ, speed)
    return open_web(args.web, hello, cmd)


@dataclass(frozen=True)
class StationOptions:
    """What a ``muav gcs`` (or ``muav demo``) run asks of the station: the command line's
    choices, read once from the parsed arguments (:meth:`from_args`) and then passed down.

    ``announce``: greet the aircraft before they are heard (links to aircraft that listen);
    ``ticks``: ``auto``, ``lockstep`` or ``realtime`` (``--clock``); ``web_server``: the live
    page's server, already started (``--web``).
    """

    out: Path
    planner: str = "ml"
    cost: str = "trace"
    seed: int | None = None
    duration_s: float | None = None
    ticks: str = "auto"
    announce: bool = False
    truth: bool = True
    figures: bool = True
    quiet: bool = False
    tlog: Path | None = None
    mirror: str | None = None
    resume: Path | None = None
    signing_key: Path | None = None
    web_server: Any = None

    @classmethod
    def from_args(cls, args: argparse.Namespace, **overrides: Any) -> StationOptions:
        """The options of a parsed command line (``overrides`` win)."""
        vals: dict[str, Any] = {
            "out": args.out, "planner": args.planner, "cost": args.cost, "seed": args.seed,
            "duration_s": args.duration, "ticks": args.clock,
            "announce": bool(getattr(args, "vehicle", None)), "truth": not args.no_truth,
            "figures": not args.no_figures, "quiet": args.quiet,
            "tlog": getattr(args, "tlog", None), "mirror": getattr(args, "mirror", None),
            "resume": getattr(args, "resume", None),
            "signing_key": getattr(args, "signing_key", None) or None,
        }  # fmt: skip
        vals.update(overrides)
        return cls(**vals)


def run_station(
    scenario: Scenario,
    scenario_spec: str,
    opts: StationOptions,
    links: list[Link],
    cmd: str,
    max_wall_s: float = math.inf,
    idle_timeout_s: float = 10.0,
    peer_gone: Callable[[], str | None] | None = None,
) -> tuple[int, dict[str, Any], str | None]:
    """Run a ground station on open links until the scenario's steps are planned.

    Returns the exit status (0: done, 1: failed), the summary ({} when no step
    was planned) and why it failed, for the caller to print last, once its own
    children are stopped.
    """
    import numpy as np

    from ground_station.loop import GroundStation, RunOptions
    from ground_station.replay import check, write_sidecar
    from ground_station.runner import TARGET_SYSID, Mirror, StationRunner, stderr_if_tty
    from muav_core.report import write_run
    from muav_core.world import make_truth

    if opts.signing_key:
        unsigned = [i + 1 for i, v in enumerate(scenario.vehicles) if v.autopilot == "px4"]
        if unsigned:
            # Said up front: a signed link would drop every frame PX4 sends, unsigned.
            raise ca.ArgError(
                f"argument --signing-key: aircraft {', '.join(map(str, unsigned))} fly PX4, "
                "which does not sign (it ignores SETUP_SIGNING): their links cannot be signed")
        from muav_core.mavlink.signing import SigningKeyError, load_key
        from muav_core.mavlink.signing_state import open_state
        from muav_core.mavlink.transport import share_replay_protection

        try:
            key, state = load_key(opts.signing_key), open_state(opts.signing_key, "gcs")
        except SigningKeyError as exc:
            raise ca.ArgError(f"--signing-key {exc}") from exc
        for i, lk in enumerate(links):
            lk.setup_signing(key, link_id=i % 256, state=state)
        share_replay_protection(links)  # a frame seen on one link is a replay on the others
    seed = scenario.seed if opts.seed is None else opts.seed
    steps = (scenario.steps if opts.duration_s is None
             else int(round(opts.duration_s / scenario.dt_s)))  # fmt: skip
    config = RunOptions(planner=opts.planner, cost=opts.cost, seed=seed, announce=opts.announce)
    truth = None if not opts.truth else make_truth(scenario, seed, extra_steps=max(2, steps))
    st = GroundStation(scenario, config, ticks=_ticks(opts.ticks, scenario), truth=truth)
    st.health.links.signing = opts.signing_key is not None
    resume = opts.resume
    if resume is not None:  # an existing, readable file: checked when the arguments were parsed
        # read_tlog stops cleanly at a record cut off by the crash.
        st.adopt_track(check(resume, scenario, config, truth).station)
    out_dir: Path = opts.out
    out_dir.mkdir(parents=True, exist_ok=True)
    tlog_path: Path = opts.tlog or out_dir / "gcs.tlog"
    mirror = None
    if opts.mirror:
        mirror = Mirror(open_or_explain(opts.mirror, cmd, TARGET_SYSID, component=1,
                                        arg="--mirror"), scenario.base.origin)
    meta_run = {"scenario": scenario_spec_text(scenario_spec), "planner": opts.planner,
                "cost": opts.cost, "seed": seed, "truth": truth is not None,
                "gcs_sysid": config.gcs_sysid}
    write_sidecar(tlog_path, meta_run)
    with TlogWriter(tlog_path) as tlog:
        web_server = opts.web_server
        feed = None
        if web_server is not None:
            from ground_station.web import WebFeed

            feed = WebFeed(web_server, links)
        runner = StationRunner(st, links, tlog=tlog, mirror=mirror, web=feed,
                               status=None if opts.quiet else (stderr_if_tty() or sys.stderr))
        res = runner.run(lambda s: s.counters.steps >= steps, max_wall_s=max_wall_s,
                         idle_timeout_s=idle_timeout_s, peer_gone=peer_gone)
        records_tlog = tlog.records
        lat = np.asarray(runner.tick_latency_ms)
    if feed is not None:
        feed.finish(st, time.monotonic(), res.reason)  # the end message; stops serving
    if mirror is not None:
        mirror.link.close()
    if not st.records:
        why = st.health.links.failure()
        reason = f"no planning step completed ({res.reason}): " + (
            why or f"heard {len(st.team.aircraft)} aircraft")
        brief = {"steps": 0, "ended": res.reason, "failure": reason, "wall_s": res.wall_s,
                 "tlog": str(tlog_path), "links": {lk.url: lk.stats.as_dict() for lk in links},
                 "link_health": st.health.links.summary(), "clock_health": st.health.summary(),
                 "track": st.track.summary(), "scans": st.scan_summary(),
                 **st.forged_summary()}
        (out_dir / "summary.json").write_text(json.dumps(brief, indent=2) + "\n")
        return 1, {}, reason
    snap = st.snapshot()
    c = snap.counters
    meta: dict[str, Any] = {
        "planner": opts.planner,
        "cost": opts.cost,
        "seed": seed,
        "wall_s": res.wall_s,
        "clock": snap.ticks or "none",
        "ended": res.reason,
        "tlog": str(tlog_path),
        "tlog_records": records_tlog,
        "rejected": snap.rejected,
        "links": {lk.url: lk.stats.as_dict() for lk in links},  # bad input, by kind
        "unplanned_steps": c["unplanned_steps"],
        "command_retries": c["retries"],
        "command_latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
        "command_latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else None,
        "aircraft": {
            str(a.sysid): {"packets": a.packets, "radar": a.radar, "drops": a.drops,
                           "rejoins": a.rejoins, "degraded": a.degraded, "mode": a.mode}
            for a in snap.aircraft
        },
        "bringup": {
            str(s): {"phase": bu.phase.value, "acks": [list(x) for x in bu.acks],
                     "events": bu.events, "fallback_streams": bu.fallback_streams,
                     "takeoff_method": bu.takeoff_method, "mission_acks": bu.mission_acks}
            for s, bu in sorted(st.bringups.items())
        },
        "not_ready_radar": c["not_ready"],
        "rate_limited": c["rate_limited"],
        "track_initiations": c["track_initiations"],
        "track": st.track.summary(),  # status and its history (muav_core/trackmanager.py)
        "reach": st.reach.summary(st.records),  # speed and turn limit the planner used
        "gate_lost_epochs": c["gate_lost_epochs"],
        "stale_fraction": round(stale_fraction(st), 4),
        "clock_health": st.health.summary(),
        "link_health": st.health.links.summary(),
        "epochs_missing": missing_epochs(st, res),
        "scans": st.scan_summary(),  # missed detections against lost packets
        **st.forged_summary(),  # rejected_times, unknown_systems (docs/reliability.md)
    }
    summary = write_run(out_dir, scenario, meta, st.records, figures=opts.figures)
    failure = run_failure(st, summary, steps, res)
    summary["failure"] = failure
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return (0 if failure is None else 1), summary, (
        None if failure is None else f"run failed: {failure}")


TRACK_LOST_GATED_FRACTION = 0.1
"""Without a truth: the gate rejected every measurement in more than this share of epochs."""

MISSING_EPOCHS_FRACTION = 0.1
"""Fail when more than this share of the epochs between the first and the last planned
were never planned (no aircraft's radar for them arrived: link loss)."""


def stale_fraction(st: GroundStation) -> float:
    """Share of the planned-on aircraft's radar that arrived after its epoch was planned."""
    c = st.counters
    usable = c.radar - c.not_ready - c.bad_radar
    return c.stale / usable if usable > 0 else 0.0


def missing_epochs(st: GroundStation, res: RunResult) -> int:
    """Epochs between the run's first and last planned that were never planned."""
    if res.first_k < 0:
        return 0
    return max(0, res.last_k - res.first_k + 1 - st.counters.steps)


def flight_over(st: GroundStation, res: RunResult, steps: int) -> bool:
    """The peer stopped once the aircraft's clock had reached the last step asked for.

    A fleet started with the same duration (or a resumed station's fleet, which
    flew on while it was down) ends there: every step it flew was planned.
    """
    return res.peer_stopped and st.team.vehicle_s >= (steps - 1) * st.scenario.dt_s - 1e-6


def run_failure(
    st: GroundStation, summary: dict[str, Any], steps: int, res: RunResult
) -> str | None:
    """Why a run that planned did not do what was asked, or None when it did."""
    from muav_core.commands import track_lost, track_unconfirmed
    from muav_core.mavlink.linkwatch import describe

    c = st.counters
    if c.steps < steps and not flight_over(st, res, steps):
        rejected = st.health.links.totals()
        why = f"; {describe(rejected)}" if any(rejected.values()) else ""
        return f"{c.steps} of {steps} steps planned ({summary.get('ended')}){why}"
    missing = missing_epochs(st, res)
    span = res.last_k - res.first_k + 1
    if missing > MISSING_EPOCHS_FRACTION * span:
        return (f"{missing} of the {span} epochs from step {res.first_k} to {res.last_k} "
                "were never planned: no radar for them arrived (link loss?)")  # fmt: skip
    lost = track_lost(summary) or track_unconfirmed(summary["track"])
    if lost is not None:
        return lost
    if c.gate_lost_epochs > TRACK_LOST_GATED_FRACTION * max(c.steps, 1):
        return (f"track lost: the gate rejected every measurement in {c.gate_lost_epochs} of "
                f"{c.steps} epochs")  # fmt: skip
    frac = stale_fraction(st)
    limit = st.scenario.gcs.max_stale_fraction
    if frac > limit:
        return (f"planned on stale data: {100 * frac:.1f}% of the radar arrived after its "
                f"epoch was planned (limit {100 * limit:g}%; aircraft clocks up to "
                f"{st.health.max_drift_s:.2f} s apart: lower the speed-up)")  # fmt: skip
    return None


DEFAULT_LISTEN = "udpin:0.0.0.0:14550"
"""``muav gcs`` without ``--listen`` or ``--vehicle``: one socket for the team."""


def run_gcs(args: argparse.Namespace) -> int:
    """``muav gcs``: run the ground station on the given links until the steps are planned."""
    scenario = load_scenario(args.scenario)
    ca.check_duration(args.duration, scenario.dt_s)
    ca.make_dir(args.out, "--out")
    if args.tlog is not None:
        ca.make_parent(args.tlog, "--tlog")
    web = start_web(args, scenario, "gcs", args.planner, args.cost, not args.no_truth)
    urls = args.vehicle or [args.listen or DEFAULT_LISTEN]
    arg = "--vehicle" if args.vehicle else "--listen"
    links = []
    try:
        for u in urls:
            links.append(open_or_explain(u, "gcs", gcs=True, arg=arg))
    except ca.ArgError:
        for lk in links:
            lk.close()
        raise
    try:
        code, summary, why = run_station(scenario, args.scenario,
                                         StationOptions.from_args(args, web_server=web), links,
                                         "gcs",
                                         max_wall_s=args.max_wall,
                                         idle_timeout_s=args.idle_timeout)  # fmt: skip
    finally:
        for lk in links:
            lk.close()
    if summary:
        print(json.dumps(summary, indent=2))
        print(f"outputs in {args.out}/ (summary.json, steps.csv, figures, gcs.tlog)")
    say_why("gcs", why)
    return code


def say_why(cmd: str, why: str | None) -> None:
    """A failed run's reason: the last line on stderr."""
    if why is not None:
        sys.stdout.flush()
        print(f"muav {cmd}: {why}", file=sys.stderr, flush=True)


def _resend_progress(speed: float, every_s: float = 5.0) -> Callable[[int, float], None]:
    """A ``resend`` progress callback: a stderr line every ``every_s`` wall seconds."""
    from muav_core.progress import format_duration

    t0 = time.monotonic()
    last = [t0]

    def report(sent: int, log_s: float) -> None:
        now = time.monotonic()
        if now - last[0] >= every_s:
            last[0] = now
            print(f"muav replay: {sent} packets re-sent, {format_duration(log_s)} of the log "
                  f"at x{speed:g}, {format_duration(now - t0)} elapsed", file=sys.stderr,
                  flush=True)  # fmt: skip

    return report


def _tlog_warning(tlog: Path, done: str) -> str | None:
    """A tlog whose end is not a whole record: what is ``done`` (replayed, re-sent) and not."""
    lay = ca.tlog_layout(tlog)
    if lay.end == lay.size:
        return None
    if lay.cut:
        return (f"{tlog} is cut off mid-record: its last {lay.size - lay.end} bytes are an "
                f"incomplete record; the {lay.records} whole records before them are "
                f"{done}")  # fmt: skip
    return (f"{tlog}: byte {lay.end} of {lay.size} starts no tlog record; the {lay.records} "
            f"records before it are {done}, the rest is not")  # fmt: skip


def _replay_settings(args: argparse.Namespace) -> tuple[str, dict[str, Any], str | None]:
    """The scenario spec, the sidecar (``{}`` when absent) and a warning when it is absent."""
    from ground_station.replay import SidecarError, read_sidecar, sidecar_path, sidecar_scenario
    from muav_core.mavlink.local_links import read_tlog

    if next(read_tlog(args.tlog), None) is None:  # the reader closes its file once dropped
        raise ca.ArgError(f"argument tlog: {args.tlog}: not a tlog (no MAVLink message in it "
                          "decodes)")  # fmt: skip
    try:
        side = read_sidecar(args.tlog)
        spec = args.scenario or (None if side is None else sidecar_scenario(args.tlog, side))
    except SidecarError as exc:
        raise ca.ArgError(str(exc)) from None
    warning = None
    if side is None:
        assumed = [f"{name} {value}" for name, value, given in (
            ("--scenario", "paper", args.scenario), ("--planner", "ml", args.planner),
            ("--cost", "trace", args.cost), ("--seed", "the scenario's", args.seed))
            if given is None]  # fmt: skip
        if assumed:
            warning = (f"no sidecar {sidecar_path(args.tlog)} (the run's settings): replaying "
                       f"with {', '.join(assumed)}")  # fmt: skip
    return spec or "paper", side or {}, warning


def run_replay(args: argparse.Namespace) -> int:
    """``muav replay``: re-check a tlog's decisions (exit 1 on mismatch) or re-send it."""
    from ground_station.loop import RunOptions
    from ground_station.replay import check, resend, sidecar_path
    from muav_core.config import ConfigError
    from muav_core.report import write_run
    from muav_core.world import make_truth

    if args.to and args.web is not None:
        raise ca.ArgError("argument --web: not with --to (the ground station that receives the "
                          "traffic serves the page: muav gcs --web)")
    cut = _tlog_warning(args.tlog, "re-sent" if args.to else "replayed")
    if args.to:
        link = open_or_explain(args.to, "replay", arg="--to")
        if cut is not None:
            print(f"muav replay: warning: {cut}", file=sys.stderr, flush=True)
        sent = [0]
        report = _resend_progress(args.speed)

        def progress(n: int, log_s: float) -> None:
            sent[0] = n
            report(n, log_s)

        try:
            n = resend(args.tlog, link, speed=args.speed, progress=progress)
        except KeyboardInterrupt:
            print(f"muav replay: interrupted after re-sending {sent[0]} packets to {args.to}; "
                  "nothing written", file=sys.stderr, flush=True)  # fmt: skip
            return 130
        finally:
            link.close()
        print(f"re-sent {n} packets to {args.to}")
        if n == 0:
            say_why("replay", f"{args.tlog}: no aircraft traffic in the log to re-send")
            return 1
        return 0
    spec, side, no_sidecar = _replay_settings(args)
    try:
        scenario = load_scenario(spec)
    except ConfigError as exc:
        if args.scenario:
            raise
        raise ca.ArgError(f"{sidecar_path(args.tlog)}: scenario {side['scenario']}: "
                          f"{exc}") from None  # fmt: skip
    for warning in (no_sidecar, cut):
        if warning is not None:
            print(f"muav replay: warning: {warning}", file=sys.stderr, flush=True)
    seed = args.seed if args.seed is not None else int(side.get("seed", scenario.seed))
    config = RunOptions(
        planner=args.planner or side.get("planner", "ml"),
        cost=args.cost or side.get("cost", "trace"),
        seed=seed,
        gcs_sysid=int(side.get("gcs_sysid", 255)),
    )
    truth = make_truth(scenario, seed, extra_steps=max(2, scenario.steps)) if side.get(
        "truth", True) else None
    web = start_web(args, scenario, "replay", config.planner, config.cost, truth is not None,
                     speed=args.speed)
    pace = None
    if web is not None:
        from ground_station.web import WebFeed, replay_pacer

        feed = WebFeed(web, [])
        pace = replay_pacer(feed, args.speed)
    t0 = time.perf_counter()
    res = check(args.tlog, scenario, config, truth, before_record=pace)
    wall = time.perf_counter() - t0
    if web is not None:
        feed.finish(res.station, time.monotonic(), "replayed")
    if args.out is not None and res.station.records:
        meta = {"planner": config.planner, "cost": config.cost, "seed": seed, "wall_s": wall,
                "replay_of": str(args.tlog), "replay_ok": res.ok,
                "rejected": res.station.rejected()}
        write_run(args.out, scenario, meta, res.station.records, figures=not args.no_figures)
    if not res.ok:
        hint = " (no sidecar: the settings were assumed, see the warning)" if no_sidecar else ""
        print(f"muav replay: {res.mismatch}{hint}", file=sys.stderr)
        return 1
    print(f"replay ok: {len(res.logged)} set-points over {len(res.station.records)} steps "
          f"match the log ({wall:.2f} s)")
    return 0
