"""The ground station's protocol core: ingest -> estimate -> plan -> command.

Sans-I/O in the manner of aioquic: :class:`GroundStation` is fed decoded MAVLink
messages with :meth:`~GroundStation.receive` and asked for due work with
:meth:`~GroundStation.poll`; both return the orders to send (:class:`Outbound`
items of :mod:`muav_core.orders`, which :func:`muav_core.mavlink.outbound.encode`
puts on the wire), and what happened meanwhile (a planned step, a change of the
tick policy or of the bring-up) is queued for :meth:`~GroundStation.happenings`.
Each received message is translated once, on entry, into a domain event
(:func:`muav_core.mavlink.events.event_from_msg`) and dispatched by its type
(:data:`GroundStation.HANDLERS`). It never reads a clock. The vehicles' clock
(radar times of validity, SYSTEM_TIME, telemetry boot times) is the loop time; the
host time ``host_s`` that the real-time adapter passes in only paces
retransmissions, heartbeats and the last-resort timeouts of
:mod:`ground_station.ticks`, and is ``None`` in replay.

The jobs are split: :mod:`ground_station.trust` admits systems and judges times,
:mod:`ground_station.epochs` holds measurements until their tick (and screens late
and repeated ones), :mod:`ground_station.bringup` brings aircraft up from the ground,
:mod:`ground_station.commander` sends, retries and rate-limits set-points, and
:mod:`ground_station.team` keeps who is flying.

A planning tick for the epoch ``t_k`` (fired by the tick policy):

1. the epoch's scans -- every detection held, ordered by sysid and each receiver's in
   scan order, as ``muav simulate`` hands them over -- go to
   :func:`muav_core.simulate.decide` -- the very step ``muav simulate`` runs --
   which predicts the track to ``t_k``, applies them (each carries its
   receiver's own state at ``t_k``; several of one receiver are associated by PDA)
   and plans. A receiver's empty scan (a missed detection) completes its part of the
   epoch with no detection to apply;
2. each planned aircraft gets a heading set-point (:class:`ground_station.commander.Commander`);
3. in lockstep, every live aircraft then gets a :class:`~muav_core.orders.Step` for
   ``t_k``: the world may advance to ``t_{k+1}``.

An aircraft that goes silent is left out of planning (the rest keep flying their
plan) and rejoins when it is heard again.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ground_station.bringup import Bringup
from ground_station.commander import Commander, Outbound
from ground_station.epochs import Epoch, EpochBook, Verdict
from ground_station.health import RunHealth
from ground_station.px4bringup import Px4Bringup
from ground_station.snapshot import Counters, MemberView, ScanTally, Snapshot
from ground_station.team import Reach, TeamMember, TeamRegistry
from ground_station.ticks import EpochView, LockstepTicks, RealtimeTicks, Ticks, next_deadline
from ground_station.trust import STALL_S, TimeGuard, TrustGate
from muav_core.config import Scenario
from muav_core.mavlink import events as rx
from muav_core.mavlink import px4
from muav_core.mavlink import translate as tr
from muav_core.mavlink.outbound import autopilot_of
from muav_core.orders import GCS_HEARTBEAT, Autopilot, Order, Step, TickMark
from muav_core.report import StepRecord
from muav_core.simulate import Decision, decide, first_per_receiver, initial_commands, record_of
from muav_core.trackmanager import TrackManager, describe
from muav_core.types import RadarMeasurement
from muav_core.world import Truth

Message = Any

__all__ = ["GroundStation", "Outbound", "Planned", "RunOptions"]

_ALIVE_ONLY: frozenset[type] = frozenset({
    rx.UndecodedEvent, rx.AttitudeEvent, rx.HudEvent, rx.OtherEvent,
    # read by a bring-up only, and an aircraft on this path has none running:
    rx.SysStatusEvent, rx.StatusTextEvent, rx.MissionRequestEvent, rx.MissionAckEvent,
})  # fmt: skip
"""Events of which the station reads only who sent them, once that aircraft flies in the team."""


@dataclass(frozen=True)
class RunOptions:
    """What one run asks of the station (the command line's choices).

    The station's own settings are the scenario's ``[gcs]`` table
    (:class:`~muav_core.config.GcsConfig`).

    Attributes
    ----------
    planner, cost : str
        Names as in ``muav simulate``.
    seed : int
        Seed of the tracker's prior (and of the truth used for error figures).
    gcs_sysid : int
        The station's own MAVLink system id.
    expect_scenario_team : bool
        Until first heard (or given up by a timeout), the aircraft the scenario
        describes (sysids 1..N) count as expected at every epoch, so the first tick
        does not fire on whichever aircraft spoke first.
    announce : bool
        Send HEARTBEATs before any aircraft is heard: needed on ``udpout`` links
        to aircraft that listen (``--vehicle``), which learn where we are from
        our first packet.
    """

    planner: str = "ml"
    cost: str = "trace"
    seed: int = 0
    gcs_sysid: int = tr.GCS_SYSID
    expect_scenario_team: bool = True
    announce: bool = False


HEARTBEAT_PERIOD_S = 1.0
"""GCS HEARTBEAT period, on the vehicle clock and on the host clock, whichever comes
first (at 10x speed-up an aircraft's 5 s failsafe is 0.5 s of wall time)."""


@dataclass(frozen=True)
class Planned:
    """A planning tick happened: epoch ``k``; ``record`` is None when nothing was planned."""

    k: int
    record: StepRecord | None


@dataclass(frozen=True)
class TicksChosen:
    """The tick policy was chosen from the first radar: ``name`` (lockstep or realtime)."""

    name: str


@dataclass(frozen=True)
class BringingUp:
    """Some aircraft's bring-up began (``active``) or the last one running ended."""

    active: bool


Happening = Planned | TicksChosen | BringingUp


class GroundStation:
    """The ground station's state machine (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        dt, planner options, wind, the fleet's heading acceleration and, for the
        aircraft it describes (sysid i + 1 is ``vehicles[i]``), the initial
        headings that stand for "previous command" before the first decision.
    config : RunOptions
    ticks : Ticks or None
        When to plan an epoch. None follows the aircraft: lockstep when their radar
        messages carry the LOCKSTEP flag, realtime otherwise.
    truth : Truth or None
        For error figures only (emulated runs); None writes NaN truth columns.
    """

    def __init__(
        self,
        scenario: Scenario,
        config: RunOptions,
        ticks: Ticks | None = None,
        truth: Truth | None = None,
    ) -> None:
        self.scenario = scenario
        self.config = config
        self.ticks: Ticks | None = ticks
        self.truth = truth
        g = scenario.gcs
        self.team = TeamRegistry(
            silent_after_s=g.silent_after_s,
            host_silent_after_s=g.host_silent_after_s,
            ack_timeout_s=g.ack_timeout_s,
            max_retries=g.max_retries,
            gcs_sysid=config.gcs_sysid,
        )
        self.commander = Commander(self.team, float(scenario.fleet.heading_accel_mps2),
                                   g.heading_min_interval_s, hold_alt_m=self._cruise_alt_m)
        self.epochs = EpochBook(scenario.dt_s)
        self.track = TrackManager(scenario, config.seed)  # initiation, hypotheses, status
        self.prev_cmd: dict[int, float] = initial_commands(scenario)
        self.records: list[StepRecord] = []
        self.decisions: list[tuple[int, dict[int, float]]] = []  # (k, {sysid: cmd_rad})
        self.counters = Counters()
        self.scan_tally = ScanTally()  # the scan counters per receiver (the live page's)
        self.simulated = True  # every radar so far says it was synthesised from a truth
        self.not_aircraft: set[int] = set()  # systems that announced themselves as a GCS
        self._happened: list[Happening] = []
        self._last_hb_vehicle_s = -math.inf
        self._last_hb_host_s = -math.inf
        self._next_silence_check_s = -math.inf
        self._hb_pending = True
        self.last_planner_ms = math.nan
        self.bringups: dict[int, Bringup] = {}  # aircraft first heard disarmed (bringup.py)
        self._unready: set[int] = set()  # of those, the ones not ready (yet, or failed)
        self.reach = Reach(scenario, g.retry_s)  # each aircraft's turn limit
        self.health = RunHealth(drift_warn_s=g.drift_warn_s,
                                stale_warn_fraction=g.max_stale_fraction)  # fmt: skip
        self._expected_key: tuple[int, int, int] | None = None
        self._expected_ids: frozenset[int] = frozenset()
        # Forged and implausible input (ground_station/trust.py, docs/reliability.md).
        self.trust = TrustGate(frozenset(range(1, scenario.n_vehicles + 1)) | frozenset(g.sysids),
                               g.trust_after_s)  # fmt: skip
        self.times = TimeGuard(g.max_speedup, radar_lag_s=max(3.0 * scenario.dt_s, 2.0))
        self.gcs_claims = 0  # GCS HEARTBEATs in the name of a trusted aircraft (ignored)
        self._lockstep_seen = False  # an accepted radar said the world runs in lockstep
        self._release_host_s: float | None = None  # host time of the latest Step release

    # ------------------------------------------------------------------ ingest
    def receive(self, msg: Message, route: object = None, host_s: float | None = None) -> list[
        Outbound
    ]:
        """Ingest one decoded message from an aircraft; returns what to send now.

        The message is translated once, here (:func:`~muav_core.mavlink.events.event_from_msg`);
        everything after reads the event.
        """
        return self.on_event(rx.event_from_msg(msg), route, host_s)

    def happenings(self) -> list[Happening]:
        """What happened since the last call (planned steps, policy and bring-up changes)."""
        out, self._happened = self._happened, []
        return out

    def on_event(self, ev: rx.Event, route: object = None, host_s: float | None = None) -> list[
        Outbound
    ]:
        """Ingest one received event (see :meth:`receive`); returns what to send now."""
        sysid = ev.sysid
        if sysid == self.config.gcs_sysid or sysid in self.not_aircraft:
            return []
        if sysid not in self.trust.trusted and not self._admit(ev, host_s):
            return []
        if self._release_host_s is None and host_s is not None:
            self._release_host_s = host_s  # a lockstep world waits from here
        raw = ev.frames if isinstance(ev, rx.UndecodedEvent) else 0
        if type(ev) in _ALIVE_ONLY:  # one lookup: this runs for most telemetry
            ac = self.team.aircraft.get(sysid)
            if ac is not None and ac.live and self.ready(sysid):
                # Telemetry the station does not read (the undecoded frames of a held
                # datagram among it) from a flying team member: only evidence that it is
                # alive. It moves no clock, so the silence check and the epochs have
                # nothing new to see: the full path below would do the same.
                n = raw or 1
                self.counters.received += n
                self.team.heard(sysid, route, -math.inf if host_s is None else host_s, n)
                ticked = self._tick_ready(host_s) if self.epochs.open else []
                return ticked + self._heartbeat_due(host_s)
        if isinstance(ev, rx.HeartbeatEvent) and ev.is_gcs:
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
            out.append(Outbound(sysid, GCS_HEARTBEAT))
        if not was_live:
            out += self.commander.rejoined(ac, host_s)
        out += self._bringup(ac, ev, host_s)
        out += self._to(sysid, self.reach.on_event(ev, host_s))
        handler = self.HANDLERS.get(type(ev))
        if handler is not None:
            out += handler(self, ac, ev, host_s)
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

    def _admit(self, ev: rx.Event, host_s: float | None) -> bool:
        """A system not (yet) trusted: may its event go on?"""
        if isinstance(ev, rx.HeartbeatEvent) and ev.is_gcs:
            # Another ground station (or MAVProxy) on the link: never a team member.
            self.not_aircraft.add(ev.sysid)  # at most 256 sysids
            return False
        if not self.trust.admit(ev, host_s):
            if isinstance(ev, rx.MalformedEvent) and ev.msg_type == "MUAV_RADAR_MEASUREMENT":
                self.counters.bad_radar += 1  # bad input is counted whoever sent it
            return False  # unknown: counted, never greeted, commanded or planned on
        return True

    # -- handlers, by event type (HANDLERS)
    def _on_malformed(self, ac: TeamMember, ev: rx.MalformedEvent,
                      host_s: float | None) -> list[Outbound]:  # fmt: skip
        if ev.msg_type == "MUAV_RADAR_MEASUREMENT":
            self._count_radar(ac)
            self.counters.bad_radar += 1
        return []

    def _on_heartbeat(self, ac: TeamMember, hb: rx.HeartbeatEvent,
                      host_s: float | None) -> list[Outbound]:  # fmt: skip
        if not hb.is_autopilot:  # a payload's own HEARTBEAT
            return []
        prev_mode = ac.custom_mode
        if prev_mode is None and hb.compid == tr.COMP_ID_AUTOPILOT:
            ac.autopilot = autopilot_of(hb)  # what it speaks, from its first HEARTBEAT
        self.team.heartbeat(ac, hb.custom_mode, hb.armed)
        if not self.ready(ac.sysid):
            return []  # its bring-up sets the modes
        return self.commander.on_mode(ac, prev_mode, hb.armed, host_s)

    def _on_ack(self, ac: TeamMember, ev: rx.CommandAckEvent,
                host_s: float | None) -> list[Outbound]:  # fmt: skip
        return self.commander.on_ack(ac, ev)

    def _on_timesync(self, ac: TeamMember, ev: rx.TimesyncEvent,
                     host_s: float | None) -> list[Outbound]:  # fmt: skip
        self.times.probe(ac.sysid, ev.reported_s, host_s)  # moves nothing: only judged
        return []

    HANDLERS: dict[type, Callable[[GroundStation, TeamMember, Any, float | None],
                                  list[Outbound]]] = {}  # fmt: skip
    """What each kind of event does, once its sender is admitted and heard (filled below)."""

    @property
    def bringing_up(self) -> bool:
        """Some aircraft is in its bring-up (it needs SYS_STATUS decoded)."""
        return bool(self._unready)

    def ready(self, sysid: int) -> bool:
        """May ``sysid`` be planned (and commanded)? False while its bring-up runs."""
        bu = self.bringups.get(sysid)
        return bu is None or bu.ready

    def _set_unready(self, sysid: int, unready: bool) -> None:
        was = bool(self._unready)
        if unready:
            self._unready.add(sysid)
        else:
            self._unready.discard(sysid)
        if bool(self._unready) != was:
            self._happened.append(BringingUp(bool(self._unready)))

    def _bringup(self, ac: TeamMember, ev: rx.Event, host_s: float | None) -> list[Outbound]:
        """Start (first HEARTBEAT disarmed) or drive an aircraft's bring-up."""
        bu = self.bringups.get(ac.sysid)
        if bu is None:
            if not self.scenario.gcs.bringup or not isinstance(ev, rx.HeartbeatEvent):
                return []
            if not ev.is_autopilot or ev.armed or ac.custom_mode is not None:
                return []  # first heard armed: ready as it is (never re-launched later)
            g = self.scenario.gcs
            cruise = self._cruise_alt_m(ac.sysid)
            takeoff = g.takeoff_alt_m if g.takeoff_alt_m is not None else cruise
            kind = Px4Bringup if px4.is_px4(ev) else Bringup
            bu = self.bringups[ac.sysid] = kind(
                ac.sysid, g, takeoff, cruise, gcs_sysid=self.config.gcs_sysid,
                home=self.scenario.base.origin,
            )
            self._set_unready(ac.sysid, True)
            return self._to(ac.sysid, bu.start(host_s))
        if bu.ready:
            return []
        out = self._to(ac.sysid, bu.on_event(ev, host_s))
        if bu.ready:
            self._set_unready(ac.sysid, False)
            # It joins the plan flying its own course: "previous command" = its heading.
            self.prev_cmd.pop(ac.sysid, None)
        return out

    def _cruise_alt_m(self, sysid: int) -> float:
        """Height above home aircraft ``sysid`` flies at [m] (its scenario vehicle's)."""
        i = sysid - 1
        if 0 <= i < self.scenario.n_vehicles:
            return self.scenario.vehicles[i].alt_m
        return self.scenario.gcs.takeoff_alt_m or 100.0

    def _to(self, sysid: int, orders: list[Order]) -> list[Outbound]:
        """``orders`` addressed to team member ``sysid``, in its autopilot's language."""
        ac = self.team.aircraft.get(sysid)
        autopilot = ac.autopilot if ac is not None else Autopilot.ARDUPILOT
        return [Outbound(sysid, o, autopilot) for o in orders]

    def _lockstep_world(self, ev: rx.Event) -> bool:
        """Does the world ``ev`` comes from advance only on our Step?"""
        if isinstance(self.ticks, LockstepTicks):
            return True
        if isinstance(self.ticks, RealtimeTicks):
            return False
        if isinstance(ev, rx.RadarEvent):
            return bool(ev.flags & tr.RADAR_FLAG_LOCKSTEP)
        return self._lockstep_seen

    def _ceiling_s(self, host_s: float | None) -> float:
        """Lockstep: the latest time the world can have reached [s].

        The last released epoch + dt; a world left without its Step advances
        on its own (one epoch per ``--lockstep-timeout``), so one epoch more per
        :data:`~ground_station.trust.STALL_S` of host time since the release.
        """
        dt = self.scenario.dt_s
        last = self.epochs.last_usec
        base = last / 1e6 if last >= 0 else 0.0
        stall = 0.0
        if host_s is not None and self._release_host_s is not None:
            stall = dt * math.floor(max(host_s - self._release_host_s, 0.0) / STALL_S)
        return base + dt + stall + 1e-6

    def _on_timed(self, ac: TeamMember, ev: rx.RadarEvent | rx.PositionEvent | rx.SystemTimeEvent,
                  host_s: float | None) -> list[Outbound]:  # fmt: skip
        """Judge the time ``ev`` reports; use it (and what it confirmed) only if plausible."""
        t_s = ev.reported_s
        if isinstance(ev, rx.RadarEvent) and self.epochs.late(ev.time_usec):
            return self._radar(ac, ev, host_s)  # stale or a duplicate: counted, moves nothing
        ceiling: float | None = None
        rate_host_s = host_s
        if self._lockstep_world(ev):
            c = self._ceiling_s(host_s)
            # Before our first release (a station started while the world waits at a later
            # epoch) a time above it is judged on the host rate instead.
            if self.epochs.last_usec >= 0 or t_s <= c:
                ceiling, rate_host_s = c, None
        used = self.times.sample(ac.sysid, t_s, rate_host_s, ev, ceiling)
        if isinstance(ev, rx.RadarEvent) and not any(u is ev for u in used):
            self._count_radar(ac)  # received, its time refused (rejected_times says why)
        out = self._use(ac, ev, used, host_s, ceiling)
        if self.times.team_started:
            for sysid, items in self.times.release_held(host_s):
                other = self.team.aircraft.get(sysid)
                if other is not None:
                    out += self._use(other, None, items, host_s, ceiling)
        return out

    def _use(self, ac: TeamMember, ev: rx.Event | None, used: list[Any], host_s: float | None,
             ceiling: float | None) -> list[Outbound]:  # fmt: skip
        """Use the timed events the guard let through (``ev``: the one just received)."""
        out: list[Outbound] = []
        for item in used:
            admitted = self.times.team_admits(ac.sysid, item.reported_s, host_s, ceiling)
            if isinstance(item, rx.RadarEvent):
                if admitted:
                    out += self._radar(ac, item, host_s, count=item is ev)
                elif item is ev:
                    self._count_radar(ac)
            elif admitted:
                self.team.timed(ac, item.reported_s)
                if isinstance(item, rx.PositionEvent) and item.compid == tr.COMP_ID_AUTOPILOT:
                    if item.has_fix:
                        ac.position = item  # where a set-point to a point starts from
                    if host_s is not None and not self._lockstep_seen:  # drift: real time only
                        self.health.observe(ac.sysid, item.time_boot_s, host_s)
        return out

    def _count_radar(self, ac: TeamMember) -> None:
        """One radar message received from ``ac`` (whatever becomes of it)."""
        self.counters.radar += 1
        ac.radar += 1

    def _radar(self, ac: TeamMember, ev: rx.RadarEvent, host_s: float | None,
               count: bool = True) -> list[Outbound]:  # fmt: skip
        if count:  # False: held when it arrived (counted then), used now
            self._count_radar(ac)
        m = ev.meas
        lockstep = bool(ev.flags & tr.RADAR_FLAG_LOCKSTEP)
        if lockstep:
            self._lockstep_seen = True
        self.health.radar(ac.sysid, m.t_s)
        if not ev.flags & tr.RADAR_FLAG_SIMULATED:
            self.simulated = False
        if self.ticks is None:
            self.ticks = (LockstepTicks() if lockstep
                          else RealtimeTicks.lagging(self.scenario.gcs.max_clock_lag_s))
            self._happened.append(TicksChosen(self.ticks.name))
        self.team.timed(ac, m.t_s)
        payload_first = (
            self.scenario.gcs.bringup and ev.compid != 1 and ac.custom_mode is None
        )
        if payload_first or not self.ready(ac.sysid):
            # Still on its way up, or a radar payload heard before its autopilot: only the
            # autopilot's HEARTBEAT says whether the aircraft needs a bring-up first, and a
            # set-point sent to an aircraft on the ground would race that bring-up.
            self.counters.not_ready += 1
            # No epoch is planned on it, but a lockstep world waits for its Step: release it.
            up = lockstep and ac.sysid in self._unready and ac.live
            return [Outbound(ac.sysid, Step(ev.time_usec, 0))] if up else []
        verdict = self.epochs.add(m, ev.time_usec, lockstep, host_s, ev.scan_size,
                                  ev.scan_index)  # fmt: skip
        if verdict is Verdict.STALE:
            self.counters.stale += 1  # its epoch (or a later one) was already planned
        elif verdict is Verdict.DUPLICATE:
            self.counters.duplicates += 1
        elif verdict is Verdict.INCONSISTENT:
            self.counters.inconsistent_scans += 1
        return []

    # ------------------------------------------------------------------ timers
    def poll(self, host_s: float | None) -> list[Outbound]:
        """Due work on the host clock: retries, silence, forced ticks, heartbeats."""
        out: list[Outbound] = []
        if host_s is not None:
            out += self.commander.due(host_s)
        for sysid in sorted(self._unready):  # a ready one has nothing due
            bu = self.bringups[sysid]
            out += self._to(sysid, bu.poll(host_s))
            if bu.ready:
                self._set_unready(sysid, False)
        out += [o for sysid, m in self.reach.poll(host_s) for o in self._to(sysid, [m])]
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
            d = min(d, self._last_hb_host_s + HEARTBEAT_PERIOD_S)
        ep = self.epochs.oldest()
        if ep is not None and self.ticks is not None:
            d = min(d, next_deadline(self.ticks, ep.opened_host_s))
        return d

    def _heartbeat_due(self, host_s: float | None) -> list[Outbound]:
        by_vehicle = self.team.vehicle_s - self._last_hb_vehicle_s >= HEARTBEAT_PERIOD_S
        by_host = host_s is not None and host_s - self._last_hb_host_s >= HEARTBEAT_PERIOD_S
        if not (self._hb_pending or by_vehicle or by_host):
            return []
        if not self.team.aircraft and not (self.config.announce and by_host):
            return []
        self._hb_pending = False
        self._last_hb_vehicle_s = self.team.vehicle_s
        if host_s is not None:
            self._last_hb_host_s = host_s
        return [Outbound(None, GCS_HEARTBEAT)]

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

    def _drop_missing(self, ep: Epoch) -> None:
        missing = sorted(self._expected() - set(ep.scans))
        self.counters.absent_scans += len(missing)  # given up below: not counted at the tick
        self.scan_tally.count({}, missing)
        for sysid in missing:
            self.team.give_up(sysid, f"no measurement at t={ep.t_s:g} s")

    def _view(self, ep: Epoch) -> EpochView:
        expected = self._expected()

        def missing_clock() -> float:
            # Each missing aircraft's own clock (one that never reported a time: the team's).
            team, team_s = self.team.aircraft, self.team.vehicle_s
            own = [
                c if (c := team[s].own_clock_s if s in team else -math.inf) > -math.inf
                else team_s
                for s in expected
                if s not in ep.complete_ids
            ]  # fmt: skip
            return min(own) if own else math.inf

        return EpochView(
            t_s=ep.t_s,
            reported=ep.complete_ids,
            expected=expected,
            vehicle_s=self.team.vehicle_s,
            opened_host_s=ep.opened_host_s,
            missing_clock=missing_clock,
        )

    def _tick_ready(self, host_s: float | None) -> list[Outbound]:
        out: list[Outbound] = []
        while self.epochs.open and self.ticks is not None:
            ep = self.epochs.oldest()
            assert ep is not None
            view = self._view(ep)
            if not self.ticks.ready(view, host_s):
                break
            if not view.complete and self.ticks.drops_missing:
                self._drop_missing(ep)
            out += self._tick(ep, host_s)
        return out

    def force_tick(self, host_s: float | None = None) -> list[Outbound]:
        """Plan the oldest open epoch now, whatever the tick policy says (replay).

        A lockstep epoch is only ever forced by the timeout that drops the
        aircraft missing from it, so those are dropped here too.
        """
        ep = self.epochs.oldest()
        if ep is None:
            return []
        if ep.lockstep:
            self._drop_missing(ep)
        return self._tick(ep, host_s)

    @property
    def open_epochs(self) -> int:
        """Epochs with measurements awaiting their tick."""
        return len(self.epochs.open)

    @property
    def oldest_open_k(self) -> int:
        """Index of the oldest epoch awaiting its tick (-1 when none)."""
        return self.epochs.oldest_k

    @property
    def last_planned_k(self) -> int:
        """Index of the latest epoch planned (-1 before the first)."""
        return self.epochs.last_planned_k

    def _prev_for(self, m: RadarMeasurement) -> float:
        prev = self.prev_cmd.get(m.receiver_id)
        if prev is None:
            # An aircraft the scenario does not describe: its current heading (u - w).
            w = self.scenario.wind
            prev = math.atan2(m.rx_ve_mps - w.ve_mps, m.rx_vn_mps - w.vn_mps)
            self.prev_cmd[m.receiver_id] = prev
        return prev

    def _tick(self, ep: Epoch, host_s: float | None) -> list[Outbound]:
        c = self.counters
        c.stale += self.epochs.close(ep)
        for sc in ep.scans.values():
            c.empty_scans += sc.size == 0
            c.incomplete_scans += sc.missing > 0
            c.lost_scan_parts += sc.missing
        c.absent_scans += len(self._expected() - set(ep.scans))
        self.scan_tally.count(ep.scans, self._expected() - set(ep.scans))
        meas = ep.detections()
        prev = {m.receiver_id: self._prev_for(m) for m in meas}
        self.counters.steps += 1
        # Realtime: the tick's mark first, so that the log shows where it ticked (a lockstep
        # tick's MUAV_STEPs show it already).
        out: list[Outbound] = [] if ep.lockstep else [Outbound(None, TickMark(ep.usec))]
        # Scans that are all empty still reach the track manager (as in process): no update.
        incomplete = frozenset(sid for sid, sc in ep.scans.items() if sc.missing)
        d = self._decide(meas, prev, incomplete) if ep.scans else None
        if d is not None:
            rep = d.report
            self.counters.track_initiations += int(d.track.initiated)
            if not rep.applied and rep.rejected and all(why == "gate" for _r, why in rep.rejected):
                self.counters.gate_lost_epochs += 1
        record: StepRecord | None = None
        if d is None or d.team.n == 0:
            self.counters.unplanned_steps += 1
        else:
            planned = set(d.team.receiver_ids)
            used = first_per_receiver(m for m in meas if m.receiver_id in planned)
            truth_x = (
                self.truth.at(ep.t_s)
                if self.truth is not None and self.simulated
                else np.full(4, math.nan)
            )
            record = record_of(d, truth_x, used)
            self.records.append(record)
            self.last_planner_ms = d.planner_ms
            cmds, sent = self.commander.plan(ep.t_s, list(d.team.receiver_ids),
                                             d.result.cmd_rad.tolist(), host_s)  # fmt: skip
            self.prev_cmd.update(cmds)
            out += sent
            self.decisions.append((ep.k, cmds))
        if ep.lockstep:
            if host_s is not None:
                self._release_host_s = host_s
            n_by_id = {rid: 1 for rid in (d.team.receiver_ids if d is not None else ())}
            for sysid in self.team.live_ids():
                out.append(Outbound(sysid, Step(ep.usec, n_by_id.get(sysid, 0))))
        self._happened.append(Planned(ep.k, record))
        return out

    def _decide(self, meas: list[RadarMeasurement], prev: dict[int, float],
                incomplete: frozenset[int] = frozenset()) -> Decision:  # fmt: skip
        cfg = self.config
        return decide(self.track, meas, prev, cfg.planner, cfg.cost, self.scenario,
                      self.reach.turn_limits(), incomplete)  # fmt: skip

    def adopt_track(self, other: GroundStation) -> None:
        """Continue ``other``'s track: its hypotheses, previous commands and planned epochs.

        A ground station restarted after a crash (``muav gcs --resume TLOG``) replays the
        dead one's tlog into ``other`` and carries on from its estimate, instead of a
        prior drawn at t = 0 that, predicted to the present, the gates may never accept.
        """
        self.track = other.track
        self.prev_cmd = dict(other.prev_cmd)
        self.epochs.continue_from(other.epochs)

    # ------------------------------------------------------------------ reporting
    def snapshot(self) -> Snapshot:
        """The station's state now (the status line, the summary and the live page read it)."""
        c = self.counters
        cm = self.commander
        counters = {**vars(c), "commands": cm.sent, "retries": cm.retries,
                    "rate_limited": cm.rate_limited}  # fmt: skip
        rows = []
        for sysid in sorted(self.team.aircraft):
            a = self.team.aircraft[sysid]
            bu = self.bringups.get(sysid)
            rows.append(MemberView(
                sysid=sysid, live=a.live, mode=a.mode_name, armed=a.armed,
                phase=bu.phase.value if bu is not None else None, degraded=a.degraded,
                route=a.route, packets=a.packets, radar=a.radar, drops=a.drops,
                rejoins=a.rejoins, retries=a.retries,
            ))  # fmt: skip
        est = self.track.estimate
        return Snapshot(
            vehicle_s=self.team.vehicle_s,
            counters=counters,
            aircraft=tuple(rows),
            team_text=self.team.status(),
            track_text=describe(self.track),
            trace_p_m2=float(np.trace(est.P)) if est is not None else math.nan,
            planner_ms=self.last_planner_ms,
            ticks=self.ticks.name if self.ticks is not None else None,
            records=len(self.records),
            rejected=self.rejected(),
            scans=self.scan_tally.rows(),
        )

    def status_line(self, snap: Snapshot | None = None) -> str:
        """One line: vehicle time, aircraft and link health, track status, trace P, planner time."""
        s = self.snapshot() if snap is None else snap
        c = s.counters
        v = s.vehicle_s
        t = f"{v:7.1f}s" if math.isfinite(v) else "      -"
        return (
            f"t={t} step={c['steps']:5d} | {s.team_text or 'waiting for aircraft'} | "
            f"{s.track_text} | trP={s.trace_p_m2:9.2f} | plan {s.planner_ms:6.3f} ms | "
            f"rx {c['received']} cmd {c['commands']} retry {c['retries']} stale {c['stale']}"
        )

    def forged_summary(self) -> dict[str, Any]:
        """What ``summary.json`` says of forged and implausible input (docs/reliability.md)."""
        return {"rejected_times": self.times.summary(), "unknown_systems": self.trust.summary(),
                "time_repeats": self.times.repeats,
                "reboots": {str(s): n for s, n in sorted(self.times.reboots.items())},
                "gcs_heartbeats_from_aircraft": self.gcs_claims}

    def scan_summary(self) -> dict[str, int]:
        """Missed detections against lost packets, over the planned epochs.

        ``empty_scans``: a receiver said it detected nothing, neither the target nor a false
        alarm (a missed detection); ``incomplete_scans`` (``lost_scan_parts`` of them)
        and ``absent_scans``: a scan lost in part or whole on the link;
        ``inconsistent_scans``: parts whose ``scan_size`` contradicted their scan's.
        """
        c = self.counters
        return {"empty_scans": c.empty_scans, "incomplete_scans": c.incomplete_scans,
                "lost_scan_parts": c.lost_scan_parts, "absent_scans": c.absent_scans,
                "inconsistent_scans": c.inconsistent_scans}

    def rejected(self) -> dict[str, int]:
        """Rejected measurements by reason (tracker's plus the loop's own)."""
        out = dict(self.track.rejected)
        out["stale"] = out.get("stale", 0) + self.counters.stale
        out["bad_wire"] = self.counters.bad_radar
        out["duplicate"] = out.get("duplicate", 0) + self.counters.duplicates
        return out


GroundStation.HANDLERS = {
    rx.PositionEvent: GroundStation._on_timed,
    rx.RadarEvent: GroundStation._on_timed,
    rx.SystemTimeEvent: GroundStation._on_timed,
    rx.MalformedEvent: GroundStation._on_malformed,
    rx.HeartbeatEvent: GroundStation._on_heartbeat,
    rx.CommandAckEvent: GroundStation._on_ack,
    rx.TimesyncEvent: GroundStation._on_timesync,
}
