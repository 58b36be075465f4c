"""Per-sysid registry of the aircraft the ground station has heard: link health, mode, acks.

Sans-I/O: every method takes the times it needs. Two clocks are kept apart on
purpose:

* ``vehicle_s`` -- the vehicles' clock (times of validity, SYSTEM_TIME). Silence
  is judged on it, so an accelerated world or a replay drops and readmits
  aircraft exactly as a real-time one does.
* ``host_s`` -- the host's monotonic clock, supplied by the real-time adapter
  only. It paces retransmissions and catches a world that stopped altogether
  (no vehicle time advances when every aircraft is gone).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from ground_station.bringup import REACH_PARAMS, ParamReader
from muav_core import vehicle
from muav_core.config import Scenario
from muav_core.mavlink import events as rx
from muav_core.mavlink import px4
from muav_core.mavlink import translate as tr
from muav_core.mavlink.outbound import answered_by, flight_mode, mode_name
from muav_core.orders import ACKED_ORDERS, Acked, Autopilot, FlightMode, Order, retried
from muav_core.planners import TurnLimit
from muav_core.report import StepRecord
from muav_core.simulate import reach_summary, scenario_turn_limits


class LinkState(Enum):
    """Whether an aircraft takes part in planning."""

    LIVE = "live"
    SILENT = "silent"


@dataclass
class PendingOrder:
    """An order awaiting its acknowledgement.

    Attributes
    ----------
    order : Acked
        As first sent.
    answered_by : int
        The command number whose acknowledgement settles it
        (:func:`muav_core.mavlink.outbound.answered_by`).
    attempts : int
        Transmissions so far.
    sent_host_s : float
        Host time of the latest transmission [s].
    """

    order: Acked
    answered_by: int
    attempts: int
    sent_host_s: float

    def retry(self) -> Order:
        """The order to send again now (it says how many times it was sent before)."""
        return retried(self.order, self.attempts - 1)


@dataclass
class TeamMember:
    """What the ground station knows about one aircraft (one MAVLink system)."""

    sysid: int
    route: object = None  # adapter-defined address (socket address or link) to reach it
    state: LinkState = LinkState.LIVE
    custom_mode: int | None = None
    armed: bool = False
    last_vehicle_s: float = -math.inf
    own_clock_s: float = -math.inf  # latest time of validity it reported itself
    last_host_s: float = -math.inf
    packets: int = 0
    radar: int = 0
    drops: int = 0
    rejoins: int = 0
    degraded: bool = False
    acks: dict[int, int] = field(default_factory=dict)  # MAV_RESULT -> count
    retries: int = 0
    pending: dict[int, PendingOrder] = field(default_factory=dict)  # by answering command
    last_cmd_rad: float | None = None  # latest heading set-point sent [rad]
    autopilot: Autopilot = Autopilot.ARDUPILOT  # from its autopilot's first HEARTBEAT
    position: rx.PositionEvent | None = None  # its autopilot's latest position with a fix

    @property
    def mode_name(self) -> str:
        """The autopilot's name of the mode of the latest HEARTBEAT ("?" before one)."""
        return mode_name(self.autopilot, self.custom_mode)

    @property
    def flight_mode(self) -> FlightMode | None:
        """The latest HEARTBEAT's mode as the station's (None: none it asks for)."""
        return flight_mode(self.autopilot, self.custom_mode)

    @property
    def live(self) -> bool:
        """Takes part in planning."""
        return self.state is LinkState.LIVE


@dataclass(frozen=True)
class LinkEvent:
    """A change of an aircraft's link state, for the log and the status line."""

    sysid: int
    state: LinkState
    vehicle_s: float
    reason: str


