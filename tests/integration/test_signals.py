"""SIGTERM and SIGHUP end every long-running command as Ctrl-C does: outputs written.

``kill``, ``timeout`` and ``docker stop`` send SIGTERM, a closed terminal SIGHUP. A
ground station stopped that way still leaves summary.json and steps.csv beside its
tlog, and exits 1 (it did not plan every step it was asked for); the fleet and the
payload print their JSON report.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.gcs_helpers import free_udp_port, muav_cmd, stop_process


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
