"""Test helpers for the ground station: a minimal lockstep team, free ports, a listener.

:class:`MiniTeam` is a deliberately small emulated team (not ``sim_vehicles``):
each aircraft is its own MAVLink system with its own link, flies eq. 3 with the
command it received, and reports one radar measurement per epoch synthesised
by ``muav_core.world`` exactly as ``muav simulate`` does, then waits for
``MUAV_STEP``. It lets a test script outages (an aircraft falling silent for a
range of steps) independently of the real fleet.
"""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

from muav_core import simulate, vehicle, world
from muav_core.config import Scenario
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink import vehicle_wire as vw
from muav_core.mavlink.links import open_link
from muav_core.mavlink.transport import Link, wait_readable


def free_udp_port() -> int:
    """An ephemeral UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class MiniTeam:
    """A lockstep team of ``scenario.n_vehicles`` aircraft talking to ``gcs_url``.

    Attributes
    ----------
    outage : dict[int, tuple[int, int]]
        sysid -> (first step, last step) during which that aircraft neither sends
        nor listens (it keeps flying its last command).
    steps : int
        Epochs to run.
    step_timeout_s : float
        Wall time to wait for MUAV_STEP before advancing anyway.
    """

    scenario: Scenario
    gcs_url: str
    seed: int = 0
    steps: int = 20
    outage: dict[int, tuple[int, int]] = field(default_factory=dict)
    step_timeout_s: float = 2.0
    telemetry_per_step: int = 1
    commands: dict[int, list[float]] = field(default_factory=dict)
    acks: list[int] = field(default_factory=list)
    timeouts: int = 0

    def __post_init__(self) -> None:
        self.links: list[Link] = [
            open_link(self.gcs_url, source_system=i + 1, source_component=1)
            for i in range(self.scenario.n_vehicles)
        ]
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.error: BaseException | None = None

    def silent(self, sysid: int, k: int) -> bool:
        o = self.outage.get(sysid)
        return o is not None and o[0] <= k <= o[1]

    def run(self) -> None:
        sc = self.scenario
        truth = world.make_truth(sc, self.seed)
        states = simulate.initial_states(sc)
        cmd = [vehicle.command_on_wire(c) for c in simulate.initial_commands(sc).values()]
        wn, we = sc.wind.vn_mps, sc.wind.ve_mps
        for k in range(self.steps):
            if self._stop.is_set():
                return
            t_s = k * sc.dt_s
            live = [i for i in range(sc.n_vehicles) if not self.silent(i + 1, k)]
            # As the fleet does: every aircraft's telemetry first, then every radar message.
            for i in live:
                st = states[i]
                vn, ve = vehicle.ground_velocity(st, wn, we)
                lk = self.links[i]
                lk.send(tr.heartbeat_msg(tr.PlaneMode.GUIDED, True))
                for _ in range(self.telemetry_per_step):
                    lk.send(tm.global_position_msg(t_s, st.north_m, st.east_m, -100.0, vn, ve,
                                                   0.0, sc.base.origin))
                lk.send(tm.system_time_msg(t_s, 0))
            for i in live:
                st = states[i]
                vn, ve = vehicle.ground_velocity(st, wn, we)
                lk = self.links[i]
                m = world.synthesize(sc, self.seed, truth, t_s, i + 1, st.north_m, st.east_m,
                                     vn, ve)
                lk.send(tr.radar_to_msg(
                    m, sc.radar.carrier_hz, sc.base.origin,
                    flags=tr.RADAR_FLAG_SIMULATED | tr.RADAR_FLAG_LOCKSTEP
                    | tr.RADAR_FLAG_RX_POSITION_VALID | tr.RADAR_FLAG_RX_VELOCITY_VALID))
            waiting = set(live)
            deadline = time.monotonic() + self.step_timeout_s
            while waiting and time.monotonic() < deadline and not self._stop.is_set():
                wait_readable([self.links[i] for i in waiting], 0.05)
                for i in list(waiting):
                    for msg in self.links[i].recv():
                        if msg.get_type() == "COMMAND_LONG" and msg.target_system == i + 1:
                            req = vw.decode_heading_change(msg.param1, msg.param2, msg.param3)
                            self.links[i].send(tr.command_ack_msg(int(msg.command), req.result,
                                                                  255, 190))
                            self.acks.append(req.result)
                            if req.result == tr.RESULT_ACCEPTED:
                                cmd[i] = req.heading_rad
                                self.commands.setdefault(i + 1, []).append(msg.param2)
                        elif (msg.get_type() == "MUAV_STEP" and msg.target_system == i + 1
                              and msg.time_usec >= tr.t_to_usec(t_s)):
                            waiting.discard(i)
            if waiting:
                self.timeouts += 1
            for i, v in enumerate(sc.vehicles):
                states[i] = vehicle.advance(states[i], cmd[i], v.alpha_psi, sc.dt_s, wn, we)
            # Drain what silent aircraft were sent: a dead radio hears nothing.
            for i in range(sc.n_vehicles):
                if i not in live:
                    self.links[i].recv()

    def _target(self) -> None:
        try:
            self.run()
        except BaseException as exc:  # noqa: BLE001 - surfaced by join()
            self.error = exc

    def start(self) -> MiniTeam:
        self._thread = threading.Thread(target=self._target, daemon=True)
        self._thread.start()
        return self

    def join(self, timeout_s: float = 30.0) -> None:
        if self._thread is not None:
            self._thread.join(timeout_s)
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        for lk in self.links:
            lk.close()


class Wire:
    """Round-trips messages through real MAVLink bytes, as sent by ``sysid``.

    ``Wire().from_(2, msg)`` is what the ground station would decode from
    aircraft 2 sending ``msg``.
    """

    def __init__(self) -> None:
        from muav_core.mavlink.framing import FrameParser, LinkStats

        self.stats = LinkStats()
        self._parser = FrameParser(self.stats)
        self._packers: dict[tuple[int, int], object] = {}

    def from_(self, sysid: int, msg: object, compid: int = 1) -> object:
        p = self._packers.get((sysid, compid))
        if p is None:
            p = self._packers[(sysid, compid)] = tr.mav.MAVLink(None, srcSystem=sysid,
                                                                srcComponent=compid)  # fmt: skip
        (out,) = self._parser.feed(bytes(msg.pack(p)), datagram=True)  # type: ignore[attr-defined]
        return out


def radar_msg(
    scenario: Scenario, sysid: int, k: int, north_m: float, east_m: float, vn_mps: float,
    ve_mps: float, seed: int = 0, lockstep: bool = True, truth: world.Truth | None = None,
) -> object:
    """The MUAV_RADAR_MEASUREMENT aircraft ``sysid`` sends at epoch ``k``."""
    truth = truth or world.make_truth(scenario, seed)
    m = world.synthesize(scenario, seed, truth, k * scenario.dt_s, sysid, north_m, east_m,
                         vn_mps, ve_mps)
    flags = tr.RADAR_FLAG_SIMULATED | tr.RADAR_FLAG_RX_POSITION_VALID
    flags |= tr.RADAR_FLAG_RX_VELOCITY_VALID | (tr.RADAR_FLAG_LOCKSTEP if lockstep else 0)
    return tr.radar_to_msg(m, scenario.radar.carrier_hz, scenario.base.origin, flags=flags)


@contextlib.contextmanager
def fleet_process(
    gcs_port: int, clock: str = "lockstep", duration_s: float = 60.0, speedup: float = 10.0,
    seed: int = 0, scenario: str = "paper", start_timeout_s: float = 20.0,
    extra: list[str] | None = None,
) -> Iterator[subprocess.Popen[str]]:
    """``muav vehicles`` sending to 127.0.0.1:gcs_port (plus ``extra`` flags); always killed."""
    from muav.demo import fleet_command

    cmd = fleet_command(scenario, gcs_port, clock, seed, speedup)
    cmd += ["--duration", str(duration_s), "--quiet", "--start-timeout", str(start_timeout_s)]
    cmd += extra or []
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for f in (proc.stdout, proc.stderr):
            if f is not None:
                f.close()


def run_muav(args: list[str], timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """``muav ARGS`` as a subprocess (killed on timeout)."""
    return subprocess.run(
        [sys.executable, "-m", "muav.cli", *args],
        capture_output=True, text=True, timeout=timeout_s,
    )


def muav_cmd(*args: str) -> list[str]:
    """The ``muav ARGS`` command line for a subprocess."""
    return [sys.executable, "-m", "muav.cli", *args]


def stop_process(proc: subprocess.Popen[str]) -> str:
    """Terminate ``proc`` (kill if it lingers) and return its stdout."""
    if proc.poll() is None:
        proc.terminate()
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ""


def fly_emulated_arduplanes(
    scenario: str, out: str, speedup: float, fleet_duration_s: float, timeout_s: float
) -> tuple[subprocess.Popen[str], str, str, str]:
    """``muav gcs`` + ``muav radar`` + ``muav vehicles --payload`` on 127.0.0.1, as with SITL.

    The fleet (the scenario's ``fleet.profile``, realtime at ``speedup``) gives every
    aircraft a second port for the payload, which sends its radar into the ground
    station's socket. Returns the ground station's process and the three outputs; all
    three are stopped on return.
    """
    gcs_port, payload_port = free_udp_port(), free_udp_port()
    wall = str(timeout_s)
    gcs = subprocess.Popen(
        muav_cmd("gcs", "--listen", f"udpin:127.0.0.1:{gcs_port}", "--scenario", scenario,
                 "--out", out, "--quiet", "--no-figures", "--max-wall", wall),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    radar = subprocess.Popen(
        muav_cmd("radar", "--vehicle", f"udpin:127.0.0.1:{payload_port}", "--out-link",
                 f"udpout:127.0.0.1:{gcs_port}", "--scenario", scenario, "--max-wall", wall,
                 "--quiet"),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    fleet = subprocess.Popen(
        muav_cmd("vehicles", "--scenario", scenario, "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                 "--payload", f"udpout:127.0.0.1:{payload_port}", "--clock", "realtime",
                 "--speedup", f"{speedup:g}", "--duration", f"{fleet_duration_s:g}", "--quiet"),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        gcs_out, _ = gcs.communicate(timeout=timeout_s + 30)
    finally:
        stop_process(gcs)
        radar_out = stop_process(radar)
        fleet_out = stop_process(fleet)
    return gcs, gcs_out or "", radar_out, fleet_out
