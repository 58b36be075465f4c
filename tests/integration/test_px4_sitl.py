"""The PX4 SITL launcher and the PX4 wire facts, against the real PX4 (SIH fixed-wing).

PX4 is ``$MUAV_PX4_DIR``, else ``../shared/px4`` beside the repository. Where it is
absent (a fresh clone) or ``unshare -rn`` is not permitted, the tests that need it
skip and say why; with ``MUAV_REQUIRE_PX4=1`` (CI) they fail instead. Every PX4
runs in a loopback-only network namespace of its own, bounded in time, and is
stopped by pid; each test checks that no pid it started outlives it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from muav import px4sitl
from muav_core.config import ConfigError
from muav_core.mavlink import translate as tr
from muav_core.metrics import position_rmse_after, reversals_per_aircraft
from muav_core.report import read_steps
from muav_core.sources import load_scenario
from tests.sitl_helpers import require_sitl, sitl_env

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "scenarios" / "sitl-pair.toml"


def require_px4() -> Path:
    """The PX4 package; skips (fails under ``MUAV_REQUIRE_PX4=1``) with the reason where not."""
    reason = None
    try:
        path = px4sitl.find_px4_dir()
    except px4sitl.Px4Error as exc:
        reason = str(exc)
    else:
        if not px4sitl.unshare_works():
            reason = "unshare -rn is not permitted here (PX4 must run in its own network namespace)"
    if reason is not None:
        if os.environ.get("MUAV_REQUIRE_PX4") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    return path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie still answers kill(0): read its state.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def _wait_gone(pids: list[int], timeout_s: float = 10.0) -> list[int]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        left = [p for p in pids if _alive(p)]
        if not left:
            return []
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def _kill_leftovers(pids: list[int]) -> None:
    for p in pids:
        if _alive(p):
            os.kill(p, signal.SIGKILL)


# ----------------------------------------------------------------------------- no PX4 needed


def test_instances_planned_from_the_scenario(tmp_path: Path) -> None:
    sc = load_scenario(str(SCENARIO))
    insts = px4sitl.plan_instances(sc, tmp_path)
    assert [i.sysid for i in insts] == [1, 2]
    assert [i.gcs_url for i in insts] == ["udpout:127.0.0.1:18570", "udpout:127.0.0.1:18571"]
    assert [i.payload_url for i in insts] == ["udpout:127.0.0.1:14580",
                                              "udpout:127.0.0.1:14581"]  # fmt: skip
    assert [i.workdir for i in insts] == [tmp_path / "i0", tmp_path / "i1"]
    # Homes at each vehicle's position; PX4 at 0 m AMSL, the base's altitude as the shift.
    from muav_core.geometry import geodetic_to_ned

    for inst, v in zip(insts, sc.vehicles, strict=True):
        n, e, _ = geodetic_to_ned(inst.lat_deg, inst.lon_deg, sc.base.alt_m, sc.base.origin)
        assert n == pytest.approx(v.north_m, abs=0.01) and e == pytest.approx(v.east_m, abs=0.01)
        assert inst.alt_shift_m == sc.base.alt_m == 1400.0
    team = px4sitl.Px4Team(insts, tmp_path, 3.0, {"NAV_DLL_ACT": "2"})
    env = team.environment(insts[1])
    assert env["PX4_HOME_ALT"] == "0" and env["PX4_SIM_SPEED_FACTOR"] == "3"
    assert env["PX4_SIM_MODEL"] == "sihsim_airplane" and env["PX4_PARAM_NAV_DLL_ACT"] == "2"
    assert env["PATH"].startswith(str(insts[1].workdir / ".bin"))
    assert team.command(insts[1])[1:5] == ["-d", "-i", "1", "-w"]
    with pytest.raises(ConfigError):
        px4sitl.plan_instances(sc, tmp_path, 3)
    with pytest.raises(px4sitl.Px4Error):
        px4sitl.Px4Team(insts, tmp_path, 0.0)


def test_an_instance_in_use_is_refused_before_anything_starts(tmp_path: Path) -> None:
    import fcntl

    sc = load_scenario(str(SCENARIO))
    insts = px4sitl.plan_instances(sc, tmp_path / "run")
    team = px4sitl.Px4Team(insts, tmp_path, 1.0)
    team.lock_dir = tmp_path
    assert px4sitl.lock_holder(1, tmp_path) is None  # no lock file: free
    with open(tmp_path / "px4_lock-1", "w") as held:
        assert px4sitl.lock_holder(1, tmp_path) is None  # a file nobody locks: free
        fcntl.lockf(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running PX4 holds it
        assert px4sitl.lock_holder(1, tmp_path) == os.getpid()
        with pytest.raises(px4sitl.Px4Error, match=f"instance 1 is in use.*pid {os.getpid()}"):
            team.start()
    assert team.procs == [] and not (tmp_path / "run").exists()  # nothing was started


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    env = {**os.environ, "MUAV_PX4_DIR": str(tmp_path / "no-px4")}
    for args, says in (([], "no PX4 SITL package"),
                       (["--scenario", str(tmp_path / "x.toml")], "no such scenario file"),
                       (["--count", "5", "--scenario", str(SCENARIO)], "--count must be 1..2"),
                       (["--speed-factor", "-2"], "must be a positive finite number")):  # fmt: skip
        r = subprocess.run([sys.executable, "-m", "muav.px4sitl", *args], cwd=REPO,
                           env=env, capture_output=True, text=True, timeout=60)  # fmt: skip
        assert r.returncode == 2, (args, r.stderr)
        # One line says what is wrong (argparse prints its usage above it).
        errors = [ln for ln in r.stderr.splitlines() if "error:" in ln]
        assert len(errors) == 1 and says in errors[0], r.stderr
        assert r.stderr.strip().splitlines()[-1] == errors[0] and "Traceback" not in r.stderr


def test_without_px4_the_tests_skip_and_say_why(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "MUAV_REQUIRE_PX4"}
    env["MUAV_PX4_DIR"] = str(tmp_path / "no-px4")
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
         f"{__file__}::test_both_links_and_stop_by_pid"],
        cwd=REPO, capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:]
    assert "1 skipped" in r.stdout and "no PX4 SITL package" in r.stdout, r.stdout


STALL_LOG = (
    "INFO  [commander] Ready for takeoff!\n"
    "INFO  [commander] Armed by external command\t\n"
    "WARN  [health_and_arming_checks] Preflight Fail: No valid data from Baro 0\n"
    "WARN  [health_and_arming_checks] Preflight Fail: No valid data from Compass 0\n"
)  # as PX4 SITL printed it when its SIH sensors stalled


def _fake_px4(root: Path, stall: bool = True) -> Path:
    """A PX4 package whose ``bin/px4`` prints what PX4 prints when its simulated sensors
    stall (or a normal boot), then waits to be stopped: the launchers' side of the fault."""
    (root / "etc").mkdir(parents=True)
    (root / "bin").mkdir()
    (root / "bin" / "px4-alias.sh").write_text("alias param='px4-param --instance 0'\n")
    boot = ("INFO  [px4] Startup script returned successfully\n"
            "WARN  [health_and_arming_checks] Preflight Fail: Airspeed selector module down\n")
    text = boot + (STALL_LOG if stall else "")
    px4 = root / "bin" / "px4"
    px4.write_text(f"#!/bin/sh\nprintf '%s' '{text}'\nexec sleep 60\n")
    px4.chmod(0o755)
    return root


