"""Start N PX4 SITL instances (the SIH fixed-wing) for a scenario, and stop them by pid.

PX4 is found at ``--px4-dir``, else ``$MUAV_PX4_DIR``, else ``../shared/px4`` beside
the repository: a directory holding ``bin/px4`` and the ROMFS ``etc/`` (the
headless ``px4_sitl`` build with its built-in SIH simulator, airframe
``sihsim_airplane``). It is never copied into the project.

Instance ``i`` (``px4 -i i``) flies the scenario's ``[[vehicle]]`` ``i``:

* MAVLink system id ``i + 1`` (PX4's ``MAV_SYS_ID`` default for instance ``i``);
* home (``PX4_HOME_LAT``/``PX4_HOME_LON``) at that vehicle's position about the base;
* home altitude **0 m AMSL** whatever the base's altitude: PX4's fixed-wing altitude
  controller (TECS) starts its altitude reference at the altitude it sees before
  the estimator has its GPS origin, about 0 m, and ramps it up at about 3 m/s; from
  a home well above sea level it is still far below the aircraft when the take-off
  ends and the aircraft dives into the ground (an upstream bug). Every altitude
  PX4 reports is therefore :attr:`Px4Instance.alt_shift_m` (the base's altitude)
  lower than the scenario's, and every altitude sent to it must be lowered by the
  same amount (:func:`muav_core.mavlink.px4.to_px4_amsl_m`). The cost: SIH flies
  in sea-level air (true airspeed about 7 % below what the same indicated airspeed
  gives at 1500 m), and an altitude not shifted is 1400 m wrong for a base at 1400 m;
  positions in the horizontal are unaffected;
* ``PX4_SIM_SPEED_FACTOR`` = the run's speed factor (lockstep: PX4's clock runs
  that many times faster than the host's, when the machine keeps up);
* a fresh working directory ``WORKDIR/iN`` (wiped first: PX4 keeps its parameters
  there) with the ``px4-*`` module links PX4's startup scripts call on ``PATH``,
  and its output in ``px4.log``; ULog logging off.

Ports of instance ``i`` (UDP, PX4's SITL layout):

* ``18570 + i``: the ground station's link (PX4's "GCS" MAVLink instance, Normal
  mode). PX4 sends its HEARTBEATs to 14550 until a packet arrives, then only to
  the first sender's address and port, never to another: each aircraft needs a
  link of its own from one socket (``udpout:127.0.0.1:18570+i``), opened once.
* ``14580 + i``: the radar payload's (PX4's "API/offboard" instance, Onboard
  mode). It latches on to its first sender the same way, so the payload's
  ``udpout:127.0.0.1:14580+i`` is a second, independent link to the same autopilot.
* ``19410 + i``: where PX4 sends its SIH viewer link (simulated time in
  HIL_ACTUATOR_CONTROLS); in a team with ArduPlane, :mod:`muav.pacer` reads PX4's
  clock there.

PX4 binds these on every interface: run it, and everything that talks to it,
inside a network namespace with only loopback (``unshare -rn``), as ArduPlane
SITL. PX4 also keeps ``/tmp/px4_lock-i`` and ``/tmp/px4-sock-i`` (the
module-command socket), shared machine-wide: two teams with the same instance
numbers on one ``/tmp`` collide.

Stopping: ``px4 -d`` is its own process (no fork), started in a new session with
``PR_SET_PDEATHSIG`` so that the kernel sends it SIGTERM when the launcher dies,
even by SIGKILL; :meth:`Px4Team.stop` sends SIGTERM by pid and SIGKILL after a
timeout, on Ctrl-C and on failure as on a normal end.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from muav.processes import ended, stop_all
from muav_core.cliargs import positive_float, positive_int
from muav_core.config import ConfigError, Scenario
from muav_core.geometry import ned_to_geodetic
from muav_core.sources import SCENARIO_HELP, load_scenario

PX4_DIR_ENV = "MUAV_PX4_DIR"
REPO = Path(__file__).resolve().parents[1]
DEFAULT_PX4_DIR = REPO.parent / "shared" / "px4"
GCS_BASE_PORT = 18570
"""PX4's GCS MAVLink instance listens on UDP ``18570 + i``."""
PAYLOAD_BASE_PORT = 14580
"""PX4's API/offboard (Onboard mode) MAVLink instance listens on UDP ``14580 + i``."""
HEARTBEAT_PORT = 14550
"""Where every instance sends its HEARTBEATs before its GCS link has a partner."""
PX4_HOME_ALT_M = 0.0
"""PX4's home altitude AMSL, whatever the scenario's (module docstring: the TECS bug)."""
AIRFRAME = "sihsim_airplane"
MAX_INSTANCES = 10
"""PX4's ports step by one per instance; 10 keeps 18570+i clear of 18580 and up."""


