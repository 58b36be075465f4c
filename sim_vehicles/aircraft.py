"""One emulated fixed-wing aircraft: eq. 3 dynamics, ArduPlane command semantics, streams.

The aircraft never reads a clock, owns no socket and knows no wire encoding: the
world (``fleet.py``) passes the vehicle-clock time ``t_s`` into every call, hands
it each received message as the event
:func:`muav_core.mavlink.vehicle_wire.vehicle_event_from_msg` makes of it, and
carries the replies it builds with :mod:`muav_core.mavlink.translate`.

Dynamics (fixed design, shared with ``muav simulate``)
------------------------------------------------------
At the radar epoch ``t_k = k dt`` the state is ``S_k``. The command in force
over ``[t_k, t_k + dt]`` is held as a list of *segments* ``(offset_s, cmd_rad)``
from ``t_k``; ``S_{k+1}`` is :func:`muav_core.vehicle.advance_model` through them
(eq. 3's :func:`~muav_core.vehicle.advance`, or the bank-limited turn). In
GUIDED with a heading hold and lockstep there is exactly one segment, so
``S_{k+1} = advance(S_k, cmd_k, alpha, dt, wind)``: one call of length ``dt``,
bit for bit what the in-process simulation computes. Telemetry between epochs is
``advance(S_k, cmd, alpha, t - t_k)`` and never alters the chain. A command is
the decoded wire value (:func:`muav_core.mavlink.translate.decode_heading_rad`,
equal to ``vehicle.command_on_wire``); before the first one the aircraft holds
its initial heading.

* lockstep: a heading command received before this aircraft's ``MUAV_STEP``
  for the current epoch applies from ``t_k``; one received after it applies from
  ``t_{k+1}`` (:meth:`Aircraft.begin_epoch`).
* realtime: a command applies from the moment it arrives (a new segment), as on
  a real aircraft.

ArduPlane semantics (docs/conventions.md)
-----------------------------------------
* Starts airborne, armed, in GUIDED holding its initial heading (``profile =
  "guided"``).
* ``MAV_CMD_GUIDED_CHANGE_HEADING`` (COMMAND_LONG or COMMAND_INT): FAILED outside
  GUIDED; DENIED for param2 outside [0, 360) or non-finite, or param1 not 0/1/2;
  ACCEPTED otherwise. param1 = 0 (course over ground) is turned into a heading
  through the wind triangle; 2 cancels the hold (the plane circles). The turn
  follows the vehicle's ``turn_model``: eq. 3 (``alpha_psi``), or the bank-limited
  turn whose lateral acceleration limit is param3
  (:func:`muav_core.vehicle.advance_model`).
* Mode changes (SET_MODE, MAV_CMD_DO_SET_MODE): MANUAL, CIRCLE, RTL, LOITER,
  GUIDED accepted; TAKEOFF FAILED (airborne profile); any other FAILED. Any
  mode change drops the heading hold; entering GUIDED circles where it entered.
* Arming: arm ACCEPTED (already armed); disarm in flight FAILED unless forced
  (param2 = 21196).
* Commands addressed to another system (or component other than 0/1) are
  ignored without an answer; unknown commands get UNSUPPORTED.
* GCS failsafe: armed by the first ground-station HEARTBEAT (sysid 255, as
  ArduPilot hears only ``MAV_GCS_SYSID``; in lockstep ``MUAV_STEP`` counts too). After
  ``fleet.gcs_timeout_s`` of vehicle time without one, GUIDED is left for
  LOITER about the current position, announced by STATUSTEXT and shown in the
  HEARTBEAT (custom_mode 12, MAV_STATE_CRITICAL). When heartbeats resume it says
  "Cleared" and stays in LOITER (ArduPlane does).
* Streams: HEARTBEAT and SYSTEM_TIME at 1 Hz, SYS_STATUS, GLOBAL_POSITION_INT,
  ATTITUDE and VFR_HUD at ``fleet.telemetry_hz``. ``MAV_CMD_SET_MESSAGE_INTERVAL``
  (-1 off, 0 default, > 0 interval) and ``MAV_CMD_GET_MESSAGE_INTERVAL`` work for
  those; ``MAV_CMD_REQUEST_MESSAGE`` sends any of them once, plus
  AUTOPILOT_VERSION, HOME_POSITION and STATUSTEXT (the input-error counters).
* Hostile input (an unsigned link lets anyone send as any system; each rule
  keeps one forged packet from steering the aircraft, and what it drops is
  counted in ``rejected`` by reason, in the fleet's report, and said once per
  reason in the log):

  - ``not_gcs``: what steers (heading, mode, arming, altitude, SET_MODE,
    MUAV_STEP, PARAM_SET, mission upload) is taken only from the ground
    station's system id (:attr:`Aircraft.gcs_sysid`: 255 here, the parameter
    ``MAV_GCS_SYSID`` in the ``arduplane`` profile) or from the aircraft's own
    system id (its components), and ignored without an answer otherwise: the
    ground station is the one system that flies the team. This is ArduPilot with
    ``MAV_OPTIONS`` bit 0 set (accept MAVLink only from ``MAV_GCS_SYSID``), except
    that read-only requests stay open to every system: GET_MESSAGE_INTERVAL,
    REQUEST_MESSAGE, AUTOPILOT_CAPABILITIES, PARAM_REQUEST_*, and a
    SET_MESSAGE_INTERVAL that makes a stream faster (a radar payload, sysid 254,
    asks for its positions so); switching a stream off or slowing it is the
    station's alone. HEARTBEATs from other systems do not feed the failsafe.
  - ``step_ahead``: ``MUAV_STEP`` with ``time_usec`` beyond the current epoch
    ``t_k``. A ground station can only answer the epoch whose radar it has read,
    so a step ahead is never genuine; accepted, it would release every later
    step at once (the lockstep world would run free of the station and defer
    each command a step). A rejected step is no heartbeat either.
  - Times: the aircraft never takes a time from its peer. Its clock is the
    world's (``t_s`` passed in); SYSTEM_TIME and TIMESYNC are not read (counted
    in ``ignored_type``), so no reported time can move it.

* Bad input never stops it: non-finite command fields, ignored and rejected
  commands are counted (``counters``); link-level errors come from the link's
  :class:`~muav_core.mavlink.links.LinkStats` and are reported in SYS_STATUS
  (``errors_comm`` and ``errors_count1..4``) and STATUSTEXT on request.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from muav_core import vehicle
from muav_core.config import Scenario, VehicleInit
from muav_core.geometry import wrap_pi_scalar
from muav_core.mavlink import events as rx
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from muav_core.mavlink import vehicle_wire as vw
from muav_core.mavlink.framing import LinkStats
from muav_core.types import VehicleState

Message = Any

GRAVITY_MPS2 = 9.80665
LOITER_RADIUS_M = 60.0  # ArduPlane WP_LOITER_RAD default
CONTROL_INTERVAL_S = 0.1  # guidance update rate outside a GUIDED heading hold
FORCE_DISARM_MAGIC = 21196.0

MSG_HEARTBEAT = tr.MSG_ID_HEARTBEAT
MSG_SYS_STATUS = tr.MSG_ID_SYS_STATUS
MSG_SYSTEM_TIME = tr.MSG_ID_SYSTEM_TIME
MSG_ATTITUDE = tr.MSG_ID_ATTITUDE
MSG_GLOBAL_POSITION_INT = tr.MSG_ID_GLOBAL_POSITION_INT
MSG_VFR_HUD = tr.MSG_ID_VFR_HUD
MSG_AUTOPILOT_VERSION = tr.MSG_ID_AUTOPILOT_VERSION
MSG_HOME_POSITION = tr.MSG_ID_HOME_POSITION
MSG_STATUSTEXT = tr.MSG_ID_STATUSTEXT
MSG_SET_MODE = tr.MSG_ID_SET_MODE  # COMMAND_ACK.command answering SET_MODE, as ArduPilot does
NOT_GCS = "not_gcs"
"""Rejection: steering input from a system that is not the ground station."""
STEP_AHEAD = "step_ahead"
"""Rejection: a MUAV_STEP for an epoch the aircraft has not reached."""

STREAMED = (
    MSG_HEARTBEAT,
    MSG_SYSTEM_TIME,
    MSG_SYS_STATUS,
    MSG_GLOBAL_POSITION_INT,
    MSG_ATTITUDE,
    MSG_VFR_HUD,
)
REQUESTABLE = (*STREAMED, MSG_AUTOPILOT_VERSION, MSG_HOME_POSITION, MSG_STATUSTEXT)

_MODES_ACCEPTED = (
    tr.PlaneMode.MANUAL,
    tr.PlaneMode.CIRCLE,
    tr.PlaneMode.RTL,
    tr.PlaneMode.LOITER,
    tr.PlaneMode.GUIDED,
)


@dataclass
class Stream:
    """A periodic message: emitted at ``t = n * interval_s`` for n = 0, 1, ..."""

    default_interval_s: float
    interval_s: float | None
    n: int = 0

    def next_due_s(self) -> float:
        return math.inf if self.interval_s is None else self.n * self.interval_s

    def set_interval(self, interval_s: float | None, t_s: float) -> None:
        self.interval_s = interval_s
        if interval_s is not None:  # next boundary strictly after now
            self.n = math.floor(t_s / interval_s + 1e-9) + 1


@dataclass(frozen=True)
class Start:
    """How an aircraft starts; each None takes the scenario's value.

    Attributes
    ----------
    turn_model : vehicle.TurnModel, optional
        The turn it flies (default: the scenario vehicle's).
    airspeed_mps : float, optional
        Initial airspeed (default: the vehicle's ``speed_mps``; 0 parked).
    alt_m : float, optional
        Initial height above the base (default: the vehicle's ``alt_m``).
    mode : tr.PlaneMode
        Initial ArduPlane mode.
    armed : bool
        Initially armed.
    hold_heading : bool
        Holds its initial heading (a GUIDED heading hold) from the start.
    stream_interval_s : float, optional
        Default interval of every stream (default: HEARTBEAT and SYSTEM_TIME 1 s,
        the rest at ``fleet.telemetry_hz``).
    """

    turn_model: vehicle.TurnModel | None = None
    airspeed_mps: float | None = None
    alt_m: float | None = None
    mode: tr.PlaneMode = tr.PlaneMode.GUIDED
    armed: bool = True
    hold_heading: bool = True
    stream_interval_s: float | None = None


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class Aircraft:
    """One emulated ArduPlane in GUIDED, driven by the world with explicit times.

    Parameters
    ----------
    sysid : int
        MAVLink system id (1..N); also the receiver id of its radar measurements.
    init : VehicleInit
        Initial state and autopilot constant.
    scenario : Scenario
        dt, wind, base origin and fleet settings.
    lockstep : bool
        Whether commands are latched by ``MUAV_STEP`` (module docstring).
    unix_epoch_usec : int
        UNIX time of ``t = 0`` for SYSTEM_TIME (0 = unknown).
    """

    carries_radar = True
    """The world sends this aircraft's radar measurement at every epoch."""

    def __init__(
        self,
        sysid: int,
        init: VehicleInit,
        scenario: Scenario,
        lockstep: bool,
        unix_epoch_usec: int = 0,
        *,
        start: Start | None = None,
    ) -> None:
        st0 = start or Start()
        self.sysid = sysid
        self.init = init
        self.alpha_psi = init.alpha_psi
        self.turn_model = (vehicle.turn_model_for(init, scenario.fleet.heading_accel_mps2)
                           if st0.turn_model is None else st0.turn_model)  # fmt: skip
        self.alt_m = init.alt_m if st0.alt_m is None else st0.alt_m
        self.dt_s = scenario.dt_s
        self.wind_n_mps = scenario.wind.vn_mps
        self.wind_e_mps = scenario.wind.ve_mps
        self.origin = scenario.base.origin
        self.gcs_timeout_s = scenario.fleet.gcs_timeout_s
        self.lockstep = lockstep
        self.unix_epoch_usec = unix_epoch_usec
        self.alive = True

        h0 = wrap_pi_scalar(math.radians(init.heading_deg))
        speed_mps = init.speed_mps if st0.airspeed_mps is None else st0.airspeed_mps
        self._S = VehicleState(init.north_m, init.east_m, h0, speed_mps)
        self.epoch_k = 0
        self.epoch_t_s = 0.0
        self._segments: list[tuple[float, float]] = [(0.0, h0)]
        # state_at(t) for the latest t asked: the messages of one instant (position,
        # attitude, HUD) share one advance. Invalidated whenever the chain or the
        # segments change, so it never alters what is computed, only how often.
        self._memo_t_s = math.nan
        self._memo_state = self._S
        self._deferred_cmd: float | None = None
        self.released_usec = -1  # highest MUAV_STEP time_usec received

        self.mode = st0.mode
        self.armed = st0.armed
        self.guided_heading_rad: float | None = h0 if st0.hold_heading else None
        self.heading_accel_mps2 = scenario.fleet.heading_accel_mps2
        self.loiter_center: tuple[float, float] | None = None
        self._next_control_n = 0

        self.gcs_seen = False
        self.last_gcs_t_s = 0.0
        self.failsafe = False

        fast_s = 1.0 / scenario.fleet.telemetry_hz
        slow_s = 1.0
        if st0.stream_interval_s is not None:
            fast_s = slow_s = st0.stream_interval_s
        self.streams: dict[int, Stream] = {
            MSG_HEARTBEAT: Stream(slow_s, slow_s),
            MSG_SYSTEM_TIME: Stream(slow_s, slow_s),
            MSG_SYS_STATUS: Stream(fast_s, fast_s),
            MSG_GLOBAL_POSITION_INT: Stream(fast_s, fast_s),
            MSG_ATTITUDE: Stream(fast_s, fast_s),
            MSG_VFR_HUD: Stream(fast_s, fast_s),
        }
        self.counters: dict[str, int] = {
            "non_finite": 0,
            "denied": 0,
            "failed": 0,
            "unsupported": 0,
            "accepted": 0,
            "other_target": 0,
            "stale_step": 0,
            "ignored_type": 0,
        }
        self.rejected: dict[str, int] = {}
        """Input dropped because it must not act, by reason (module docstring, Hostile input)."""
        self.link_stats: LinkStats | None = None
        self._sys_status_key: tuple[int, ...] | None = None
        self._sys_status: Message = None
        self.log: list[str] = []  # human-readable events the world prints and clears
        # What each event heard does: a table by event type (a profile adds its own).
        self._on: dict[type, Callable[[Any, float], list[Message]]] = {
            rx.HeartbeatEvent: self._on_heartbeat,
            vw.CommandEvent: self._on_command,
            vw.SetModeEvent: self._on_set_mode,
            vw.StepEvent: self._on_step,
        }

    # ------------------------------------------------------------------ dynamics

    @property
    def state(self) -> VehicleState:
        """``S_k``, the state at the current epoch ``t_k``."""
        return self._S

    @property
    def command_rad(self) -> float:
        """The heading command in force now (the last segment's)."""
        return self._segments[-1][1]

    @property
    def segments(self) -> tuple[tuple[float, float], ...]:
        """Command segments ``(offset_s, cmd_rad)`` of the current epoch."""
        return tuple(self._segments)

    def state_at(self, t_s: float) -> VehicleState:
        """State at ``t_s`` in ``[t_k, t_k + dt]`` from ``S_k`` through the segments."""
        if t_s == self._memo_t_s:
            return self._memo_state
        st = self._advance_to(t_s - self.epoch_t_s)
        self._memo_t_s = t_s
        self._memo_state = st
        return st

    def _advance_to(self, offset_s: float, full_step: bool = False) -> VehicleState:
        segs = self._segments
        S = self._S
        wn, we = self.wind_n_mps, self.wind_e_mps
        if len(segs) == 1:
            dur = self.dt_s if full_step else offset_s
            return vehicle.advance_model(S, segs[0][1], self.turn_model, dur, wn, we)
        end_all = self.dt_s if full_step else offset_s
        for i, (start, cmd) in enumerate(segs):
            if start >= end_all:
                break
            end = segs[i + 1][0] if i + 1 < len(segs) else end_all
            end = min(end, end_all)
            S = vehicle.advance_model(S, cmd, self.turn_model, end - start, wn, we)
        return S

    def _command_at(self, offset_s: float) -> float:
        cmd = self._segments[0][1]
        for start, c in self._segments:
            if start <= offset_s:
                cmd = c
        return cmd

    def set_command(self, t_s: float, cmd_rad: float) -> None:
        """The command in force from ``t_s`` (within the current epoch) on."""
        offset = min(max(t_s - self.epoch_t_s, 0.0), self.dt_s)
        self._memo_t_s = math.nan
        segs = self._segments
        # A command stamped at or before the last segment's start supersedes it.
        while len(segs) > 1 and segs[-1][0] >= offset:
            segs.pop()
        if segs[-1][0] >= offset:
            segs[-1] = (segs[-1][0], cmd_rad)
        else:
            segs.append((offset, cmd_rad))

    def begin_epoch(self, k: int) -> None:
        """Advance the chain to ``t_k``: ``S_k = advance(S_{k-1}, ...)`` over one full step."""
        if k != self.epoch_k + 1:
            raise ValueError(f"epoch {k} after {self.epoch_k}")
        self._S = self._advance_to(self.dt_s, full_step=True)
        self._memo_t_s = math.nan
        last = self._segments[-1][1]
        if self._deferred_cmd is not None:
            last = self._deferred_cmd
            self._deferred_cmd = None
        self.epoch_k = k
        self.epoch_t_s = k * self.dt_s
        self._segments = [(0.0, last)]

    def released_for(self, time_usec: int) -> bool:
        """Has the ground station released (MUAV_STEP) the step at ``time_usec``?"""
        return self.released_usec >= time_usec

    def _apply_heading(self, t_s: float, cmd_rad: float) -> None:
        self.guided_heading_rad = cmd_rad
        if self.lockstep and self.released_for(tr.t_to_usec(self.epoch_t_s)):
            self._deferred_cmd = cmd_rad  # after MUAV_STEP: from the next step
        else:
            self.set_command(t_s, cmd_rad)

    # ------------------------------------------------------------------ guidance

    def next_control_s(self) -> float:
        """Next guidance tick (only outside a GUIDED heading hold)."""
        if self.mode == tr.PlaneMode.GUIDED and self.guided_heading_rad is not None:
            return math.inf
        if self.mode == tr.PlaneMode.MANUAL:
            return math.inf
        return self._next_control_n * CONTROL_INTERVAL_S

    def control(self, t_s: float) -> None:
        """Guidance tick at ``t_s``: circle ``loiter_center`` clockwise (LOITER/CIRCLE/RTL)."""
        self._next_control_n = math.floor(t_s / CONTROL_INTERVAL_S + 1e-9) + 1
        if self.loiter_center is None:
            return
        st = self.state_at(t_s)
        dn = st.north_m - self.loiter_center[0]
        de = st.east_m - self.loiter_center[1]
        d = math.hypot(dn, de)
        bearing = math.atan2(de, dn)
        # Vector field: tangent on the circle, turning inward the farther out it is.
        cmd = bearing + math.pi / 2 + math.atan2(d - LOITER_RADIUS_M, 0.5 * LOITER_RADIUS_M)
        self.set_command(t_s, wrap_pi_scalar(cmd))

    def _set_mode(self, mode: int, t_s: float) -> None:
        st = self.state_at(t_s)
        self.mode = tr.PlaneMode(mode)
        self.guided_heading_rad = None  # every mode change drops the hold (ArduPlane)
        self._deferred_cmd = None
        if self.mode == tr.PlaneMode.RTL:
            self.loiter_center = (0.0, 0.0)
        elif self.mode == tr.PlaneMode.MANUAL:
            self.loiter_center = None
            self.set_command(t_s, st.heading_rad)  # wings level: hold the heading
        else:
            self.loiter_center = (st.north_m, st.east_m)
        self._next_control_n = math.ceil(t_s / CONTROL_INTERVAL_S - 1e-9)
        self.log.append(f"mode {self.mode.name}")

    # ------------------------------------------------------------------ failsafe

    def _gcs_alive(self, t_s: float) -> list[Message]:
        out: list[Message] = []
        self.gcs_seen = True
        self.last_gcs_t_s = t_s
        if self.failsafe:
            self.failsafe = False
            out.append(tr.statustext_msg("GCS Failsafe Cleared", tr.SEVERITY_INFO))
            self.log.append("GCS failsafe cleared")
        return out

    def check_failsafe(self, t_s: float) -> list[Message]:
        """Trigger the GCS-loss failsafe if due at ``t_s``; returns its STATUSTEXT."""
        if not self.gcs_seen or self.failsafe:
            return []
        if t_s - self.last_gcs_t_s <= self.gcs_timeout_s:
            return []
        self.failsafe = True
        out = [tr.statustext_msg("Failsafe. Long event on: GCS lost", tr.SEVERITY_CRITICAL)]
        if self.mode == tr.PlaneMode.GUIDED:
            self._set_mode(tr.PlaneMode.LOITER, t_s)
            out.append(tr.statustext_msg("Flight mode = LOITER (GCS failsafe)", tr.SEVERITY_INFO))
        self.log.append(f"GCS failsafe at t={t_s:.1f}s, mode {self.mode.name}")
        return out

    # ------------------------------------------------------------------ input

    @property
    def gcs_sysid(self) -> int:
        """The ground station's system id: the only other system that may steer (255)."""
        return tr.GCS_SYSID

    def _from_gcs(self, sysid: int) -> bool:
        """Sent by the ground station, or by a component of this aircraft (ArduPilot's own)."""
        return sysid in (self.gcs_sysid, self.sysid)

    def _reject(self, why: str, detail: str) -> list[Message]:
        """Drop a message that must not act (module docstring, Hostile input); count it."""
        n = self.rejected.get(why, 0)
        self.rejected[why] = n + 1
        if n == 0:  # said once per reason: a flood must not flood the log too
            self.log.append(f"rejected ({why}): {detail}; counted in the report")
        return []

    def _open_command(self, cmd: vw.CommandEvent) -> bool:
        """May a system other than the ground station send this command? (Read-only ones.)"""
        c = cmd.command
        if c in (tr.CMD_GET_MESSAGE_INTERVAL, tr.CMD_REQUEST_MESSAGE,
                 tr.CMD_REQUEST_AUTOPILOT_CAPABILITIES):  # fmt: skip
            return True
        if c == tr.CMD_SET_MESSAGE_INTERVAL:
            # A payload may ask for a stream faster, never slower or off (the station's).
            p = cmd.params
            stream = self.streams.get(int(p[0])) if _finite(p[0], p[1]) else None
            if stream is None or not p[1] > 0.0:
                return False
            now_s = stream.interval_s
            return now_s is None or max(p[1] * 1e-6, 0.01) <= now_s
        return False

    def handle(self, ev: vw.VehicleEvent, t_s: float) -> list[Message]:
        """React to one event heard at ``t_s``; returns the replies to send.

        ``ev`` is what :func:`muav_core.mavlink.vehicle_wire.vehicle_event_from_msg`
        made of a received message; an event this aircraft does not act on is
        counted (``ignored_type``).
        """
        on = self._on.get(type(ev))
        if on is None:
            self.counters["ignored_type"] += 1
            return []
        return on(ev, t_s)

    def _on_heartbeat(self, ev: rx.HeartbeatEvent, t_s: float) -> list[Message]:
        if ev.sysid == self.gcs_sysid:  # ArduPilot's failsafe hears MAV_GCS_SYSID only
            return self._gcs_alive(t_s)
        return []

    def _on_command(self, cmd: vw.CommandEvent, t_s: float) -> list[Message]:
        if cmd.target_system not in (0, self.sysid) or cmd.target_component not in (0, 1):
            self.counters["other_target"] += 1
            return []
        if not self._from_gcs(cmd.sysid) and not self._open_command(cmd):
            return self._reject(NOT_GCS, f"command {cmd.command} from system {cmd.sysid}")
        return self._handle_command(cmd, t_s)

    def _on_set_mode(self, ev: vw.SetModeEvent, t_s: float) -> list[Message]:
        if ev.target_system != self.sysid:
            self.counters["other_target"] += 1
            return []
        if not self._from_gcs(ev.sysid):
            return self._reject(NOT_GCS, f"SET_MODE from system {ev.sysid}")
        result = self._mode_result(float(ev.custom_mode), t_s)
        return [self._ack(MSG_SET_MODE, result, ev.sysid, ev.compid)]

    def _on_step(self, ev: vw.StepEvent, t_s: float) -> list[Message]:
        if ev.target_system not in (0, self.sysid):
            self.counters["other_target"] += 1
            return []
        if not self._from_gcs(ev.sysid):
            return self._reject(NOT_GCS, f"MUAV_STEP from system {ev.sysid}")
        now_usec = tr.t_to_usec(self.epoch_t_s)
        if ev.time_usec > now_usec:
            return self._reject(STEP_AHEAD, f"MUAV_STEP for t={ev.time_usec / 1e6:.6g} s "
                                f"at epoch t={self.epoch_t_s:.6g} s")  # fmt: skip
        if ev.time_usec < self.released_usec:
            self.counters["stale_step"] += 1
        self.released_usec = max(self.released_usec, ev.time_usec)
        return self._gcs_alive(t_s) if self.lockstep else []

    def _ack(self, command: int, result: int, sysid: int, compid: int) -> Message:
        key = {
            tr.RESULT_ACCEPTED: "accepted",
            tr.RESULT_DENIED: "denied",
            tr.RESULT_FAILED: "failed",
            tr.RESULT_UNSUPPORTED: "unsupported",
        }.get(result)
        if key:
            self.counters[key] += 1
        return tr.command_ack_msg(command, result, sysid, compid)

    def _mode_result(self, mode_f: float, t_s: float) -> int:
        if not math.isfinite(mode_f):
            self.counters["non_finite"] += 1
            return tr.RESULT_DENIED
        mode = int(mode_f)
        if mode != mode_f or mode not in _MODES_ACCEPTED:
            return tr.RESULT_FAILED
        if mode != self.mode:
            self._set_mode(mode, t_s)
        return tr.RESULT_ACCEPTED

    def _handle_command(self, cmd: vw.CommandEvent, t_s: float) -> list[Message]:
        """A COMMAND_LONG / COMMAND_INT addressed to us, from a sender allowed to send it."""
        if not _finite(*cmd.params):
            self.counters["non_finite"] += 1
        p = cmd.params
        out: list[Message] = []
        c = cmd.command
        result = tr.RESULT_UNSUPPORTED
        if c == tr.CMD_GUIDED_CHANGE_HEADING:
            result = self._change_heading(p[0], p[1], p[2], t_s)
        elif c == tr.CMD_DO_SET_MODE:
            if not _finite(p[0], p[1]):
                result = tr.RESULT_DENIED
            elif not int(p[0]) & tr.MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = tr.RESULT_FAILED
            else:
                result = self._mode_result(p[1], t_s)
        elif c == tr.CMD_ARM_DISARM:
            if not _finite(p[0], p[1]):
                result = tr.RESULT_DENIED
            elif p[0] == 1.0:
                result = tr.RESULT_ACCEPTED  # airborne profile: already armed
            elif p[0] == 0.0:
                if p[1] == FORCE_DISARM_MAGIC:
                    self.armed = False
                    result = tr.RESULT_ACCEPTED
                else:
                    out.append(tr.statustext_msg("Disarm: flying", tr.SEVERITY_WARNING))
                    result = tr.RESULT_FAILED
            else:
                result = tr.RESULT_DENIED
        elif c == tr.CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(p[0], p[1], t_s)
        elif c == tr.CMD_GET_MESSAGE_INTERVAL:
            if _finite(p[0]) and int(p[0]) in self.streams:
                s = self.streams[int(p[0])]
                out.append(tr.message_interval_msg(int(p[0]), s.interval_s))
                result = tr.RESULT_ACCEPTED
            else:
                result = tr.RESULT_DENIED
        elif c == tr.CMD_REQUEST_MESSAGE:
            if _finite(p[0]) and int(p[0]) in REQUESTABLE:
                out.append(self.message(int(p[0]), t_s))
                result = tr.RESULT_ACCEPTED
            else:
                result = tr.RESULT_DENIED
        elif c == tr.CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            out.append(self.message(MSG_AUTOPILOT_VERSION, t_s))
            result = tr.RESULT_ACCEPTED
        ack = self._ack(c, result, cmd.sysid, cmd.compid)
        return [ack, *out]

    def _change_heading(self, p1: float, p2: float, p3: float, t_s: float) -> int:
        if self.mode != tr.PlaneMode.GUIDED:
            return tr.RESULT_FAILED
        req = vw.decode_heading_change(p1, p2, p3)
        if req.result != tr.RESULT_ACCEPTED:
            self.log.append(f"heading command denied: {req.reason}")
            return req.result
        self.heading_accel_mps2 = req.accel_mps2
        if req.accel_mps2 != self.turn_model.lateral_accel_mps2:
            # The whole current step is flown with the new limit (the ground station
            # sends one p3 throughout, so this happens at most once).
            self.turn_model = replace(self.turn_model, lateral_accel_mps2=req.accel_mps2)
            self._memo_t_s = math.nan
        if req.heading_type == tr.HEADING_TYPE_DEFAULT:
            st = self.state_at(t_s)
            self.guided_heading_rad = None
            self.loiter_center = (st.north_m, st.east_m)
            self._next_control_n = math.ceil(t_s / CONTROL_INTERVAL_S - 1e-9)
            return tr.RESULT_ACCEPTED
        cmd = req.heading_rad
        if req.heading_type == tr.HEADING_TYPE_COURSE_OVER_GROUND:
            cmd = self._heading_for_course(cmd)
        self._apply_heading(t_s, cmd)
        return tr.RESULT_ACCEPTED

    def _heading_for_course(self, course_rad: float) -> float:
        """Heading whose ground track is ``course_rad`` in the wind (wind triangle)."""
        if self.wind_n_mps == 0.0 and self.wind_e_mps == 0.0:
            return course_rad
        cross = -self.wind_n_mps * math.sin(course_rad) + self.wind_e_mps * math.cos(course_rad)
        ratio = max(-1.0, min(1.0, cross / self._S.airspeed_mps))
        return wrap_pi_scalar(course_rad - math.asin(ratio))

    def _set_interval(self, msg_id_f: float, interval_us: float, t_s: float) -> int:
        if not _finite(msg_id_f, interval_us):
            return tr.RESULT_DENIED
        msg_id = int(msg_id_f)
        stream = self.streams.get(msg_id)
        if stream is None:
            return tr.RESULT_DENIED
        if interval_us == -1.0:
            stream.set_interval(None, t_s)
        elif interval_us == 0.0:
            stream.set_interval(stream.default_interval_s, t_s)
        elif interval_us > 0.0:
            stream.set_interval(max(interval_us * 1e-6, 0.01), t_s)  # at most 100 Hz
        else:
            return tr.RESULT_DENIED
        return tr.RESULT_ACCEPTED

    # ------------------------------------------------------------------ output

    def next_stream_s(self) -> float:
        """Vehicle time of the next periodic message."""
        # Asked several times per aircraft per telemetry instant: inlined Stream.next_due_s.
        return min([math.inf if s.interval_s is None else s.n * s.interval_s
                    for s in self.streams.values()])  # fmt: skip

    def due_streams(self, t_s: float) -> list[Message]:
        """Periodic messages due at or before ``t_s`` (each stream at most once)."""
        out: list[Message] = []
        for msg_id in STREAMED:
            s = self.streams[msg_id]
            if s.interval_s is not None and s.next_due_s() <= t_s + 1e-9:
                out.append(self.message(msg_id, t_s))
                s.n = math.floor(t_s / s.interval_s + 1e-9) + 1
        return out

    def error_counts(self) -> tuple[int, int, int, int, int]:
        """(all rejected frames, bad CRC, unknown id, truncated + oversized, bad values)."""
        ls = self.link_stats or LinkStats()
        return (
            ls.rejected,
            ls.bad_crc,
            ls.unknown_id,
            ls.truncated + ls.oversized,
            self.counters["non_finite"],
        )

    def error_text(self) -> str:
        ls = self.link_stats or LinkStats()
        return (
            f"rx bad crc{ls.bad_crc} unk{ls.unknown_id} trunc{ls.truncated} "
            f"over{ls.oversized} nan{self.counters['non_finite']} junk{ls.junk_bytes}"
        )

    def message(self, msg_id: int, t_s: float) -> Message:
        """Build message ``msg_id`` describing the aircraft at ``t_s``."""
        if msg_id == MSG_HEARTBEAT:
            status = tr.STATE_CRITICAL if self.failsafe else None
            return tr.heartbeat_msg(self.mode, self.armed, status)
        if msg_id == MSG_SYSTEM_TIME:
            return tm.system_time_msg(t_s, self.unix_epoch_usec)
        if msg_id == MSG_SYS_STATUS:
            e = self.error_counts()
            if e != self._sys_status_key:  # unchanged counters: the same message (10 Hz)
                self._sys_status_key = e
                self._sys_status = tm.sys_status_msg(True, 5.0, e[0], (e[1], e[2], e[3], e[4]))
            return self._sys_status
        if msg_id == MSG_HOME_POSITION:
            return tm.home_position_msg(self.origin, t_s)
        if msg_id == MSG_AUTOPILOT_VERSION:
            return tm.autopilot_version_msg(self.sysid)
        if msg_id == MSG_STATUSTEXT:
            return tr.statustext_msg(self.error_text(), tr.SEVERITY_INFO)
        st = self.state_at(t_s)
        if msg_id == MSG_GLOBAL_POSITION_INT:
            vn, ve = vehicle.ground_velocity(st, self.wind_n_mps, self.wind_e_mps)
            return tm.global_position_msg(t_s, st.north_m, st.east_m, -self.alt_m, vn, ve, 0.0,
                                          self.origin)  # fmt: skip
        cmd = self._command_at(t_s - self.epoch_t_s)
        yaw_rate = vehicle.turn_rate_now(st, cmd, self.turn_model)
        if msg_id == MSG_ATTITUDE:
            if self.turn_model.kind == "bank-limited":
                roll = self.turn_model.bank_rad(st)
            else:
                roll = math.atan(st.airspeed_mps * yaw_rate / GRAVITY_MPS2)
            return tm.attitude_msg(t_s, roll, 0.0, st.heading_rad, yaw_rate)
        if msg_id == MSG_VFR_HUD:
            vn, ve = vehicle.ground_velocity(st, self.wind_n_mps, self.wind_e_mps)
            return tm.vfr_hud_msg(st.airspeed_mps, math.hypot(vn, ve), st.heading_rad,
                                  self.origin[2] + self.alt_m)  # fmt: skip
        raise KeyError(msg_id)
