"""``muav demo --web`` and ``muav replay --web``: the live page in a real (headless) Chromium.

A realtime demo of 120 vehicle seconds at x20 (about 6 s of wall time) serves the
page; Chromium, driven by Playwright, opens it while the run goes, waits for
live updates and for the run's end, then compares what the page says it drew
(``window.muavWeb.drawn``) with the run's own ``summary.json`` and ``steps.csv``:
the number of aircraft, the last 95% ellipse (on the map at true scale, and in
the close-up at a scale where it fills a good part of the panel, probed in the
canvas's pixels) and the whole criterion series. The same demo's tlog is then
replayed with ``--web --speed 40`` (about 3 s): its page updates live and ends
with the demo's criterion series. The screenshot of the demo's page is kept in
``out/test-artifacts/web.png`` (``docs/web.png`` is that file).

A three-aircraft demo (``scenarios/example.toml``) is watched at 1280 x 800 and
1920 x 1080 at once: all through the run and at its end, no aircraft, estimate,
truth or base of the fitted map may lie under the legend, a panel or anything
the map draws over itself (checked where the browser says the topmost element
is, against the overlays the page reports, and in the canvas's pixels), at
those sizes and at others the window is then resized to; every label of the
latest step names one step; headings read on the cost plot's 0-360 axis; the
link shows the port it listens on; the team table fits its panel.

Skipped where Playwright or Chromium is missing (``.ci/run`` installs Debian's
``chromium``; Playwright is a test extra; its own browser download is never used).
Cost: about 15-20 s for the first two, about 10 s for the three-aircraft run.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from muav_core.report import read_steps
from tests.browser_helpers import free_tcp_port, playwright_or_skip, served

ROOT = Path(__file__).resolve().parents[2]

playwright_or_skip()  # these tests need Playwright and Chromium


def _ellipse95(P: np.ndarray) -> tuple[float, float, float]:
    w, V = np.linalg.eigh(P[:2, :2])
    return (math.sqrt(5.991 * w[1]), math.sqrt(5.991 * w[0]),
            math.atan2(V[1, 1], V[0, 1]) % math.pi)  # fmt: skip


def _run_with_page(cmd: list[str], port: int, name: str,
                   shot: Path | None = None) -> dict[str, Any]:
    """Run ``muav ...`` serving the page on ``port``; watch it live in Chromium until the end.

    Returns what the page drew (``drawn``), its ``stats``, message count, the
    drawn steps seen before the end (``k_live``), the map's aircraft-count
    attribute, pixels probed in the close-up (``probe``) and the process's
    exit status and output.
    """
    got: dict[str, Any] = {}
    with served(cmd, port, name) as (browser, ended):
        page = browser.new_page(viewport={"width": 1400, "height": 860})
        page.goto(f"http://127.0.0.1:{port}/")
        # Live: state messages arrive and the drawn step advances while the run goes.
        page.wait_for_function("window.muavWeb && window.muavWeb.drawn.k >= 0", timeout=20_000)
        k0 = page.evaluate("window.muavWeb.drawn.k")
        page.wait_for_function(f"window.muavWeb.drawn.k > {k0}", timeout=20_000)
        got["k_live"] = [k0, page.evaluate("window.muavWeb.drawn.k")]
        got["ended_live"] = page.evaluate("window.muavWeb.ended")
        page.wait_for_function("window.muavWeb.ended !== null", timeout=60_000)
        page.wait_for_function("window.muavWeb.drawn.k === window.muavWeb.drawn.steps - 1",
                               timeout=5_000)  # fmt: skip
        page.wait_for_timeout(200)  # the end message redraws once more
        got["drawn"] = page.evaluate("window.muavWeb.drawn")
        got["stats"] = page.evaluate("window.muavWeb.stats")
        got["messages"] = page.evaluate("window.muavWeb.messages")
        got["count_attr"] = page.get_attribute("#map", "data-aircraft-count")
        got["probe"] = page.evaluate(PROBE_JS)
        if shot is not None:
            page.screenshot(path=str(shot))
    got.update(ended)
    return got


# Is the close-up's ellipse stroke (#d32f2f) drawn at the ends of its axes, and not well
# beyond them? Reads the map canvas's pixels around each point.
PROBE_JS = """() => {
  const c = document.getElementById("map"), ins = window.muavWeb.drawn.inset;
  if (!ins || ins.semi_major_px === null) return null;
  const ctx = c.getContext("2d"), [cx, cy] = ins.centre_px, r = ins.rot;
  const red = ([x, y]) => {
    const d = ctx.getImageData(Math.round(x) - 2, Math.round(y) - 2, 5, 5).data;
    for (let i = 0; i < d.length; i += 4) {
      if (d[i] > 180 && d[i + 1] < 90 && d[i + 2] < 90) return true;
    }
    return false;
  };
  const c_ = Math.cos(r), s_ = Math.sin(r);
  const at = (u, v) => [cx + u * c_ - v * s_, cy + u * s_ + v * c_];
  const a = ins.semi_major_px, b = ins.semi_minor_px;
  return { major: [red(at(a, 0)), red(at(-a, 0))], minor: [red(at(0, b)), red(at(0, -b))],
           mid: red(at(0.5 * a, 0)) && red(at(-0.5 * a, 0)) };
}"""


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A realtime demo at x20 watched live in Chromium (its output folder in ``out``)."""
    tmp = tmp_path_factory.mktemp("web")
    port = free_tcp_port()
    out = tmp / "demo"
    cmd = [sys.executable, "-m", "muav.cli", "demo", "--web", f"127.0.0.1:{port}",
           "--clock", "realtime", "--speedup", "20", "--duration", "120", "--out", str(out),
           "--no-figures", "--quiet"]  # fmt: skip
    got = _run_with_page(cmd, port, "muav demo", shot=tmp / "web.png")
    got.update(out=out, port=port, shot=tmp / "web.png")
    return got


