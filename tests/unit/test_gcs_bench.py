"""The team benchmark's table and arguments, and a short lockstep run with and without clutter."""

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


def test_detection_flags_set_the_scenario_s_radar(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """--clutter and --p-detect become [radar] keys of the scenario the bench writes."""
    from muav_core.sources import load_scenario

    path = tmp_path / "ring4.toml"
    path.write_text(bench.team_scenario_toml(4, p_detect=0.8, clutter_per_epoch=2.5))
    radar = load_scenario(str(path)).radar
    assert (radar.p_detect, radar.clutter_per_epoch) == (0.8, 2.5)
    assert load_scenario(str(path)).n_vehicles == 4
    # The defaults leave the paper's scenario text as it is.
    plain = bench.team_scenario_toml(4)
    assert "clutter_per_epoch" not in plain and "p_detect" not in plain
    path.write_text(plain)
    assert load_scenario(str(path)).radar.detection_is_perfect
    with pytest.raises(ValueError, match="already"):
        bench.with_detection(bench.with_detection("[radar]\n", 0.5, 1.0), 0.5, 1.0)
    with pytest.raises(ValueError, match=r"\[radar\]"):
        bench.with_detection("[target]\n", 0.5, 1.0)


def test_the_team_run_is_given_the_flags(monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    """main writes the flags into the scenario each run loads, and prints them in its header."""
    from muav_core.sources import load_scenario

    seen: list[tuple[float, float]] = []

    def fake_run(spec: str, clock: str, duration_s: float, speedup: float,
                 pin: bool = False, tlog_path: object = None) -> dict[str, object]:  # fmt: skip
        radar = load_scenario(spec).radar
        seen.append((radar.p_detect, radar.clutter_per_epoch))
        return {**_row(load_scenario(spec).n_vehicles, 5.0, 0, 0), "detections_per_scan": 2.9}

    monkeypatch.setattr(bench, "_run", fake_run)
    monkeypatch.setattr(bench, "reference_tick_ms", lambda spec: 0.5)
    assert bench.main(["team", "--n", "3,5", "--clutter", "2", "--p-detect", "0.9",
                       "--no-tlog"]) == 0  # fmt: skip
    assert seen == [(0.9, 2.0), (0.9, 2.0)]
    out = capsys.readouterr().out
    assert "clutter 2 per receiver and epoch, p_detect 0.9" in out.splitlines()[0]
    head = [c.strip() for c in out.splitlines()[1].strip("|").split("|")]
    assert [c.strip() for c in out.splitlines()[3].strip("|").split("|")][
        head.index("det/scan")] == "2.90"  # fmt: skip


@pytest.mark.parametrize(
    ("flag", "text"),
    [("--clutter", "-1"), ("--clutter", "1001"), ("--clutter", "nan"), ("--clutter", "x"),
     ("--p-detect", "0"), ("--p-detect", "1.5"), ("--p-detect", "nan"), ("--duration", "0"),
     ("--speedup", "-2")],
)  # fmt: skip
def test_bad_detection_values_are_one_line_and_exit_2(capsys, flag: str, text: str) -> None:  # type: ignore[no-untyped-def]
    for which in ("team", "lockstep"):
        if flag == "--speedup" and which == "lockstep":
            continue  # lockstep has no speed-up
        with pytest.raises(SystemExit) as e:
            bench.main([which, flag, text])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"argument {flag}" in err, err


def _lockstep_row(capsys, *flags: str) -> dict[str, object]:  # type: ignore[no-untyped-def]
    import json

    assert bench.main(["lockstep", "--duration", "20", "--no-pin", *flags]) == 0
    captured = capsys.readouterr()
    assert "lockstep: clutter" in captured.err
    row: dict[str, object] = json.loads(captured.out)
    return row


def test_clutter_reaches_the_station_over_the_wire(capsys) -> None:  # type: ignore[no-untyped-def]
    """20 s of the paper's pair over loopback UDP: with --clutter 2 the scans the station
    plans on carry false alarms (about 3 detections a scan), without it one each."""
    clean = _lockstep_row(capsys)
    cluttered = _lockstep_row(capsys, "--clutter", "2")
    assert clean["steps_planned"] == cluttered["steps_planned"] == 20
    assert clean["scans_planned"] == cluttered["scans_planned"] == 40
    assert (clean["clutter_per_epoch"], clean["p_detect"]) == (0.0, 1.0)
    assert (cluttered["clutter_per_epoch"], cluttered["p_detect"]) == (2.0, 1.0)
    assert clean["detections_planned"] == 40 and clean["detections_per_scan"] == 1.0
    n_clutter = cluttered["detections_planned"]
    assert isinstance(n_clutter, int) and n_clutter > 40 + 40  # Poisson(2) a scan: ~120
    assert cluttered["radar_received"] == n_clutter  # every scan has >= 1 detection here
