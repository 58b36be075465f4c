"""The emulated world: N aircraft, the truth target, the clock and the sockets.

Each aircraft is its own MAVLink system (sysid 1..N, component 1) with its own
link, like N ArduPlane SITL instances: for ``--gcs udpout:HOST:P`` each aircraft
opens its own UDP socket sending to HOST:P (a ground station on ``udpin:P`` sees
N peers and routes replies by sysid); ``udpin:HOST:P`` makes aircraft ``i``
listen on port ``P + i - 1``; ``tcp:HOST:P`` makes each connect as a client;
``mem:NAME`` puts them all on one in-memory bus (tests).

Step sequence (fixed design, shared with ``muav simulate``)
-----------------------------------------------------------
Vehicle time starts at 0. At epoch ``t_k = k dt``:

1. every aircraft advances its chain to ``S_k`` (one ``vehicle.advance`` of
   length ``dt`` from ``S_{k-1}`` under the command held for step ``k-1``);
2. periodic telemetry due at ``t_k`` is sent (HEARTBEAT, SYS_STATUS, ...);
3. every aircraft sends ``MUAV_RADAR_MEASUREMENT`` for ``t_k`` built from ``S_k``
   (its own position and ground velocity at ``t_k``, doubles);
4. lockstep only: the world waits for the handshake below;
5. telemetry between ``t_k`` and ``t_{k+1}`` is computed from ``S_k`` and the
   held command and sent; it never alters the chain. In lockstep it is computed
   in one burst and sent as few datagrams per aircraft as fit (each frame still
   carries its own time), unless faults are injected: then one datagram per
   aircraft per instant, as in real time.

Lockstep handshake
------------------
After step 3 the world reads its links (at vehicle time ``t_k``) until every
live aircraft has received ``MUAV_STEP`` (id 61001) with ``time_usec >=
round(t_k * 1e6)``, or until ``lockstep_timeout_s`` of wall time has passed
(default 5 s; then it advances holding each late aircraft's last command and
counts a timeout per late aircraft). An aircraft still waiting sends its
epoch's radar again every fifth of that (at most every second): a lost first
datagram (a router such as MAVProxy that started the world with its own
HEARTBEAT before it forwarded anything to the ground station) then costs
seconds, not the step.
A ground station therefore, for each step: receives the radar messages with
``time_usec = T``, sends each aircraft its ``MAV_CMD_GUIDED_CHANGE_HEADING``
(COMMAND_LONG or COMMAND_INT), then
``MUAV_STEP(target_system = sysid, time_usec = T)`` on the same link. The
command received before the aircraft's ``MUAV_STEP`` flies over ``[T, T + dt]``;
a command received after it flies from the next step. Nothing else is read
between epochs, so the run is a function of the seed and the ground station's
answers: repeated runs are identical bit for bit. A ``MUAV_STEP`` is taken only
from the ground station's system id and for at most the current epoch
(:mod:`sim_vehicles.aircraft`, Hostile input): one forged step far in the
future releases nothing beyond the epoch the world is at, and is counted in
the aircraft's ``rejected`` in the report.

Vehicle time drives everything, including the GCS failsafe: ``MUAV_STEP``
counts as a ground-station heartbeat in lockstep, so a ground station that
answers every step never trips it however fast the steps go. Before ``t = 0``
the world sends HEARTBEATs once a wall second and starts when every aircraft
has heard a ground-station HEARTBEAT (or ``MUAV_STEP``), so the ground station
can learn the peers first; ``start_timeout_s`` bounds that wait.

Ground station gone
-------------------
Once the ground station has been heard, the run ends (with a failure) when no
aircraft has received anything from its system id for ``gcs_lost_timeout_s``
wall seconds, in either clock: a station that finished or died leaves nobody to
fly for, and a lockstep world would otherwise creep on one lockstep timeout per
step to the end of its duration. The aircraft's own GCS failsafe, in vehicle
time, acts long before (``fleet.gcs_timeout_s``); this bound is the process's.

Realtime
--------
No handshake: vehicle time is (wall time - start) x speedup, events are sent
when due and commands apply from the moment they are read. Like ArduPlane
SITL, which does not start until a client connects to its SERIAL0, the world
first waits as lockstep does (HEARTBEATs once a wall second, so a ground
station on ``udpin`` learns the aircraft) and starts its clock (t = 0) when
every aircraft has heard a ground-station HEARTBEAT: whichever process starts
first, the ground station sees every epoch. ``wait_for_gcs = False`` starts the
clock at once. On a shared clock (``start_unix_s``) the wait does not move t = 0:
the process joins at the epoch current when it hears its ground station.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from muav_core.config import Scenario
from muav_core.mavlink import translate as tr
from muav_core.mavlink.faults import FaultSpec
from muav_core.mavlink.framing import TlogWriter
from muav_core.mavlink.links import open_link
from muav_core.mavlink.linkwatch import LinkWatch
from muav_core.mavlink.signing_state import SigningState
from muav_core.mavlink.transport import Link, wait_readable
from muav_core.mavlink.vehicle_wire import vehicle_event_from_msg
from muav_core.types import VehicleState
from sim_vehicles.aircraft import MSG_HEARTBEAT, Aircraft
from sim_vehicles.faultlink import FaultInjector
from sim_vehicles.profiles import make_aircraft
from sim_vehicles.px4profile import bringup_allowance_s
from sim_vehicles.radar import RadarSynth
from sim_vehicles.timesource import SteppedTimeSource, TimeSource, WallTimeSource

log = logging.getLogger("muav.vehicles")

Message = Any
_EPS_S = 1e-9
_BAD_INPUT_LOG_INTERVAL_S = 5.0
START_TIMEOUT_S = 30.0
"""Default wall seconds to wait for the ground station before the clock starts."""
GCS_LOST_TIMEOUT_S = 8.0
"""Default wall seconds of silence from a ground station already heard that end the run."""


@dataclass(frozen=True)
class FleetOptions:
    """How the world runs.

    Attributes
    ----------
    clock : str
        ``"realtime"`` or ``"lockstep"``.
    speedup : float
        Realtime: vehicle seconds per wall second.
    seed : int, optional
        Truth and noise seed (default: the scenario's).
    duration_s : float, optional
        Stop after this much vehicle time (default: the scenario's duration).
    lockstep_timeout_s : float
        Wall seconds to wait for ``MUAV_STEP`` before advancing anyway.
    start_timeout_s : float, optional
        Wall seconds to wait for the first ground-station heartbeat before the
        clock starts (realtime: unless ``wait_for_gcs`` is False); None or inf:
        forever, as SITL waits for its first client.
    gcs_lost_timeout_s : float, optional
        Wall seconds without anything from the ground station's system id, once
        it has been heard, after which the run ends with a failure (module
        docstring, Ground station gone); None or inf: never.
    tlog_path : str, optional
        Write every packet the aircraft send and receive to this tlog, stamped
        with vehicle time (+ the UNIX time of t = 0 in realtime).
    record_states : bool
        Keep every aircraft's ``S_k`` and command segments in :attr:`Fleet.history`.
    signing_key : bytes, optional
        MAVLink 2 signing: every aircraft signs what it sends and accepts only
        correctly signed, fresh frames (RADIO_STATUS unsigned; HEARTBEAT too with
        ``allow_unsigned_heartbeat``). See :mod:`muav_core.mavlink.signing`.
    signing_key_path : str, optional
        The key's file: each aircraft's timestamps then survive a restart in
        ``KEYFILE.aircraft<N>.state`` (:mod:`muav_core.mavlink.signing_state`).
    faults_up, faults_down : FaultSpec, optional
        Injected link faults, ground station -> aircraft and back
        (:mod:`sim_vehicles.faultlink`), seeded from the run seed.
    only : tuple of int, optional
        Emulate only these system ids of the scenario (one aircraft per process).
    start_unix_s : float, optional
        Realtime: the UNIX time of vehicle t = 0, so separately started (or
        restarted) processes share one vehicle clock; a process started later
        begins at the current epoch, its aircraft at their initial state.
    wait_for_gcs : bool
        Realtime: start the clock only once every aircraft has heard a
        ground-station HEARTBEAT (default, as SITL); False starts it at once.
    """

    clock: str = "realtime"
    speedup: float = 1.0
    seed: int | None = None
    duration_s: float | None = None
    lockstep_timeout_s: float = 5.0
    start_timeout_s: float | None = START_TIMEOUT_S
    gcs_lost_timeout_s: float | None = GCS_LOST_TIMEOUT_S
    tlog_path: str | None = None
    record_states: bool = False
    signing_key: bytes | None = None
    signing_key_path: str | None = None
    allow_unsigned_heartbeat: bool = False
    faults_up: FaultSpec | None = None
    faults_down: FaultSpec | None = None
    only: tuple[int, ...] | None = None
    start_unix_s: float | None = None
    wait_for_gcs: bool = True


@dataclass
class FleetReport:
    """What a run did (also printed by ``muav vehicles``)."""

    clock: str
    steps: int = 0
    t_end_s: float = 0.0
    wall_s: float = 0.0
    lockstep_timeouts: int = 0
    lockstep_resends: int = 0
    sent: int = 0
    started: bool = False
    aircraft: dict[int, dict[str, Any]] = field(default_factory=dict)
    failure: str | None = None
    """Why the run failed (some aircraft never heard the ground station), or None."""
    link_health: dict[str, Any] = field(default_factory=dict)
    """Input from the ground station rejected by kind, and the warnings (:mod:`linkwatch`)."""


@dataclass(frozen=True)
class EpochRecord:
    """One aircraft at one epoch: ``S_k`` and the segments it then flew over the step."""

    k: int
    sysid: int
    state: VehicleState
    segments: tuple[tuple[float, float], ...]


def _signing_state(key_path: str | None, sysid: int) -> SigningState | None:
    """Aircraft ``sysid``'s persisted signing state beside the key file, if one is named."""
    return None if key_path is None else SigningState.open(key_path, f"aircraft{sysid}")


def aircraft_url(gcs_url: str, sysid: int) -> str:
    """The link URL aircraft ``sysid`` opens for the ground-station URL."""
    scheme, _, rest = gcs_url.partition(":")
    if scheme in ("udpin", "udp"):
        host, _, port = rest.rpartition(":")
        return f"udpin:{host}:{int(port) + sysid - 1}"
    return gcs_url


class Fleet:
    """N emulated aircraft and the truth target, each aircraft on its own link.

    Parameters
    ----------
    scenario : Scenario
        The aircraft, target, radar and fleet settings.
    gcs_url : str
        Where the ground station is (see the module docstring).
    options : FleetOptions
        Clock and run options.
    stop : threading.Event, optional
        Set it to end the run early (the run returns its report).
    link_factory : callable, optional
        ``(url, sysid) -> Link``; defaults to :func:`open_link` with component 1.
    """

    def __init__(
        self,
        scenario: Scenario,
        gcs_url: str,
        options: FleetOptions | None = None,
        stop: threading.Event | None = None,
        link_factory: Callable[[str, int], Link] | None = None,
    ) -> None:
        self.scenario = scenario
        self.gcs_url = gcs_url
        self.options = options or FleetOptions()
        if self.options.clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be realtime or lockstep, not {self.options.clock!r}")
        self.lockstep = self.options.clock == "lockstep"
        self.stop = stop or threading.Event()
        self.seed = scenario.seed if self.options.seed is None else self.options.seed
        self.duration_s = (self.options.duration_s or scenario.duration_s) + bringup_allowance_s(
            scenario)
        self.steps = int(round(self.duration_s / scenario.dt_s))
        self.radar = RadarSynth(scenario, self.seed, self.duration_s)
        self.time_source: TimeSource = (
            SteppedTimeSource()
            if self.lockstep
            else WallTimeSource(self.options.speedup, start_unix_s=self.options.start_unix_s)
        )
        factory = link_factory or (lambda url, sysid: open_link(url, sysid, tr.COMP_ID_AUTOPILOT))
        self.aircraft: list[Aircraft] = []
        self.links: list[Link] = []
        self._t_s = 0.0
        self._outbox: dict[int, list[Message]] | None = None
        self._fault_offset_s = 0.0
        self._k_start = 0  # first epoch of this process (> 0: joined a shared clock late)
        # aircraft index -> (time_usec, message) of its latest epoch radar
        self._epoch_radar: dict[int, tuple[int, list[Message]]] = {}  # the epoch's scan
        self.history: list[EpochRecord] = []
        self.report = FleetReport(clock=self.options.clock)
        self._tlog: TlogWriter | None = None
        try:
            if self.options.tlog_path:
                self._tlog = TlogWriter(self.options.tlog_path)
            for i, init in enumerate(scenario.vehicles):
                sysid = i + 1
                if self.options.only is not None and sysid not in self.options.only:
                    continue
                ac = make_aircraft(sysid, init, scenario, self.lockstep,
                                   self.time_source.unix_epoch_usec)  # fmt: skip
                link = factory(aircraft_url(gcs_url, sysid), sysid)
                if self.options.signing_key is not None and getattr(ac, "signs", True):
                    link.setup_signing(
                        self.options.signing_key,
                        allow_unsigned_heartbeat=self.options.allow_unsigned_heartbeat,
                        state=_signing_state(self.options.signing_key_path, sysid),
                    )
                ac.link_stats = link.stats
                if self._tlog is not None:
                    link.log_to(self._tlog, self._tlog_usec)
                self.aircraft.append(ac)
                self.links.append(link)
        except Exception:
            self.close()
            raise
        if not self.aircraft:
            self.close()
            raise ValueError(f"no aircraft with sysid in {self.options.only}")
        self.faults: FaultInjector | None = None
        up, down = self.options.faults_up, self.options.faults_down
        if (up is not None and up.active) or (down is not None and down.active):
            self.faults = FaultInjector(
                self.links, [ac.sysid for ac in self.aircraft], up or FaultSpec(),
                down or FaultSpec(), self.seed,
                time.monotonic if self.lockstep else self._fault_now_s,
            )  # fmt: skip
        self._by_fd = {lk.fileno(): i for i, lk in enumerate(self.links)}
        self.watch = LinkWatch("the ground station", signing=self.options.signing_key is not None,
                               where=gcs_url)  # fmt: skip
        self._last_err: list[tuple[int, ...]] = [ac.error_counts() for ac in self.aircraft]
        self._next_err_log_s = _BAD_INPUT_LOG_INTERVAL_S
        self._gcs_heard_s: float | None = None  # host time the station was last heard
        self._gcs_heard_t_s = 0.0  # ... and the vehicle time then
        self._gcs_lost: str | None = None  # why the run ended early: the station went silent
        self._start_timed_out = False

    # ------------------------------------------------------------------ plumbing

    def _fault_now_s(self) -> float:
        """Realtime fault-delay clock: vehicle time, continuous across the clock's start."""
        return self.time_source.now_s() + self._fault_offset_s

    def _tlog_usec(self) -> int:
        """Tlog stamp: vehicle time (+ the UNIX time of t = 0 in realtime)."""
        return self.time_source.unix_epoch_usec + tr.t_to_usec(self._t_s)

    def close(self) -> None:
        """Close every link and the tlog (idempotent)."""
        for link in self.links:
            link.close()
        if self._tlog is not None:
            self._tlog.close()

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _send(self, i: int, msgs: list[Message]) -> None:
        if not msgs or not self.aircraft[i].alive:
            return
        if self._outbox is not None:
            self._outbox.setdefault(i, []).extend(msgs)
            return
        self.links[i].send_batch(msgs)
        self.report.sent += len(msgs)

    def _collect(self) -> None:
        """From now until :meth:`_flush_out`, gather each aircraft's messages."""
        self._outbox = {}

    def _flush_out(self) -> None:
        """Send what each aircraft gathered as one datagram (one wake-up for the receiver)."""
        box, self._outbox = self._outbox, None
        for i, msgs in (box or {}).items():
            self._send(i, msgs)

    def _watch_links(self, final: bool = False) -> None:
        """Say rejected input, or a silent ground station, as it happens (host clock)."""
        now = time.monotonic()
        if final or self.watch.due(now):
            stats = {f"aircraft {ac.sysid}": lk.stats
                     for ac, lk in zip(self.aircraft, self.links, strict=True)}  # fmt: skip
            for line in self.watch.sample(now, stats):
                log.warning(line)

    def _failure(self) -> str | None:
        """Why the run did not do what was asked: a station never heard, or gone silent."""
        if self._gcs_lost is not None:
            return self._gcs_lost
        deaf = [ac.sysid for ac in self.aircraft if not ac.gcs_seen]
        if not deaf:
            return None
        why = self.watch.failure()
        if why is None:
            ids = ", ".join(str(s) for s in deaf)
            why = f"aircraft {ids} never heard a ground-station HEARTBEAT on {self.gcs_url}"
        if self._start_timed_out:
            why += f"; gave up after --start-timeout {self.options.start_timeout_s:g} s"
        return why

    def _station_gone(self) -> bool:
        """Has the ground station, once heard, been silent for ``gcs_lost_timeout_s``?"""
        limit = self.options.gcs_lost_timeout_s
        if self._gcs_lost is not None:
            return True
        if limit is None or self._gcs_heard_s is None:
            return False
        if time.monotonic() - self._gcs_heard_s < limit:
            return False
        self._gcs_lost = (f"nothing received from the ground station in {limit:g} s on "
                          f"{self.gcs_url} since vehicle t = {self._gcs_heard_t_s:.1f} s (it "
                          "stopped, or the link is down)")  # fmt: skip
        log.warning("%s; the run ends", self._gcs_lost)
        return True

    def _flush_logs(self) -> None:
        self._watch_links()
        for ac in self.aircraft:
            for line in ac.log:
                log.info("sysid %d: %s", ac.sysid, line)
            ac.log.clear()
        if self._t_s >= self._next_err_log_s:
            self._next_err_log_s = self._t_s + _BAD_INPUT_LOG_INTERVAL_S
            for i, ac in enumerate(self.aircraft):
                now = ac.error_counts()
                if now != self._last_err[i]:
                    self._last_err[i] = now
                    log.warning("sysid %d: bad input so far: %s", ac.sysid, ac.error_text())
        if self._tlog is not None:
            self._tlog.poll()

    def _service(self, links: list[Link], t_cap_s: float | None = None) -> None:
        """Read and handle everything the given links have, at the current vehicle time."""
        for link in links:
            i = self._by_fd.get(link.fileno())
            if i is None:
                continue
            ac = self.aircraft[i]
            station = ac.gcs_sysid
            heard = False
            self._collect()  # the replies to everything read now: one datagram
            try:
                for msg in link.recv():
                    if not ac.alive:
                        continue
                    t = self.time_source.now_s()
                    if t_cap_s is not None:
                        t = min(t, t_cap_s)
                    self._t_s = t  # stamps the tlog
                    ev = vehicle_event_from_msg(msg)
                    heard = heard or ev.sysid == station
                    self._send(i, ac.handle(ev, t))
            finally:
                self._flush_out()
            if heard:
                self._gcs_heard_s = time.monotonic()
                self._gcs_heard_t_s = self._t_s

    def _events_at(self, t_s: float) -> None:
        """Failsafe checks, guidance ticks and periodic messages due at ``t_s``."""
        self._t_s = t_s
        for i, ac in enumerate(self.aircraft):  # each aircraft's output: one datagram
            if ac.alive:
                self._aircraft_events_at(i, ac, t_s)

    def _aircraft_events_at(self, i: int, ac: Aircraft, t_s: float) -> None:
        out = ac.check_failsafe(t_s)
        if ac.next_control_s() <= t_s + _EPS_S:
            ac.control(t_s)
        if ac.next_stream_s() <= t_s + _EPS_S:
            out += ac.due_streams(t_s)
        self._send(i, out)

    def _next_event_s(self) -> float:
        return min(
            (min(ac.next_stream_s(), ac.next_control_s()) for ac in self.aircraft if ac.alive),
            default=math.inf,
        )

    def _events_before(self, t_end_s: float) -> None:
        """Every aircraft event strictly before ``t_end_s`` (minus tolerance), in time order."""
        while True:
            t = self._next_event_s()
            if t >= t_end_s - _EPS_S:
                return
            self._events_at(t)

    def _epoch(self, k: int) -> None:
        """Steps 1-3 of the module docstring at ``t_k``."""
        t_k = k * self.scenario.dt_s
        if self.lockstep:
            assert isinstance(self.time_source, SteppedTimeSource)
            self.time_source.set(t_k)
        for ac in self.aircraft:
            if k > self._k_start:
                ac.begin_epoch(k)
        self._t_s = t_k
        # Each aircraft's epoch telemetry and radar go out as one datagram, as soon as
        # that aircraft's are ready: the ground station reads aircraft 1's while
        # aircraft 2's are computed, instead of all N at the end (aircraft are
        # independent here, so the content is the same either way).
        for i, ac in enumerate(self.aircraft):
            if not ac.alive:
                continue
            self._collect()
            # Events within tolerance of t_k belong to the epoch (after the chain
            # advanced); the failsafe is checked at every epoch.
            self._aircraft_events_at(i, ac, t_k)
            while ac.alive and min(ac.next_stream_s(), ac.next_control_s()) <= t_k + _EPS_S:
                self._aircraft_events_at(i, ac, t_k)
            if ac.alive and ac.carries_radar:  # arduplane profile: no radar (SITL)
                rx_meas, dets = self.radar.scan(t_k, ac.sysid, ac.state)
                radar = self.radar.messages(rx_meas, dets, ac.alt_m, self.lockstep)
                self._epoch_radar[i] = (tr.t_to_usec(rx_meas.t_s), radar)
                self._send(i, radar)
            self._flush_out()
        self.report.steps = k + 1
        self.report.t_end_s = t_k

    def _record(self) -> None:
        if self.options.record_states:
            for ac in self.aircraft:
                self.history.append(EpochRecord(ac.epoch_k, ac.sysid, ac.state, ac.segments))

    # ------------------------------------------------------------------ run

    def run(self) -> FleetReport:
        """Run until the duration is reached or :attr:`stop` is set; returns the report."""
        wall0 = time.monotonic()
        try:
            if self.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            self.report.wall_s = time.monotonic() - wall0
            for ac, link in zip(self.aircraft, self.links, strict=True):
                self.report.aircraft[ac.sysid] = {
                    "mode": getattr(ac, "mode_name", ac.mode.name),
                    "failsafe": ac.failsafe,
                    **ac.counters,
                    "rejected": dict(sorted(ac.rejected.items())),
                    **{f"link_{k}": v for k, v in link.stats.as_dict().items()},
                }
                if self.faults is not None:
                    i = self.links.index(link)
                    self.report.aircraft[ac.sysid].update(
                        {f"fault_{k}": v for k, v in self.faults.report(i).items()}
                    )
            self._flush_logs()
            self._watch_links(final=True)
            self.report.failure = self._failure()
            self.report.link_health = self.watch.summary()
        return self.report

    def _wait_for_gcs(self, t_cap_s: float | None = 0.0) -> bool:
        """Before t = 0: HEARTBEAT once a wall second until every aircraft heard its station.

        What arrives meanwhile is handled at vehicle time ``min(now, t_cap_s)``
        (0: the clock has not started). Returns False on stop or start timeout.
        """
        limit_s = self.options.start_timeout_s
        deadline = math.inf if limit_s is None else time.monotonic() + limit_s
        next_hb = 0.0
        announced = False
        while not self.stop.is_set():
            if all(ac.gcs_seen for ac in self.aircraft if ac.alive):
                if announced:
                    log.info("ground station heard: the clock starts")
                return True
            now = time.monotonic()
            if now >= deadline:
                self._start_timed_out = True
                log.warning("%s: no ground-station heartbeat within the start timeout (%g s)",
                            self.options.clock, limit_s)  # fmt: skip
                return False
            if now >= next_hb:
                next_hb = now + 1.0
                for i, ac in enumerate(self.aircraft):
                    self._send(i, [ac.message(MSG_HEARTBEAT, 0.0)])
                self._flush_logs()
            if not announced:
                announced = True
                # SITL prints "Waiting for connection" likewise: say why nothing moves.
                log.info("waiting for the ground station on %s (its first HEARTBEAT) before "
                         "starting the clock, for up to %g s", self.gcs_url,
                         math.inf if limit_s is None else limit_s)  # fmt: skip
            self._service(self._wait(min(0.2, max(0.0, next_hb - now))), t_cap_s=t_cap_s)
        return False

    def _wait(self, timeout_s: float) -> list[Link]:
        """Wait up to ``timeout_s`` wall seconds for input; the links with something to read.

        With injected faults the wait also ends when a held datagram is due, and
        links that were just delivered a held datagram count as readable.
        """
        if self.faults is None:
            return wait_readable(self.links, timeout_s)
        due = self.faults.next_due_s() - self.faults.now_s()
        if not self.lockstep:
            due /= self.options.speedup
        ready = wait_readable(self.links, max(0.0, min(timeout_s, due)))
        got = self.faults.release()
        if got:
            ready = list(dict.fromkeys([*ready, *(self.links[i] for i in sorted(got))]))
        return ready

    def _run_lockstep(self) -> None:
        if not self._wait_for_gcs():
            return
        self.report.started = True
        self._gcs_heard_s = time.monotonic()  # every aircraft has just heard it
        dt = self.scenario.dt_s
        for k in range(self.steps):
            if self.stop.is_set() or self._station_gone():
                return
            self._epoch(k)
            self._record()
            self._await_release(tr.t_to_usec(k * dt))
            # Step 5's telemetry is computed in one burst: held and sent as few
            # datagrams per aircraft (see the module docstring), not one per instant.
            # With injected faults each instant stays its own datagram, the unit a
            # radio loses.
            cork = self.faults is None
            if cork:
                for link in self.links:
                    link.cork()
            self._events_before((k + 1) * dt)
            if cork:
                for link in self.links:
                    link.uncork()
            self._flush_logs()

    def _await_release(self, time_usec: int) -> None:
        timeout_s = self.options.lockstep_timeout_s
        t0 = time.monotonic()
        every_s = min(1.0, timeout_s / 5)
        deadline, resend_at = t0 + timeout_s, t0 + every_s
        while not self.stop.is_set():
            waiting = [ac for ac in self.aircraft if ac.alive and not ac.released_for(time_usec)]
            if not waiting or self._station_gone():
                return
            if time.monotonic() >= resend_at:
                resend_at += every_s  # (module docstring)
                for i, ac in enumerate(self.aircraft):
                    radar_usec, radar = self._epoch_radar.get(i, (-1, None))
                    if ac in waiting and radar is not None and radar_usec == time_usec:
                        self._send(i, radar)
                        self.report.lockstep_resends += 1
                self._flush_out()
            now = time.monotonic()
            if deadline - now <= 0:
                self.report.lockstep_timeouts += len(waiting)
                log.warning(
                    "lockstep: no MUAV_STEP for t=%.3fs from sysid %s; holding last command",
                    time_usec / 1e6,
                    ",".join(str(ac.sysid) for ac in waiting),
                )
                return
            self._service(self._wait(max(0.0, min(deadline, resend_at, now + 0.5) - now)))

    def _start_realtime_clock(self) -> bool:
        """Wait for the ground station unless told not to, then start the clock at t = 0."""
        shared = self.options.start_unix_s is not None
        if self.options.wait_for_gcs:
            # On a shared clock time runs already: what arrives is handled at its time.
            if not self._wait_for_gcs(t_cap_s=None if shared else 0.0):
                return False
            if not shared:
                held_s = self.time_source.now_s()
                self.time_source = WallTimeSource(self.options.speedup)  # t = 0 is now
                self._fault_offset_s = held_s  # datagrams held by faults keep their due time
                for ac in self.aircraft:
                    ac.unix_epoch_usec = self.time_source.unix_epoch_usec
        self.report.started = True
        return True

    def _run_realtime(self) -> None:
        if not self._start_realtime_clock():
            return
        dt = self.scenario.dt_s
        # On a shared clock (start_unix_s) a process started late joins at the current
        # epoch, its aircraft at their initial state (as a rebooted SITL at home).
        k = max(0, math.floor(self.time_source.now_s() / dt + _EPS_S))
        if k > 0:
            self._k_start = k
            for ac in self.aircraft:
                ac.epoch_k = k
                ac.epoch_t_s = k * dt
        self._epoch(k)
        self._record()
        t_stop = self.steps * dt
        while not self.stop.is_set():
            now = self.time_source.now_s()
            t_next_epoch = (k + 1) * dt
            t_ev = self._next_event_s()
            if t_next_epoch <= t_stop + _EPS_S and t_next_epoch <= now and (
                t_ev >= t_next_epoch - _EPS_S
            ):
                k += 1
                self._epoch(k)
                self._record()
                continue
            if t_ev <= now and t_ev < t_next_epoch - _EPS_S:
                self._events_at(t_ev)
                continue
            if now >= t_stop or self._station_gone():
                return
            self._flush_logs()
            t_wake = min(t_ev, t_next_epoch, t_stop)
            wait_s = max(0.0, (t_wake - now) / self.options.speedup)
            ready = self._wait(min(wait_s, 0.25))
            if ready:
                self._service(ready, t_cap_s=t_next_epoch)
