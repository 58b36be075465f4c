"""The live page of a manoeuvring target in clutter, tracked by the IMM, in headless Chromium.

``scenarios/manoeuvre-clutter.toml`` with its two manoeuvres brought forward to 20 s
(a 90 degree right turn at 9 deg/s for 10 s) and 40 s (0.5 m/s^2 for 20 s), 70 vehicle
seconds of ``muav demo`` in real time at x10 (about 7 s of wall time). Watched at
1280 x 800 while it runs, the page must show what a user reads off it:

* the manoeuvres: a table row each, the one in progress highlighted at the step the
  page shows (checked against the scenario's windows all through the run), the
  truth's manoeuvring stretch drawn in orange on the map and shaded on the time axes
  (both probed in the canvases' pixels);
* the IMM's model probabilities of the step shown, as bars with their percentages, and
  their series, equal to ``steps.csv``'s ``p_model_*`` columns;
* the scan counters per receiver and in all, whose totals are ``summary.json``'s
  ``scans``.

A paper demo (one motion model, perfect detection, no manoeuvre) shows none of the three.
Skipped where Playwright or Chromium is missing, as ``test_web_page.py``. Cost: about 15 s.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from muav_core.report import read_steps
from tests.browser_helpers import free_tcp_port, playwright_or_skip, served

ROOT = Path(__file__).resolve().parents[2]
TURN = (20.0, 30.0)  # the manoeuvres of the test's scenario [s]: from, to
ACCEL = (40.0, 60.0)

playwright_or_skip()  # these tests need Playwright and Chromium


def _scenario(tmp: Path) -> Path:
    """manoeuvre-clutter.toml with its manoeuvres at TURN and ACCEL instead of 300 and 400 s."""
    text = (ROOT / "scenarios" / "manoeuvre-clutter.toml").read_text()
    text, n = re.subn(r"(?m)^t_s = 300\.0", f"t_s = {TURN[0]}", text)
    text, m = re.subn(r"(?m)^t_s = 400\.0", f"t_s = {ACCEL[0]}", text)
    assert (n, m) == (1, 1)
    path = tmp / "manoeuvre-clutter-early.toml"
    path.write_text(text.replace('name = "manoeuvre-clutter"', 'name = "manoeuvre-clutter-early"'))
    return path


# What the three panels show now, as a user reads it (texts, visibility, highlighted row).
PANELS_JS = """() => {
  const W = window.muavWeb, vis = (id) => !document.getElementById(id).hidden &&
    document.getElementById(id).getClientRects().length > 0;
  const rows = [...document.querySelectorAll("#man tr")].slice(1).map((tr) => ({
    cls: tr.className, cells: [...tr.cells].map((c) => c.textContent) }));
  const bars = [...document.querySelectorAll("#imm .mbar")].map((b) => ({
    model: b.dataset.model, text: b.querySelector(".val").textContent,
    width: b.querySelector("i").style.width }));
  const scans = [...document.querySelectorAll("#scans tr")].slice(1).map((tr) => ({
    rx: tr.dataset.rx, cells: [...tr.cells].map((c) => c.textContent) }));
  // The tables follow each message (state_k); the canvases the next frame (k).
  const est = W.state && W.state.estimate;
  return { k: W.drawn.k, state_k: est ? est.k : null, t_s: est ? est.t_s : null,
           vis: { man: vis("man-panel"), imm: vis("imm-panel"), scans: vis("scan-panel"),
                  legend: vis("legend-man") },
           rows, bars, scans, scan_sum: document.getElementById("scan-sum").textContent,
           imm: W.state && W.state.imm, drawn: { man: W.drawn.manoeuvres, imm: W.drawn.imm,
                                                 scans: W.drawn.scans } };
}"""

# Pixels: is the map's orange manoeuvre band drawn around a truth point (n, e) of a
# manoeuvre, and the criterion plot's shading inside each band it reports?
PIXELS_JS = """([n, e]) => {
  const W = window.muavWeb, v = W.drawn.view, map = document.getElementById("map");
  // A pixel as seen on the page's white: the canvases may be transparent where nothing is drawn.
  const seen = (d, i) => [0, 1, 2].map((j) => {
    const a = d[i + 3] / 255;
    return d[i + j] * a + 255 * (1 - a);
  });
  const x = Math.round(v.width / 2 + (e - v.e) * v.s);
  const y = Math.round(v.height / 2 - (n - v.n) * v.s);
  const d = map.getContext("2d").getImageData(x - 6, y - 6, 13, 13).data;
  let orange = 0;  // rgba(255,127,14,0.6) on white: (255, 178, 108)
  for (let i = 0; i < d.length; i += 4) {
    const [r, g, b] = seen(d, i);
    if (r > 240 && Math.abs(g - 178) < 20 && Math.abs(b - 108) < 25) orange += 1;
  }
  const c = document.getElementById("crit"), ctx = c.getContext("2d");
  // The most shaded of three columns across each band (the criterion's curve crosses some).
  const bands = W.drawn.manoeuvres.crit_bands;
  const shaded = bands.map((bd) => Math.max(...[0.25, 0.5, 0.75].map((f) => {
    const col = ctx.getImageData(Math.round(bd.x0 + f * (bd.x1 - bd.x0)), 0, 1, c.height).data;
    let n = 0;  // rgba(255,127,14,0.15) on white: (255, 236, 225)
    for (let i = 0; i < col.length; i += 4) {
      const [r, g, b] = seen(col, i);
      if (r > 250 && Math.abs(g - 236) < 6 && Math.abs(b - 225) < 8) n += 1;
    }
    return n / c.height;
  })));
  return { orange, shaded };
}"""


def _in(t: float, win: tuple[float, float]) -> bool:
    return win[0] <= t <= win[1]


@pytest.fixture(scope="module")
def manoeuvre_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("web-imm")
    port = free_tcp_port()
    out = tmp / "demo"
    cmd = [sys.executable, "-m", "muav.cli", "demo", "--scenario", str(_scenario(tmp)),
           "--web", f"127.0.0.1:{port}", "--clock", "realtime", "--speedup", "10",
           "--duration", "70", "--out", str(out), "--no-figures", "--quiet"]  # fmt: skip
    got: dict[str, Any] = {"live": []}
    with served(cmd, port) as (browser, ended):
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_function("window.muavWeb && window.muavWeb.drawn.k >= 0", timeout=20_000)
        deadline = time.monotonic() + 60
        while page.evaluate("window.muavWeb.ended") is None and time.monotonic() < deadline:
            got["live"].append(page.evaluate(PANELS_JS))
            time.sleep(0.1)
        page.wait_for_function("window.muavWeb.ended !== null", timeout=30_000)
        page.wait_for_function("window.muavWeb.drawn.k === window.muavWeb.drawn.steps - 1",
                               timeout=5_000)  # fmt: skip
        page.wait_for_timeout(200)
        got["end"] = page.evaluate(PANELS_JS)
        got["model_p"] = page.evaluate("window.muavWeb.steps.map((s) => s.model_p)")
        rows = read_steps(out / "steps.csv")
        turn = [r for r in rows if _in(r["t_s"], TURN)]
        mid = turn[len(turn) // 2]
        got["pixels"] = page.evaluate(PIXELS_JS, [mid["true_north_m"], mid["true_east_m"]])
        artefacts = ROOT / "out" / "test-artifacts"
        artefacts.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(artefacts / "web-manoeuvre-imm-scans.png"), full_page=True)
    got.update(ended, out=out, rows=rows)
    return got


def test_the_manoeuvre_in_progress_is_highlighted_all_through_the_run(
    manoeuvre_run: dict[str, Any],
) -> None:
    got = manoeuvre_run
    assert got["returncode"] == 0, got["stderr"][-2000:]
    seen = set()
    live = [p for p in got["live"] if p["t_s"] is not None]
    assert len(live) >= 20, len(live)  # about 7 s polled every 0.1 s
    for p in live:
        assert p["vis"] == {"man": True, "imm": True, "scans": True, "legend": True}, p["vis"]
        t = p["t_s"]
        want = 0 if _in(t, TURN) else 1 if _in(t, ACCEL) else None
        classes = [r["cls"] for r in p["rows"]]
        assert len(classes) == 2
        assert [c == "active" for c in classes] == [want == 0, want == 1], (t, classes)
        assert ("in progress" in p["rows"][0]["cells"][-1]) == (want == 0), (t, p["rows"])
        assert p["drawn"]["man"]["active"] == want
        seen.add(want)
    assert seen == {None, 0, 1}  # both manoeuvres were seen in progress, and the time between
    end = got["end"]
    assert [r["cells"][1:4] for r in end["rows"]] == [
        ["20 s", "30 s", "turn 9°/s right (90°)"], ["40 s", "60 s", "accel 0.5 m/s² (+10 m/s)"]]
    assert [r["cells"][-1] for r in end["rows"]] == ["done", "done"]


def test_the_manoeuvres_are_drawn_on_the_map_and_the_time_axes(
    manoeuvre_run: dict[str, Any],
) -> None:
    got = manoeuvre_run
    rows = got["rows"]
    n_man = sum(1 for r in rows if _in(r["t_s"], TURN) or _in(r["t_s"], ACCEL))
    man = got["end"]["drawn"]["man"]
    assert man["trail_points"] == n_man > 0  # the truth's manoeuvring steps, each on the band
    assert [(b["t_s"], b["end_s"]) for b in man["crit_bands"]] == [TURN, ACCEL]
    px = got["pixels"]
    assert px["orange"] >= 30, px  # the band around the truth in mid-turn, in the map's pixels
    assert min(px["shaded"]) > 0.5, px  # most of the plot's height inside each band


def test_the_imm_model_probabilities_are_steps_csv_s(manoeuvre_run: dict[str, Any]) -> None:
    got = manoeuvre_run
    rows = got["rows"]
    end = got["end"]
    assert end["vis"]["imm"]
    # Every step's probabilities, as the page holds them, are the p_model_* columns.
    assert len(got["model_p"]) == len(rows)
    for mp, r in zip(got["model_p"], rows, strict=True):
        assert mp == pytest.approx([r["p_model_cv"], r["p_model_manoeuvre"]], abs=5e-5)
    assert end["drawn"]["imm"]["series"] == len(rows)
    last = rows[-1]
    assert end["imm"]["k"] == end["k"] == len(rows) - 1
    # The bars say the latest step's probabilities: to 0.1 % of the 1e-4 the stream sends.
    assert [b["model"] for b in end["bars"]] == ["cv", "manoeuvre"]
    want = [100 * last["p_model_cv"], 100 * last["p_model_manoeuvre"]]
    assert [float(b["text"].rstrip("%")) for b in end["bars"]] == pytest.approx(want, abs=0.056)
    assert [float(b["width"].rstrip("%")) for b in end["bars"]] == pytest.approx(want, abs=0.056)
    # Live too: each poll's bars are its state's probabilities, of the step it shows.
    for p in got["live"]:
        if p["imm"] and p["imm"]["p"]:
            assert p["imm"]["k"] == p["state_k"]
            shown = [float(b["text"].rstrip("%")) for b in p["bars"]]
            assert shown == pytest.approx([100 * v for v in p["imm"]["p"]], abs=0.051)
    # The manoeuvre model rose in the turn: the panel shows the filter at work.
    turn_p = [r["p_model_manoeuvre"] for r in rows if _in(r["t_s"], TURN)]
    assert max(turn_p) > 0.5


def test_the_scan_counters_are_the_runs(manoeuvre_run: dict[str, Any]) -> None:
    got = manoeuvre_run
    end = got["end"]
    summary = json.loads((got["out"] / "summary.json").read_text())
    scans = summary["scans"]
    table = {r["rx"]: [int(c) if re.fullmatch(r"\d+", c) else c for c in r["cells"]]
             for r in end["scans"]}  # fmt: skip
    assert list(table) == ["1", "2", "all"]
    # rx, scans, empty, detections, per scan, lost, absent
    total = table["all"]
    for col in (1, 2, 3, 5, 6):
        assert total[col] == table["1"][col] + table["2"][col]
    assert (total[2], total[5], total[6]) == (scans["empty_scans"], scans["lost_scan_parts"],
                                              scans["absent_scans"])  # fmt: skip
    assert total[1] >= 2 * summary["steps"]  # a scan a receiver and planned epoch, at least
    assert float(total[4]) == pytest.approx(total[3] / total[1], abs=0.006)
    # p_detect 0.8 and 2 false alarms per receiver and epoch: about 2.8 detections a scan.
    assert 2.0 < float(total[4]) < 3.6
    assert end["scan_sum"].startswith(f"missed detections: {scans['empty_scans']} empty scans; "
                                      f"lost packets: {scans['lost_scan_parts']} parts")


def _panels_at_the_end(cmd: list[str], port: int) -> dict[str, Any]:
    """Serve ``cmd``'s page, wait for the run's end; what the three panels show then."""
    with served(cmd, port) as (browser, ended):
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_function("window.muavWeb && window.muavWeb.ended !== null",
                               timeout=60_000)  # fmt: skip
        page.wait_for_timeout(200)
        got: dict[str, Any] = page.evaluate(PANELS_JS)
    assert ended["returncode"] == 0, ended["stderr"][-2000:]
    return got


def test_a_paper_run_shows_none_of_them(tmp_path: Path) -> None:
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "muav.cli", "demo", "--web", f"127.0.0.1:{port}",
           "--clock", "realtime", "--speedup", "20", "--duration", "20",
           "--out", str(tmp_path / "paper"), "--no-figures", "--quiet"]  # fmt: skip
    got = _panels_at_the_end(cmd, port)
    assert got["k"] > 0
    assert got["vis"] == {"man": False, "imm": False, "scans": False, "legend": False}
    assert got["drawn"] == {"man": None, "imm": None, "scans": None}


def test_without_a_truth_the_manoeuvres_are_not_shown(tmp_path: Path) -> None:
    # --no-truth: the scenario's truth is not the target's (real aircraft), so neither are its
    # manoeuvres; the IMM and the scans still are the station's own.
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "muav.cli", "demo", "--scenario", str(_scenario(tmp_path)),
           "--no-truth", "--web", f"127.0.0.1:{port}", "--clock", "realtime", "--speedup", "10",
           "--duration", "25", "--out", str(tmp_path / "nt"), "--no-figures",
           "--quiet"]  # fmt: skip
    got = _panels_at_the_end(cmd, port)
    assert got["k"] > int(TURN[0])  # the run went through the turn's window
    assert got["vis"] == {"man": False, "imm": True, "scans": True, "legend": False}
    assert got["drawn"]["man"] is None and got["drawn"]["imm"]["series"] == got["k"] + 1
