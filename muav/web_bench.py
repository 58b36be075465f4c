"""How responsive the live page stays with a large team (printed, not a timed test).

``python -m muav.web_bench --n 64 --duration 60 --speedup 2``
    Runs ``muav demo --web`` with N aircraft on a ring (the paper scenario
    otherwise, :func:`muav.gcs_bench.team_scenario_toml`), opens the page
    in headless Chromium (Debian's ``chromium``, driven by Playwright) for the
    whole run and prints, as JSON: update latency (from the server's send of a
    state message to the end of the page's draw of it, same host clock), the
    page's draw time per frame, the interval between animation frames while
    updates arrive (the browser's frame time: 16.7 ms at 60 Hz when nothing
    blocks), messages and bytes received per second (the page asks for the cost
    curve of the aircraft it shows only, as it does for a user).
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from muav.gcs_bench import team_scenario_toml

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


def _pct(xs: list[float]) -> dict[str, float | None]:
    a = np.asarray(xs, dtype=float)
    if a.size == 0:
        return {"n": 0, "p50": None, "p95": None, "max": None}
    return {"n": int(a.size), "p50": round(float(np.percentile(a, 50)), 2),
            "p95": round(float(np.percentile(a, 95)), 2), "max": round(float(a.max()), 2)}


def run(n: int, duration_s: float, speedup: float, clock: str, chromium: str) -> dict[str, Any]:
    """One measured run; the figures as a dict."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp, socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
        probe.close()
        sc = Path(tmp) / f"ring{n}.toml"
        sc.write_text(team_scenario_toml(n))
        cmd = [sys.executable, "-m", "muav.cli", "demo", "--scenario", str(sc),
               "--web", f"127.0.0.1:{port}", "--clock", clock, "--speedup", str(speedup),
               "--duration", str(duration_s), "--out", str(Path(tmp) / "out"), "--no-figures",
               "--quiet"]  # fmt: skip
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                    text=True)  # fmt: skip
            try:
                deadline = time.monotonic() + 60
                while True:
                    try:
                        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                        break
                    except OSError:
                        if time.monotonic() > deadline or proc.poll() is not None:
                            raise SystemExit("web_bench: the demo did not start") from None
                        time.sleep(0.05)
                page = browser.new_page(viewport={"width": 1400, "height": 860})
                t0 = time.monotonic()
                page.goto(f"http://127.0.0.1:{port}/")
                page.wait_for_function("window.muavWeb && window.muavWeb.ended !== null",
                                       timeout=int((duration_s / speedup + 120) * 1e3))
                wall = time.monotonic() - t0
                stats = page.evaluate("window.muavWeb.stats")
                drawn = page.evaluate("window.muavWeb.drawn")
                messages = page.evaluate("window.muavWeb.messages")
            finally:
                browser.close()
                _, err = proc.communicate(timeout=120)
    return {
        "aircraft": n,
        "clock": clock,
        "speedup": speedup,
        "duration_s": duration_s,
        "page_wall_s": round(wall, 2),
        "demo_exit": proc.returncode,
        "aircraft_drawn": drawn["aircraft"],
        "steps_drawn": drawn["steps"],
        "messages_per_s": round(messages / wall, 2),
        "kbytes_per_s": round(stats["bytes"] / 1e3 / wall, 1),
        "kbytes_per_message": round(stats["bytes"] / 1e3 / max(messages, 1), 1),
        "update_latency_ms": _pct(stats["latency_ms"]),
        "draw_ms": _pct(stats["draw_ms"]),
        "frame_interval_ms": _pct(stats["frame_interval_ms"]),
        "stderr_tail": err.strip().splitlines()[-1:] if proc.returncode else [],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m muav.web_bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=64, help="aircraft (default: %(default)s)")
    p.add_argument("--duration", type=float, default=60.0, help="vehicle s (default: %(default)s)")
    p.add_argument("--speedup", type=float, default=2.0, help="realtime speed-up (default: 2)")
    p.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--chromium", default="/usr/bin/chromium")
    a = p.parse_args(argv)
    print(json.dumps(run(a.n, a.duration, a.speedup, a.clock, a.chromium), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