def test_demo_page_draws_the_run_live(demo_run: dict[str, Any]) -> None:
    got, out, port = demo_run, demo_run["out"], demo_run["port"]
    drawn, stats = got["drawn"], got["stats"]
    assert got["returncode"] == 0, got["stderr"]
    assert f"live page at http://127.0.0.1:{port}/" in got["stderr"]
    summary = json.loads((out / "summary.json").read_text())
    rows = read_steps(out / "steps.csv")
    assert got["messages"] >= 3  # hello and at least two state updates
    assert got["ended_live"] is None  # the step advanced before the run ended
    assert drawn["aircraft"] == summary["n_vehicles"] == int(got["count_attr"])
    assert drawn["steps"] == summary["steps"] == len(rows)
    assert drawn["k"] == len(rows) - 1
    # The criterion series is the steps.csv cost column, step by step.
    np.testing.assert_allclose(drawn["criterion"], [r["cost"] for r in rows], rtol=1e-12)
    last = rows[-1]
    P = np.array([[last[f"P{r}{c}"] for c in range(4)] for r in range(4)])
    a, b, ang = _ellipse95(P)
    el = drawn["ellipse"]
    assert el["k"] == len(rows) - 1
    assert el["semi_major_m"] == pytest.approx(a, rel=1e-4)
    assert el["semi_minor_m"] == pytest.approx(b, rel=1e-4)
    assert el["orientation_rad"] == pytest.approx(ang, abs=1e-4)
    assert el["north_m"] == pytest.approx(last["est_north_m"], abs=0.006)
    assert el["east_m"] == pytest.approx(last["est_east_m"], abs=0.006)
    # The map draws it at its own scale (metres on a kilometre field: about a pixel) ...
    assert el["semi_major_px"] < 5
    # ... and the close-up at a scale where it fills a good part of the panel.
    ins = drawn["inset"]
    half = ins["size_px"] / 2
    assert ins["k"] == len(rows) - 1 and ins["size_px"] >= 120
    assert 0.3 * half <= ins["semi_major_px"] <= 0.9 * half
    assert ins["semi_major_px"] == pytest.approx(a * ins["scale_px_per_m"], rel=1e-3)
    assert ins["semi_minor_px"] == pytest.approx(b * ins["scale_px_per_m"], rel=1e-3)
    assert ins["semi_minor_px"] >= 3  # a shape, not a line
    err = math.hypot(last["est_north_m"] - last["true_north_m"],
                     last["est_east_m"] - last["true_east_m"])  # fmt: skip
    assert ins["error_m"] == pytest.approx(err, abs=0.02)
    assert ins["truth_px"] is not None
    # Its stroke is in the canvas at the ends of both axes, and not across the inside.
    probe = got["probe"]
    assert probe["major"] == [True, True] and probe["minor"] == [True, True], probe
    assert not probe["mid"], probe
    assert 0 < ins["bar_m"] * ins["scale_px_per_m"] <= 0.5 * ins["size_px"]
    assert drawn["cost_sysid"] == 1
    assert stats["latency_ms"] and stats["draw_ms"]
    artefacts = ROOT / "out" / "test-artifacts"
    artefacts.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(got["shot"], artefacts / "web.png")


