"""``muav demo``: a fleet started beside a ground station, on loopback.

The emulated team (``muav vehicles``) runs as a child process; with ``--sitl``, one
ArduPlane SITL instance per aircraft (``muav sitl``) and the radar payload
(``muav radar``). The ground station itself runs in this process through
:func:`ground_station.cli.run_station`, as ``muav gcs`` runs it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ground_station.cli import (
    StationOptions,
    common_args,
    open_or_explain,
    run_station,
    say_why,
    scenario_spec_text,
    start_web,
)
from muav_core import cliargs as ca
from muav_core.config import Scenario
from muav_core.mavlink.transport import Link
from muav_core.sources import load_scenario


def register(sub: Any) -> None:
    """Add ``demo`` to the ``muav`` subparsers."""
    d = sub.add_parser(
        "demo",
        help="emulated fleet + ground station on loopback",
        description="Start muav vehicles (or, with --sitl, SITL autopilots and muav radar) as "
        "child processes and fly the scenario with the ground station on 127.0.0.1; outputs "
        "as muav gcs, a short summary as JSON on stdout.",
    )
    common_args(d, out_default=Path("out/demo"))
    d.add_argument("--speedup", type=ca.positive_float, default=10.0,
                   help=ca.default_help("fleet speed-up with --clock realtime"))
    d.add_argument("--no-pin", dest="pin", action="store_false",
                   help="in lockstep, do not run the fleet and the ground station on one CPU")
    d.add_argument("--sitl", action="store_true",
                   help="fly SITL autopilots instead of the emulated fleet (ArduPlane, or PX4 "
                   "for [[vehicle]] autopilot = \"px4\"): muav sitl, muav radar and the ground "
                   "station, started and stopped in order (realtime; --out default "
                   "out/sitl-demo; PX4 holds --speedup 2 on 2 cores)")
    d.add_argument("--netns", choices=("auto", "on", "off"), default="auto",
                   help="--sitl: run the whole loop in a loopback-only network namespace "
                   "(unshare -rn), since SITL listens on every interface; auto: when unshare "
                   "works and there is no --mirror (default: %(default)s)")
    d.add_argument("--binary", default=None, metavar="PATH",
                   help="--sitl: ArduPlane SITL binary (default: $MUAV_SITL_BINARY, else "
                   "arduplane on PATH)")
    d.add_argument("--defaults", default=None, metavar="FILE",
                   help="--sitl: SITL parameter defaults (default: $MUAV_SITL_DEFAULTS, else "
                   "plane.parm beside the binary)")
    d.add_argument("--px4-dir", default=None, metavar="DIR",
                   help="--sitl: the PX4 SITL package (default: $MUAV_PX4_DIR, else "
                   "../shared/px4 beside the repository)")
    d.set_defaults(func=run_demo)


def fleet_command(
    scenario_spec: str, gcs_port: int, clock: str, seed: int, speedup: float
) -> list[str]:
    """The ``muav vehicles`` command line that the demo starts."""
    return [
        sys.executable, "-m", "muav.cli", "vehicles",
        "--scenario", scenario_spec,
        "--gcs", f"udpout:127.0.0.1:{gcs_port}",
        "--clock", clock,
        "--seed", str(seed),
        "--speedup", str(speedup),
    ]  # fmt: skip


def share_one_cpu() -> int | None:
    """Pin this process, and so the children it starts next, to one CPU; which, or None.

    A lockstep world and its ground station strictly take turns (one computes
    while the other waits for it), so a second CPU gains nothing and costs a
    cross-CPU wake-up per turn, with caches warmed on the other side: on this
    project's 2-CPU VM the 900 s paper loop takes ~0.3-0.5 s less on one CPU
    (README, "Ground station performance"). Not for real time, where the two
    run at once. Linux only; elsewhere, or when already on one CPU, None.
    """
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None
    os.sched_setaffinity(0, {cpus[-1]})
    return cpus[-1]


def run_demo(args: argparse.Namespace) -> int:
    """``muav demo``: ``muav vehicles`` in a subprocess and the ground station, on loopback."""
    if args.sitl:
        return run_sitl_demo(args)
    scenario = load_scenario(args.scenario)
    ca.check_duration(args.duration, scenario.dt_s)
    if scenario.fleet.profile != "guided":
        # These aircraft carry no radar: a demo of them alone would never plan a step.
        raise ca.ArgError(
            f"argument --scenario: {args.scenario}: [fleet] profile = "
            f'"{scenario.fleet.profile}" flies aircraft without radar and muav demo starts no '
            "radar payload; fly them with muav vehicles --payload, muav radar and muav gcs "
            '(README, "ArduPlane-like aircraft and the radar payload")')
    seed = scenario.seed if args.seed is None else args.seed
    out = ca.make_dir(args.out or Path("out/demo"), "--out")
    clock = "lockstep" if args.clock in ("auto", "lockstep") else "realtime"
    web = start_web(args, scenario, "demo", args.planner, args.cost, not args.no_truth)
    opts = StationOptions.from_args(args, out=out, web_server=web)
    link = open_or_explain("udpin:127.0.0.1:0", "demo", gcs=True)
    bound = link.local_address
    assert bound is not None  # a UDP link always has one
    port = bound[1]
    cmd = fleet_command(scenario_spec_text(args.scenario), port, clock, seed, args.speedup)
    if args.signing_key:
        cmd += ["--signing-key", str(Path(args.signing_key).resolve())]
    if args.duration is not None:
        cmd += ["--duration", str(args.duration)]
    if clock == "lockstep" and args.pin:
        share_one_cpu()  # before the fleet starts, which inherits it
    t0 = time.perf_counter()
    fleet = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, env=dict(os.environ))
    try:
        code, summary, why = run_station(scenario, args.scenario, opts, [link], "demo",
                                         idle_timeout_s=5.0, peer_gone=_exited(fleet, "fleet"))
    finally:
        link.close()
        _stop_child(fleet, 5.0)  # its last words come before the demo's verdict
    if summary:
        _print_demo_summary(summary)
        print(f"demo done in {time.perf_counter() - t0:.2f} s; outputs in {out}/")
    say_why("demo", why)
    return code


def _exited(proc: subprocess.Popen[Any], name: str) -> Callable[[], str | None]:
    """For ``StationRunner.run(peer_gone=...)``: has the child process ended, and how."""

    def gone() -> str | None:
        rc = proc.poll()
        return None if rc is None else f"the {name} exited with status {rc}"

    return gone


def _stop_child(proc: subprocess.Popen[Any], timeout_s: float) -> None:
    """SIGTERM (the child writes its report and stops), SIGKILL if it lingers."""
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _print_demo_summary(summary: dict[str, Any]) -> None:
    keys = ("scenario", "planner", "cost", "seed", "steps", "n_vehicles", "mean_trace_P",
            "final_trace_P", "pos_rmse_m", "vel_rmse_mps", "planner_ms_mean", "wall_s",
            "clock", "tlog")
    brief = {k: summary.get(k) for k in keys}
    track = summary.get("track") or {}
    brief["track_status"] = track.get("status")
    brief["track_confirmed_at_s"] = track.get("confirmed_at_s")
    print(json.dumps(brief, indent=2))


NETNS_ENV = "MUAV_IN_NETNS"


def _unshare_works() -> bool:
    try:
        return subprocess.run(["unshare", "-rn", "true"], capture_output=True,
                              timeout=10).returncode == 0  # fmt: skip
    except (OSError, subprocess.TimeoutExpired):
        return False


def _in_netns(argv: list[str]) -> int:
    """Run ``muav ARGV`` again inside a new loopback-only network namespace; its status."""
    script = 'ip link set lo up && exec "$@"'
    cmd = ["unshare", "-rn", "sh", "-c", script, "sh", sys.executable, "-m", "muav.cli",
           *argv]  # fmt: skip
    # Its own process group: a Ctrl-C at the terminal reaches this process alone, which
    # passes it on once. Were the child to get the terminal's SIGINT and then the one passed
    # on, the second would cut short the outputs it writes after the first.
    child = subprocess.Popen(cmd, env={**os.environ, NETNS_ENV: "1"}, process_group=0)
    while True:
        try:
            return child.wait()
        except KeyboardInterrupt:  # Ctrl-C, SIGTERM or SIGHUP: the child ends the same way
            child.send_signal(signal.SIGTERM)


def run_sitl_demo(args: argparse.Namespace) -> int:
    """``muav demo --sitl``: SITL instances, the radar payload and the ground station.

    Order: ``muav sitl`` starts one instance per aircraft (each waits for its
    SERIAL0 client); the ground station connects to every SERIAL0, which starts
    their clocks together; ``muav radar`` connects to the SERIAL1s (bound a moment
    later: its links wait). Stopped in reverse order, outputs written. When ``muav
    sitl`` stops the team because a PX4's simulated sensors stalled (a PX4 SITL fault),
    the run starts again, at most :data:`SITL_ATTEMPTS` runs in all, the stalled
    run's SITL directories kept as ``sitl-stalled-N``.
    """
    if args.clock == "lockstep":
        raise ca.ArgError("argument --clock: --sitl runs in realtime (SITL has no lockstep)")
    from muav.px4sitl import STALL_EXIT, Px4Error, find_px4_dir
    from muav.sitl import SitlError, find_binary, find_defaults

    autopilots = {v.autopilot for v in load_scenario(args.scenario).vehicles}
    try:  # as muav sitl will, so that a missing binary is the demo's own error line
        if autopilots - {"px4"}:
            find_defaults(args.defaults, find_binary(args.binary))
        if "px4" in autopilots:
            find_px4_dir(args.px4_dir)
    except (SitlError, Px4Error) as exc:
        raise ca.ArgError(str(exc)) from None
    mirror = bool(args.mirror) or args.web is not None  # a namespace would hide the page too
    want_ns = args.netns == "on" or (args.netns == "auto" and not mirror)
    if want_ns and os.environ.get(NETNS_ENV) != "1":
        if _unshare_works():
            return _in_netns(list(args.argv))
        if args.netns == "on":
            raise ca.ArgError("argument --netns: on, but unshare -rn is not permitted here")
        print("muav demo: unshare -rn is not permitted here; SITL listens on every interface",
              file=sys.stderr)  # fmt: skip
    scenario = load_scenario(args.scenario)
    ca.check_duration(args.duration, scenario.dt_s)
    spec = scenario_spec_text(args.scenario)
    out = ca.make_dir(args.out or Path("out/sitl-demo"), "--out")
    web = start_web(args, scenario, "demo", args.planner, args.cost, not args.no_truth)
    # One link per aircraft: announce ourselves before they are heard. SITL runs in realtime.
    opts = StationOptions.from_args(args, out=out, web_server=web, announce=True,
                                    ticks="realtime")  # fmt: skip
    t0 = time.perf_counter()
    code, summary, why = 1, dict[str, Any](), None
    for attempt in range(1, SITL_ATTEMPTS + 1):
        code, summary, why, sitl_rc = _sitl_attempt(args, scenario, spec, out, opts)
        if sitl_rc != STALL_EXIT or attempt == SITL_ATTEMPTS:
            break
        kept = _keep_stalled(out, attempt)
        print(f"muav demo: a PX4 instance's simulated sensors stalled (a PX4 SITL fault; its "
              f"log is kept in {kept}/): starting the run again (attempt {attempt + 1} of "
              f"{SITL_ATTEMPTS})", file=sys.stderr)  # fmt: skip
    if summary:
        _print_demo_summary(summary)
        print(f"SITL demo done in {time.perf_counter() - t0:.2f} s; outputs in {out}/ "
              f"(SITL working directories and dataflash logs in {out}/sitl/)")  # fmt: skip
    say_why("demo", why)
    return code


SITL_ATTEMPTS = 3
"""Runs ``muav demo --sitl`` starts at most, each again after ``muav sitl`` stopped the last
because a PX4's simulated sensors stalled (:data:`muav.px4sitl.STALL_EXIT`)."""