def test_a_stalled_instance_is_seen_in_its_log_once_the_line_is_whole(tmp_path: Path) -> None:
    sc = load_scenario(str(REPO / "scenarios" / "px4-pair.toml"))
    insts = px4sitl.plan_instances(sc, tmp_path)
    team = px4sitl.Px4Team(insts, tmp_path, 1.0)
    for inst in insts:
        inst.workdir.mkdir()
    assert team.stalled() == []  # no log yet
    boot = "INFO  [px4] Startup script returned successfully\nWARN  [health_and_arming_" \
           "checks] Preflight Fail: Airspeed selector module down\n"  # normal in a boot
    (insts[0].workdir / "px4.log").write_text(boot)
    cut = STALL_LOG.index("from Ba") + 7  # PX4 is writing the line now
    (insts[1].workdir / "px4.log").write_text(boot + STALL_LOG[:cut])
    assert team.stalled() == []
    with open(insts[1].workdir / "px4.log", "a") as f:
        f.write(STALL_LOG[cut:])
    assert team.stalled() == [insts[1]]
    assert team.stalled() == []  # said once; nothing new since


@pytest.mark.parametrize("launcher", ["px4sitl", "muav sitl"])
def test_a_launcher_stops_the_team_when_an_instance_stalls(tmp_path: Path, launcher: str) -> None:
    """PX4's SIH sensors stop after arming in about 1 boot in 15 (a PX4 fault; that aircraft
    lands and never flies again): the launcher says so in one line, stops every instance by
    pid and exits 3, so that the run can be started again."""
    fake = _fake_px4(tmp_path / "px4")
    scenario = str(REPO / "scenarios" / "px4-pair.toml")
    common = ["--scenario", scenario, "--px4-dir", str(fake), "--workdir", str(tmp_path / "w")]
    argv = ([sys.executable, "-m", "muav.px4sitl", "--json", *common] if launcher == "px4sitl"
            else [sys.executable, "-m", "muav.cli", "sitl", "--json", *common])  # fmt: skip
    r = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == px4sitl.STALL_EXIT == 3, r.stderr[-2000:]
    said = [ln for ln in r.stderr.splitlines() if "stopped (\"No valid data from Baro 0" in ln]
    assert len(said) == 1 and "start the run again" in said[0], r.stderr
    assert "Traceback" not in r.stderr
    pids = [p for line in r.stdout.splitlines() if line.startswith("{")
            for p in json.loads(line).get("pids", [])]  # fmt: skip
    assert _wait_gone(pids) == []


