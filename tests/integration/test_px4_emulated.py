"""`muav demo` flies emulated PX4 aircraft (the ``px4`` profile) from the ground, in lockstep.

``scenarios/px4-pair.toml`` (two PX4) and ``scenarios/mixed-pair.toml`` (vehicle 1 the
emulated ArduPlane in GUIDED, vehicle 2 PX4), each through the unmodified demo: the fleet
in its own process and the ground station on 127.0.0.1. Each PX4 aircraft is brought up
(streams, fix, pre-arm, NAV_TAKEOFF, arm, climb to Hold) and then flown with reposition
set-points, every one ACCEPTED; the run plans its 300 steps, exits 0 and its tlog replays
with every set-point matching. The position
RMSE after step 100 is printed (``-s``): it is the figure a PX4 SITL run is held to
within 1.5x of (``docs/px4.md``).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import pytest

from muav_core.mavlink import px4
from muav_core.mavlink import translate as tr
from muav_core.mavlink.local_links import read_tlog
from muav_core.metrics import position_rmse_after, reversals_per_aircraft
from muav_core.report import read_steps
from tests.gcs_helpers import run_muav

REPO = Path(__file__).resolve().parents[2]
STEPS = 300


@pytest.mark.parametrize(("scenario", "px4_ids"), [("px4-pair", (1, 2)), ("mixed-pair", (2,))])
def test_demo_flies_emulated_px4_from_the_ground(tmp_path: Path, scenario: str,
                                                 px4_ids: tuple[int, ...]) -> None:  # fmt: skip
    out = tmp_path / "run"
    res = run_muav(["demo", "--scenario", str(REPO / "scenarios" / f"{scenario}.toml"),
                    "--out", str(out), "--quiet", "--no-figures"], timeout_s=240)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    # The mixed team starts without a prior (its aircraft are up at different times): no
    # estimate until both report, about 35 s in. A pair may join one epoch apart (the
    # bring-up's re-sends are paced by the host clock): its first epoch has one receiver.
    tracked = STEPS - 1 if scenario == "px4-pair" else STEPS - 40
    assert summary["steps"] >= tracked and summary["clock"] == "lockstep"
    assert summary["failure"] is None and summary["track"]["status"] == "confirmed"
    assert summary["command_retries"] == 0
    assert "no MUAV_STEP" not in res.stderr  # no step waited out its lockstep timeout
    for sysid in (1, 2):
        want = "AUTO.LOITER" if sysid in px4_ids else "GUIDED"
        assert summary["aircraft"][str(sysid)]["mode"] == want
    for s in px4_ids:
        bu = summary["bringup"][str(s)]
        assert bu["phase"] == "ready" and bu["takeoff_method"] == "command", bu
        assert bu["acks"] == [[tr.CMD_SET_MESSAGE_INTERVAL, 0], [tr.CMD_SET_MESSAGE_INTERVAL, 0],
                              [tr.CMD_NAV_TAKEOFF, 0], [tr.CMD_ARM_DISARM, 0]]  # fmt: skip
        assert summary["reach"][str(s)]["source"] == "params"
        assert summary["reach"][str(s)]["params"]["FW_R_LIM"] == 50.0

    # On the wire: PX4 aircraft get reposition set-points only, each ACCEPTED; no heading
    # command goes to them.
    sent: Counter[tuple[int, int]] = Counter()
    acked: Counter[tuple[int, int, int]] = Counter()
    for _t, is_sent, m in read_tlog(out / "gcs.tlog"):
        typ = m.get_type()
        if is_sent and typ in ("COMMAND_LONG", "COMMAND_INT"):
            sent[(m.target_system, m.command)] += 1
        elif not is_sent and typ == "COMMAND_ACK" and m.target_system == 255:
            acked[(m.get_srcSystem(), m.command, m.result)] += 1
    rows = read_steps(out / "steps.csv")
    assert len(rows) == summary["steps"]
    for s in px4_ids:
        planned = sum(1 for r in rows if math.isfinite(r[f"uav{s}_cmd_heading_rad"]))
        assert planned > tracked - 40  # planned on from its take-off (about 33 s) on
        n = sent[(s, px4.CMD_DO_REPOSITION)]
        assert n >= planned - 1  # the step it joins on, it keeps its own course
        # Every one ACCEPTED (but the last, whose answer comes after the station stopped).
        assert acked[(s, px4.CMD_DO_REPOSITION, tr.RESULT_ACCEPTED)] >= n - 1
        assert sum(v for k, v in acked.items() if k[:2] == (s, px4.CMD_DO_REPOSITION)) == (
            acked[(s, px4.CMD_DO_REPOSITION, tr.RESULT_ACCEPTED)])
        assert sent[(s, tr.CMD_GUIDED_CHANGE_HEADING)] == 0
    assert all(n < 5 for n in reversals_per_aircraft(rows, 2).values())
    # The tlog replays with every set-point (each reposition point) matching.
    rep = run_muav(["replay", str(out / "gcs.tlog")], timeout_s=120)
    assert rep.returncode == 0 and "replay ok" in rep.stdout + rep.stderr, rep.stderr[-2000:]
    rmse = position_rmse_after(rows, 100)
    print(f"{scenario}: position RMSE after step 100: {rmse:.2f} m")
    assert rmse < 10.0
