"""``muav sitl``: start one SITL autopilot per aircraft of a scenario: ArduPlane or PX4.

A ``[[vehicle]]`` with ``autopilot = "px4"`` gets a PX4 SITL instance (its SIH
fixed-wing, :mod:`muav.px4sitl`: ports, the 0 m AMSL home and how it is stopped are
described there); every other one an ArduPlane SITL instance, as below. One team may
mix both: each aircraft keeps its sysid (``i + 1``) and its own pair of links, so one
ground station and one radar payload fly them all.

Instance ``i`` (``-I i``) of ArduPilot's ``arduplane`` SITL binary flies the
scenario's ``[[vehicle]]`` ``i``: MAVLink system id ``i + 1``, home at that
vehicle's position (its ``north_m``/``east_m`` about the base, converted to
latitude and longitude; the ground at the base's altitude; its ``heading_deg``),
its own working directory (``eeprom.bin``, ``logs/``), parameters wiped to the
defaults file (``-w``) and the run's ``--speedup``. Each instance opens three
MAVLink serial ports on TCP (ArduPilot's SITL layout):

* ``5760 + 10 i`` SERIAL0: the ground station's. The simulation does not start
  until a client connects here; the instances' clocks therefore start when the
  ground station connects to all of them.
* ``5762 + 10 i`` SERIAL1: the radar payload's (``muav radar``). SITL binds it only
  after SERIAL0 has a client; muav's ``tcp:`` links wait and retry, so the start
  order of ``muav gcs`` and ``muav radar`` does not matter.
* ``5763 + 10 i`` SERIAL2: in a team with PX4, the clock pacer's
  (:mod:`muav.pacer`: ArduPlane's ``SIM_SPEEDUP`` follows PX4's clock; ``--no-pace``
  leaves it); else unused. UDP ``5501 + 10 i`` for RC input.

SITL binds these on every interface: run it, and everything that talks to it,
inside a network namespace with only loopback (``unshare -rn``) unless the
machine's network is yours. :class:`SitlTeam` is the process manager used by the
command and by ``muav demo --sitl``; it never talks MAVLink itself.

The binary is found at ``--binary``, else ``$MUAV_SITL_BINARY``, else ``arduplane``
on ``PATH``; the defaults file at ``--defaults``, else ``$MUAV_SITL_DEFAULTS``, else
``plane.parm`` beside the binary (ArduPilot's ``Tools/autotest/models/plane.parm``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from muav import px4sitl
from muav.pacer import PacerThread
from muav.processes import ended, stop_all
from muav.px4sitl import Px4Error, Px4Instance, Px4Team
from muav_core.config import ConfigError, Scenario
from muav_core.geometry import ned_to_geodetic
from muav_core.sources import SCENARIO_HELP, load_scenario

SERIAL0_BASE_PORT = 5760
SERIAL1_BASE_PORT = 5762
PORTS_PER_INSTANCE = 10
BINARY_ENV = "MUAV_SITL_BINARY"
DEFAULTS_ENV = "MUAV_SITL_DEFAULTS"


class SitlError(RuntimeError):
    """SITL cannot be started (binary or defaults missing, an instance died)."""


@dataclass(frozen=True)
class SitlInstance:
    """One SITL instance: where it flies from and where it listens."""

    index: int
    sysid: int
    home: tuple[float, float, float, float]  # lat deg, lon deg, alt m, heading deg
    workdir: Path

    @property
    def gcs_url(self) -> str:
        """The ground station's link (SERIAL0)."""
        return f"tcp:127.0.0.1:{SERIAL0_BASE_PORT + PORTS_PER_INSTANCE * self.index}"

    @property
    def payload_url(self) -> str:
        """The radar payload's link (SERIAL1)."""
        return f"tcp:127.0.0.1:{SERIAL1_BASE_PORT + PORTS_PER_INSTANCE * self.index}"

    @property
    def home_arg(self) -> str:
        lat, lon, alt, hdg = self.home
        return f"{lat:.7f},{lon:.7f},{alt:.2f},{hdg:.1f}"


def vehicle_homes(scenario: Scenario) -> list[tuple[float, float, float, float]]:
    """Each ``[[vehicle]]``'s position as a SITL home (lat, lon, ground alt, heading)."""
    origin = scenario.base.origin
    homes = []
    for v in scenario.vehicles:
        lat, lon, _alt = ned_to_geodetic(v.north_m, v.east_m, 0.0, origin)
        homes.append((lat, lon, scenario.base.alt_m, v.heading_deg % 360.0))
    return homes