def test_muav_demo_sitl_starts_a_stalled_run_again_and_keeps_its_logs(tmp_path: Path) -> None:
    """Every boot of this PX4 stalls: three runs, two restarts said, each stalled run's PX4
    logs kept, and the last run's failure is the exit status."""
    fake = _fake_px4(tmp_path / "px4")
    out = tmp_path / "demo"
    r = subprocess.run(
        [sys.executable, "-m", "muav.cli", "demo", "--sitl", "--netns", "off", "--scenario",
         str(REPO / "scenarios" / "px4-pair.toml"), "--px4-dir", str(fake), "--out", str(out),
         "--duration", "30", "--no-figures"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode != 0, r.stderr[-2000:]
    again = [ln for ln in r.stderr.splitlines() if "starting the run again" in ln]
    assert [ln.split("(attempt ")[1] for ln in again] == ["2 of 3)", "3 of 3)"], r.stderr
    assert "Traceback" not in r.stderr
    for n in (1, 2):
        assert "No valid data from Baro 0" in (out / f"sitl-stalled-{n}" / "i0" / "px4.log"
                                               ).read_text()  # fmt: skip
    assert "No valid data from Baro 0" in (out / "sitl" / "i0" / "px4.log").read_text()


# ----------------------------------------------------------------------------- real PX4

LINKS_CHECK = r"""
import json, sys, time
from pathlib import Path
from muav_core.mavlink import px4, translate as tr
from muav_core.mavlink.links import open_link
from muav_core.sources import load_scenario
from muav.px4sitl import plan_instances
out = {}
for inst in plan_instances(load_scenario(sys.argv[1]), Path(".")):
    sysid = inst.sysid
    gcs = open_link(inst.gcs_url, 255, 190)
    pay = open_link(inst.payload_url, sysid, tr.COMP_ID_PERIPHERAL)
    seen = {"gcs": {}, "payload": {}}
    acks = {"gcs": None, "payload": None}
    end = time.monotonic() + 40.0
    sent = 0.0
    def done():
        return all(acks.values()) and all(
            seen[n].get("GLOBAL_POSITION_INT", 0) > 20 for n in seen)
    while time.monotonic() < end and not done():
        now = time.monotonic()
        if now - sent > 0.5:
            sent = now
            gcs.send(tr.gcs_heartbeat_msg())
            pay.send(tr.payload_heartbeat_msg())
            for name, link in (("gcs", gcs), ("payload", pay)):
                if "HEARTBEAT" in seen[name] and acks[name] is None:
                    link.send(px4.set_message_interval_command(sysid, 33, 10.0))
        for name, link in (("gcs", gcs), ("payload", pay)):
            for m in link.recv():
                if m.get_srcSystem() != sysid or m.get_srcComponent() != 1:
                    continue
                seen[name][m.get_type()] = seen[name].get(m.get_type(), 0) + 1
                if m.get_type() == "HEARTBEAT":
                    seen[name]["autopilot"] = m.autopilot
                if m.get_type() == "COMMAND_ACK" and m.command == tr.CMD_SET_MESSAGE_INTERVAL:
                    acks[name] = int(m.result) + 1
        time.sleep(0.01)
    out[str(sysid)] = {"seen": seen, "acks": acks}
print(json.dumps(out), flush=True)
"""


@pytest.mark.slow
def test_both_links_and_stop_by_pid(tmp_path: Path) -> None:
    """Two instances: the station's and the payload's links each hear and command both."""
    px4_dir = require_px4()
    launcher = subprocess.Popen(
        [sys.executable, "-m", "muav.px4sitl", "--netns", "--json", "--px4-dir",
         str(px4_dir), "--scenario", str(SCENARIO), "--speed-factor", "2", "--workdir",
         str(tmp_path / "run"), "--then", sys.executable, "-c", LINKS_CHECK, str(SCENARIO)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    pids: list[int] = []
    try:
        assert launcher.stdout is not None
        line = launcher.stdout.readline()
        spec = json.loads(line)
        pids = spec["pids"]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        out, err = launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    try:
        assert launcher.returncode == 0, err[-2000:]
        result = json.loads(out.strip().splitlines()[-1])
        for sysid in ("1", "2"):
            r = result[sysid]
            for link in ("gcs", "payload"):
                assert r["seen"][link]["autopilot"] == 12  # MAV_AUTOPILOT_PX4
                assert r["seen"][link].get("GLOBAL_POSITION_INT", 0) > 10, r
                assert r["acks"][link] == tr.RESULT_ACCEPTED + 1, r
        assert "PX4 instances stopped" in err
        assert (tmp_path / "run" / "i1" / "px4.log").is_file()
        assert _wait_gone(pids) == []  # stopped by pid, none left
    finally:
        _kill_leftovers(pids)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGINT", "SIGKILL"])
def test_px4_does_not_outlive_the_launcher(tmp_path: Path, how: str) -> None:
    """Ctrl-C stops every instance; a launcher killed outright takes them with it."""
    px4_dir = require_px4()
    # unshare and sh exec the launcher: the pid signalled is the launcher's own.
    launcher = subprocess.Popen(
        px4sitl.netns_argv([sys.executable, "-m", "muav.px4sitl", "--json",
                            "--px4-dir", str(px4_dir), "--scenario", str(SCENARIO), "--count",
                            "1", "--workdir", str(tmp_path / "run")]),
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    pids: list[int] = []
    try:
        assert launcher.stdout is not None
        spec = json.loads(launcher.stdout.readline())
        pids = spec["pids"]
        assert all(_alive(p) for p in pids)
        time.sleep(2.0)
        launcher.send_signal(signal.SIGINT if how == "SIGINT" else signal.SIGKILL)
        launcher.wait(timeout=30)
        assert _wait_gone(pids) == [], f"px4 outlived a launcher stopped by {how}"
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
        _kill_leftovers(pids)


def _probe(*args: str, timeout_s: float) -> dict[str, object]:
    r = subprocess.run([sys.executable, "-m", "muav.px4probe", *args], cwd=REPO,
                       capture_output=True, text=True, timeout=timeout_s)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    out: dict[str, object] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


@pytest.mark.slow
def test_px4_flies_the_heading_setpoint_after_the_bring_up() -> None:
    """Boot, take off, Hold, then +90 and 180 degree steps of Hold + reposition at 2x."""
    require_px4()
    out = _probe("speed", "--count", "1", "--factors", "2", timeout_s=240)
    rows = out["result"]
    assert isinstance(rows, list) and len(rows) == 1
    row: dict[str, Any] = rows[0]
    assert "error" not in row, row
    # The turn as measured at 1x (docs/px4.md): within 5 deg after about 4 s and 6 s.
    assert 2.0 < row["step_90_s"][0] < 8.0, row
    assert 3.0 < row["step_180_s"][0] < 10.0, row
    assert row["reached"][0] > 1.0, row  # PX4's clock ran faster than the host's


@pytest.mark.slow
def test_px4_does_not_sign() -> None:
    require_px4()
    res = _probe("signing", "--speed-factor", "1", timeout_s=120)["result"]
    assert isinstance(res, dict)
    assert res["signed_frames_from_px4"] == 0 and res["frames_from_px4"] > 100
    assert res["setup_signing"]["ack"] is None  # no answer to SETUP_SIGNING
    # A command signed with a key PX4 was never given is acted on: nothing is checked.
    assert res["signed_command_bytes_flag"] == 1
    assert res["signed_command_ack"] == tr.RESULT_ACCEPTED
    assert res["autopilot_version_sent"] >= 1


STATION_FIRST = r"""
set -e
ip link set lo up
muav gcs --vehicle udpout:127.0.0.1:18570 --vehicle udpout:127.0.0.1:18571 \
    --vehicle udpin:127.0.0.1:14551 --scenario "$1" --clock realtime --out "$2" --quiet \
    --no-figures --duration 30 &
gcs=$!
muav radar --vehicle udpout:127.0.0.1:14580 --vehicle udpout:127.0.0.1:14581 \
    --out-link udpout:127.0.0.1:14551 --scenario "$1" --quiet --max-speedup 20 &
radar=$!
sleep 3  # the station and the payload first, talking to ports nobody holds yet
"$3" -m muav.px4sitl --px4-dir "$4" --scenario "$1" --speed-factor 2 --workdir "$5" &
px4=$!
set +e
# Until the station ends, or the launcher does (a PX4 sensor stall: exit 3, said on stderr);
# the payload keeps greeting the station, so a station left alone would wait for ever.
while kill -0 $gcs 2>/dev/null && kill -0 $px4 2>/dev/null; do sleep 0.5; done
kill -0 $gcs 2>/dev/null && kill $gcs
wait $gcs
rc=$?
kill $radar $px4 2>/dev/null; wait
exit $rc
"""


@pytest.mark.slow
def test_a_station_started_before_px4_flies_it(tmp_path: Path) -> None:
    """muav gcs + muav radar on two PX4 SITL aircraft, started first (each PX4 link latches on
    to whoever speaks first: the station's and the payload's greetings), PX4 a few seconds
    later: recognised, brought up from the ground, flown in Hold with reposition set-points
    (each acknowledged), and the tlog replays exactly."""
    px4_dir = require_px4()
    scenario = REPO / "scenarios" / "px4-pair.toml"
    bin_dir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": bin_dir + os.pathsep + os.environ.get("PATH", "")}
    for attempt in range(1, 4):
        out, run = tmp_path / f"gcs{attempt}", tmp_path / f"run{attempt}"
        r = subprocess.run(
            ["unshare", "-rn", "sh", "-c", STATION_FIRST, "sh", str(scenario), str(out),
             sys.executable, str(px4_dir), str(run)],
            cwd=REPO, env=env, capture_output=True, text=True, timeout=400,
        )  # fmt: skip
        # Started by hand, a run whose PX4 sensors stalled (a PX4 SITL fault the launcher
        # names) is started again by hand, as docs/px4.md says.
        if "its simulated baro and compass stopped" not in r.stderr:
            break
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failure"] is None and summary["steps"] >= 29
    for sysid in ("1", "2"):
        bu = summary["bringup"][sysid]
        assert bu["phase"] == "ready" and bu["takeoff_method"] == "command", bu
        assert (tr.CMD_NAV_TAKEOFF, tr.RESULT_ACCEPTED) in [tuple(a) for a in bu["acks"]]
        assert summary["aircraft"][sysid]["mode"] == "AUTO.LOITER"
        assert summary["reach"][sysid]["source"] == "params"  # FW_* read from PX4 itself
    assert summary["command_retries"] == 0  # every reposition set-point acknowledged
    rep = subprocess.run([sys.executable, "-m", "muav.cli", "replay", str(out / "gcs.tlog")],
                         cwd=REPO, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert rep.returncode == 0 and "replay ok" in rep.stdout + rep.stderr, rep.stderr[-2000:]


@pytest.mark.slow
def test_muav_demo_sitl_flies_a_mixed_team(tmp_path: Path) -> None:
    """muav demo --sitl on one ArduPlane and one PX4, 160 s: each started as its autopilot,
    one station and one payload fly both, ArduPlane's clock paced onto PX4's (unpaced they
    drift 0.04 s per s: 6 s by the end, 12 s over the README's 300 s run), tracked as well as
    the emulated team, and the run replays exactly."""
    require_px4()
    env = sitl_env(require_sitl())  # the ArduPlane binary, as its own tests find it
    out = tmp_path / "demo"
    r = subprocess.run(
        [sys.executable, "-m", "muav.cli", "demo", "--sitl", "--scenario",
         str(REPO / "scenarios" / "mixed-pair.toml"), "--speedup", "2", "--duration", "160",
         "--out", str(out), "--no-figures"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    # PX4 is up first; the track starts (no prior) once both receivers report.
    assert summary["failure"] is None and summary["steps"] >= 130
    assert summary["stale_fraction"] < 0.02
    assert summary["aircraft"]["1"]["mode"] == "GUIDED"  # ArduPlane
    assert summary["aircraft"]["2"]["mode"] == "AUTO.LOITER"  # PX4 in Hold
    pacing = json.loads((out / "sitl" / "pacing.json").read_text())
    assert pacing["locked"], pacing
    assert pacing["followers"]["1"]["max_gap_after_lock_s"] < 1.0, pacing
    rows = read_steps(out / "steps.csv")
    # The emulated mixed team's figure is 1.75 m (docs/px4.md); within 1.5x of it.
    assert position_rmse_after(rows, 100) < 1.5 * 1.75
    assert all(n < 5 for n in reversals_per_aircraft(rows, 2).values())
    rep = subprocess.run([sys.executable, "-m", "muav.cli", "replay", str(out / "gcs.tlog")],
                         cwd=REPO, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert rep.returncode == 0 and "replay ok" in rep.stdout + rep.stderr, rep.stderr[-2000:]
