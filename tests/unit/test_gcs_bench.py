"""The team benchmark's table and arguments (the benchmark itself is run by hand)."""

from __future__ import annotations

import pytest

from muav import gcs_bench as bench


def _row(n: int, p99: float, retries: int, drops: int | None) -> dict[str, object]:
    return {"n_vehicles": n, "radar_received": 10 * n, "radar_used_in_plans": 10 * n,
            "radar_expected": 10 * n, "stale": 0, "aircraft_dropped": 0,
            "udp_drops_gcs": 0, "udp_drops_fleet": drops, "command_retries": retries,
            "command_latency_ms_p50": 5.0, "command_latency_ms_p99": p99,
            "command_latency_ms_max": p99 + 1.0, "gcs_cpu_share": 0.05,
            "fleet_cpu_share": 0.1, "packets_per_aircraft_s_min": 43.9,
            "load_1min": 1.0}  # fmt: skip


def test_table_gives_the_range_over_repeats_per_team_size() -> None:
    rows = [_row(128, 12.25, 0, 0), _row(64, 9.0, 0, None), _row(128, 8.0, 3, 0)]
    lines = bench.team_table(rows).splitlines()
    assert len(lines) == 4
    cells64 = [c.strip() for c in lines[2].strip("|").split("|")]
    cells128 = [c.strip() for c in lines[3].strip("|").split("|")]
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    assert cells64[:2] == ["64", "1"] and cells128[:2] == ["128", "2"]
    assert cells128[head.index("p99 ms")] == "8.0-12.2"
    assert cells128[head.index("retries")] == "0-3"
    assert cells64[head.index("udp drops gcs/fleet")] == "0/-"  # not measured: '-'
    assert cells64[head.index("gcs cpu %")] == "5.0"


@pytest.mark.parametrize("text", ["0", "251", "64,x", ""])
def test_team_sizes_out_of_range_are_refused(text: str) -> None:
    with pytest.raises(SystemExit) as e:
        bench.main(["team", "--n", text])
    assert e.value.code == 2


def test_team_sizes_parse() -> None:
    assert bench._team_sizes("64,128,250") == [64, 128, 250]


def test_machine_references_beside_the_figures(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Steal time between two /proc/stat readings, and the in-process reference tick."""
    t0 = [100, 0, 50, 800, 0, 0, 0, 50]
    t1 = [200, 0, 100, 1550, 0, 0, 0, 150]  # 1000 ticks in all, 100 of them stolen
    assert bench._steal_pct(t0, t1) == 10.0
    assert bench._steal_pct(None, t1) is None
    path = tmp_path / "ring8.toml"
    path.write_text(bench.team_scenario_toml(8))
    assert 0.0 < bench.reference_tick_ms(str(path), repeats=3) < 1000.0
    row = {**_row(8, 5.0, 0, 0), "arrival_latency_ms_p50": 6.0, "arrival_latency_ms_p99": 9.5,
           "reference_tick_ms": 0.5, "host_steal_pct": None}  # fmt: skip
    lines = bench.team_table([row]).splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[head.index("from arrival p50/p99 ms")] == "6.0/9.5"
    assert cells[head.index("steal %")] == "-"  # not measured
