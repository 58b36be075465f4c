"""The ground station's protocol core: ingest -> estimate -> plan -> command.

Sans-I/O in the manner of aioquic: :class:`GroundStation` is fed decoded MAVLink
messages with :meth:`~GroundStation.receive` and asked for due work with
:meth:`~GroundStation.poll`; both return the messages to send as
:class:`Outbound` items. Each received message is translated once, on entry,
into a domain event (:func:`muav_core.mavlink.translate.event_from_msg`): this
module, the bring-up and the team registry read events, never the wire
message. It never reads a clock. The vehicles' clock (radar
times of validity, SYSTEM_TIME, telemetry boot times) is the loop time; the host
time ``host_s`` that the real-time adapter passes in only paces retransmissions,
heartbeats and the last-resort timeouts of :mod:`ground_station.clock`, and is
``None`` in replay.

A planning tick for the epoch ``t_k`` (fired by the clock):

1. the epoch's measurements, one per live receiver, ordered by sysid, go to
   :func:`muav_core.simulate.decide` -- the very step ``muav simulate`` runs --
   which predicts the track to ``t_k``, applies them (each carries its
   receiver's own state at ``t_k``) and plans;
2. each planned aircraft gets ``MAV_CMD_GUIDED_CHANGE_HEADING`` (COMMAND_LONG,
   p1 = 1 vehicle heading, p2 degrees, p3 = ``fleet.heading_accel_mps2``), tracked
   until its COMMAND_ACK, retransmitted a bounded number of times, then the
   aircraft is marked degraded;
3. in lockstep, every live aircraft then gets ``MUAV_STEP(t_k)``: the world
   may advance to ``t_{k+1}``.

Measurements of an epoch that was already planned are stale: counted, never
applied. An aircraft that goes silent is left out of planning (the rest keep
flying their plan) and rejoins when it is heard again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ground_station.bringup import Bringup
from ground_station.clock import Clock, EpochView, LockstepClock, RealtimeClock, next_deadline
from ground_station.health import RunHealth
from ground_station.team import Aircraft, Reach, TeamRegistry
from ground_station.trust import STALL_S, TimeGuard, TrustGate
from muav_core.config import Scenario
from muav_core.mavlink import translate as tr
from muav_core.report import StepRecord
from muav_core.simulate import Decision, decide, initial_commands, record_of
from muav_core.trackmanager import TrackManager, describe
from muav_core.types import RadarMeasurement
from muav_core.world import Truth

Message = Any


_ALIVE_ONLY: frozenset[type] = frozenset({
    tr.UndecodedEvent, tr.AttitudeEvent, tr.HudEvent, tr.OtherEvent,
    # read by a bring-up only, and an aircraft on this path has none running:
    tr.SysStatusEvent, tr.StatusTextEvent, tr.MissionRequestEvent, tr.MissionAckEvent,
})  # fmt: skip
"""Events of which the station reads only who sent them, once that aircraft flies in the team."""


@dataclass(frozen=True)
class Outbound:
    """A message to send: to one aircraft (``sysid``) or to every known one (``None``)."""

    sysid: int | None
    msg: Message


@dataclass(frozen=True)
class StationConfig:
    """Ground-station settings (everything but the scenario).

    Attributes
    ----------
    planner, cost : str
        Names as in ``muav simulate``.
    seed : int
        Seed of the tracker's prior (and of the truth used for error figures).
    heartbeat_period_s : float
        GCS HEARTBEAT period, on the vehicle clock and on the host clock,
        whichever comes first (at 10x speed-up the aircraft's 5 s failsafe is
        0.5 s of wall time).
    set_guided : bool
        Send GUIDED to armed aircraft in another mode.
    expect_scenario_team : bool
        Until first heard (or given up by a clock timeout), the aircraft the
        scenario describes (sysids 1..N) count as expected at every epoch, so the
        first tick does not fire on whichever aircraft spoke first.
    announce : bool
        Send HEARTBEATs before any aircraft is heard: needed on ``udpout`` links
        to aircraft that listen (``--vehicle``), which learn where we are from
        our first packet.
    """

    planner: str = "ml"
    cost: str = "trace"
    seed: int = 0
    gcs_sysid: int = tr.GCS_SYSID
    heartbeat_period_s: float = 1.0
    silent_after_s: float = 3.0
    host_silent_after_s: float = 2.0
    ack_timeout_s: float = 0.25
    max_retries: int = 3
    set_guided: bool = True
    expect_scenario_team: bool = True
    announce: bool = False


@dataclass
class _Epoch:
    k: int
    usec: int
    t_s: float
    meas: dict[int, RadarMeasurement] = field(default_factory=dict)
    lockstep: bool = False
    opened_host_s: float | None = None


@dataclass
class Counters:
    """Traffic and rejection counts (shown in the status line and the summary)."""

    received: int = 0
    radar: int = 0
    stale: int = 0
    bad_radar: int = 0
    duplicates: int = 0
    commands: int = 0
    retries: int = 0
    steps: int = 0
    unplanned_steps: int = 0
    not_ready: int = 0  # radar from aircraft still in their bring-up (not planned on)
    rate_limited: int = 0  # heading decisions not sent (gcs.heading_min_interval_s)
    track_initiations: int = 0  # (re)initiations of the track from an epoch's measurements
    gate_lost_epochs: int = 0  # planned epochs in which the gate rejected every measurement


class GroundStation:
    """The ground station's state machine (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        dt, planner options, wind, the fleet's heading acceleration and, for the
        aircraft it describes (sysid i + 1 is ``vehicles[i]``), the initial
        headings that stand for "previous command" before the first decision.
    config : StationConfig
    clock : Clock or None
        None follows the aircraft: lockstep when their radar messages carry the
        LOCKSTEP flag, realtime otherwise.
    truth : Truth or None
        For error figures only (emulated runs); None writes NaN truth columns.
    """

    def __init__(
        self,
        scenario: Scenario,
        config: StationConfig,
        clock: Clock | None = None,
        truth: Truth | None = None,
    ) -> None:
        self.scenario = scenario
        self.config = config
        self.clock: Clock | None = clock
        self.truth = truth
        self.team = TeamRegistry(
            silent_after_s=config.silent_after_s,
            host_silent_after_s=config.host_silent_after_s,
            ack_timeout_s=config.ack_timeout_s,
            max_retries=config.max_retries,
            gcs_sysid=config.gcs_sysid,
        )
        self.track = TrackManager(scenario, config.seed)  # initiation, hypotheses, status
        self.prev_cmd: dict[int, float] = initial_commands(scenario)
        self.records: list[StepRecord] = []
        self.decisions: list[tuple[int, dict[int, float]]] = []  # (k, {sysid: cmd_rad})
        self.counters = Counters()
        self.simulated = True  # every radar so far says it was synthesised from a truth
        self.not_aircraft: set[int] = set()  # systems that announced themselves as a GCS
        # Open epochs keyed by their exact time of validity (us): one tracker update
        # takes measurements of one instant, whatever grid the senders keep.
        self._open: dict[int, _Epoch] = {}
        self._last_usec = -1
        self._planned: dict[int, frozenset[int]] = {}
        self._last_hb_vehicle_s = -math.inf
        self._last_hb_host_s = -math.inf
        self._next_silence_check_s = -math.inf
        self._hb_pending = True
        self.last_planner_ms = math.nan
        self.bringups: dict[int, Bringup] = {}  # aircraft first heard disarmed (bringup.py)
        self._unready: set[int] = set()  # of those, the ones not ready (yet, or failed)
        self.reach = Reach(scenario, scenario.gcs.retry_s)  # each aircraft's turn limit
        self.health = RunHealth(drift_warn_s=scenario.gcs.drift_warn_s,
                                        stale_warn_fraction=scenario.gcs.max_stale_fraction)
        self._expected_key: tuple[int, int, int] | None = None
        self._expected_ids: frozenset[int] = frozenset()
        self._last_heading_t_s: dict[int, float] = {}
        # Forged and implausible input (ground_station/trust.py, docs/reliability.md).
        g = scenario.gcs
        self.trust = TrustGate(frozenset(range(1, scenario.n_vehicles + 1)) | frozenset(g.sysids),
                               g.trust_after_s)  # fmt: skip
        self.times = TimeGuard(g.max_speedup, radar_lag_s=max(3.0 * scenario.dt_s, 2.0))
        self.gcs_claims = 0  # GCS HEARTBEATs in the name of a trusted aircraft (ignored)
        self._lockstep_seen = False  # an accepted radar said the world runs in lockstep
        self._release_host_s: float | None = None  # host time of the latest MUAV_STEP release

    # ------------------------------------------------------------------ ingest
    def receive(self, msg: Message, route: object = None, host_s: float | None = None) -> list[
        Outbound
    ]:
        """Ingest one decoded message from an aircraft; returns what to send now.

        The message is translated once, here (:func:`~muav_core.mavlink.translate.event_from_msg`);
        everything after reads the event.
        """
        return self.on_event(tr.event_from_msg(msg), route, host_s)

    def on_event(self, ev: tr.Event, route: object = None, host_s: float | None = None) -> list[
        Outbound
    ]:
        """Ingest one received event (see :meth:`receive`); returns what to send now."""
        sysid = ev.sysid
        if sysid == self.config.gcs_sysid or sysid in self.not_aircraft:
            return []
        if sysid not in self.trust.trusted:
            if isinstance(ev, tr.HeartbeatEvent) and ev.is_gcs:
                # Another ground station (or MAVProxy) on the link: never a team member.
                self.not_aircraft.add(sysid)  # at most 256 sysids
                return []
            if not self.trust.admit(ev, host_s):
                if isinstance(ev, tr.MalformedEvent) and ev.msg_type == "MUAV_RADAR_MEASUREMENT":
                    self.counters.bad_radar += 1  # bad input is counted whoever sent it
                return []  # unknown: counted, never greeted, commanded or planned on
        if self._release_host_s is None and host_s is not None:
            self._release_host_s = host_s  # a lockstep world waits from here
        raw = ev.frames if isinstance(ev, tr.UndecodedEvent) else 0
        if type(ev) in _ALIVE_ONLY:  # one lookup: this runs for most telemetry
            ac = self.team.aircraft.get(sysid)
            if ac is not None and ac.live and self.ready(sysid):
                # Telemetry the station does not read (undecoded frames of a fastlink.RawFrame
                # among it) from a flying team member: only evidence that it is alive. It
                # moves no clock, so the silence check and the epochs have nothing new to
                # see (the same result as the full path, for a RawFrame once per datagram
                # instead of once per frame).
                n = raw or 1
                self.counters.received += n
                self.team.heard(sysid, route, -math.inf if host_s is None else host_s, n)
                ticked = self._tick_ready(host_s) if self._open else []
                return ticked + self._heartbeat_due(host_s)
        if isinstance(ev, tr.HeartbeatEvent) and ev.is_gcs:
            # In the name of a team member: one forged packet must not take it out for good.
            self.gcs_claims += 1
            return []
        out: list[Outbound] = []
        self.counters.received += raw or 1
        known = sysid in self.team.aircraft
        was_live = known and self.team.aircraft[sysid].live
        ac = self.team.heard(sysid, route, -math.inf if host_s is None else host_s, raw or 1)
        if not known:
            # Greet a new aircraft at once: a lockstep world starts on our first HEARTBEAT.
            out.append(Outbound(sysid, tr.gcs_heartbeat_msg()))
        if not was_live and ac.rejoins and ac.last_cmd_rad is not None:
            out += self._heading(ac, ac.last_cmd_rad, host_s)  # rejoined: restate its set-point
        out += self._bringup(ac, ev, host_s)
        reads = self.reach.on_event(ev, host_s)
        if reads:
            out += [Outbound(sysid, m) for m in reads]
        # Most frequent first (10 Hz positions).
        if isinstance(ev, tr.PositionEvent | tr.RadarEvent):
            out += self._timed(ac, ev, host_s)
        elif isinstance(ev, tr.MalformedEvent):
            if ev.msg_type == "MUAV_RADAR_MEASUREMENT":
                self.counters.radar += 1
                ac.radar += 1
                self.counters.bad_radar += 1
        elif isinstance(ev, tr.HeartbeatEvent):
            if ev.is_autopilot:  # not a payload's own HEARTBEAT
                out += self._heartbeat(ac, ev, host_s)
        elif isinstance(ev, tr.CommandAckEvent):
            settled = self.team.ack(ac, ev.command, ev.result)
            if (
                ev.command == tr.CMD_GUIDED_CHANGE_HEADING
                and ev.result in (tr.RESULT_TEMPORARILY_REJECTED, tr.RESULT_FAILED)
                and settled is not None
            ):
                # Not in GUIDED: ask for it; the set-point is restated on the mode change.
                out.append(Outbound(sysid, tr.do_set_mode_command(sysid, tr.PlaneMode.GUIDED)))
        elif isinstance(ev, tr.SystemTimeEvent):
            out += self._timed(ac, ev, host_s)
        elif isinstance(ev, tr.TimesyncEvent):
            self.times.probe(sysid, ev.reported_s, host_s)  # moves nothing: only judged
        # Silence on the vehicle clock is judged as the vehicle clock advances (every
        # 0.1 s of it), so a replay of the same inbound traffic drops and readmits
        # aircraft at the same points. Before any time is heard (-inf) nobody can be silent
        # on it: no check, or a team's start-up would check on every message.
        if self.team.vehicle_s > -math.inf and self.team.vehicle_s >= self._next_silence_check_s:
            self._next_silence_check_s = self.team.vehicle_s + 0.1
            self.team.check_silence(None)
        out += self._tick_ready(host_s)
        out += self._heartbeat_due(host_s)
        return out

    @property
    def bringing_up(self) -> bool:
        """Some aircraft is in its bring-up (it needs SYS_STATUS decoded)."""
        return bool(self._unready)

    def ready(self, sysid: int) -> bool:
        """May ``sysid`` be planned (and commanded)? False while its bring-up runs."""
        bu = self.bringups.get(sysid)
        return bu is None or bu.ready

    def _bringup(self, ac: Aircraft, ev: tr.Event, host_s: float | None) -> list[Outbound]:
        """Start (first HEARTBEAT disarmed) or drive an aircraft's bring-up."""
        bu = self.bringups.get(ac.sysid)
        if bu is None:
            if not self.scenario.gcs.bringup or not isinstance(ev, tr.HeartbeatEvent):
                return []
            if not ev.is_autopilot or ev.armed or ac.custom_mode is not None:
                return []  # first heard armed: ready as it is (never re-launched later)
            g = self.scenario.gcs
            i = ac.sysid - 1
            cruise = (self.scenario.vehicles[i].alt_m if 0 <= i < self.scenario.n_vehicles
                      else g.takeoff_alt_m or 100.0)  # fmt: skip
            bu = self.bringups[ac.sysid] = Bringup(
                ac.sysid, g, g.takeoff_alt_m if g.takeoff_alt_m is not None else cruise, cruise,
                gcs_sysid=self.config.gcs_sysid, home=self.scenario.base.origin,
            )  # fmt: skip
            self._unready.add(ac.sysid)
            return [Outbound(ac.sysid, m) for m in bu.start(host_s)]
        if bu.ready:
            return []
        out = [Outbound(ac.sysid, m) for m in bu.on_event(ev, host_s)]
        if bu.ready:
            self._unready.discard(ac.sysid)
            # It joins the plan flying its own course: "previous command" = its heading.
            self.prev_cmd.pop(ac.sysid, None)
        return out

    def _lockstep_world(self, ev: tr.Event) -> bool:
        """Does the world ``ev`` comes from advance only on our MUAV_STEP?"""
        if isinstance(self.clock, LockstepClock):
            return True
        if isinstance(self.clock, RealtimeClock):
            return False
        if isinstance(ev, tr.RadarEvent):
            return bool(ev.flags & tr.RADAR_FLAG_LOCKSTEP)
        return self._lockstep_seen

    def _ceiling_s(self, host_s: float | None) -> float:
        """Lockstep: the latest time the world can have reached [s].

        The last released epoch + dt; a world left without its MUAV_STEP advances
        on its own (one epoch per ``--lockstep-timeout``), so one epoch more per
        :data:`~ground_station.trust.STALL_S` of host time since the release.
        """
        dt = self.scenario.dt_s
        base = self._last_usec / 1e6 if self._last_usec >= 0 else 0.0
        stall = 0.0
        if host_s is not None and self._release_host_s is not None:
            stall = dt * math.floor(max(host_s - self._release_host_s, 0.0) / STALL_S)
        return base + dt + stall + 1e-6

    def _timed(self, ac: Aircraft, ev: tr.RadarEvent | tr.PositionEvent | tr.SystemTimeEvent,
               host_s: float | None) -> list[Outbound]:  # fmt: skip
        """Judge the time ``ev`` reports; use it (and what it confirmed) only if plausible."""
        t_s = ev.reported_s
        if isinstance(ev, tr.RadarEvent) and 0 <= ev.time_usec <= self._last_usec:
            return self._radar(ac, ev, host_s)  # stale or a duplicate: counted, moves nothing
        ceiling: float | None = None
        rate_host_s = host_s
        if self._lockstep_world(ev):
            c = self._ceiling_s(host_s)
            # Before our first release (a station started while the world waits at a later
            # epoch) a time above it is judged on the host rate instead.
            if self._last_usec >= 0 or t_s <= c:
                ceiling, rate_host_s = c, None
        used = self.times.sample(ac.sysid, t_s, rate_host_s, ev, ceiling)
        if isinstance(ev, tr.RadarEvent) and not any(u is ev for u in used):
            self.counters.radar += 1  # received, its time refused (rejected_times says why)
            ac.radar += 1
        out = self._use(ac, ev, used, host_s, ceiling)
        if self.times.team_started:
            for sysid, items in self.times.release_held(host_s):
                other = self.team.aircraft.get(sysid)
                if other is not None:
                    out += self._use(other, None, items, host_s, ceiling)
        return out

    def _use(self, ac: Aircraft, ev: tr.Event | None, used: list[Any], host_s: float | None,
             ceiling: float | None) -> list[Outbound]:  # fmt: skip
        """Use the timed events the guard let through (``ev``: the one just received)."""
        out: list[Outbound] = []
        for item in used:
            admitted = self.times.team_admits(ac.sysid, item.reported_s, host_s, ceiling)
            if isinstance(item, tr.RadarEvent):
                if admitted:
                    out += self._radar(ac, item, host_s, count=item is ev)
                elif item is ev:
                    self.counters.radar += 1
                    ac.radar += 1
            elif admitted:
                self.team.timed(ac, item.reported_s)
                if isinstance(item, tr.PositionEvent) and host_s is not None and item.compid == 1:
                    self.health.observe(ac.sysid, item.time_boot_s, host_s)
        return out

    def _radar(self, ac: Aircraft, ev: tr.RadarEvent, host_s: float | None,
               count: bool = True) -> list[Outbound]:  # fmt: skip
        if count:  # False: held when it arrived (counted then), used now
            self.counters.radar += 1
            ac.radar += 1
        m = ev.meas
        if ev.flags & tr.RADAR_FLAG_LOCKSTEP:
            self._lockstep_seen = True
        self.health.radar(ac.sysid, m.t_s)
        flags = ev.flags
        if not flags & tr.RADAR_FLAG_SIMULATED:
            self.simulated = False
        if self.clock is None:
            self.clock = LockstepClock() if flags & tr.RADAR_FLAG_LOCKSTEP else RealtimeClock()
        self.team.timed(ac, m.t_s)
        payload_first = (
            self.scenario.gcs.bringup and ev.compid != 1 and ac.custom_mode is None
        )
        if payload_first or not self.ready(ac.sysid):
            # Still on its way up, or a radar payload heard before its autopilot: only the
            # autopilot's HEARTBEAT says whether the aircraft needs a bring-up first, and a
            # set-point sent to an aircraft on the ground would race that bring-up.
            self.counters.not_ready += 1
            return []
        usec = ev.time_usec
        if usec <= self._last_usec:
            if ac.sysid in self._planned.get(usec, ()):
                self.counters.duplicates += 1  # a copy of one already applied
            else:
                self.counters.stale += 1  # its epoch (or a later one) was already planned
            return []
        ep = self._open.get(usec)
        if ep is None:
            k = tr.usec_to_step(usec, self.scenario.dt_s)
            ep = self._open[usec] = _Epoch(k=k, usec=usec, t_s=m.t_s, opened_host_s=host_s)
        if ac.sysid in ep.meas:
            self.counters.duplicates += 1
            return []
        ep.meas[ac.sysid] = m
        ep.lockstep = ep.lockstep or bool(flags & tr.RADAR_FLAG_LOCKSTEP)
        return []

    def _heartbeat(
        self, ac: Aircraft, hb: tr.HeartbeatEvent, host_s: float | None
    ) -> list[Outbound]:
        prev_mode = ac.custom_mode
        self.team.heartbeat(ac, hb.custom_mode, hb.armed)
        out: list[Outbound] = []
        if not self.ready(ac.sysid):
            return out  # its bring-up sets the modes
        guided = hb.custom_mode == tr.PlaneMode.GUIDED
        if not guided and hb.armed and self.config.set_guided:
            out.append(Outbound(ac.sysid, tr.do_set_mode_command(ac.sysid, tr.PlaneMode.GUIDED)))
        changed = prev_mode is not None and prev_mode != hb.custom_mode
        if guided and changed and ac.last_cmd_rad is not None:
            # Any mode change drops ArduPlane's heading hold: restate the set-point.
            out += self._heading(ac, ac.last_cmd_rad, host_s)
        return out

    # ------------------------------------------------------------------ timers
    def poll(self, host_s: float | None) -> list[Outbound]:
        """Due work on the host clock: retries, silence, forced ticks, heartbeats."""
        out: list[Outbound] = []
        if host_s is not None:
            for ac, p in self.team.due_retries(host_s):
                self.counters.retries += 1
                out.append(
                    Outbound(
                        ac.sysid,
                        tr.command_long(ac.sysid, p.command, p.params, 1, p.attempts - 1),
                    )
                )
        for sysid in sorted(self._unready):  # a ready one has nothing due
            bu = self.bringups[sysid]
            out += [Outbound(sysid, m) for m in bu.poll(host_s)]
            if bu.ready:
                self._unready.discard(sysid)
        out += [Outbound(sysid, m) for sysid, m in self.reach.poll(host_s)]
        if host_s is not None and self.health.due(host_s):
            c = self.counters
            self.health.sample(host_s, c.stale, c.radar - c.not_ready - c.bad_radar)
            for sysid, ac in self.team.aircraft.items():
                if ac.live and ac.custom_mode is not None and self.ready(sysid):
                    self.health.flying(sysid, ac.own_clock_s)
        self.team.check_silence(host_s)
        out += self._tick_ready(host_s)
        out += self._heartbeat_due(host_s)
        return out

    def next_deadline(self, host_s: float) -> float:
        """Host time by which :meth:`poll` should be called next."""
        d = host_s + 0.1
        if self.team.aircraft or self.config.announce:
            d = min(d, self._last_hb_host_s + self.config.heartbeat_period_s)
        if self._open and self.clock is not None:
            d = min(d, next_deadline(self.clock, self._open[min(self._open)].opened_host_s))
        return d

    def _heartbeat_due(self, host_s: float | None) -> list[Outbound]:
        period = self.config.heartbeat_period_s
        by_vehicle = self.team.vehicle_s - self._last_hb_vehicle_s >= period
        by_host = host_s is not None and host_s - self._last_hb_host_s >= period
        if not (self._hb_pending or by_vehicle or by_host):
            return []
        if not self.team.aircraft and not (self.config.announce and by_host):
            return []
        self._hb_pending = False
        self._last_hb_vehicle_s = self.team.vehicle_s
        if host_s is not None:
            self._last_hb_host_s = host_s
        return [Outbound(None, tr.gcs_heartbeat_msg())]

    # ------------------------------------------------------------------ planning
    def _expected(self) -> frozenset[int]:
        # Asked on every message while an epoch is open (hundreds per epoch for a large
        # team), but it changes only with a link event (every liveness change appends
        # one), team membership or a bring-up becoming ready: recompute on those only.
        key = (
            len(self.team.events),
            len(self.team.aircraft),
            len(self.bringups) - len(self._unready),
        )
        if key != self._expected_key:
            ids = {s for s in self.team.live_ids() if self.ready(s)}
            if self.config.expect_scenario_team:
                ids |= set(range(1, self.scenario.n_vehicles + 1)) - set(self.team.aircraft)
            self._expected_ids = frozenset(ids)
            self._expected_key = key
        return self._expected_ids

    def _drop_missing(self, ep: _Epoch) -> None:
        for sysid in sorted(self._expected() - set(ep.meas)):
            self.team.give_up(sysid, f"no measurement at t={ep.t_s:g} s")

    def _view(self, ep: _Epoch) -> EpochView:
        expected = self._expected()

        def missing_clock() -> float:
            # Each missing aircraft's own clock (one that never reported a time: the team's).
            team, team_s = self.team.aircraft, self.team.vehicle_s
            own = [
                c if (c := team[s].own_clock_s if s in team else -math.inf) > -math.inf
                else team_s
                for s in expected
                if s not in ep.meas
            ]  # fmt: skip
            return min(own) if own else math.inf

        return EpochView(
            t_s=ep.t_s,
            reported=ep.meas.keys(),
            expected=expected,
            vehicle_s=self.team.vehicle_s,
            opened_host_s=ep.opened_host_s,
            missing_clock=missing_clock,
        )

    def _tick_ready(self, host_s: float | None) -> list[Outbound]:
        out: list[Outbound] = []
        while self._open and self.clock is not None:
            ep = self._open[min(self._open)]
            view = self._view(ep)
            if not self.clock.ready(view, host_s):
                break
            if not view.complete and self.clock.drops_missing:
                self._drop_missing(ep)
            out += self._tick(ep, host_s)
        return out

    def force_tick(self, host_s: float | None = None) -> list[Outbound]:
        """Plan the oldest open epoch now, whatever the clock says (replay).

        A lockstep epoch is only ever forced by the timeout that drops the
        aircraft missing from it, so those are dropped here too.
        """
        if not self._open:
            return []
        ep = self._open[min(self._open)]
        if ep.lockstep:
            self._drop_missing(ep)
        return self._tick(ep, host_s)

    @property
    def open_epochs(self) -> int:
        """Epochs with measurements awaiting their tick."""
        return len(self._open)

    @property
    def oldest_open_k(self) -> int:
        """Index of the oldest epoch awaiting its tick (-1 when none)."""
        return self._open[min(self._open)].k if self._open else -1

    @property
    def last_planned_k(self) -> int:
        """Index of the latest epoch planned (-1 before the first)."""
        return tr.usec_to_step(self._last_usec, self.scenario.dt_s) if self._last_usec >= 0 else -1

    def _prev_for(self, m: RadarMeasurement) -> float:
        prev = self.prev_cmd.get(m.receiver_id)
        if prev is None:
            # An aircraft the scenario does not describe: its current heading (u - w).
            w = self.scenario.wind
            prev = math.atan2(m.rx_ve_mps - w.ve_mps, m.rx_vn_mps - w.vn_mps)
            self.prev_cmd[m.receiver_id] = prev
        return prev

    def _tick(self, ep: _Epoch, host_s: float | None) -> list[Outbound]:
        del self._open[ep.usec]
        self._last_usec = max(self._last_usec, ep.usec)
        # Who was applied at the latest instants: a duplicated datagram arriving after
        # its epoch's tick is then counted as a duplicate, not as a late measurement.
        self._planned[ep.usec] = frozenset(ep.meas)
        while len(self._planned) > 32:
            del self._planned[min(self._planned)]
        # Older epochs than this one can no longer be planned: their late measurements are stale.
        for u in [u for u in self._open if u < ep.usec]:
            self.counters.stale += len(self._open.pop(u).meas)
        meas = [ep.meas[s] for s in sorted(ep.meas)]
        prev = {m.receiver_id: self._prev_for(m) for m in meas}
        self.counters.steps += 1
        out: list[Outbound] = []
        d = self._decide(meas, prev) if meas else None
        if d is not None:
            rep = d.report
            self.counters.track_initiations += int(d.track.initiated)
            if not rep.applied and rep.rejected and all(why == "gate" for _r, why in rep.rejected):
                self.counters.gate_lost_epochs += 1
        if d is None or d.team.n == 0:
            self.counters.unplanned_steps += 1
        else:
            planned = set(d.team.receiver_ids)
            used = [m for m in meas if m.receiver_id in planned]
            truth_x = (
                self.truth.at(ep.t_s)
                if self.truth is not None and self.simulated
                else np.full(4, math.nan)
            )
            self.records.append(record_of(d, truth_x, used))
            self.last_planner_ms = d.planner_ms
            cmds: dict[int, float] = {}
            min_gap_s = self.scenario.gcs.heading_min_interval_s
            cmd_list: list[float] = d.result.cmd_rad.tolist()  # Python floats, once
            for rid, c in zip(d.team.receiver_ids, cmd_list, strict=True):
                last_s = self._last_heading_t_s.get(rid, -math.inf)
                if min_gap_s > 0 and ep.t_s - last_s < min_gap_s - 1e-9:
                    self.counters.rate_limited += 1  # it keeps flying its last set-point
                    continue
                self._last_heading_t_s[rid] = ep.t_s
                self.prev_cmd[rid] = c
                cmds[rid] = c
                out += self._heading(self.team.aircraft[rid], c, host_s)
            self.decisions.append((ep.k, cmds))
        if ep.lockstep:
            usec = ep.usec
            if host_s is not None:
                self._release_host_s = host_s
            n_by_id = {rid: 1 for rid in (d.team.receiver_ids if d is not None else ())}
            for sysid in self.team.live_ids():
                out.append(Outbound(sysid, tr.step_msg(sysid, usec, n_by_id.get(sysid, 0))))
        return out

    def _decide(self, meas: list[RadarMeasurement], prev: dict[int, float]) -> Decision:
        cfg = self.config
        return decide(self.track, meas, prev, cfg.planner, cfg.cost, self.scenario,
                      self.reach.turn_limits())  # fmt: skip

    def _heading(self, ac: Aircraft, cmd_rad: float, host_s: float | None) -> list[Outbound]:
        accel = float(self.scenario.fleet.heading_accel_mps2)
        params = (
            float(tr.HEADING_TYPE_HEADING),
            tr.heading_deg_on_wire(cmd_rad),
            accel,
            0.0,
            0.0,
            0.0,
            0.0,
        )
        # What tr.heading_command_long(ac.sysid, cmd_rad, accel) sends, from the same params.
        msg = tr.command_long(ac.sysid, tr.CMD_GUIDED_CHANGE_HEADING, params)
        sent_s = -math.inf if host_s is None else host_s
        self.team.sent(ac, tr.CMD_GUIDED_CHANGE_HEADING, params, sent_s)
        ac.last_cmd_rad = cmd_rad
        self.counters.commands += 1
        return [Outbound(ac.sysid, msg)]

    def adopt_track(self, other: GroundStation) -> None:
        """Continue ``other``'s track: its hypotheses, previous commands and planned epochs.

        A ground station restarted after a crash (``muav gcs --resume TLOG``) replays the
        dead one's tlog into ``other`` and carries on from its estimate, instead of a
        prior drawn at t = 0 that, predicted to the present, the gates may never accept.
        """
        self.track = other.track
        self.prev_cmd = dict(other.prev_cmd)
        self._last_usec = max(self._last_usec, other._last_usec)

    # ------------------------------------------------------------------ reporting
    def status_line(self) -> str:
        """One line: vehicle time, aircraft and link health, track status, trace P, planner time."""
        est = self.track.estimate
        trp = float(np.trace(est.P)) if est is not None else math.nan
        c = self.counters
        v = self.team.vehicle_s
        t = f"{v:7.1f}s" if math.isfinite(v) else "      -"
        team = self.team.status() or "waiting for aircraft"
        return (
            f"t={t} step={c.steps:5d} | {team} | {self.track_text()} | "
            f"trP={trp:9.2f} | plan {self.last_planner_ms:6.3f} ms | "
            f"rx {c.received} cmd {c.commands} retry {c.retries} stale {c.stale}"
        )

    def track_text(self) -> str:
        """The track's status in a few words (:func:`muav_core.trackmanager.describe`)."""
        return describe(self.track)

    def forged_summary(self) -> dict[str, Any]:
        """What ``summary.json`` says of forged and implausible input (docs/reliability.md)."""
        return {"rejected_times": self.times.summary(), "unknown_systems": self.trust.summary(),
                "time_repeats": self.times.repeats,
                "reboots": {str(s): n for s, n in sorted(self.times.reboots.items())},
                "gcs_heartbeats_from_aircraft": self.gcs_claims}

    def rejected(self) -> dict[str, int]:
        """Rejected measurements by reason (tracker's plus the loop's own)."""
        out = dict(self.track.rejected)
        out["stale"] = out.get("stale", 0) + self.counters.stale
        out["bad_wire"] = self.counters.bad_radar
        out["duplicate"] = out.get("duplicate", 0) + self.counters.duplicates
        return out

