"""Measure PX4 SITL from a ground station's side, and record its calibration flight.

``python -m muav.px4probe COMMAND`` starts its own PX4 instances
(:mod:`muav.px4sitl`) in a loopback-only network namespace of its own
(``unshare -rn``; ``--no-netns`` when already in one), talks to them over muav's
own links and prints one JSON object of what it measured:

``record``
    Bring one aircraft up (:func:`bring_up`: the wire sequence muav's ground station
    is to send) and fly :data:`muav.calibrate.SEQUENCE` with the heading
    set-point of :mod:`muav_core.mavlink.px4` (Hold + ``MAV_CMD_DO_REPOSITION``, re-sent
    every simulated second), writing the trimmed tlog
    (``tests/data/px4_heading_steps.tlog`` by default).
``compare`` / ``fit``
    Score the bank-limited first-order model against a recorded tlog, with the
    ``px4`` constants (:data:`PX4_MODEL`) or fitted afresh by
    :func:`muav.calibrate.fit`.
``speed``
    For ``--count`` instances at each ``--factors``: the simulated time reached per
    host second while every aircraft flies, and the time each takes to come within
    5 degrees of a 90-degree and of a 180-degree heading step.
``links``
    The station's link (GCS port) and the payload's (Onboard API port) to the same
    aircraft at once: telemetry on each, a command ACKed on each.
``dll``
    The ground station goes silent (no HEARTBEAT, nothing) while the aircraft flies
    in Hold: ``NAV_DLL_ACT``/``COM_DL_LOSS_T`` read first, then what PX4 says and
    does, and when (``--param NAV_DLL_ACT=2`` to see a configured action).
``signing``
    SETUP_SIGNING sent; PX4's frames checked for signatures; a command signed with
    a key PX4 was never given sent, to see whether it is acted on.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from muav import calibrate
from muav.px4sitl import (
    STALL_TEXTS,
    Px4Error,
    Px4Team,
    find_px4_dir,
    netns_argv,
    plan_instances,
    unshare_works,
)
from muav_core import vehicle
from muav_core.mavlink import events as rx
from muav_core.mavlink import px4, signing
from muav_core.mavlink import translate as tr
from muav_core.mavlink import vehicle_wire as vw
from muav_core.mavlink.framing import TlogWriter
from muav_core.mavlink.links import open_link
from muav_core.mavlink.local_links import read_tlog
from muav_core.mavlink.transport import Link
from muav_core.sources import load_scenario

Message = Any
REPO = Path(__file__).resolve().parents[1]
DEFAULT_TLOG = REPO / "tests" / "data" / "px4_heading_steps.tlog"
TAKEOFF_REL_M = 100.0
"""Take-off height above home [m], as the ArduPlane recording's."""
TELEMETRY_HZ = 10.0
MSG_ATTITUDE = 30
MSG_GLOBAL_POSITION_INT = 33
MSG_VFR_HUD = 74
MSG_SYS_STATUS = 1
MSG_HOME_POSITION = 242
QUIETED = (31, 32, 36, 83, 85)
"""ATTITUDE_QUATERNION, LOCAL_POSITION_NED, SERVO_OUTPUT_RAW, ATTITUDE_TARGET and
POSITION_TARGET_LOCAL_NED: streamed at 50 Hz by PX4's SITL start-up, unused by muav,
stopped (interval -1) so the link carries what the station reads."""
READ_PARAMS = ("FW_AIRSPD_TRIM", "FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "FW_R_LIM", "NAV_DLL_ACT",
               "COM_DL_LOSS_T", "NAV_LOITER_RAD", "COM_OF_LOSS_T", "COM_OBL_RC_ACT",
               "MAV_SYS_ID", "MIS_TAKEOFF_ALT")  # fmt: skip
KEEP = calibrate.KEEP | {"HOME_POSITION", "STATUSTEXT"}


@dataclass
class State:
    """What the client has heard from one aircraft (vehicle time: PX4's ``time_boot_ms``)."""

    t_boot_s: float = 0.0
    mode: int = -1
    armed: bool = False
    system_status: int = 0
    prearm: bool = False
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan
    rel_alt_m: float = math.nan
    course_deg: float = math.nan
    home_alt_m: float | None = None
    heartbeat: rx.HeartbeatEvent | None = None
    acks: dict[int, int] = field(default_factory=dict)
    params: dict[str, Message] = field(default_factory=dict)
    texts: list[tuple[float, int, str]] = field(default_factory=list)
    modes: list[tuple[float, str, bool]] = field(default_factory=list)
    counts: collections.Counter[str] = field(default_factory=collections.Counter)
    total: collections.Counter[str] = field(default_factory=collections.Counter)
    signed_rx: int = 0
    frames_rx: int = 0