LOCK_DIR = Path("/tmp")
"""Where PX4 keeps ``px4_lock-N`` (a POSIX lock held while instance N runs), machine-wide."""


class Px4Error(RuntimeError):
    """PX4 cannot be started (no package, no ``unshare``, an instance in use or died)."""


STALL_TEXTS = ("No valid data from Baro", "No valid data from Compass")
"""What PX4 prints (and sends as STATUSTEXT) when its SIH baro and compass stop: a PX4 SITL
fault, seen in about 1 boot in 15 here, right after arming. The aircraft never flies
again (failsafe, AUTO.LAND); only a fresh PX4 does."""

STALL_EXIT = 3
"""Exit status of a launcher that stopped its team because an instance's sensors stalled
(:data:`STALL_TEXTS`): the run can be started again as it was."""


def stall_message(inst: Px4Instance) -> str:
    """The one line a launcher prints for a stalled instance."""
    return (f"PX4 -i {inst.index} (sysid {inst.sysid}): its simulated baro and compass "
            f"stopped (\"No valid data from Baro 0\", a PX4 SITL fault; see "
            f"{inst.workdir / 'px4.log'}); every instance stopped: start the run again")


def lock_holder(index: int, lock_dir: Path = LOCK_DIR) -> int | None:
    """The pid holding PX4 instance ``index``'s lock file, or None where it is free.

    Read from ``/proc/locks`` (nothing is locked or opened for writing here): PX4
    refuses to start an instance whose lock another PX4 holds, and it does so
    silently in daemon mode, so the launcher asks first.
    """
    try:
        st = (lock_dir / f"px4_lock-{index}").stat()
        text = Path("/proc/locks").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        parts = line.split()
        if len(parts) < 6 or parts[1] not in ("POSIX", "OFDLCK"):
            continue
        try:
            major, minor, inode = parts[5].split(":")
            pid = int(parts[4])
        except ValueError:
            continue
        if int(inode) == st.st_ino and os.makedev(int(major, 16), int(minor, 16)) == st.st_dev:
            return pid
    return None


@dataclass(frozen=True)
class Px4Instance:
    """One PX4 instance: where it flies from and where it listens.

    Attributes
    ----------
    index : int
        PX4's instance number ``-i`` (ports and ``/tmp`` files follow it).
    sysid : int
        Its MAVLink system id, ``index + 1``.
    lat_deg, lon_deg : float
        Its home (the scenario vehicle's position).
    heading_deg : float
        The scenario vehicle's heading; PX4's runway take-off starts along the SIH
        airframe's initial yaw (north), so this is informative only.
    alt_shift_m : float
        The scenario's base altitude minus PX4's home altitude (0 m): add it to every
        altitude PX4 reports, subtract it from every altitude sent.
    workdir : Path
    """

    index: int
    sysid: int
    lat_deg: float
    lon_deg: float
    heading_deg: float
    alt_shift_m: float
    workdir: Path

    @property
    def gcs_url(self) -> str:
        """The ground station's link (PX4's GCS instance)."""
        return f"udpout:127.0.0.1:{GCS_BASE_PORT + self.index}"

    @property
    def payload_url(self) -> str:
        """The radar payload's link (PX4's Onboard API instance)."""
        return f"udpout:127.0.0.1:{PAYLOAD_BASE_PORT + self.index}"

    def as_dict(self) -> dict[str, object]:
        """The instance for ``--json`` and for the tests."""
        return {"index": self.index, "sysid": self.sysid, "lat_deg": self.lat_deg,
                "lon_deg": self.lon_deg, "heading_deg": self.heading_deg,
                "px4_home_alt_m": PX4_HOME_ALT_M, "alt_shift_m": self.alt_shift_m,
                "gcs": self.gcs_url, "payload": self.payload_url,
                "workdir": str(self.workdir)}  # fmt: skip


