"""The socket adapter around :class:`~ground_station.loop.GroundStation`.

The only part of the ground station that reads the host's clock
(``time.monotonic`` for timeouts and heartbeat pacing, ``time.time`` once for
the tlog's epoch). It drains every link without blocking, feeds each message to
the protocol core, sends what the core returns, writes every packet in and out
to the tlog, and forwards the aircraft's traffic plus the target estimate to an
optional mirror.

The tlog is stamped ``epoch + vehicle time``: the vehicle clock, not the host's,
so a lockstep run that took 3 s of wall time logs its 900 s of flight, and
``muav replay --to`` re-sends it with the aircraft's own timing.

Radar first, in real time: once an epoch's first measurement has been handed
on, everything else read (telemetry, heartbeats, acknowledgements) waits, in
arrival order and undecoded (:class:`~muav_core.mavlink.selective_udp.HeldFrame`),
until that epoch is planned and its set-points have left; meanwhile, whenever
the socket is read up, :attr:`StationRunner.defer_chunk` of it goes on per
pass, and all of it once the oldest has waited :attr:`StationRunner.max_defer_s`.
A large team's epoch is a burst of every aircraft's telemetry and radar
together, spread over as long as the senders take to make it; handled in
arrival order, the last measurement waits behind the rest of the burst. Every message is logged
when it is handed on, so the tlog holds the order the station saw and a replay
makes the same decisions. Lockstep worlds and replays keep arrival order.
"""

from __future__ import annotations

import gc
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TextIO

from ground_station.loop import BringingUp, GroundStation, Outbound, Planned, TicksChosen
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink.framing import TlogWriter
from muav_core.mavlink.outbound import (
    GCS_COMPONENT,
    encode,
    log_only_frame,
    steers_to_points,
    target_heartbeat,
)
from muav_core.mavlink.selective_udp import (
    GLOBAL_POSITION_INT_ID,
    SKIPPED_IDS,
    HeldFrame,
    SelectiveUdpLink,
)
from muav_core.mavlink.transport import Link, UdpLink, wait_readable
from muav_core.orders import TickMark

if TYPE_CHECKING:
    from ground_station.web import WebFeed

SYS_STATUS_ID = 1

TARGET_SYSID = 251
"""System id under which the mirror publishes the target estimate (aircraft use 1..250)."""


class Mirror:
    """Forward aircraft traffic and publish the target estimate as its own MAVLink system.

    The target appears as system :data:`TARGET_SYSID` with a HEARTBEAT
    (MAV_TYPE_GROUND_ROVER) and a GLOBAL_POSITION_INT at the estimate's position
    and velocity, which stock ground stations (MAVProxy, QGroundControl) draw on
    their map like any vehicle. While the track is ambiguous (more than one hypothesis:
    the target and its mirror) the target's HEARTBEAT says ``MAV_STATE_UNINIT`` and no
    position is sent, so no map shows a confident estimate that the station itself does
    not hold.

    Parameters
    ----------
    link : Link
        A link opened with ``source_system = TARGET_SYSID`` (component 1, so the
        target looks like any vehicle's autopilot).
    origin : tuple of float
        Geodetic (lat, lon, alt) of the base, the local frame's origin.
    """

    def __init__(self, link: Link, origin: tuple[float, float, float]) -> None:
        self.link = link
        self.origin = origin
        self.forwarded = 0
        self.published = 0
        self._hb, self._hb_unconfirmed = target_heartbeat(True), target_heartbeat(False)
        self.withheld = 0  # estimates not published: the track was ambiguous

    def forward(self, msg: Any) -> None:
        """Forward one received packet as it came."""
        self.link.send_bytes(bytes(msg.get_msgbuf()))
        self.forwarded += 1

    def publish(self, t_s: float, x: Any, trusted: bool = True) -> None:
        """Send the target at estimate ``x = [n, e, vn, ve]`` valid at ``t_s``.

        ``trusted`` false (an ambiguous track): only the HEARTBEAT, saying the estimate is
        not to be trusted.
        """
        if not trusted:
            self.link.send(self._hb_unconfirmed)
            self.withheld += 1
            return
        self.link.send(self._hb)
        self.link.send(
            tm.global_position_msg(
                t_s, float(x[0]), float(x[1]), 0.0, float(x[2]), float(x[3]), 0.0, self.origin
            )
        )
        self.published += 1


