"""Scans end to end: the emulated fleet sends them, the station plans them, replay agrees;
a tlog whose radar frames carry no scan fields replays as it did."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from gcs_helpers import run_muav

DATA = Path(__file__).resolve().parents[1] / "data"
REPO = Path(__file__).resolve().parents[2]


def _strip_planner_ms(text: str) -> list[list[str]]:
    lines = text.splitlines()
    col = lines[0].split(",").index("planner_ms")
    return [[v for j, v in enumerate(line.split(",")) if j != col] for line in lines]


def test_a_demo_with_missed_detections_and_clutter_counts_them_and_replays(
    tmp_path: Path,
) -> None:
    out = tmp_path / "demo"
    res = run_muav(["demo", "--scenario", str(REPO / "scenarios" / "manoeuvre-clutter.toml"),
                    "--duration", "120", "--out", str(out), "--quiet", "--no-figures"],
                   timeout_s=180.0)  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    scans = summary["scans"]
    # p_detect 0.8 and Poisson(2) clutter: a scan is empty with probability 0.2 e^-2 (2.7 %),
    # so about 6 of the 2 x 116 planned scans; none is lost on the loopback link.
    assert 1 <= scans["empty_scans"] <= 20, scans
    assert scans["incomplete_scans"] == scans["absent_scans"] == 0, scans
    assert scans["lost_scan_parts"] == scans["inconsistent_scans"] == 0, scans
    assert summary["failure"] is None and summary["epochs_missing"] == 0
    steps = summary["steps"]
    rep = run_muav(["replay", str(out / "gcs.tlog"), "--out", str(tmp_path / "r"),
                    "--no-figures"], timeout_s=120.0)  # fmt: skip
    assert rep.returncode == 0, rep.stderr
    assert f"over {steps} steps match the log" in rep.stdout
    assert _strip_planner_ms((out / "steps.csv").read_text()) == _strip_planner_ms(
        (tmp_path / "r" / "steps.csv").read_text())


def test_a_tlog_without_scan_fields_replays_every_set_point(tmp_path: Path) -> None:
    tlog = tmp_path / "gcs.tlog"
    shutil.copyfile(DATA / "paper_no_scan_fields.tlog", tlog)
    shutil.copyfile(DATA / "paper_no_scan_fields.tlog.json", tmp_path / "gcs.tlog.json")
    res = run_muav(["replay", str(tlog), "--out", str(tmp_path / "r"), "--no-figures"])
    assert res.returncode == 0, res.stderr
    assert "replay ok: 24 set-points over 12 steps match the log" in res.stdout
    assert _strip_planner_ms((DATA / "paper_no_scan_fields.steps.csv").read_text()) == (
        _strip_planner_ms((tmp_path / "r" / "steps.csv").read_text()))
