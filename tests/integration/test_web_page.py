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

Skipped where Playwright or Chromium is missing (``.ci/run`` installs Debian's
``chromium``; Playwright is a test extra; its own browser download is never used).
Cost: about 15-20 s for both.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from muav_core.report import read_steps

CHROMIUM = os.environ.get("MUAV_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
ROOT = Path(__file__).resolve().parents[2]

sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed "
                               "(pip install -e '.[test]')")  # fmt: skip
if not (Path(CHROMIUM).exists() or shutil.which("chromium")):
    _why = f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    if os.environ.get("MUAV_REQUIRE_BROWSER") == "1":  # .ci/run installs it: missing is a failure
        pytest.fail(_why, pytrace=False)
    pytest.skip(_why, allow_module_level=True)


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_listening(port: int, proc: subprocess.Popen[str], timeout_s: float, name: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"{name} exited early:\n{proc.communicate()[1]}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"nothing listens on {port} after {timeout_s} s")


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
    exe = CHROMIUM if Path(CHROMIUM).exists() else str(shutil.which("chromium"))
    got: dict[str, Any] = {}
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                cwd=ROOT)  # fmt: skip
        try:
            _wait_listening(port, proc, 30.0, name)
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
        finally:
            browser.close()
            try:
                stdout, stderr = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                stdout, stderr = proc.communicate()
    got.update(returncode=proc.returncode, stdout=stdout, stderr=stderr)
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
    port = _free_tcp_port()
    out = tmp / "demo"
    cmd = [sys.executable, "-m", "muav_core.cli", "demo", "--web", f"127.0.0.1:{port}",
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
    port = _free_tcp_port()
    cmd = [sys.executable, "-m", "muav_core.cli", "replay", str(out / "gcs.tlog"),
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
