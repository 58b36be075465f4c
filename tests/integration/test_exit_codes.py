"""Exit status of every long-running command: 0 did what was asked, 1 failed with a reason.

A failed run's reason is the last line on stderr. Everything runs on 127.0.0.1 with
short durations, bounded in wall time; independent processes run side by side, so
the whole file costs about the longest of them per test (~40 s in all here).
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import time
from pathlib import Path

from tests.gcs_helpers import free_udp_port, muav_cmd, stop_process


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(muav_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def _finish(proc: subprocess.Popen[str], timeout_s: float = 40.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


def _last(err: str) -> str:
    lines = err.strip().splitlines()
    return lines[-1] if lines else ""


def _station(port: int, out: Path, *extra: str) -> subprocess.Popen[str]:
    return _start("gcs", "--listen", f"udpin:127.0.0.1:{port}", "--out", str(out),
                  "--no-figures", "--quiet", "--idle-timeout", "2", "--max-wall", "30",
                  *extra)  # fmt: skip


def test_peer_stopping_first_after_a_lossy_run_is_success(tmp_path: Path) -> None:
    """20% loss both ways; the fleet stops at its last epoch, before the station's idle timeout."""
    port = free_udp_port()
    gcs = _station(port, tmp_path / "gcs", "--duration", "20")
    time.sleep(0.5)  # it binds its port
    fleet = _start("vehicles", "--gcs", f"udpout:127.0.0.1:{port}", "--clock", "realtime",
                   "--speedup", "20", "--duration", "20", "--loss", "0.2", "--quiet")  # fmt: skip
    f_code, f_out, f_err = _finish(fleet)
    g_code, _, g_err = _finish(gcs)
    assert g_code == 0, g_err[-2000:]
    summary = json.loads((tmp_path / "gcs" / "summary.json").read_text())
    assert summary["failure"] is None and summary["link_health"]["rejected_total"] == 0
    assert f_code == 0, f_err[-2000:]
    assert json.loads(f_out.splitlines()[-1])["failure"] is None


def test_signing_key_mismatch_fails_both_sides_naming_the_signature(tmp_path: Path) -> None:
    (tmp_path / "a.key").write_text("alpha\n")
    (tmp_path / "b.key").write_text("beta\n")
    port = free_udp_port()
    gcs = _station(port, tmp_path / "gcs", "--duration", "10", "--max-wall", "4",
                   "--signing-key", str(tmp_path / "a.key"))  # fmt: skip
    time.sleep(0.5)
    fleet = _start("vehicles", "--gcs", f"udpout:127.0.0.1:{port}", "--clock", "realtime",
                   "--duration", "10", "--start-timeout", "4", "--quiet",
                   "--signing-key", str(tmp_path / "b.key"))  # fmt: skip
    g_code, _, g_err = _finish(gcs)
    f_code, f_out, f_err = _finish(fleet)
    assert g_code == 1
    last = _last(g_err)
    assert last.startswith("muav gcs: no planning step completed (wall-time limit): "), last
    assert "frames rejected: bad signature (check --signing-key" in last
    # Said while it happened too, not only at the end.
    assert "warning: " in g_err and "rejected: bad signature" in g_err.split("warning: ")[1]
    summary = json.loads((tmp_path / "gcs" / "summary.json").read_text())
    assert summary["link_health"]["rejected"]["bad_signature"] > 0
    assert summary["failure"] == last.removeprefix("muav gcs: ")
    # The station answers nobody it cannot authenticate: the fleet hears nothing.
    assert f_code == 1
    last = _last(f_err)
    assert last.startswith("muav vehicles: nothing received from the ground station in "), last
    assert last.endswith("; gave up after --start-timeout 4 s"), last
    failure = json.loads(f_out.splitlines()[-1])["failure"]
    assert "another --signing-key" in failure and failure == last.removeprefix("muav vehicles: ")


