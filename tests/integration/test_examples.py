"""Every shipped scenario file loads and flies: ``muav simulate`` for a few simulated seconds.

Runs the parser and command ``muav simulate`` runs, in this process, on each file of
``scenarios/`` and of the package's ``muav_core/scenarios/``. About 2 s in all.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from muav import cli
from muav_core import sources

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted(
    [*(REPO / "scenarios").glob("*.toml"), *(REPO / "muav_core" / "scenarios").glob("*.toml")]
)
EXAMPLES = ("example.toml", "arduplane.toml")  # the files users copy: every key commented
STEPS = 5


def test_the_examples_are_shipped():
    names = {p.name for p in SHIPPED}
    assert set(EXAMPLES) <= names and {"paper.toml", "sitl-pair.toml"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=[str(p.relative_to(REPO)) for p in SHIPPED])
def test_a_shipped_scenario_flies_in_process(path, tmp_path, capsys):
    scenario = sources.load_scenario(str(path))
    out = tmp_path / "out"
    argv = ["simulate", "--scenario", str(path), "--duration", str(STEPS * scenario.dt_s),
            "--out", str(out), "--no-figures"]  # fmt: skip
    args = cli.build_parser("simulate").parse_args(argv)
    assert args.func(args) == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == scenario.name and summary["steps"] == STEPS
    assert summary["n_vehicles"] == scenario.n_vehicles
    assert summary["unplannable_steps"] == 0
    assert math.isfinite(summary["pos_rmse_m"]) and summary["pos_rmse_m"] < 100.0
    assert math.isfinite(summary["final_trace_P"]) and summary["final_trace_P"] > 0.0


def test_the_arduplane_example_selects_the_profile():
    sc = sources.load_scenario(str(REPO / "scenarios" / "arduplane.toml"))
    assert sc.fleet.profile == "arduplane"
    assert all(v.turn_model == "bank-limited" for v in sc.vehicles)
    assert 'profile = "arduplane"' in (REPO / "scenarios" / "arduplane.toml").read_text()


@pytest.mark.parametrize("name", EXAMPLES)
def test_every_key_of_an_example_is_commented(name):
    """The first time a key appears (per table kind), its line says what it is."""
    seen: set[tuple[str, str]] = set()
    table = ""
    for line in (REPO / "scenarios" / name).read_text().splitlines():
        if header := re.match(r"\s*\[\[?([\w.]+)\]\]?", line):
            table = header.group(1)
        elif key := re.match(r"\s*(\w+)\s*=", line):
            if (table, key.group(1)) not in seen:
                assert "#" in line, f"{name}: [{table}] {key.group(1)} has no comment"
            seen.add((table, key.group(1)))
    assert len(seen) >= 20