def plan_instances(scenario: Scenario, workdir: Path, count: int | None = None) -> list[
    SitlInstance
]:
    """The instances for ``scenario``'s first ``count`` vehicles (default: all)."""
    homes = vehicle_homes(scenario)
    n = len(homes) if count is None else count
    if not 1 <= n <= len(homes):
        raise ConfigError(f"--count must be 1..{len(homes)} (the scenario's [[vehicle]]s)")
    return [SitlInstance(i, i + 1, homes[i], workdir / f"i{i}") for i in range(n)]


def find_binary(explicit: str | None) -> Path:
    """The ``arduplane`` SITL binary (module docstring: where it is looked for)."""
    cand = explicit or os.environ.get(BINARY_ENV) or shutil.which("arduplane")
    if not cand:
        raise SitlError(
            f"no ArduPlane SITL binary: pass --binary PATH or set {BINARY_ENV} (build it "
            "from ArduPilot with ./waf configure --board sitl && ./waf plane)"
        )
    path = Path(cand).expanduser()
    if not (path.is_file() and os.access(path, os.X_OK)):
        given = "--binary" if explicit else (f"${BINARY_ENV}" if os.environ.get(BINARY_ENV)
                                             else "PATH's arduplane")  # fmt: skip
        raise SitlError(f"{given} {path}: not an executable file")
    return path.resolve()


def find_defaults(explicit: str | None, binary: Path) -> Path:
    """The parameter defaults file (ArduPilot's ``plane.parm``)."""
    cand = explicit or os.environ.get(DEFAULTS_ENV)
    path = Path(cand).expanduser() if cand else binary.parent / "plane.parm"
    if not path.is_file():
        given = "--defaults " if explicit else (f"${DEFAULTS_ENV} " if cand else "")
        raise SitlError(
            f"{given}{path}: no such defaults file (pass --defaults: ArduPilot's "
            "Tools/autotest/models/plane.parm)"
        )
    return path.resolve()


class SitlTeam:
    """Start, watch and stop SITL instances (a context manager).

    Parameters
    ----------
    instances : list of SitlInstance
    binary, defaults : Path
    speedup : float
        SITL's ``--speedup``.
    log : TextIO
        Where each instance's output goes (one file per instance is kept in its
        working directory as ``sitl.log``; this gets the one-line notices).
    """

    def __init__(
        self,
        instances: list[SitlInstance],
        binary: Path,
        defaults: Path,
        speedup: float,
        log: TextIO = sys.stderr,
    ) -> None:
        self.instances = instances
        self.binary = binary
        self.defaults = defaults
        self.speedup = speedup
        self.log = log
        self.procs: list[subprocess.Popen[bytes]] = []

    def command(self, inst: SitlInstance) -> list[str]:
        """The SITL command line of one instance."""
        return [
            str(self.binary), "--model", "plane", "--speedup", f"{self.speedup:g}",
            "--defaults", str(self.defaults), f"-I{inst.index}", "--sysid", str(inst.sysid),
            "--home", inst.home_arg, "-w",
        ]  # fmt: skip

    def start(self) -> None:
        for inst in self.instances:
            try:
                inst.workdir.mkdir(parents=True, exist_ok=True)
                out = open(inst.workdir / "sitl.log", "wb")  # noqa: SIM115 - the child owns it
            except OSError as exc:
                self.stop()
                raise SitlError(f"{inst.workdir}: {exc.strerror}") from exc
            try:
                proc = subprocess.Popen(
                    self.command(inst), cwd=inst.workdir, stdout=out, stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL, start_new_session=True,
                )  # fmt: skip
            except OSError as exc:
                self.stop()
                raise SitlError(f"{self.binary}: {exc.strerror}") from exc
            finally:
                out.close()
            self.procs.append(proc)

    def dead(self) -> list[tuple[SitlInstance, int]]:
        """Instances whose process has ended, with its exit status."""
        return ended(self.instances, self.procs)

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM every instance, SIGKILL what is still there after ``timeout_s``."""
        stop_all(self.procs, timeout_s)

    def describe(self) -> list[str]:
        """One line per instance: sysid, home and its two links."""
        return [
            f"SITL -I{inst.index}: sysid {inst.sysid}, home {inst.home_arg}, "
            f"ground station {inst.gcs_url}, payload {inst.payload_url}"
            for inst in self.instances
        ]

    def __enter__(self) -> SitlTeam:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


Instance = SitlInstance | Px4Instance


def plan_team(scenario: Scenario, workdir: Path, count: int | None = None) -> tuple[
    list[SitlInstance], list[Px4Instance]
]:
    """The ArduPlane and the PX4 instances for ``scenario``'s first ``count`` vehicles."""
    ardu = plan_instances(scenario, workdir, count)
    px4 = [p for p in px4sitl.plan_instances(scenario, workdir, len(ardu))
           if scenario.vehicles[p.index].autopilot == "px4"]  # fmt: skip
    on_px4 = {p.index for p in px4}
    return [a for a in ardu if a.index not in on_px4], px4