def plan_instances(scenario: Scenario, workdir: Path, count: int | None = None) -> list[
    Px4Instance
]:
    """The instances for ``scenario``'s first ``count`` vehicles (default: all).

    Raises
    ------
    ConfigError
        ``count`` outside 1..(the scenario's vehicles), or more than :data:`MAX_INSTANCES`.
    """
    n_veh = len(scenario.vehicles)
    n = n_veh if count is None else count
    if not 1 <= n <= n_veh:
        raise ConfigError(f"--count must be 1..{n_veh} (the scenario's [[vehicle]]s)")
    if n > MAX_INSTANCES:
        raise ConfigError(f"at most {MAX_INSTANCES} PX4 instances (their ports would overlap)")
    origin = scenario.base.origin
    out = []
    for i, v in enumerate(scenario.vehicles[:n]):
        lat, lon, _alt = ned_to_geodetic(v.north_m, v.east_m, 0.0, origin)
        out.append(Px4Instance(i, i + 1, lat, lon, v.heading_deg % 360.0,
                               scenario.base.alt_m - PX4_HOME_ALT_M,
                               workdir / f"i{i}"))  # fmt: skip
    return out


def find_px4_dir(explicit: str | None = None) -> Path:
    """The PX4 package directory (module docstring: where it is looked for).

    Raises
    ------
    Px4Error
        No directory there holds an executable ``bin/px4`` and an ``etc/``.
    """
    cand = explicit or os.environ.get(PX4_DIR_ENV)
    path = Path(cand).expanduser() if cand else DEFAULT_PX4_DIR
    given = "--px4-dir " if explicit else (f"${PX4_DIR_ENV} " if cand else "")
    binary = path / "bin" / "px4"
    if not (binary.is_file() and os.access(binary, os.X_OK) and (path / "etc").is_dir()):
        raise Px4Error(
            f"{given}{path}: no PX4 SITL package (bin/px4 and etc/; set {PX4_DIR_ENV} to "
            "a px4_sitl build with the SIH simulator)"
        )
    return path.resolve()


def module_names(px4_dir: Path) -> list[str]:
    """The ``px4-NAME`` commands PX4's startup scripts call (from ``bin/px4-alias.sh``)."""
    text = (px4_dir / "bin" / "px4-alias.sh").read_text()
    return sorted(set(re.findall(r"'px4-([A-Za-z0-9_]+) ", text)))


def make_module_links(px4_dir: Path, bindir: Path) -> None:
    """``bindir/px4-NAME`` -> ``bin/px4`` for every module (a copy may have lost them)."""
    bindir.mkdir(parents=True, exist_ok=True)
    px4 = px4_dir / "bin" / "px4"
    for name in module_names(px4_dir):
        link = bindir / f"px4-{name}"
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(px4)
    shutil.copyfile(px4_dir / "bin" / "px4-alias.sh", bindir / "px4-alias.sh")


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the launcher dies (Linux PR_SET_PDEATHSIG)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: stop() still stops it by pid
    os.setsid()


