"""Every command block of the README and of ``docs/`` runs as a user would paste it.

The blocks run in document order in one working directory that looks like a clone after
``make demo``: the repository's ``scenarios/``, ``docs/`` and ``.venv`` are linked into it,
``muav`` is on ``PATH``, and a block may use what an earlier one left. A block's marker
(``tests/docblocks.py``) may shorten it or say why it does not run here. The links of
every document must point at files the repository has.
"""

from __future__ import annotations

import argparse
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
    # Run from `make test` itself, make's own variables would make this a sub-make that
    # announces its directory: the dry run must see what a user's shell sees.
    env = {k: v for k, v in os.environ.items()
           if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS", "MAKEOVERRIDES")}
    r = subprocess.run(["make", "-n", target], cwd=work, capture_output=True, text=True,
                       timeout=30, env=env)  # fmt: skip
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
    assert test[-3:] == [".venv/bin/ruff check muav_core ground_station sim_vehicles muav tests",
                         ".venv/bin/mypy",
                         ".venv/bin/python -m pytest -q --durations=25"]  # fmt: skip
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


def _prose(path: Path) -> str:
    """A document's text with its lines joined: quotes may wrap."""
    return " ".join(path.read_text(encoding="utf-8").split())


def _muav_stderr(*args: str) -> str:
    r = subprocess.run([sys.executable, "-m", "muav.cli", *args], capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2, r.stderr
    return r.stderr.strip()


def test_the_error_lines_the_documents_quote_are_the_ones_printed(tmp_path: Path) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        said = _muav_stderr("gcs", "--listen", f"udpin:127.0.0.1:{port}", "--out",
                            str(tmp_path / "a"))  # fmt: skip
    assert said.replace(str(port), "14550") in _prose(REPO / "docs" / "ground-station.md"), said
    device = "/dev/ttyUSB9"
    if Path(device).exists():
        pytest.skip(f"{device} exists here")
    said = _muav_stderr("gcs", "--vehicle", f"serial:{device}:57600", "--out", str(tmp_path / "b"))
    assert said in _prose(REPO / "docs" / "links.md"), said


HISTORY = re.compile(
    r"as before|bit for bit as|\bprevious(ly)? (code|version)|latest code|used to be|\bgained\b"
    r"|\bissue \d+|\bthe old (code|guarded|way|path)|\bnow (reuses|plans|uses)\b|done-when",
    re.IGNORECASE,
)


def test_the_documents_describe_muav_not_its_development() -> None:
    for path in (*DOCUMENTS, *sorted((REPO / "scenarios").glob("*.toml"))):
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            m = HISTORY.search(line)
            assert m is None, f"{path.relative_to(REPO)}:{n}: {m.group(0)!r}: {line.strip()}"


def test_implementation_detail_is_on_the_contributors_pages_alone() -> None:
    internals = REPO / "docs" / "internals.md"
    for word in ("gc.freeze", "HeldFrame"):
        holders = {p.name for p in DOCUMENTS if word in p.read_text(encoding="utf-8")}
        assert "internals.md" in holders <= {"internals.md", "architecture.md"}, (word, holders)
    assert "(docs/internals.md)" in (REPO / "README.md").read_text(encoding="utf-8")
    assert "(internals.md)" in (REPO / "docs" / "ground-station.md").read_text(encoding="utf-8")
    assert internals.read_text(encoding="utf-8").startswith("# Internals")


def test_the_scenario_reference_lists_every_key_the_loader_knows() -> None:
    import tomllib

    from muav_core import config

    text = (REPO / "docs" / "scenarios.md").read_text(encoding="utf-8")
    listing = tomllib.loads(next(b.text for b in blocks(REPO / "docs" / "scenarios.md")
                                 if b.lang == "toml"))  # fmt: skip
    for table, rules in config._RULES.items():
        if table == "":
            listed = {k for k, v in listing.items() if not isinstance(v, dict | list)}
        elif table == "vehicle":
            listed = {k for v in listing["vehicle"] for k in v}
        else:
            listed = set(listing.get(table, {}))
        # A key the listing leaves out must at least be named in the text (the bank-limited
        # turn's fitted parameters are listed in a comment).
        missing = [k for k in rules if k not in listed and f"{k} =" not in text]
        assert not missing, f"[{table}] keys missing from docs/scenarios.md: {missing}"


def test_the_shipped_scenarios_point_where_their_keys_are_described() -> None:
    for path in sorted((REPO / "scenarios").glob("*.toml")):
        text = path.read_text(encoding="utf-8")
        for doc in re.findall(r"docs/[\w.-]+\.md", text):
            assert (REPO / doc).exists(), f"{path.name} points to {doc}"
        assert "in the README" not in text and "shown in the README" not in text, path.name
    example = (REPO / "scenarios" / "example.toml").read_text(encoding="utf-8")
    planner = next(ln for ln in example.splitlines() if ln.startswith("[planner]"))
    assert "docs/scenarios.md" in planner


def test_every_file_a_block_names_exists_or_an_earlier_block_makes_it() -> None:
    for path in DOCUMENTS:
        made: set[str] = set()
        for b in blocks(path):
            if b.lang != "sh":
                continue
            made |= set(re.findall(r">\s*([\w./-]+)", b.text))
            for arg in re.findall(r"--(?:scenario|signing-key|resume|defaults)[ =](\S+)", b.text):
                if arg == "paper" or arg.startswith(("mc:", "$")) or arg in made:
                    continue
                assert (REPO / arg).exists(), f"{b.name}: {arg} is neither shipped nor made"


def test_paper_help_gives_the_number_of_runs_it_flies() -> None:
    from muav.cli import build_parser
    from muav_core.config import paper_scenario
    from muav_core.experiments import paper

    parser = build_parser("paper")
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    runs = len(paper.run_all(paper_scenario(), 0, 1.0))
    assert f"({runs} runs)" in " ".join(sub.choices["paper"].format_help().split())
