"""When a planning tick fires: three tick policies over the vehicles' time.

The ground station never takes its loop time from the host. Radar epochs
``t_k = k dt`` come from the aircraft; a policy only decides *when* the epoch
``k`` is complete enough to plan on. Each policy answers two questions:

``ready(...)``
    Asked after every inbound message and on every poll: should the oldest open
    epoch be planned now?
``drops_missing``
    Whether the aircraft that did not report before a forced tick are dropped.

:class:`LockstepTicks`
    The world waits for us, so an epoch is complete when every live aircraft
    has reported. An aircraft that has not reported after ``wait_host_s`` of host
    time (the world cannot advance without us, so vehicle time stands still)
    is dropped; it rejoins when it is heard again.
:class:`RealtimeTicks`
    Complete as above, or once the clock of every aircraft still missing from
    the epoch has passed ``t_k + grace_s`` (later measurements of ``k`` are
    stale), or once the team's clock is ``max_lag_s`` beyond that, or after
    ``wait_host_s`` of host time as a last resort. Each aircraft is judged on
    its own clock because aircraft clocks differ: SITL instances start when the
    ground station connects to each (milliseconds apart, times the speed-up) and
    drift under load; on the fastest aircraft's clock a lagging aircraft's
    radar would be stale before it was late. Missing aircraft are not dropped at a tick:
    a lost datagram is not a lost aircraft (silence decides that, see
    :class:`~ground_station.team.TeamRegistry`).
:class:`ReplayTicks`
    Never ready on its own: replay ticks exactly where the logged run ticked,
    at the first logged outbound set-point or MUAV_STEP after that epoch's
    measurements (see :mod:`ground_station.replay`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Set
from dataclasses import dataclass


@dataclass(frozen=True)
class EpochView:
    """What a tick policy sees of the oldest open epoch.

    Attributes
    ----------
    t_s : float
        The epoch's time of validity [s, vehicle clock].
    reported : set-like of int
        Sysids whose measurement of this epoch arrived (the epoch's own key
        view: a view is asked after every message, and a copy would cost a
        team's size each time).
    expected : frozenset of int
        Sysids currently live.
    vehicle_s : float
        The team's vehicle clock (latest time heard) [s].
    opened_host_s : float or None
        Host time the epoch's first measurement arrived (None in replay) [s].
    missing_clock : callable or None
        Returns the earliest own clock (latest time heard from it) among the
        expected aircraft that have not reported [s]; asked only when needed
        (it walks the team). None: nobody is missing.
    """

    t_s: float
    reported: Set[int]
    expected: frozenset[int]
    vehicle_s: float
    opened_host_s: float | None
    missing_clock: Callable[[], float] | None = None

    @property
    def missing_vehicle_s(self) -> float:
        """See ``missing_clock``; inf when nobody is missing [s]."""
        return math.inf if self.missing_clock is None else self.missing_clock()

    @property
    def complete(self) -> bool:
        """Every expected aircraft has reported."""
        # The length test first: most views are of an epoch still filling up.
        return len(self.reported) >= len(self.expected) and self.expected <= self.reported


class LockstepTicks:
    """Tick when every live aircraft reported; a host timeout drops the missing ones."""

    name = "lockstep"
    drops_missing = True

    def __init__(self, wait_host_s: float = 1.0) -> None:
        self.wait_host_s = wait_host_s

    def ready(self, ep: EpochView, host_s: float | None) -> bool:
        """Should the oldest open epoch ``ep`` be planned now?"""
        if ep.complete:
            return True
        return _waited(ep, host_s, self.wait_host_s)


def _waited(ep: EpochView, host_s: float | None, wait_host_s: float) -> bool:
    """Has epoch ``ep`` been open for ``wait_host_s`` of host time (never in replay)?"""
    return (
        host_s is not None
        and ep.opened_host_s is not None
        and host_s - ep.opened_host_s >= wait_host_s
    )


class RealtimeTicks:
    """Tick when complete, when the missing aircraft's own clocks passed ``t_k + grace_s``
    (the team's by ``max_lag_s`` at most), or on a host timeout."""

    name = "realtime"
    drops_missing = False

    def __init__(
        self, grace_s: float = 0.5, wait_host_s: float = 1.0, max_lag_s: float = 2.0
    ) -> None:
        self.grace_s = grace_s
        self.wait_host_s = wait_host_s
        self.max_lag_s = max_lag_s

    @classmethod
    def lagging(cls, max_lag_s: float) -> RealtimeTicks:
        """Waiting up to ``max_lag_s`` of vehicle time for the aircraft behind; the host-time
        last resort grows with it (``max_lag_s - 1`` s, at least 1 s: the defaults' 2 and 1),
        or a team whose clocks started apart would be forced past its lagging aircraft."""
        return cls(max_lag_s=max_lag_s, wait_host_s=max(1.0, max_lag_s - 1.0))

    def ready(self, ep: EpochView, host_s: float | None) -> bool:
        """Should the oldest open epoch ``ep`` be planned now?"""
        due = ep.t_s + self.grace_s
        if ep.complete or (
            ep.vehicle_s >= due
            and (ep.missing_vehicle_s >= due or ep.vehicle_s >= due + self.max_lag_s)
        ):
            return True
        return _waited(ep, host_s, self.wait_host_s)


class ReplayTicks:
    """Ticks only when told to (at the logged run's own tick points)."""

    name = "replay"
    drops_missing = False

    def ready(self, ep: EpochView, host_s: float | None) -> bool:
        """Should the oldest open epoch ``ep`` be planned now?"""
        return False


Ticks = LockstepTicks | RealtimeTicks | ReplayTicks


def next_deadline(ticks: Ticks, opened_host_s: float | None) -> float:
    """Host time at which ``ticks`` forces the open epoch (inf when never)."""
    wait = getattr(ticks, "wait_host_s", None)
    if wait is None or opened_host_s is None:
        return math.inf
    return opened_host_s + float(wait)
