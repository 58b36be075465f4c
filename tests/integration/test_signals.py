"""SIGTERM and SIGHUP end every long-running command as Ctrl-C does: outputs written.

``kill``, ``timeout`` and ``docker stop`` send SIGTERM, a closed terminal SIGHUP. A
ground station stopped that way still leaves summary.json and steps.csv beside its
tlog, and exits 1 (it did not plan every step it was asked for); the fleet and the
payload print their JSON report. Ctrl-C (SIGINT to the whole process group, as a
terminal sends it) of an in-process command ends it with status 130 and one line
saying what it kept.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

from tests.gcs_helpers import free_udp_port, muav_cmd, stop_process
from tests.sitl_helpers import REPO, require_sitl, sitl_env


def _wait_for(path: Path, timeout_s: float) -> None:
    t_end = time.monotonic() + timeout_s
    while not path.exists() or path.stat().st_size == 0:
        assert time.monotonic() < t_end, f"{path} never appeared"
        time.sleep(0.1)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_demo_stopped_by_signal_writes_its_outputs(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        muav_cmd("demo", "--clock", "realtime", "--speedup", "5", "--duration", "300",
                 "--out", str(out), "--quiet", "--no-figures"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        _wait_for(out / "gcs.tlog", 20.0)
        time.sleep(3.0)  # some steps planned, most not
        proc.send_signal(sig)
        _out, err = proc.communicate(timeout=30)
    finally:
        stop_process(proc)
    assert proc.returncode == 1, err[-1500:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "interrupted"
    assert 0 < summary["steps"] < 300
    assert len((out / "steps.csv").read_text().splitlines()) == summary["steps"] + 1


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_fleet_and_payload_report_on_signal(sig: signal.Signals) -> None:
    gcs_port, payload_port = free_udp_port(), free_udp_port()
    fleet = subprocess.Popen(
        muav_cmd("vehicles", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--clock", "realtime",
                 "--speedup", "5", "--duration", "300", "--quiet"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    radar = subprocess.Popen(
        muav_cmd("radar", "--vehicle", f"udpin:127.0.0.1:{payload_port}", "--out-link",
                 f"udpout:127.0.0.1:{gcs_port}", "--quiet"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        time.sleep(2.0)
        for p in (fleet, radar):
            p.send_signal(sig)
        fleet_out, _ = fleet.communicate(timeout=20)
        radar_out, _ = radar.communicate(timeout=20)
    finally:
        stop_process(fleet)
        stop_process(radar)
    assert "aircraft" in json.loads(fleet_out.splitlines()[-1])
    assert "aircraft" in json.loads(radar_out.splitlines()[-1])


def _ctrl_c(proc: subprocess.Popen[str], timeout_s: float = 30.0) -> tuple[str, str]:
    """SIGINT to the process group, as a terminal's Ctrl-C; the outputs once it has ended."""
    os.killpg(proc.pid, signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"still running {timeout_s} s after Ctrl-C: {err[-1500:]}")


