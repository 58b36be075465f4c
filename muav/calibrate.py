"""Record ArduPlane SITL flying a heading-step sequence, and score an emulation against it.

``python -m muav.calibrate record`` starts one ArduPlane SITL instance
(inside a loopback-only network namespace of its own, via ``unshare -rn``),
brings it up as ``muav gcs`` does (message intervals, pre-arm, TAKEOFF_ALT, arm,
TAKEOFF, GUIDED, altitude hold), reads the parameters the emulation models, then
flies :data:`SEQUENCE` with ``MAV_CMD_GUIDED_CHANGE_HEADING`` (COMMAND_INT, p1 = 1,
p3 = :data:`ACCEL_MPS2`) and writes the trimmed tlog.

``python -m muav.calibrate compare TLOG`` replays the commands read from
the tlog on the emulation's models from the recorded initial state and prints the
heading RMS error and the ground-speed error of each; ``fit`` grid-searches the
bank-limited model's constants. :func:`load_recording` and :func:`score` are what
the tests use. The emulation is flown exactly as an emulated aircraft flies it: the
commands become segments of :func:`muav_core.vehicle.advance_model` calls from the
instant the aircraft received them.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from muav_core import vehicle
from muav_core.geometry import wrap_pi_scalar
from muav_core.mavlink import events as rx
from muav_core.mavlink import translate as tr
from muav_core.mavlink import vehicle_wire as vw
from muav_core.mavlink.framing import LinkError, TlogWriter
from muav_core.mavlink.links import open_link
from muav_core.mavlink.local_links import read_tlog
from muav_core.mavlink.transport import Link
from muav_core.types import VehicleState

Message = Any

HOME = (40.2469, -111.6493, 1400.0, 0.0)
"""``--home`` of the recording (lat, lon, alt m, heading deg): the scenarios' base."""
TAKEOFF_ALT_M = 100.0
ACCEL_MPS2 = 10.0
"""p3 of every heading command, ``fleet.heading_accel_mps2``'s default."""
TELEMETRY_HZ = 10.0
SEQUENCE: tuple[tuple[float, float], ...] = (
    (0.0, 30.0),  # settle on north
    (30.0, 20.0), (0.0, 20.0), (330.0, 20.0),  # +30, -30, -30
    (60.0, 25.0), (330.0, 25.0),  # +90, -90
    (155.0, 30.0),  # reversal: -175 (left)
    (165.0, 15.0), (155.0, 15.0), (145.0, 15.0),  # +10, -10, -10
    (320.0, 30.0),  # reversal: +175 (right)
    (350.0, 20.0), (260.0, 25.0),  # +30, -90
    (85.0, 30.0),  # reversal: -175 (left)
    (95.0, 15.0), (85.0, 15.0),  # +10, -10
)  # fmt: skip
"""(heading deg, hold s) of the recorded sequence, flown in order."""
PARAMS = ("AIRSPEED_CRUISE", "ROLL_LIMIT_DEG", "AIRSPEED_MIN", "AIRSPEED_MAX", "TKOFF_ALT",
          "FS_GCS_ENABL", "FS_LONG_TIMEOUT", "FS_LONG_ACTN", "MAV_GCS_SYSID",
          "GUIDED_P", "GUIDED_I", "GUIDED_D", "SIM_WIND_SPD")  # fmt: skip
"""Parameters read (PARAM_REQUEST_READ by name) before the sequence and kept in the tlog."""
KEEP = frozenset({"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "COMMAND_INT",
                  "COMMAND_ACK", "PARAM_VALUE", "PARAM_REQUEST_READ", "PARAM_SET",
                  "SCALED_PRESSURE"})  # fmt: skip
"""Message types kept in the trimmed tlog (from the first PARAM request on)."""


# ----------------------------------------------------------------------------- recording


