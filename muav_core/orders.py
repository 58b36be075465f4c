"""What the ground station tells its aircraft, as domain values (no wire).

The station's protocol core returns these; :func:`muav_core.mavlink.outbound.encode`
turns each into the message the aircraft's autopilot understands, once, at the
socket. Units are SI and carried in the names; an ``attempt`` is the number of
earlier transmissions of the same order (its retries carry it, as MAVLink's
``confirmation`` field does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum


class Autopilot(StrEnum):
    """The flight stacks the station speaks to (each has its own encoding of an order)."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


class FlightMode(StrEnum):
    """The modes the station asks for (each autopilot has its own number for them)."""

    GUIDED = "GUIDED"  # flies the station's heading set-points (PX4: Hold)
    TAKEOFF = "TAKEOFF"
    AUTO = "AUTO"  # runs the uploaded take-off mission


class Telemetry(StrEnum):
    """The telemetry streams the station reads."""

    POSITION = "position"  # GLOBAL_POSITION_INT
    STATUS = "status"  # SYS_STATUS (the pre-arm health bit)
    CLOCK = "clock"  # SYSTEM_TIME (the boot clock)
    ALL = "all"  # every stream an autopilot sends by default (only to stop them)


@dataclass(frozen=True, slots=True)
class HeadingSetpoint:
    """Fly ``heading_rad`` (clockwise from north), turning with at most ``accel_mps2``.

    An autopilot that steers to points rather than headings (PX4) is sent a point
    ahead on the heading from where the aircraft is: ``lat_deg``, ``lon_deg``, holding
    ``alt_amsl_m`` (the aircraft's own AMSL); NaN where the autopilot needs none.
    """

    heading_rad: float
    accel_mps2: float
    attempt: int = 0
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_amsl_m: float = math.nan


@dataclass(frozen=True, slots=True)
class SetMode:
    """Switch to ``mode``."""

    mode: FlightMode
    attempt: int = 0


@dataclass(frozen=True, slots=True)
class Arm:
    """Arm (or disarm) the motor."""

    arm: bool = True
    attempt: int = 0


@dataclass(frozen=True, slots=True)
class Takeoff:
    """Take off and climb to ``alt_amsl_m`` (the aircraft's own AMSL)."""

    alt_amsl_m: float
    attempt: int = 0


@dataclass(frozen=True, slots=True)
class ChangeAltitude:
    """Hold ``alt_rel_m`` above home, climbing at ``climb_rate_mps`` (0: the autopilot's own)."""

    alt_rel_m: float
    climb_rate_mps: float = 0.0
    attempt: int = 0


@dataclass(frozen=True, slots=True)
class MessageRate:
    """Send ``stream`` every ``interval_s`` (None: stop it; 0: the autopilot's default)."""

    stream: Telemetry
    interval_s: float | None
    attempt: int = 0


@dataclass(frozen=True, slots=True)
class DataStreams:
    """The older stream-group request (no answer): ``stream`` at ``rate_hz``, or stop it."""

    stream: Telemetry
    rate_hz: int
    start: bool = True


@dataclass(frozen=True, slots=True)
class ParamSet:
    """Set the parameter ``name`` to ``value`` (the aircraft echoes the value it took)."""

    name: str
    value: float


@dataclass(frozen=True, slots=True)
class ParamRequest:
    """Ask for the value of the parameter ``name``."""

    name: str


@dataclass(frozen=True)
class MissionItem:
    """One mission item in SI units.

    ``command`` and ``frame`` are the mission protocol's item command and frame
    (named in :mod:`muav_core.mavlink.translate`); ``lat_deg = lon_deg = 0`` means
    "where the aircraft is" (ArduPilot's reading of a zero location); ``alt_m`` is read
    in ``frame`` (relative: metres above home).
    """

    seq: int
    command: int
    frame: int
    params_1_to_4: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    current: bool = False
    autocontinue: bool = True
    mission_type: int = 0  # the mission itself (not a fence, not rally points)


@dataclass(frozen=True, slots=True)
class MissionCount:
    """Start uploading a mission of ``count`` items; the aircraft then asks for each."""

    count: int


@dataclass(frozen=True, slots=True)
class MissionUpload:
    """One requested item of the mission being uploaded."""

    item: MissionItem


@dataclass(frozen=True, slots=True)
class Step:
    """Lockstep: release the step that starts at ``time_usec`` (``n_commands`` sent for it)."""

    time_usec: int
    n_commands: int


@dataclass(frozen=True, slots=True)
class TickMark:
    """Realtime: the station planned the epoch at ``time_usec`` here (for the log only).

    Never transmitted: the runner writes it into the tlog, so that a replay ticks each
    epoch where the run did, also when the tick sent nothing (no track yet, every
    measurement gated) and a measurement that came later was stale.
    """

    time_usec: int


@dataclass(frozen=True, slots=True)
class GcsHeartbeat:
    """The ground station's HEARTBEAT (an aircraft's failsafe counts them)."""


Order = (
    HeadingSetpoint | SetMode | Arm | Takeoff | ChangeAltitude | MessageRate | DataStreams
    | ParamSet | ParamRequest | MissionCount | MissionUpload | Step | TickMark | GcsHeartbeat
)  # fmt: skip
"""Anything the station sends."""

Acked = HeadingSetpoint | SetMode | Arm | Takeoff | ChangeAltitude | MessageRate
"""Orders an aircraft answers with an acknowledgement (the others it answers otherwise)."""

ACKED_ORDERS = (HeadingSetpoint, SetMode, Arm, Takeoff, ChangeAltitude, MessageRate)


def retried(order: Acked, attempt: int) -> Acked:
    """``order`` sent again, saying it is transmission ``attempt + 1``."""
    return replace(order, attempt=attempt)

GCS_HEARTBEAT = GcsHeartbeat()
