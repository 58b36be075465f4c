"""Scenario files: the paper preset, and one clear error naming the bad key."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from muav_core import config, sources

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
        ("\n[planner]\nml_samples = 2\n", "[planner] ml_samples = 2"),
        ("\n[fleet]\nbogus = 1\n", "[fleet] bogus: unknown key"),
        ("\n[planner]\ngrid_step_deg = 'one'\n", '[planner] grid_step_deg = "one"'),
        ("\n[fleet]\nprofile = 'arduplane-nosuch'\n", '[fleet] profile = "arduplane-nosuch"'),
    ],
)
def test_bad_key_is_named(tmp_path, extra, key):
    with pytest.raises(config.ConfigError) as err:
        config.from_toml(_write(tmp_path, extra))
    assert key in str(err.value)


@pytest.mark.parametrize("value", ["0", "51", "2.5"])
def test_filter_iterations_validated(tmp_path, value):
    text = (REPO / "scenarios" / "paper.toml").read_text()
    text = text.replace("[filter]\n", f"[filter]\niterations = {value}\n", 1)
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(config.ConfigError, match=rf"\[filter\] iterations = {value}: "):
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
    with pytest.raises(config.ConfigError, match=r"\[radar\] range_var_m2 = -1\.0: must be in"):
        config.from_toml(p)


def test_missing_vehicle_key(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("name = 'x'\n[[vehicle]]\neast_m = 0.0\n")
    with pytest.raises(config.ConfigError, match=r"\[\[vehicle\]\] #1 north_m: required key"):
        config.from_toml(p)


def test_cli_reports_bad_file_and_runs_nothing(tmp_path):
    p = _write(tmp_path, "\n[planner]\nml_samples = 2\n")
    out = tmp_path / "out"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "muav.cli",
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
    assert "[planner] ml_samples = 2: must be in [3, 10000]" in res.stderr
    assert res.stderr.count("\n") == 1  # one clear line, no traceback
    assert not out.exists()


def test_a_monte_carlo_run_loads_by_name():
    from muav_core.experiments import montecarlo as mc

    sc = sources.load_scenario("mc:0:87")
    assert sc == mc.random_scenario(mc.Task(0, 87, 300.0))[0]
    assert sc != sources.load_scenario("mc:0:88") and sc.duration_s == 300.0
    assert sources.is_named_scenario("mc:0:87") and sources.is_named_scenario("paper")
    assert not sources.is_named_scenario("scenarios/paper.toml")


@pytest.mark.parametrize(
    "spec, seed, target, uavs",
    [  # as muav montecarlo drew them before the generator moved to muav_core.sources
        ("mc:0:87", 1128579340, (573.2898316193434, 260.66508329459856, 16.214188111147237,
         11.708975356380746), [(815.5393674618011, 885.7264062244259, 64.87413827936263),
         (809.8002452460628, 645.2975365963481, 333.552714830762)]),
        ("mc:3:5", 1897219178, (136.6734157837819, 883.7501111106607, 16.077047701546483,
         -11.896576700975743), [(577.6754569496079, 690.5604566758126, 344.1912510031563),
         (102.24720932990184, 282.19522913770567, 49.44744853653311)]),
    ],
)  # fmt: skip
def test_a_monte_carlo_run_is_the_same_run_as_before(spec, seed, target, uavs):
    sc = sources.load_scenario(spec)
    assert sc.seed == seed and sc.target.state == target
    assert [(v.north_m, v.east_m, v.heading_deg) for v in sc.vehicles] == uavs
    assert sc.filter.gate_probability == 1.0 and sc.duration_s == 300.0


def test_loading_a_scenario_imports_no_experiment():
    """config and the scenario sources sit below the study: no import cycle through it."""
    code = (
        "import sys\n"
        "import muav_core.config\n"
        "loaded = [m for m in sys.modules if m.startswith('muav_core.experiments')]\n"
        "assert not loaded, loaded\n"
        "from muav_core import sources\n"
        "sources.load_scenario('mc:0:87')\n"
        "loaded = [m for m in sys.modules if m.startswith(('muav_core.experiments',\n"
        "          'muav_core.simulate'))]\n"
        "assert not loaded, loaded\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("spec", ["mc:0", "mc:a:1", "mc:-1:2", "mc:0:1:2", "mc::", "mc:0:\u00b2"])
def test_a_bad_monte_carlo_name_is_refused(spec):
    with pytest.raises(config.ConfigError, match="mc:SEED:RUN"):
        sources.load_scenario(spec)
