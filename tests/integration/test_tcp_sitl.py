"""tcp links against real ArduPlane SITL: SERIAL1 before SERIAL0, and a SITL restart.

SITL binds SERIAL1 (5762) only after a client has connected to SERIAL0 (5760),
so a payload started first is refused: its link must wait, connect once the
ground station's link has opened 5760, and both must reconnect when SITL is
restarted. Runs in its own loopback-only network namespace.
"""

from __future__ import annotations

import json
from pathlib import Path

from tests.sitl_helpers import REPO, require_sitl, run_in_netns, sitl_env

_SCRIPT = r'''
import json, subprocess, sys, time
from muav_core.mavlink import links, transport

binary, parm, work = sys.argv[1:4]
out = {}

def sitl():
    log = open(work + "/sitl.log", "ab")
    return subprocess.Popen(
        [binary, "--model", "plane", "--defaults", parm, "-I0", "--sysid", "1",
         "--home", "40.2469,-111.6493,1400,0", "--speedup", "1", "-w"],
        cwd=work, stdout=log, stderr=subprocess.STDOUT)

def heartbeats(link, seconds, lks):
    n = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        transport.wait_readable(lks, 0.1)
        for lk in lks:
            for m in lk.recv():
                if lk is link and m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1:
                    n += 1
        if n:
            return n
    return n

proc = sitl()
time.sleep(1.0)
payload = links.open_link("tcp:127.0.0.1:5762", 254, 158)  # SERIAL1 first: refused for now
payload.on_event = None
both = [payload]
heartbeats(payload, 3.0, both)
out["payload_before"] = list(payload.events)
gcs = links.open_link("tcp:127.0.0.1:5760", 255, 190)
gcs.on_event = None
both.append(gcs)
out["gcs_hb"] = heartbeats(gcs, 10.0, both)
t0 = time.monotonic()
out["payload_hb"] = heartbeats(payload, 15.0, both)
out["payload_connect_s"] = time.monotonic() - t0
proc.terminate()
proc.wait(10)
end = time.monotonic() + 5
while time.monotonic() < end and (gcs.stats.disconnects == 0 or payload.stats.disconnects == 0):
    transport.wait_readable(both, 0.1)
    for lk in both:
        lk.recv()
proc = sitl()  # restarted
try:
    out["gcs_hb_after"] = heartbeats(gcs, 20.0, both)
    out["payload_hb_after"] = heartbeats(payload, 20.0, both)
finally:
    proc.terminate()
    proc.wait(10)
out["gcs_events"] = list(gcs.events)
out["payload_events"] = list(payload.events)
out["gcs_stats"] = gcs.stats.as_dict()
out["payload_stats"] = payload.stats.as_dict()
print(json.dumps(out))
'''


def test_tcp_links_wait_for_sitl_serial1_and_survive_a_sitl_restart(tmp_path: Path) -> None:
    binary = require_sitl()
    parm = binary.parent / "plane.parm"
    script = tmp_path / "probe.py"
    script.write_text(_SCRIPT)
    r = run_in_netns(
        f"exec timeout 120 {sitl_env(binary)['PATH'].split(':')[0]}/python {script} "
        f"{binary} {parm} {tmp_path}",
        cwd=REPO, env={**sitl_env(binary), "PYTHONPATH": str(REPO)}, timeout_s=150,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    p, g = "tcp:127.0.0.1:5762", "tcp:127.0.0.1:5760"
    assert out["payload_before"] == [f"{p}: waiting for the peer (connection refused); retrying"]
    assert out["gcs_hb"] >= 1 and out["payload_hb"] >= 1
    assert out["payload_connect_s"] < 10.0  # within a few retries of SITL binding 5762
    assert out["gcs_hb_after"] >= 1 and out["payload_hb_after"] >= 1
    for url, events in ((g, out["gcs_events"]), (p, out["payload_events"])):
        assert events[-1] == f"{url}: connected", events
        assert any(e.startswith(f"{url}: ") and e.endswith("; reconnecting") for e in events)
    assert out["gcs_stats"]["connects"] == 2 and out["gcs_stats"]["disconnects"] == 1
    assert out["payload_stats"]["connects"] == 2 and out["payload_stats"]["disconnects"] == 1
    assert out["gcs_stats"]["bad_crc"] == 0 and out["payload_stats"]["bad_crc"] == 0