def test_replay_page_shows_the_tlog_run_live(demo_run: dict[str, Any]) -> None:
    out = demo_run["out"]
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "muav.cli", "replay", str(out / "gcs.tlog"),
           "--web", f"127.0.0.1:{port}", "--speed", "40"]  # fmt: skip
    got = _run_with_page(cmd, port, "muav replay")
    assert got["returncode"] == 0, got["stderr"]
    assert got["stdout"].startswith("replay ok:")
    assert got["ended_live"] is None  # the page advanced while the replay ran
    rows = read_steps(out / "steps.csv")
    drawn = got["drawn"]
    assert drawn["steps"] == len(rows) and drawn["k"] == len(rows) - 1
    np.testing.assert_allclose(drawn["criterion"], [r["cost"] for r in rows], rtol=1e-12)
    assert drawn["aircraft"] == 2 and drawn["inset"]["semi_major_px"] is not None


# Where each thing the map shows lies, and what covers it. Run in an animation frame after the
# page's own, so that the canvas holds the state it reports. Positions from the page's view
# (centre, scale) and the latest state; the topmost element there from the browser; the
# overlays the map draws over itself as the page reports them; the pixel under each aircraft.
COVER_JS = """() => new Promise((done) => requestAnimationFrame(() => {
  const W = window.muavWeb, v = W.drawn.view, st = W.state;
  if (!v || !st || !st.estimate) { done(null); return; }
  const c = document.getElementById("map"), box = c.getBoundingClientRect();
  const ctx = c.getContext("2d");
  const marks = [{ what: "base", n: 0, e: 0 }];
  for (const a of st.aircraft) {
    if (a.north_m === null) continue;
    marks.push({ what: `aircraft ${a.sysid}`, n: a.north_m, e: a.east_m, plane: true });
  }
  const est = st.estimate;
  marks.push({ what: "estimate", n: est.north_m, e: est.east_m });
  if (est.truth) marks.push({ what: "truth", n: est.truth.north_m, e: est.truth.east_m });
  const bad = [];
  for (const m of marks) {
    const x = v.width / 2 + (m.e - v.e) * v.s, y = v.height / 2 - (m.n - v.n) * v.s;
    if (!(x >= 0 && x < c.width && y >= 0 && y < c.height)) {
      bad.push(`${m.what} off the map`);
      continue;
    }
    const top = document.elementFromPoint(box.left + x * box.width / c.width,
                                          box.top + y * box.height / c.height);
    if (top !== c) bad.push(`${m.what} under #${top ? top.id || top.tagName : "nothing"}`);
    for (const o of W.drawn.overlays) {
      const inside = x >= o.x0 && x <= o.x1 && y >= o.y0 && y <= o.y1;
      if (inside) bad.push(`${m.what} under the ${o.name}`);
    }
    if (m.plane) {  // its body is coloured: not the white and grey of a panel drawn over it
      const d = ctx.getImageData(Math.round(x), Math.round(y), 1, 1).data;
      const chroma = Math.max(d[0], d[1], d[2]) - Math.min(d[0], d[1], d[2]);
      if (chroma < 60) bad.push(`${m.what} not drawn on top (${d})`);
    }
  }
  done({ k: W.drawn.k, marks: marks.length, bad, size: [innerWidth, innerHeight], view: v });
}))"""

