"""Bring-up of one PX4 fixed-wing from the ground to Hold, as PX4 expects (sans-I/O).

The same interface as :class:`ground_station.bringup.Bringup` (``start``,
``on_event``, ``poll``, ``ready``, ``phase``, ``events``, ``acks``), fed every event
from its aircraft and the host time ``now`` (None in replay, which never re-sends);
every transition is caused by what the aircraft says. PX4 has no GUIDED mode and no
``TKOFF_ALT``: the station flies it in Hold (AUTO.LOITER) with reposition set-points
(:mod:`muav_core.mavlink.outbound`), and a take-off is a command with an altitude in
the aircraft's own AMSL (``docs/px4.md``, "Bring-up").

Phases
------
``STREAMS``
    ``SET_MESSAGE_INTERVAL`` for GLOBAL_POSITION_INT (``gcs.position_hz``) and
    SYS_STATUS (``gcs.status_hz``), until both are ACCEPTED (PX4 ignores
    REQUEST_DATA_STREAM: there is no fallback; three tries unanswered: ``FAILED``).
``FIX``
    Until GLOBAL_POSITION_INT carries a position: its ``alt - relative_alt`` is the
    home's AMSL in the aircraft's own frame, which the take-off altitude is given in.
``PREARM``
    Until SYS_STATUS reports the pre-arm health bit. A disarmed PX4 plane already
    reports AUTO.LOITER on the ground: its mode says nothing yet.
``TAKEOFF``
    ``MAV_CMD_NAV_TAKEOFF`` to home + ``takeoff_alt_m``, until ACCEPTED (re-sent every
    ``gcs.retry_s``; a refusal is re-tried too: PX4 refuses it until its estimator is
    ready).
``ARM``
    ``MAV_CMD_COMPONENT_ARM_DISARM`` until ACCEPTED (or a HEARTBEAT shows it armed):
    PX4 then rolls and climbs in AUTO.TAKEOFF.
``CLIMB``
    Until the aircraft is armed in Hold (PX4 switches to it itself at the take-off
    altitude) with ``relative_alt`` within ``gcs.alt_reached_m`` of the take-off
    altitude; then ``READY``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ground_station.bringup import Bringup, Phase
from muav_core.mavlink import events as rx
from muav_core.mavlink import px4
from muav_core.mavlink import translate as tr
from muav_core.orders import Arm, MessageRate, Order, Takeoff, Telemetry


@dataclass
class Px4Bringup(Bringup):
    """One PX4 aircraft's bring-up: :class:`~ground_station.bringup.Bringup`'s driving, its
    phases (a subset) and its record, PX4's requests and transitions (module docstring).

    ``home_amsl_m`` is PX4's own AMSL of its home, from its first position fix (the take-off
    altitude is given in it); ``home`` (the scenario's base) is not used: PX4 takes its home
    where it boots.
    """

    home_amsl_m: float = math.nan

    AFTER_PREARM = Phase.TAKEOFF
    TOLD = ("Preflight Fail", "Arming denied", "Takeoff", "Failsafe")

    def _streams_unanswered(self, now: float | None) -> list[Order]:
        # PX4 ignores REQUEST_DATA_STREAM: nothing to fall back on.
        self.events.append(f"no answer to SET_MESSAGE_INTERVAL after {self._tries} tries")
        return self._enter(Phase.FAILED, now)

    def _request(self, now: float | None) -> list[Order]:
        """(Re-)send the request of the current phase."""
        self._tries += 1
        self._last_sent = -math.inf if now is None else now
        p = self.phase
        if p is Phase.STREAMS:
            self._streams_accepted = 0
            return [MessageRate(Telemetry.POSITION, 1.0 / self.config.position_hz),
                    MessageRate(Telemetry.STATUS, 1.0 / self.config.status_hz)]  # fmt: skip
        if p is Phase.TAKEOFF:
            return [Takeoff(self.home_amsl_m + self.takeoff_alt_m)]
        if p is Phase.ARM:
            return [Arm(True)]
        return []

    def _on_ack(self, command: int, result: int, now: float | None) -> list[Order]:
        self.acks.append((command, result))
        p = self.phase
        ok = result == tr.RESULT_ACCEPTED
        if p is Phase.STREAMS and command == tr.CMD_SET_MESSAGE_INTERVAL:
            if ok:
                self._streams_accepted += 1  # an ACK does not say which stream it answers
                if self._streams_accepted >= 2:
                    return self._enter(Phase.FIX, now)
            else:
                self.events.append(f"SET_MESSAGE_INTERVAL refused ({result}); retrying")
            return []
        if p is Phase.TAKEOFF and command == tr.CMD_NAV_TAKEOFF:
            if ok:
                self.takeoff_method = "command"
                return self._enter(Phase.ARM, now)
            self.events.append(f"take-off refused ({result}); retrying")
            return []
        if p is Phase.ARM and command == tr.CMD_ARM_DISARM:
            if ok:
                return self._enter(Phase.CLIMB, now)
            self.events.append(f"arm refused ({result}); retrying")
        return []

    def _on_heartbeat(self, now: float | None) -> list[Order]:
        p = self.phase
        if self._armed and p in (Phase.STREAMS, Phase.FIX, Phase.PREARM):
            # Armed before we armed it: flying already (or armed by hand), ready as it is.
            self.events.append("armed before the bring-up armed it: ready as it is")
            return self._enter(Phase.READY, now)
        if p is Phase.ARM and self._armed:
            return self._enter(Phase.CLIMB, now)
        return []

    def _on_position(self, pos: rx.PositionEvent, now: float | None) -> list[Order]:
        if pos.compid != tr.COMP_ID_AUTOPILOT:
            return []
        p = self.phase
        if p is Phase.FIX and pos.has_fix:
            self.home_amsl_m = pos.alt_m - pos.relative_alt_m
            return self._enter(Phase.PREARM, now)
        reached_m = self.takeoff_alt_m - self.config.alt_reached_m
        if (p is Phase.CLIMB and self._armed and self._mode == px4.HOLD
                and pos.relative_alt_m >= reached_m):  # fmt: skip
            return self._enter(Phase.READY, now)
        return []
