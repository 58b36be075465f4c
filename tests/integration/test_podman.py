"""docs/containers.md under podman, as written and in order.

The page's podman blocks (marked ``RUN_MARK``; the sandbox block on restricted hosts)
are what a user pastes into one shell from the repository root. Without any engine,
:func:`read_in_order` reads them as that shell would: directories made, variables
exported, podman's socket started, and which tool's containers each compose project
holds. With ``MUAV_CONTAINER_TESTS=1``, as root, the blocks run in order in one shell:
run-demo.sh, the compose demo with podman-compose and with docker-compose 1.29 on
podman's socket, and compose's ``sitl`` profile both ways, each run's summary.json
checked. It needs podman, the base image that docker/make-base-image.sh makes, both
compose tools and, for the profile, the ArduPlane SITL binary; it skips, with the
reason, where one is missing (a run without the binary stops before the profile).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.docblocks import Block, blocks

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / "docker"
BASE = os.environ.get("MUAV_BASE_IMAGE", "localhost/muav-base:bookworm")
SANDBOX_CONF = DOCKER / "podman-sandbox.conf"
PAGE = REPO / "docs" / "containers.md"
RUN_MARK = ("test: skip needs root, podman and a base image: tests/integration/test_podman.py "
            "runs the blocks so marked in order, in one shell, with MUAV_CONTAINER_TESTS=1")
RESTRICTED_MARK = ("test: skip for restricted hosts: tests/integration/test_podman.py runs it in "
                   "order where podman's defaults cannot start a container")  # fmt: skip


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


# ---------------------------------------------------------------------------- the page, in order
def podman_blocks(page: Path = PAGE, restricted: bool = False) -> list[Block]:
    """The page's blocks a podman user runs, in order (``restricted``: the sandbox one too)."""
    marks = {RUN_MARK, RESTRICTED_MARK} if restricted else {RUN_MARK}
    return [b for b in blocks(page) if b.lang == "sh" and b.mark in marks]


def _commands(text: str) -> list[tuple[list[str], bool]]:
    """A block's simple commands as words, each with whether it runs in the background."""
    out: list[tuple[list[str], bool]] = []
    for line in text.replace("\\\n", " ").splitlines():  # a continued line is one line
        lex = shlex.shlex(line, posix=True, punctuation_chars="&|;")
        lex.whitespace_split = True
        lex.commenters = "#"
        words: list[str] = []
        for tok in [*lex, ";"]:
            if tok in ("&&", "||", ";", "|", "&"):
                if words:
                    out.append((words, tok == "&"))
                words = []
            else:
                words.append(tok)
    return out


def _where(b: Block) -> str:
    return f"{b.path.name}:{b.line}"


COMPOSE_TOOLS = {"podman-compose": 1, "docker-compose": 1, "docker": 2}  # words of the tool
COMPOSE_COMMANDS = {"up", "down", "build", "config", "run", "ps", "logs", "pull", "stop", "rm"}
EXISTING_DIRS = {"/", "/run", "/tmp", "/var", "/var/run"}


@dataclass
class _Compose:
    """One compose command: the tool, its ``-f`` files, its project and its command."""

    tool: str
    files: list[str]
    project: str
    command: str | None


def _compose(words: list[str]) -> _Compose | None:
    """``words`` as a compose command, or None for anything else."""
    if words[0] not in COMPOSE_TOOLS or (words[0] == "docker" and words[1:2] != ["compose"]):
        return None
    n = COMPOSE_TOOLS[words[0]]
    args = words[n:]
    c = _Compose(" ".join(words[:n]), [], "docker", None)  # project: compose.yaml's directory
    i = 0
    while i < len(args) and c.command is None:
        if args[i] in ("-f", "--file", "-p", "--project-name", "--profile"):
            if args[i] in ("-f", "--file"):
                c.files.append(args[i + 1])
            elif args[i] in ("-p", "--project-name"):
                c.project = args[i + 1]
            i += 2
        elif args[i] in COMPOSE_COMMANDS:
            c.command = args[i]
        else:
            i += 1
    return c


