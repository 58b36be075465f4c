"""The ``arduplane`` profile: an emulated aircraft that starts like ArduPlane SITL.

:func:`make_aircraft` builds the aircraft of ``fleet.profile``: for ``"guided"``
a :class:`sim_vehicles.aircraft.Aircraft`, for ``"arduplane"`` an
:class:`ArduPlaneAircraft`; ``"arduplane-notakeoff"`` builds the
same aircraft without TAKEOFF mode (an ArduPlane build or vehicle that lacks it),
which must take off with a NAV_TAKEOFF mission in AUTO. It answers every step a
ground station takes to get it flying, refusals included, as ArduPlane SITL does
(where its constants come from: ``docs/emulation.md``). The model never reads a
clock: every time is the vehicle-clock ``t_s`` the world passes in (``t = 0`` is
boot).

Start-up
--------
* On the ground at its scenario position, disarmed, in MANUAL, airspeed 0,
  height 0; the wind does not move a parked aircraft.
* Streams: HEARTBEAT, SYSTEM_TIME, SYS_STATUS, GLOBAL_POSITION_INT, ATTITUDE,
  VFR_HUD at 1 Hz (ArduPlane's MAV1_* defaults, whatever ``fleet.telemetry_hz``
  says); ``SET_MESSAGE_INTERVAL`` changes them (ACCEPTED).
* No position until :data:`FIX_S`: GLOBAL_POSITION_INT carries lat = lon = 0,
  as ArduPilot sends it before its EKF has an origin.
* Pre-arm checks pass at :data:`PREARM_S` (23 s): from then on SYS_STATUS has
  the ``MAV_SYS_STATUS_PREARM_CHECK`` health bit.
* A mode set before pre-arm passes is ACCEPTED and then overridden back to
  MANUAL :data:`RC_OVERRIDE_S` later (ArduPlane's RC mode channel).

Commands
--------
* Arming (400, p1 = 1): FAILED with an ``Arm: ...`` STATUSTEXT until pre-arm
  passes (force-arm p2 = 2989 arms anyway); then ACCEPTED. Disarm in flight:
  FAILED unless forced (p2 = 21196).
* Modes (SET_MODE, ``MAV_CMD_DO_SET_MODE`` p1 = 1): MANUAL, CIRCLE, FBWA, AUTO,
  RTL, LOITER, TAKEOFF (not in ``arduplane-notakeoff``), GUIDED; any other number
  is answered as ArduPlane answers a mode it does not have: FAILED and a
  ``No such mode N`` STATUSTEXT, the mode unchanged. Any mode change drops the
  heading hold.
* Mission upload (MissionItemProtocol): MISSION_COUNT n starts it (n = 0 clears;
  n > :data:`MISSION_MAX_ITEMS` NO_SPACE; an upload from another sender in
  progress DENIED; a fence/rally type UNSUPPORTED; the same sender restarts it),
  then MISSION_REQUEST_INT for seq 0..n-1, each answered by MISSION_ITEM_INT, and
  MISSION_ACK ACCEPTED after the last. An item out of sequence gets
  INVALID_SEQUENCE (the upload goes on); from another sender DENIED; without an
  upload ERROR; a frame other than GLOBAL[_INT] / GLOBAL_RELATIVE_ALT[_INT]
  UNSUPPORTED_FRAME, a non-finite value INVALID, a command other than NAV_TAKEOFF
  and NAV_LOITER_UNLIM after home UNSUPPORTED (the emulated subset): these abandon
  the upload. The request is re-sent after :data:`MISSION_RESEND_S` without the
  item and the upload cancelled (OPERATION_CANCELLED) after
  :data:`MISSION_UPLOAD_TIMEOUT_S`. Item 0 is home whatever was sent.
* AUTO runs the mission from item 1 (MISSION_CURRENT and a ``Mission: N ...``
  STATUSTEXT per item): NAV_TAKEOFF, armed, climbs out like TAKEOFF mode to the
  item's altitude, then ``Takeoff complete``, MISSION_ITEM_REACHED and the next
  item; NAV_LOITER_UNLIM circles its location (lat = lon = 0: where the aircraft
  is) at its altitude for ever; past the last item, or with no items beyond home,
  "Mission complete, changing mode to RTL".
* TAKEOFF, armed: at the next radar epoch the aircraft starts its take-off run at
  AIRSPEED_CRUISE (see Flight) along its heading and climbs at
  :data:`TAKEOFF_CLIMB_MPS` to ``TKOFF_ALT``
  (parameter, default 50 m); then "Takeoff complete" and it circles there,
  still in TAKEOFF.
* GUIDED: holds the height it entered at and circles the entry point until a
  ``MAV_CMD_GUIDED_CHANGE_HEADING`` (inherited semantics: FAILED outside GUIDED,
  DENIED for p2 outside [0, 360) or non-finite, p1 not 0/1/2 or a non-finite p3).
  ``MAV_CMD_GUIDED_CHANGE_ALTITUDE`` (43001, z = height above home, p3 = climb
  rate, 0 = default): FAILED outside GUIDED, DENIED for z = 0 or -1 (as ArduPlane)
  and for a non-finite z or p3 or a height the airframe cannot fly: below home
  (its ground is flat at home's altitude) or above :data:`CEILING_AMSL_M`.
  ArduPlane takes |p3| as the rate and its TECS caps the climb; here the cap is
  :data:`TAKEOFF_CLIMB_MPS`.
* Speed: ``MAV_CMD_GUIDED_CHANGE_SPEED`` (43000; p1 speed type, p2 m/s): FAILED
  outside GUIDED, DENIED for p1 other than 0 (airspeed) and for p2 outside
  AIRSPEED_MIN..AIRSPEED_MAX or non-finite. ``MAV_CMD_DO_CHANGE_SPEED`` (178):
  FAILED outside GUIDED and AUTO; p1 = 0 with p2 = -2 returns to AIRSPEED_CRUISE,
  with p2 in AIRSPEED_MIN..AIRSPEED_MAX sets it ("Set airspeed N m/s"); p1 = 1
  (ground speed) or a throttle p3 > 0 is ACCEPTED and not emulated; anything else
  FAILED, as ArduPlane answers an airspeed out of range there. The speed set
  flies from the next radar epoch, until the next mode change.
* Who may steer: as the base class says (Hostile input), only ``MAV_GCS_SYSID``
  and the aircraft's own system: mode, arming, altitude, heading, PARAM_SET and
  the mission upload from any other system are ignored without an answer and
  counted (``rejected.not_gcs``); parameter reads, message requests and a faster
  stream are open to all. A mission location off the Earth (|lat| > 90 or
  |lon| > 180) is refused with INVALID_PARAM5_X / INVALID_PARAM6_Y, a height the
  airframe cannot fly (as for GUIDED_CHANGE_ALTITUDE) with INVALID_PARAM7.
* Parameters (:data:`PARAM_TYPES`): PARAM_REQUEST_READ by name answers
  PARAM_VALUE with ``param_index`` 65535, by index with that index (the names in
  sorted order); PARAM_REQUEST_LIST sends them all; PARAM_SET changes one and
  echoes it. ``param_count`` is the number emulated. Integer parameters
  (ArduPlane's INT8/INT16) keep the integer part of what is set, held within
  their type's range, as ArduPilot holds them; a non-finite value is ignored.
  Unknown names and indices get no answer. ArduPilot stores any other value it
  is sent, and so does the emulation; what the airframe flies stays within its
  envelope (Flight).

Flight (calibrated against ArduPlane SITL, ``docs/emulation.md``)
-----------------------------------------------------------------
* Whatever the scenario's ``turn_model`` says, it turns with the bank-limited
  model (:func:`muav_core.vehicle.advance_bank_limited`) at the calibrated
  constants, lateral acceleration p3 of the heading command and bank limit
  ``ROLL_LIMIT_DEG`` (65).
* It flies ``AIRSPEED_CRUISE`` (22, kept within AIRSPEED_MIN..MAX and the
  airframe's :data:`AIRFRAME_EAS_MPS`) as SITL does:
  ArduPlane holds it as an equivalent airspeed and SITL flies it at
  ``EAS / sigma`` over the ground in still air (ISA density ratio sigma at its
  altitude: 25.5 m/s at 1500 m AMSL), not at the scenario's ``speed_mps``.
  VFR_HUD reports the 22 m/s airspeed and the ground speed, as SITL does. A
  changed AIRSPEED_CRUISE, and the altitude, take effect at the next radar epoch.
* Envelope: whatever was set or commanded, it flies between home's altitude
  and :data:`CEILING_AMSL_M` (a take-off height, TKOFF_ALT, is held within it)
  and climbs at most at :data:`TAKEOFF_CLIMB_MPS`, so no input moves it where
  its atmosphere and its telemetry cannot follow.

GCS failsafe (FS_* semantics)
-----------------------------
``FS_GCS_ENABL`` 0 (the default) is off. With 1, once a HEARTBEAT from system
``MAV_GCS_SYSID`` (255) has been heard, ``FS_LONG_TIMEOUT`` s of vehicle time without
one (COMMAND_* do not count) while armed triggers it: in GUIDED / TAKEOFF
``FS_LONG_ACTN`` 0 continues, 1 RTL, 2 glides (FBWA); in other modes 0 and 1
RTL, 2 FBWA. When heartbeats resume it says "Cleared" and keeps the mode.

No radar: a SITL aircraft carries none (``carries_radar = False``); ``muav
radar`` (``sim_vehicles/payload.py``) synthesises it from the telemetry.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from muav_core import vehicle
from muav_core.config import Scenario, VehicleInit
from muav_core.geometry import geodetic_to_ned, wrap_pi_scalar
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink import vehicle_wire as vw
from muav_core.types import VehicleState
from sim_vehicles import aircraft as base
from sim_vehicles.px4profile import Px4Aircraft

Message = Any

PREARM_S = 23.0
"""Vehicle time at which ArduPlane SITL's pre-arm checks passed (docs/conventions.md)."""
FIX_S = 3.0
"""Vehicle time from which GLOBAL_POSITION_INT carries a position."""
RC_OVERRIDE_S = 0.5
"""Delay after which a mode set before pre-arm is overridden back to MANUAL."""
TAKEOFF_CLIMB_MPS = 40.0 / 7.0
"""Climb rate in TAKEOFF (and the default of GUIDED_CHANGE_ALTITUDE)."""
DEFAULT_STREAM_INTERVAL_S = 1.0
FORCE_ARM_MAGIC = 2989.0
TKOFF_ALT_DEFAULT_M = 50.0
MISSION_MAX_ITEMS = 100
"""Mission storage of the emulation (ArduPlane's depends on the board); more: NO_SPACE."""
MISSION_RESEND_S = 1.0
"""An upload's item request is re-sent after this long without the item (vehicle s)."""
MISSION_UPLOAD_TIMEOUT_S = 8.0
"""An upload without an item for this long is cancelled (MAV_MISSION_OPERATION_CANCELLED)."""
AIRSPEED_CRUISE_MPS = 22.0
"""ArduPlane SITL's AIRSPEED_CRUISE (plane.parm), an equivalent airspeed."""
AIRFRAME_EAS_MPS = (5.0, 100.0)
"""Equivalent airspeeds the emulated airframe flies: ArduPlane's documented range of
AIRSPEED_MIN and AIRSPEED_MAX (PARAM_SET does not enforce it; the airframe does)."""
CEILING_AMSL_M = 11_000.0
"""Highest the emulated airframe flies [m AMSL]: the tropopause, the top of the ISA
layer whose density sets its speed (SITL's EAS / sigma)."""
CMD_GUIDED_CHANGE_SPEED = tr.CMD_GUIDED_CHANGE_SPEED
CMD_DO_CHANGE_SPEED = tr.CMD_DO_CHANGE_SPEED
SPEED_RESET = -2.0
"""DO_CHANGE_SPEED p2 that returns to AIRSPEED_CRUISE (ArduPlane)."""
_INT_RANGES = {tr.PARAM_TYPE_INT8: (-128.0, 127.0), tr.PARAM_TYPE_INT16: (-32768.0, 32767.0)}
ROLL_LIMIT_DEG = 65.0
"""ArduPlane SITL's ROLL_LIMIT_DEG (plane.parm)."""
PARAM_TYPES: dict[str, int] = {
    "AIRSPEED_CRUISE": tr.PARAM_TYPE_REAL32,
    "AIRSPEED_MAX": tr.PARAM_TYPE_INT16,
    "AIRSPEED_MIN": tr.PARAM_TYPE_INT16,
    "FS_GCS_ENABL": tr.PARAM_TYPE_INT8,
    "FS_LONG_ACTN": tr.PARAM_TYPE_INT8,
    "FS_LONG_TIMEOUT": tr.PARAM_TYPE_REAL32,
    "MAV_GCS_SYSID": tr.PARAM_TYPE_INT16,
    "ROLL_LIMIT_DEG": tr.PARAM_TYPE_REAL32,
    "TKOFF_ALT": tr.PARAM_TYPE_INT16,
}
"""The emulated parameters and their MAV_PARAM_TYPE, as ArduPlane SITL reports them."""

