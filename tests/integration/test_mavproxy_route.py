"""MAVProxy headless as the router between `muav gcs` and the fleet: the same run as direct.

Lockstep, paper scenario, 60 steps. Direct: ``muav demo``. Routed: the aircraft
listen on their own ports (``--gcs udpin:``), MAVProxy has one master per
aircraft (it routes targeted messages to the master that saw that system's
HEARTBEAT; one udpin master would answer only its last sender) and one output to
``muav gcs``; MAVProxy runs with our dialect (through the documented wrapper) so
it routes ``MUAV_STEP`` by its target. The commanded headings must be identical,
and pymavlink's mavlogdump must read the routed run's tlog.
"""

from __future__ import annotations

import csv
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.gcs_helpers import free_udp_port, muav_cmd, stop_process

STEPS = 60
MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")

pytestmark = pytest.mark.skipif(
    not Path(MAVPROXY).exists(),
    reason="MAVProxy not installed (pip install --no-deps mavproxy pyserial)",
)


def _two_free_ports() -> int:
    """P with P and P + 1 both free on 127.0.0.1 (the fleet's udpin layout)."""
    for _ in range(50):
        p = free_udp_port()
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", p + 1))
            return p
        except OSError:
            continue
    raise RuntimeError("no two consecutive free UDP ports")


def _cmds(run: Path) -> list[tuple[str, str]]:
    with (run / "steps.csv").open() as f:
        return [(r["uav1_cmd_heading_rad"], r["uav2_cmd_heading_rad"]) for r in csv.DictReader(f)]


def test_routed_through_mavproxy_gives_the_same_headings(tmp_path: Path) -> None:
    direct = tmp_path / "direct"
    res = subprocess.run(
        muav_cmd("demo", "--duration", str(STEPS), "--out", str(direct), "--quiet", "--no-figures"),
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]

    routed = tmp_path / "routed"
    gcs_port = free_udp_port()
    p = _two_free_ports()
    gcs = subprocess.Popen(
        muav_cmd("gcs", "--listen", f"udpin:127.0.0.1:{gcs_port}", "--duration", str(STEPS),
              "--clock", "lockstep", "--out", str(routed), "--quiet", "--no-figures",
              "--max-wall", "90"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    proxy = subprocess.Popen(
        [sys.executable, "-m", "muav_core.mavlink.dialect", "run", MAVPROXY, "--dialect=muav",
         f"--master=udpout:127.0.0.1:{p}", f"--master=udpout:127.0.0.1:{p + 1}",
         f"--out=udpout:127.0.0.1:{gcs_port}", "--non-interactive",
         f"--state-basedir={tmp_path}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
    )  # fmt: skip
    fleet = subprocess.Popen(
        muav_cmd("vehicles", "--scenario", "paper", "--gcs", f"udpin:127.0.0.1:{p}", "--clock",
              "lockstep", "--duration", str(STEPS), "--start-timeout", "30", "--quiet"),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        gcs_out, _ = gcs.communicate(timeout=120)
    finally:
        stop_process(gcs)
        fleet_out = stop_process(fleet)
        proxy_out = stop_process(proxy)
    why = [ln for ln in gcs_out.splitlines() if "run failed" in ln or "no planning" in ln]
    assert gcs.returncode == 0, (why, gcs_out[-800:], proxy_out[-800:])
    assert "Detected vehicle 1:1" in proxy_out and "Detected vehicle 2:1" in proxy_out
    assert '"lockstep_timeouts": 0' in fleet_out, fleet_out[-500:]
    a, b = _cmds(direct), _cmds(routed)
    assert len(a) == len(b) == STEPS
    assert a == b  # the 17-digit values: bit for bit

    dump = subprocess.run(
        [sys.executable, "-m", "muav_core.mavlink.dialect", "run", "mavlogdump.py",
         "--dialect=muav", "--types=COMMAND_LONG,MUAV_STEP", str(routed / "gcs.tlog")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert dump.returncode == 0, dump.stderr
    assert dump.stdout.count("MUAV_STEP") >= 2 * STEPS
    assert dump.stdout.count("COMMAND_LONG") >= 2 * STEPS