def test_fleet_and_payload_with_nobody_to_talk_to_fail() -> None:
    port, v_port, out_port = free_udp_port(), free_udp_port(), free_udp_port()
    # udp: listens (as in mavutil): with no ground station sending first, every send drops.
    fleet = _start("vehicles", "--gcs", f"udp:127.0.0.1:{port}", "--clock", "realtime",
                   "--speedup", "10", "--duration", "20", "--no-wait-gcs", "--quiet")  # fmt: skip
    radar = _start("radar", "--vehicle", f"udpin:127.0.0.1:{v_port}", "--out-link",
                   f"udpout:127.0.0.1:{out_port}", "--max-wall", "2", "--quiet")  # fmt: skip
    f_code, f_out, f_err = _finish(fleet)
    r_code, r_out, r_err = _finish(radar)
    assert f_code == 1
    last = _last(f_err)
    assert last.startswith("muav vehicles: nothing received from the ground station in "), last
    assert f"on udp:127.0.0.1:{port}; all " in last and "sends dropped: nobody to send to" in last
    report = json.loads(f_out.splitlines()[-1])
    assert report["failure"] == last.removeprefix("muav vehicles: ")
    assert r_code == 1
    assert _last(r_err).startswith("muav radar: nothing received from the aircraft in "), r_err
    assert json.loads(r_out.splitlines()[-1])["failure"] is not None


def test_lockstep_fleet_ends_soon_after_its_station_and_says_why(tmp_path: Path) -> None:
    """The README's separate-process recipe with a station that plans 20 of 900 steps."""
    port = free_udp_port()
    url = f"udpout:127.0.0.1:{port}"
    fleet = _start("vehicles", "--gcs", url, "--clock", "lockstep", "--quiet")
    gcs = _start("gcs", "--listen", f"udpin:127.0.0.1:{port}", "--clock", "lockstep",
                 "--duration", "20", "--out", str(tmp_path / "gcs"), "--no-figures", "--quiet",
                 "--max-wall", "30")  # fmt: skip
    g_code, _, g_err = _finish(gcs)
    t_gcs = time.monotonic()
    f_code, f_out, f_err = _finish(fleet, 20.0)
    after_s = time.monotonic() - t_gcs
    assert g_code == 0, g_err[-2000:]
    assert f_code == 1, f_err[-2000:]
    assert after_s < 8.0 + 4.0, after_s  # --gcs-lost-timeout 8, not a 5 s wait per step
    last = _last(f_err)
    assert re.fullmatch(r"muav vehicles: nothing received from the ground station in 8 s on "
                        + re.escape(url) + r" since vehicle t = (19|20)\.0 s \(it stopped, or "
                        r"the link is down\)", last), last  # fmt: skip
    report = json.loads(f_out.splitlines()[-1])
    assert report["failure"] == last.removeprefix("muav vehicles: ")
    assert report["steps"] <= 24 and report["lockstep_timeouts"] <= 2 * 2  # 2 aircraft