_MODES = (
    tr.PlaneMode.MANUAL,
    tr.PlaneMode.CIRCLE,
    tr.PlaneMode.FBWA,
    tr.PlaneMode.AUTO,
    tr.PlaneMode.RTL,
    tr.PlaneMode.LOITER,
    tr.PlaneMode.TAKEOFF,
    tr.PlaneMode.GUIDED,
)
_MISSION_FRAMES = (tr.FRAME_GLOBAL, tr.FRAME_GLOBAL_INT, tr.FRAME_GLOBAL_RELATIVE_ALT,
                   tr.FRAME_GLOBAL_RELATIVE_ALT_INT)  # fmt: skip
_RELATIVE_FRAMES = (tr.FRAME_GLOBAL_RELATIVE_ALT, tr.FRAME_GLOBAL_RELATIVE_ALT_INT)
_ITEM_NAMES = {tr.CMD_NAV_TAKEOFF: "Takeoff", tr.CMD_NAV_LOITER_UNLIM: "LoiterUnlim"}


@dataclass
class _Upload:
    """A mission upload in progress (MissionItemProtocol state)."""

    sender: tuple[int, int]
    count: int
    items: list[tr.MissionItem] = field(default_factory=list)
    last_rx_s: float = 0.0
    last_request_s: float = 0.0
