"""docker/compose.yaml is valid Compose and every service runs a valid muav command line."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from muav_core.cli import build_parser

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker" / "compose.yaml"


def _config(*profiles: str) -> dict:
    exe = shutil.which("docker-compose")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("docker-compose is missing in CI: .ci/run installs it (apt docker-compose)")
        pytest.skip("docker-compose not installed (apt-get install docker-compose)")
    args = [exe, "-f", str(COMPOSE)]
    for p in profiles:
        args += ["--profile", p]
    res = subprocess.run(
        [*args, "config"], capture_output=True, text=True, timeout=60, cwd=REPO
    )
    assert res.returncode == 0, res.stderr
    return dict(yaml.safe_load(res.stdout))


def test_default_services_are_valid_muav_commands():
    cfg = _config()
    services = cfg["services"]
    assert {"gcs", "vehicles"} <= set(services)
    parser = build_parser()
    for name in ("gcs", "vehicles"):
        svc = services[name]
        assert svc["image"] == "muav:latest"
        assert svc["build"]["dockerfile"] == "docker/Dockerfile"
        assert "BASE_IMAGE" in svc["build"]["args"]
        ns = parser.parse_args(svc["command"])
        assert ns.command == name
    gcs = services["gcs"]["command"]
    veh = services["vehicles"]["command"]
    listen = gcs[gcs.index("--listen") + 1]
    target = veh[veh.index("--gcs") + 1]
    # The aircraft send to the ground station's service name on the port it listens on.
    assert target == f"udpout:gcs:{listen.rsplit(':', 1)[1]}"


def test_base_image_is_a_build_argument(monkeypatch):
    monkeypatch.setenv("MUAV_BASE_IMAGE", "localhost/muav-base:bookworm")
    cfg = _config()
    assert cfg["services"]["gcs"]["build"]["args"]["BASE_IMAGE"] == "localhost/muav-base:bookworm"