def read_in_order(seq: list[Block]) -> list[str]:
    """What goes wrong when ``seq`` runs in order in one shell, read without running it.

    Models what the page depends on: exported variables, directories made, podman's
    Docker API sockets started, and the compose projects whose containers exist (by the
    tool that made them: docker-compose 1.29 refuses names podman-compose's containers
    hold). Returns one line per problem.
    """
    env: dict[str, str] = {}
    made: set[str] = set()
    sockets: set[str] = set()
    live: dict[str, str] = {}  # compose project -> the tool whose containers it has
    problems: list[str] = []
    for b in seq:
        where = _where(b)
        for words, _background in _commands(b.text):
            inline = {}
            while words and re.match(r"^[A-Za-z_][A-Za-z0-9_]*=", words[0]):
                name, _, value = words.pop(0).partition("=")
                inline[name] = value
            if not words:
                continue
            have = {**env, **inline}
            c = _compose(words)
            if words[0] == "export":
                env.update(w.partition("=")[::2] for w in words[1:])
            elif words[:2] == ["mkdir", "-p"]:
                made.update(os.path.normpath(d) for d in words[2:])
            elif words[:3] == ["podman", "system", "service"]:
                sock = next((w for w in words if w.startswith("unix://")), "")[len("unix://") :]
                home = os.path.dirname(sock)
                if home not in made and home not in EXISTING_DIRS:
                    problems.append(f"{where}: podman system service listens in {home}, "
                                    f"which nothing made (mkdir -p {home})")  # fmt: skip
                sockets.add(sock)
            elif c is not None:
                what = f"{where}: {c.tool} {c.command}"
                for f, var in (("compose.ca.yaml", "MUAV_CA_FILE"),
                               ("compose.sitl-local.yaml", "MUAV_SITL_DIR")):  # fmt: skip
                    if any(x.endswith(f) for x in c.files) and not have.get(var):
                        problems.append(f"{what} uses {f} without {var}")
                host = have.get("DOCKER_HOST", "")
                if c.tool != "podman-compose" and host[len("unix://") :] not in sockets:
                    problems.append(f"{what} with DOCKER_HOST={host!r}, where no podman "
                                    "system service listens")  # fmt: skip
                other = live.get(c.project)
                if c.command == "up" and other is not None and other != c.tool:
                    problems.append(f"{what} of project {c.project!r} while {other}'s "
                                    "containers of it remain (down, or -p)")  # fmt: skip
                if c.command == "up":
                    live[c.project] = c.tool
                elif c.command == "down":
                    live.pop(c.project, None)
    for project, tool in live.items():
        problems.append(f"the page leaves {tool}'s containers of project {project!r} (down)")
    return problems


def _assert_every_way(seq: list[Block]) -> None:
    """Every way the page gives for podman is in ``seq``."""
    text = "".join(b.text for b in seq)
    for what in ("docker/run-demo.sh --base", "podman-compose", "podman system service",
                 "docker-compose", "--profile sitl up"):  # fmt: skip
        assert what in text, f"no block marked {RUN_MARK!r} runs {what!r}"


def test_the_page_reads_in_order() -> None:
    seq = podman_blocks(restricted=True)
    _assert_every_way(seq)
    assert "export CONTAINERS_CONF" in seq[0].text
    assert read_in_order(seq) == []


@pytest.mark.parametrize(
    ("old", "new", "problem"),
    [
        ("mkdir -p /run/podman\n", "", "which nothing made (mkdir -p /run/podman)"),
        ("MUAV_CA_FILE=/etc/ssl/certs/ca-certificates.crt podman-compose -f docker/compose.yaml "
         "\\\n    -f docker/compose.sitl-local.yaml",
         "podman-compose -f docker/compose.yaml \\\n    -f docker/compose.sitl-local.yaml",
         "uses compose.ca.yaml without MUAV_CA_FILE"),
        ("podman-compose -f docker/compose.yaml down\n", "",
         "docker-compose up of project 'docker' while podman-compose's containers"),
        ("export DOCKER_HOST=unix:///run/podman/podman.sock\n", "",
         "where no podman system service listens"),
    ],
)  # fmt: skip
def test_reading_in_order_finds_what_breaks_a_run(
    tmp_path: Path, old: str, new: str, problem: str
) -> None:
    text = PAGE.read_text(encoding="utf-8")
    assert text.count(old) == 1, old
    page = tmp_path / "containers.md"
    page.write_text(text.replace(old, new), encoding="utf-8")
    found = read_in_order(podman_blocks(page, restricted=True))
    assert any(problem in p for p in found), found