def _start_group(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(muav_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # fmt: skip


def _interrupted_sweep(after_s: float, *args: str) -> tuple[str, float]:
    """``muav ARGS`` interrupted ``after_s`` into it (some runs finished, most not): its
    stderr and how long it took to stop; it must exit 130."""
    proc = _start_group(*args)
    try:
        time.sleep(after_s)
        t0 = time.monotonic()
        _, err = _ctrl_c(proc)
        stopped_s = time.monotonic() - t0
    finally:
        stop_process(proc)
    assert proc.returncode == 130, err[-1500:]
    return err, stopped_s


def test_ctrl_c_of_simulate_says_what_was_kept(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    proc = _start_group("simulate", "--duration", "50000", "--out", str(out))
    try:
        time.sleep(4.0)  # well inside the run
        _, err = _ctrl_c(proc)
    finally:
        stop_process(proc)
    assert proc.returncode == 130, err[-1500:]
    assert err.splitlines() == [f"muav simulate: interrupted; nothing written to {out}/"], err


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_of_montecarlo_keeps_the_finished_runs(tmp_path: Path, workers: str) -> None:
    out = tmp_path / "mc"
    err, stopped_s = _interrupted_sweep(8.0, "montecarlo", "--runs", "60", "--duration", "30",
                                        "--workers", workers, "--no-progress", "--out", str(out))
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err[-1500:]
    m = re.fullmatch(r"muav montecarlo: interrupted after (\d+) of 60 runs; (.*)", lines[0])
    assert m, lines[0]
    done = int(m.group(1))
    assert 0 < done < 60, lines[0]
    assert m.group(2) == f"kept in {out}/: runs.csv with the finished runs (no report)"
    assert len((out / "runs.csv").read_text().splitlines()) == done + 1
    assert not (out / "report.md").exists()
    assert stopped_s < 15.0  # the queued runs are not waited for


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_of_tracks_keeps_the_finished_runs(tmp_path: Path, workers: str) -> None:
    out = tmp_path / "tracks"
    err, stopped_s = _interrupted_sweep(6.0, "tracks", "--runs", "50", "--workers", workers,
                                        "--out", str(out))
    assert "Traceback" not in err, err[-1500:]
    last = err.splitlines()[-1]
    m = re.fullmatch(r"muav tracks: interrupted after (\d+) of 640 runs; kept in (.*)/: rows.csv",
                     last)  # fmt: skip
    assert m and m.group(2) == str(out), last
    assert len((out / "rows.csv").read_text().splitlines()) == int(m.group(1)) + 1
    assert not (out / "report.md").exists()
    assert stopped_s < 15.0  # the queued runs are not waited for


def test_ctrl_c_of_replay_to_says_how_much_was_sent(tmp_path: Path) -> None:
    demo = subprocess.run(muav_cmd("demo", "--duration", "120", "--out", str(tmp_path / "d"),
                                   "--quiet", "--no-figures"),
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert demo.returncode == 0, demo.stderr[-1500:]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        url = f"udpout:127.0.0.1:{rx.getsockname()[1]}"
        proc = _start_group("replay", str(tmp_path / "d" / "gcs.tlog"), "--to", url,
                            "--speed", "1")  # fmt: skip
        try:
            time.sleep(4.0)  # the 120 s log re-sent at its own pace: far from done
            out, err = _ctrl_c(proc)
        finally:
            stop_process(proc)
        rx.settimeout(0.2)
        received = 0
        with contextlib.suppress(TimeoutError):
            while received < 100_000:
                rx.recv(4096)
                received += 1
    assert proc.returncode == 130, err[-1500:]
    m = re.fullmatch(rf"muav replay: interrupted after re-sending (\d+) packets to {url}; "
                     r"nothing written", err.strip())  # fmt: skip
    assert m, err
    assert 0 < int(m.group(1)) == received


def test_ctrl_c_of_the_sitl_demo_writes_its_outputs_as_the_emulated_demo(tmp_path: Path) -> None:
    binary = require_sitl()
    out = tmp_path / "sitl-demo"
    proc = subprocess.Popen(
        muav_cmd("demo", "--sitl", "--scenario", str(REPO / "scenarios" / "sitl-pair.toml"),
                 "--speedup", "10", "--out", str(out), "--quiet"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        env=sitl_env(binary),
    )  # fmt: skip
    try:
        _wait_for(out / "gcs.tlog", 60.0)
        time.sleep(15.0)  # brought up and tracking: some of the 300 steps planned
        _, err = _ctrl_c(proc, 60.0)
    finally:
        stop_process(proc)
    assert proc.returncode == 1, err[-1500:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "interrupted"
    assert 0 < summary["steps"] < 300
    last = err.strip().splitlines()[-1]
    assert last == f"muav demo: run failed: {summary['failure']}", err[-1500:]
    assert summary["failure"] == f"{summary['steps']} of 300 steps planned (interrupted)"
    for name in ("steps.csv", "trajectories.png", "criterion.png"):
        assert (out / name).stat().st_size > 0, name
