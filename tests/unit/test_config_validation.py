"""Every scenario value is checked when the file is loaded: one ConfigError line naming the key.

Each key of every table gets its non-finite, out-of-range and wrong-type values; the files
themselves (missing, a directory, unreadable, not UTF-8, not TOML) get one line naming the
file. Three bad files go through ``muav simulate`` itself. About 5 s (500 cases).
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest

from muav_core import config

REPO = Path(__file__).resolve().parents[2]
PAPER = tomllib.loads((REPO / "scenarios" / "paper.toml").read_text("utf-8"))

NAN, INF = math.nan, math.inf
# Bad values by kind of key. "pos": a positive number; "nonneg": >= 0; "finite": any sign.
BAD: dict[str, list[Any]] = {
    "pos": [NAN, INF, -INF, -1.0, 0.0, "1", [1.0], True],
    "nonneg": [NAN, INF, -1.0, "1", {"a": 1}],
    "finite": [NAN, INF, -INF, "1", [0.0]],
    "int_pos": [0, -1, 1.5, "1", True],
    "int_nonneg": [-1, 1.5, "1", NAN],
    "flag": ["true", 1, 0.0],
    "choice": ["nosuch", 1, ["paper"]],
    "text": ["", 1, "a\nb"],
    "vec_pos": [[NAN, 1.0, 1.0, 1.0], [1.0, INF, 1.0, 1.0], [1.0, 1.0, -1.0, 1.0],
                [1.0, 1.0, 1.0, 0.0], [1.0, 1.0, 1.0], {"a": 1.0}, "1", [1.0, 1.0, 1.0, "1"]],
    "vec_area": [[NAN, 1.0, 0.0, 1.0], [0.0, 1.0, 0.0, 2e6], [1.0, 0.0, 0.0, 1.0],
                 [0.0, 1.0, 5.0, 5.0], [0.0, 1.0], "1"],
    "vec_nonneg": [[NAN, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, INF], [-1.0, 1.0, 1.0, 1.0],
                   [0.0, 0.0, 0.0, 0.0], [1.0, 1.0], {"a": 1.0}],
    "sysid_list": [[0], [255], [1, -3], [1.0], [True], [NAN], "1", 7, {"a": 1},
                   list(range(1, 252))],
}  # fmt: skip

# Every key a scenario file can hold, with its kind and its out-of-range values.
KEYS: dict[tuple[str, str], tuple[str, list[Any]]] = {
    ("", "name"): ("text", ["x" * 81]),
    ("", "duration_s"): ("pos", []),
    ("", "dt_s"): ("pos", [1e-9, 0.009, 601.0]),
    ("", "seed"): ("int_nonneg", []),
    ("base", "lat_deg"): ("finite", [90.5, -91.0]),
    ("base", "lon_deg"): ("finite", [180.5, -181.0]),
    ("base", "alt_m"): ("finite", [-1001.0, 10_001.0]),
    ("radar", "carrier_hz"): ("pos", [1e5, 1e12]),
    ("radar", "range_var_m2"): ("pos", [1e13]),
    ("radar", "range_rate_var_m2ps2"): ("pos", [1e13]),
    ("radar", "p_detect"): ("pos", [1.5]),
    ("radar", "clutter_per_epoch"): ("nonneg", [1001.0]),
    ("radar", "window_range_m"): ("pos", [2e7]),
    ("radar", "window_range_rate_mps"): ("pos", [2e5]),
    ("target", "north_m"): ("finite", [2e6]),
    ("target", "east_m"): ("finite", [-2e6]),
    ("target", "vn_mps"): ("finite", [1001.0]),
    ("target", "ve_mps"): ("finite", [-1001.0]),
    ("target", "manoeuvre"): ("text", []),  # a list of tables: tests/unit/test_targets.py
    ("process_noise", "model"): ("choice", ["Paper"]),
    ("process_noise", "q"): ("nonneg", [2e6]),
    ("process_noise", "in_truth"): ("flag", []),
    ("filter", "initial_std"): ("vec_pos", [[1.0, 1.0, 1.0, 2e6]]),
    ("filter", "gate_probability"): ("pos", [1.5]),
    ("filter", "iterations"): ("int_pos", [51]),
    ("filter", "prior"): ("choice", ["None"]),
    ("filter", "search_area_m"): ("vec_area", []),
    ("filter", "speed_std_mps"): ("pos", [1001.0]),
    ("filter", "motion"): ("choice", ["IMM"]),
    ("filter", "imm_q_high"): ("pos", [2e6]),
    ("filter", "imm_switch_probability"): ("pos", [0.5]),
    ("track", "initiate_pos_std_m"): ("pos", [2e6]),
    ("track", "confirm_probability"): ("pos", [0.5, 1.0]),
    ("track", "confirm_epochs"): ("int_pos", [10_001]),
    ("track", "keep_probability"): ("pos", [0.6]),
    ("track", "challenge_probability"): ("pos", [0.6]),
    ("track", "prune_probability"): ("nonneg", [0.5]),
    ("track", "max_hypotheses"): ("int_pos", [65]),
    ("track", "integrity_window"): ("int_pos", [10_001]),
    ("track", "integrity_false_alarm"): ("pos", [0.5]),
    ("track", "ambiguous_plan"): ("choice", ["mix"]),
    ("track", "integrity"): ("flag", []),
    ("track", "watch_epochs"): ("int_nonneg", [10_001]),
    ("wind", "vn_mps"): ("finite", [101.0]),
    ("wind", "ve_mps"): ("finite", [-101.0]),
    ("vehicle", "north_m"): ("finite", [2e6]),
    ("vehicle", "east_m"): ("finite", [2e6]),
    ("vehicle", "heading_deg"): ("finite", [361.0, -361.0]),
    ("vehicle", "speed_mps"): ("pos", [301.0]),
    ("vehicle", "alpha_psi"): ("pos", [101.0]),
    ("vehicle", "alt_m"): ("pos", [10_001.0]),
    ("vehicle", "turn_model"): ("choice", ["bank_limited"]),
    ("vehicle", "roll_limit_deg"): ("pos", [90.0]),
    ("vehicle", "roll_tau_s"): ("nonneg", [11.0]),
    ("vehicle", "heading_gain_per_s"): ("pos", [101.0]),
    ("vehicle", "turn_efficiency"): ("pos", [1.01]),
    ("planner", "grid_step_deg"): ("pos", [91.0]),
    ("planner", "grid_offset_deg"): ("finite", [361.0]),
    ("planner", "max_candidates"): ("int_pos", [10**13]),
    ("planner", "chunk_candidates"): ("int_pos", [10**9]),
    ("planner", "ml_samples"): ("int_pos", [2, 10_001]),
    ("planner", "max_turn_deg"): ("pos", [181.0]),
    ("planner", "info_horizon"): ("int_pos", [1001]),
    ("planner", "trace_weights"): ("vec_nonneg", [[1.0, 1.0, 1.0, 2e6]]),
    ("planner", "guarded_grid_deg"): ("pos", [91.0]),
    ("planner", "guarded_rounds"): ("int_nonneg", [1001]),
    ("planner", "guarded_pair_grid_deg"): ("pos", [91.0]),
    ("planner", "guarded_pair_max_candidates"): ("int_nonneg", [10**10]),
    ("fleet", "telemetry_hz"): ("pos", [101.0]),
    ("fleet", "gcs_timeout_s"): ("pos", [3601.0]),
    ("fleet", "profile"): ("choice", ["arduplane-nosuch"]),
    ("vehicle", "autopilot"): ("choice", ["ardupilot", "PX4"]),
    ("fleet", "heading_accel_mps2"): ("pos", [101.0]),
    ("gcs", "bringup"): ("flag", []),
    ("gcs", "takeoff_alt_m"): ("pos", [10_001.0]),
    ("gcs", "hold_alt"): ("flag", []),
    ("gcs", "alt_reached_m"): ("pos", [1001.0]),
    ("gcs", "climb_rate_mps"): ("nonneg", [101.0]),
    ("gcs", "position_hz"): ("pos", [101.0]),
    ("gcs", "status_hz"): ("pos", [101.0]),
    ("gcs", "quiet_streams"): ("flag", []),
    ("gcs", "retry_s"): ("pos", [61.0]),
    ("gcs", "heading_min_interval_s"): ("nonneg", [3601.0]),
    ("gcs", "drift_warn_s"): ("pos", [3601.0]),
    ("gcs", "max_stale_fraction"): ("nonneg", [1.01]),
    ("gcs", "sysids"): ("sysid_list", []),
    ("gcs", "trust_after_s"): ("nonneg", [3601.0]),
    ("gcs", "max_speedup"): ("pos", [0.5, 10_001.0]),
    ("gcs", "silent_after_s"): ("pos", [3601.0]),
    ("gcs", "host_silent_after_s"): ("pos", [3601.0]),
    ("gcs", "ack_timeout_s"): ("pos", [61.0]),
    ("gcs", "max_retries"): ("int_nonneg", [101]),
    ("gcs", "max_clock_lag_s"): ("pos", [3601.0]),
}

# Values on the edge of a range that must load.
GOOD: list[tuple[str, str, Any]] = [
    ("", "dt_s", 0.01), ("", "dt_s", 600.0), ("", "seed", 0), ("base", "alt_m", -400.0),
    ("base", "lat_deg", -90.0), ("radar", "carrier_hz", 1e6), ("target", "vn_mps", -30.0),
    ("process_noise", "q", 0.0), ("process_noise", "model", "wna"),
    ("filter", "gate_probability", 1.0), ("wind", "vn_mps", -5.0),
    ("vehicle", "heading_deg", -90.0), ("vehicle", "speed_mps", 22), ("vehicle", "roll_tau_s", 0.0),
    ("vehicle", "turn_model", "bank-limited"), ("planner", "trace_weights", [1.0, 0.0, 0.0, 0.0]),
    ("planner", "guarded_rounds", 0), ("planner", "guarded_pair_max_candidates", 0),
    ("gcs", "climb_rate_mps", 0.0), ("gcs", "heading_min_interval_s", 0.0),
    ("track", "prune_probability", 0.0), ("gcs", "max_stale_fraction", 0.0),
    ("filter", "prior", "none"), ("filter", "search_area_m", [-5000.0, 5000, -1e6, 1e6]),
    ("track", "ambiguous_plan", "mixture"),
    ("gcs", "sysids", [1, 254]), ("gcs", "sysids", []), ("gcs", "trust_after_s", 0.0),
    ("gcs", "max_speedup", 1.0), ("gcs", "max_retries", 0), ("gcs", "ack_timeout_s", 60.0),
    ("fleet", "profile", "arduplane-notakeoff"), ("vehicle", "autopilot", "px4"),
]  # fmt: skip


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _dump(data: dict[str, Any]) -> str:
    """A scenario mapping as TOML text: top-level keys, then [tables], then [[arrays]]."""

    def is_array(v: Any) -> bool:
        return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)

    lines = [f"{k} = {_toml(v)}" for k, v in data.items()
             if not isinstance(v, dict) and not is_array(v)]  # fmt: skip
    for k, v in data.items():
        if isinstance(v, dict):
            lines += [f"[{k}]", *(f"{kk} = {_toml(vv)}" for kk, vv in v.items())]
    for k, v in data.items():
        for table in v if is_array(v) else []:
            lines += [f"[[{k}]]", *(f"{kk} = {_toml(vv)}" for kk, vv in table.items())]
    return "\n".join(lines) + "\n"


def _with(table: str, key: str, value: Any, vehicle: int = 0) -> dict[str, Any]:
    data: dict[str, Any] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in PAPER.items()}
    data["vehicle"] = [dict(v) for v in PAPER["vehicle"]]
    if table == "":
        data[key] = value
    elif table == "vehicle":
        data["vehicle"][vehicle][key] = value
    else:
        data.setdefault(table, {})[key] = value
    return data


def _load(tmp_path: Path, data: dict[str, Any]) -> config.Scenario:
    p = tmp_path / "bad.toml"
    p.write_text(_dump(data), "utf-8")
    return config.from_toml(p)


def _where(table: str, key: str) -> str:
    return {"": key, "vehicle": f"[[vehicle]] #1 {key}"}.get(table, f"[{table}] {key}")


ROWS = [
    pytest.param(t, k, v, id=f"{t or 'top'}.{k}={_toml(v)}")
    for (t, k), (kind, extra) in KEYS.items()
    for v in BAD[kind] + extra
]


def test_every_key_of_a_scenario_file_is_in_the_table():
    top = {f.name for f in dataclasses.fields(config.Scenario)
           if not dataclasses.is_dataclass(f.default_factory)}  # fmt: skip
    assert top == {"name", "duration_s", "dt_s", "seed", "vehicles"}
    keys = {("", k) for k in top - {"vehicles"}}
    keys |= {("vehicle", f.name) for f in dataclasses.fields(config.VehicleInit)}
    for f in dataclasses.fields(config.Scenario):
        if dataclasses.is_dataclass(f.default_factory):  # a [table]
            keys |= {(f.name, g.name) for g in dataclasses.fields(f.default_factory)}
    assert keys == set(KEYS)


def test_the_paper_file_round_trips_through_the_writer(tmp_path):
    assert _load(tmp_path, _with("", "name", "paper")) == config.paper_scenario()


@pytest.mark.parametrize("table, key, value", ROWS)
def test_a_bad_value_is_one_line_naming_the_key(tmp_path, table, key, value):
    with pytest.raises(config.ConfigError) as err:
        _load(tmp_path, _with(table, key, value))
    msg = str(err.value)
    assert msg.startswith(f"{tmp_path / 'bad.toml'}: {_where(table, key)} = ")
    assert "\n" not in msg


@pytest.mark.parametrize("table, key, value", GOOD, ids=[f"{t}.{k}={v}" for t, k, v in GOOD])
def test_a_value_on_the_edge_of_its_range_loads(tmp_path, table, key, value):
    sc = _load(tmp_path, _with(table, key, value))
    got = sc.vehicles[0] if table == "vehicle" else getattr(sc, table) if table else sc
    assert getattr(got, key) == (tuple(value) if isinstance(value, list) else value)


@pytest.mark.parametrize(
    "table, key, value, says",
    [
        ("wind", "vn_mps", NAN, "[wind] vn_mps = nan: must be a finite number"),
        ("base", "alt_m", INF, "[base] alt_m = inf: must be a finite number"),
        ("vehicle", "speed_mps", "fast", '[[vehicle]] #1 speed_mps = "fast": expected a number'),
        ("", "dt_s", 1e-9, "dt_s = 1e-09: must be in [0.01, 600] s (the planning epoch"),
        ("filter", "initial_std", {"a": 1}, "initial_std = {a = 1}: expected a list of 4 numbers"),
        ("fleet", "profile", "arduplan", "did you mean 'arduplane'?"),
        ("planner", "ml_samples", 2, "[planner] ml_samples = 2: must be in [3, 10000]"),
    ],
)  # fmt: skip
def test_the_message_says_what_is_wrong(tmp_path, table, key, value, says):
    with pytest.raises(config.ConfigError) as err:
        _load(tmp_path, _with(table, key, value))
    assert says in str(err.value)


def test_the_second_vehicle_is_named(tmp_path):
    with pytest.raises(config.ConfigError, match=r"\[\[vehicle\]\] #2 alt_m = nan: "):
        _load(tmp_path, _with("vehicle", "alt_m", NAN, vehicle=1))


def test_too_many_epochs_is_refused_with_the_bound(tmp_path):
    data = _with("", "dt_s", 0.01)
    data["duration_s"] = 20_000.0
    with pytest.raises(config.ConfigError) as err:
        _load(tmp_path, data)
    assert "duration_s = 20000.0: 2000000 epochs of dt_s = 0.01 s; at most 1000000" in str(
        err.value
    )


def test_a_run_shorter_than_a_step_is_refused(tmp_path):
    data = _with("", "dt_s", 2.0)
    data["duration_s"] = 1.0
    with pytest.raises(config.ConfigError, match=r"duration_s = 1\.0: must be at least dt_s"):
        _load(tmp_path, data)


@pytest.mark.parametrize(
    "extra, says",
    [
        ({"fleet": {"profil": "guided"}}, "[fleet] profil: unknown key; did you mean 'profile'?"),
        ({"radar": {"carier_hz": 1e9}}, "[radar] carier_hz: unknown key; did you mean 'carrier_hz"),
        ({"gcs": {"seed": 3}}, "[gcs] seed: unknown key; seed is a top-level key"),
        ({"fleet": {"zzz": 1}}, "[fleet] zzz: unknown key (known: telemetry_hz, gcs_timeout_s"),
        ({"dtt_s": 1.0}, "dtt_s: unknown key; did you mean 'dt_s'?"),
        ({"fleets": {"profile": "arduplane"}}, "[fleets]: unknown table; did you mean [fleet]?"),
        ({"vehicles": [{"north_m": 0.0}]}, "[vehicles]: unknown table; did you mean [[vehicle]]?"),
        ({"wind": 3.0}, "[wind] = 3.0: expected a table"),
        ({"vehicle": {"north_m": 0.0}}, "vehicle = {north_m = 0.0}: expected one or more"),
        ({"vehicle": [{"east_m": 0.0}]}, "[[vehicle]] #1 north_m: required key missing"),
    ],
)  # fmt: skip
def test_an_unknown_or_misplaced_key_is_named(tmp_path, extra, says):
    data = {k: v for k, v in _with("", "name", "x").items() if k not in extra} | extra
    p = tmp_path / "bad.toml"
    p.write_text(_dump(data), "utf-8")
    with pytest.raises(config.ConfigError) as err:
        config.from_toml(p)
    assert says in str(err.value) and "\n" not in str(err.value)


def test_a_file_without_aircraft_is_refused(tmp_path):
    p = tmp_path / "empty.toml"
    p.write_text("")
    with pytest.raises(config.ConfigError, match=r"empty\.toml: \[\[vehicle\]\]: at least one"):
        config.from_toml(p)


def _file_error(path: Path) -> str:
    with pytest.raises(config.ConfigError) as err:
        config.from_toml(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    return msg


def test_a_missing_file_is_named(tmp_path):
    assert "no such scenario file" in _file_error(tmp_path / "nosuch.toml")


def test_a_directory_is_not_a_scenario_file(tmp_path):
    assert "is a directory" in _file_error(tmp_path)


def test_an_unreadable_file_is_named(tmp_path, monkeypatch):
    p = tmp_path / "locked.toml"
    p.write_text((REPO / "scenarios" / "paper.toml").read_text())
    if os.geteuid() != 0:  # root reads it anyway
        p.chmod(0)
        assert "cannot be read: permission denied" in _file_error(p)
        p.chmod(0o600)

    def refuse(self: Path) -> bytes:
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", refuse)
    assert "cannot be read: permission denied" in _file_error(p)


def test_a_file_that_is_not_utf8_is_named(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(b'name = "x"\n# caf\xe9\n')
    assert "not UTF-8 text (byte 0xe9 on line 2)" in _file_error(p)


def test_a_toml_syntax_error_is_named_with_its_line(tmp_path):
    p = tmp_path / "syntax.toml"
    p.write_text('name = "x"\ndt_s = = 1\n')
    assert "not valid TOML" in (msg := _file_error(p)) and "line 2" in msg


def test_a_misspelt_scenario_name_says_what_scenario_takes(tmp_path, monkeypatch):
    from muav_core import sources

    monkeypatch.chdir(tmp_path)
    with pytest.raises(config.ConfigError, match=r"^papr: no such scenario file \(--scenario"):
        sources.load_scenario("papr")


def test_replace_is_validated_too(paper):
    with pytest.raises(config.ConfigError, match=r"\[wind\] vn_mps = nan"):
        paper.replace(wind=config.Wind(vn_mps=NAN))


@pytest.mark.parametrize(
    "table, key, value, says",
    [
        ("wind", "vn_mps", NAN, "[wind] vn_mps = nan: must be a finite number"),
        ("", "dt_s", 1e-9, "dt_s = 1e-09: must be in [0.01, 600] s"),
        ("radar", "carier_hz", 1e9, "[radar] carier_hz: unknown key; did you mean 'carrier_hz'?"),
    ],
)
def test_muav_simulate_refuses_a_bad_file_in_one_line(tmp_path, table, key, value, says):
    """Through the installed ``muav`` script, as a user runs it: exit 2, one line, no run."""
    p = tmp_path / "bad.toml"
    p.write_text(_dump(_with(table, key, value)), "utf-8")
    out = tmp_path / "out"
    muav = Path(sys.executable).with_name("muav")
    cmd = [str(muav)] if muav.exists() else [sys.executable, "-m", "muav.cli"]
    res = subprocess.run(
        [*cmd, "simulate", "--scenario", str(p), "--duration", "2", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert says in res.stderr and str(p) in res.stderr
    assert not (out / "summary.json").exists()


@pytest.mark.parametrize("key", ["initiate_pos_std_m", "reinitiate_after_epochs"])
def test_a_moved_key_says_where_it_went(tmp_path, key):
    """A [gcs] key that moved to [track] is named with its new place, not as unknown."""
    with pytest.raises(config.ConfigError, match=rf"\[gcs\] {key}: .*\[track\]"):
        _load(tmp_path, _with("gcs", key, 200.0))
