"""The container demos under podman: docker/run-demo.sh, compose, compose's ``sitl`` profile.

Each test builds (or reuses from the build cache) the muav image on the local Debian base image
that docker/make-base-image.sh makes, runs the closed loop in containers on their own internal
network and reads the ground station's summary.json. Run with ``MUAV_CONTAINER_TESTS=1`` (about
3 minutes with a warm build cache; an image build that misses it takes 1-2 minutes more);
skipped, with the reason, without it or where podman, the base image, a compose tool or the
ArduPlane SITL binary is missing.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / "docker"
BASE = os.environ.get("MUAV_BASE_IMAGE", "localhost/muav-base:bookworm")
SANDBOX_CONF = DOCKER / "podman-sandbox.conf"

pytestmark = pytest.mark.slow


def _sitl_binary() -> Path:
    """ArduPlane SITL: MUAV_SITL_BINARY, else ../shared/sitl/arduplane beside the repository."""
    env = os.environ.get("MUAV_SITL_BINARY")
    return Path(env) if env else REPO.parent / "shared" / "sitl" / "arduplane"


@pytest.fixture(scope="module")
def podman_env() -> dict[str, str]:
    """The environment podman runs in here (skips without podman or the base image).

    Where podman's defaults cannot start a container (crun on hybrid cgroups, an open-files
    hard limit below podman's default), CONTAINERS_CONF points at docker/podman-sandbox.conf,
    as docs/containers.md tells users to do.
    """
    if os.environ.get("MUAV_CONTAINER_TESTS") != "1":
        pytest.skip("container runs take minutes: MUAV_CONTAINER_TESTS=1 make test runs them")
    if shutil.which("podman") is None:
        pytest.skip("podman not installed (apt-get install podman)")
    env = dict(os.environ)
    if subprocess.run(["podman", "image", "exists", BASE], env=env).returncode != 0:
        pytest.skip(f"no base image {BASE}: make it with docker/make-base-image.sh (debootstrap)")
    probe = ["podman", "run", "--rm", BASE, "true"]
    if "CONTAINERS_CONF" not in env and subprocess.run(
        probe, env=env, capture_output=True, timeout=120
    ).returncode != 0:
        env["CONTAINERS_CONF"] = str(SANDBOX_CONF)
    res = subprocess.run(probe, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, f"podman cannot start a container: {res.stderr[-1000:]}"
    return env


def _ca() -> str | None:
    """The CA bundle pip trusts here (a TLS-intercepting proxy needs it inside the build)."""
    for var in ("PIP_CERT", "SSL_CERT_FILE", "REQUESTS_CA_BUNDLE"):
        path = os.environ.get(var)
        if path and Path(path).is_file():
            return path
    return None


def _out_dir(tmp_path: Path) -> tuple[Path, tuple[int, int]]:
    """An output directory owned by someone other than the image's uid 999, mode 0755."""
    out = tmp_path / "out"
    out.mkdir(mode=0o755)
    owner = (4321, 4321) if os.geteuid() == 0 else (os.getuid(), os.getgid())
    if os.geteuid() == 0:
        os.chown(out, *owner)
    return out, owner


def _summary(path: Path) -> dict:
    return dict(json.loads(path.read_text()))


def _assert_every_step(out: Path, steps: int, owner: tuple[int, int]) -> dict:
    summary = _summary(out / "summary.json")
    assert summary["steps"] == steps and summary["ended"] == "done", summary.get("ended")
    assert summary["unplanned_steps"] == 0
    for p in out.iterdir():  # written as the host directory's owner, not as uid 999
        st = p.stat()
        assert (st.st_uid, st.st_gid) == owner, p
    return summary


def test_run_demo_finishes_every_step(podman_env: dict[str, str], tmp_path: Path) -> None:
    out, owner = _out_dir(tmp_path)
    cmd = [str(DOCKER / "run-demo.sh"), "--base", BASE, "--engine", "podman", "--out", str(out)]
    t0 = time.monotonic()
    res = subprocess.run(cmd, env=podman_env, capture_output=True, text=True, timeout=900)
    wall_s = time.monotonic() - t0
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    assert "ground station exited with 0" in res.stdout
    summary = _assert_every_step(out / "gcs", 300, owner)
    print(f"run-demo.sh: {wall_s:.0f} s wall, run {summary['wall_s']:.1f} s")


@dataclass
class Compose:
    """A compose tool on podman: its command line (one project per test) and environment."""

    cmd: list[str]
    env: dict[str, str]
    builds_with_secrets: bool  # podman-compose >= 1.1; docker-compose 1.29 has no build secrets

    def files(self, *extra: str) -> list[str]:
        """``-f`` for compose.yaml, the ``extra`` overrides and, where it can, the CA secret."""
        files = ["-f", str(DOCKER / "compose.yaml")]
        for name in extra:
            files += ["-f", str(DOCKER / name)]
        ca = _ca()
        if ca and self.builds_with_secrets:
            self.env["MUAV_CA_FILE"] = ca
            files += ["-f", str(DOCKER / "compose.ca.yaml")]
        return files

    def run(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*self.cmd, *args], env=self.env, capture_output=True, text=True,
                              timeout=900)  # fmt: skip


