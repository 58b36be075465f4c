"""`muav paper` writes its report, table and every figure (shortened run)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from muav import cli
from muav_core import costs, simulate
from muav_core.config import paper_scenario
from muav_core.experiments import paper
from muav_core.types import TargetEstimate


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert cli.main(["paper", "--out", str(out), "--duration", "60"]) == 0
    return out


def test_report_and_all_figures(paper_out):
    for name in paper.FIGURE_FILES:
        assert (paper_out / name).stat().st_size > 10_000, name
    text = (paper_out / "report.md").read_text()
    for name in paper.FIGURE_FILES:
        assert f"]({name})" in text
    assert "Where we differ from the paper" in text
    # The report cites the repository's own conventions document, which must exist.
    assert "Conventions: docs/conventions.md." in text
    assert (Path(__file__).resolve().parents[2] / "docs" / "conventions.md").is_file()
    # 3 costs x 4 planners in the table.
    rows = [ln for ln in text.splitlines() if ln.startswith("| trace |") or
            ln.startswith("| info |") or ln.startswith("| entropy |")]
    assert len(rows) == 12
    for cost in ("trace", "info", "entropy"):
        for planner in ("brute", "ml", "guarded", "straight"):
            s = json.loads((paper_out / "runs" / f"{cost}_{planner}" / "summary.json").read_text())
            assert s["steps"] == 60 and s["cost"] == cost and s["planner"] == planner


def test_brute_ratio_is_one_and_straight_is_worse(paper_out):
    text = (paper_out / "report.md").read_text()
    cells = {}
    for ln in text.splitlines():
        parts = [p.strip() for p in ln.strip("|").split("|")]
        if len(parts) == 12 and parts[0] in ("trace", "info", "entropy"):
            cells[(parts[0], parts[1])] = float(parts[3])
    for cost in ("trace", "info", "entropy"):
        assert cells[(cost, "brute")] == 1.0
        assert abs(cells[(cost, "ml")] - 1.0) < 0.05
    assert cells[("trace", "straight")] > 1.0
    assert cells[("info", "straight")] < 1.0  # info is maximised


def test_surface_is_the_cost_evaluated_on_the_grid():
    s = paper_scenario()
    rec = simulate.run(s, "brute", "trace", duration_s=1.0)[0]
    psi, vals = paper.surface(s, "trace", rec, step_deg=10.0)
    assert psi.shape == (36,) and vals.shape == (36, 36)
    est = TargetEstimate(rec.t_s, rec.x, rec.P)
    prob = costs.make_problem(est, rec.uav_pos_m, rec.uav_airspeed_mps, s, "trace")
    i, j = 7, 23
    direct = costs.evaluate(prob, np.radians([[psi[i], psi[j]]]))[0]
    assert vals[i, j] == direct
    # The brute-force command of that decision is the grid minimum of the same surface (1 deg).
    _, fine = paper.surface(s, "trace", rec, step_deg=1.0)
    k = np.unravel_index(np.argmin(fine), fine.shape)
    cmd = np.degrees(rec.cmd_heading_rad) % 360.0
    assert np.allclose(cmd, k, atol=1e-6)