def _keep_stalled(out: Path, attempt: int) -> Path:
    """Move a stalled attempt's SITL working directories aside (``sitl-stalled-N``)."""
    kept = out / f"sitl-stalled-{attempt}"
    shutil.rmtree(kept, ignore_errors=True)
    if (out / "sitl").is_dir():
        (out / "sitl").rename(kept)
    return kept


def _sitl_attempt(
    args: argparse.Namespace, scenario: Scenario, spec: str, out: Path, opts: StationOptions
) -> tuple[int, dict[str, Any], str | None, int | None]:
    """One run of ``muav sitl``, ``muav radar`` and the station; also ``muav sitl``'s status."""
    sitl_cmd = [sys.executable, "-m", "muav.cli", "sitl", "--json", "--scenario", spec,
                "--speedup", f"{args.speedup:g}", "--workdir", str(out / "sitl")]  # fmt: skip
    for opt in ("binary", "defaults", "px4_dir"):
        if getattr(args, opt):
            sitl_cmd += [f"--{opt.replace('_', '-')}", str(Path(getattr(args, opt)).resolve())]
    sitl = subprocess.Popen(sitl_cmd, stdout=subprocess.PIPE, text=True)
    radar: subprocess.Popen[str] | None = None
    links: list[Link] = []
    code, summary, why = 1, dict[str, Any](), None
    try:
        assert sitl.stdout is not None
        first = sitl.stdout.readline()
        if not first:
            sitl.wait()
            return sitl.returncode or 1, {}, None, sitl.returncode  # it said why on stderr
        instances = json.loads(first)["instances"]
        links = [open_or_explain(i["gcs"], "demo", gcs=True) for i in instances]
        radar_link = open_or_explain("udpin:127.0.0.1:0", "demo", gcs=True)
        links.append(radar_link)
        bound = radar_link.local_address
        assert bound is not None
        radar_cmd = [sys.executable, "-m", "muav.cli", "radar", "--scenario", spec,
                     "--out-link", f"udpout:127.0.0.1:{bound[1]}", "--quiet"]  # fmt: skip
        for i in instances:
            radar_cmd += ["--vehicle", i["payload"]]
        # The payload judges each boot clock against the host's at up to --max-speedup.
        radar_cmd += ["--max-speedup", repr(max(20.0, 2.0 * float(args.speedup)))]
        if args.seed is not None:
            radar_cmd += ["--seed", str(args.seed)]
        if args.signing_key:
            radar_cmd += ["--signing-key", str(Path(args.signing_key).resolve())]
        radar = subprocess.Popen(radar_cmd, stdout=subprocess.DEVNULL, text=True)
        code, summary, why = run_station(scenario, args.scenario, opts, links, "demo",
                                         idle_timeout_s=10.0, peer_gone=_exited(sitl, "SITL"))
    finally:
        for lk in links:
            lk.close()
        for proc in (radar, sitl):
            if proc is not None:
                _stop_child(proc, 10.0)
    return code, summary, why, sitl.returncode
