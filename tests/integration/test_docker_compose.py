"""docker/compose.yaml is valid Compose and every service runs a valid muav command line."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
from pathlib import Path

import pytest
import yaml

from muav.cli import build_parser
from muav.sitl import plan_instances

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker" / "compose.yaml"


def _run_config(
    profiles: tuple[str, ...], files: tuple[str, ...] = ()
) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("docker-compose")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("docker-compose is missing in CI: .ci/run installs it (apt docker-compose)")
        pytest.skip("docker-compose not installed (apt-get install docker-compose)")
    args = [exe, "-f", str(COMPOSE)]
    for f in files:
        args += ["-f", str(COMPOSE.parent / f)]
    for p in profiles:  # compose 1.29: global options such as --profile precede the command
        args += ["--profile", p]
    return subprocess.run([*args, "config"], capture_output=True, text=True, timeout=60, cwd=REPO)


def _config(*profiles: str, files: tuple[str, ...] = ()) -> dict:
    res = _run_config(profiles, files)
    assert res.returncode == 0, res.stderr
    return dict(yaml.safe_load(res.stdout))


def _as_inside_the_network(monkeypatch: pytest.MonkeyPatch, services: dict) -> None:
    """Service names resolve as compose's network resolves them (the CLI checks udpout hosts)."""
    real = socket.getaddrinfo

    def getaddrinfo(host, *args, **kwargs):  # type: ignore[no-untyped-def]
        return real("127.0.0.1" if host in services else host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)


def test_default_services_are_valid_muav_commands(monkeypatch):
    cfg = _config()
    services = cfg["services"]
    _as_inside_the_network(monkeypatch, services)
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


def _arg(cmd: list[str], flag: str) -> list[str]:
    return [cmd[i + 1] for i, a in enumerate(cmd) if a == flag]


def test_sitl_profile_is_consistent(monkeypatch):
    from muav_core.config import paper_scenario

    services = _config("sitl")["services"]
    _as_inside_the_network(monkeypatch, services)
    assert {"gcs", "vehicles", "sitl1", "sitl2", "radar", "gcs-sitl"} <= set(services)
    # Only `--profile sitl` starts them (docker-compose 1.29's `config` lists every service).
    for name in ("sitl1", "sitl2", "radar", "gcs-sitl"):
        assert services[name]["profiles"] == ["sitl"]
    assert "profiles" not in services["gcs"] and "profiles" not in services["vehicles"]
    parser = build_parser()
    for name in ("radar", "gcs-sitl"):  # every muav service parses with muav's own parser
        ns = parser.parse_args(services[name]["command"])
        assert ns.command == name.split("-")[0]
    homes = plan_instances(paper_scenario(), Path("/unused"))
    serial: dict[int, list[int]] = {}
    for i, name in enumerate(("sitl1", "sitl2")):
        svc = services[name]
        assert svc["build"]["dockerfile"] == "Dockerfile.sitl" and svc["profiles"] == ["sitl"]
        assert (REPO / "docker" / svc["build"]["dockerfile"]).exists()
        cmd = svc["command"]
        inst = int(next(a for a in cmd if a.startswith("-I"))[2:])
        assert inst == i
        assert _arg(cmd, "--sysid") == [str(i + 1)]
        # Each instance takes off from its aircraft's own position, as `muav sitl` starts it.
        assert _arg(cmd, "--home") == [homes[i].home_arg]
        serial[i + 1] = [5760 + 10 * inst, 5762 + 10 * inst]  # SERIAL0, SERIAL1
    gcs = services["gcs-sitl"]["command"]
    radar = services["radar"]["command"]
    # The ground station takes each instance's SERIAL0, the payload its SERIAL1.
    assert _arg(gcs, "--vehicle")[:2] == [f"tcp:sitl{s}:{serial[s][0]}" for s in (1, 2)]
    assert _arg(radar, "--vehicle") == [f"tcp:sitl{s}:{serial[s][1]}" for s in (1, 2)]
    # The payload sends into the ground station's own listening link.
    inlet = _arg(gcs, "--vehicle")[2]
    assert inlet.startswith("udpin:")
    assert _arg(radar, "--out-link") == [f"udpout:gcs-sitl:{inlet.rsplit(':', 1)[1]}"]
    assert _arg(gcs, "--scenario") == _arg(radar, "--scenario")


def test_fleet_outlives_the_station_and_nothing_is_published():
    services = _config("sitl")["services"]
    gcs = services["gcs"]["command"]
    veh = services["vehicles"]["command"]
    # `up --exit-code-from gcs` stops everything when the first container ends: that must be
    # the ground station (its steps all planned), not the fleet.
    assert float(_arg(veh, "--duration")[0]) > float(_arg(gcs, "--duration")[0])
    for name, svc in services.items():
        assert "ports" not in svc, name  # SITL's ports bind all interfaces: none on the host
        assert list(svc["networks"]) == ["muav"], name
    cfg = _config("sitl")
    assert cfg["networks"]["muav"].get("internal") is True


def test_local_sitl_override_mounts_a_binary_at_the_image_entry_point(monkeypatch, tmp_path):
    monkeypatch.setenv("MUAV_SITL_DIR", str(tmp_path))
    services = _config("sitl", files=("compose.sitl-local.yaml",))["services"]
    dockerfile = (REPO / "docker" / "Dockerfile.sitl").read_text()
    stages = [ln.split() for ln in dockerfile.splitlines() if ln.startswith("FROM ")]
    # `local` is the first stage, so building that target builds nothing from source.
    assert stages[0][-2:] == ["AS", "local"]
    local = dockerfile.split("FROM ", 2)[1]
    assert 'ENTRYPOINT ["/opt/ardupilot/arduplane"]' in local
    for name in ("sitl1", "sitl2"):
        svc = services[name]
        assert svc["build"]["target"] == "local"
        assert svc["volumes"] == [f"{tmp_path}:/opt/ardupilot:ro"]
        assert _arg(svc["command"], "--defaults") == ["/opt/ardupilot/plane.parm"]
        assert svc.get("init") is True  # SITL as PID 1 ignores SIGTERM


def test_local_sitl_override_needs_its_directory(monkeypatch):
    monkeypatch.delenv("MUAV_SITL_DIR", raising=False)
    res = _run_config(("sitl",), ("compose.sitl-local.yaml",))
    assert res.returncode != 0 and "MUAV_SITL_DIR" in res.stderr


def test_ca_override_passes_the_secret_the_dockerfile_reads():
    # docker-compose 1.29 rejects build secrets, so this file is read, not `config`-ed.
    ca = yaml.safe_load((REPO / "docker" / "compose.ca.yaml").read_text())
    base = _config("sitl")["services"]
    dockerfile = (REPO / "docker" / "Dockerfile").read_text()
    ids = set(ca["secrets"])
    assert ids == {"cacert"} and "--mount=type=secret,id=cacert" in dockerfile
    assert "${MUAV_CA_FILE" in ca["secrets"]["cacert"]["file"]
    muav = {n for n, s in base.items() if s["build"].get("dockerfile") == "docker/Dockerfile"}
    assert set(ca["services"]) == muav  # every service that builds the muav image
    for svc in ca["services"].values():
        assert svc["build"]["dockerfile"] == "docker/Dockerfile"
        assert svc["build"]["secrets"] == ["cacert"]