@pytest.fixture(params=["podman-compose", "docker-compose"])
def compose(
    request: pytest.FixtureRequest, podman_env: dict[str, str], tmp_path: Path
) -> Iterator[Compose]:
    """``podman-compose`` (PyPI, >= 1.1) drives podman itself and passes the CA build secret;
    ``docker-compose`` 1.29 (Debian) talks to podman's Docker API socket, started here, and
    cannot pass build secrets, so the muav image is built first with run-demo.sh --build-only.
    """
    env = dict(podman_env)
    beside = Path(sys.executable).parent / request.param  # pip-installed into this venv
    exe = shutil.which(request.param) or (str(beside) if beside.is_file() else None)
    if exe is None:
        how = ("pip install 'podman-compose>=1.1'" if request.param == "podman-compose"
               else "apt-get install docker-compose")  # fmt: skip
        pytest.skip(f"{request.param} not installed ({how})")
    service = None
    if request.param == "docker-compose":
        sock = tmp_path / "podman.sock"
        service = subprocess.Popen(
            ["podman", "system", "service", "--time=0", f"unix://{sock}"], env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        deadline = time.monotonic() + 20
        while not sock.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sock.exists(), "podman system service did not open its socket"
        env["DOCKER_HOST"] = f"unix://{sock}"
    project = f"muavtest{os.getpid()}{request.param[0]}"
    tool = Compose([exe, "-p", project], env, request.param == "podman-compose")
    try:
        if not tool.builds_with_secrets:
            built = subprocess.run(
                [str(DOCKER / "run-demo.sh"), "--base", BASE, "--engine", "podman",
                 "--build-only"], env=env, capture_output=True, text=True, timeout=900,
            )  # fmt: skip
            assert built.returncode == 0, built.stderr[-3000:]
        yield tool
    finally:
        tool.run("-f", str(DOCKER / "compose.yaml"), "--profile", "sitl", "down")
        if service is not None:
            service.terminate()
            try:
                service.wait(timeout=10)
            except subprocess.TimeoutExpired:
                service.kill()
                service.wait()


def test_compose_demo_finishes_every_step(compose: Compose, tmp_path: Path) -> None:
    out, owner = _out_dir(tmp_path)
    compose.env.update(MUAV_BASE_IMAGE=BASE, MUAV_OUT=str(out), MUAV_USER=f"{owner[0]}:{owner[1]}",
                       MUAV_DURATION="300", MUAV_SPEEDUP="20")  # fmt: skip
    build = ["--build"] if compose.builds_with_secrets else []  # else: built by run-demo.sh
    t0 = time.monotonic()
    res = compose.run(*compose.files(), "up", *build, "--exit-code-from", "gcs")
    wall_s = time.monotonic() - t0
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    summary = _assert_every_step(out / "gcs", 300, owner)
    print(f"compose demo: {wall_s:.0f} s wall, run {summary['wall_s']:.1f} s")


def test_compose_sitl_profile_with_a_local_arduplane(compose: Compose, tmp_path: Path) -> None:
    binary = _sitl_binary()
    if not binary.is_file():
        pytest.skip(f"no ArduPlane SITL binary at {binary} (set MUAV_SITL_BINARY)")
    if not (binary.parent / "plane.parm").is_file():
        pytest.skip(f"no plane.parm beside {binary}")
    out, owner = _out_dir(tmp_path)
    compose.env.update(MUAV_BASE_IMAGE=BASE, MUAV_SITL_BASE_IMAGE=BASE, MUAV_OUT=str(out),
                       MUAV_USER=f"{owner[0]}:{owner[1]}", MUAV_SITL_DIR=str(binary.parent),
                       MUAV_SITL_DURATION="300", MUAV_SITL_SPEEDUP="10")  # fmt: skip
    files = compose.files("compose.sitl-local.yaml")
    services = ["sitl1", "sitl2", "radar", "gcs-sitl"]
    t0 = time.monotonic()
    if compose.builds_with_secrets:
        res = compose.run(*files, "--profile", "sitl", "up", "--build",
                          "--exit-code-from", "gcs-sitl", *services)  # fmt: skip
    else:  # only the SITL image: the muav image is built already (no CA secret here)
        built = compose.run(*files, "--profile", "sitl", "build", "sitl1", "sitl2")
        assert built.returncode == 0, (built.stdout + built.stderr)[-3000:]
        res = compose.run(*files, "--profile", "sitl", "up", "--exit-code-from", "gcs-sitl",
                          *services)  # fmt: skip
    wall_s = time.monotonic() - t0
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    summary = _assert_every_step(out / "gcs-sitl", 300, owner)
    for sysid in ("1", "2"):
        assert summary["bringup"][sysid]["phase"] == "ready"
        assert summary["aircraft"][sysid]["mode"] == "GUIDED"
    print(f"compose sitl profile: {wall_s:.0f} s wall, run {summary['wall_s']:.1f} s")
