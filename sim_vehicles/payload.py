"""``muav radar``: the radar payload for aircraft that carry none (ArduPlane SITL).

It reads each aircraft's GLOBAL_POSITION_INT, simulates the scenario's truth
target (:mod:`muav_core.world`, the same counter-based truth and noise as the
emulated fleet and ``muav simulate``) and sends that aircraft's scan of each epoch
(:func:`muav_core.world.scan`: the scenario's ``p_detect`` and clutter; ``scan_size``
``MUAV_RADAR_MEASUREMENT`` messages, or one empty scan) into the ground station's
link, as MAVLink system = the aircraft's sysid, component :data:`PAYLOAD_COMPID` (158,
MAV_COMP_ID_PERIPHERAL). The ground station routes commands to the aircraft's
autopilot (component 1), never to the payload (``links.Link`` keeps a system's
route where its component 1 speaks from).

Timing (fixed design)
---------------------
* Each aircraft's clock is its boot clock, ``GLOBAL_POSITION_INT.time_boot_ms``:
  ``t = 0`` is the aircraft's boot (for the emulated fleet, the world's start),
  and the epochs are ``t_k = k dt`` on it, ``dt = scenario.dt_s``. The
  measurement's time of validity is ``t_k`` (``time_usec = round(t_k 1e6)``), so
  it lines up with the aircraft's own telemetry and SYSTEM_TIME in the ground
  station. The truth target is evaluated at ``t_k`` too: the target starts at
  ``[target]`` at each aircraft's boot. Aircraft booted together (SITL starts
  when the ground station connects to SERIAL0) share the epochs; the ground
  station groups measurements by exact ``time_usec``.
* The receiver's state at ``t_k`` comes from the two GLOBAL_POSITION_INT samples
  that bracket it (``t_a < t_k <= t_b``): position by cubic Hermite
  interpolation with the reported ground velocities as end slopes, velocity
  linearly. A sample exactly at ``t_k`` is used as it is. An epoch whose
  bracket is longer than ``max_gap_s`` is skipped (counted), as is any epoch
  before the first position fix (lat = lon = 0) or across a reboot (the boot
  clock going back, confirmed as below). A sample whose lat/lon is not on Earth
  is dropped (counted).
* Positions come from lat/lon/alt through :mod:`muav_core.mavlink.translate`
  about the scenario's base origin (the local NED frame), velocities from
  vx/vy/vz.
* ArduPlane streams GLOBAL_POSITION_INT at about 1 Hz by default: the payload
  asks each aircraft for ``position_hz`` with ``SET_MESSAGE_INTERVAL`` (re-sent
  every 5 s of host time until ACCEPTED).

Hostile input (unsigned links: anyone can send as any system)
-------------------------------------------------------------
One forged GLOBAL_POSITION_INT must not stop the epochs, poison a measurement
or fake a reboot, so every sample is judged per aircraft before it is used;
what is dropped is counted in the report (``rejected`` by reason, per aircraft
and in all) and logged at the end.

* ``unknown_system``: a sysid that is not one of the scenario's aircraft
  (1..N) gets no track, so no heartbeat, request or radar is ever sent in its
  name.
* ``velocity_implausible``: a ground velocity above ``max_speed_mps`` (80 m/s
  plus the wind by default): it would bend the Hermite interpolation.
* The boot clock (:class:`muav_core.peerclock.PeerClock`): a sample is used
  only if its time advances from the last used one by at most the host time
  elapsed x ``--max-speedup`` + 1 s (``time_ahead`` otherwise: a boot clock
  cannot outrun the host by more than the peer's speed-up), does not go back
  (``time_back``; within 1 s it is a duplicate or reordered datagram, counted in
  ``repeats``), and is where the aircraft could have flown since the last one
  (``position_jump``: more than ``max_speed_mps`` x the boot time elapsed +
  30 m). Such a sample is held instead: if the next sample confirms it (fits it
  by the same rules while the current clock refuses it) the aircraft rebooted
  (``reboots``, back) or its clock really jumped (``resyncs``, ahead) and its
  track starts over from the two; if the next sample fits the current clock the
  held one is counted rejected. The first sample is held likewise until the
  next confirms it, so one packet never starts, stops or moves a track. The
  end of a run (``--duration``) counts only used samples.
* SYSTEM_TIME, TIMESYNC and HEARTBEAT are not read: they cannot move anything.

:class:`RadarPayload` is the sans-I/O core (times passed in); :func:`run` is
the socket loop behind the command.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from muav_core import peerclock, world
from muav_core.config import Scenario
from muav_core.geometry import geodetic_to_ned
from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from muav_core.mavlink import vehicle_wire as vw
from muav_core.mavlink.links import open_link
from muav_core.mavlink.linkwatch import LinkWatch
from muav_core.mavlink.signing import Signer, SigningKeyError, load_key
from muav_core.mavlink.signing_state import SigningState, open_state
from muav_core.mavlink.transport import Link, wait_readable
from muav_core.sources import SCENARIO_HELP, load_scenario
from muav_core.types import RadarMeasurement
from sim_vehicles.process import stop_event

log = logging.getLogger("muav.radar")

Message = Any
PAYLOAD_COMPID = tr.COMP_ID_PERIPHERAL
PAYLOAD_SYSID_TO_AIRCRAFT = 254
"""System id the payload uses for its requests to the autopilots (not a GCS: 255)."""
MSG_GLOBAL_POSITION_INT = tr.MSG_ID_GLOBAL_POSITION_INT
REQUEST_EVERY_S = 5.0
MAX_GROUND_SPEED_MPS = 80.0
"""Fastest a fixed-wing aircraft of these scenarios flies in still air, with margin [m/s]
(ArduPlane's AIRSPEED_MAX 30 m/s is about 35 m/s true airspeed at altitude)."""
POSITION_MARGIN_M = 30.0
"""Position noise allowed on top of the distance flown between two samples [m]."""
VELOCITY_IMPLAUSIBLE = "velocity_implausible"
POSITION_JUMP = "position_jump"
UNKNOWN_SYSTEM = "unknown_system"


@dataclass(frozen=True)
class Sample:
    """One GLOBAL_POSITION_INT in the local frame: time [s, boot clock], NED [m], [m/s]."""

    t_s: float
    n_m: float
    e_m: float
    d_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float


def interpolate(a: Sample, b: Sample, t_s: float) -> Sample:
    """Receiver state at ``t_s`` in ``[a.t_s, b.t_s]``: cubic Hermite position, linear velocity."""
    if t_s == b.t_s:
        return b
    if t_s == a.t_s:
        return a
    h = b.t_s - a.t_s
    s = (t_s - a.t_s) / h
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2

    def pos(pa: float, va: float, pb: float, vb: float) -> float:
        return h00 * pa + h10 * h * va + h01 * pb + h11 * h * vb

    def lin(x: float, y: float) -> float:
        return x + s * (y - x)

    return Sample(
        t_s,
        pos(a.n_m, a.vn_mps, b.n_m, b.vn_mps),
        pos(a.e_m, a.ve_mps, b.e_m, b.ve_mps),
        pos(a.d_m, a.vd_mps, b.d_m, b.vd_mps),
        lin(a.vn_mps, b.vn_mps),
        lin(a.ve_mps, b.ve_mps),
        lin(a.vd_mps, b.vd_mps),
    )


@dataclass
class ReceiverTrack:
    """What the payload knows of one aircraft."""

    sysid: int
    clock: peerclock.PeerClock[Sample] = field(default_factory=peerclock.PeerClock)
    last: Sample | None = None
    next_k: int | None = None
    samples: int = 0
    no_fix: int = 0
    emitted: int = 0  # scans (epochs measured), whatever their size
    gaps: int = 0
    reboots: int = 0
    resyncs: int = 0
    repeats: int = 0
    bad: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    stream_accepted: bool = False
    next_request_host_s: float = -math.inf
    offsets_s: list[float] = field(default_factory=list)

    def count_rejected(self, why: str) -> None:
        self.rejected[why] = self.rejected.get(why, 0) + 1


class RadarPayload:
    """Sans-I/O radar payload: positions in, measurements out (module docstring).

    Parameters
    ----------
    scenario : Scenario
        Base origin, radar, target, noise and ``dt_s``.
    seed : int
        Truth and noise seed (use the ground station's for its error figures).
    max_gap_s : float, optional
        Longest bracket of samples to interpolate across (default ``2 dt``).
    limits : peerclock.ClockLimits, optional
        How fast a boot clock may run against the host clock (default: up to
        :data:`~muav_core.peerclock.DEFAULT_MAX_SPEEDUP` times, 1 s slack).
    max_speed_mps : float, optional
        Fastest an aircraft may fly over the ground (default
        :data:`MAX_GROUND_SPEED_MPS` plus the scenario's wind speed).
    """

    def __init__(self, scenario: Scenario, seed: int, max_gap_s: float | None = None,
                 limits: peerclock.ClockLimits | None = None,
                 max_speed_mps: float | None = None) -> None:  # fmt: skip
        self.scenario = scenario
        self.seed = seed
        self.dt_s = scenario.dt_s
        self.max_gap_s = 2.0 * scenario.dt_s if max_gap_s is None else max_gap_s
        self.limits = limits or peerclock.ClockLimits()
        wind_mps = math.hypot(scenario.wind.vn_mps, scenario.wind.ve_mps)
        self.max_speed_mps = (MAX_GROUND_SPEED_MPS + wind_mps if max_speed_mps is None
                              else max_speed_mps)  # fmt: skip
        self.sysids = frozenset(range(1, len(scenario.vehicles) + 1))
        self.rejected_unknown = 0
        # Truth for the scenario's duration and as long again; beyond, CV extrapolation.
        self.truth = world.make_truth(scenario, seed, extra_steps=max(2, scenario.steps))
        self.tracks: dict[int, ReceiverTrack] = {}
        self.flags = (
            tr.RADAR_FLAG_SIMULATED | tr.RADAR_FLAG_RX_POSITION_VALID
            | tr.RADAR_FLAG_RX_VELOCITY_VALID
        )  # fmt: skip

    def track(self, sysid: int) -> ReceiverTrack:
        """The aircraft's track (created on first use)."""
        tk = self.tracks.get(sysid)
        if tk is None:
            clock = peerclock.PeerClock[Sample](self.limits, self._fits)
            tk = self.tracks[sysid] = ReceiverTrack(sysid, clock)
        return tk

    def on_position(
        self, pos: rx.PositionEvent, host_s: float | None = None
    ) -> list[tuple[RadarMeasurement, Message]]:
        """One GLOBAL_POSITION_INT received at host time ``host_s``: the epochs it completes.

        ``host_s`` is the payload's monotonic clock [s] when the message arrived; None
        (an offline replay) judges the boot clock without the rate bound (``peerclock``).
        """
        sysid = pos.sysid
        if sysid not in self.sysids:
            self.rejected_unknown += 1  # not an aircraft of the scenario: no track, no radar
            return []
        tk = self.track(sysid)
        if not pos.has_fix:
            tk.no_fix += 1
            return []
        n_m, e_m, d_m = geodetic_to_ned(pos.lat_deg, pos.lon_deg, pos.alt_m,
                                        self.scenario.base.origin)  # fmt: skip
        fields = (n_m, e_m, d_m, pos.vn_mps, pos.ve_mps, pos.vd_mps)
        if not (abs(pos.lat_deg) <= 90.0 and abs(pos.lon_deg) <= 180.0) or not all(
            math.isfinite(v) for v in fields
        ):
            tk.bad += 1  # not a position on Earth: never measured from
            return []
        b = Sample(pos.time_boot_s, n_m, e_m, d_m, pos.vn_mps, pos.ve_mps,
                   pos.vd_mps)  # fmt: skip
        tk.samples += 1
        if math.hypot(b.vn_mps, b.ve_mps, b.vd_mps) > self.max_speed_mps:
            tk.count_rejected(VELOCITY_IMPLAUSIBLE)  # no airframe here flies that fast
            return []
        verdict = tk.clock.observe(b.t_s, host_s, b)
        for why in verdict.rejected:
            tk.count_rejected(why)
        if verdict.kind == peerclock.REPEAT:
            tk.repeats += 1  # duplicate or reordered datagram
        if not verdict.use:
            return []
        out: list[tuple[RadarMeasurement, Message]] = []
        if verdict.kind != peerclock.ACCEPT:  # a new clock: start, reboot, resync
            if verdict.kind == peerclock.REBOOT:
                tk.reboots += 1
            elif verdict.kind == peerclock.RESYNC:
                tk.resyncs += 1
            tk.last = None
            tk.next_k = None
            for held in verdict.replay:
                out += self._advance(tk, held)
        out += self._advance(tk, b)
        return out

    def _fits(self, a: Sample, b: Sample, dt_s: float) -> str | None:
        """Could the aircraft have flown from ``a`` to ``b`` in ``dt_s`` (boot clock)?"""
        dist_m = math.hypot(b.n_m - a.n_m, b.e_m - a.e_m, b.d_m - a.d_m)
        if dist_m > self.max_speed_mps * dt_s + POSITION_MARGIN_M:
            return POSITION_JUMP
        return None

    def _advance(self, tk: ReceiverTrack, b: Sample) -> list[tuple[RadarMeasurement, Message]]:
        """Take the accepted sample ``b``: emit every epoch it completes (module docstring)."""
        sysid = tk.sysid
        a = tk.last
        tk.last = b
        if tk.next_k is None:
            # First epoch at or after the first sample (an epoch exactly on it is kept).
            tk.next_k = math.ceil(b.t_s / self.dt_s - 1e-9)
            if a is None and abs(tk.next_k * self.dt_s - b.t_s) > 1e-9:
                return []
            a = a or b
        assert a is not None  # set above whenever next_k is
        out: list[tuple[RadarMeasurement, Message]] = []
        if b.t_s - a.t_s > self.max_gap_s:
            # Too long without a position to interpolate across: skip every epoch up to b
            # at once (a jump of the boot clock can span thousands of epochs).
            last_k = math.floor(b.t_s / self.dt_s + 1e-9)
            if last_k >= tk.next_k:
                tk.gaps += last_k - tk.next_k + 1
                tk.next_k = last_k + 1
        while tk.next_k * self.dt_s <= b.t_s + 1e-9:
            t_k = tk.next_k * self.dt_s
            tk.next_k += 1
            rx_state = b if abs(b.t_s - t_k) <= 1e-9 else interpolate(a, b, t_k)
            args = (self.scenario, self.seed, self.truth, t_k, sysid, rx_state.n_m,
                    rx_state.e_m, rx_state.vn_mps, rx_state.ve_mps)  # fmt: skip
            dets = world.scan(*args)
            receiver = dets[0] if dets else world.synthesize(*args)
            msgs = tr.radar_scan_to_msgs(
                dets, receiver, self.scenario.radar.carrier_hz, self.scenario.base.origin,
                rx_down_m=rx_state.d_m, rx_vd_mps=rx_state.vd_mps, flags=self.flags,
            )  # fmt: skip
            tk.emitted += 1
            # An empty scan's message goes with its NaN-ranged receiver measurement.
            parts = dets or [dataclasses.replace(receiver, range_m=math.nan,
                                                 range_rate_mps=math.nan)]  # fmt: skip
            out.extend(zip(parts, msgs, strict=True))
        return out

    def report(self) -> dict[str, dict[str, Any]]:
        """Per aircraft: samples, measurements, skipped epochs, boot-clock offset to sysid 1."""
        ref = self.tracks.get(min(self.tracks)) if self.tracks else None
        out: dict[str, dict[str, Any]] = {}
        for s, tk in sorted(self.tracks.items()):
            off = None
            if ref is not None and tk.offsets_s and ref.offsets_s:
                off = min(tk.offsets_s) - min(ref.offsets_s)
            out[str(s)] = {"samples": tk.samples, "emitted": tk.emitted, "gaps": tk.gaps,
                           "no_fix": tk.no_fix, "reboots": tk.reboots, "bad": tk.bad,
                           "resyncs": tk.resyncs, "repeats": tk.repeats,
                           "rejected": dict(sorted(tk.rejected.items())),
                           "stream_accepted": tk.stream_accepted,
                           "boot_offset_s": off}  # fmt: skip
        return out

    def rejected(self) -> dict[str, int]:
        """Every sample rejected, by reason, over all aircraft (``unknown_system`` included)."""
        out: dict[str, int] = {}
        if self.rejected_unknown:
            out[UNKNOWN_SYSTEM] = self.rejected_unknown
        for tk in self.tracks.values():
            for why, n in tk.rejected.items():
                out[why] = out.get(why, 0) + n
        return dict(sorted(out.items()))


# ----------------------------------------------------------------------------- I/O


class Sender:
    """Packs each message as (aircraft sysid, payload component) and sends it on ``link``."""

    def __init__(self, link: Link, signing_key: bytes | None = None,
                 state: SigningState | None = None) -> None:
        self.link = link
        self._packers: dict[int, vw.SourcePacker] = {}
        self._signer = Signer(signing_key) if signing_key is not None else None
        if state is not None and self._signer is not None:  # restart: continue above
            state.attach(f"sender {link.url}", signer=self._signer, released=False)

    def send(self, sysid: int, msg: Message) -> None:
        """Send ``msg`` as aircraft ``sysid``'s payload (signed with ``--signing-key``)."""
        p = self._packers.get(sysid)
        if p is None:  # one stream of our own per sysid; signed ones share one clock
            p = self._packers[sysid] = vw.SourcePacker(sysid, PAYLOAD_COMPID, self._signer)
        self.link.send_bytes(p.pack(msg))


def run(
    scenario: Scenario,
    vehicle_urls: list[str],
    out_url: str,
    seed: int,
    position_hz: float = 10.0,
    max_gap_s: float | None = None,
    max_wall_s: float = math.inf,
    duration_s: float = math.inf,
    stop: threading.Event | None = None,
    signing_key: bytes | None = None,
    signing_state: SigningState | None = None,
    watch: PayloadWatch | None = None,
    limits: peerclock.ClockLimits | None = None,
    rejected: dict[str, int] | None = None,
) -> dict[str, Any]:
    """Serve until ``stop``, ``max_wall_s`` wall seconds or ``duration_s`` of any boot clock.

    With ``signing_key`` every link signs and verifies (MAVLink 2 signing), with
    ``signing_state`` across restarts too (:mod:`muav_core.mavlink.signing_state`).
    ``limits`` bound the aircraft's boot clocks (:mod:`muav_core.peerclock`); the
    input rejected by reason is added to ``rejected`` when given.
    """
    stop = stop or threading.Event()
    payload = RadarPayload(scenario, seed, max_gap_s, limits)
    links: list[Link] = []
    try:
        for u in vehicle_urls:
            links.append(open_link(u, source_system=PAYLOAD_SYSID_TO_AIRCRAFT,
                                   source_component=PAYLOAD_COMPID))  # fmt: skip
        out = open_link(out_url, source_system=PAYLOAD_SYSID_TO_AIRCRAFT,
                        source_component=PAYLOAD_COMPID)  # fmt: skip
        links.append(out)
        if signing_key is not None:
            for lk in links:
                lk.setup_signing(signing_key, state=signing_state)
        sender = Sender(out, signing_key, signing_state)
        t0 = time.monotonic()
        next_hb = t0
        latest_boot_s = 0.0
        while not stop.is_set():
            now = time.monotonic()
            if now - t0 > max_wall_s or latest_boot_s >= duration_s:
                break
            if now >= next_hb:
                next_hb = now + 1.0
                for s in payload.tracks:
                    sender.send(s, tr.payload_heartbeat_msg())
                for lk in links[:-1]:
                    if not lk.peers:
                        # An aircraft that answers only whoever spoke first (PX4's links)
                        # learns where we are from this; one that speaks first never needs it.
                        lk.send(tr.payload_heartbeat_msg())
            if watch is not None:
                watch.sample(now, links[:-1], out)
            for lk in wait_readable(links, 0.05):
                for m in lk.recv():
                    if lk is out:
                        continue  # the ground station's traffic is not for us
                    ev = vw.vehicle_event_from_msg(m)
                    sysid = ev.sysid
                    if ev.compid != tr.COMP_ID_AUTOPILOT or sysid == PAYLOAD_SYSID_TO_AIRCRAFT:
                        continue
                    if sysid not in payload.sysids:
                        # Not an aircraft of the scenario: never a track, a heartbeat or a
                        # radar in its name (a forged sysid would otherwise become one).
                        payload.rejected_unknown += 1
                        continue
                    tk = payload.track(sysid)
                    if isinstance(ev, rx.PositionEvent):
                        rx_s = time.monotonic()
                        before = tk.clock.peer_s
                        for _meas, msg in payload.on_position(ev, rx_s):
                            sender.send(sysid, msg)
                        boot_s = tk.clock.peer_s
                        if boot_s is not None and boot_s != before:  # accepted samples only
                            tk.offsets_s.append(rx_s - boot_s)
                            del tk.offsets_s[:-50]
                            latest_boot_s = max(latest_boot_s, boot_s)
                    elif (isinstance(ev, rx.CommandAckEvent)
                          and ev.command == tr.CMD_SET_MESSAGE_INTERVAL
                          and ev.target_system in (0, PAYLOAD_SYSID_TO_AIRCRAFT)
                          and ev.result == tr.RESULT_ACCEPTED):  # fmt: skip
                        tk.stream_accepted = True
                    if not tk.stream_accepted and now >= tk.next_request_host_s:
                        tk.next_request_host_s = now + REQUEST_EVERY_S
                        lk.send(tr.set_message_interval_command(
                            sysid, MSG_GLOBAL_POSITION_INT, 1.0 / position_hz))  # fmt: skip
    finally:
        if watch is not None and len(links) == len(vehicle_urls) + 1:
            watch.sample(time.monotonic(), links[:-1], links[-1], final=True)
        for lk in links:
            lk.close()
        if rejected is not None:
            rejected.update(payload.rejected())
    return payload.report()


class PayloadWatch:
    """Rejected or missing input on the payload's links, said as it happens (linkwatch).

    The aircraft must be heard on every ``--vehicle`` link; the ground station
    need not speak on ``--out-link``, but what it does send must be accepted
    (a ground station with another signing key also rejects our radar).
    """

    def __init__(self, signing: bool) -> None:
        self.aircraft = LinkWatch("the aircraft", signing=signing)
        self.gcs = LinkWatch("the ground station", quiet_warn_s=None, signing=signing)

    def sample(self, host_s: float, vehicles: list[Link], out: Link,
               final: bool = False) -> None:  # fmt: skip
        """Look at the links' counters; log the new warnings."""
        if final or self.aircraft.due(host_s):
            for line in self.aircraft.sample(host_s, {lk.url: lk.stats for lk in vehicles}):
                log.warning(line)
            for line in self.gcs.sample(host_s, {out.url: out.stats}):
                log.warning(line)

    def failure(self, report: dict[str, dict[str, Any]]) -> str | None:
        """Why the payload did not do its job (no radar sent, input rejected), or None."""
        why = self.aircraft.failure()
        if why is not None:
            return why
        gcs = self.gcs.summary()
        if gcs["rejected_total"] and not gcs["received_packets"]:
            return self.gcs.failure()
        if not any(a["emitted"] for a in report.values()):
            fixes = sum(a["samples"] for a in report.values())
            ahead = sum(a["rejected"].get(peerclock.AHEAD, 0) for a in report.values())
            if ahead:
                return (f"no radar measurement sent: {ahead} of {fixes} positions stamped "
                        "further ahead than the host clock allows (time_ahead): does the "
                        "aircraft run faster than --max-speedup?")  # fmt: skip
            return ("no radar measurement sent: " + (
                "the aircraft sent no GLOBAL_POSITION_INT with a position fix" if not fixes
                else f"{fixes} positions, none bracketing an epoch"))  # fmt: skip
        return None

    def summary(self) -> dict[str, Any]:
        """For the payload's JSON report."""
        return {"aircraft": self.aircraft.summary(), "ground_station": self.gcs.summary()}


def register(sub: Any) -> None:
    """Add ``muav radar``."""
    from muav_core import cliargs as ca

    p = sub.add_parser(
        "radar",
        help="radar payload for aircraft without one (ArduPlane SITL)",
        description="Synthesise each aircraft's bistatic radar measurement of the scenario's "
        "truth target from its GLOBAL_POSITION_INT and send it into the ground station's link "
        "(the timing: docs/sitl.md, \"The radar payload\"). Prints a JSON report on stdout at the "
        "end.",
    )
    p.add_argument("--vehicle", action="append", required=True, metavar="URL", type=ca.link_url,
                   help="a link to the aircraft (repeat): e.g. tcp:127.0.0.1:5762 (SITL "
                   "SERIAL1) or udpin:127.0.0.1:14560 (an emulated fleet's --payload) "
                   "(required)")
    p.add_argument("--scenario", default="paper", type=ca.scenario_spec,
                   help=ca.default_help(SCENARIO_HELP))
    p.add_argument("--out-link", required=True, metavar="URL", type=ca.link_url,
                   help="the ground station's link, e.g. udpout:127.0.0.1:14551 (required)")
    p.add_argument("--seed", type=ca.non_negative_int, default=None,
                   help="truth and noise seed (default: the scenario's)")
    p.add_argument("--position-hz", type=ca.positive_float, default=10.0,
                   help=ca.default_help("GLOBAL_POSITION_INT rate to request [Hz]"))
    p.add_argument("--max-gap", type=ca.positive_float, default=None, metavar="S",
                   help="longest sample gap to interpolate across (default: 2 dt)")
    p.add_argument("--duration", type=ca.positive_or_inf, default=math.inf, metavar="S",
                   help=ca.default_help("stop once an aircraft's boot clock passes S"))
    p.add_argument("--max-wall", type=ca.positive_or_inf, default=math.inf, metavar="S",
                   help=ca.default_help("stop after S wall seconds"))
    p.add_argument("--max-speedup", type=ca.positive_float, default=peerclock.DEFAULT_MAX_SPEEDUP,
                   metavar="X", help=ca.default_help(
                       "fastest an aircraft's boot clock may run against this host's clock "
                       "(at least SITL's --speedup); a position stamped further ahead is "
                       "rejected as time_ahead"))
    p.add_argument("--quiet", action="store_true", help="only warnings on stderr")
    p.add_argument("--signing-key", default=None, metavar="FILE", type=ca.signing_key_file,
                   help="MAVLink 2 signing on every link: 32 raw bytes or a passphrase "
                   "(default: unsigned)")
    p.set_defaults(func=_main)  # fmt: skip


def _main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s",
                        stream=sys.stderr)  # fmt: skip
    if not args.position_hz > 0:
        print("muav radar: --position-hz must be positive", file=sys.stderr)
        return 2
    scenario = load_scenario(args.scenario)
    seed = scenario.seed if args.seed is None else args.seed
    stop = stop_event()
    log.info("radar payload for %s -> %s, seed %d", ", ".join(args.vehicle), args.out_link, seed)
    key, state = None, None
    if args.signing_key:
        try:
            key, state = load_key(args.signing_key), open_state(args.signing_key, "radar")
        except SigningKeyError as exc:
            print(f"muav radar: --signing-key {exc}", file=sys.stderr)
            return 2
    watch = PayloadWatch(signing=key is not None)
    rejected: dict[str, int] = {}
    report = run(scenario, args.vehicle, args.out_link, seed, args.position_hz, args.max_gap,
                 args.max_wall, args.duration, stop, signing_key=key,
                 signing_state=state, watch=watch,
                 limits=peerclock.ClockLimits(max_speedup=args.max_speedup),
                 rejected=rejected)  # fmt: skip
    failure = watch.failure(report)
    if rejected:
        log.warning("rejected aircraft input: %s (see sim_vehicles/payload.py, Hostile input)",
                    ", ".join(f"{k} {v}" for k, v in rejected.items()))
    print(json.dumps({"aircraft": report, "failure": failure, "link_health": watch.summary(),
                      "rejected": rejected}, sort_keys=True), flush=True)  # fmt: skip
    if failure is not None:
        print(f"muav radar: {failure}", file=sys.stderr)
        return 1
    return 0