class _Sitl:
    """One SITL instance and a ground-station link to it, logged to a tlog (wall time)."""

    def __init__(self, link: Link, tlog: TlogWriter) -> None:
        self.link = link
        self.tlog = tlog
        self.t_boot_s = 0.0  # latest vehicle time heard
        self.mode = -1
        self.armed = False
        self.prearm = False
        self.rel_alt_m = 0.0
        self.acks: dict[int, int] = {}
        self.params: dict[str, Message] = {}
        self._hb_wall = 0.0

    def pump(self, wall_s: float = 0.05) -> None:
        """Receive for about ``wall_s`` seconds, sending a GCS HEARTBEAT every 0.2 s."""
        end = time.monotonic() + wall_s
        while True:
            now = time.monotonic()
            if now - self._hb_wall >= 0.2:
                self._hb_wall = now
                self.link.send(tr.gcs_heartbeat_msg())
            for m in self.link.recv():
                self._on(m)
            if self.link.closed:
                raise LinkError("SITL closed the link")
            if now >= end:
                return
            time.sleep(0.002)

    def _on(self, m: Message) -> None:
        typ = m.get_type()
        if hasattr(m, "time_boot_ms") and m.get_srcComponent() == 1:
            self.t_boot_s = max(self.t_boot_s, m.time_boot_ms / 1000.0)
        if typ == "HEARTBEAT" and m.get_srcComponent() == 1:
            hb = rx.event_from_msg(m)
            assert isinstance(hb, rx.HeartbeatEvent)
            self.mode, self.armed = hb.custom_mode, hb.armed
        elif typ == "SYS_STATUS":
            status = rx.event_from_msg(m)
            self.prearm = isinstance(status, rx.SysStatusEvent) and status.prearm_ok
        elif typ == "GLOBAL_POSITION_INT":
            self.rel_alt_m = m.relative_alt / 1000.0
        elif typ == "COMMAND_ACK":
            self.acks[int(m.command)] = int(m.result)
        elif typ == "PARAM_VALUE":
            self.params[tr.param_name(m)] = m

    def command(self, msg: Message, command: int, what: str, timeout_s: float = 20.0) -> None:
        """Send until ACCEPTED (re-sent every 1 s of wall time)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.acks.pop(command, None)
            self.link.send(msg)
            t1 = time.monotonic() + 1.0
            while time.monotonic() < t1 and command not in self.acks:
                self.pump()
            if self.acks.get(command) == tr.RESULT_ACCEPTED:
                return
        raise RuntimeError(f"{what}: not accepted (last answer {self.acks.get(command)})")

    def wait(self, cond: Any, what: str, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end:
                raise RuntimeError(f"timed out waiting for {what}")
            self.pump()

    def read_param(self, name: str, timeout_s: float = 3.0) -> Message | None:
        self.params.pop(name, None)
        self.link.send(tr.param_request_read_msg(1, name))
        end = time.monotonic() + timeout_s
        while name not in self.params and time.monotonic() < end:
            self.pump()
        return self.params.get(name)


def record(binary: Path, defaults: Path, out: Path, speedup: float, home_alt_m: float = HOME[2],
           log: Any = print) -> None:  # fmt: skip
    """Fly :data:`SEQUENCE` on one SITL instance and write the trimmed tlog to ``out``.

    Must run inside a network namespace of its own (SITL binds every interface).
    """
    work = Path(tempfile.mkdtemp(prefix="muav-calib-"))
    raw = work / "raw.tlog"
    lat, lon, _alt, hdg = HOME
    alt = home_alt_m
    cmd = [str(binary), "--model", "plane", "--speedup", f"{speedup:g}", "--defaults",
           str(defaults), "-I0", "--sysid", "1", "--home", f"{lat},{lon},{alt:g},{hdg:g}",
           "-w"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # The TCP link waits for SITL to listen; SITL must still be running once it is up.
        link = open_link("tcp:127.0.0.1:5760", 255, 190, timeout_s=1.0)
        deadline = time.monotonic() + 20.0
        while not getattr(link, "connected", True):
            if proc.poll() is not None or time.monotonic() > deadline:
                link.close()
                raise RuntimeError(f"SITL ({binary}) did not open tcp:127.0.0.1:5760"
                                   f" (exit code {proc.poll()})")  # fmt: skip
            link.recv()
            time.sleep(0.05)
        with TlogWriter(raw) as tlog:
            link.log_to(tlog, lambda: int(time.time() * 1e6))
            _fly(_Sitl(link, tlog), log)
            link.close()
        n = trim(raw, out)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(work, ignore_errors=True)
    log(f"wrote {out} ({n} records, {out.stat().st_size} bytes)")


def _fly(s: _Sitl, log: Any) -> None:
    period_s = 1.0 / TELEMETRY_HZ
    for msg_id, interval_s in ((33, period_s), (30, period_s), (74, period_s), (1, 0.5),
                               (29, 1.0)):  # fmt: skip
        s.command(tr.set_message_interval_command(1, msg_id, interval_s),
                  tr.CMD_SET_MESSAGE_INTERVAL, f"SET_MESSAGE_INTERVAL {msg_id}")  # fmt: skip
    s.wait(lambda: s.prearm, "pre-arm checks", 120.0)
    log(f"pre-arm passed at t_boot={s.t_boot_s:.1f}s")
    s.link.send(tr.param_set_msg(1, "TKOFF_ALT", TAKEOFF_ALT_M))
    s.wait(lambda: "TKOFF_ALT" in s.params, "TKOFF_ALT echo", 10.0)
    s.command(tr.arm_command(1, True), tr.CMD_ARM_DISARM, "arm", 60.0)
    s.command(tr.do_set_mode_command(1, tr.PlaneMode.TAKEOFF), tr.CMD_DO_SET_MODE, "TAKEOFF")
    s.wait(lambda: s.rel_alt_m >= TAKEOFF_ALT_M - 5.0, "take-off altitude", 120.0)
    s.command(tr.do_set_mode_command(1, tr.PlaneMode.GUIDED), tr.CMD_DO_SET_MODE, "GUIDED")
    s.wait(lambda: s.mode == tr.PlaneMode.GUIDED, "GUIDED heartbeat", 10.0)
    s.command(tr.change_altitude_command_int(1, TAKEOFF_ALT_M), tr.CMD_GUIDED_CHANGE_ALTITUDE,
              "altitude hold")  # fmt: skip
    log(f"GUIDED at t_boot={s.t_boot_s:.1f}s")
    # What the emulation must answer alike: by name, by index, and silence for a missing name.
    for name in PARAMS:
        m = s.read_param(name)
        log(f"  {name}: " + ("no answer" if m is None else
            f"{m.param_value:g} type={m.param_type} index={m.param_index} "
            f"count={m.param_count}"))  # fmt: skip
    s.params.clear()  # by name ArduPilot answers param_index 65535: ask for index 0 instead
    s.link.send(tr.param_request_read_msg(1, "", param_index=0))
    s.wait(lambda: bool(s.params), "PARAM_VALUE by index", 5.0)
    for name, m in s.params.items():
        log(f"  index 0: {name} = {m.param_value:g} type={m.param_type} index={m.param_index}")
    log(f"  NO_SUCH_PARAM: {'answered' if s.read_param('NO_SUCH_PARAM', 1.0) else 'no answer'}")
    # An integer parameter set to a fraction: what does the echo carry? (TKOFF_ALT is unused now.)
    for value in (TAKEOFF_ALT_M + 0.6, TAKEOFF_ALT_M):
        s.params.pop("TKOFF_ALT", None)
        s.link.send(tr.param_set_msg(1, "TKOFF_ALT", value))
        s.wait(lambda: "TKOFF_ALT" in s.params, "TKOFF_ALT echo", 10.0)
        echo = s.params["TKOFF_ALT"]
        log(f"  PARAM_SET TKOFF_ALT {value:g}: echo {echo.param_value:g} "
            f"type={echo.param_type} index={echo.param_index}")  # fmt: skip
    for hdg_deg, hold_s in SEQUENCE:
        t0 = s.t_boot_s
        s.command(tr.heading_command_int(1, math.radians(hdg_deg), ACCEL_MPS2),
                  tr.CMD_GUIDED_CHANGE_HEADING, f"heading {hdg_deg:g}")  # fmt: skip
        s.wait(lambda t0=t0, h=hold_s: s.t_boot_s >= t0 + h, "hold", 10.0 * hold_s)
        log(f"  heading {hdg_deg:5.1f} from t_boot={t0:.1f}s")


def trim(raw: Path, out: Path, hud_every: int = 10, keep: frozenset[str] = KEEP) -> int:
    """Copy the records of ``keep``'s types from the first PARAM_REQUEST_READ on.

    Our own HEARTBEATs are left out and only every ``hud_every``-th VFR_HUD is kept
    (its airspeed is all the comparison reads), so the file stays small.
    """
    n = 0
    n_hud = 0
    started = False
    with TlogWriter(out) as w:
        for t_us, sent, m in read_tlog(raw):
            typ = m.get_type()
            started = started or typ == "PARAM_REQUEST_READ"
            if not started or typ not in keep or (sent and typ == "HEARTBEAT"):
                continue
            if not sent and m.get_srcComponent() != tr.COMP_ID_AUTOPILOT:
                continue
            if typ == "VFR_HUD":
                n_hud += 1
                if (n_hud - 1) % hud_every:
                    continue
            w.write(t_us, bytes(m.get_msgbuf()), sent)
            n += 1
    return n


# ----------------------------------------------------------------------------- replay


@dataclass(frozen=True)
class Recording:
    """What a recorded tlog holds for the comparison (vehicle time, seconds since boot).

    Attributes
    ----------
    commands : tuple of (t_s, heading_rad, accel_mps2)
        Accepted heading commands, at the vehicle time they reached the aircraft.
    t_s, heading_rad : ndarray
        ATTITUDE samples (yaw: the vehicle heading the command holds).
    gps_t_s, ground_speed_mps : ndarray
        GLOBAL_POSITION_INT samples.
    airspeed_mps : float
        Median VFR_HUD airspeed over the sequence (ArduPlane's EAS).
    alt_amsl_m : float
        Median altitude over the sequence.
    params : dict
        PARAM_VALUE by name: (value, param_type, param_index, param_count).
    """

    commands: tuple[tuple[float, float, float], ...]
    t_s: np.ndarray
    heading_rad: np.ndarray
    gps_t_s: np.ndarray
    ground_speed_mps: np.ndarray
    airspeed_mps: float
    alt_amsl_m: float
    params: dict[str, tuple[float, int, int, int]]


def load_recording(path: str | Path) -> Recording:
    """Read a tlog written by :func:`record`.

    A sent command's vehicle time is the latest telemetry time before it plus the
    wall time since that telemetry arrived, times the measured speed-up.
    """
    att: list[tuple[float, float]] = []
    gps: list[tuple[float, float, float]] = []
    hud: list[float] = []
    params: dict[str, tuple[float, int, int, int]] = {}
    sent_cmds: list[tuple[float, int, float, float]] = []  # (t_boot of last rx, wall us, p2, p3)
    wall_boot: list[tuple[int, float]] = []
    accepted: list[int] = []
    last_boot, last_wall = math.nan, 0
    for t_us, sent, m in read_tlog(path):
        typ = m.get_type()
        if sent:
            if typ == "COMMAND_INT" and m.command == tr.CMD_GUIDED_CHANGE_HEADING:
                sent_cmds.append((last_boot, t_us - last_wall, float(m.param2), float(m.param3)))
            continue
        if typ == "ATTITUDE":
            att.append((m.time_boot_ms / 1000.0, float(m.yaw)))
        elif typ == "GLOBAL_POSITION_INT":
            gps.append((m.time_boot_ms / 1000.0, math.hypot(m.vx, m.vy) / 100.0, m.alt / 1000.0))
        elif typ == "VFR_HUD":
            hud.append(float(m.airspeed))
        elif typ == "PARAM_VALUE":
            params[tr.param_name(m)] = (float(m.param_value), int(m.param_type),
                                        int(m.param_index), int(m.param_count))  # fmt: skip
        elif typ == "COMMAND_ACK" and m.command == tr.CMD_GUIDED_CHANGE_HEADING:
            accepted.append(int(m.result))
        if typ in ("ATTITUDE", "GLOBAL_POSITION_INT"):
            last_boot, last_wall = m.time_boot_ms / 1000.0, t_us
            wall_boot.append((t_us, last_boot))
    if not att or not sent_cmds:
        raise ValueError(f"{path}: no ATTITUDE or no heading command")
    wb = np.array(wall_boot, dtype=np.float64)
    speedup = (wb[-1, 1] - wb[0, 1]) / ((wb[-1, 0] - wb[0, 0]) * 1e-6)
    commands: list[tuple[float, float, float]] = []
    for boot, dwall_us, p2, p3 in sent_cmds:
        req = vw.decode_heading_change(float(tr.HEADING_TYPE_HEADING), p2, p3)
        t = boot + dwall_us * 1e-6 * speedup
        if commands and abs(commands[-1][0] - t) < 1e-9:
            commands[-1] = (t, req.heading_rad, req.accel_mps2)  # a re-send
        else:
            commands.append((t, req.heading_rad, req.accel_mps2))
    a = np.array(att, dtype=np.float64)
    g = np.array(gps, dtype=np.float64)
    in_seq = g[:, 0] >= commands[0][0]
    return Recording(
        commands=tuple(commands),
        t_s=a[:, 0],
        heading_rad=a[:, 1],
        gps_t_s=g[:, 0],
        ground_speed_mps=g[:, 1],
        airspeed_mps=float(np.median(hud)) if hud else math.nan,
        alt_amsl_m=float(np.median(g[in_seq, 2])),
        params=params,
    )


@dataclass(frozen=True)
class Score:
    """How an emulated aircraft matched the recording over the scored sequence.

    Attributes
    ----------
    heading_rms_deg : float
        RMS of the wrapped heading difference (emulation minus SITL) at every ATTITUDE sample.
    heading_max_deg : float
        Largest absolute heading difference.
    speed_error_mps : float
        Mean emulated minus SITL ground speed.
    speed_rms_mps : float
        RMS of that difference.
    t0_s, t1_s : float
        The scored interval (vehicle time).
    """

    heading_rms_deg: float
    heading_max_deg: float
    speed_error_mps: float
    speed_rms_mps: float
    t0_s: float
    t1_s: float


def replay(rec: Recording, model: vehicle.TurnModel, speed_mps: float,
           first_command: int = 1) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Fly ``rec``'s commands from ``first_command`` on with ``model`` at ``speed_mps``.

    The emulated aircraft starts at the recorded heading and turn rate at that
    command's time; each command holds from the instant it reached SITL, as an
    emulated aircraft flies it in realtime. Returns (t_s, heading_rad) at the
    ATTITUDE samples from there to the end of the recording.
    """
    cmds = rec.commands[first_command:]
    t0 = cmds[0][0]
    sel = rec.t_s >= t0
    ts = rec.t_s[sel]
    yaw_unwrapped = np.unwrap(rec.heading_rad)
    h0 = float(np.interp(t0, rec.t_s, yaw_unwrapped))
    rate0 = float(np.interp(t0, rec.t_s[1:], np.diff(yaw_unwrapped) / np.diff(rec.t_s)))
    state: VehicleState = vehicle.TurnState(0.0, 0.0, wrap_pi_scalar(h0), speed_mps, rate0)
    out = np.empty(len(ts))
    t = t0
    ci = 0
    for i, t_next in enumerate(ts):
        while t < t_next:
            # the command in force at t, until the next command or the sample
            while ci + 1 < len(cmds) and cmds[ci + 1][0] <= t:
                ci += 1
            end = min(t_next, cmds[ci + 1][0]) if ci + 1 < len(cmds) else t_next
            m = model
            if model.kind == "bank-limited" and model.lateral_accel_mps2 != cmds[ci][2]:
                m = replace(model, lateral_accel_mps2=cmds[ci][2])
            state = vehicle.advance_model(state, cmds[ci][1], m, end - t)
            t = end
        out[i] = state.heading_rad
    return ts, out


def score(rec: Recording, model: vehicle.TurnModel, speed_mps: float,
          first_command: int = 1) -> Score:  # fmt: skip
    """Heading and ground-speed error of ``model`` at ``speed_mps`` against ``rec``."""
    ts, psi = replay(rec, model, speed_mps, first_command)
    sitl = rec.heading_rad[rec.t_s >= ts[0]]
    err = np.degrees(np.angle(np.exp(1j * (psi - sitl))))
    gsel = (rec.gps_t_s >= ts[0]) & (rec.gps_t_s <= ts[-1])
    dv = speed_mps - rec.ground_speed_mps[gsel]
    return Score(
        heading_rms_deg=float(np.sqrt(np.mean(err**2))),
        heading_max_deg=float(np.max(np.abs(err))),
        speed_error_mps=float(np.mean(dv)),
        speed_rms_mps=float(np.sqrt(np.mean(dv**2))),
        t0_s=float(ts[0]),
        t1_s=float(ts[-1]),
    )


def fit(rec: Recording, speed_mps: float, log: Any = print) -> vehicle.TurnModel:
    """Grid search of (k, tau, eta) minimising the heading RMS, refined twice around the best."""
    base = vehicle.TurnModel(kind="bank-limited", roll_limit_deg=rec.params.get(
        "ROLL_LIMIT_DEG", (65.0, 0, 0, 0))[0])  # fmt: skip
    centre: tuple[float, ...] = (0.3, 0.5, 0.75)
    span: tuple[float, ...] = (0.2, 0.45, 0.25)
    best = (math.inf, base)
    for round_ in range(3):
        grids = [np.linspace(max(c - s, 1e-3), c + s, 7) for c, s in zip(centre, span, strict=True)]
        for k in grids[0]:
            for tau in grids[1]:
                for eta in grids[2]:
                    if eta > 1.0:
                        continue
                    m = replace(base, heading_gain_per_s=float(k), roll_tau_s=float(tau),
                                turn_efficiency=float(eta))  # fmt: skip
                    rms = score(rec, m, speed_mps).heading_rms_deg
                    if rms < best[0]:
                        best = (rms, m)
        b = best[1]
        centre = (b.heading_gain_per_s, b.roll_tau_s, b.turn_efficiency)
        span = tuple(s / 3.0 for s in span)
        log(f"  round {round_}: k={centre[0]:.4f}/s tau={centre[1]:.4f}s eta={centre[2]:.4f} "
            f"heading RMS {best[0]:.3f} deg")  # fmt: skip
    return best[1]


# ----------------------------------------------------------------------------- command line

REPO = Path(__file__).resolve().parents[1]
DEFAULT_TLOG = REPO / "tests" / "data" / "sitl_heading_steps.tlog"


def profile_model(alt_amsl_m: float = HOME[2] + TAKEOFF_ALT_M) -> tuple[vehicle.TurnModel, float]:
    """The ``arduplane`` profile's turn model and still-air speed flying at ``alt_amsl_m``.

    Taken from a profile aircraft (the paper scenario, base ``TAKEOFF_ALT_M`` below), so
    what is scored is what the profile flies.
    """
    from muav_core import config
    from sim_vehicles.profiles import ArduPlaneAircraft

    sc = config.paper_scenario()
    sc = sc.replace(fleet=replace(sc.fleet, profile="arduplane"),
                    base=replace(sc.base, alt_m=alt_amsl_m - TAKEOFF_ALT_M))  # fmt: skip
    ac = ArduPlaneAircraft(1, sc.vehicles[0], sc, lockstep=False)
    ac.alt_m = TAKEOFF_ALT_M
    return ac.turn_model, ac.cruise_speed_mps


PAPER_MODEL = vehicle.TurnModel(kind="first-order", alpha_psi=1.0)
PAPER_SPEED_MPS = 10.0
"""The emulation before calibration: eq. 3 with alpha_psi = 1/s at the paper's 10 m/s."""


def _print_score(label: str, sc: Score) -> None:
    print(f"{label:<34} heading RMS {sc.heading_rms_deg:6.2f} deg (max {sc.heading_max_deg:6.1f})"
          f"   ground speed {sc.speed_error_mps:+6.2f} m/s (RMS {sc.speed_rms_mps:5.2f})")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m muav.calibrate",
                                 description=(__doc__ or "").split("\n")[0])  # fmt: skip
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="fly the heading sequence on ArduPlane SITL")
    r.add_argument("--binary", type=Path, default=None)
    r.add_argument("--defaults", type=Path, default=None,
                   help="plane.parm (default: beside the binary)")  # fmt: skip
    r.add_argument("--out", type=Path, default=DEFAULT_TLOG)
    r.add_argument("--speedup", type=float, default=10.0)
    r.add_argument("--home-alt", type=float, default=HOME[2], help="home altitude [m AMSL]")
    r.add_argument("--no-netns", action="store_true", help="already in a network namespace")
    for name, what in (("compare", "score the old and the calibrated emulation on a tlog"),
                       ("fit", "grid-search the bank-limited constants on a tlog")):  # fmt: skip
        c = sub.add_parser(name, help=what)
        c.add_argument("tlog", type=Path, nargs="?", default=DEFAULT_TLOG)
    args = ap.parse_args(argv)
    if args.cmd == "record":
        return _record_cmd(args)
    try:
        rec = load_recording(args.tlog)
    except (OSError, ValueError) as exc:
        print(f"calibrate {args.cmd}: error: {exc}", file=sys.stderr)
        return 2
    model, speed = profile_model(rec.alt_amsl_m)
    if args.cmd == "fit":
        print(f"fitting at the profile's speed {speed:.2f} m/s ...")
        model = fit(rec, speed)
    sc0 = score(rec, PAPER_MODEL, PAPER_SPEED_MPS)
    sc1 = score(rec, model, speed)
    print(f"{args.tlog}: {len(rec.commands) - 1} heading commands scored over "
          f"{sc1.t1_s - sc1.t0_s:.0f} s; SITL airspeed {rec.airspeed_mps:.2f} m/s (VFR_HUD), "
          f"{rec.alt_amsl_m:.0f} m AMSL")  # fmt: skip
    _print_score("first-order, 10 m/s (before)", sc0)
    _print_score(f"bank-limited, {speed:.2f} m/s", sc1)
    print(f"  k = {model.heading_gain_per_s:.4g}/s, tau = {model.roll_tau_s:.4g} s, "
          f"eta = {model.turn_efficiency:.4g}, roll limit {model.roll_limit_deg:g} deg, "
          f"p3 = {model.lateral_accel_mps2:g} m/s^2: max turn rate "
          f"{math.degrees(model.max_rate_rad_s(speed)):.2f} deg/s")  # fmt: skip
    return 0