# The texts that name the latest step, the cost plot's chosen heading, the link and the
# planner time; the team table's widest layout against its box.
TEXTS_JS = """() => {
  const t = document.getElementById("team"), box = t.parentElement;
  t.style.width = "auto";  // as wide as its columns need, up to the box (wider: cut)
  const need = t.getBoundingClientRect().width;
  t.style.width = "min-content";
  const least = t.getBoundingClientRect().width;
  t.style.width = "";
  const th = t.querySelectorAll("th");
  const status = document.getElementById("mapstatus");  // the map's own line of text
  return { map: status ? status.textContent : "",
           est: document.getElementById("est").textContent,
           cost: document.getElementById("cost-note").textContent,
           links: document.getElementById("links").textContent,
           k: window.muavWeb.drawn.k, cost_drawn: window.muavWeb.drawn.cost,
           curves: window.muavWeb.state.cost_curves,
           planner_ms: window.muavWeb.state.planner_ms,
           table_need_px: need, table_least_px: least, table_box_px: box.clientWidth,
           last_th: th.length ? th[th.length - 1].textContent : null,
           last_th_right: th.length ? th[th.length - 1].getBoundingClientRect().right : null,
           box_right: box.getBoundingClientRect().right };
}"""

# Is the cost plot's red commanded-heading line drawn at x (canvas px)?
RED_LINE_JS = """(x) => {
  const c = document.getElementById("cost"), d = c.getContext("2d")
    .getImageData(Math.round(x) - 2, 10, 5, c.height - 30).data;
  let red = 0;
  for (let i = 0; i < d.length; i += 4) if (d[i] > 150 && d[i + 1] < 80 && d[i + 2] < 80) red += 1;
  return red;
}"""

SIZES = [(1280, 800), (1920, 1080)]
RESIZED = [(1400, 860), (1024, 700), (800, 600), (2560, 1440), (1280, 800)]


def _cover(page: Any, where: str, bad: list[str]) -> dict[str, Any] | None:
    got: dict[str, Any] | None = page.evaluate(COVER_JS)
    if got is not None:
        bad += [f"{where}, step {got['k']}: {b}" for b in got["bad"]]
    return got


