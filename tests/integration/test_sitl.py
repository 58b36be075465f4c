"""The ground station and the radar payload against real ArduPlane SITL.

Two SITL instances of ``scenarios/sitl-pair.toml`` (each taking off from its own
``[[vehicle]]`` position) at 10x, in a loopback-only network namespace:

* the by-hand commands of ``docs/sitl.md``, run as written: ``muav sitl``,
  then ``muav radar`` (before any ground station: its SERIAL1 links are refused
  until SERIAL0 has a client, and wait), then ``muav gcs``;
* the README's ``muav demo --sitl`` block (ground station first, then the payload).

Each must take both aircraft through the bring-up with every acknowledgement
checked, plan all 300 steps, have its heading commands ACCEPTED, exit 0, and
replay with every set-point matching. The demo's run is also compared with the
same scenario flown by the emulated ArduPlane (``fleet.profile = "arduplane"``):
position RMSE after the first 100 steps within 1.5x, and fewer than 5 heading
command reversals (> 150 degrees between consecutive commands) per aircraft.

Skipped, with the reason, where there is no SITL binary (a fresh clone).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from muav_core.mavlink import translate as tr
from muav_core.mavlink.local_links import read_tlog
from muav_core.metrics import position_rmse_after, reversals_per_aircraft
from muav_core.report import read_steps
from tests.docblocks import command_blocks
from tests.gcs_helpers import fly_emulated_arduplanes, muav_cmd
from tests.sitl_helpers import REPO, require_sitl, run_in_netns, sitl_env

SCENARIO = "scenarios/sitl-pair.toml"
STEPS = 300

pytestmark = pytest.mark.slow


def readme_block(marker: str) -> str:
    """The shell block that follows ``<!-- MARKER -->`` in the README or ``docs/``."""
    found = [b for b in command_blocks() if b.mark == marker]
    assert len(found) == 1, f"{len(found)} blocks marked {marker} in the README and docs/"
    return found[0].text


def check_run(out: Path, env: dict[str, str]) -> dict[str, object]:
    """What every SITL run must show; returns its summary."""
    summary: dict[str, object] = json.loads((out / "summary.json").read_text())
    assert summary["failure"] is None, summary["failure"]
    assert summary["steps"] == STEPS  # every epoch planned
    assert summary["clock"] == "realtime"
    bringups = summary["bringup"]
    assert isinstance(bringups, dict)
    for s in ("1", "2"):
        bu = bringups[s]
        assert bu["phase"] == "ready", bu
        assert bu["takeoff_method"] == "mode"
        # Every bring-up request was answered, and ACCEPTED but for the arm attempts
        # refused (FAILED, "Arm: ...") until the pre-arm checks passed.
        results = {tuple(a) for a in bu["acks"]}
        assert (tr.CMD_ARM_DISARM, tr.RESULT_ACCEPTED) in results
        assert all(r == tr.RESULT_ACCEPTED or c == tr.CMD_ARM_DISARM
                   for c, r in results), results  # fmt: skip
    sent = received = 0
    for _t, was_sent, msg in read_tlog(out / "gcs.tlog"):
        if was_sent and msg.get_type() == "COMMAND_LONG" and int(msg.command) == (
            tr.CMD_GUIDED_CHANGE_HEADING
        ):
            sent += 1
        if not was_sent and msg.get_type() == "COMMAND_ACK" and int(msg.command) == (
            tr.CMD_GUIDED_CHANGE_HEADING
        ):
            assert int(msg.result) == tr.RESULT_ACCEPTED
            received += 1
    # One set-point per aircraft per step (an epoch missing one aircraft's radar plans
    # without it), each answered ACCEPTED.
    assert sent >= 0.95 * 2 * STEPS and received >= 0.99 * sent, (sent, received)
    replay = subprocess.run(muav_cmd("replay", str(out / "gcs.tlog")), capture_output=True,
                            text=True, env=env, timeout=120)  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    assert re.search(rf"replay ok: {sent} set-points", replay.stdout), replay.stdout
    rows = read_steps(out / "steps.csv")
    reversals = reversals_per_aircraft(rows, 2)
    assert all(n < 5 for n in reversals.values()), reversals
    assert summary["heading_reversals"] == {str(i): n for i, n in reversals.items()}
    return summary


def test_readme_sitl_commands_as_written(tmp_path: Path) -> None:
    binary = require_sitl()
    env = sitl_env(binary)
    env.setdefault("MUAV_SITL_DEFAULTS", str(binary.parent / "plane.parm"))
    block = readme_block("sitl-commands")
    lines = block.splitlines()
    assert lines[0].startswith("unshare -rn bash"), "the block starts the namespace"
    (tmp_path / "scenarios").mkdir()
    (tmp_path / SCENARIO).write_text((REPO / SCENARIO).read_text())
    r = run_in_netns("set -e\n" + "\n".join(lines[1:]), tmp_path, env, timeout_s=300)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    assert "replay ok" in r.stdout
    assert "waiting for the peer" in r.stderr  # the payload started before SERIAL1 was bound
    check_run(tmp_path / "run" / "sitl", env)


def _emulated(tmp: Path) -> Path:
    """The same scenario on the emulated ArduPlane, with the same three processes."""
    out = tmp / "emulated"
    _gcs, gcs_out, _radar, _fleet = fly_emulated_arduplanes(
        str(REPO / SCENARIO), str(out), 10, 420, timeout_s=200
    )
    # Every step planned; its exit status may also judge the stale fraction, which says
    # more about this machine's load than about the emulation's flight.
    assert json.loads((out / "summary.json").read_text())["steps"] == STEPS, gcs_out[-2000:]
    return out


def test_sitl_demo_tracks_like_the_calibrated_emulation(tmp_path: Path) -> None:
    binary = require_sitl()
    env = sitl_env(binary)
    env.setdefault("MUAV_SITL_DEFAULTS", str(binary.parent / "plane.parm"))
    (tmp_path / "scenarios").mkdir()
    (tmp_path / SCENARIO).write_text((REPO / SCENARIO).read_text())
    # The README's block as written (muav demo --sitl makes its own namespace).
    r = subprocess.run(["bash", "-c", "set -e\n" + readme_block("sitl-demo")], cwd=tmp_path,
                       capture_output=True, text=True, env=env, timeout=300)  # fmt: skip
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    assert "replay ok" in r.stdout
    out = tmp_path / "out" / "sitl-demo"
    check_run(out, env)
    sitl_rmse = position_rmse_after(read_steps(out / "steps.csv"), 100)
    emu_rmse = position_rmse_after(read_steps(_emulated(tmp_path) / "steps.csv"), 100)
    print(f"position RMSE after step 100: SITL {sitl_rmse:.2f} m, emulation {emu_rmse:.2f} m")
    assert sitl_rmse <= 1.5 * emu_rmse, (sitl_rmse, emu_rmse)


def test_without_a_binary_the_sitl_tests_skip_and_say_why(tmp_path: Path) -> None:
    env = {k: v for k, v in sitl_env(Path("/nonexistent")).items() if k != "MUAV_REQUIRE_SITL"}
    env["MUAV_SITL_BINARY"] = str(tmp_path / "no-such-arduplane")
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
         f"{__file__}::test_readme_sitl_commands_as_written"],
        cwd=REPO, capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:]
    assert "1 skipped" in r.stdout and "no ArduPlane SITL binary at" in r.stdout, r.stdout
