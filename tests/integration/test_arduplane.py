"""`muav gcs` takes two emulated ArduPlanes from the ground to a tracked run.

Three processes on 127.0.0.1, as with SITL: ``muav vehicles`` (``fleet.profile =
"arduplane"``: on the ground, disarmed, MANUAL, no radar; realtime at 20x) with a
second port per aircraft for the payload, ``muav radar`` reading that port and
sending radar into the ground station's socket, and ``muav gcs`` unmodified.
Every command the ground station sent is checked against the acks in its tlog.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from muav_core.mavlink import translate as tr
from muav_core.mavlink.local_links import read_tlog
from tests.gcs_helpers import fly_emulated_arduplanes

REPO = Path(__file__).resolve().parents[2]
STEPS = 30


def arduplane_scenario(tmp: Path, duration_s: float = STEPS, profile: str = "arduplane") -> Path:
    """The paper scenario with ``fleet.profile = profile`` and a 40 m take-off."""
    s = (REPO / "scenarios" / "paper.toml").read_text()
    s = s.replace("duration_s = 900.0", f"duration_s = {duration_s}")
    head = f'[fleet]\nprofile = "{profile}"\n\n[gcs]\ntakeoff_alt_m = 40.0\n\n'
    s = s.replace("[[vehicle]]", head + "[[vehicle]]", 1)
    path = tmp / "arduplane.toml"
    path.write_text(s)
    return path


def _run_three(sc: Path, out: Path) -> tuple[subprocess.Popen[str], str, str, str]:
    """The three processes at 20x, the fleet flying 150 s."""
    return fly_emulated_arduplanes(str(sc), str(out), 20, 150, timeout_s=60)


def test_gcs_flies_two_arduplanes_from_the_ground(tmp_path: Path) -> None:
    sc = arduplane_scenario(tmp_path)
    out = tmp_path / "run"
    gcs, gcs_out, radar_out, fleet_out = _run_three(sc, out)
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


def test_gcs_takes_off_two_arduplanes_without_takeoff_mode_with_a_mission(tmp_path: Path) -> None:
    """``arduplane-notakeoff``: TAKEOFF refused, NAV_TAKEOFF mission uploaded, AUTO, GUIDED."""
    sc = arduplane_scenario(tmp_path, profile="arduplane-notakeoff")
    out = tmp_path / "run"
    gcs, gcs_out, radar_out, fleet_out = _run_three(sc, out)
    assert gcs.returncode == 0, gcs_out[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == STEPS
    for s in ("1", "2"):
        bu = summary["bringup"][s]
        assert bu["phase"] == "ready" and bu["takeoff_method"] == "mission", bu
        assert bu["mission_acks"] == [tr.MISSION_ACCEPTED], bu
        assert "aircraft: No such mode 13" in bu["events"], bu["events"]
    report = json.loads(fleet_out.splitlines()[-1])
    assert {a["mode"] for a in report["aircraft"].values()} == {"GUIDED"}
    assert json.loads(radar_out.splitlines()[-1])["aircraft"]["2"]["emitted"] >= STEPS

    # The tlog, both ways, per aircraft: commands, mission messages and every answer.
    sent: dict[int, list[tuple[str, int, float]]] = {1: [], 2: []}
    got: dict[int, list[tuple[str, int, int]]] = {1: [], 2: []}
    for _t, is_sent, m in read_tlog(out / "gcs.tlog"):
        typ = m.get_type()
        if is_sent and getattr(m, "target_system", None) in sent:
            if typ in ("COMMAND_LONG", "COMMAND_INT"):
                sent[m.target_system].append((typ, m.command, m.param2))
            elif typ == "MISSION_COUNT":
                sent[m.target_system].append((typ, m.count, 0.0))
            elif typ == "MISSION_ITEM_INT":
                sent[m.target_system].append((typ, m.seq, float(m.command)))
        elif not is_sent and m.get_srcSystem() in got and m.get_srcComponent() == 1:
            if typ == "COMMAND_ACK" and m.target_system == 255:
                got[m.get_srcSystem()].append((typ, m.command, m.result))
            elif typ == "MISSION_REQUEST_INT" and m.target_system == 255:
                got[m.get_srcSystem()].append((typ, m.seq, 0))
            elif typ == "MISSION_ACK" and m.target_system == 255:
                got[m.get_srcSystem()].append((typ, m.type, 0))
    for s in (1, 2):
        kinds = [(k, c) for k, c, _p in sent[s] if k != "COMMAND_LONG" or c != 511]
        modes = [p for k, c, p in sent[s] if c == tr.CMD_DO_SET_MODE and k == "COMMAND_LONG"]
        assert modes[:3] == [tr.PlaneMode.TAKEOFF, tr.PlaneMode.AUTO, tr.PlaneMode.GUIDED], modes
        # arm, TAKEOFF, the upload (count, items 0..2), AUTO, GUIDED, altitude, headings
        start = kinds.index(("COMMAND_LONG", tr.CMD_ARM_DISARM))
        assert kinds[start:start + 8] == [
            ("COMMAND_LONG", 400), ("COMMAND_LONG", 176), ("MISSION_COUNT", 3),
            ("MISSION_ITEM_INT", 0), ("MISSION_ITEM_INT", 1), ("MISSION_ITEM_INT", 2),
            ("COMMAND_LONG", 176), ("COMMAND_LONG", 176)], kinds[:12]  # fmt: skip
        items = {c: p for k, c, p in sent[s] if k == "MISSION_ITEM_INT"}
        assert items == {0: 16.0, 1: float(tr.CMD_NAV_TAKEOFF), 2: float(tr.CMD_NAV_LOITER_UNLIM)}
        answers = got[s]
        reqs = [c for k, c, _r in answers if k == "MISSION_REQUEST_INT"]
        assert reqs == [0, 1, 2], answers
        assert [c for k, c, _r in answers if k == "MISSION_ACK"] == [tr.MISSION_ACCEPTED]
        # Every command answered; only the TAKEOFF mode change refused (FAILED: no such mode).
        cmd_acks = [(c, r) for k, c, r in answers if k == "COMMAND_ACK"]
        cmds = [c for k, c, _p in sent[s] if k.startswith("COMMAND")]
        assert sorted(c for c, _r in cmd_acks) in (sorted(cmds), sorted(cmds[:-1]))
        refused = [(c, r) for c, r in cmd_acks if r != tr.RESULT_ACCEPTED]
        assert refused == [(tr.CMD_DO_SET_MODE, tr.RESULT_FAILED)] * modes.count(13), refused
        assert cmds.count(tr.CMD_GUIDED_CHANGE_HEADING) >= STEPS - 2