class TeamRegistry:
    """All aircraft heard so far, keyed by MAVLink system id.

    Parameters
    ----------
    silent_after_s : float
        An aircraft whose latest timed message is this much older than the team's
        vehicle clock is dropped from planning [s of vehicle time].
    host_silent_after_s : float
        An aircraft unheard for this long on the host clock is dropped even if the
        vehicle clock stands still (the whole world stopped) [s].
    ack_timeout_s : float
        Host time to wait for a COMMAND_ACK before retransmitting [s].
    max_retries : int
        Retransmissions of one command before the aircraft is marked degraded.
    gcs_sysid : int
        Our own system id; packets from it (our own echo) are not aircraft.
    """

    def __init__(
        self,
        silent_after_s: float = 3.0,
        host_silent_after_s: float = 2.0,
        ack_timeout_s: float = 0.25,
        max_retries: int = 3,
        gcs_sysid: int = 255,
    ) -> None:
        self.silent_after_s = silent_after_s
        self.host_silent_after_s = host_silent_after_s
        self.ack_timeout_s = ack_timeout_s
        self.max_retries = max_retries
        self.gcs_sysid = gcs_sysid
        self.aircraft: dict[int, TeamMember] = {}
        self.vehicle_s = -math.inf  # the team's vehicle clock: latest time heard from anyone
        self.events: list[LinkEvent] = []

    # ------------------------------------------------------------------ ingest
    def heard(self, sysid: int, route: object, host_s: float, packets: int = 1) -> TeamMember:
        """Register ``packets`` packets from ``sysid``; readmit it if it was silent."""
        ac = self.aircraft.get(sysid)
        if ac is None:
            ac = TeamMember(sysid=sysid, route=route)
            self.aircraft[sysid] = ac
            self.events.append(LinkEvent(sysid, LinkState.LIVE, self.vehicle_s, "discovered"))
        elif ac.state is LinkState.SILENT:
            ac.state = LinkState.LIVE
            ac.rejoins += 1
            self.events.append(LinkEvent(sysid, LinkState.LIVE, self.vehicle_s, "rejoined"))
        ac.route = route
        ac.packets += packets
        # Hearing anything means alive at the team's present vehicle time.
        ac.last_vehicle_s = max(ac.last_vehicle_s, self.vehicle_s)
        ac.last_host_s = host_s
        return ac

    def timed(self, ac: TeamMember, vehicle_s: float) -> None:
        """Note a time of validity from ``ac`` on the vehicles' clock."""
        if math.isfinite(vehicle_s):
            if self.vehicle_s == -math.inf:
                # The vehicle clock starts now: whoever was heard before it was heard "now".
                for other in self.aircraft.values():
                    other.last_vehicle_s = max(other.last_vehicle_s, vehicle_s)
            ac.last_vehicle_s = max(ac.last_vehicle_s, vehicle_s)
            ac.own_clock_s = max(ac.own_clock_s, vehicle_s)
            self.vehicle_s = max(self.vehicle_s, vehicle_s)

    def heartbeat(self, ac: TeamMember, custom_mode: int, armed: bool) -> bool:
        """Record a HEARTBEAT; True when the mode changed (set-points must be re-sent)."""
        changed = ac.custom_mode is not None and ac.custom_mode != custom_mode
        ac.custom_mode = custom_mode
        ac.armed = armed
        return changed

    def ack(self, ac: TeamMember, command: int, result: int) -> PendingOrder | None:
        """Record a COMMAND_ACK; returns the order it settles, if one was pending."""
        ac.acks[result] = ac.acks.get(result, 0) + 1
        if result == tr.RESULT_IN_PROGRESS:
            return None
        pending = ac.pending.pop(command, None)
        if result == tr.RESULT_ACCEPTED:
            ac.degraded = False
        return pending

    # ------------------------------------------------------------------ commands
    def sent(self, ac: TeamMember, order: Order, host_s: float) -> None:
        """Note a first transmission of ``order`` (it supersedes one of its kind still pending)."""
        key = answered_by(order, ac.autopilot)
        if key is not None and isinstance(order, ACKED_ORDERS):
            ac.pending[key] = PendingOrder(order, key, 1, host_s)

    def due_retries(self, host_s: float) -> list[tuple[TeamMember, PendingOrder]]:
        """Commands whose ack is overdue and that still have retries left.

        Each returned command is counted as retransmitted now; commands out of
        retries are dropped and their aircraft marked degraded.
        """
        due: list[tuple[TeamMember, PendingOrder]] = []
        for ac in self.aircraft.values():
            for cmd_id, p in list(ac.pending.items()):
                if host_s - p.sent_host_s < self.ack_timeout_s:
                    continue
                if p.attempts > self.max_retries or not ac.live:
                    del ac.pending[cmd_id]
                    ac.degraded = ac.degraded or ac.live
                    continue
                p.attempts += 1
                p.sent_host_s = host_s
                ac.retries += 1
                due.append((ac, p))
        return due

    # ------------------------------------------------------------------ health
    def check_silence(self, host_s: float | None) -> list[TeamMember]:
        """Drop aircraft that went quiet; returns those dropped now."""
        dropped = []
        for ac in self.aircraft.values():
            if not ac.live:
                continue
            quiet_vehicle = self.vehicle_s - ac.last_vehicle_s > self.silent_after_s
            quiet_host = host_s is not None and host_s - ac.last_host_s > self.host_silent_after_s
            if quiet_vehicle or quiet_host:
                self.drop(ac, "silent (vehicle clock)" if quiet_vehicle else "silent (host clock)")
                dropped.append(ac)
        return dropped

    def drop(self, ac: TeamMember, reason: str) -> None:
        """Take ``ac`` out of planning until it is heard again."""
        if ac.live:
            ac.state = LinkState.SILENT
            ac.drops += 1
            ac.pending.clear()
            self.events.append(LinkEvent(ac.sysid, LinkState.SILENT, self.vehicle_s, reason))

    def give_up(self, sysid: int, reason: str) -> None:
        """Mark an aircraft silent, registering it first if it was never heard."""
        ac = self.aircraft.get(sysid)
        if ac is None:
            ac = self.aircraft[sysid] = TeamMember(sysid=sysid, state=LinkState.SILENT)
            self.events.append(LinkEvent(sysid, LinkState.SILENT, self.vehicle_s, reason))
            return
        self.drop(ac, reason)

    def live_ids(self) -> list[int]:
        """System ids currently taking part in planning, sorted."""
        return sorted(s for s, a in self.aircraft.items() if a.live)

    def status(self) -> str:
        """One short token per aircraft, e.g. ``1:GUIDED 2:silent 3:GUIDED!`` (! = degraded)."""
        parts = []
        for s in sorted(self.aircraft):
            a = self.aircraft[s]
            tag = a.mode_name if a.live else "silent"
            parts.append(f"{s}:{tag}{'!' if a.degraded else ''}")
        return " ".join(parts)