@dataclass
class RunResult:
    """How a run ended.

    Attributes
    ----------
    reason : str
        ``done``, ``no traffic``, ``wall-time limit``, ``interrupted``, or what
        ``peer_gone`` said.
    wall_s : float
        Host seconds the run took.
    first_k, last_k : int
        Indices of the first and the latest epoch planned in this run (-1: none).
    peer_stopped : bool
        The peer went quiet (``no traffic``) or ``peer_gone`` said it had stopped.
    """

    reason: str
    wall_s: float
    first_k: int = -1
    last_k: int = -1
    peer_stopped: bool = False


class StationRunner:
    """Drive a :class:`GroundStation` over real links (the real-time adapter).

    Parameters
    ----------
    station : GroundStation
    links : list of Link
        One ``udpin`` link for many aircraft, or one link per aircraft.
    tlog : TlogWriter or None
        Every packet in and out, stamped on the vehicle clock.
    mirror : Mirror or None
    web : WebFeed or None
        The live page's feed (``--web``), handed the station after every pass.
    status : TextIO or None
        Where the live one-line status goes (``\\r``-refreshed on a TTY).
    status_period_s : float
        Host seconds between status lines.
    coalesce_s : float
        Pause after a read that completed no epoch, so the rest of a burst is
        read in one go [s]; bounds the added latency. Real time only: set to 0
        once the team is seen to run in lockstep.
    full_gc_period_s : float
        While :meth:`run` runs, Python's automatic garbage collection is off:
        :meth:`_collect_garbage` runs it between passes, the young generations
        when the loop is idle, a full collection at most this often [host s],
        just after an epoch was planned (the furthest point from the next one),
        after which the survivors are frozen (``gc.freeze``) so that the next
        full collection walks only what is newer (a full collection walks every
        live object, the run's history included: docs/internals.md has what that
        costs). Left automatic, collections land at random, often between an
        epoch's last measurement and its commands. Frozen
        objects are still freed when their last reference goes; only garbage
        that a reference cycle among them keeps alive waits until :meth:`run`
        returns and unfreezes them.
    """

    def __init__(
        self,
        station: GroundStation,
        links: list[Link],
        tlog: TlogWriter | None = None,
        mirror: Mirror | None = None,
        status: TextIO | None = None,
        status_period_s: float = 0.5,
        coalesce_s: float = 0.0003,
        full_gc_period_s: float = 10.0,
        web: WebFeed | None = None,
    ) -> None:
        self.station = station
        self.web = web
        self.links = links
        self.tlog = tlog
        self.mirror = mirror
        self.status = status
        self.status_period_s = status_period_s
        self.coalesce_s = coalesce_s
        self.full_gc_period_s = full_gc_period_s
        self.tick_latency_ms: list[float] = []
        self.arrival_latency_ms: list[float] = []  # links with stamp_arrivals() only
        self._epoch_us = int(time.time() * 1e6)  # tlog epoch only; never loop time
        self._last_status_host_s = -math.inf
        # With one link per aircraft (SITL's SERIAL0s) plus the payload's link, a system is
        # heard on several links; what is addressed to it goes only where its autopilot
        # (component 1) last spoke, so each set-point leaves (and is logged) once.
        self._autopilot_link: dict[int, Link] = {}
        # Traffic held back while an epoch's radar arrives: (message, link, read time for the
        # latency figures, host time it was held).
        self._deferred: list[tuple[Any, Link, float, float]] = []
        for lk in links:
            if isinstance(lk, SelectiveUdpLink):
                lk.held = True  # decoded in _handle, when handed to the station

    def _tlog_us(self) -> int:
        v = self.station.team.vehicle_s
        return self._epoch_us + (int(round(v * 1e6)) if math.isfinite(v) and v > 0 else 0)

    def _send(self, items: list[Outbound]) -> None:
        if not items:
            return
        if any(type(o.order) is TickMark for o in items):
            for o in items:
                if type(o.order) is TickMark and self.tlog is not None:
                    frame = log_only_frame(o.order, self.station.config.gcs_sysid, GCS_COMPONENT)
                    self.tlog.write(self._tlog_us(), frame, sent=True)
            items = [o for o in items if type(o.order) is not TickMark]
            if not items:
                return
        if len(self.links) == 1 and isinstance(self.links[0], UdpLink) and self.links[0].listen:
            self._send_coalesced(self.links[0], items)
            return
        if len(self.links) == 1:
            for o in items:
                self._send_on(self.links[0], encode(o.sysid, o.order, o.autopilot))
            return
        for o in items:
            msg = encode(o.sysid, o.order, o.autopilot)
            home = self._autopilot_link.get(o.sysid) if o.sysid is not None else None
            if home is not None:
                self._send_on(home, msg)  # once, where that system's autopilot speaks
                continue
            for lk in self.links:
                if o.sysid is None or o.sysid in lk.peers:
                    self._send_on(lk, msg)

    # The runner, not the links, writes the tlog: a received frame is logged when it is
    # handed to the station, so the log's order is the order the station saw, and a replay
    # ticks each epoch on exactly the measurements the run had (a link parses a whole read
    # at once, before the station acts on the first of it).
    def _send_on(self, lk: Link, msg: Any) -> None:
        buf = lk.pack(msg)
        if self.tlog is not None:
            self.tlog.write(self._tlog_us(), buf, sent=True)
        target = int(msg.target_system) if "target_system" in msg.get_fieldnames() else 0
        lk.send_bytes(buf, target)

    def _log_received(self, m: Any) -> None:
        assert self.tlog is not None
        t_us = self._tlog_us()
        for frame in getattr(m, "frame_list", None) or (m.get_msgbuf(),):
            self.tlog.write(t_us, bytes(frame), sent=False)

    def _send_coalesced(self, lk: UdpLink, items: list[Outbound]) -> None:
        """One datagram per aircraft for everything due to it now.

        MAVLink over UDP allows several frames per datagram (pymavlink, MAVProxy
        and ArduPilot parse a datagram as a byte stream). A step's set-point and
        MUAV_STEP then cost the aircraft one wake-up instead of two. Each frame
        is still logged as its own tlog record, in order.
        """
        tlog = self.tlog
        t_us = self._tlog_us() if tlog is not None else 0  # one instant: the vehicle clock
        peers = lk.peers
        per_sysid: dict[int, list[bytes]] = {}
        for o in items:
            buf = lk.pack(encode(o.sysid, o.order, o.autopilot))
            if tlog is not None:
                tlog.write(t_us, buf, sent=True)
            # Addressed to one aircraft (a greeting HEARTBEAT too, which has no target field:
            # sent to all, a 250-aircraft start-up would cost ~30000 datagrams).
            sysid = o.sysid
            if sysid is not None and sysid in peers:
                bufs = per_sysid.get(sysid)
                if bufs is None:
                    per_sysid[sysid] = [buf]
                else:
                    bufs.append(buf)
            else:  # broadcast (Outbound sysid None) or not yet routable: every known aircraft
                for sysid in peers:
                    per_sysid.setdefault(sysid, []).append(buf)
        for sysid, bufs in per_sysid.items():
            lk.send_bytes(bufs[0] if len(bufs) == 1 else b"".join(bufs), sysid)

    def _radar_first(self) -> bool:
        """Hold other traffic while an epoch's radar arrives? Real time only (module docstring)."""
        return self.max_defer_s > 0 and self.ticks == "realtime"

    def _handle(self, m: Any, lk: Link, host_s: float, t_read: float) -> None:
        """Log one received message, hand it to the core, send what it returns."""
        st = self.station
        rx_unix_s = None
        if type(m) is HeldFrame:
            assert isinstance(lk, SelectiveUdpLink)
            rx_unix_s = m.rx_unix_s
            m = lk.release(m)
            if m is None:
                return  # did not decode: counted by the link, as any bad frame
        if self.tlog is not None:
            self._log_received(m)
        if len(self.links) > 1 and not getattr(m, "frames", 0) and m.get_srcComponent() == 1:
            self._autopilot_link[m.get_srcSystem()] = lk
        if self.mirror is not None and m.get_srcSystem() != st.config.gcs_sysid:
            self.mirror.forward(m)
        out = st.receive(m, lk, host_s)
        if out:
            self._send(out)
        if self._react(st.happenings()):
            # From reading the epoch's last measurement to its commands sent.
            self.tick_latency_ms.append((time.monotonic() - t_read) * 1e3)
            if rx_unix_s is not None:  # from its arrival (a link that stamps arrivals)
                self.arrival_latency_ms.append((time.time() - rx_unix_s) * 1e3)

    def _react(self, happened: list[Any]) -> bool:
        """Act on what the station reports it did; True when it planned a step."""
        planned = False
        for h in happened:
            if type(h) is Planned:
                planned = True
                self.steps += 1
                if self.first_k < 0:
                    self.first_k = h.k
                if self.mirror is not None and h.record is not None:
                    rec = h.record
                    self.mirror.publish(rec.t_s, rec.x, rec.track_status != "ambiguous")
            elif type(h) is TicksChosen:
                self.ticks = h.name
                if h.name == "lockstep":
                    # A lockstep world sends each step's telemetry corked (few datagrams),
                    # and waits for our answer: pausing to coalesce would only delay it.
                    self.coalesce_s = 0.0
                    self._set_skip_ids()
            elif type(h) is BringingUp:
                self._set_skip_ids()
        return planned

    def _set_skip_ids(self) -> None:
        """What the links may leave undecoded, from what the station reads now."""
        st = self.station
        skip = set(SKIPPED_IDS)
        # In lockstep the radar carries each aircraft's state, but an aircraft that steers
        # to points (PX4) needs its position for every set-point, and a bring-up reads it.
        if self.ticks == "lockstep" and not st.bringing_up and not any(
                steers_to_points(a.autopilot) for a in st.team.aircraft.values()):  # fmt: skip
            skip.add(GLOBAL_POSITION_INT_ID)
        if st.bringing_up:
            skip.discard(SYS_STATUS_ID)  # a bring-up waits for the pre-arm bit
        for lk in self.links:
            if isinstance(lk, SelectiveUdpLink):
                lk.skip_ids = frozenset(skip)

    def _flush_deferred(self, host_s: float, limit: int | None = None) -> None:
        """Hand the core the traffic held back while an epoch's radar arrived, in order
        (the oldest ``limit`` of it; None: all)."""
        if limit is None or limit >= len(self._deferred):
            held, self._deferred = self._deferred, []
        else:
            held, self._deferred = self._deferred[:limit], self._deferred[limit:]
        for m, lk, t_read, _held_s in held:
            self._handle(m, lk, host_s, t_read)

    def step(self, host_s: float) -> int:
        """Drain every link once, feed the core, send its answers; returns messages read."""
        n = 0
        for lk in self.links:
            t_read = time.monotonic()  # latency instrumentation only
            msgs = lk.recv()
            n += len(msgs)
            for m in msgs:
                if self.station.open_epochs and self._radar_first():
                    if m.get_msgId() != tr.MSG_ID_RADAR:
                        self._deferred.append((m, lk, t_read, host_s))
                        continue
                elif self._deferred:
                    self._flush_deferred(host_s)  # planned mid-read: the held ones go first
                self._handle(m, lk, host_s, t_read)
        if self._deferred:
            if not self.station.open_epochs or host_s - self._deferred[0][3] >= self.max_defer_s:
                self._flush_deferred(host_s)
            elif self.defer_chunk > 0 and all(lk.drained for lk in self.links):
                # Read up, the epoch still open: the rest of a long burst is on its way. Hand
                # on a few held ones now, so that a radar arriving meanwhile waits little.
                self._flush_deferred(host_s, self.defer_chunk)
        st = self.station
        # Retries and the host-clock silence check are judged on what has been read: after
        # a read that stopped at its batch limit, the acks or packets they wait for may be
        # queued unread, and the next pass reads on at once. Deferred at most
        # max_poll_defer_s, so heartbeats keep going out however far behind we are.
        caught_up = not self._deferred and all(lk.drained for lk in self.links)
        if (host_s >= st.next_deadline(self._last_poll_host_s) or n == 0) and (
            caught_up or host_s - self._last_poll_host_s >= self.max_poll_defer_s
        ):
            self._last_poll_host_s = host_s
            self._send(st.poll(host_s))
            self._react(st.happenings())
        if self.web is not None:
            self.web.update(st, host_s)  # the live page: coalesced to its own rate
        if self.tlog is not None:
            self.tlog.poll()
        if st.health.links.due(host_s):
            st.health.sample_links(host_s, {lk.url: lk.stats for lk in self.links})
        for line in st.health.new_warnings():
            self._warn(line)
        if self.status is not None and host_s - self._last_status_host_s >= self.status_period_s:
            self._last_status_host_s = host_s
            self.print_status()
        return n

    _last_poll_host_s = -math.inf
    max_poll_defer_s = 1.0  # longest poll delay while reading a backlog [host s]
    max_defer_s = 0.25  # longest hold of other traffic while an epoch's radar arrives [host s]
    defer_chunk = 32  # held messages handed on per pass once read up, the epoch still open
    first_k = -1  # the first epoch this runner saw planned
    steps = 0  # planning ticks this runner saw
    ticks: str | None = None  # the station's tick policy, once chosen

    def _warn(self, line: str) -> None:
        # Its own line, whatever the status display does: warnings must not scroll away.
        tty = self.status is not None and getattr(self.status, "isatty", lambda: False)()
        sys.stderr.write(("\r\x1b[K" if tty else "") + f"warning: {line}\n")
        sys.stderr.flush()

    def print_status(self, final: bool = False) -> None:
        """Write the one-line status (refreshed in place on a TTY)."""
        if self.status is None:
            return
        line = self.station.status_line()
        rejected = self.station.health.links.totals()
        if any(rejected.values()):
            top = max(rejected, key=lambda k: rejected[k])
            line += f" | rejected {sum(rejected.values())} ({top})"
        tty = getattr(self.status, "isatty", lambda: False)()
        if tty and not final:
            self.status.write("\r" + line[:200] + "\x1b[K")
        else:
            self.status.write(line + "\n")
        self.status.flush()

    def run(
        self,
        done: Callable[[GroundStation], bool],
        max_wall_s: float = math.inf,
        idle_timeout_s: float = math.inf,
        peer_gone: Callable[[], str | None] | None = None,
    ) -> RunResult:
        """Run until ``done(station)``, ``max_wall_s`` of wall time, no traffic for
        ``idle_timeout_s`` after the first packet (host seconds), or ``peer_gone()``
        returns why the peer stopped (asked about twice a second).

        When the peer stopped, what it sent last is read and the epochs still open
        (waiting for an aircraft that will not report them) are planned as they are,
        as the realtime clock would once their grace ran out.
        """
        t0 = time.monotonic()
        next_peer_check = t0
        stopped = False
        last_rx = t0
        heard = False
        reason = "done"
        was_enabled = gc.isenabled()
        gc.disable()  # collected between passes instead (full_gc_period_s)
        self._last_full_gc_s = t0
        try:
            while True:
                host_s = time.monotonic()
                steps_before = self.steps
                n = self.step(host_s)
                if n:
                    last_rx = host_s
                    heard = True
                if done(self.station):
                    break
                if host_s - t0 > max_wall_s:
                    reason = "wall-time limit"
                    break
                if heard and host_s - last_rx > idle_timeout_s:
                    reason, stopped = "no traffic", True
                    break
                if peer_gone is not None and host_s >= next_peer_check:
                    next_peer_check = host_s + 0.5
                    gone = peer_gone()
                    if gone is not None:
                        reason, stopped = gone, True
                        break
                busy = n > 0 or bool(self._deferred)  # held traffic is work to do
                if self._collect_garbage(host_s, idle=not busy):
                    host_s = time.monotonic()
                if not busy:
                    wait = min(self.station.next_deadline(host_s), host_s + 0.05) - host_s
                    wait_readable(self.links, max(0.0, wait))
                elif (
                    self.coalesce_s > 0
                    and self.steps == steps_before
                    and self.station.open_epochs == 0
                ):
                    # Mid-burst of telemetry: let the rest queue up, so one wake-up reads
                    # many datagrams instead of one each. Once an epoch's radar has begun
                    # to arrive (radar ends a burst) we read at once, to answer quickly.
                    time.sleep(self.coalesce_s)
            if stopped:
                self._finish_open_epochs(done)
        except KeyboardInterrupt:
            reason = "interrupted"
        finally:
            gc.unfreeze()
            if was_enabled:
                gc.enable()
        if self._deferred:  # read, so handed on and logged: nothing read is lost
            self._flush_deferred(time.monotonic())
        self.print_status(final=True)
        return RunResult(reason=reason, wall_s=time.monotonic() - t0, first_k=self.first_k,
                         last_k=self.station.last_planned_k if self.first_k >= 0 else -1,
                         peer_stopped=stopped)  # fmt: skip

    def _collect_garbage(self, host_s: float, idle: bool) -> bool:
        """Python's garbage collection at a quiet moment (``full_gc_period_s``); True if run.

        A young collection when its threshold is reached and the loop is idle (or,
        however busy, once 16 times the threshold is due: memory stays bounded); a
        full one when idle, no epoch is open and one was planned within the last
        ``max(dt, 0.5 s) / 2`` of host time (or none for three periods).
        """
        st = self.station
        if self.steps != self._gc_steps:
            self._gc_steps, self._gc_tick_s = self.steps, host_s
        if idle and st.open_epochs == 0 and host_s - self._last_full_gc_s >= self.full_gc_period_s:
            recent = host_s - self._gc_tick_s <= max(st.scenario.dt_s, 0.5) / 2
            if recent or host_s - self._gc_tick_s >= 3 * self.full_gc_period_s:
                gc.collect()
                gc.freeze()  # the survivors: walked no more (see full_gc_period_s)
                self._last_full_gc_s = host_s
                return True
        t0, t1, _t2 = gc.get_threshold()
        young = gc.get_count()[0]
        if young >= t0 and (idle or young >= 16 * t0):
            gc.collect(1 if gc.get_count()[1] >= t1 else 0)
            return True
        return False

    _last_full_gc_s = -math.inf
    _gc_steps = 0  # steps planned when _gc_tick_s was taken
    _gc_tick_s = -math.inf  # host time the latest planned step was seen

    def _finish_open_epochs(self, done: Callable[[GroundStation], bool]) -> None:
        """The peer stopped: read what is left, then plan the open epochs as they are."""
        st = self.station
        while self.step(time.monotonic()) and not done(st):
            pass
        if self._deferred:
            self._flush_deferred(time.monotonic())
        while st.open_epochs and not done(st):
            self._send(st.force_tick(time.monotonic()))
            self._react(st.happenings())


def stderr_if_tty() -> TextIO | None:
    """The live status goes to stderr when it is a terminal."""
    return sys.stderr if sys.stderr.isatty() else None
