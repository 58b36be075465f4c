"""The commander: heading set-points out, acknowledged, retried and rate-limited (sans-I/O).

Each planned aircraft gets a :class:`~muav_core.orders.HeadingSetpoint` carrying the
fleet's lateral acceleration limit (``fleet.heading_accel_mps2``). It is tracked
until the aircraft acknowledges it and sent again (at most ``max_retries`` times,
``ack_timeout_s`` of host time apart) before the aircraft is marked degraded. A
set-point is restated whenever the aircraft may have dropped it: when it rejoins
the team, and on any mode change into GUIDED (ArduPlane's heading hold does not
survive one). An aircraft that refuses a set-point because it is not in GUIDED is
asked for GUIDED. ``gcs.heading_min_interval_s`` spaces the set-points of one
aircraft on the vehicle clock: a decision inside the interval is not sent (the
aircraft keeps flying its last one). An aircraft whose autopilot steers to points rather
than headings (PX4) is sent the set-point from its latest position, holding its cruise
height in its own AMSL; before its first position fix it gets none (``unplaced``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from ground_station.team import TeamMember, TeamRegistry
from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from muav_core.mavlink.outbound import steers_to_points
from muav_core.orders import Autopilot, FlightMode, HeadingSetpoint, Order, SetMode


@dataclass(frozen=True)
class Outbound:
    """An order to send: to one aircraft (``sysid``) or to every known one (``None``), in
    the language of its ``autopilot``."""

    sysid: int | None
    order: Order
    autopilot: Autopilot = Autopilot.ARDUPILOT


_REFUSED_NOT_GUIDED = (tr.RESULT_TEMPORARILY_REJECTED, tr.RESULT_FAILED)


class Commander:
    """Set-points for the team (see the module docstring).

    Parameters
    ----------
    team : TeamRegistry
        Where each order's acknowledgement is awaited.
    accel_mps2 : float
        Lateral acceleration limit every set-point carries.
    min_interval_s : float
        Shortest vehicle time between two set-points to one aircraft (0: none).
    set_guided : bool
        Ask armed aircraft flying another mode for GUIDED.
    hold_alt_m : callable
        Height above home each aircraft holds, by sysid [m] (a set-point to an autopilot
        that steers to points carries it, as the aircraft's AMSL).
    """

    def __init__(self, team: TeamRegistry, accel_mps2: float, min_interval_s: float = 0.0,
                 set_guided: bool = True,
                 hold_alt_m: Callable[[int], float] = lambda _s: 100.0) -> None:  # fmt: skip
        self.team = team
        self.accel_mps2 = accel_mps2
        self.min_interval_s = min_interval_s
        self.set_guided = set_guided
        self.hold_alt_m = hold_alt_m
        self.sent = 0  # set-points sent (first transmissions)
        self.retries = 0
        self.rate_limited = 0  # decisions not sent (min_interval_s)
        self.unplaced = 0  # not sent: the aircraft steers to points, and its position is unknown
        self._last_s: dict[int, float] = {}

    def heading(self, ac: TeamMember, heading_rad: float,
                host_s: float | None) -> list[Outbound]:  # fmt: skip
        """Send ``heading_rad`` to ``ac`` now (and await its acknowledgement)."""
        order = HeadingSetpoint(heading_rad, self.accel_mps2)
        if steers_to_points(ac.autopilot):
            pos = ac.position
            if pos is None:
                self.unplaced += 1
                return []
            home_amsl_m = pos.alt_m - pos.relative_alt_m
            order = HeadingSetpoint(heading_rad, self.accel_mps2, lat_deg=pos.lat_deg,
                                    lon_deg=pos.lon_deg,
                                    alt_amsl_m=home_amsl_m + self.hold_alt_m(ac.sysid))  # fmt: skip
        self.team.sent(ac, order, -math.inf if host_s is None else host_s)
        ac.last_cmd_rad = heading_rad
        self.sent += 1
        return [Outbound(ac.sysid, order, ac.autopilot)]

    def plan(self, t_s: float, receiver_ids: list[int], headings_rad: list[float],
             host_s: float | None) -> tuple[dict[int, float], list[Outbound]]:  # fmt: skip
        """The set-points of a planned epoch at ``t_s``: those sent, by sysid, and the orders."""
        sent: dict[int, float] = {}
        out: list[Outbound] = []
        gap = self.min_interval_s
        for rid, c in zip(receiver_ids, headings_rad, strict=True):
            if gap > 0 and t_s - self._last_s.get(rid, -math.inf) < gap - 1e-9:
                self.rate_limited += 1
                continue
            self._last_s[rid] = t_s
            sent[rid] = c
            out += self.heading(self.team.aircraft[rid], c, host_s)
        return sent, out

    def rejoined(self, ac: TeamMember, host_s: float | None) -> list[Outbound]:
        """``ac`` is heard again after a silence: restate its set-point."""
        if ac.rejoins and ac.last_cmd_rad is not None:
            return self.heading(ac, ac.last_cmd_rad, host_s)
        return []

    def on_mode(self, ac: TeamMember, prev_mode: int | None, armed: bool,
                host_s: float | None) -> list[Outbound]:  # fmt: skip
        """A HEARTBEAT of a flying team member (its mode already recorded): ask for GUIDED,
        or restate the set-point after a mode change."""
        mode = ac.custom_mode
        guided = ac.flight_mode is FlightMode.GUIDED
        out: list[Outbound] = []
        if not guided and armed and self.set_guided:
            out.append(Outbound(ac.sysid, SetMode(FlightMode.GUIDED), ac.autopilot))
        if guided and prev_mode is not None and prev_mode != mode and ac.last_cmd_rad is not None:
            out += self.heading(ac, ac.last_cmd_rad, host_s)
        return out

    def on_ack(self, ac: TeamMember, ev: rx.CommandAckEvent) -> list[Outbound]:
        """An acknowledgement: settle what it answers; a set-point refused outside GUIDED
        asks for GUIDED (the set-point is restated on the mode change)."""
        settled = self.team.ack(ac, ev.command, ev.result)
        if (settled is not None and isinstance(settled.order, HeadingSetpoint)
                and ev.result in _REFUSED_NOT_GUIDED):  # fmt: skip
            return [Outbound(ac.sysid, SetMode(FlightMode.GUIDED), ac.autopilot)]
        return []

    def due(self, host_s: float) -> list[Outbound]:
        """Retransmissions of orders whose acknowledgement is overdue."""
        out = [Outbound(ac.sysid, p.retry(), ac.autopilot)
               for ac, p in self.team.due_retries(host_s)]  # fmt: skip
        self.retries += len(out)
        return out