_AUTO_MODES = (tr.PlaneMode.GUIDED, tr.PlaneMode.TAKEOFF, tr.PlaneMode.AUTO)


class ArduPlaneAircraft(base.Aircraft):
    """An emulated ArduPlane that starts on the ground (module docstring).

    Parameters are those of :class:`sim_vehicles.aircraft.Aircraft`; ``lockstep``
    must be False (no onboard radar, so nothing would release lockstep steps).
    """

    carries_radar = False

    def __init__(
        self,
        sysid: int,
        init: VehicleInit,
        scenario: Scenario,
        lockstep: bool,
        unix_epoch_usec: int = 0,
        *,
        has_takeoff_mode: bool = True,
    ) -> None:
        if lockstep:
            raise ValueError(
                "fleet.profile = 'arduplane' runs with --clock realtime only: like SITL it "
                "carries no radar, so no lockstep step would ever be released"
            )
        # Like SITL, it flies its own airframe whatever the scenario says (module docstring),
        # and starts parked, disarmed, in MANUAL, streaming at ArduPlane's 1 Hz.
        start = base.Start(
            turn_model=vehicle.TurnModel(
                kind="bank-limited",
                lateral_accel_mps2=scenario.fleet.heading_accel_mps2,
                roll_limit_deg=ROLL_LIMIT_DEG,
            ),
            airspeed_mps=0.0,
            alt_m=0.0,
            mode=tr.PlaneMode.MANUAL,
            armed=False,
            hold_heading=False,
            stream_interval_s=DEFAULT_STREAM_INTERVAL_S,
        )
        super().__init__(sysid, init, scenario, lockstep, unix_epoch_usec, start=start)
        self.airborne = False
        self.takeoff_complete = False
        self._alt_ref = (0.0, 0.0)  # (t_s, height) where the current climb started
        self._alt_target_m = 0.0
        self._climb_mps = TAKEOFF_CLIMB_MPS
        self._revert_at_s: float | None = None
        self._speed_mps: float | None = None  # a commanded airspeed (None: AIRSPEED_CRUISE)
        self._outbox: list[Message] = []
        self.params: dict[str, float] = {
            "AIRSPEED_CRUISE": AIRSPEED_CRUISE_MPS,
            "AIRSPEED_MAX": 30.0,
            "AIRSPEED_MIN": 10.0,
            "ROLL_LIMIT_DEG": ROLL_LIMIT_DEG,
            "TKOFF_ALT": TKOFF_ALT_DEFAULT_M,
            "FS_GCS_ENABL": 0.0,
            "FS_LONG_TIMEOUT": scenario.fleet.gcs_timeout_s,
            "FS_LONG_ACTN": 0.0,
            "MAV_GCS_SYSID": float(tr.GCS_SYSID),
        }
        self._param_names = sorted(self.params)  # index order
        self.counters["arm_failed"] = 0
        self.counters["mode_overridden"] = 0
        self.counters["mission_refused"] = 0
        self.has_takeoff_mode = has_takeoff_mode
        self._modes = tuple(m for m in _MODES
                            if self.has_takeoff_mode or m != tr.PlaneMode.TAKEOFF)  # fmt: skip
        self.mission: list[tr.MissionItem] = [tr.home_item(self.origin)]
        self.mission_seq = 1  # the item AUTO starts (or resumes) at
        self._upload: _Upload | None = None
        on: dict[type, Callable[[Any, float], list[Message]]] = {
            vw.ParamSetEvent: self._on_param,
            vw.ParamReadEvent: self._on_param,
            vw.ParamListEvent: self._on_param,
            vw.MissionCountEvent: self._on_mission,
            vw.MissionItemEvent: self._on_mission,
        }
        self._on.update(on)

    def _invalidate(self) -> None:
        """Forget any cached ``state_at`` (the chain or the ground/air state changed)."""
        self._memo_t_s = math.nan

    @property
    def cruise_speed_mps(self) -> float:
        """Still-air ground speed of the airspeed flown at the current altitude (SITL's).

        AIRSPEED_CRUISE, or the speed a command set, within AIRSPEED_MIN..MAX and
        the airframe's :data:`AIRFRAME_EAS_MPS`.
        """
        p = self.params
        want = p["AIRSPEED_CRUISE"] if self._speed_mps is None else self._speed_mps
        eas = min(max(want, p["AIRSPEED_MIN"]), p["AIRSPEED_MAX"])
        eas = min(max(eas, AIRFRAME_EAS_MPS[0]), AIRFRAME_EAS_MPS[1])
        return vehicle.sitl_ground_speed_mps(eas, self.origin[2] + self.alt_m)

    @property
    def max_height_m(self) -> float:
        """Highest the airframe flies, above home [m] (:data:`CEILING_AMSL_M`)."""
        return CEILING_AMSL_M - self.origin[2]

    def _flyable(self, height_m: float) -> bool:
        """Is ``height_m`` above home within the envelope (home's ground up to the ceiling)?"""
        return 0.0 <= height_m <= self.max_height_m

    # ------------------------------------------------------------------ height

    def height_at(self, t_s: float) -> float:
        """Height above home [m] at ``t_s`` (a constant-rate climb or descent to the target)."""
        t0, h0 = self._alt_ref
        step = self._climb_mps * max(t_s - t0, 0.0)
        target = self._alt_target_m
        return min(h0 + step, target) if target >= h0 else max(h0 - step, target)

    def _set_height_target(self, t_s: float, target_m: float, rate_mps: float) -> None:
        self._alt_ref = (t_s, self.height_at(t_s))
        # The envelope (module docstring): a TKOFF_ALT set out of it is flown to its edge.
        self._alt_target_m = min(max(target_m, 0.0), max(self.max_height_m, 0.0))
        self._climb_mps = min(rate_mps, TAKEOFF_CLIMB_MPS)

    # ------------------------------------------------------------------ dynamics

    def _advance_to(self, offset_s: float, full_step: bool = False) -> VehicleState:
        if not self.airborne:
            return self._S  # parked: neither the wind nor a command moves it
        return super()._advance_to(offset_s, full_step)

    def begin_epoch(self, k: int) -> None:
        super().begin_epoch(k)
        t = self.epoch_t_s
        self.alt_m = self.height_at(t)
        if self.airborne and self._S.airspeed_mps != self.cruise_speed_mps:
            self._S = replace(self._S, airspeed_mps=self.cruise_speed_mps)
            self._invalidate()
        target_m = self._takeoff_target_m()
        if not self.airborne and self.armed and target_m is not None:
            self.airborne = True
            self._S = replace(self._S, airspeed_mps=self.cruise_speed_mps)
            self._invalidate()
            self._set_height_target(t, target_m, TAKEOFF_CLIMB_MPS)
            self.log.append(f"takeoff run at t={t:.1f}s to {target_m:g} m ({self.mode.name})")

    def _takeoff_target_m(self) -> float | None:
        """Take-off height [m above home] of TAKEOFF mode or of AUTO's NAV_TAKEOFF, else None."""
        if self.mode == tr.PlaneMode.TAKEOFF:
            return self.params["TKOFF_ALT"]
        if self.mode == tr.PlaneMode.AUTO and self.mission_seq < len(self.mission):
            item = self.mission[self.mission_seq]
            if item.command == tr.CMD_NAV_TAKEOFF:
                return self._item_height_m(item)
        return None

    def _item_height_m(self, item: tr.MissionItem) -> float:
        return item.alt_m if item.frame in _RELATIVE_FRAMES else item.alt_m - self.origin[2]

    def _climbing_out(self) -> bool:
        return self.airborne and not self.takeoff_complete and self._takeoff_target_m() is not None

    # ------------------------------------------------------------------ guidance

    def next_control_s(self) -> float:
        nxt = super().next_control_s()
        if self._revert_at_s is not None:
            nxt = min(nxt, self._revert_at_s)
        if self._climbing_out():
            nxt = min(nxt, self._next_control_n * base.CONTROL_INTERVAL_S)
        return nxt

    def control(self, t_s: float) -> None:
        if self._revert_at_s is not None and t_s >= self._revert_at_s - 1e-9:
            self._revert_at_s = None
            if self.mode != tr.PlaneMode.MANUAL:
                self.counters["mode_overridden"] += 1
                super()._set_mode(tr.PlaneMode.MANUAL, t_s)
                self._outbox.append(tr.statustext_msg("Mode MANUAL (RC mode channel)"))
        target_m = self._takeoff_target_m()
        if self._climbing_out() and target_m is not None:
            self._next_control_n = math.floor(t_s / base.CONTROL_INTERVAL_S + 1e-9) + 1
            if self.height_at(t_s) >= target_m - 1e-6:
                self.takeoff_complete = True
                st = self.state_at(t_s)
                self.loiter_center = (st.north_m, st.east_m)
                self._outbox.append(tr.statustext_msg("Takeoff complete at "
                                                      f"{self.height_at(t_s):.1f}m"))  # fmt: skip
                self.log.append("takeoff complete")
                if self.mode == tr.PlaneMode.AUTO:
                    self._outbox.append(tr.mission_item_reached_msg(self.mission_seq))
                    self._next_item(t_s)
            return  # climbing out: wings level on the take-off heading
        super().control(t_s)

    def _set_mode(self, mode: int, t_s: float) -> None:
        super()._set_mode(mode, t_s)
        self._speed_mps = None  # a commanded speed lasts until the mode changes
        if self.mode == tr.PlaneMode.TAKEOFF:
            self._climb_out(t_s)
        if self.mode in (tr.PlaneMode.GUIDED, tr.PlaneMode.LOITER, tr.PlaneMode.CIRCLE):
            self._set_height_target(t_s, self.height_at(t_s), TAKEOFF_CLIMB_MPS)  # hold
        if self.mode == tr.PlaneMode.AUTO:
            if len(self.mission) <= 1:
                self._mission_complete(t_s)  # nothing but home
            else:
                self._start_item(min(self.mission_seq, len(self.mission) - 1), t_s)

    def _climb_out(self, t_s: float) -> None:
        """Climb out straight on the current heading; circle once at altitude."""
        self.loiter_center = None
        self.takeoff_complete = False
        self.set_command(t_s, self.state_at(t_s).heading_rad)

    # ------------------------------------------------------------------ AUTO

    def _start_item(self, seq: int, t_s: float) -> None:
        """Begin executing mission item ``seq`` in AUTO (NAV_TAKEOFF or NAV_LOITER_UNLIM)."""
        self.mission_seq = seq
        item = self.mission[seq]
        self._outbox.append(tr.mission_current_msg(seq, len(self.mission) - 1))
        name = _ITEM_NAMES.get(item.command, str(item.command))
        self._outbox.append(tr.statustext_msg(f"Mission: {seq} {name}"))
        height_m = self._item_height_m(item)
        if item.command == tr.CMD_NAV_TAKEOFF:
            self._climb_out(t_s)
            if self.airborne:  # already flying: climb to the item's height from here
                self._set_height_target(t_s, height_m, TAKEOFF_CLIMB_MPS)
            return
        st = self.state_at(t_s)
        center = (st.north_m, st.east_m)
        if not (item.lat_deg == 0.0 and item.lon_deg == 0.0):
            n, e, _d = geodetic_to_ned(item.lat_deg, item.lon_deg, self.origin[2], self.origin)
            center = (n, e)
        self.loiter_center = center  # NAV_LOITER_UNLIM: circle there for ever
        if self.airborne:
            self._set_height_target(t_s, height_m, TAKEOFF_CLIMB_MPS)

    def _next_item(self, t_s: float) -> None:
        if self.mission_seq + 1 < len(self.mission):
            self._start_item(self.mission_seq + 1, t_s)
        else:
            self._mission_complete(t_s)

    def _mission_complete(self, t_s: float) -> None:
        self._outbox.append(tr.statustext_msg("Mission complete, changing mode to RTL"))
        self.mission_seq = 1
        self._set_mode(tr.PlaneMode.RTL, t_s)
        self._set_height_target(t_s, self.height_at(t_s), TAKEOFF_CLIMB_MPS)

    def _mode_result(self, mode_f: float, t_s: float) -> int:
        if not math.isfinite(mode_f):
            self.counters["non_finite"] += 1
            return tr.RESULT_DENIED
        mode = int(mode_f)
        if mode != mode_f:
            return tr.RESULT_FAILED
        if mode not in self._modes:
            # ArduPlane's answer to a mode number it does not have (notify_no_such_mode).
            self._outbox.append(tr.statustext_msg(f"No such mode {mode}", tr.SEVERITY_WARNING))
            return tr.RESULT_FAILED
        if mode != self.mode:
            self._set_mode(mode, t_s)
        if t_s < PREARM_S and mode != tr.PlaneMode.MANUAL:
            self._revert_at_s = t_s + RC_OVERRIDE_S
        return tr.RESULT_ACCEPTED

    # ------------------------------------------------------------------ failsafe

    def check_failsafe(self, t_s: float) -> list[Message]:
        self._mission_tick(t_s)
        out, self._outbox = self._outbox, []
        if self.params["FS_GCS_ENABL"] < 1.0 or not self.armed:
            return out
        if not self.gcs_seen or self.failsafe:
            return out
        if t_s - self.last_gcs_t_s <= self.params["FS_LONG_TIMEOUT"]:
            return out
        self.failsafe = True
        out.append(tr.statustext_msg("Failsafe. Long event on: type=2", tr.SEVERITY_CRITICAL))
        action = int(self.params["FS_LONG_ACTN"])
        new_mode: int | None
        if self.mode in _AUTO_MODES:
            new_mode = {0: None, 1: tr.PlaneMode.RTL, 2: tr.PlaneMode.FBWA}.get(action)
        else:
            new_mode = tr.PlaneMode.FBWA if action == 2 else tr.PlaneMode.RTL
        if new_mode is not None and new_mode != self.mode:
            self._set_mode(new_mode, t_s)
            out.append(tr.statustext_msg(f"Flight mode = {self.mode.name} (GCS failsafe)"))
        self.log.append(f"GCS failsafe at t={t_s:.1f}s, mode {self.mode.name}")
        return out

    # ------------------------------------------------------------------ input

    @property
    def gcs_sysid(self) -> int:
        """``MAV_GCS_SYSID``: the ground station that may steer (base class, Hostile input)."""
        return int(self.params["MAV_GCS_SYSID"])

    def _on_param(self, ev: vw.ParamSetEvent | vw.ParamReadEvent | vw.ParamListEvent,
                  t_s: float) -> list[Message]:  # fmt: skip
        """PARAM_SET / PARAM_REQUEST_READ / PARAM_REQUEST_LIST (module docstring)."""
        if ev.target_system != self.sysid:
            self.counters["other_target"] += 1
            return []
        if isinstance(ev, vw.ParamSetEvent) and not self._from_gcs(ev.sysid):
            return self._reject(base.NOT_GCS, f"PARAM_SET from system {ev.sysid}")
        return self._param(ev)

    def _on_mission(self, ev: vw.MissionCountEvent | vw.MissionItemEvent,
                    t_s: float) -> list[Message]:  # fmt: skip
        """MISSION_COUNT / MISSION_ITEM_INT of an upload (module docstring)."""
        if ev.target_system != self.sysid:
            self.counters["other_target"] += 1
            return []
        what = "MISSION_COUNT" if isinstance(ev, vw.MissionCountEvent) else "MISSION_ITEM_INT"
        if not self._from_gcs(ev.sysid):
            return self._reject(base.NOT_GCS, f"{what} from system {ev.sysid}")
        sender = (ev.sysid, ev.compid)
        if isinstance(ev, vw.MissionCountEvent):
            return self._mission_count(sender, ev.n_items, ev.mission_type, t_s)
        return self._mission_item(sender, ev.item, t_s)

    # ------------------------------------------------------------------ parameters

    def _param_value(self, name: str, index: int) -> Message:
        return tr.param_value_msg(name, self.params[name], index, len(self.params),
                                  PARAM_TYPES[name])  # fmt: skip

    def _param(self, ev: vw.ParamSetEvent | vw.ParamReadEvent | vw.ParamListEvent
               ) -> list[Message]:  # fmt: skip
        """Answered as ArduPlane SITL answers: a list, a read by index or name, a set."""
        names = self._param_names
        if isinstance(ev, vw.ParamListEvent):
            return [self._param_value(n, i) for i, n in enumerate(names)]
        if isinstance(ev, vw.ParamReadEvent) and ev.param_index >= 0:
            i = ev.param_index
            return [self._param_value(names[i], i)] if i < len(names) else []
        name = ev.name
        if name not in self.params:
            return []  # ArduPilot stays silent about parameters it does not have
        if isinstance(ev, vw.ParamSetEvent):
            value = ev.value
            if not math.isfinite(value):
                self.counters["non_finite"] += 1
                return []
            if PARAM_TYPES[name] != tr.PARAM_TYPE_REAL32:
                lo, hi = _INT_RANGES[PARAM_TYPES[name]]
                # Integer parameters keep the integer part, within their type (AP_Param).
                value = float(math.trunc(min(max(value, lo), hi)))
            self.params[name] = value
            self.log.append(f"param {name} = {value:g}")
            if name == "ROLL_LIMIT_DEG" and 0.0 < value < 90.0:
                self.turn_model = replace(self.turn_model, roll_limit_deg=value)
                self._invalidate()
        return [self._param_value(name, tr.UINT16_MAX)]  # by name: index -1, as ArduPilot answers

    # ------------------------------------------------------------------ mission upload

    def _mission_ack(self, sender: tuple[int, int], result: int) -> Message:
        if result != tr.MISSION_ACCEPTED:
            self.counters["mission_refused"] += 1
        return tr.mission_ack_msg(sender[0], sender[1], result)

    def _mission_count(self, sender: tuple[int, int], count: int, mission_type: int,
                       t_s: float) -> list[Message]:  # fmt: skip
        """MISSION_COUNT: start an upload (or restart it, from the same sender)."""
        if mission_type != tr.MISSION_TYPE_MISSION:
            return [self._mission_ack(sender, tr.MISSION_UNSUPPORTED)]  # no fence/rally here
        if self._upload is not None and self._upload.sender != sender:
            return [self._mission_ack(sender, tr.MISSION_DENIED)]  # someone else is uploading
        if count > MISSION_MAX_ITEMS:
            self._upload = None
            return [self._mission_ack(sender, tr.MISSION_NO_SPACE),
                    tr.statustext_msg(f"Only {MISSION_MAX_ITEMS} items are supported",
                                      tr.SEVERITY_WARNING)]  # fmt: skip
        if count == 0:
            self._upload = None
            self.mission = [tr.home_item(self.origin)]
            self.mission_seq = 1
            return [self._mission_ack(sender, tr.MISSION_ACCEPTED)]
        self._upload = _Upload(sender, count, last_rx_s=t_s, last_request_s=t_s)
        return [tr.mission_request_int_msg(sender[0], sender[1], 0)]

    def _item_result(self, item: tr.MissionItem) -> int:
        """MAV_MISSION_RESULT of storing ``item`` (the subset of commands emulated here)."""
        if item.mission_type != tr.MISSION_TYPE_MISSION:
            return tr.MISSION_UNSUPPORTED
        if item.frame not in _MISSION_FRAMES:
            return tr.MISSION_UNSUPPORTED_FRAME
        values = (*item.params_1_to_4, item.lat_deg, item.lon_deg, item.alt_m)
        if not all(math.isfinite(v) for v in values):
            self.counters["non_finite"] += 1
            return tr.MISSION_INVALID
        if item.seq == 0:
            return tr.MISSION_ACCEPTED  # home: ArduPilot keeps its own
        if item.command not in _ITEM_NAMES:
            return tr.MISSION_UNSUPPORTED  # not emulated (waypoints, landing, DO_*)
        # ArduPilot's check_lat / check_lng: a location off the Earth is refused.
        if abs(item.lat_deg) > 90.0:
            return tr.MISSION_INVALID_PARAM5_X
        if abs(item.lon_deg) > 180.0:
            return tr.MISSION_INVALID_PARAM6_Y
        if not self._flyable(self._item_height_m(item)):
            return tr.MISSION_INVALID_PARAM7  # a height the airframe cannot fly
        return tr.MISSION_ACCEPTED

    def _mission_item(self, sender: tuple[int, int], item: tr.MissionItem,
                      t_s: float) -> list[Message]:  # fmt: skip
        """MISSION_ITEM_INT of an upload: store it, ask for the next or finish."""
        up = self._upload
        if up is None:
            return [self._mission_ack(sender, tr.MISSION_ERROR)]  # not uploading
        if item.seq != len(up.items):
            return [self._mission_ack(sender, tr.MISSION_INVALID_SEQUENCE)]  # upload goes on
        if sender != up.sender:
            return [self._mission_ack(sender, tr.MISSION_DENIED)]
        result = self._item_result(item)
        if result != tr.MISSION_ACCEPTED:
            self._upload = None  # ArduPilot abandons the upload
            return [self._mission_ack(sender, result)]
        up.items.append(tr.home_item(self.origin) if item.seq == 0 else item)
        up.last_rx_s = up.last_request_s = t_s
        if len(up.items) < up.count:
            return [tr.mission_request_int_msg(sender[0], sender[1], len(up.items))]
        self.mission = up.items
        self.mission_seq = 1
        self._upload = None
        self.log.append(f"mission of {len(self.mission)} items at t={t_s:.1f}s")
        return [self._mission_ack(sender, tr.MISSION_ACCEPTED)]

    def _mission_tick(self, t_s: float) -> None:
        """Re-request an overdue item; cancel an upload gone silent (vehicle time)."""
        up = self._upload
        if up is None:
            return
        if t_s - up.last_rx_s > MISSION_UPLOAD_TIMEOUT_S:
            self._upload = None
            self._outbox.append(self._mission_ack(up.sender, tr.MISSION_OPERATION_CANCELLED))
        elif t_s - up.last_request_s > MISSION_RESEND_S:
            up.last_request_s = t_s
            self._outbox.append(tr.mission_request_int_msg(*up.sender, len(up.items)))

    def _handle_command(self, cmd: vw.CommandEvent, t_s: float) -> list[Message]:
        p = cmd.params
        if cmd.command == tr.CMD_ARM_DISARM:
            out: list[Message] = []
            result = self._arm(p[0], p[1], t_s, out)
            return [self._ack(cmd.command, result, cmd.sysid, cmd.compid), *out]
        if cmd.command == tr.CMD_GUIDED_CHANGE_ALTITUDE:
            result = self._change_altitude(p[6], p[2], t_s)
            return [self._ack(cmd.command, result, cmd.sysid, cmd.compid)]
        if cmd.command in (CMD_GUIDED_CHANGE_SPEED, CMD_DO_CHANGE_SPEED):
            out = []
            if cmd.command == CMD_GUIDED_CHANGE_SPEED:
                result = self._guided_change_speed(p[0], p[1])
            else:
                result = self._do_change_speed(p[0], p[1], p[2], out)
            return [self._ack(cmd.command, result, cmd.sysid, cmd.compid), *out]
        return super()._handle_command(cmd, t_s)

    def _airspeed_in_range(self, speed_mps: float) -> bool:
        p = self.params
        return math.isfinite(speed_mps) and p["AIRSPEED_MIN"] <= speed_mps <= p["AIRSPEED_MAX"]

    def _guided_change_speed(self, p1: float, p2: float) -> int:
        """MAV_CMD_GUIDED_CHANGE_SPEED, answered as ArduPlane answers it."""
        if self.mode != tr.PlaneMode.GUIDED:
            return tr.RESULT_FAILED
        if not (math.isfinite(p1) and int(p1) == 0):  # only airspeed
            return tr.RESULT_DENIED
        if not self._airspeed_in_range(p2):
            return tr.RESULT_DENIED
        self._speed_mps = p2
        return tr.RESULT_ACCEPTED

    def _do_change_speed(self, p1: float, p2: float, p3: float, out: list[Message]) -> int:
        """MAV_CMD_DO_CHANGE_SPEED, answered as ArduPlane answers it (module docstring)."""
        if self.mode not in (tr.PlaneMode.GUIDED, tr.PlaneMode.AUTO):
            return tr.RESULT_FAILED
        kind = int(p1) if math.isfinite(p1) else -1
        if kind == 0 and p2 == SPEED_RESET:
            self._speed_mps = None
            return tr.RESULT_ACCEPTED
        if kind == 0 and self._airspeed_in_range(p2):
            self._speed_mps = p2
            out.append(tr.statustext_msg(f"Set airspeed {int(p2)} m/s"))
            return tr.RESULT_ACCEPTED
        if kind == 1 and math.isfinite(p2):
            out.append(tr.statustext_msg(f"Set groundspeed {int(p2)}"))  # not emulated
            return tr.RESULT_ACCEPTED
        if math.isfinite(p3) and p3 > 0.0:
            out.append(tr.statustext_msg(f"Set throttle {int(min(p3, 100.0))}"))  # not emulated
            return tr.RESULT_ACCEPTED
        return tr.RESULT_FAILED

    def _arm(self, p1: float, p2: float, t_s: float, out: list[Message]) -> int:
        if not (math.isfinite(p1) and math.isfinite(p2)):
            self.counters["non_finite"] += 1
            return tr.RESULT_DENIED
        if p1 == 1.0:
            if self.armed:
                return tr.RESULT_ACCEPTED
            if t_s < PREARM_S and p2 != FORCE_ARM_MAGIC:
                self.counters["arm_failed"] += 1
                out.append(tr.statustext_msg("Arm: AHRS not healthy (pre-arm checks)",
                                             tr.SEVERITY_CRITICAL))  # fmt: skip
                return tr.RESULT_FAILED
            self.armed = True
            out.append(tr.statustext_msg("Throttle armed"))
            self.log.append(f"armed at t={t_s:.1f}s")
            return tr.RESULT_ACCEPTED
        if p1 == 0.0:
            if self.airborne and p2 != base.FORCE_DISARM_MAGIC:
                out.append(tr.statustext_msg("Disarm: flying", tr.SEVERITY_WARNING))
                return tr.RESULT_FAILED
            self.armed = False
            return tr.RESULT_ACCEPTED
        return tr.RESULT_DENIED

    def _change_altitude(self, z_m: float, rate_mps: float, t_s: float) -> int:
        """MAV_CMD_GUIDED_CHANGE_ALTITUDE (module docstring)."""
        if self.mode != tr.PlaneMode.GUIDED:
            return tr.RESULT_FAILED
        if not (math.isfinite(z_m) and math.isfinite(rate_mps)) or z_m in (0.0, -1.0):
            return tr.RESULT_DENIED
        if not self._flyable(z_m):
            return tr.RESULT_DENIED
        rate = abs(rate_mps)  # ArduPlane reads the rate's magnitude
        self._set_height_target(t_s, z_m, rate if rate > 0.0 else TAKEOFF_CLIMB_MPS)
        return tr.RESULT_ACCEPTED

    # ------------------------------------------------------------------ output

    def message(self, msg_id: int, t_s: float) -> Message:
        if msg_id == base.MSG_SYS_STATUS:
            e = self.error_counts()
            return tm.sys_status_msg(t_s >= PREARM_S, 5.0, e[0], (e[1], e[2], e[3], e[4]))
        if msg_id == base.MSG_GLOBAL_POSITION_INT:
            if t_s < FIX_S:
                return tm.no_fix_global_position_msg(t_s)
            st = self.state_at(t_s)
            h = self.height_at(t_s)
            vn = ve = vd = 0.0
            if self.airborne:
                vn, ve = vehicle.ground_velocity(st, self.wind_n_mps, self.wind_e_mps)
                if h != self._alt_target_m:
                    vd = -math.copysign(self._climb_mps, self._alt_target_m - h)
            return tm.global_position_msg(t_s, st.north_m, st.east_m, -h, vn, ve, vd,
                                          self.origin)  # fmt: skip
        if msg_id == base.MSG_VFR_HUD:
            st = self.state_at(t_s)
            gs = math.hypot(*vehicle.ground_velocity(st, self.wind_n_mps, self.wind_e_mps))
            alt_amsl_m = self.origin[2] + self.height_at(t_s)
            # ArduPlane reports its equivalent airspeed; SITL flies EAS / sigma (see above).
            eas = st.airspeed_mps * vehicle.isa_density_ratio(alt_amsl_m)
            return tm.vfr_hud_msg(eas, gs if self.airborne else 0.0,
                                  wrap_pi_scalar(st.heading_rad), alt_amsl_m)  # fmt: skip
        return super().message(msg_id, t_s)


