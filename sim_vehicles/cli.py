"""``muav vehicles``: run the emulated fleet against a ground station."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Any

from muav_core.cliargs import (
    ArgError,
    check_listen_ports,
    default_help,
    fault_value,
    finite_float,
    link_url,
    make_parent,
    non_negative_int,
    output_file,
    positive_float,
    positive_or_inf,
    scenario_spec,
    signing_key_file,
    sysid_list,
)
from muav_core.sources import SCENARIO_HELP, load_scenario
from sim_vehicles.fleet import GCS_LOST_TIMEOUT_S, START_TIMEOUT_S
from sim_vehicles.process import stop_event


def register(subparsers: Any) -> None:
    """Add the ``vehicles`` subcommand."""
    p = subparsers.add_parser(
        "vehicles",
        help="emulate the scenario's aircraft and target over MAVLink",
        description=(
            "One process emulating the scenario's N fixed-wing aircraft (MAVLink sysid 1..N, "
            "component 1, one socket each) and the truth target. The lockstep handshake is in "
            "docs/mavlink.md. Prints a JSON report on stdout at the end."
        ),
    )
    p.add_argument("--scenario", default="paper", type=scenario_spec,
                   help=default_help(SCENARIO_HELP))
    p.add_argument(
        "--gcs",
        required=True,
        type=link_url,
        metavar="URL",
        help="ground station URL: udpout:HOST:PORT (usual), udpin:HOST:PORT (aircraft i "
        "listens on PORT+i-1), tcp:HOST:PORT or mem:NAME (required)",
    )
    p.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime",
                   help=default_help("realtime: vehicle time follows the wall clock; "
                                     "lockstep: one step per ground-station MUAV_STEP"))
    p.add_argument("--speedup", type=positive_float, default=1.0,
                   help=default_help("realtime: vehicle s per wall s"))
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="truth and noise seed (default: the scenario's)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="vehicle seconds to run (default: until stopped)")
    p.add_argument("--lockstep-timeout", type=positive_float, default=5.0, metavar="S",
                   help=default_help("wall s to wait for MUAV_STEP"))
    p.add_argument(
        "--start-timeout",
        type=positive_or_inf,
        default=START_TIMEOUT_S,
        metavar="S",
        help=default_help("wall s to wait for the first ground-station HEARTBEAT before the "
                          "clock starts (inf: forever, as SITL); without one the run ends "
                          "with status 1"),
    )
    p.add_argument(
        "--gcs-lost-timeout",
        type=positive_or_inf,
        default=GCS_LOST_TIMEOUT_S,
        metavar="S",
        help=default_help("wall s without anything from a ground station already heard "
                          "after which the run ends with status 1 (inf: never)"),
    )
    p.add_argument(
        "--no-wait-gcs",
        dest="wait_gcs",
        action="store_false",
        help="realtime: start the clock at once instead of when the ground station's first "
        "HEARTBEAT arrives (the default, as ArduPlane SITL waits for its first client)",
    )
    p.add_argument("--tlog", type=output_file, default=None, metavar="FILE",
                   help="write the aircraft's traffic to this tlog, its folder created if "
                   "missing (default: none)")
    p.add_argument(
        "--payload",
        default=None,
        type=link_url,
        metavar="URL",
        help="udpout:HOST:PORT: every aircraft also talks to a radar payload there (its "
        "SERIAL1, for muav radar; fleet.profile = 'arduplane' carries no radar; default: none)",
    )
    p.add_argument("--quiet", action="store_true", help="only warnings on stderr")
    add_link_security_and_fault_args(p)
    p.set_defaults(func=run)
    from sim_vehicles import payload

    payload.register(subparsers)  # muav radar


def add_link_security_and_fault_args(p: argparse.ArgumentParser) -> None:
    """``--signing-key``, the fault flags, ``--only`` and ``--start-unix`` ."""
    p.add_argument("--signing-key", default=None, metavar="FILE", type=signing_key_file,
                   help="MAVLink 2 signing: 32 raw bytes, or a passphrase (SHA-256, as "
                   "MAVProxy); unsigned and wrongly signed input is rejected and counted "
                   "(default: unsigned)")
    p.add_argument("--allow-unsigned-heartbeat", action="store_true",
                   help="with --signing-key: accept unsigned HEARTBEAT (RADIO_STATUS always)")
    f = p.add_argument_group(
        "injected link faults",
        "per datagram, seeded from the run seed; VALUE applies both ways, UP:DOWN sets "
        "ground station->aircraft and aircraft->ground station separately; delays are "
        "vehicle-clock ms in realtime, wall ms in lockstep (docs/reliability.md)",
    )
    prob, ms = fault_value(probability=True), fault_value(probability=False)
    f.add_argument("--loss", default="0", metavar="P", type=prob,
                   help=default_help("loss probability"))
    f.add_argument("--delay-ms", default="0", metavar="D", type=ms,
                   help=default_help("fixed delay [ms]"))
    f.add_argument("--jitter-ms", default="0", metavar="J", type=ms,
                   help=default_help("extra U(0, J) delay [ms]"))
    f.add_argument("--duplicate", default="0", metavar="P", type=prob,
                   help=default_help("duplication probability"))
    f.add_argument("--reorder", default="0", metavar="P", type=prob,
                   help=default_help("probability that a datagram leaves the FIFO and is "
                                     "overtaken"))
    f.add_argument("--corrupt", default="0", metavar="P", type=prob,
                   help=default_help("one bit flipped, probability"))
    p.add_argument("--only", default=None, metavar="SYSID[,SYSID...]", type=sysid_list,
                   help="emulate only these aircraft of the scenario (one per process; "
                   "default: all)")
    p.add_argument("--start-unix", type=finite_float, default=None, metavar="T",
                   help="realtime: UNIX time of vehicle t = 0, shared by separately started "
                   "or restarted fleet processes (default: when the clock starts)")


def link_options(args: argparse.Namespace) -> dict[str, Any]:
    """FleetOptions fields from the flags of :func:`add_link_security_and_fault_args`.

    Raises
    ------
    ValueError
        A bad key file or fault value (the message names it).
    """
    from muav_core.mavlink.faults import specs_from_flags
    from muav_core.mavlink.signing import load_key

    up, down = specs_from_flags(args.loss, args.delay_ms, args.jitter_ms, args.duplicate,
                                args.reorder, args.corrupt)
    only = None
    if args.only:
        only = tuple(int(x) for x in args.only.split(","))
    return {
        "signing_key": load_key(args.signing_key) if args.signing_key else None,
        "signing_key_path": str(args.signing_key) if args.signing_key else None,
        "allow_unsigned_heartbeat": args.allow_unsigned_heartbeat,
        "faults_up": up,
        "faults_down": down,
        "only": only,
        "start_unix_s": args.start_unix,
    }


def run(args: argparse.Namespace) -> int:
    """Run the fleet until its duration ends or SIGINT/SIGTERM; print a JSON summary."""
    from sim_vehicles.fleet import Fleet, FleetOptions

    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    if args.speedup <= 0:
        raise ArgError(f"argument --speedup: must be positive, got {args.speedup:g}")
    scenario = load_scenario(args.scenario)
    try:
        extra = link_options(args)
    except ValueError as exc:
        raise ArgError(str(exc)) from None
    sysids = extra["only"] or range(1, scenario.n_vehicles + 1)
    if missing := sorted(set(sysids) - set(range(1, scenario.n_vehicles + 1))):
        raise ArgError(f"argument --only: no aircraft {missing[0]} in the scenario (sysids 1.."
                       f"{scenario.n_vehicles})")  # fmt: skip
    check_listen_ports(args.gcs, list(sysids), "--gcs")
    if args.tlog is not None:
        make_parent(args.tlog, "--tlog")
    options = FleetOptions(
        **extra,
        clock=args.clock,
        speedup=args.speedup,
        seed=args.seed,
        duration_s=args.duration,
        lockstep_timeout_s=args.lockstep_timeout,
        start_timeout_s=args.start_timeout,
        gcs_lost_timeout_s=args.gcs_lost_timeout,
        tlog_path=None if args.tlog is None else str(args.tlog),
        wait_for_gcs=args.wait_gcs,
    )
    stop = stop_event()
    try:
        factory = None
        if args.payload:
            from sim_vehicles.second_port import second_port_factory

            factory = second_port_factory(args.payload)
        fleet = Fleet(scenario, args.gcs, options, stop=stop, link_factory=factory)
    except ValueError as exc:
        raise ArgError(str(exc)) from None
    except OSError as exc:  # a link that passed its checks and still cannot open
        raise ArgError(f"argument --gcs: {args.gcs}: cannot open: {exc.strerror or exc}") from None
    logging.getLogger("muav.vehicles").info(
        "%d aircraft (sysid 1..%d) -> %s, clock %s x%g, seed %d",
        len(fleet.aircraft), len(fleet.aircraft), args.gcs, args.clock, args.speedup, fleet.seed,
    )
    with fleet:
        report = fleet.run()
    print(json.dumps({
        "clock": report.clock, "steps": report.steps, "t_end_s": report.t_end_s,
        "wall_s": round(report.wall_s, 3), "lockstep_timeouts": report.lockstep_timeouts,
        "lockstep_resends": report.lockstep_resends,
        "sent": report.sent, "aircraft": report.aircraft,
        "failure": report.failure, "link_health": report.link_health,
    }, sort_keys=True), flush=True)  # fmt: skip
    if report.failure is not None:
        print(f"muav vehicles: {report.failure}", file=sys.stderr)
        return 1
    return 0