def gcs_and_radar_commands(
    instances: list[Instance], scenario_spec: str, radar_port: int, out: str
) -> tuple[list[str], list[str]]:
    """The ``muav gcs`` and ``muav radar`` command lines that fly these instances."""
    gcs = ["muav", "gcs"]
    for inst in instances:
        gcs += ["--vehicle", inst.gcs_url]
    gcs += ["--vehicle", f"udpin:127.0.0.1:{radar_port}", "--scenario", scenario_spec,
            "--clock", "realtime", "--out", out]  # fmt: skip
    radar = ["muav", "radar"]
    for inst in instances:
        radar += ["--vehicle", inst.payload_url]
    radar += ["--out-link", f"udpout:127.0.0.1:{radar_port}", "--scenario", scenario_spec]
    return gcs, radar


def add_sitl_args(p: argparse.ArgumentParser) -> None:
    """The options that say where SITL is (shared with ``muav demo --sitl``)."""
    p.add_argument("--binary", default=None, metavar="PATH",
                   help=f"ArduPlane SITL binary (default: ${BINARY_ENV}, else arduplane on "
                   "PATH)")  # fmt: skip
    p.add_argument("--defaults", default=None, metavar="FILE",
                   help=f"parameter defaults (default: ${DEFAULTS_ENV}, else plane.parm "
                   "beside the binary)")  # fmt: skip
    p.add_argument("--px4-dir", default=None, metavar="DIR",
                   help=f"the PX4 SITL package, for aircraft with autopilot = \"px4\" "
                   f"(default: ${px4sitl.PX4_DIR_ENV}, else ../shared/px4 beside the "
                   "repository)")  # fmt: skip


def register(subparsers: Any) -> None:
    """Add the ``sitl`` subcommand."""
    from muav_core import cliargs as ca

    p = subparsers.add_parser(
        "sitl",
        help="start one SITL autopilot (ArduPlane or PX4) per scenario aircraft and print "
        "their links",
        description=(
            "Start a SITL instance i for the scenario's [[vehicle]] i (sysid i+1, home at its "
            "position, own working directory): PX4 SITL for autopilot = \"px4\", ArduPlane "
            "SITL otherwise; print the ground-station and payload links and the muav gcs / "
            "muav radar commands that fly them, and run until Ctrl-C, SIGTERM or SIGHUP, "
            "then stop every instance (by pid)."
        ),
    )
    p.add_argument("--scenario", default="paper", type=ca.scenario_spec,
                   help=ca.default_help(SCENARIO_HELP))
    p.add_argument("--count", type=ca.positive_int, default=None,
                   help="instances (default: one per [[vehicle]])")  # fmt: skip
    p.add_argument("--speedup", type=ca.positive_float, default=1.0,
                   help=ca.default_help("SITL's simulation speed-up"))  # fmt: skip
    p.add_argument("--workdir", type=ca.output_dir, default=None, metavar="DIR",
                   help="instance working directories go here as i0, i1, ..., created if "
                   "missing (default: a temporary directory, removed at the end)")  # fmt: skip
    p.add_argument("--json", action="store_true",
                   help="print the instances as one JSON line (for programs) instead of text")
    p.add_argument("--radar-port", type=ca.port, default=14551,
                   help=ca.default_help("UDP port of the printed commands' radar link"))
    p.add_argument("--no-pace", action="store_true",
                   help="in a team of ArduPlane and PX4, leave each simulator at its own "
                   "speed-up (default: ArduPlane's SIM_SPEEDUP follows PX4's clock, "
                   "muav.pacer)")  # fmt: skip
    add_sitl_args(p)
    p.set_defaults(func=run)


def _describe(inst: Instance) -> dict[str, object]:
    if isinstance(inst, Px4Instance):
        return {**inst.as_dict(), "autopilot": "px4"}
    return {"index": inst.index, "sysid": inst.sysid, "home": inst.home_arg, "gcs": inst.gcs_url,
            "payload": inst.payload_url, "workdir": str(inst.workdir), "autopilot": "arduplane"}


