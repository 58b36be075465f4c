"""Every command block of the README and of ``docs/`` runs as a user would paste it.

The blocks run in document order in one working directory that looks like a clone after
``make demo``: the repository's ``scenarios/``, ``docs/`` and ``.venv`` are linked into it,
``muav`` is on ``PATH``, and a block may use what an earlier one left. A block's marker
(``tests/docblocks.py``) may shorten it or say why it does not run here. The links of
every document must point at files the repository has.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.docblocks import DOCUMENTS, REPO, Block, blocks, command_blocks

BLOCKS = command_blocks()
RUNNABLE = [b for b in BLOCKS if b.skip_reason is None and not b.runs_elsewhere]
BLOCK_TIMEOUT_S = 300


def _venv() -> Path:
    here = Path(sys.executable).resolve().parent.parent
    return here if (here / "bin" / "activate").exists() else REPO / ".venv"


@pytest.fixture(scope="module")
def clone(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("clone")
    for name in ("scenarios", "docs", "docker", "Makefile", "pyproject.toml"):
        (work / name).symlink_to(REPO / name)
    (work / ".venv").symlink_to(_venv())
    # What `make demo` leaves, made by the Makefile's own demo recipe.
    recipe = re.search(r"(?m)^demo:.*\n\t(.+)$", (REPO / "Makefile").read_text())
    assert recipe, "the Makefile has a demo recipe"
    cmd = recipe.group(1).replace("$(BIN)/", ".venv/bin/")
    r = subprocess.run(["bash", "-c", cmd], cwd=work, capture_output=True, text=True,
                       timeout=BLOCK_TIMEOUT_S)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    return work


@pytest.mark.parametrize("block", RUNNABLE, ids=[b.name for b in RUNNABLE])
def test_command_block_runs(block: Block, clone: Path) -> None:
    env = dict(os.environ)
    env["PATH"] = f"{_venv() / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    proc = subprocess.Popen(
        ["bash", "-e", "-o", "pipefail", "-c", block.command()],
        cwd=clone, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # so every background job of the block can be stopped
    )  # fmt: skip
    try:
        out, err = proc.communicate(timeout=BLOCK_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"{block.name} still running after {BLOCK_TIMEOUT_S} s:\n{err[-3000:]}")
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
    tail = f"{out[-2000:]}\n{err[-3000:]}"
    assert proc.returncode == 0, f"{block.name}: exit {proc.returncode}\n{tail}"
    assert "Traceback" not in err, err[-3000:]


def test_every_command_block_runs_or_says_why_not() -> None:
    for b in BLOCKS:
        if b.mark and not (b.mark.startswith(("test: skip", "test: sub")) or b.runs_elsewhere):
            pytest.fail(f"{b.name}: unknown marker {b.mark!r}")
        if b.mark.startswith("test: skip"):
            assert b.skip_reason, f"{b.name}: a skipped block says why"
        b.command()  # every 'sub' replacement names text that is in the block
    elsewhere = [b for b in BLOCKS if b.runs_elsewhere]
    sitl_test = (REPO / "tests" / "integration" / "test_sitl.py").read_text()
    for b in elsewhere:
        assert f'"{b.mark}"' in sitl_test, f"{b.name}: no SITL test runs the block {b.mark!r}"


def test_commands_are_in_sh_blocks() -> None:
    """A block that shows commands is an ``sh`` block (so it is run); synopses are ``text``."""
    for path in DOCUMENTS:
        for b in blocks(path):
            if b.lang in ("sh", "text", "toml", "json", "python"):
                continue
            for line in b.text.splitlines():
                assert not re.match(r"\s*(muav|python|\.venv/bin)\b", line), (
                    f"{b.name}: commands belong in an sh block (or a text block for a synopsis)"
                )


_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _anchor(heading: str) -> str:
    """GitHub's anchor for a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_documents_link_only_to_what_the_repository_has() -> None:
    for path in DOCUMENTS:
        text = path.read_text(encoding="utf-8")
        for target in _LINK.findall(text):
            if re.match(r"[a-z]+://", target):
                continue
            file, _, frag = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            assert dest.exists(), f"{path.name}: link to {target}, which the repository lacks"
            if frag and dest.suffix == ".md":
                heads = re.findall(r"(?m)^#+ (.+)$", dest.read_text(encoding="utf-8"))
                assert frag in {_anchor(h) for h in heads}, f"{path.name}: no heading #{frag}"


def test_readme_has_its_two_commands_and_contents() -> None:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    first = blocks(REPO / "README.md")[0]
    assert first.line < 6 and "make demo" in first.text and "make test" in first.text
    contents = text.split("## Contents", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"\(#([^)]+)\)", contents))
    sections = {_anchor(h) for h in re.findall(r"(?m)^## (.+)$", text)} - {"contents"}
    assert listed == sections


def _make_dry_run(target: str, tmp_path: Path) -> list[str]:
    """The commands ``make TARGET`` runs in a fresh clone (no .venv yet), not run."""
    work = tmp_path / target
    work.mkdir()
    for name in ("Makefile", "pyproject.toml"):
        (work / name).symlink_to(REPO / name)
    r = subprocess.run(["make", "-n", target], cwd=work, capture_output=True, text=True,
                       timeout=30)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return r.stdout.splitlines()


def test_make_demo_installs_the_runtime_alone_and_make_test_the_test_extras(
    tmp_path: Path,
) -> None:
    demo = _make_dry_run("demo", tmp_path)
    installs = [c for c in demo if " pip install " in c and "--upgrade pip" not in c]
    assert installs == [".venv/bin/python -m pip install -q -e ."], demo
    assert not any("[test]" in c or "mavproxy" in c for c in demo), demo
    assert demo[-1] == ".venv/bin/muav demo --out out/demo"
    test = _make_dry_run("test", tmp_path)
    assert test[0].startswith("test -x .venv/bin/python || ")  # a fresh clone gets its .venv
    assert ".venv/bin/python -m pip install -q -e '.[test]'" in test
    assert any("--no-deps 'mavproxy" in c for c in test)
    assert test[-3:] == [".venv/bin/ruff check muav_core ground_station sim_vehicles tests",
                         ".venv/bin/mypy", ".venv/bin/python -m pytest -q"]  # fmt: skip
    ci = (REPO / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == "make test"


KEY_BLOCKS = [b for b in RUNNABLE if "/dev/urandom" in b.text]


@pytest.mark.parametrize("block", KEY_BLOCKS, ids=[b.name for b in KEY_BLOCKS])
def test_a_block_that_makes_a_key_leaves_only_files_git_ignores(
    block: Block, tmp_path: Path
) -> None:
    """A signing key (and its state files) made by following the docs is never committed."""
    env = dict(os.environ)
    env["PATH"] = f"{_venv() / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    r = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", block.command()], cwd=tmp_path,
                       env=env, capture_output=True, text=True,
                       timeout=BLOCK_TIMEOUT_S)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    made = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert any(name.endswith(".key") for name in made), made
    for name in made:
        ignored = subprocess.run(["git", "check-ignore", "--no-index", "-q", name], cwd=REPO,
                                 timeout=30)  # fmt: skip
        assert ignored.returncode == 0, f"{block.name} leaves {name}, which git would commit"
