"""Issue 5 done-when: `muav gcs` takes two emulated ArduPlanes from the ground to a tracked run.

Three processes on 127.0.0.1, as with SITL: ``muav vehicles`` (``fleet.profile =
"arduplane"``: on the ground, disarmed, MANUAL, no radar; realtime at 20x) with a
second port per aircraft for the payload, ``muav radar`` reading that port and
sending radar into the ground station's socket, and ``muav gcs`` unmodified.
Every command the ground station sent is checked against the acks in its tlog.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from muav_core.mavlink import translate as tr
from muav_core.mavlink.links import read_tlog
from tests.gcs_helpers import free_udp_port

REPO = Path(__file__).resolve().parents[2]
STEPS = 30


def arduplane_scenario(tmp: Path, duration_s: float = STEPS) -> Path:
    """The paper scenario with ``fleet.profile = "arduplane"`` and a 40 m take-off."""
    s = (REPO / "scenarios" / "paper.toml").read_text()
    s = s.replace("duration_s = 900.0", f"duration_s = {duration_s}")
    s = s.replace("[[vehicle]]", '[fleet]\nprofile = "arduplane"\n\n[gcs]\ntakeoff_alt_m = 40.0\n\n'
                  "[[vehicle]]", 1)  # fmt: skip
    path = tmp / "arduplane.toml"
    path.write_text(s)
    return path


def _muav(*args: str) -> list[str]:
    return [sys.executable, "-m", "muav_core.cli", *args]


def _stop(proc: subprocess.Popen[str]) -> str:
    if proc.poll() is None:
        proc.terminate()
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ""


def test_gcs_flies_two_arduplanes_from_the_ground(tmp_path: Path) -> None:
    sc = arduplane_scenario(tmp_path)
    gcs_port, payload_port = free_udp_port(), free_udp_port()
    out = tmp_path / "run"
    gcs = subprocess.Popen(
        _muav("gcs", "--listen", f"udpin:127.0.0.1:{gcs_port}", "--scenario", str(sc),
              "--out", str(out), "--quiet", "--no-figures", "--max-wall", "60"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    radar = subprocess.Popen(
        _muav("radar", "--vehicle", f"udpin:127.0.0.1:{payload_port}", "--out-link",
              f"udpout:127.0.0.1:{gcs_port}", "--scenario", str(sc), "--max-wall", "60",
              "--quiet"),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    fleet = subprocess.Popen(
        _muav("vehicles", "--scenario", str(sc), "--gcs", f"udpout:127.0.0.1:{gcs_port}",
              "--payload", f"udpout:127.0.0.1:{payload_port}", "--clock", "realtime",
              "--speedup", "20", "--duration", "150", "--quiet"),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        gcs_out, _ = gcs.communicate(timeout=90)
    finally:
        _stop(gcs)
        radar_out = _stop(radar)
        fleet_out = _stop(fleet)
    assert gcs.returncode == 0, gcs_out[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == STEPS and summary["clock"] == "realtime"
    for s in ("1", "2"):
        bu = summary["bringup"][s]
        assert bu["phase"] == "ready", bu
        assert not bu["fallback_streams"]
        assert summary["aircraft"][s]["mode"] == "GUIDED"
    assert summary["not_ready_radar"] > 0  # the payload measured while they were on the ground
    assert json.loads(radar_out.splitlines()[-1])["aircraft"]["1"]["emitted"] >= STEPS
    report = json.loads(fleet_out.splitlines()[-1])
    assert {a["mode"] for a in report["aircraft"].values()} == {"GUIDED"}

    # Every command in the tlog, first transmissions and retries, and every ack back.
    sent: dict[int, list[tuple[int, tuple[float, ...]]]] = {1: [], 2: []}
    acks: dict[int, list[tuple[int, int]]] = {1: [], 2: []}
    params: dict[int, list[str]] = {1: [], 2: []}
    for _t, is_sent, m in read_tlog(out / "gcs.tlog"):
        typ = m.get_type()
        if is_sent and typ in ("COMMAND_LONG", "COMMAND_INT") and m.target_system in sent:
            sent[m.target_system].append((m.command, (m.param1, m.param2)))
        elif is_sent and typ == "PARAM_SET":
            params[m.target_system].append(tr.param_name(m))
        elif not is_sent and typ == "COMMAND_ACK" and m.get_srcSystem() in acks and (
            m.target_system == 255
        ):
            acks[m.get_srcSystem()].append((m.command, m.result))
    for s in (1, 2):
        cmds = [c for c, _p in sent[s]]
        order = [tr.CMD_SET_MESSAGE_INTERVAL, tr.CMD_ARM_DISARM, tr.CMD_DO_SET_MODE,
                 tr.CMD_DO_SET_MODE, tr.CMD_GUIDED_CHANGE_ALTITUDE,
                 tr.CMD_GUIDED_CHANGE_HEADING]  # fmt: skip
        firsts = [cmds.index(c) for c in dict.fromkeys(order)]
        assert firsts == sorted(firsts), cmds[:12]  # streams, arm, modes, altitude, headings
        modes = [p[1] for c, p in sent[s] if c == tr.CMD_DO_SET_MODE]
        assert modes[:2] == [tr.PlaneMode.TAKEOFF, tr.PlaneMode.GUIDED]
        assert params[s] and set(params[s]) == {"TKOFF_ALT"}
        # One ack per command sent, all ACCEPTED (the bring-up waited for pre-arm); the
        # very last set-point's ack may arrive after the ground station stopped.
        got = sorted(c for c, _r in acks[s])
        assert got in (sorted(cmds), sorted(cmds[:-1])), (acks[s], cmds)
        assert {r for _c, r in acks[s]} == {tr.RESULT_ACCEPTED}, acks[s]
        n_heading = cmds.count(tr.CMD_GUIDED_CHANGE_HEADING)
        assert n_heading >= STEPS - 2