def _report_pacing(report: dict[str, Any], workdir: Path | None) -> None:
    """One line per paced ArduPlane on stderr; ``pacing.json`` in the working directory."""
    rates = ", ".join(f"sysid {k} {r:.3f}" for k, r in report["reference_rates"].items()
                      if r is not None) or "not heard"  # fmt: skip
    print(f"muav sitl: PX4 clock ran at {rates} s per host s", file=sys.stderr)
    for sysid, f in report["followers"].items():
        if f["speedup_min"] is None:
            print(f"muav sitl: ArduPlane sysid {sysid} not paced (its clock was not heard "
                  "with PX4's)", file=sys.stderr)  # fmt: skip
            continue
        print(f"muav sitl: ArduPlane sysid {sysid} paced onto PX4's clock: SIM_SPEEDUP "
              f"{f['speedup_min']:g}-{f['speedup_max']:g}, gap at the end {f['last_gap_s']:+.2f} s"
              f", at most {f['max_gap_after_lock_s']:.2f} s once locked", file=sys.stderr)
    if workdir is not None:
        (workdir / "pacing.json").write_text(json.dumps(report, indent=1) + "\n")


def run(args: argparse.Namespace) -> int:
    """``muav sitl``: start the instances, print their links, wait for a stop signal."""
    if not (args.speedup > 0 and args.speedup < float("inf")):
        print("muav sitl: error: --speedup must be a positive number", file=sys.stderr)
        return 2
    scenario = load_scenario(args.scenario)
    ardu, px4 = plan_team(scenario, Path("."), args.count)  # --count checked first
    binary = defaults = px4_dir = None
    try:
        if ardu:
            binary = find_binary(args.binary)
            defaults = find_defaults(args.defaults, binary)
        if px4:
            px4_dir = px4sitl.find_px4_dir(args.px4_dir)
            for p in px4:
                holder = px4sitl.lock_holder(p.index)
                if holder is not None:
                    raise Px4Error(f"PX4 instance {p.index} is already running here (pid "
                                   f"{holder}): stop it first")  # fmt: skip
    except (SitlError, Px4Error) as exc:
        print(f"muav sitl: error: {exc}", file=sys.stderr)
        return 2
    tmp = None
    if args.workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="muav-sitl-")
        workdir = Path(tmp.name)
    else:
        from muav_core.cliargs import make_dir

        workdir = make_dir(args.workdir, "--workdir")
    ardu, px4 = plan_team(scenario, workdir, args.count)
    instances: list[Instance] = sorted([*ardu, *px4], key=lambda i: i.sysid)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    teams: list[SitlTeam | Px4Team] = []
    if ardu:
        assert binary is not None and defaults is not None
        teams.append(SitlTeam(ardu, binary, defaults, args.speedup))
    if px4:
        assert px4_dir is not None
        teams.append(Px4Team(px4, px4_dir, args.speedup))
    pacer: PacerThread | None = None
    code = 0
    try:
        for team in teams:
            team.start()
        if ardu and px4 and not args.no_pace:
            pacer = PacerThread({p.sysid: p.index for p in px4},
                                {a.sysid: a.index for a in ardu}, args.speedup, sys.stderr)
            pacer.start()
        if args.json:
            print(json.dumps({"instances": [_describe(i) for i in instances]}), flush=True)
        else:
            for team in teams:
                for line in team.describe():
                    print(line, flush=True)
            gcs, radar = gcs_and_radar_commands(instances, args.scenario, args.radar_port,
                                                "run/sitl")  # fmt: skip
            print("fly them with (either order):", flush=True)
            print("  " + " ".join(gcs), flush=True)
            print("  " + " ".join(radar), flush=True)
        while not stop.wait(0.5):
            stalled = [i for team in teams if isinstance(team, Px4Team) for i in team.stalled()]
            if stalled:
                print(f"muav sitl: {px4sitl.stall_message(stalled[0])}", file=sys.stderr)
                code = px4sitl.STALL_EXIT
                break
            dead = [(inst, rc) for team in teams for inst, rc in team.dead()]
            if dead:
                inst, rc = dead[0]
                log = inst.workdir / ("px4.log" if isinstance(inst, Px4Instance) else "sitl.log")
                print(f"muav sitl: instance {inst.index} (sysid {inst.sysid}) exited with "
                      f"status {rc} (see {log})", file=sys.stderr)  # fmt: skip
                code = 1
                break
    except (SitlError, Px4Error) as exc:
        print(f"muav sitl: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        started = any(team.procs for team in teams)
        if pacer is not None:
            _report_pacing(pacer.stop(), None if tmp is not None else workdir)
        for team in teams:
            team.stop()
        if tmp is not None:
            tmp.cleanup()
    if started:
        print("SITL instances stopped", flush=True)
    return code
