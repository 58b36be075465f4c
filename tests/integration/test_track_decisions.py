"""``muav simulate``, ``muav demo`` (the ground station over loopback UDP) and ``muav replay``
make the same track decisions on the same measurements, without a prior.

The no-prior scenario is initiated from the measurements alone with two hypotheses (the
target and its mirror); every run must agree on every step's status, hypotheses and
estimate, and the demo's tlog must replay to every set-point. About 15 s.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from gcs_helpers import run_muav

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "scenarios" / "no-prior.toml"
STEPS = 40
TRACK_COLUMNS = ("est_north_m", "est_east_m", "est_vn_mps", "est_ve_mps", "hypotheses",
                 "p_lead", "track_status", "uav1_cmd_heading_rad", "uav2_cmd_heading_rad")


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("noprior")
    out = {"simulate": base / "sim", "demo": base / "demo"}
    res = run_muav(["simulate", "--scenario", str(SCENARIO), "--duration", str(STEPS),
                    "--out", str(out["simulate"]), "--no-figures"], timeout_s=60.0)
    assert res.returncode == 0, res.stderr
    res = run_muav(["demo", "--scenario", str(SCENARIO), "--duration", str(STEPS),
                    "--out", str(out["demo"]), "--quiet", "--no-figures"], timeout_s=120.0)
    assert res.returncode == 0, res.stderr
    return out


def test_simulate_and_the_ground_station_make_the_same_track_decisions(runs):
    sim, gcs = _rows(runs["simulate"] / "steps.csv"), _rows(runs["demo"] / "steps.csv")
    assert len(sim) == len(gcs) == STEPS
    for a, b in zip(sim, gcs, strict=True):
        for col in TRACK_COLUMNS:
            if col == "track_status":
                assert a[col] == b[col], (a["t_s"], col)
            else:
                assert float(a[col]) == pytest.approx(float(b[col]), rel=1e-9, abs=1e-9), col
    statuses = [r["track_status"] for r in sim]
    assert statuses[0] == "ambiguous" and statuses[-1] == "confirmed"
    assert int(float(sim[0]["hypotheses"])) >= 2
    for name in ("simulate", "demo"):
        track = json.loads((runs[name] / "summary.json").read_text())["track"]
        assert track["status"] == "confirmed" and track["initiations"] == 1
        assert track["history"][-1]["status"] == "confirmed"
        assert track["confirmed_at_s"] <= 15.0


def test_the_no_prior_tlog_replays_to_every_set_point(runs, tmp_path):
    res = run_muav(["replay", str(runs["demo"] / "gcs.tlog"), "--out", str(tmp_path / "r"),
                    "--no-figures"], timeout_s=60.0)
    assert res.returncode == 0, res.stderr
    assert f"{2 * STEPS} set-points over {STEPS} steps match" in res.stdout
    again = _rows(tmp_path / "r" / "steps.csv")
    assert [r["track_status"] for r in again] == [
        r["track_status"] for r in _rows(runs["demo"] / "steps.csv")]


def test_a_run_that_ends_without_a_confirmed_track_exits_1_and_says_why(tmp_path):
    res = run_muav(["simulate", "--scenario", str(SCENARIO), "--duration", "2",
                    "--out", str(tmp_path), "--no-figures"], timeout_s=60.0)
    assert res.returncode == 1
    assert "no confirmed track at the end" in res.stderr
    track = json.loads((tmp_path / "summary.json").read_text())["track"]
    assert track["status"] != "confirmed"
