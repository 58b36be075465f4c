"""``muav demo --web``: the live page in a real (headless) Chromium, checked against the run.

A realtime demo of 120 vehicle seconds at x20 (about 6 s of wall time) serves the
page; Chromium, driven by Playwright, opens it while the run goes, waits for
live updates and for the run's end, then compares what the page says it drew
(``window.muavWeb.drawn``) with the run's own ``summary.json`` and ``steps.csv``:
the number of aircraft, the last 95% ellipse and the whole criterion series. The
screenshot is kept in ``out/test-artifacts/web.png``.

Skipped where Playwright or Chromium is missing (``.ci/run`` installs Debian's
``chromium``; Playwright is a test extra; its own browser download is never used).
Cost: about 10-15 s.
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
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)", allow_module_level=True)


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_listening(port: int, proc: subprocess.Popen[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"muav demo exited early:\n{proc.communicate()[1]}")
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


def test_demo_page_draws_the_run_live(tmp_path: Path) -> None:
    port = _free_tcp_port()
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "muav_core.cli", "demo", "--web", f"127.0.0.1:{port}",
           "--clock", "realtime", "--speedup", "20", "--duration", "120", "--out", str(out),
           "--no-figures", "--quiet"]  # fmt: skip
    exe = CHROMIUM if Path(CHROMIUM).exists() else str(shutil.which("chromium"))
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                cwd=ROOT)  # fmt: skip
        try:
            _wait_listening(port, proc, 30.0)
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            page.goto(f"http://127.0.0.1:{port}/")
            # Live: state messages arrive and the drawn step advances while the run goes.
            page.wait_for_function("window.muavWeb && window.muavWeb.drawn.k >= 0", timeout=20_000)
            k0 = page.evaluate("window.muavWeb.drawn.k")
            page.wait_for_function(f"window.muavWeb.drawn.k > {k0}", timeout=20_000)
            page.wait_for_function("window.muavWeb.ended !== null", timeout=60_000)
            page.wait_for_function("window.muavWeb.drawn.k === window.muavWeb.drawn.steps - 1",
                                   timeout=5_000)  # fmt: skip
            page.wait_for_timeout(200)  # the end message redraws once more
            drawn = page.evaluate("window.muavWeb.drawn")
            stats = page.evaluate("window.muavWeb.stats")
            messages = page.evaluate("window.muavWeb.messages")
            count_attr = page.get_attribute("#map", "data-aircraft-count")
            shot = tmp_path / "web.png"
            page.screenshot(path=str(shot))
        finally:
            browser.close()
            try:
                stdout, stderr = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                stdout, stderr = proc.communicate()
    assert proc.returncode == 0, stderr
    assert f"live page at http://127.0.0.1:{port}/" in stderr
    summary = json.loads((out / "summary.json").read_text())
    rows = read_steps(out / "steps.csv")
    assert messages >= 3  # hello and at least two state updates
    assert drawn["aircraft"] == summary["n_vehicles"] == int(count_attr)
    assert drawn["steps"] == summary["steps"] == len(rows)
    assert drawn["k"] == len(rows) - 1
    # The criterion series is the steps.csv cost column, step by step.
    np.testing.assert_allclose(drawn["criterion"], [r["cost"] for r in rows], rtol=1e-12)
    last = rows[-1]
    P = np.array([[last[f"P{r}{c}"] for c in range(4)] for r in range(4)])
    a, b, ang = _ellipse95(P)
    el = drawn["ellipse"]
    assert el["k"] == len(rows) - 1
    assert el["semi_major_m"] == pytest.approx(a, abs=2e-3)
    assert el["semi_minor_m"] == pytest.approx(b, abs=2e-3)
    assert el["orientation_rad"] == pytest.approx(ang, abs=1e-5)
    assert el["north_m"] == pytest.approx(last["est_north_m"], abs=2e-3)
    assert el["east_m"] == pytest.approx(last["est_east_m"], abs=2e-3)
    assert drawn["cost_sysid"] == 1
    assert stats["latency_ms"] and stats["draw_ms"]
    artefacts = ROOT / "out" / "test-artifacts"
    artefacts.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(shot, artefacts / "web.png")