def _record_cmd(args: argparse.Namespace) -> int:
    from muav.sitl import SitlError, find_binary, find_defaults

    try:  # where ``muav sitl`` looks: --binary, $MUAV_SITL_BINARY, arduplane on PATH
        binary = find_binary(None if args.binary is None else str(args.binary))
        defaults = find_defaults(None if args.defaults is None else str(args.defaults), binary)
    except SitlError as exc:
        print(f"calibrate record: error: {exc}", file=sys.stderr)
        return 2
    if not args.no_netns:
        # SITL binds every interface: run it, and this recorder, in a loopback-only namespace.
        inner = [sys.executable, "-m", "muav.calibrate", "record", "--no-netns",
                 "--binary", str(binary.resolve()), "--defaults", str(defaults.resolve()),
                 "--out", str(args.out.resolve()), "--speedup", f"{args.speedup:g}",
                 "--home-alt", f"{args.home_alt:g}"]  # fmt: skip
        script = "ip link set lo up && exec " + " ".join(f"'{a}'" for a in inner)
        return subprocess.call(["unshare", "-rn", "sh", "-c", script], cwd=REPO)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    try:
        record(binary, defaults, args.out, args.speedup, args.home_alt)
    except (RuntimeError, OSError) as exc:  # LinkError is an OSError
        print(f"calibrate record: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
