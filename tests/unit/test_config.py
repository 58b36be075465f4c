"""Scenario files: the paper preset, and one clear error naming the bad key."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from muav_core import config

REPO = Path(__file__).resolve().parents[2]


def test_paper_preset_matches_section_v(paper):
    assert paper.duration_s == 900.0 and paper.dt_s == 1.0 and paper.steps == 900
    assert [(v.north_m, v.east_m) for v in paper.vehicles] == [(1500.0, 50.0), (-2000.0, -2000.0)]
    assert all(v.speed_mps == 10.0 for v in paper.vehicles)
    assert paper.target.state == (1000.0, -1000.0, 0.0, 20.0)
    assert paper.radar.range_var_m2 == 10.0 and paper.process_noise.q == 10.0
    assert not paper.process_noise.in_truth


def test_shipped_scenario_file_equals_preset(paper):
    assert config.from_toml(REPO / "scenarios" / "paper.toml") == paper


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text((REPO / "scenarios" / "paper.toml").read_text() + text)
    return p


@pytest.mark.parametrize(
    "extra, key",
    [
        ("\n[planner]\nml_samples = 2\n", "planner.ml_samples"),
        ("\n[fleet]\nbogus = 1\n", "fleet.bogus"),
        ("\n[planner]\ngrid_step_deg = 'one'\n", "planner.grid_step_deg"),
        ("\n[fleet]\nprofile = 'arduplane-nosuch'\n", "fleet.profile"),
    ],
)
def test_bad_key_is_named(tmp_path, extra, key):
    with pytest.raises(config.ConfigError, match=key.replace(".", r"\.")):
        config.from_toml(_write(tmp_path, extra))


@pytest.mark.parametrize("value", ["0", "51", "2.5"])
def test_filter_iterations_validated(tmp_path, value):
    text = (REPO / "scenarios" / "paper.toml").read_text()
    text = text.replace("[filter]\n", f"[filter]\niterations = {value}\n", 1)
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(config.ConfigError, match=r"filter\.iterations"):
        config.from_toml(p)


def test_arduplane_profiles_load(tmp_path):
    for profile in ("arduplane", "arduplane-notakeoff"):
        sc = config.from_toml(_write(tmp_path, f"\n[fleet]\nprofile = '{profile}'\n"))
        assert sc.fleet.profile == profile


def test_bad_value_in_existing_table(tmp_path):
    text = (
        (REPO / "scenarios" / "paper.toml")
        .read_text()
        .replace("range_var_m2 = 10.0", "range_var_m2 = -1.0")
    )
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(config.ConfigError, match=r"radar\.range_var_m2"):
        config.from_toml(p)


def test_missing_vehicle_key(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("name = 'x'\n[[vehicle]]\neast_m = 0.0\n")
    with pytest.raises(config.ConfigError, match=r"vehicle\[0\]\.north_m"):
        config.from_toml(p)


def test_cli_reports_bad_file_and_runs_nothing(tmp_path):
    p = _write(tmp_path, "\n[planner]\nml_samples = 2\n")
    out = tmp_path / "out"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "muav_core.cli",
            "simulate",
            "--scenario",
            str(p),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2
    assert "planner.ml_samples" in res.stderr
    assert res.stderr.count("\n") == 1  # one clear line, no traceback
    assert not out.exists()


def test_a_monte_carlo_run_loads_by_name():
    from muav_core.experiments import montecarlo as mc

    sc = config.load_scenario("mc:0:87")
    assert sc == mc.random_scenario(mc.Task(0, 87, 300.0))[0]
    assert sc != config.load_scenario("mc:0:88") and sc.duration_s == 300.0
    assert config.is_named_scenario("mc:0:87") and config.is_named_scenario("paper")
    assert not config.is_named_scenario("scenarios/paper.toml")


@pytest.mark.parametrize("spec", ["mc:0", "mc:a:1", "mc:-1:2", "mc:0:1:2", "mc::", "mc:0:\u00b2"])
def test_a_bad_monte_carlo_name_is_refused(spec):
    with pytest.raises(config.ConfigError, match="mc:SEED:RUN"):
        config.load_scenario(spec)