class _Shell:
    """One bash that runs the page's blocks as a user pasting them in turn (its own session)."""

    DONE = "__muav_block_done__"
    EXITED = "__muav_shell_exited__"  # a background job may hold stdout open: no EOF then

    def __init__(self, env: dict[str, str]) -> None:
        self.proc = subprocess.Popen(
            ["bash", "--noprofile", "--norc", "-e", "-o", "pipefail"], cwd=REPO, env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True,  # so the block's background service stops with it
        )  # fmt: skip
        self.lines: queue.Queue[str | None] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        self._send(f"trap 'echo {self.EXITED} $?' EXIT\n")

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def _send(self, text: str) -> bool:
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(text)
            self.proc.stdin.flush()
        except BrokenPipeError:
            return False
        return True

    def run(self, text: str, timeout_s: float) -> bool:
        """Run one block (stdin closed for it); False when the shell stopped at an error."""
        if not self._send("{\n" + text + "\n} </dev/null\necho " + self.DONE + "\n"):
            return False
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self.lines.get(timeout=max(0.1, deadline - time.monotonic()))
            except queue.Empty:
                self.output.append(f"[still running after {timeout_s} s]\n")
                return False
            if line is None or line.startswith(self.EXITED):
                return False
            if line.strip() == self.DONE:
                return True
            self.output.append(line)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            assert self.proc.stdin is not None
            self.proc.stdin.close()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


def _remove_project(project: str, env: dict[str, str]) -> None:
    """Remove the containers either compose tool made for ``project`` (by their labels)."""
    for label in ("io.podman.compose.project", "com.docker.compose.project"):
        ids = subprocess.run(["podman", "ps", "-aq", "--filter", f"label={label}={project}"],
                             env=env, capture_output=True, text=True, timeout=60).stdout.split()
        if ids:
            subprocess.run(["podman", "rm", "-f", *ids], env=env, capture_output=True, timeout=120)


def _fresh(out: Path, since: float, steps: int) -> dict:
    summary = out / "summary.json"
    assert summary.is_file() and summary.stat().st_mtime >= since - 1, f"no new {summary}"
    st = out.stat()
    return _assert_every_step(out, steps, (st.st_uid, st.st_gid))


@pytest.mark.slow
def test_the_page_runs_in_order_under_podman(podman_env: dict[str, str]) -> None:
    """docs/containers.md's podman blocks, in order, in one shell from the repository root."""
    if os.geteuid() != 0:
        pytest.skip("the page's podman blocks run as root (/run/podman/podman.sock)")
    env = dict(os.environ)  # the page's own block sets CONTAINERS_CONF where it is needed
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    for tool, how in (("podman-compose", "pip install 'podman-compose>=1.1'"),
                      ("docker-compose", "apt-get install docker-compose")):  # fmt: skip
        if shutil.which(tool, path=env["PATH"]) is None:
            pytest.skip(f"{tool} not installed ({how})")
    env.update(MUAV_DURATION="300", MUAV_SPEEDUP="20", MUAV_SITL_DURATION="300",
               MUAV_SITL_SPEEDUP="10")  # fmt: skip
    restricted = podman_env.get("CONTAINERS_CONF") == str(SANDBOX_CONF) and (
        "CONTAINERS_CONF" not in os.environ)  # fmt: skip
    seq = podman_blocks(restricted=restricted)
    _assert_every_way(seq)
    binary = _sitl_binary()
    sitl = binary.is_file() and (binary.parent / "plane.parm").is_file()
    if not sitl:  # the page up to the sitl profile
        seq = seq[: next(i for i, b in enumerate(seq) if "/path/to/sitl" in b.text)]
    shell = _Shell(env)
    done = False
    try:
        for b in seq:
            text = b.text.replace("/path/to/sitl", str(binary.parent))
            text = text.replace("localhost/muav-base:bookworm", BASE)
            t0 = time.time()
            ok = shell.run(text, timeout_s=900)
            assert ok, f"{b.name} failed:\n{''.join(shell.output)[-4000:]}"
            print(f"{b.name}: {time.time() - t0:.0f} s")
            if "run-demo.sh" in text and "--build-only" not in text:
                _fresh(REPO / "out" / "containers" / "gcs", t0, 300)
            if "--exit-code-from gcs-sitl" in text:
                summary = _fresh(REPO / "out" / "gcs-sitl", t0, 300)
                for sysid in ("1", "2"):
                    assert summary["bringup"][sysid]["phase"] == "ready"
                    assert summary["aircraft"][sysid]["mode"] == "GUIDED"
            elif "--exit-code-from gcs" in text:
                _fresh(REPO / "out" / "gcs", t0, 300)
        done = True
    finally:
        shell.close()
        if not done:  # the page's own `down` did not run: its project's containers go here
            _remove_project("docker", podman_env)
    if not sitl:
        pytest.skip(f"ran the page up to the sitl profile: no ArduPlane SITL binary and "
                    f"plane.parm at {binary} (set MUAV_SITL_BINARY)")  # fmt: skip