class Client:
    """One link to one PX4 aircraft, as a ground station (sysid 255) or a payload.

    Parameters
    ----------
    url : str
    sysid : int
        The aircraft's system id.
    tlog : TlogWriter, optional
        Every packet, stamped with host time.
    source : tuple of int
        Our (system, component).
    """

    def __init__(self, url: str, sysid: int, tlog: TlogWriter | None = None,
                 source: tuple[int, int] = (255, 190)) -> None:  # fmt: skip
        self.link: Link = open_link(url, *source)
        self.sysid = sysid
        self.st = State()
        self.heartbeats = True
        self._hb_wall = 0.0
        self.source = source
        if tlog is not None:
            self.link.log_to(tlog, lambda: int(time.time() * 1e6))

    def heartbeat(self) -> Message:
        if self.source[1] == tr.COMP_ID_PERIPHERAL:
            return tr.payload_heartbeat_msg()
        return tr.gcs_heartbeat_msg()

    def pump(self, wall_s: float = 0.02) -> None:
        """Receive for ``wall_s``; a HEARTBEAT every 0.5 s of host time unless silenced."""
        end = time.monotonic() + wall_s
        while True:
            now = time.monotonic()
            if self.heartbeats and now - self._hb_wall >= 0.5:
                self._hb_wall = now
                self.link.send(self.heartbeat())
            for m in self.link.recv():
                self._on(m)
            if now >= end:
                return
            # Sleep until a packet comes (or the next heartbeat is due), not in a busy loop:
            # the probe shares the cores with the PX4 instances it measures.
            select.select([self.link.fileno()], [], [], min(end - now, 0.05))

    def _on(self, m: Message) -> None:
        st = self.st
        if m.get_srcSystem() != self.sysid:
            return
        typ = m.get_type()
        st.counts[typ] += 1
        st.total[typ] += 1
        st.frames_rx += 1
        buf = m.get_msgbuf()
        if buf and buf[0] == 0xFD and buf[2] & 0x01:  # incompat_flags: MAVLINK_IFLAG_SIGNED
            st.signed_rx += 1
        if m.get_srcComponent() != tr.COMP_ID_AUTOPILOT:
            return
        t = px4.vehicle_time_s(m)
        if t is not None:
            st.t_boot_s = max(st.t_boot_s, t)
        if typ == "HEARTBEAT":
            hb = rx.event_from_msg(m)
            assert isinstance(hb, rx.HeartbeatEvent)
            if hb.custom_mode != st.mode or hb.armed != st.armed:
                st.modes.append((st.t_boot_s, px4.mode_name(hb.custom_mode), hb.armed))
            st.heartbeat, st.mode, st.armed = hb, hb.custom_mode, hb.armed
            st.system_status = hb.system_status
        elif typ == "SYS_STATUS":
            status = rx.event_from_msg(m)
            st.prearm = isinstance(status, rx.SysStatusEvent) and status.prearm_ok
        elif typ == "GLOBAL_POSITION_INT":
            st.lat_deg, st.lon_deg = m.lat * 1e-7, m.lon * 1e-7
            st.alt_m, st.rel_alt_m = m.alt * 1e-3, m.relative_alt * 1e-3
            st.course_deg = math.degrees(math.atan2(m.vy, m.vx)) % 360.0
        elif typ == "HOME_POSITION":
            st.home_alt_m = m.altitude * 1e-3
        elif typ == "COMMAND_ACK":
            st.acks[int(m.command)] = int(m.result)
        elif typ == "PARAM_VALUE":
            st.params[tr.param_name(m)] = m
        elif typ == "STATUSTEXT":
            text_ev = rx.event_from_msg(m)
            if isinstance(text_ev, rx.StatusTextEvent):
                st.texts.append((st.t_boot_s, text_ev.severity, text_ev.text))

    def command(self, msg: Message, command: int, what: str, timeout_s: float = 20.0,
                accept: Callable[[int], bool] | None = None) -> int:  # fmt: skip
        """Send until ACCEPTED (or ``accept(result)``), re-sent every 1 s of host time."""
        ok = accept or (lambda r: r == tr.RESULT_ACCEPTED)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.st.acks.pop(command, None)
            self.link.send(msg)
            t1 = time.monotonic() + 1.0
            while time.monotonic() < t1 and command not in self.st.acks:
                self.pump()
            if command in self.st.acks and ok(self.st.acks[command]):
                return self.st.acks[command]
        raise RuntimeError(f"{what}: not accepted (last answer {self.st.acks.get(command)})")

    def wait(self, cond: Callable[[], bool], what: str, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end:
                raise RuntimeError(f"timed out waiting for {what}")
            self.pump()

    def wait_sim(self, dt_s: float, timeout_s: float) -> None:
        """Pump until PX4's clock advanced ``dt_s``."""
        t0 = self.st.t_boot_s
        self.wait(lambda: self.st.t_boot_s >= t0 + dt_s, f"{dt_s:g} s of PX4 time", timeout_s)

    def read_param(self, name: str, timeout_s: float = 3.0) -> Message | None:
        self.st.params.pop(name, None)
        self.link.send(tr.param_request_read_msg(self.sysid, name))
        end = time.monotonic() + timeout_s
        while name not in self.st.params and time.monotonic() < end:
            self.pump()
        return self.st.params.get(name)

    def heading(self, heading_deg: float, alt_amsl_m: float) -> Message:
        """One heading set-point (Hold + reposition) from the latest position."""
        msg = px4.heading_setpoint_command(self.sysid, self.st.lat_deg, self.st.lon_deg,
                                           math.radians(heading_deg), alt_amsl_m)  # fmt: skip
        self.st.acks.pop(px4.CMD_DO_REPOSITION, None)
        self.link.send(msg)
        return msg


class SensorStallError(RuntimeError):
    """PX4's simulated sensors stopped after arming (a PX4 SITL fault: restart it fresh)."""




@dataclass
class Timeline:
    """Host seconds since the link opened and PX4 seconds, at each bring-up step."""

    t0_wall: float = field(default_factory=time.monotonic)
    steps: list[dict[str, Any]] = field(default_factory=list)

    def mark(self, c: Client, what: str) -> None:
        self.steps.append({"step": what, "host_s": round(time.monotonic() - self.t0_wall, 2),
                           "px4_s": round(c.st.t_boot_s, 2)})  # fmt: skip


def bring_up(c: Client, tl: Timeline, rel_alt_m: float = TAKEOFF_REL_M,
             timeout_s: float = 240.0, params: Sequence[str] = READ_PARAMS) -> float:  # fmt: skip
    """Boot to flying in Hold at ``rel_alt_m`` above home; returns the hold altitude AMSL.

    The sequence (each step waits for the answer it names):

    1. HEARTBEAT to the GCS port (PX4 latches on to this socket); wait for PX4's
       HEARTBEAT (``autopilot`` 12).
    2. SET_MESSAGE_INTERVAL: GLOBAL_POSITION_INT and ATTITUDE at 10 Hz, VFR_HUD 2 Hz,
       SYS_STATUS 1 Hz, HOME_POSITION 0.5 Hz; the unused 50 Hz streams stopped.
    3. HOME_POSITION and the SYS_STATUS pre-arm bit.
    4. PARAM_REQUEST_READ of the limits (``FW_*``) and the failsafe parameters.
    5. NAV_TAKEOFF (p7 = home AMSL + ``rel_alt_m``) until ACCEPTED.
    6. ARM until ACCEPTED.
    7. Wait for AUTO.LOITER (Hold), armed, within 5 m of the altitude.
    """
    budget = time.monotonic() + timeout_s

    def left() -> float:
        return max(1.0, budget - time.monotonic())

    c.wait(lambda: c.st.heartbeat is not None, "PX4's HEARTBEAT", left())
    hb = c.st.heartbeat
    assert hb is not None
    if not px4.is_px4(hb):
        raise RuntimeError(f"not PX4: HEARTBEAT autopilot {hb.autopilot}")
    tl.mark(c, "heartbeat")
    for msg_id, hz in ((MSG_GLOBAL_POSITION_INT, TELEMETRY_HZ), (MSG_ATTITUDE, TELEMETRY_HZ),
                       (MSG_VFR_HUD, 2.0), (MSG_SYS_STATUS, 1.0), (MSG_HOME_POSITION, 0.5)):
        c.command(px4.set_message_interval_command(c.sysid, msg_id, hz),
                  tr.CMD_SET_MESSAGE_INTERVAL, f"SET_MESSAGE_INTERVAL {msg_id}", left())
    for msg_id in QUIETED:
        c.command(px4.set_message_interval_command(c.sysid, msg_id, None),
                  tr.CMD_SET_MESSAGE_INTERVAL, f"SET_MESSAGE_INTERVAL {msg_id} off", left())
    tl.mark(c, "intervals")
    c.wait(lambda: c.st.home_alt_m is not None and c.st.prearm, "home and pre-arm", left())
    tl.mark(c, "home+prearm")
    for name in params:
        c.read_param(name)
    tl.mark(c, "params")
    home = c.st.home_alt_m
    assert home is not None
    alt = home + rel_alt_m
    c.command(px4.takeoff_command(c.sysid, alt), tr.CMD_NAV_TAKEOFF, "NAV_TAKEOFF", left())
    tl.mark(c, "takeoff accepted")
    c.command(px4.arm_command(c.sysid), tr.CMD_ARM_DISARM, "arm", left())
    tl.mark(c, "armed")
    n_texts = len(c.st.texts)

    def airborne() -> bool:
        if any(any(x in text for x in STALL_TEXTS) for _t, _s, text in c.st.texts[n_texts:]):
            raise SensorStallError("PX4's simulated baro and compass stopped after arming")
        return c.st.rel_alt_m > 3.0

    c.wait(airborne, "airborne", left())
    tl.mark(c, "airborne")
    c.wait(lambda: c.st.mode == px4.HOLD and c.st.armed and c.st.rel_alt_m >= rel_alt_m - 5.0,
           "Hold at the take-off altitude", left())  # fmt: skip
    tl.mark(c, "hold")
    return alt


def fly_heading(c: Client, heading_deg: float, hold_s: float, alt_amsl_m: float,
                timeout_s: float) -> list[int]:  # fmt: skip
    """Re-send the heading set-point every PX4 second for ``hold_s`` PX4 seconds; ACK results."""
    results = []
    t0 = c.st.t_boot_s
    end = time.monotonic() + timeout_s
    k = 0
    while c.st.t_boot_s < t0 + hold_s:
        if c.st.t_boot_s >= t0 + k:
            c.heading(heading_deg, alt_amsl_m)
            k += 1
            t_ack = time.monotonic() + 1.0
            while px4.CMD_DO_REPOSITION not in c.st.acks and time.monotonic() < t_ack:
                c.pump()
            results.append(c.st.acks.get(px4.CMD_DO_REPOSITION, -1))
        c.pump()
        if time.monotonic() > end:
            raise RuntimeError(f"heading {heading_deg:g}: PX4's clock stalled")
    return results


def course_error_deg(c: Client, heading_deg: float) -> float:
    return abs((c.st.course_deg - heading_deg + 180.0) % 360.0 - 180.0)


def step_response(c: Client, heading_deg: float, alt_amsl_m: float, timeout_s: float,
                  hold_s: float = 20.0) -> float | None:  # fmt: skip
    """PX4 seconds from a heading step to the course within 5 degrees (None: never)."""
    t0 = c.st.t_boot_s
    reached: float | None = None
    end = time.monotonic() + timeout_s
    k = 0
    while c.st.t_boot_s < t0 + hold_s and time.monotonic() < end:
        if c.st.t_boot_s >= t0 + k:
            c.heading(heading_deg, alt_amsl_m)
            k += 1
        c.pump()
        if reached is None and course_error_deg(c, heading_deg) < 5.0:
            reached = c.st.t_boot_s - t0
    return reached


# ----------------------------------------------------------------------------- calibration


def record(px4_dir: Path, out: Path, speed_factor: float, log: Callable[[str], None]) -> dict[
    str, Any
]:
    """Fly :data:`calibrate.SEQUENCE` on one PX4 instance and write the trimmed tlog."""
    for attempt in range(2):
        try:
            return _record_once(px4_dir, out, speed_factor, log)
        except SensorStallError as exc:
            log(f"{exc}; restarting PX4 (attempt {attempt + 1})")
    return _record_once(px4_dir, out, speed_factor, log)


def _record_once(px4_dir: Path, out: Path, speed_factor: float,
                 log: Callable[[str], None]) -> dict[str, Any]:  # fmt: skip
    work = Path(tempfile.mkdtemp(prefix="muav-px4-calib-"))
    scenario = load_scenario(str(REPO / "scenarios" / "sitl-pair.toml"))
    inst = plan_instances(scenario, work, 1)[0]
    raw = work / "raw.tlog"
    info: dict[str, Any] = {}
    try:
        with Px4Team([inst], px4_dir, speed_factor), TlogWriter(raw) as tlog:
            c = Client(inst.gcs_url, inst.sysid, tlog)
            tl = Timeline()
            alt = bring_up(c, tl)
            info["bringup"] = tl.steps
            info["params"] = {n: px4.param_value(m) for n, m in c.st.params.items()}
            results: list[int] = []
            for hdg, hold in calibrate.SEQUENCE:
                results += fly_heading(c, hdg, hold, alt, timeout_s=10.0 * hold + 30.0)
                log(f"  heading {hdg:5.1f} held {hold:g} s, PX4 t={c.st.t_boot_s:.1f}s")
            info["reposition_acks"] = dict(collections.Counter(results))
            info["texts"] = c.st.texts[-20:]
            c.link.close()
        n = trim(raw, out)
        info["records"] = n
        info["bytes"] = out.stat().st_size
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return info


def trim(raw: Path, out: Path, hud_every: int = 4) -> int:
    """The records of :data:`KEEP` from the first PARAM_REQUEST_READ on (no own HEARTBEATs)."""
    return calibrate.trim(raw, out, hud_every, KEEP)


def load_recording(path: str | Path) -> calibrate.Recording:
    """A PX4 tlog as :class:`muav.calibrate.Recording`, for its ``score``/``fit``.

    Each reposition set-point becomes a heading command: its bearing from the
    position the station had when it sent it (the last GLOBAL_POSITION_INT before it
    in the log), at the PX4 time it was sent (the last telemetry time plus the host
    time since, times the measured speed factor), with the lateral acceleration
    ``g tan(FW_R_LIM)`` (PX4's set-point carries none: the bank limit bounds the turn).
    ``FW_R_LIM`` is also given as ``ROLL_LIMIT_DEG``, the name ``calibrate.fit`` reads.
    """
    att: list[tuple[float, float]] = []
    gps: list[tuple[float, float, float]] = []
    hud: list[float] = []
    params: dict[str, tuple[float, int, int, int]] = {}
    sent: list[tuple[float, int, float]] = []
    wall_boot: list[tuple[int, float]] = []
    last_boot, last_wall = math.nan, 0
    lat = lon = math.nan
    for t_us, was_sent, m in read_tlog(path):
        typ = m.get_type()
        if was_sent:
            if typ == "COMMAND_INT" and m.command == px4.CMD_DO_REPOSITION and math.isfinite(lat):
                sent.append((last_boot, t_us - last_wall, px4.setpoint_heading_rad(m, lat, lon)))
            continue
        if typ == "ATTITUDE":
            att.append((m.time_boot_ms / 1000.0, float(m.yaw)))
        elif typ == "GLOBAL_POSITION_INT":
            lat, lon = m.lat * 1e-7, m.lon * 1e-7
            gps.append((m.time_boot_ms / 1000.0, math.hypot(m.vx, m.vy) / 100.0, m.alt / 1000.0))
        elif typ == "VFR_HUD":
            hud.append(float(m.airspeed))
        elif typ == "PARAM_VALUE":
            params[tr.param_name(m)] = (float(px4.param_value(m)), int(m.param_type),
                                        int(m.param_index), int(m.param_count))  # fmt: skip
        if typ in ("ATTITUDE", "GLOBAL_POSITION_INT"):
            last_boot, last_wall = m.time_boot_ms / 1000.0, t_us
            wall_boot.append((t_us, last_boot))
    if not att or not sent or "FW_R_LIM" not in params:
        raise ValueError(f"{path}: no ATTITUDE, no reposition set-point or no FW_R_LIM")
    roll = params["FW_R_LIM"][0]
    params["ROLL_LIMIT_DEG"] = params["FW_R_LIM"]
    accel = vehicle.GRAVITY_MPS2 * math.tan(math.radians(roll))
    wb = np.array(wall_boot, dtype=np.float64)
    speedup = (wb[-1, 1] - wb[0, 1]) / ((wb[-1, 0] - wb[0, 0]) * 1e-6)
    commands = [(boot + dw * 1e-6 * speedup, hdg, accel) for boot, dw, hdg in sent]
    a = np.array(att, dtype=np.float64)
    g = np.array(gps, dtype=np.float64)
    in_seq = g[:, 0] >= commands[0][0]
    return calibrate.Recording(
        commands=tuple(commands), t_s=a[:, 0], heading_rad=a[:, 1], gps_t_s=g[:, 0],
        ground_speed_mps=g[:, 1], airspeed_mps=float(np.median(hud)) if hud else math.nan,
        alt_amsl_m=float(np.median(g[in_seq, 2])), params=params,
    )  # fmt: skip


def recorded_speed_mps(rec: calibrate.Recording) -> float:
    """Median ground speed over the scored sequence (SIH has no wind: the airspeed flown)."""
    sel = rec.gps_t_s >= rec.commands[1][0]
    return float(np.median(rec.ground_speed_mps[sel]))


PX4_MODEL = vehicle.TurnModel(kind="bank-limited", roll_limit_deg=50.0,
                              lateral_accel_mps2=vehicle.GRAVITY_MPS2 * math.tan(
                                  math.radians(50.0)),
                              heading_gain_per_s=0.5222, roll_tau_s=0.6333,
                              turn_efficiency=0.8889)  # fmt: skip
"""The bank-limited model fitted to ``tests/data/px4_heading_steps.tlog`` by
``python -m muav.px4probe fit`` (:func:`muav.calibrate.fit`'s grid, at
the recorded 13.6 m/s, ``FW_R_LIM`` 50 deg): the constants the ``px4`` emulation
profile is to fly, and the heading RMS it is held to (``docs/px4.md``)."""


def score_recording(rec: calibrate.Recording, model: vehicle.TurnModel | None = None) -> dict[
    str, Any
]:
    """Heading RMS of ``model`` (default :data:`PX4_MODEL`) and of eq. 3 at 10 m/s."""
    speed = recorded_speed_mps(rec)
    m = model or PX4_MODEL
    new = calibrate.score(rec, m, speed)
    old = calibrate.score(rec, calibrate.PAPER_MODEL, calibrate.PAPER_SPEED_MPS)
    return {
        "commands": len(rec.commands), "scored_s": round(new.t1_s - new.t0_s, 1),
        "speed_mps": round(speed, 3), "airspeed_mps": round(rec.airspeed_mps, 3),
        "model": {"k_per_s": m.heading_gain_per_s, "tau_s": m.roll_tau_s,
                  "eta": m.turn_efficiency, "roll_limit_deg": m.roll_limit_deg,
                  "max_rate_deg_s": round(math.degrees(m.max_rate_rad_s(speed)), 2)},
        "heading_rms_deg": round(new.heading_rms_deg, 3),
        "heading_max_deg": round(new.heading_max_deg, 2),
        "speed_error_mps": round(new.speed_error_mps, 3),
        "first_order_10mps_heading_rms_deg": round(old.heading_rms_deg, 2),
    }  # fmt: skip


# ----------------------------------------------------------------------------- measurements


def measure_speed(px4_dir: Path, count: int, factors: Sequence[float],
                  log: Callable[[str], None]) -> list[dict[str, Any]]:  # fmt: skip
    """Speed factor reached, and heading-step response, for ``count`` instances per factor."""
    scenario = load_scenario(str(REPO / "scenarios" / "sitl-pair.toml"))
    rows = []
    for factor in factors:
        for attempt in range(3):
            try:
                rows.append(_speed_once(px4_dir, scenario, count, factor, log))
                break
            except SensorStallError as exc:
                log(f"{exc}; restarting PX4 (attempt {attempt + 1})")
    return rows


def _speed_once(px4_dir: Path, scenario: Any, count: int, factor: float,
                log: Callable[[str], None]) -> dict[str, Any]:  # fmt: skip
    """One factor of :func:`measure_speed` (raises :class:`SensorStallError` for a retry)."""
    work = Path(tempfile.mkdtemp(prefix="muav-px4-speed-"))
    insts = plan_instances(scenario, work, count)
    try:
        with Px4Team(insts, px4_dir, factor):
            clients = [Client(i.gcs_url, i.sysid) for i in insts]
            alts = []
            for c in clients:  # start every link first: PX4's clocks start at boot anyway
                c.pump(0.1)
            for c in clients:
                tl = Timeline()
                alts.append(bring_up(c, tl, params=("FW_R_LIM",)))
            # Every link drained for a moment, so that no state is from before the
            # other aircraft's bring-up; then all fly together: +90, then a reversal.
            t_fresh = time.monotonic() + 2.0
            while time.monotonic() < t_fresh:
                for c in clients:
                    c.pump(0.01)
            t_wall0 = time.monotonic()
            b0 = [c.st.t_boot_s for c in clients]
            resp: list[list[float | None]] = [[] for _ in clients]
            for step in (90.0, 180.0):
                targets = [(c.st.course_deg + step) % 360.0 for c in clients]
                t0 = [c.st.t_boot_s for c in clients]
                k = [0 for _ in clients]
                reached: list[float | None] = [None for _ in clients]
                end = time.monotonic() + 120.0
                while min(c.st.t_boot_s - t for c, t in zip(clients, t0, strict=True)) < 20:
                    for j, c in enumerate(clients):
                        if c.st.t_boot_s >= t0[j] + k[j]:
                            c.heading(targets[j], alts[j])
                            k[j] += 1
                        c.pump(0.0)
                        if reached[j] is None and course_error_deg(c, targets[j]) < 5.0:
                            reached[j] = round(c.st.t_boot_s - t0[j], 2)
                    select.select([c.link.fileno() for c in clients], [], [], 0.01)
                    if time.monotonic() > end:
                        raise RuntimeError("PX4's clock stalled")
                for j in range(len(clients)):
                    resp[j].append(reached[j])
            wall = time.monotonic() - t_wall0
            reach = [round((c.st.t_boot_s - b) / wall, 3) for c, b in zip(clients, b0,
                                                                         strict=True)]
            row = {"count": count, "factor": factor, "reached": reach,
                   "ratio_min": round(min(reach) / factor, 3),
                   "step_90_s": [r[0] for r in resp], "step_180_s": [r[1] for r in resp],
                   "load": os.getloadavg()[0]}  # fmt: skip
            log(json.dumps(row))
            for c in clients:
                c.link.close()
            return row
    except SensorStallError:
        raise
    except RuntimeError as exc:
        row = {"count": count, "factor": factor, "error": str(exc)}
        log(json.dumps(row))
        return row
    finally:
        shutil.rmtree(work, ignore_errors=True)


def measure_links(px4_dir: Path, speed_factor: float) -> dict[str, Any]:
    """The station's and the payload's links to one aircraft, at once."""
    scenario = load_scenario(str(REPO / "scenarios" / "sitl-pair.toml"))
    work = Path(tempfile.mkdtemp(prefix="muav-px4-links-"))
    inst = plan_instances(scenario, work, 1)[0]
    try:
        with Px4Team([inst], px4_dir, speed_factor):
            gcs = Client(inst.gcs_url, inst.sysid)
            pay = Client(inst.payload_url, inst.sysid, source=(inst.sysid, tr.COMP_ID_PERIPHERAL))
            both = (gcs, pay)
            gcs.wait(lambda: gcs.st.heartbeat is not None, "HEARTBEAT on the GCS port", 30)
            pay.wait(lambda: pay.st.heartbeat is not None, "HEARTBEAT on the payload port", 30)
            for c in both:
                for c2 in both:
                    c2.pump(0.0)
                c.command(px4.set_message_interval_command(inst.sysid, MSG_GLOBAL_POSITION_INT,
                                                           10.0),
                          tr.CMD_SET_MESSAGE_INTERVAL, "interval")  # fmt: skip
            for c in both:
                c.st.counts.clear()
            t0 = gcs.st.t_boot_s
            end = time.monotonic() + 20.0
            while gcs.st.t_boot_s < t0 + 5.0 and time.monotonic() < end:
                for c in both:
                    c.pump(0.01)
            dt = gcs.st.t_boot_s - t0
            out = {
                "gcs_url": inst.gcs_url, "payload_url": inst.payload_url, "px4_s": round(dt, 2),
                "gcs_rates_hz": {k: round(v / dt, 1) for k, v in gcs.st.counts.most_common(8)},
                "payload_rates_hz": {k: round(v / dt, 1)
                                     for k, v in pay.st.counts.most_common(8)},
                "gcs_position_hz": round(gcs.st.counts["GLOBAL_POSITION_INT"] / dt, 1),
                "payload_position_hz": round(pay.st.counts["GLOBAL_POSITION_INT"] / dt, 1),
                "gcs_ack": gcs.st.acks.get(tr.CMD_SET_MESSAGE_INTERVAL),
                "payload_ack": pay.st.acks.get(tr.CMD_SET_MESSAGE_INTERVAL),
            }  # fmt: skip
            # What PX4 obeys on the station's link: REQUEST_DATA_STREAM, then interval 0.
            def position_hz(px4_s: float = 5.0) -> float:
                gcs.st.counts.clear()
                t1 = gcs.st.t_boot_s
                gcs.wait(lambda: gcs.st.t_boot_s >= t1 + px4_s, "PX4 time", 30.0)
                return round(gcs.st.counts["GLOBAL_POSITION_INT"] / (gcs.st.t_boot_s - t1), 1)

            out["gcs_position_hz_after_interval_10hz"] = position_hz()
            gcs.link.send(tr.request_data_stream_msg(inst.sysid, tr.DATA_STREAM_ALL, 2))
            out["gcs_position_hz_after_request_data_stream_2hz"] = position_hz()
            gcs.command(tr.set_message_interval_command(inst.sysid, MSG_GLOBAL_POSITION_INT,
                                                        0.0),
                        tr.CMD_SET_MESSAGE_INTERVAL, "interval 0")  # fmt: skip
            out["gcs_position_hz_after_interval_0"] = position_hz()
            out["gcs_messages_received"] = sum(gcs.st.total.values())
            out["gcs_system_time_received"] = gcs.st.total["SYSTEM_TIME"]
            for c in both:
                c.link.close()
            return out
    finally:
        shutil.rmtree(work, ignore_errors=True)


def measure_dll(px4_dir: Path, speed_factor: float, params: dict[str, str],
                silent_s: float, log: Callable[[str], None]) -> dict[str, Any]:  # fmt: skip
    """Fly in Hold, then go silent for ``silent_s`` PX4 seconds; what PX4 does."""
    scenario = load_scenario(str(REPO / "scenarios" / "sitl-pair.toml"))
    work = Path(tempfile.mkdtemp(prefix="muav-px4-dll-"))
    inst = plan_instances(scenario, work, 1)[0]
    try:
        with Px4Team([inst], px4_dir, speed_factor, params):
            c = Client(inst.gcs_url, inst.sysid)
            alt = bring_up(c, Timeline())
            fly_heading(c, 90.0, 5.0, alt, 60.0)
            values = {n: px4.param_value(m) for n, m in c.st.params.items()}
            n_texts, n_modes = len(c.st.texts), len(c.st.modes)
            t_silent = c.st.t_boot_s
            c.heartbeats = False
            track: list[tuple[float, float, float, float, str]] = []
            end = time.monotonic() + 10.0 * silent_s + 30.0
            next_t = t_silent
            while c.st.t_boot_s < t_silent + silent_s and time.monotonic() < end:
                c.pump(0.02)
                if c.st.t_boot_s >= next_t:
                    next_t += 5.0
                    track.append((round(c.st.t_boot_s - t_silent, 1), round(c.st.course_deg, 1),
                                  round(c.st.rel_alt_m, 1), round(c.st.lat_deg, 6),
                                  px4.mode_name(c.st.mode)))  # fmt: skip
            out = {
                "params": {k: values.get(k) for k in ("NAV_DLL_ACT", "COM_DL_LOSS_T",
                                                      "NAV_LOITER_RAD")},
                "overrides": params,
                "silent_px4_s": round(c.st.t_boot_s - t_silent, 1),
                "texts": [(round(t - t_silent, 1), s, x) for t, s, x in c.st.texts[n_texts:]],
                "modes": [(round(t - t_silent, 1), m, a) for t, m, a in c.st.modes[n_modes:]],
                "track_every_5s": track,
            }  # fmt: skip
            log(json.dumps(out))
            c.link.close()
            return out
    finally:
        shutil.rmtree(work, ignore_errors=True)


def measure_signing(px4_dir: Path, speed_factor: float) -> dict[str, Any]:
    """SETUP_SIGNING ignored? PX4's frames signed? A wrongly signed command acted on?"""
    scenario = load_scenario(str(REPO / "scenarios" / "sitl-pair.toml"))
    work = Path(tempfile.mkdtemp(prefix="muav-px4-sign-"))
    inst = plan_instances(scenario, work, 1)[0]
    try:
        with Px4Team([inst], px4_dir, speed_factor):
            c = Client(inst.gcs_url, inst.sysid)
            c.wait(lambda: c.st.heartbeat is not None, "HEARTBEAT", 30)
            key = bytes(range(32))
            c.st.counts.clear()
            c.link.send(tr.setup_signing_msg(inst.sysid, key,
                                             signing.unix_to_ticks(time.time())))  # fmt: skip
            c.wait_sim(3.0, 30.0)
            after_setup = {"signed_frames": c.st.signed_rx, "frames": c.st.frames_rx,
                           "ack": c.st.acks.get(tr.MSG_ID_SETUP_SIGNING)}
            # A command signed with a key PX4 never had: acted on (ACK), or dropped?
            signer = vw.SourcePacker(tr.GCS_SYSID, 190, signing.Signer(bytes(reversed(key))))
            msg = tr.request_message_command(inst.sysid, 148)  # AUTOPILOT_VERSION
            c.st.acks.pop(tr.CMD_REQUEST_MESSAGE, None)
            c.st.counts.pop("AUTOPILOT_VERSION", None)
            data = signer.pack(msg)
            c.link.send_bytes(data, inst.sysid)
            c.wait(lambda: tr.CMD_REQUEST_MESSAGE in c.st.acks, "the signed command's ACK", 10)
            c.pump(0.5)
            out = {
                "setup_signing": after_setup,
                "signed_command_bytes_flag": data[2] & 1,
                "signed_command_ack": c.st.acks.get(tr.CMD_REQUEST_MESSAGE),
                "autopilot_version_sent": c.st.counts.get("AUTOPILOT_VERSION", 0),
                "signed_frames_from_px4": c.st.signed_rx,
                "frames_from_px4": c.st.frames_rx,
            }  # fmt: skip
            c.link.close()
            return out
    finally:
        shutil.rmtree(work, ignore_errors=True)


# ----------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m muav.px4probe",
                                 description=(__doc__ or "").split("\n")[0])  # fmt: skip
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name, what in (("record", "fly the heading sequence and write the calibration tlog"),
                       ("speed", "speed factor reached and heading response"),
                       ("links", "the station's and the payload's links at once"),
                       ("dll", "what PX4 does when the ground station goes silent"),
                       ("signing", "whether PX4 signs or checks signatures")):  # fmt: skip
        p = sub.add_parser(name, help=what)
        p.add_argument("--px4-dir", default=None)
        p.add_argument("--speed-factor", type=float, default=5.0)
        p.add_argument("--no-netns", action="store_true", help="already in a network namespace")
        if name == "record":
            p.add_argument("--out", type=Path, default=DEFAULT_TLOG)
        if name == "speed":
            p.add_argument("--count", type=int, default=1)
            p.add_argument("--factors", default="1,2,5,10")
        if name == "dll":
            p.add_argument("--silent", type=float, default=120.0, help="PX4 seconds")
            p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    for name, what in (("compare", "score the px4 model on a tlog"),
                       ("fit", "fit the bank-limited model's constants on a tlog")):  # fmt: skip
        p = sub.add_parser(name, help=what)
        p.add_argument("tlog", type=Path, nargs="?", default=DEFAULT_TLOG)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = f"px4probe {args.cmd}"
    if args.cmd in ("compare", "fit"):
        try:
            rec = load_recording(args.tlog)
        except (OSError, ValueError) as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
        model = None
        if args.cmd == "fit":
            base = replace(PX4_MODEL, roll_limit_deg=rec.params["FW_R_LIM"][0])
            fitted = calibrate.fit(rec, recorded_speed_mps(rec), log=lambda s: print(s))
            model = replace(fitted, lateral_accel_mps2=base.lateral_accel_mps2)
        print(json.dumps(score_recording(rec, model)))
        return 0
    if not (args.speed_factor > 0 and math.isfinite(args.speed_factor)):
        print(f"{prog}: error: --speed-factor must be a positive number", file=sys.stderr)
        return 2
    try:
        px4_dir = find_px4_dir(args.px4_dir)
    except Px4Error as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    if not args.no_netns:
        if not unshare_works():
            print(f"{prog}: error: unshare -rn is not permitted here (PX4 binds every "
                  "interface: it runs in a loopback-only network namespace)", file=sys.stderr)
            return 2
        inner = [sys.executable, "-m", "muav.px4probe",
                 *(argv if argv is not None else sys.argv[1:]), "--no-netns"]  # fmt: skip
        if args.cmd == "record":
            inner += ["--out", str(args.out.resolve())]
        return subprocess.call(netns_argv(inner), cwd=REPO)

    def log(s: str) -> None:
        print(s, file=sys.stderr, flush=True)

    try:
        result: Any
        if args.cmd == "record":
            args.out.parent.mkdir(parents=True, exist_ok=True)
            result = record(px4_dir, args.out, args.speed_factor, log)
        elif args.cmd == "speed":
            factors = [float(f) for f in args.factors.split(",")]
            result = measure_speed(px4_dir, args.count, factors, log)
        elif args.cmd == "links":
            result = measure_links(px4_dir, args.speed_factor)
        elif args.cmd == "dll":
            params = dict(p.split("=", 1) for p in args.param)
            result = measure_dll(px4_dir, args.speed_factor, params, args.silent, log)
        else:
            result = measure_signing(px4_dir, args.speed_factor)
    except (RuntimeError, OSError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps({"command": args.cmd, "speed_factor": args.speed_factor,
                      "load_before": os.getloadavg(), "result": result}))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