# ----------------------------------------------------------------------------- the factory

ARDUPLANE_PROFILES = ("arduplane", "arduplane-notakeoff")
"""The ``fleet.profile`` values flown by an :class:`ArduPlaneAircraft`."""


def make_aircraft(sysid: int, init: VehicleInit, scenario: Scenario, lockstep: bool,
                  unix_epoch_usec: int = 0) -> base.Aircraft:  # fmt: skip
    """The emulated aircraft of ``scenario.fleet.profile`` (module docstring).

    Parameters are those of :class:`sim_vehicles.aircraft.Aircraft`. An ``autopilot =
    "px4"`` vehicle is a :class:`~sim_vehicles.px4profile.Px4Aircraft`, radar-less as SITL
    among the SITL-like profiles.
    """
    profile = scenario.fleet.profile
    if init.autopilot == "px4":
        return Px4Aircraft(sysid, init, scenario, lockstep, unix_epoch_usec,
                           carries_radar=profile not in ARDUPLANE_PROFILES)  # fmt: skip
    if profile in ARDUPLANE_PROFILES:
        return ArduPlaneAircraft(sysid, init, scenario, lockstep, unix_epoch_usec,
                                 has_takeoff_mode=profile != "arduplane-notakeoff")  # fmt: skip
    return base.Aircraft(sysid, init, scenario, lockstep, unix_epoch_usec)