@pytest.fixture(scope="module")
def team_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 3-aircraft realtime demo at x20, watched at 1280 x 800 and 1920 x 1080 all through."""
    tmp = tmp_path_factory.mktemp("web3")
    port = free_tcp_port()
    out = tmp / "demo"
    cmd = [sys.executable, "-m", "muav.cli", "demo", "--scenario", "scenarios/example.toml",
           "--web", f"127.0.0.1:{port}", "--clock", "realtime", "--speedup", "20",
           "--duration", "120", "--out", str(out), "--no-figures", "--quiet"]  # fmt: skip
    got: dict[str, Any] = {"bad": [], "checks": {}, "texts": {}, "resized": [], "shots": []}
    artefacts = ROOT / "out" / "test-artifacts"
    artefacts.mkdir(parents=True, exist_ok=True)
    with served(cmd, port, "muav demo") as (browser, ended):
        pages = {}
        for w, h in SIZES:
            pages[(w, h)] = browser.new_page(viewport={"width": w, "height": h})
            pages[(w, h)].goto(f"http://127.0.0.1:{port}/")
            got["checks"][w] = []
        first = pages[SIZES[0]]
        first.wait_for_function("window.muavWeb && window.muavWeb.drawn.k >= 0",
                                timeout=20_000)  # fmt: skip
        shot_k = 30
        deadline = time.monotonic() + 60
        while first.evaluate("window.muavWeb.ended") is None and time.monotonic() < deadline:
            for (w, h), page in pages.items():
                c = _cover(page, f"{w}x{h} live", got["bad"])
                if c is not None and page.evaluate("window.muavWeb.ended") is None:
                    got["checks"][w].append(c["k"])
                shot = artefacts / f"web-3-live-{w}.png"
                if c is not None and c["k"] >= shot_k and shot not in got["shots"]:
                    page.screenshot(path=str(shot))
                    got["shots"].append(shot)
            time.sleep(0.25)
        for (w, h), page in pages.items():
            page.wait_for_function("window.muavWeb.ended !== null", timeout=30_000)
            page.wait_for_function("window.muavWeb.drawn.k === window.muavWeb.drawn.steps - 1",
                                   timeout=5_000)  # fmt: skip
            page.wait_for_timeout(200)
            got["end"] = _cover(page, f"{w}x{h} at the end", got["bad"])
            got["texts"][w] = page.evaluate(TEXTS_JS)
            shot = artefacts / f"web-3-end-{w}.png"
            page.screenshot(path=str(shot))
            got["shots"].append(shot)
        # Every aircraft's cost curve (the last snapshot carries them all) on the 0-360 axis.
        page = pages[SIZES[0]]
        got["cost_notes"] = []
        for sysid in page.evaluate("window.muavWeb.state.cost_curves.sysids"):
            page.select_option("#uav", str(sysid))
            page.wait_for_function(f"window.muavWeb.drawn.cost_sysid === {sysid}",
                                   timeout=5_000)  # fmt: skip
            texts = page.evaluate(TEXTS_JS)
            drawn = texts["cost_drawn"]
            red = None
            m = re.search(r"commanded (-?\d+)°", texts["cost"])
            if m and drawn:
                x0, x1 = drawn["plot_px"]
                red = page.evaluate(RED_LINE_JS, x0 + int(m.group(1)) / 360 * (x1 - x0))
            got["cost_notes"].append((sysid, texts, red))
        # Other window sizes: the fitted view follows the window.
        for w, h in RESIZED:
            page.set_viewport_size({"width": w, "height": h})
            page.wait_for_timeout(300)
            c = _cover(page, f"resized to {w}x{h}", got["bad"])
            got["resized"].append((w, h, c, page.evaluate(TEXTS_JS)))
            shot = artefacts / f"web-3-resized-{w}.png"
            page.screenshot(path=str(shot))
            got["shots"].append(shot)
    got.update(ended, out=out)
    return got


def test_nothing_the_map_shows_lies_under_an_overlay(team_run: dict[str, Any]) -> None:
    got = team_run
    assert got["returncode"] == 0, got["stderr"]
    summary = json.loads((got["out"] / "summary.json").read_text())
    assert summary["n_vehicles"] == 3
    for w, ks in got["checks"].items():
        # Checked all through the run, not only at its end (about 6 s at 4 updates a second).
        assert len(ks) >= 8 and ks[0] < summary["steps"] / 2 and ks[-1] > ks[0], (w, ks)
    assert got["end"] is not None and got["end"]["marks"] == 3 + 3  # base, 3 aircraft, est, truth
    assert [r[2] is not None for r in got["resized"]] == [True] * len(RESIZED)
    assert got["bad"] == []


def _step_numbers(text: str) -> list[int]:
    return [int(n) for n in re.findall(r"\bstep (\d+)", text)]


def test_page_texts_agree_and_fit(team_run: dict[str, Any]) -> None:
    got = team_run
    for w, t in got["texts"].items():
        # One step everywhere: the map's status, the estimate panel, the cost note.
        k = t["k"]
        assert (_step_numbers(t["map"]), _step_numbers(t["est"]), _step_numbers(t["cost"])) == (
            [k], [k], [k]), (w, t["map"], t["est"], t["cost"])  # fmt: skip
        # The link as it listens: the port the fleet sends to, not the 0 it was opened with.
        m = re.search(r"udpin:127\.0\.0\.1:(\d+)", t["links"])
        assert m and int(m.group(1)) != 0, t["links"]
        fleet = re.search(r"-> udpout:127\.0\.0\.1:(\d+)", got["stderr"])
        if fleet:
            assert m.group(1) == fleet.group(1)
        # The planner's time to two significant digits (three from 100 ms).
        p = re.search(r"plan (\S+) ms", t["links"])
        assert p, t["links"]
        digits = p.group(1).replace(".", "").lstrip("0")
        assert len(digits) <= max(2, len(str(int(float(p.group(1)))))), p.group(1)
        assert float(p.group(1)) == pytest.approx(t["planner_ms"], rel=0.05, abs=0.005)
    # The team table's every column fits its panel at 1280, 1400 and 1920 px.
    texts = dict(got["texts"])
    texts.update({w: t for w, _, _, t in got["resized"]})
    for w in (1280, 1400, 1920):
        t = texts[w]
        assert t["last_th"] == "retries" and t["table_need_px"] <= t["table_box_px"], (w, t)
        assert t["last_th_right"] <= t["box_right"] + 0.5, (w, t)


def test_cost_plot_names_headings_on_its_own_axis(team_run: dict[str, Any]) -> None:
    notes = team_run["cost_notes"]
    assert [s for s, _, _ in notes] == [1, 2, 3]
    for sysid, t, _ in notes:
        a = next(x for x in t["curves"]["aircraft"] if x["sysid"] == sysid)
        m = re.search(r"commanded (-?\d+)°", t["cost"])
        assert m, t["cost"]
        shown = int(m.group(1))
        assert 0 <= shown < 360, t["cost"]  # the plot's axis runs 0-360 degrees
        assert shown == round(math.degrees(a["chosen_rad"]) % 360) % 360, t["cost"]
    for sysid, _, red in notes:
        assert red and red > 10, (sysid, red)  # the red line is where the note says


def test_an_ambiguous_track_shows_every_hypothesis_with_its_probability(tmp_path: Path) -> None:
    """No prior, two receivers, in real time at x1: while the target and its mirror are both
    alive the page draws each hypothesis with its probability (in the map's free area, not
    under an overlay) and says the track is ambiguous; at the end it says confirmed."""
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "muav.cli", "demo", "--web", f"127.0.0.1:{port}",
           "--scenario", "scenarios/no-prior.toml", "--clock", "realtime", "--speedup", "1",
           "--duration", "12", "--out", str(tmp_path / "np"), "--no-figures", "--quiet"]
    with served(cmd, port, "muav demo") as (browser, ended):
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_function("window.muavWeb && (window.muavWeb.drawn.hypotheses || [])"
                               ".length >= 2", timeout=20_000)  # fmt: skip
        hyps = page.evaluate("window.muavWeb.drawn.hypotheses")
        overlays = page.evaluate("window.muavWeb.drawn.overlays")
        view = page.evaluate("window.muavWeb.drawn.view")
        ambiguous_text = page.text_content("#est")
        page.wait_for_function("window.muavWeb.ended !== null", timeout=60_000)
        page.wait_for_timeout(300)
        end_text = page.text_content("#est")
        end_hyps = page.evaluate("window.muavWeb.drawn.hypotheses")
    assert ended["returncode"] == 0, ended["stderr"][-1500:]
    assert "track ambiguous" in (ambiguous_text or "")
    assert math.isclose(sum(h["probability"] for h in hyps), 1.0, rel_tol=1e-6)
    for h in hyps:
        assert re.fullmatch(r"H\d+ \d+(\.\d)?%", h["label"])
        assert f"H{h['id']} " in (ambiguous_text or "")
        assert 0 <= h["x"] <= view["width"] and 0 <= h["y"] <= view["height"], h
        for o in overlays:
            assert not (o["x0"] <= h["x"] <= o["x1"] and o["y0"] <= h["y"] <= o["y1"]), (h, o)
    assert "track confirmed" in (end_text or "")
    # A mirror born by the two-receiver watch may live on, drawn, far below the leader.
    assert all(h["probability"] < 0.01 for h in end_hyps[1:])
    track = json.loads((tmp_path / "np" / "summary.json").read_text())["track"]
    assert track["status"] == "confirmed"