def test_fleet_with_nobody_there_gives_up_after_its_start_timeout() -> None:
    """Nobody on a UDP or a TCP link: the fleet gives up after --start-timeout (30 s unless
    given, as its --help says; 3 s here) with one line naming the link."""
    r = subprocess.run(muav_cmd("vehicles", "--help"), capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert "without one the run ends with status 1 (default: 30.0)" in " ".join(r.stdout.split())
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        tcp_port = s.getsockname()[1]  # closed again: nobody listens there
    urls = (f"udpout:127.0.0.1:{free_udp_port()}", f"tcp:127.0.0.1:{tcp_port}")
    fleets = [(u, _start("vehicles", "--gcs", u, "--duration", "2", "--start-timeout", "3",
                         "--quiet")) for u in urls]  # fmt: skip
    t0 = time.monotonic()
    for url, proc in fleets:
        code, out, err = _finish(proc, 45.0)
        assert code == 1, err[-2000:]  # it ran and failed: not "error:" (bad input, exit 2)
        assert "error:" not in err and "Traceback" not in err, err[-2000:]
        last = _last(err)
        assert re.fullmatch(r"muav vehicles: nothing received from the ground station in "
                            r"(2|3) s on " + re.escape(url) + r" \(is it running and "
                            r"sending here\?\); gave up after --start-timeout 3 s",
                            last), last  # fmt: skip
        assert json.loads(out.splitlines()[-1])["steps"] == 0
    assert time.monotonic() - t0 < 15.0


def test_demo_replay_and_their_failures(tmp_path: Path) -> None:
    demo = _start("demo", "--duration", "15", "--out", str(tmp_path / "demo"), "--quiet",
                  "--no-figures")  # fmt: skip
    # A realtime demo whose fleet dies mid-run.
    killed = _start("demo", "--clock", "realtime", "--speedup", "10", "--duration", "200",
                    "--out", str(tmp_path / "killed"), "--quiet", "--no-figures")  # fmt: skip
    sim = _start("simulate", "--duration", "15", "--out", str(tmp_path / "sim"))
    try:
        t_end = time.monotonic() + 30
        while not list(Path("/proc", str(killed.pid), "task").glob("*/children")) or not (
            tmp_path / "killed" / "gcs.tlog"
        ).exists():
            assert time.monotonic() < t_end
            time.sleep(0.1)
        time.sleep(1.5)  # some steps planned
        kids = Path(f"/proc/{killed.pid}/task/{killed.pid}/children").read_text().split()
        assert kids, "the demo's fleet"
        os.kill(int(kids[0]), signal.SIGKILL)
        k_code, _, k_err = _finish(killed)
    finally:
        stop_process(killed)
    d_code, _, d_err = _finish(demo)
    s_code, _, s_err = _finish(sim)
    assert d_code == 0, d_err[-2000:]
    assert s_code == 0, s_err[-2000:]
    assert k_code == 1
    assert _last(k_err).startswith("muav demo: run failed: "), k_err[-2000:]
    assert _last(k_err).endswith("steps planned (the fleet exited with status -9)")
    tlog = str(tmp_path / "demo" / "gcs.tlog")
    ok = subprocess.run(muav_cmd("replay", tlog), capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr[-2000:]
    # Another seed decides other set-points: the log does not match.
    bad = subprocess.run(muav_cmd("replay", tlog, "--seed", "5"), capture_output=True,
                         text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 1
    assert _last(bad.stderr).startswith("muav replay: first mismatch at step "), bad.stderr


def test_paper_and_montecarlo_finish_with_status_0(tmp_path: Path) -> None:
    paper = _start("paper", "--duration", "5", "--out", str(tmp_path / "paper"))
    mc = _start("montecarlo", "--runs", "2", "--duration", "5", "--workers", "1",
                "--no-progress", "--out", str(tmp_path / "mc"))  # fmt: skip
    p_code, _, p_err = _finish(paper, 120)
    m_code, _, m_err = _finish(mc, 120)
    assert p_code == 0, p_err[-2000:]
    assert m_code == 0, m_err[-2000:]


def test_muav_alone_prints_its_usage_on_stderr_with_status_2() -> None:
    res = subprocess.run(muav_cmd(), capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stdout == ""
    assert res.stderr.startswith("usage: muav ") and "COMMAND" in res.stderr
    assert "simulate" in res.stderr and "replay" in res.stderr  # the commands are listed


def test_the_readme_exit_code_table_lists_the_codes_commands_exit_with() -> None:
    """0, 1, 2, 3 (a PX4 SITL sensor stall: muav sitl) and 130 (interrupted in-process
    commands), each said where it is used."""
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    section = text.split("## Errors and exit codes", 1)[1].split("\n## ", 1)[0]
    table = re.findall(r"(?m)^\| (\d+) \| (.+) \|$", section)
    assert [code for code, _ in table] == ["0", "1", "2", "3", "130"]
    meaning = dict(table)
    assert "no command" in meaning["2"]
    assert "muav sitl" in meaning["3"] and "start the run again" in meaning["3"]
    assert "interrupted" in meaning["130"] and "what it kept" in meaning["130"]