class Px4Team:
    """Start, watch and stop PX4 instances (a context manager).

    Parameters
    ----------
    instances : list of Px4Instance
    px4_dir : Path
    speed_factor : float
        ``PX4_SIM_SPEED_FACTOR``.
    params : dict, optional
        Boot-time parameter overrides (``PX4_PARAM_NAME=value``), for every instance.
    log : TextIO
        Where the one-line notices go (each instance's output is ``px4.log`` in its
        working directory).
    """

    def __init__(
        self,
        instances: list[Px4Instance],
        px4_dir: Path,
        speed_factor: float = 1.0,
        params: dict[str, str] | None = None,
        log: TextIO = sys.stderr,
    ) -> None:
        if not (speed_factor > 0 and speed_factor < float("inf")):
            raise Px4Error("the speed factor must be a positive number")
        self.instances = instances
        self.px4_dir = px4_dir
        self.speed_factor = speed_factor
        self.params = dict(params or {})
        self.log = log
        self.lock_dir = LOCK_DIR
        self.procs: list[subprocess.Popen[bytes]] = []
        self._log_read: dict[int, int] = {}  # instance index -> bytes of px4.log scanned

    def command(self, inst: Px4Instance) -> list[str]:
        """PX4's command line for one instance (daemon mode: no shell on stdin)."""
        return [str(self.px4_dir / "bin" / "px4"), "-d", "-i", str(inst.index), "-w",
                str(inst.workdir), str(self.px4_dir / "etc")]  # fmt: skip

    def environment(self, inst: Px4Instance) -> dict[str, str]:
        """What PX4's startup scripts read, for one instance."""
        env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
        env.update({
            "PX4_SIM_MODEL": AIRFRAME,
            "PX4_HOME_LAT": f"{inst.lat_deg:.7f}",
            "PX4_HOME_LON": f"{inst.lon_deg:.7f}",
            "PX4_HOME_ALT": f"{PX4_HOME_ALT_M:g}",
            "PX4_SIM_SPEED_FACTOR": f"{self.speed_factor:g}",
            "PX4_PARAM_SDLOG_MODE": "-1",
            "PATH": str(inst.workdir / ".bin") + os.pathsep + os.environ.get("PATH", ""),
        })  # fmt: skip
        for name, value in self.params.items():
            env[f"PX4_PARAM_{name}"] = value
        return env

    def start(self) -> None:
        """Start every instance in a fresh working directory; on any failure stop them all.

        Raises
        ------
        Px4Error
            An instance number is in use by a PX4 on this machine (its lock in
            :data:`LOCK_DIR` is held), a working directory cannot be made, ``px4``
            cannot be run.
        """
        for inst in self.instances:
            pid = lock_holder(inst.index, self.lock_dir)
            if pid is not None:
                raise Px4Error(
                    f"PX4 instance {inst.index} is in use on this machine (pid {pid} holds "
                    f"{self.lock_dir / f'px4_lock-{inst.index}'}; PX4 keeps it machine-wide, "
                    "whatever the network namespace): stop that PX4 first"
                )
        for inst in self.instances:
            try:
                if inst.workdir.exists():
                    shutil.rmtree(inst.workdir)
                make_module_links(self.px4_dir, inst.workdir / ".bin")
                out = open(inst.workdir / "px4.log", "wb")  # noqa: SIM115 - the child owns it
            except OSError as exc:
                self.stop()
                raise Px4Error(f"{inst.workdir}: {exc.strerror or exc}") from exc
            try:
                proc = subprocess.Popen(
                    self.command(inst), cwd=inst.workdir, env=self.environment(inst),
                    stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                    preexec_fn=_die_with_parent,  # noqa: PLW1509 - no threads start PX4
                )  # fmt: skip
            except OSError as exc:
                self.stop()
                raise Px4Error(f"{self.command(inst)[0]}: {exc.strerror}") from exc
            finally:
                out.close()
            self.procs.append(proc)

    def dead(self) -> list[tuple[Px4Instance, int]]:
        """Instances whose process has ended, with its exit status."""
        return ended(self.instances, self.procs)

    def stalled(self) -> list[Px4Instance]:
        """Instances whose ``px4.log`` says their simulated sensors stopped
        (:data:`STALL_TEXTS`); each log is read on from where the last call stopped
        (:meth:`start` wipes every working directory first: no log is an older run's)."""
        out = []
        for inst in self.instances:
            start = self._log_read.get(inst.index, 0)
            try:
                with open(inst.workdir / "px4.log", "rb") as f:
                    f.seek(start)
                    chunk = f.read()
            except OSError:
                continue
            # Scan whole lines only: a text half-written now is read whole next time.
            end = chunk.rfind(b"\n") + 1
            self._log_read[inst.index] = start + end
            text = chunk[:end].decode("utf-8", "replace")
            if any(t in text for t in STALL_TEXTS):
                out.append(inst)
        return out

    def pids(self) -> list[int]:
        """The pids of the instances started."""
        return [p.pid for p in self.procs]

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM every instance by pid, SIGKILL what is still there after ``timeout_s``."""
        stop_all(self.procs, timeout_s)

    def describe(self) -> list[str]:
        """One line per instance: sysid, home and its two links."""
        return [
            f"PX4 -i {i.index}: sysid {i.sysid}, home {i.lat_deg:.7f},{i.lon_deg:.7f} at "
            f"{PX4_HOME_ALT_M:g} m AMSL (altitudes {i.alt_shift_m:g} m below the scenario's), "
            f"ground station {i.gcs_url}, payload {i.payload_url}"
            for i in self.instances
        ]

    def __enter__(self) -> Px4Team:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def netns_argv(argv: Sequence[str]) -> list[str]:
    """``argv`` run in a new loopback-only network namespace (``unshare -rn``)."""
    script = "ip link set lo up && exec \"$@\""
    return ["unshare", "-rn", "sh", "-c", script, "sh", *argv]


def unshare_works() -> bool:
    """Whether this machine lets us make a loopback-only network namespace."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    try:
        r = subprocess.run(["unshare", "-rn", "true"], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def build_parser() -> argparse.ArgumentParser:
    """``python -m muav.px4sitl``'s options."""
    p = argparse.ArgumentParser(
        prog="python -m muav.px4sitl",
        description=(
            "Start PX4 SITL instance i (SIH fixed-wing) for the scenario's [[vehicle]] i "
            "(sysid i+1, home at its position, 0 m AMSL), print the ground-station and "
            "payload links, run until Ctrl-C, SIGTERM or SIGHUP, then stop every instance."
        ),
    )
    p.add_argument("--scenario", default="paper", help=f"{SCENARIO_HELP} (default: paper)")
    p.add_argument("--count", type=positive_int, default=None,
                   help="instances (default: one per [[vehicle]])")  # fmt: skip
    p.add_argument("--speed-factor", type=positive_float, default=1.0,
                   help="PX4_SIM_SPEED_FACTOR (default: 1)")  # fmt: skip
    p.add_argument("--workdir", default=None, metavar="DIR",
                   help="instance working directories go here as i0, i1, ... (wiped first; "
                   "default: a temporary directory, removed at the end)")  # fmt: skip
    p.add_argument("--px4-dir", default=None, metavar="DIR",
                   help=f"the PX4 package (default: ${PX4_DIR_ENV}, else {DEFAULT_PX4_DIR})")
    p.add_argument("--netns", action="store_true",
                   help="start the instances in a new loopback-only network namespace "
                   "(only useful with --then: nothing outside can reach them)")  # fmt: skip
    p.add_argument("--json", action="store_true",
                   help="print the instances as one JSON line instead of text")
    p.add_argument("--then", nargs=argparse.REMAINDER, default=None, metavar="CMD",
                   help="run CMD once the instances are started, stop them when it ends "
                   "and exit with its status")  # fmt: skip
    return p


def main(argv: Sequence[str] | None = None,
         sleep: Callable[[float], bool] | None = None) -> int:  # fmt: skip
    """Start the instances, print their links, wait for a stop signal (or ``--then``)."""
    args = build_parser().parse_args(argv)
    prog = "px4sitl"
    if args.netns and os.environ.get("MUAV_PX4_IN_NETNS") != "1":
        if not unshare_works():
            print(f"{prog}: error: unshare -rn is not permitted here", file=sys.stderr)
            return 2
        inner = [sys.executable, "-m", "muav.px4sitl",
                 *(argv if argv is not None else sys.argv[1:])]  # fmt: skip
        env = {**os.environ, "MUAV_PX4_IN_NETNS": "1"}
        return subprocess.call(netns_argv(inner), env=env)
    try:
        scenario = load_scenario(args.scenario)
        plan_instances(scenario, Path("."), args.count)
        px4_dir = find_px4_dir(args.px4_dir)
    except (ConfigError, Px4Error) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    tmp = None
    if args.workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="muav-px4-")
        workdir = Path(tmp.name)
    else:
        workdir = Path(args.workdir).resolve()
        try:
            workdir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f"{prog}: error: --workdir {workdir}: {exc.strerror}", file=sys.stderr)
            return 2
    instances = plan_instances(scenario, workdir, args.count)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    team = Px4Team(instances, px4_dir, args.speed_factor)
    code = 0
    child: subprocess.Popen[bytes] | None = None
    try:
        team.start()
        if args.json:
            print(json.dumps({"speed_factor": args.speed_factor, "pids": team.pids(),
                              "instances": [i.as_dict() for i in instances]}),
                  flush=True)  # fmt: skip
        else:
            for line in team.describe():
                print(line, flush=True)
        if args.then:
            child = subprocess.Popen(args.then)
        wait = sleep or stop.wait
        while not wait(0.2):
            stalled = team.stalled()
            if stalled:
                print(f"{prog}: {stall_message(stalled[0])}", file=sys.stderr)
                code = STALL_EXIT
                break
            dead = team.dead()
            if dead:
                inst, rc = dead[0]
                print(f"{prog}: PX4 -i {inst.index} exited with status {rc} (see "
                      f"{inst.workdir / 'px4.log'})", file=sys.stderr)  # fmt: skip
                code = 1
                break
            if child is not None and (child_rc := child.poll()) is not None:
                code = child_rc
                break
    except Px4Error as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        if child is not None and child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        started = bool(team.procs)
        team.stop()
        if tmp is not None:
            tmp.cleanup()
    if started:
        print("PX4 instances stopped", file=sys.stderr, flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
