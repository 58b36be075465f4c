"""The vehicle side of the wire: what an autopilot or payload hears, and how it signs.

The emulated aircraft and the radar payload (``sim_vehicles``) read typed events
only. :func:`vehicle_event_from_msg` is their one translation of a received
message: the requests a ground station sends to a vehicle (COMMAND_LONG /
COMMAND_INT, SET_MODE, MUAV_STEP, PARAM_*, MISSION_COUNT / MISSION_ITEM_INT)
become the events of this module, and every other message the event
:func:`muav_core.mavlink.events.event_from_msg` gives it (a HEARTBEAT, a
GLOBAL_POSITION_INT, a COMMAND_ACK, ...). Every event keeps the sender's system
and component id (``sysid``, ``compid``) first, as the station's events do.

Values are as received, in SI where the wire has a unit: a command keeps its
seven parameters as floats (COMMAND_INT's ``x``, ``y`` as raw integers in
param5/6 and ``z`` in param7), because ArduPilot answers a command from its
raw parameters (a NaN or an out-of-range value is an answer, not an error).
:func:`decode_heading_change` reads ``MAV_CMD_GUIDED_CHANGE_HEADING`` from
them as ArduPlane does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from muav_core.mavlink.signing import Signer
from muav_core.orders import MissionItem

Message = Any  # a pymavlink MAVLink_message (untyped for mypy)


class CommandEvent(NamedTuple):
    """A COMMAND_LONG or COMMAND_INT (``is_int``) addressed to ``target_system``.

    ``params`` are param1..param7; for COMMAND_INT, x and y as raw integers in
    param5/6 and z in param7.
    """

    sysid: int
    compid: int
    target_system: int
    target_component: int
    command: int
    params: tuple[float, float, float, float, float, float, float]
    is_int: bool


class SetModeEvent(NamedTuple):
    """A SET_MODE: ``custom_mode`` is the autopilot's mode number (ArduPlane's)."""

    sysid: int
    compid: int
    target_system: int
    base_mode: int
    custom_mode: int


class StepEvent(NamedTuple):
    """A MUAV_STEP: the ground station releases the step that starts at ``time_usec``."""

    sysid: int
    compid: int
    target_system: int
    target_component: int
    time_usec: int
    n_commands: int


class ParamSetEvent(NamedTuple):
    """A PARAM_SET: the value as a float whatever ``param_type`` (as ArduPilot reads it)."""

    sysid: int
    compid: int
    target_system: int
    target_component: int
    name: str
    value: float
    param_type: int


class ParamReadEvent(NamedTuple):
    """A PARAM_REQUEST_READ: by ``name`` when ``param_index`` is negative, else by index."""

    sysid: int
    compid: int
    target_system: int
    target_component: int
    name: str
    param_index: int


class ParamListEvent(NamedTuple):
    """A PARAM_REQUEST_LIST: every parameter, please."""

    sysid: int
    compid: int
    target_system: int
    target_component: int


class MissionCountEvent(NamedTuple):
    """A MISSION_COUNT: an upload of ``n_items`` items of ``mission_type`` starts."""

    sysid: int
    compid: int
    target_system: int
    target_component: int
    n_items: int
    mission_type: int


class MissionItemEvent(NamedTuple):
    """A MISSION_ITEM_INT of an upload, its location in degrees."""

    sysid: int
    compid: int
    target_system: int
    target_component: int
    item: tr.MissionItem


VehicleEvent = (
    CommandEvent | SetModeEvent | StepEvent | ParamSetEvent | ParamReadEvent | ParamListEvent
    | MissionCountEvent | MissionItemEvent | rx.Event
)  # fmt: skip
"""Any event a vehicle hears (what :func:`vehicle_event_from_msg` returns)."""


def _command_event(msg: Message, sysid: int, compid: int) -> VehicleEvent:
    if msg.get_type() == "COMMAND_INT":
        p567 = (float(msg.x), float(msg.y), float(msg.z))
    else:
        p567 = (float(msg.param5), float(msg.param6), float(msg.param7))
    params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4), *p567)
    return CommandEvent(sysid, compid, int(msg.target_system), int(msg.target_component),
                        int(msg.command), params, msg.get_type() == "COMMAND_INT")  # fmt: skip


def _set_mode_event(msg: Message, sysid: int, compid: int) -> VehicleEvent:
    return SetModeEvent(sysid, compid, int(msg.target_system), int(msg.base_mode),
                        int(msg.custom_mode))  # fmt: skip


def _step_event(msg: Message, sysid: int, compid: int) -> VehicleEvent:
    return StepEvent(sysid, compid, int(msg.target_system), int(msg.target_component),
                     int(msg.time_usec), int(msg.n_commands))  # fmt: skip


def _param_set_event(msg: Message, sysid: int, compid: int) -> VehicleEvent:
    return ParamSetEvent(sysid, compid, int(msg.target_system), int(msg.target_component),
                         tr.param_name(msg), float(msg.param_value),
                         int(msg.param_type))  # fmt: skip


def _param_read_event(msg: Message, sysid: int, compid: int) -> VehicleEvent:
    return ParamReadEvent(sysid, compid, int(msg.target_system), int(msg.target_component),
                          tr.param_name(msg), int(msg.param_index))  # fmt: skip


def _param_list_event(msg: Message, sysid: int, compid: int) -> VehicleEvent:
    return ParamListEvent(sysid, compid, int(msg.target_system), int(msg.target_component))


def _mission_count_event(msg: Message, sysid: int, compid: int) -> VehicleEvent:
    return MissionCountEvent(sysid, compid, int(msg.target_system), int(msg.target_component),
                             int(msg.count), int(getattr(msg, "mission_type", 0)))  # fmt: skip


def _mission_item_event(msg: Message, sysid: int, compid: int) -> VehicleEvent:
    # MISSION_ITEM_INT: degE7 to degrees.
    item = MissionItem(
        seq=int(msg.seq), command=int(msg.command), frame=int(msg.frame),
        params_1_to_4=(float(msg.param1), float(msg.param2), float(msg.param3),
                       float(msg.param4)),
        lat_deg=msg.x * 1e-7, lon_deg=msg.y * 1e-7, alt_m=float(msg.z),
        current=bool(msg.current), autocontinue=bool(msg.autocontinue),
        mission_type=int(getattr(msg, "mission_type", 0)),
    )  # fmt: skip
    return MissionItemEvent(sysid, compid, int(msg.target_system), int(msg.target_component),
                            item)  # fmt: skip


_VEHICLE_EVENT_OF: dict[str, Callable[[Message, int, int], VehicleEvent]] = {
    "COMMAND_LONG": _command_event,
    "COMMAND_INT": _command_event,
    "SET_MODE": _set_mode_event,
    "MUAV_STEP": _step_event,
    "PARAM_SET": _param_set_event,
    "PARAM_REQUEST_READ": _param_read_event,
    "PARAM_REQUEST_LIST": _param_list_event,
    "MISSION_COUNT": _mission_count_event,
    "MISSION_ITEM_INT": _mission_item_event,
}


def vehicle_event_from_msg(msg: Message) -> VehicleEvent:
    """The one translation of a message a vehicle receives into an event.

    Parameters
    ----------
    msg : pymavlink message
        As a link decoded it.

    Returns
    -------
    VehicleEvent
        A request to the vehicle as an event of this module; any other message
        as :func:`muav_core.mavlink.events.event_from_msg` gives it.
    """
    make = _VEHICLE_EVENT_OF.get(msg.get_type())
    if make is None:
        return rx.event_from_msg(msg)
    return make(msg, int(msg.get_srcSystem()), int(msg.get_srcComponent()))


# ----------------------------------------------------------------------------- heading


class HeadingChange(NamedTuple):
    """A ``MAV_CMD_GUIDED_CHANGE_HEADING`` read from its parameters.

    Attributes
    ----------
    heading_type : int
        0 course over ground, 1 vehicle heading, 2 cancel (``HEADING_TYPE_*``).
    heading_rad : float
        The set-point (:func:`~muav_core.mavlink.translate.decode_heading_rad`); NaN
        when ``result`` is not ACCEPTED or the type cancels.
    accel_mps2 : float
        Lateral acceleration limit (param3); ArduPlane raises values <= 0.05 to 0.05.
    result : int
        The ``MAV_RESULT`` ArduPlane gives the parameters alone (ACCEPTED or DENIED).
    reason : str
        Why it is denied ("" when accepted).
    """

    heading_type: int
    heading_rad: float
    accel_mps2: float
    result: int
    reason: str = ""


def decode_heading_change(p1: float, p2: float, p3: float) -> HeadingChange:
    """Validate and decode GUIDED_CHANGE_HEADING's param1..3 as ArduPlane does.

    ArduPlane checks param2 in [0, 360) first (for every heading type), then the
    heading type. It lets a NaN param2 through its range test; this denies NaN
    and infinities (a non-finite heading is never a heading).
    """
    if not (math.isfinite(p2) and 0.0 <= p2 < 360.0):
        return HeadingChange(-1, math.nan, math.nan, tr.RESULT_DENIED, f"bad heading {p2!r}")
    if not (math.isfinite(p1) and p1 in (0.0, 1.0, 2.0)):
        return HeadingChange(-1, math.nan, math.nan, tr.RESULT_DENIED,
                             f"bad heading type {p1!r}")  # fmt: skip
    htype = int(p1)
    if not math.isfinite(p3):
        return HeadingChange(htype, math.nan, math.nan, tr.RESULT_DENIED, "non-finite accel")
    accel = p3 if p3 > 0.05 else 0.05
    if htype == tr.HEADING_TYPE_DEFAULT:
        return HeadingChange(htype, math.nan, accel, tr.RESULT_ACCEPTED)
    return HeadingChange(htype, tr.decode_heading_rad(p2), accel, tr.RESULT_ACCEPTED)


# ----------------------------------------------------------------------------- sending


class SourcePacker:
    """Packs messages as coming from one (system, component), MAVLink 2, signed or not.

    A payload speaks for each aircraft it serves (its system id, its own
    component) on one link, so it numbers the frames of each system on their
    own (MAVLink's ``seq``, by which a receiver counts what it lost): one packer
    each.

    Parameters
    ----------
    sysid, compid : int
        The sender the frames name.
    signer : Signer, optional
        Signs every frame with its key, stamped by its (shared, increasing) clock.
    """

    def __init__(self, sysid: int, compid: int, signer: Signer | None = None) -> None:
        self._packer = tr.mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._signer = signer
        if signer is not None:
            self._packer.signing.secret_key = signer.key
            self._packer.signing.sign_outgoing = True

    def pack(self, msg: Message) -> bytes:
        """The frame of ``msg`` (the next sequence number; the next signing timestamp)."""
        if self._signer is not None:
            self._packer.signing.timestamp = self._signer.next_timestamp()
        frame = bytes(msg.pack(self._packer))
        # pymavlink advances seq in MAVLink.send, which this bypasses (the link sends).
        self._packer.seq = (self._packer.seq + 1) % 256
        return frame