DEFAULT_ROLL_LIMIT_DEG = 65.0
"""ArduPlane's ROLL_LIMIT_DEG default [deg], for an aircraft the scenario does not describe."""


class Reach:
    """Each aircraft's turn limit for the planner, from its own parameters where it has them.

    Every autopilot heard (first HEARTBEAT of component 1) is asked for
    ``AIRSPEED_CRUISE`` and ``ROLL_LIMIT_DEG`` (:class:`~ground_station.bringup.ParamReader`).
    Once it answered, it turns at most ``min(p3, g tan(ROLL_LIMIT_DEG)) / V`` with
    p3 = ``fleet.heading_accel_mps2`` (the lateral acceleration its heading
    commands carry) and V its measured speed, never less than ``AIRSPEED_CRUISE``
    (source ``"params"``). A PX4 aircraft is asked for ``FW_AIRSPD_TRIM``/``MIN``/``MAX``
    and ``FW_R_LIM`` instead; its set-points carry no acceleration limit, so it turns at
    most ``g tan(FW_R_LIM) / V``, V never less than ``FW_AIRSPD_MIN``
    (:func:`muav_core.mavlink.px4.turn_limit`). Until then, or if it never answers, the scenario's
    vehicle of that sysid decides: bank-limited at its ``roll_limit_deg``, or
    first-order with no limit (source ``"telemetry"``: the speed is still the
    aircraft's own, from its measurements). ``planner.max_turn_deg`` applies on top.

    Parameters
    ----------
    scenario : Scenario
    retry_s : float
        Host seconds between parameter requests.
    """

    def __init__(self, scenario: Scenario, retry_s: float = 1.0) -> None:
        self.scenario = scenario
        self.retry_s = retry_s
        self.readers: dict[int, ParamReader] = {}
        self._configured = scenario_turn_limits(scenario)
        # turn_limits() is asked every epoch; it changes only with a parameter answered.
        self._limits: dict[int, TurnLimit] | None = None

    def on_event(self, ev: rx.Event, host_s: float | None) -> list[Order]:
        """Start reading an autopilot's parameters, or take its PARAM_VALUE; returns requests."""
        rd = self.readers.get(ev.sysid)
        if rd is None:
            if isinstance(ev, rx.HeartbeatEvent) and ev.is_autopilot:
                names = px4.REACH_PARAMS if px4.is_px4(ev) else REACH_PARAMS
                rd = self.readers[ev.sysid] = ParamReader(ev.sysid, self.retry_s, names)
                return rd.start(host_s)
            return []
        if isinstance(ev, rx.ParamValueEvent):
            rd.on_event(ev)
            self._limits = None
        return []

    def poll(self, host_s: float | None) -> list[tuple[int, Order]]:
        """Re-sends due, as (sysid, order)."""
        return [(s, m) for s, rd in self.readers.items() for m in rd.poll(host_s)]

    def source(self, sysid: int) -> str:
        """``"params"`` once the aircraft answered a parameter, else ``"telemetry"``."""
        rd = self.readers.get(sysid)
        return "params" if rd is not None and rd.values else "telemetry"

    def turn_limits(self) -> dict[int, TurnLimit]:
        """Turn limit by sysid for :func:`muav_core.simulate.decide` (absent = unlimited).

        The same mapping until a parameter is answered: callers must not change it.
        """
        if self._limits is not None:
            return self._limits
        out = dict(self._configured)
        accel = self.scenario.fleet.heading_accel_mps2
        vehicles = self.scenario.vehicles
        for sysid, rd in self.readers.items():
            if not rd.values:
                continue
            # What the parameters do not say comes from the scenario's vehicle (or its defaults).
            init = vehicles[sysid - 1] if 0 < sysid <= len(vehicles) else None
            eff = vehicle.BANK_TURN_EFFICIENCY if init is None else init.turn_efficiency
            if rd.names == px4.REACH_PARAMS:
                if rd.done:
                    out[sysid] = px4.turn_limit(px4.Limits.from_params(rd.values), eff)
                continue
            roll = rd.values.get(
                "ROLL_LIMIT_DEG", DEFAULT_ROLL_LIMIT_DEG if init is None else init.roll_limit_deg
            )
            cruise = max(rd.values.get("AIRSPEED_CRUISE", 0.0), 0.0)
            out[sysid] = TurnLimit(accel, roll, cruise, eff)
        self._limits = out
        return out

    def summary(self, records: Sequence[StepRecord]) -> dict[str, dict[str, Any]]:
        """What the planner used per aircraft (:func:`muav_core.simulate.reach_summary`).

        Adds ``params`` (what the aircraft answered) and, when some parameter went
        unanswered, a ``note`` saying what the planner used instead.
        """
        sources = {s: self.source(s) for s in self.readers}
        for r in records:
            for rid in r.receiver_ids:
                sources.setdefault(rid, self.source(rid))
        out = reach_summary(self.scenario, self.turn_limits(), records, sources)
        for sysid, entry in out.items():
            rd = self.readers.get(int(sysid))
            entry["params"] = dict(rd.values) if rd is not None else {}
            if rd is None or not rd.done:
                names = REACH_PARAMS if rd is None else rd.names
                missing = ", ".join(n for n in names if rd is None or n not in rd.values)
                tries = 0 if rd is None else rd.sent
                entry["note"] = (
                    f"no PARAM_VALUE for {missing} after {tries} request(s): speed from "
                    "telemetry, turn limit from the scenario"
                )
        return out
