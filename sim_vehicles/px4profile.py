"""The ``px4`` profile: an emulated PX4 fixed-wing, as PX4 SITL's SIH plane behaves on the wire.

:func:`sim_vehicles.profiles.make_aircraft` builds a :class:`Px4Aircraft` for every
``[[vehicle]]`` with ``autopilot = "px4"``. What it reproduces was measured on PX4
SITL (upstream ``main`` 752ecd3, ``sihsim_airplane``; ``docs/px4.md``). The model
never reads a clock: every time is the vehicle-clock ``t_s`` the world passes in
(``t = 0`` is boot), and PX4's ``time_boot_ms`` is that time.

Start-up
--------
* On the ground at its scenario position and heading, disarmed, reporting
  AUTO.LOITER (Hold), as PX4 does before take-off: a mode seen is no sign of flight.
* HEARTBEAT: autopilot 12 (PX4), type 1 (fixed wing), PX4's main/sub ``custom_mode``.
* No position until :data:`FIX_S` (GLOBAL_POSITION_INT carries lat = lon = 0); the
  SYS_STATUS pre-arm health bit from :data:`PREARM_S`.
* Streams (per vehicle second): GLOBAL_POSITION_INT at 50 Hz (what PX4's SITL
  start-up sets, measured), ATTITUDE, VFR_HUD, SYS_STATUS and HEARTBEAT at
  :data:`DEFAULT_RATES_HZ`. ``MAV_CMD_SET_MESSAGE_INTERVAL`` is obeyed in vehicle time
  (-1 stops a stream, 0 is :data:`DEFAULT_RATES_HZ`: 5 Hz for GLOBAL_POSITION_INT,
  measured); REQUEST_DATA_STREAM is ignored; there is no SYSTEM_TIME (a request for it
  is DENIED).

Commands
--------
* ``MAV_CMD_GUIDED_CHANGE_HEADING``: UNSUPPORTED (PX4 has no GUIDED).
* ``MAV_CMD_NAV_TAKEOFF`` (p7 = altitude AMSL): once the pre-arm checks pass, on the
  ground, ACCEPTED and the mode becomes AUTO.TAKEOFF; before that TEMPORARILY_REJECTED
  (PX4 refuses it until its estimator is ready). ``MAV_CMD_COMPONENT_ARM_DISARM``: arm
  ACCEPTED once the pre-arm checks pass (DENIED before), disarm in flight DENIED.
  Armed in AUTO.TAKEOFF, it rolls for :data:`TAKEOFF_ROLL_S` from the next radar epoch,
  climbs at :data:`TAKEOFF_CLIMB_MPS` on its heading at :data:`TAKEOFF_SPEED_MPS`, and at
  the take-off altitude switches itself to AUTO.LOITER, circling where it got there
  (the recording's take-off: arm at 6.7 s, airborne at 9.3 s, 100 m and Hold at 31 s).
* ``MAV_CMD_DO_REPOSITION`` (COMMAND_INT: x/y degE7; COMMAND_LONG: p5/p6 degrees;
  z AMSL whatever the frame): p2 must be exactly 1 (``CHANGE_MODE``), else UNSUPPORTED,
  as PX4 answers. Airborne, ACCEPTED: Hold (AUTO.LOITER) flies the line from where it
  is to the point: at every guidance tick (:data:`CONTROL_INTERVAL_S`) the commanded
  course is the bearing from its position to the point (through the wind triangle to
  a heading), and within :data:`NAV_LOITER_RAD_M` of it, it circles the point
  (clockwise) for ever. It climbs or descends to z. A non-finite x/y keeps the point
  it had (or circles where it is); a non-finite z keeps the altitude. On the ground
  TEMPORARILY_REJECTED. In lockstep a reposition received after this epoch's
  ``MUAV_STEP`` flies from the next epoch, as a heading does in the base class.
* ``MAV_CMD_DO_SET_MODE`` (p1 custom, p2 main, p3 sub) and SET_MODE: AUTO.LOITER,
  AUTO.RTL (circles home) and, on the ground, AUTO.TAKEOFF are ACCEPTED; any other
  mode is DENIED (not emulated).
* Parameters (:data:`PARAMS`): PARAM_REQUEST_READ by name or index, PARAM_REQUEST_LIST,
  PARAM_SET (echoed). REAL32 values travel as floats; INT32 bytewise
  (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``), as ``px4.param_value`` decodes.
  ``param_index`` is the name's place in sorted order, ``param_count`` the number
  emulated; unknown names get no answer. A new ``FW_R_LIM`` (in (0, 90)) sets the bank
  limit of the turn at once.
* SETUP_SIGNING is ignored and the aircraft never signs (:attr:`Px4Aircraft.signs`).

Flight
------
Whatever the scenario's ``[[vehicle]]`` says about turns and speed, it flies the SIH
plane: the bank-limited turn with the constants fitted to the PX4 recording
(:data:`TURN_MODEL`: k, tau, eta of ``px4probe.PX4_MODEL``, bank limit ``FW_R_LIM``,
lateral acceleration ``g tan(FW_R_LIM)``: PX4's set-point carries no p3) at
:data:`CRUISE_SPEED_MPS`, the speed SIH flew (below its 15 m/s trim).

Data-link loss
--------------
``NAV_DLL_ACT`` 0 (the default): nothing happens, whatever the silence (measured). Any
other value: after ``COM_DL_LOSS_T`` s of vehicle time without a ground-station
HEARTBEAT (or lockstep ``MUAV_STEP``), once one was heard, AUTO.RTL, circling home
(PX4 measured 21.9 s with ``COM_DL_LOSS_T`` 20 and ``NAV_DLL_ACT`` 2). The other
actions PX4 offers are not emulated.

Radar
-----
In the emulated world (``fleet.profile = "guided"``) it carries the emulated radar and
takes part in lockstep like the base aircraft; among the SITL-like profiles
(``"arduplane"``) it carries none, as PX4 SITL carries none, and ``muav radar`` measures
for it.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import replace
from enum import IntEnum
from typing import Any

from muav_core import vehicle
from muav_core.config import Scenario, VehicleInit
from muav_core.geometry import geodetic_to_ned, wrap_pi_scalar
from muav_core.mavlink import px4
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink import vehicle_wire as vw
from muav_core.types import VehicleState
from sim_vehicles import aircraft as base

Message = Any

FIX_S = 6.0
"""Vehicle time from which GLOBAL_POSITION_INT carries a position (HOME_POSITION came at
6.2 s of PX4 time in the measured bring-up)."""
PREARM_S = 6.2
"""Vehicle time at which the pre-arm checks pass (6.20 s measured)."""
TAKEOFF_ROLL_S = 2.5
"""Ground roll from the start of the take-off to lift-off [s] (armed at 6.7 s, airborne
at 9.2 s in the recording)."""
TAKEOFF_CLIMB_MPS = 4.74
"""Climb rate of the take-off, and of altitude changes in Hold [m/s] (97 m in 20.4 s)."""
TAKEOFF_SPEED_MPS = 10.2
"""Speed over the ground while climbing out [m/s] (the recording's median)."""
CRUISE_SPEED_MPS = 13.6
"""Speed the SIH plane flies in Hold [m/s] (the recording's median ground speed; no wind)."""
NAV_LOITER_RAD_M = 80.0
"""PX4's default ``NAV_LOITER_RAD``: the radius it circles a reposition point at."""
CONTROL_INTERVAL_S = base.CONTROL_INTERVAL_S
BRINGUP_ALLOWANCE_S = 60.0
"""Vehicle seconds a world of these aircraft flies beyond the scenario's duration: the
take-off (about 30 s from boot to Hold) comes before the tracked steps."""
R_LIM_DEG = 50.0
TURN_MODEL = vehicle.TurnModel(
    kind="bank-limited", roll_limit_deg=R_LIM_DEG,
    lateral_accel_mps2=vehicle.GRAVITY_MPS2 * math.tan(math.radians(R_LIM_DEG)),
    heading_gain_per_s=0.5222, roll_tau_s=0.6333, turn_efficiency=0.8889,
)  # fmt: skip
"""The turn fitted to ``tests/data/px4_heading_steps.tlog`` (``px4probe.PX4_MODEL``)."""

MSG_HOME_POSITION = base.MSG_HOME_POSITION
DEFAULT_RATES_HZ: dict[int, float] = {
    base.MSG_HEARTBEAT: 1.0,
    base.MSG_SYS_STATUS: 1.0,
    base.MSG_GLOBAL_POSITION_INT: 5.0,
    base.MSG_ATTITUDE: 15.0,
    base.MSG_VFR_HUD: 4.0,
}
"""PX4's rates on a Normal (GCS) link: what ``SET_MESSAGE_INTERVAL`` 0 restores (5 Hz for
GLOBAL_POSITION_INT measured; the others PX4's Normal-mode configuration)."""
STARTUP_POSITION_HZ = 50.0
"""GLOBAL_POSITION_INT rate before anyone asks (PX4's SITL start-up, measured)."""

PARAMS: dict[str, tuple[float, int]] = {
    "COM_DL_LOSS_T": (10.0, px4.PARAM_TYPE_INT32),
    "FW_AIRSPD_MAX": (20.0, px4.PARAM_TYPE_REAL32),
    "FW_AIRSPD_MIN": (10.0, px4.PARAM_TYPE_REAL32),
    "FW_AIRSPD_TRIM": (15.0, px4.PARAM_TYPE_REAL32),
    "FW_R_LIM": (R_LIM_DEG, px4.PARAM_TYPE_REAL32),
    "NAV_DLL_ACT": (0.0, px4.PARAM_TYPE_INT32),
    "NAV_LOITER_RAD": (NAV_LOITER_RAD_M, px4.PARAM_TYPE_REAL32),
}
"""The emulated parameters: default value and MAV_PARAM_TYPE, as PX4 SITL reported them
(``COM_DL_LOSS_T`` is PX4's 10 s; its SITL start-up multiplies it by the speed factor)."""


class Px4Mode(IntEnum):
    """The PX4 modes the emulation flies (``custom_mode`` values)."""

    AUTO_LOITER = px4.HOLD
    AUTO_TAKEOFF = px4.TAKEOFF
    AUTO_RTL = px4.RTL


_LIKE_ARDUPLANE = {Px4Mode.AUTO_LOITER: tr.PlaneMode.LOITER,
                   Px4Mode.AUTO_TAKEOFF: tr.PlaneMode.TAKEOFF,
                   Px4Mode.AUTO_RTL: tr.PlaneMode.RTL}  # fmt: skip
"""What the base class's ArduPlane ``mode`` shows for each (it keeps the base logic idle)."""


def _int_of(value: float) -> int:
    """The INT32 whose four bytes the float ``value`` carries (PX4's bytewise encoding)."""
    return int(struct.unpack("<i", struct.pack("<f", value))[0])


class Px4Aircraft(base.Aircraft):
    """An emulated PX4 fixed-wing (module docstring).

    Parameters are those of :class:`sim_vehicles.aircraft.Aircraft`, and
    ``carries_radar``: whether it sends the emulated radar (needed in lockstep).
    """

    signs = False
    """PX4 neither signs nor checks signatures: the world leaves its link unsigned."""

    def __init__(self, sysid: int, init: VehicleInit, scenario: Scenario, lockstep: bool,
                 unix_epoch_usec: int = 0, *, carries_radar: bool = True) -> None:  # fmt: skip
        if lockstep and not carries_radar:
            raise ValueError("a px4 aircraft without radar runs with --clock realtime only: "
                             "nothing would release its lockstep steps")  # fmt: skip
        start = base.Start(turn_model=TURN_MODEL, airspeed_mps=0.0, alt_m=0.0,
                           mode=tr.PlaneMode.LOITER, armed=False, hold_heading=False)  # fmt: skip
        super().__init__(sysid, init, scenario, lockstep, unix_epoch_usec, start=start)
        self.carries_radar = carries_radar
        self.px4_mode = Px4Mode.AUTO_LOITER
        self.airborne = False
        self.takeoff_alt_m: float | None = None  # height above home of an accepted take-off
        self.target: tuple[float, float] | None = None  # (north, east) flown to, or circled
        self.circling = False
        self._deferred_target: tuple[float, float] | None = None
        self._alt_ref = (0.0, 0.0)  # (t_s, height) where the current climb started
        self._alt_target_m = 0.0
        self._outbox: list[Message] = []
        self.params = {name: v for name, (v, _t) in PARAMS.items()}
        self._names = sorted(PARAMS)
        for msg_id, stream in self.streams.items():
            hz = DEFAULT_RATES_HZ.get(msg_id)
            if hz is None:  # SYSTEM_TIME: PX4 sends none
                stream.set_interval(None, 0.0)
                continue
            stream.default_interval_s = 1.0 / hz
            start_hz = STARTUP_POSITION_HZ if msg_id == base.MSG_GLOBAL_POSITION_INT else hz
            stream.interval_s, stream.n = 1.0 / start_hz, 0
        on: dict[type, Callable[[Any, float], list[Message]]] = {
            vw.ParamSetEvent: self._on_param,
            vw.ParamReadEvent: self._on_param,
            vw.ParamListEvent: self._on_param,
        }
        self._on.update(on)

    def start_airborne(self, state: VehicleState, alt_m: float) -> None:
        """Put it in flight at epoch ``t_k``: armed, in Hold circling where it is, at ``alt_m``.

        For a world (or a calibration) that starts with the aircraft flying; ``state`` is
        ``S_k`` (a :class:`~muav_core.vehicle.TurnState` carries its turn rate).
        """
        self._S = state
        self._segments = [(0.0, state.heading_rad)]
        self.airborne = self.armed = True
        self.alt_m = alt_m
        self._alt_ref, self._alt_target_m = (self.epoch_t_s, alt_m), alt_m
        self.target, self.circling = (state.north_m, state.east_m), True
        self._set_px4_mode(Px4Mode.AUTO_LOITER)
        self._next_control_n = math.ceil(self.epoch_t_s / CONTROL_INTERVAL_S - 1e-9)
        self._memo_t_s = math.nan

    @property
    def mode_name(self) -> str:
        """PX4's name of the current mode (``AUTO.LOITER``...), for the world's report."""
        return px4.mode_name(self.px4_mode)

    def _set_px4_mode(self, mode: Px4Mode) -> None:
        if mode != self.px4_mode:
            self.log.append(f"mode {px4.mode_name(mode)}")
        self.px4_mode = mode
        self.mode = _LIKE_ARDUPLANE[mode]

    # ------------------------------------------------------------------ height

    def height_at(self, t_s: float) -> float:
        """Height above home [m] at ``t_s`` (a constant-rate climb or descent to the target)."""
        t0, h0 = self._alt_ref
        step = TAKEOFF_CLIMB_MPS * max(t_s - t0, 0.0)
        target = self._alt_target_m
        return min(h0 + step, target) if target >= h0 else max(h0 - step, target)

    def _climb_to(self, t_s: float, target_m: float, start_s: float | None = None) -> None:
        h = self.height_at(t_s)
        self._alt_ref = (t_s if start_s is None else start_s, h)
        self._alt_target_m = max(target_m, 0.0)

    # ------------------------------------------------------------------ dynamics

    def _advance_to(self, offset_s: float, full_step: bool = False) -> VehicleState:
        if not self.airborne:
            return self._S  # parked: neither the wind nor a command moves it
        return super()._advance_to(offset_s, full_step)

    def begin_epoch(self, k: int) -> None:
        super().begin_epoch(k)
        t = self.epoch_t_s
        self.alt_m = self.height_at(t)
        if self._deferred_target is not None:
            self.target, self._deferred_target = self._deferred_target, None
            self.circling = False
            self._segments = [(0.0, self._course_command(self._S))]
        if (not self.airborne and self.armed and self.px4_mode == Px4Mode.AUTO_TAKEOFF
                and self.takeoff_alt_m is not None):  # fmt: skip
            self.airborne = True  # the roll starts; it lifts off TAKEOFF_ROLL_S later
            self._S = replace(self._S, airspeed_mps=TAKEOFF_SPEED_MPS)
            self._climb_to(t, self.takeoff_alt_m, start_s=t + TAKEOFF_ROLL_S)
            self._next_control_n = math.ceil(t / CONTROL_INTERVAL_S - 1e-9)
            self.log.append(f"take-off run at t={t:.1f}s to {self.takeoff_alt_m:g} m")
        elif (self.airborne and self.px4_mode != Px4Mode.AUTO_TAKEOFF
              and self._S.airspeed_mps != CRUISE_SPEED_MPS):  # fmt: skip
            self._S = replace(self._S, airspeed_mps=CRUISE_SPEED_MPS)
        self._memo_t_s = math.nan

    # ------------------------------------------------------------------ guidance

    def next_control_s(self) -> float:
        """Next guidance tick: every :data:`CONTROL_INTERVAL_S` while airborne."""
        return self._next_control_n * CONTROL_INTERVAL_S if self.airborne else math.inf

    def control(self, t_s: float) -> None:
        """Guidance tick: end of the climb-out, the line to the point, or the circle."""
        self._next_control_n = math.floor(t_s / CONTROL_INTERVAL_S + 1e-9) + 1
        st = self.state_at(t_s)
        if self.px4_mode == Px4Mode.AUTO_TAKEOFF:
            target_m = self.takeoff_alt_m if self.takeoff_alt_m is not None else 0.0
            if self.height_at(t_s) >= target_m - 1e-6:
                self._set_px4_mode(Px4Mode.AUTO_LOITER)  # PX4 switches to Hold itself
                self.target, self.circling = (st.north_m, st.east_m), True
                self._outbox.append(tr.statustext_msg("Takeoff complete"))
            else:
                return  # climbing out wings level on the runway heading
        if self.target is None:
            self.target, self.circling = (st.north_m, st.east_m), True
        self.set_command(t_s, self._course_command(st))

    def _course_command(self, st: VehicleState) -> float:
        """The heading flown now: toward the point, or around it once within the radius."""
        assert self.target is not None
        dn, de = st.north_m - self.target[0], st.east_m - self.target[1]
        d = math.hypot(dn, de)
        if d <= NAV_LOITER_RAD_M:
            self.circling = True
        if self.circling:
            radius = self.params["NAV_LOITER_RAD"]
            bearing = math.atan2(de, dn)
            course = bearing + math.pi / 2 + math.atan2(d - radius, 0.5 * radius)  # clockwise
        else:
            course = math.atan2(-de, -dn)  # the bearing from here to the point
        return self._heading_for_course(wrap_pi_scalar(course))

    # ------------------------------------------------------------------ input

    def _gcs_alive(self, t_s: float) -> list[Message]:
        """A ground-station HEARTBEAT (or lockstep step) heard: PX4 announces nothing."""
        self.gcs_seen = True
        self.last_gcs_t_s = t_s
        return []

    def _on_set_mode(self, ev: vw.SetModeEvent, t_s: float) -> list[Message]:
        if ev.target_system != self.sysid:
            self.counters["other_target"] += 1
            return []
        if not self._from_gcs(ev.sysid):
            return self._reject(base.NOT_GCS, f"SET_MODE from system {ev.sysid}")
        result = self._mode(ev.custom_mode, t_s)
        return [self._ack(tr.CMD_DO_SET_MODE, result, ev.sysid, ev.compid)]

    def _on_param(self, ev: vw.ParamSetEvent | vw.ParamReadEvent | vw.ParamListEvent,
                  t_s: float) -> list[Message]:  # fmt: skip
        if ev.target_system != self.sysid:
            self.counters["other_target"] += 1
            return []
        if isinstance(ev, vw.ParamListEvent):
            return [self._param_value(n) for n in self._names]
        if isinstance(ev, vw.ParamReadEvent) and ev.param_index >= 0:
            i = ev.param_index
            return [self._param_value(self._names[i])] if i < len(self._names) else []
        if ev.name not in self.params:
            return []
        if isinstance(ev, vw.ParamSetEvent):
            if not self._from_gcs(ev.sysid):
                return self._reject(base.NOT_GCS, f"PARAM_SET from system {ev.sysid}")
            self._param_set(ev.name, ev.value)
        return [self._param_value(ev.name)]

    def _param_set(self, name: str, wire_value: float) -> None:
        if PARAMS[name][1] == px4.PARAM_TYPE_INT32:
            value = float(_int_of(wire_value))
        elif math.isfinite(wire_value):
            value = wire_value
        else:
            self.counters["non_finite"] += 1
            return
        self.params[name] = value
        self.log.append(f"param {name} = {value:g}")
        if name == "FW_R_LIM" and 0.0 < value < 90.0:
            accel = vehicle.GRAVITY_MPS2 * math.tan(math.radians(value))
            self.turn_model = replace(self.turn_model, roll_limit_deg=value,
                                      lateral_accel_mps2=accel)  # fmt: skip
            self._memo_t_s = math.nan

    def _param_value(self, name: str) -> Message:
        value, ptype = self.params[name], PARAMS[name][1]
        wire = px4.encode_int_param(int(value), ptype) if ptype == px4.PARAM_TYPE_INT32 else value
        return tr.param_value_msg(name, wire, self._names.index(name), len(self._names), ptype)

    def _handle_command(self, cmd: vw.CommandEvent, t_s: float) -> list[Message]:
        p = cmd.params
        c = cmd.command
        if c == px4.CMD_DO_REPOSITION:
            result = self._reposition(cmd, t_s)
        elif c == tr.CMD_NAV_TAKEOFF:
            result = self._takeoff(p[6], t_s)
        elif c == tr.CMD_ARM_DISARM:
            result = self._arm(p[0], t_s)
        elif c == tr.CMD_DO_SET_MODE:
            custom = all(math.isfinite(v) for v in p[:3]) and (
                int(p[0]) & tr.MODE_FLAG_CUSTOM_MODE_ENABLED)
            if not custom:
                result = tr.RESULT_DENIED
            else:
                result = self._mode(px4.custom_mode(int(p[1]) & 0xFF, int(p[2]) & 0xFF), t_s)
        elif c == tr.CMD_GUIDED_CHANGE_HEADING:
            result = tr.RESULT_UNSUPPORTED  # measured: PX4 has no GUIDED heading
        elif c in (tr.CMD_REQUEST_MESSAGE, tr.CMD_SET_MESSAGE_INTERVAL,
                   tr.CMD_GET_MESSAGE_INTERVAL):  # fmt: skip
            if math.isfinite(p[0]) and int(p[0]) == base.MSG_SYSTEM_TIME:
                return [self._ack(c, tr.RESULT_DENIED, cmd.sysid, cmd.compid)]  # PX4 sends none
            return super()._handle_command(cmd, t_s)
        else:
            return super()._handle_command(cmd, t_s)
        return [self._ack(c, result, cmd.sysid, cmd.compid)]

    def _prearm_ok(self, t_s: float) -> bool:
        return t_s >= PREARM_S

    def _takeoff(self, alt_amsl_m: float, t_s: float) -> int:
        if self.airborne or not self._prearm_ok(t_s):
            return tr.RESULT_TEMPORARILY_REJECTED
        if not math.isfinite(alt_amsl_m):
            self.counters["non_finite"] += 1
            return tr.RESULT_DENIED
        self.takeoff_alt_m = max(alt_amsl_m - self.origin[2], 0.0)
        self._set_px4_mode(Px4Mode.AUTO_TAKEOFF)
        return tr.RESULT_ACCEPTED

    def _arm(self, p1: float, t_s: float) -> int:
        if p1 == 1.0:
            if not self.armed and not self._prearm_ok(t_s):
                return tr.RESULT_DENIED
            if not self.armed:
                self.armed = True
                self._outbox.append(tr.statustext_msg("Armed by external command"))
                self.log.append(f"armed at t={t_s:.1f}s")
            return tr.RESULT_ACCEPTED
        if p1 == 0.0:
            if self.airborne:
                return tr.RESULT_DENIED
            self.armed = False
            return tr.RESULT_ACCEPTED
        return tr.RESULT_DENIED

    def _mode(self, mode: int, t_s: float) -> int:
        if mode == Px4Mode.AUTO_TAKEOFF and not self.airborne:
            self._set_px4_mode(Px4Mode.AUTO_TAKEOFF)
            return tr.RESULT_ACCEPTED
        if mode == Px4Mode.AUTO_LOITER:
            if self.px4_mode != Px4Mode.AUTO_LOITER and self.airborne:
                st = self.state_at(t_s)
                self.target, self.circling = (st.north_m, st.east_m), True  # Hold: circle here
                self._climb_to(t_s, self.height_at(t_s))
            self._set_px4_mode(Px4Mode.AUTO_LOITER)
            return tr.RESULT_ACCEPTED
        if mode == Px4Mode.AUTO_RTL:
            self._rtl(t_s)
            return tr.RESULT_ACCEPTED
        return tr.RESULT_DENIED

    def _rtl(self, t_s: float) -> None:
        self._set_px4_mode(Px4Mode.AUTO_RTL)
        self.target, self.circling = (0.0, 0.0), False  # home is the base, the local origin
        self._climb_to(t_s, self.height_at(t_s))

    def _reposition(self, cmd: vw.CommandEvent, t_s: float) -> int:
        p = cmd.params
        flags = int(p[1]) if math.isfinite(p[1]) and p[1] == int(p[1]) else -1
        if flags != px4.REPOSITION_FLAG_CHANGE_MODE:
            return tr.RESULT_UNSUPPORTED  # measured with p2 = 0; other bits PX4 refuses too
        if not self.airborne or self.px4_mode == Px4Mode.AUTO_TAKEOFF and t_s < self._alt_ref[0]:
            return tr.RESULT_TEMPORARILY_REJECTED  # on the ground Hold cannot fly it
        scale = 1e-7 if cmd.is_int else 1.0
        lat, lon = p[4] * scale, p[5] * scale
        st = self.state_at(t_s)
        point = self.target if self.target is not None else (st.north_m, st.east_m)
        if math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0:
            n, e, _d = geodetic_to_ned(lat, lon, self.origin[2], self.origin)
            point = (n, e)
        else:
            self.counters["non_finite"] += 1
        if math.isfinite(p[6]):
            self._climb_to(t_s, p[6] - self.origin[2])
        self._set_px4_mode(Px4Mode.AUTO_LOITER)
        if self.lockstep and self.released_for(tr.t_to_usec(self.epoch_t_s)):
            self._deferred_target = point  # after MUAV_STEP: from the next step
        else:
            self.target, self.circling = point, False
            self.set_command(t_s, self._course_command(st))
        return tr.RESULT_ACCEPTED

    # ------------------------------------------------------------------ failsafe

    def check_failsafe(self, t_s: float) -> list[Message]:
        out, self._outbox = self._outbox, []
        act = int(self.params["NAV_DLL_ACT"])
        if act == 0 or not self.gcs_seen or self.failsafe or not self.airborne:
            return out
        if t_s - self.last_gcs_t_s <= self.params["COM_DL_LOSS_T"]:
            return out
        self.failsafe = True
        self._rtl(t_s)
        self.log.append(f"data link lost at t={t_s:.1f}s: {self.mode_name}")
        return out

    # ------------------------------------------------------------------ output

    def message(self, msg_id: int, t_s: float) -> Message:
        if msg_id == base.MSG_HEARTBEAT:
            return px4.heartbeat_msg(self.px4_mode, self.armed)
        if msg_id == base.MSG_SYS_STATUS:
            e = self.error_counts()
            return tm.sys_status_msg(self._prearm_ok(t_s), 5.0, e[0], (e[1], e[2], e[3], e[4]))
        if msg_id == base.MSG_GLOBAL_POSITION_INT:
            if t_s < FIX_S:
                return tm.no_fix_global_position_msg(t_s)
            st = self.state_at(t_s)
            h = self.height_at(t_s)
            vn = ve = vd = 0.0
            if self.airborne:
                vn, ve = vehicle.ground_velocity(st, self.wind_n_mps, self.wind_e_mps)
                if h != self._alt_target_m and t_s >= self._alt_ref[0]:
                    vd = -math.copysign(TAKEOFF_CLIMB_MPS, self._alt_target_m - h)
            return tm.global_position_msg(t_s, st.north_m, st.east_m, -h, vn, ve, vd,
                                          self.origin)  # fmt: skip
        if msg_id == base.MSG_VFR_HUD:
            st = self.state_at(t_s)
            gs = math.hypot(*vehicle.ground_velocity(st, self.wind_n_mps, self.wind_e_mps))
            return tm.vfr_hud_msg(st.airspeed_mps, gs if self.airborne else 0.0,
                                  wrap_pi_scalar(st.heading_rad),
                                  self.origin[2] + self.height_at(t_s))  # fmt: skip
        return super().message(msg_id, t_s)


def bringup_allowance_s(scenario: Scenario) -> float:
    """Vehicle seconds a world flies beyond the scenario's duration for its take-offs.

    ``px4`` aircraft start on the ground: in the emulated world (``fleet.profile =
    "guided"``, onboard radar) they take off before the ground station tracks with them,
    so the world flies :data:`BRINGUP_ALLOWANCE_S` longer and the station still plans
    every step it was asked for (it ends the run). Among the SITL-like profiles the
    world runs in real time beside a payload, and the station's duration ends it.
    """
    if scenario.fleet.profile != "guided":
        return 0.0
    return BRINGUP_ALLOWANCE_S if any(v.autopilot == "px4" for v in scenario.vehicles) else 0.0
