"""``muav demo`` leaves a tlog; replay re-checks it, mavlogdump and mavutil read it."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from gcs_helpers import free_udp_port, run_muav

from muav_core.mavlink import dialect
from muav_core.mavlink import translate as tr
from muav_core.mavlink.framing import TlogWriter
from muav_core.mavlink.local_links import read_tlog

DEMO_S = 60


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo")
    res = run_muav(["demo", "--out", str(out), "--duration", str(DEMO_S), "--quiet",
                    "--no-figures"], timeout_s=120.0)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == DEMO_S and summary["clock"] == "lockstep"
    assert "demo done" in res.stdout
    return out


def test_demo_outputs_have_the_simulate_schema(demo: Path) -> None:
    from muav_core.report import csv_header, read_steps

    rows = read_steps(demo / "steps.csv")
    header = (demo / "steps.csv").read_text().splitlines()[0].split(",")
    assert header == csv_header(2) and header[-1] == "track_status"
    assert len(rows) == DEMO_S and list(rows[0]) == header[:-1]  # the numbers, as floats
    summary = json.loads((demo / "summary.json").read_text())
    for key in ("scenario", "planner", "cost", "seed", "dt_s", "steps", "n_vehicles",
                "mean_trace_P", "final_trace_P", "mean_cost", "pos_rmse_m", "vel_rmse_mps",
                "nees_mean", "sqrt_pcrlb_pos_m", "planner_ms_mean", "planner_ms_p99", "wall_s",
                "track", "ambiguous_steps"):
        assert key in summary, key
    assert summary["pos_rmse_m"] is not None  # emulated run: truth known
    assert (demo / "gcs.tlog").stat().st_size > 0


def test_replay_of_the_demo_tlog_matches(demo: Path, tmp_path: Path) -> None:
    res = run_muav(["replay", str(demo / "gcs.tlog"), "--out", str(tmp_path / "r"),
                    "--no-figures"])
    assert res.returncode == 0, res.stderr
    assert f"{2 * DEMO_S} set-points over {DEMO_S} steps match" in res.stdout
    a = (demo / "steps.csv").read_text().splitlines()
    b = (tmp_path / "r" / "steps.csv").read_text().splitlines()
    # Same decisions, same estimates; only the measured planner time differs.
    col = a[0].split(",").index("planner_ms")

    def strip(lines: list[str]) -> list[list[str]]:
        return [[v for j, v in enumerate(line.split(",")) if j != col] for line in lines]

    assert strip(a) == strip(b)


def _tamper(src: Path, dst: Path, step: int) -> None:
    """Copy a tlog, changing param2 of the first set-point logged after MUAV_STEP ``step - 1``."""
    packer = tr.mav.MAVLink(None, srcSystem=255, srcComponent=190)
    data = src.read_bytes()
    out = bytearray()
    steps_seen = 0
    done = False
    i = 0
    while i < len(data):
        stamp = data[i : i + 8]
        first = data[i + 8 : i + 11]
        total = 10 + first[1] + 2 + (13 if first[2] & 1 else 0)
        pkt = data[i + 8 : i + 8 + total]
        i += 8 + total
        sent = (struct.unpack(">Q", stamp)[0] & 3) == TlogWriter.SENT
        msgid = pkt[7] | pkt[8] << 8 | pkt[9] << 16
        if sent and msgid == tr.MSG_ID_STEP and pkt[5] == 255:
            steps_seen += 1
        if sent and not done and msgid == 76 and steps_seen >= 2 * step:  # COMMAND_LONG
            msg = packer.decode(bytearray(pkt))
            if msg.command == tr.CMD_GUIDED_CHANGE_HEADING:
                msg.param2 = (msg.param2 + 1.0) % 360.0
                packer.seq = pkt[4]
                pkt = bytes(msg.pack(packer))
                done = True
        out += stamp + pkt
    assert done
    dst.write_bytes(bytes(out))
    dst.with_name(dst.name + ".json").write_text(
        src.with_name(src.name + ".json").read_text())


def test_replay_reports_the_first_differing_step(demo: Path, tmp_path: Path) -> None:
    bad = tmp_path / "tampered.tlog"
    _tamper(demo / "gcs.tlog", bad, step=7)
    res = run_muav(["replay", str(bad)])
    assert res.returncode == 1
    assert "first mismatch at step 7" in res.stderr, res.stderr


def test_mavlogdump_lists_radar_messages_by_name(demo: Path) -> None:
    res = run_muav_script(["mavlogdump.py", "--dialect=muav",
                           "--types=MUAV_RADAR_MEASUREMENT", str(demo / "gcs.tlog")])
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stdout.splitlines() if "MUAV_RADAR_MEASUREMENT {" in ln]
    assert len(lines) == 2 * DEMO_S
    assert "time_usec : 0" in lines[0] and "delay :" in lines[0] and "rx_north :" in lines[0]


def run_muav_script(args: list[str]) -> subprocess.CompletedProcess[str]:
    """A pymavlink tool from the venv, run with our dialect registered."""
    script = str(Path(sys.executable).with_name(args[0]))
    return subprocess.run(
        [sys.executable, "-m", "muav_core.mavlink.dialect", "run", script, *args[1:]],
        capture_output=True, text=True, timeout=60,
    )


def test_tlog_reads_back_with_mavutil_and_marks_direction(demo: Path) -> None:
    from pymavlink import mavutil

    dialect.load()
    conn = mavutil.mavlink_connection(str(demo / "gcs.tlog"), dialect="muav")
    counts: dict[str, int] = {}
    stamps = []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        stamps.append(m._timestamp)
    conn.close()
    assert counts["MUAV_RADAR_MEASUREMENT"] == 2 * DEMO_S
    assert counts["MUAV_STEP"] == 2 * DEMO_S
    # Stamped on the vehicle clock: the 60 s of flight span ~59 s of log time.
    assert 58.0 <= stamps[-1] - stamps[0] <= 61.0
    sent = [(s, m.get_srcSystem()) for _, s, m in read_tlog(demo / "gcs.tlog")]
    assert {sysid for s, sysid in sent if s} == {255}
    assert {sysid for s, sysid in sent if not s} == {1, 2}


def test_replay_to_resends_aircraft_traffic_with_its_timing(demo: Path) -> None:
    from pymavlink import mavutil

    dialect.load()
    port = free_udp_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="muav")
    proc = subprocess.Popen(
        [sys.executable, "-m", "muav.cli", "replay", str(demo / "gcs.tlog"),
         "--to", f"udpout:127.0.0.1:{port}", "--speed", "40"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        t_first = None
        radar_t = []
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            m = listener.recv_match(blocking=True, timeout=0.5)
            if m is None:
                if proc.poll() is not None:
                    break
                continue
            now = time.monotonic()
            t_first = t_first or now
            assert m.get_srcSystem() in (1, 2)  # aircraft traffic only
            if m.get_type() == "MUAV_RADAR_MEASUREMENT":
                radar_t.append((m.time_usec, now - t_first))
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        listener.close()
    assert proc.returncode == 0, err
    assert len(radar_t) == 2 * DEMO_S
    # 59 s of vehicle time at 40x: ~1.5 s of wall time, in order.
    span = radar_t[-1][1] - radar_t[0][1]
    assert 1.2 <= span <= 4.0, span
    assert [u for u, _ in radar_t] == sorted(u for u, _ in radar_t)


def test_a_tlog_without_its_sidecar_says_what_it_assumes(demo: Path, tmp_path: Path) -> None:
    bare = tmp_path / "bare.tlog"
    bare.write_bytes((demo / "gcs.tlog").read_bytes())
    res = run_muav(["replay", str(bare)])
    warning = (f"muav replay: warning: no sidecar {bare}.json (the run's settings): replaying "
               "with --scenario paper, --planner ml, --cost trace, --seed the scenario's")
    assert res.returncode == 0 and res.stderr.splitlines() == [warning], res.stderr
    # A mismatch then says that the settings were assumed, not given.
    res = run_muav(["replay", str(bare), "--seed", "5"])
    assert res.returncode == 1
    lines = res.stderr.splitlines()
    assert lines[0].startswith(f"muav replay: warning: no sidecar {bare}.json"), lines
    assert "--seed" not in lines[0]  # given on the command line, so not assumed
    assert lines[-1].startswith("muav replay: first mismatch at step "), lines
    assert lines[-1].endswith("(no sidecar: the settings were assumed, see the warning)")


def test_a_cut_off_tlog_replays_up_to_the_cut_and_says_so(demo: Path, tmp_path: Path) -> None:
    data = (demo / "gcs.tlog").read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[:-5])
    cut.with_name("cut.tlog.json").write_text((demo / "gcs.tlog.json").read_text())
    res = run_muav(["replay", str(cut)])
    assert res.returncode == 0, res.stderr
    (line,) = res.stderr.splitlines()
    assert line.startswith(f"muav replay: warning: {cut} is cut off mid-record: its last "), line
    assert line.endswith("whole records before them are replayed"), line
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(data + b"not a record at all")
    junk.with_name("junk.tlog.json").write_text((demo / "gcs.tlog.json").read_text())
    res = run_muav(["replay", str(junk)])
    assert res.returncode == 0, res.stderr
    assert res.stderr.splitlines() == [
        f"muav replay: warning: {junk}: byte {len(data)} of {len(data) + 19} starts no tlog "
        f"record; the {len(_record_offsets(data))} records before it are replayed, the rest "
        "is not"]
    # A whole log: no word about it.
    assert run_muav(["replay", str(demo / "gcs.tlog")]).stderr == ""


def _record_offsets(data: bytes) -> list[int]:
    """Offsets of a tlog's records, walked by each frame's length (MAVLink 2 here)."""
    out, i = [], 0
    while i < len(data):
        out.append(i)
        i += 8 + 10 + data[i + 9] + 2 + (13 if data[i + 10] & 1 else 0)
    return out


def test_the_sidecar_names_the_scenario_from_the_tlog_so_a_moved_run_replays(
    tmp_path: Path,
) -> None:
    src = Path(__file__).resolve().parents[2] / "scenarios" / "example.toml"
    (tmp_path / "proj" / "scen").mkdir(parents=True)
    (tmp_path / "proj" / "scen" / "mine.toml").write_text(src.read_text())
    out = tmp_path / "proj" / "runs" / "a"
    res = run_muav(["demo", "--scenario", str(tmp_path / "proj" / "scen" / "mine.toml"),
                    "--duration", "10", "--out", str(out), "--quiet", "--no-figures"])
    assert res.returncode == 0, res.stderr
    side = json.loads((out / "gcs.tlog.json").read_text())
    assert side["scenario"] == "../../scen/mine.toml"
    assert side["scenario_absolute"] == str(tmp_path / "proj" / "scen" / "mine.toml")
    # Move the project: the absolute path is gone, the relative one finds the scenario.
    (tmp_path / "proj").rename(tmp_path / "moved")
    moved = tmp_path / "moved" / "runs" / "a" / "gcs.tlog"
    res = run_muav(["replay", str(moved)])
    assert res.returncode == 0 and res.stderr == "", res.stderr
    # A sidecar of an older run, with the absolute path alone, still replays.
    side = {k: v for k, v in side.items() if k != "scenario_absolute"}
    side["scenario"] = str(tmp_path / "moved" / "scen" / "mine.toml")
    moved.with_name("gcs.tlog.json").write_text(json.dumps(side))
    res = run_muav(["replay", str(moved)])
    assert res.returncode == 0 and res.stderr == "", res.stderr
    # Moved without the scenario: the line names the sidecar and where it looked.
    (tmp_path / "moved" / "scen" / "mine.toml").unlink()
    res = run_muav(["replay", str(moved)])
    assert res.returncode == 2
    assert res.stderr.splitlines() == [
        f"muav replay: error: {moved}.json: scenario {side['scenario']}: no such file (looked "
        f"for {side['scenario']}); give it with --scenario"]
