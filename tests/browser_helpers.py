"""The live page's browser tests: Debian's Chromium driven by Playwright, and a served run.

Skipped where Playwright or Chromium is missing (``.ci/run`` installs Debian's
``chromium`` and sets ``MUAV_REQUIRE_BROWSER=1``, so that there a missing browser
fails instead; Playwright is a test extra; its own browser download is never used).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = os.environ.get("MUAV_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
"""Without the background-networking flags Chromium keeps dialling out of a closed network."""
ROOT = Path(__file__).resolve().parents[1]


def playwright_or_skip() -> Any:
    """Playwright's sync API; skips (or, in CI, fails) the calling test module without it."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed "
                                   "(pip install -e '.[test]')")  # fmt: skip
    if not (Path(CHROMIUM).exists() or shutil.which("chromium")):
        why = f"no Chromium at {CHROMIUM} (apt-get install chromium)"
        if os.environ.get("MUAV_REQUIRE_BROWSER") == "1":  # .ci/run installs it
            pytest.fail(why, pytrace=False)
        pytest.skip(why, allow_module_level=True)
    return sync_api


def free_tcp_port() -> int:
    """A TCP port nobody holds on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_listening(port: int, proc: subprocess.Popen[str], timeout_s: float, name: str) -> None:
    """Until something listens on 127.0.0.1:``port``; fails if ``proc`` ends first."""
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


@contextlib.contextmanager
def served(cmd: list[str], port: int, name: str = "muav") -> Iterator[tuple[Any, dict[str, Any]]]:
    """Start ``muav ...`` serving the page on ``port`` and a headless Chromium.

    Yields the browser and a dict that, once the block ends (the browser closed, the
    process waited for, killed after 60 s), holds ``returncode``, ``stdout`` and ``stderr``.
    """
    sync_api = playwright_or_skip()
    exe = CHROMIUM if Path(CHROMIUM).exists() else str(shutil.which("chromium"))
    ended: dict[str, Any] = {}
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                cwd=ROOT)  # fmt: skip
        try:
            wait_listening(port, proc, 30.0, name)
            yield browser, ended
        finally:
            browser.close()
            try:
                stdout, stderr = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                stdout, stderr = proc.communicate()
            ended.update(returncode=proc.returncode, stdout=stdout, stderr=stderr)
