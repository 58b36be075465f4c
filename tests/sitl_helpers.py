"""Finding ArduPlane SITL for the tests, and running commands beside it.

The binary is ``$MUAV_SITL_BINARY``, else ``../shared/sitl/arduplane`` beside the
repository (where this project's CI machines keep it). Where it is absent, as on
a user's fresh clone, the SITL tests skip and say why; ``.ci/run`` sets
``MUAV_REQUIRE_SITL=1`` so that in CI a missing binary fails instead.

SITL listens on every interface, so each test runs it, and everything that talks
to it, in its own loopback-only network namespace (``unshare -rn``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DEFAULT_BINARY = REPO.parent / "shared" / "sitl" / "arduplane"


def sitl_binary() -> Path | None:
    """The SITL binary, or None where there is none."""
    cand = os.environ.get("MUAV_SITL_BINARY")
    path = Path(cand) if cand else DEFAULT_BINARY
    return path if path.is_file() and os.access(path, os.X_OK) else None


def unshare_works() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    r = subprocess.run(["unshare", "-rn", "true"], capture_output=True, timeout=10)
    return r.returncode == 0


def require_sitl() -> Path:
    """The binary; skips (fails under ``MUAV_REQUIRE_SITL=1``) with the reason where not."""
    path = sitl_binary()
    reason = None
    if path is None:
        where = os.environ.get("MUAV_SITL_BINARY") or str(DEFAULT_BINARY)
        reason = (f"no ArduPlane SITL binary at {where} (set MUAV_SITL_BINARY to an "
                  "arduplane built with ./waf configure --board sitl && ./waf plane)")  # fmt: skip
    elif not unshare_works():
        reason = "unshare -rn is not permitted here (SITL must run in its own network namespace)"
    if reason is not None:
        if os.environ.get("MUAV_REQUIRE_SITL") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    assert path is not None
    return path


def sitl_env(binary: Path) -> dict[str, str]:
    """The environment for muav commands that start SITL: the binary, ``muav`` on PATH."""
    bindir = str(Path(sys.executable).parent)
    return {
        **os.environ,
        "MUAV_SITL_BINARY": str(binary),
        "PATH": bindir + os.pathsep + os.environ.get("PATH", ""),
    }


def run_in_netns(script: str, cwd: Path, env: dict[str, str], timeout_s: float) -> (
    subprocess.CompletedProcess[str]
):
    """``bash -c SCRIPT`` in a new loopback-only network namespace (killed on timeout)."""
    return subprocess.run(
        ["unshare", "-rn", "bash", "-c", "ip link set lo up\n" + script],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s,
    )  # fmt: skip
