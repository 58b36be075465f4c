"""Bad input to every ``muav`` command: one ``muav CMD: error: ...`` line, status 2, no work.

Each row is run as a user runs it (the installed ``muav`` script, a subprocess
with a timeout) and must fail before doing any work: exit status 2, stderr one
line that starts ``muav CMD: error:`` and names the argument, no traceback,
nothing written. The rows run concurrently in one fixture (every one fails at
start-up, so the table costs about one interpreter start per row: ~15-30 s on 2
busy cores); the parametrized tests then judge each row.

Bad values *inside* scenario files are tested with the scenario validation
(tests/unit/test_config_validation.py); here only the file arguments.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from muav_core.mavlink import translate as tr
from muav_core.mavlink.framing import TlogWriter

TIMEOUT_S = 20.0
REPO = Path(__file__).resolve().parents[2]
MUAV = Path(sys.executable).with_name("muav")
CMD = [str(MUAV)] if MUAV.exists() else [sys.executable, "-m", "muav.cli"]
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0

# Placeholders in the rows, filled in by the fixture: files made in tmp_path and two
# ports bound on 127.0.0.1 (UDP and TCP) for the "already in use" rows. {tlog} is a
# one-record tlog with no sidecar; {tlog_*} are copies whose sidecar is broken as named.
FILE, DIR, NONUTF8, UNREADABLE, MISSING, UDP_BUSY, TCP_BUSY, OUT = (
    "{file}", "{dir}", "{nonutf8}", "{unreadable}", "{missing}", "{udp_busy}", "{tcp_busy}",
    "{out}",
)  # fmt: skip
SIDECARS = {
    "tlog_badjson": '{"scenario": "paper",\n',
    "tlog_notobject": "[1, 2]\n",
    "tlog_badseed": '{"scenario": "paper", "seed": "x"}\n',
    "tlog_badplanner": '{"planner": "bogus"}\n',
    "tlog_noscenario": '{"scenario": "../gone/nowhere.toml", "seed": 0}\n',
    "tlog_badscenario": '{"scenario": "bad.toml"}\n',
}


@dataclass(frozen=True)
class Row:
    argv: tuple[str, ...]
    names: str  # what the message must name (the argument)
    root_skips: bool = False  # permissions do not bind root


def row(line: str, names: str, root_skips: bool = False) -> Row:
    return Row(tuple(line.split()), names, root_skips)


ROWS = [
    # simulate: numbers, the scenario file, the output directory
    row("simulate --out {out} --duration 0", "--duration"),
    row("simulate --out {out} --duration -5", "--duration"),
    row("simulate --out {out} --duration nan", "--duration"),
    row("simulate --out {out} --duration inf", "--duration"),
    row("simulate --out {out} --duration 0.5", "--duration"),  # shorter than one step
    row("simulate --out {out} --seed x", "--seed"),
    row("simulate --out {out} --seed -1", "--seed"),
    row("simulate --out {out} --planner bogus", "--planner"),
    row("simulate --duration 2", "--out"),
    row("simulate --out {file} --duration 2", "--out"),
    row("simulate --out {file}/sub --duration 2", "--out"),
    row("simulate --out {out} --scenario {missing}", "--scenario"),
    row("simulate --out {out} --scenario {dir}", "--scenario"),
    row("simulate --out {out} --scenario {nonutf8}", "--scenario"),
    row("simulate --out {out} --scenario {unreadable}", "--scenario", root_skips=True),
    row("simulate --out {out} --scenario mc:x:3", "mc:x:3"),  # a bad name: ConfigError
    # bench
    row("bench --repeats 0", "--repeats"),
    row("bench --repeats x", "--repeats"),
    row("bench --scenario {dir}", "--scenario"),
    # paper
    row("paper --out {file}", "--out"),
    row("paper --out {out} --duration inf", "--duration"),
    row("paper --out {out} --duration 0.5", "--duration"),
    row("paper --out {out} --seed -1", "--seed"),
    # montecarlo: an existing file as --out fails before the sweep, not after it
    row("montecarlo --out {file} --runs 1 --duration 2", "--out"),
    row("montecarlo --out {out} --runs 0", "--runs"),
    row("montecarlo --out {out} --workers 0", "--workers"),
    row("montecarlo --out {out} --duration nan", "--duration"),
    row("montecarlo --out {out} --duration 0.5", "--duration"),
    row("montecarlo --out {out} --brute-grid-deg 0", "--brute-grid-deg"),
    row("montecarlo --out {out} --filter-iterations 0", "--filter-iterations"),
    row("montecarlo --out {out} --check-grid-deg 1", "--check-grid-deg"),
    # vehicles: link URLs, ports, numbers, files
    row("vehicles --gcs bogus:127.0.0.1:14550", "--gcs"),
    row("vehicles --gcs udpout127.0.0.1", "--gcs"),
    row("vehicles --gcs udpout:127.0.0.1:99999", "--gcs"),
    row("vehicles --gcs udpout:127.0.0.1:0", "--gcs"),
    row("vehicles --gcs udpout:no-such-host.invalid:14550", "--gcs"),
    row("vehicles --gcs udpin:127.0.0.1:{udp_busy}", "--gcs"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --speedup 0", "--speedup"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --speedup inf", "--speedup"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --duration nan", "--duration"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --lockstep-timeout 0", "--lockstep-timeout"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --tlog {dir}", "--tlog"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --tlog {file}/x.tlog", "--tlog"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --signing-key {missing}", "--signing-key"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --signing-key {nonutf8}", "--signing-key"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --loss 2", "--loss"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --delay-ms -1", "--delay-ms"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --only 7", "--only"),
    row("vehicles --gcs udpout:127.0.0.1:14550 --scenario {nonutf8}", "--scenario"),
    # radar
    row("radar --vehicle bogus:1 --out-link udpout:127.0.0.1:14551", "--vehicle"),
    row("radar --vehicle udpin:127.0.0.1:{udp_busy} --out-link udpout:127.0.0.1:14551",
        "--vehicle"),
    row("radar --vehicle tcp:127.0.0.1:5762 --out-link udpout:127.0.0.1:0", "--out-link"),
    row("radar --vehicle tcp:127.0.0.1:5762 --out-link udpout:127.0.0.1:1 --max-wall nan",
        "--max-wall"),
    row("radar --vehicle tcp:127.0.0.1:5762 --out-link udpout:127.0.0.1:1 --position-hz 0",
        "--position-hz"),
    # sitl (no binary needed: every row fails before it is looked for)
    row("sitl --speedup 0", "--speedup"),
    row("sitl --speedup inf", "--speedup"),
    row("sitl --count 0", "--count"),
    row("sitl --radar-port 70000", "--radar-port"),
    row("sitl --workdir {file}", "--workdir"),
    row("sitl --binary {missing}", "--binary"),
    # gcs
    row("gcs --listen udpin:127.0.0.1:0", "--out"),
    row("gcs --out {out} --listen udpin:127.0.0.1:99999", "--listen"),
    row("gcs --out {out} --listen udpin:no-such-host.invalid:14550", "--listen"),
    row("gcs --out {out} --listen udpin:127.0.0.1:{udp_busy}", "--listen"),
    row("gcs --out {out} --listen tcpin:127.0.0.1:{tcp_busy}", "--listen"),
    row("gcs --out {out} --vehicle ftp:127.0.0.1:21", "--vehicle"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --max-wall nan", "--max-wall"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --idle-timeout 0", "--idle-timeout"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --duration 0.5", "--duration"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --tlog {file}/gcs.tlog", "--tlog"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --resume {dir}", "--resume"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --resume {missing}", "--resume"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --signing-key {dir}", "--signing-key"),
    # demo: --speedup 0 once waited forever for a fleet that had died
    row("demo --out {out} --clock realtime --speedup 0", "--speedup"),
    row("demo --out {out} --speedup inf", "--speedup"),
    row("demo --out {out} --duration 0", "--duration"),
    row("demo --out {out} --mirror foo:1", "--mirror"),
    row("demo --out {file}", "--out"),
    row("demo --out {out} --signing-key {missing}", "--signing-key"),
    row("demo --out {out} --sitl --clock lockstep", "--clock"),
    # replay
    row("replay {missing}", "tlog"),
    row("replay {dir}", "tlog"),
    row("replay {tlog} --to udpout:127.0.0.1:99999", "--to"),
    row("replay {tlog} --to udpin:127.0.0.1:{udp_busy}", "--to"),
    row("replay {tlog} --to udpout:127.0.0.1:14550 --speed 0", "--speed"),
    row("replay {tlog} --scenario {nonutf8}", "--scenario"),
    row("replay {tlog} --seed x", "--seed"),
    row("replay {tlog} --out {file}", "--out"),
    # replay of what is not a tlog, and of a tlog whose sidecar is broken (the line names it)
    row("replay {file}", "not a tlog"),
    row("replay {empty}", "not a tlog (empty file)"),
    row("replay {random}", "not a tlog"),
    row("replay {nonutf8}", "not a tlog"),
    row("replay {file} --to udpout:127.0.0.1:14550", "not a tlog"),
    row("replay {tlog_badjson}", "tlog_badjson.tlog.json: not valid JSON"),
    row("replay {tlog_notobject}", "tlog_notobject.tlog.json: not a JSON object"),
    row("replay {tlog_badseed}", 'tlog_badseed.tlog.json: seed = "x"'),
    row("replay {tlog_badplanner}", 'tlog_badplanner.tlog.json: planner = "bogus"'),
    row("replay {tlog_noscenario}", "tlog_noscenario.tlog.json: scenario ../gone/nowhere.toml"),
    row("replay {tlog_badscenario}", "tlog_badscenario.tlog.json: scenario bad.toml"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --resume {file}", "--resume"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --resume {empty}", "--resume"),
    # montecarlo --dask: an address that is none, and one where no scheduler answers
    row("montecarlo --out {out} --runs 1 --dask notanaddress", "--dask"),
    row("montecarlo --out {out} --runs 1 --dask bogus://127.0.0.1:1", "--dask"),
    row("montecarlo --out {out} --runs 1 --dask tcp://127.0.0.1:99999", "--dask"),
    row("montecarlo --out {out} --runs 1 --dask tcp://127.0.0.1:{tcp_closed}",
        "no Dask scheduler answered"),
    # demo of aircraft that carry no radar; demo --sitl without SITL, in the demo's words
    row("demo --out {out} --scenario scenarios/arduplane.toml", "without radar"),
    row("demo --out {out} --sitl --binary {missing}", "--binary"),
    row("demo --out {out} --sitl", "--binary"),
    # a misspelt option: the command's line, with the option meant
    row("simulate --out {out} --senario paper", "did you mean --scenario?"),
    row("gcs --out {out} --listen udpin:127.0.0.1:0 --idle-timout 3",
        "did you mean --idle-timeout?"),
    row("replay {tlog} --sped 2", "did you mean --speed?"),
    # the dispatcher itself
    row("nosuchcommand", "nosuchcommand"),
]


def _one_record_tlog(path: Path) -> None:
    """A tlog of one received HEARTBEAT: the smallest file that is a tlog."""
    packer = tr.mav.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = packer.heartbeat_encode(1, 3, 0, 0, 4)
    with TlogWriter(path) as log:
        log.write(1_000_000, bytes(msg.pack(packer)), sent=False)


def _command(r: Row) -> str:
    return r.argv[0] if r.argv[0] in _KNOWN else ""


_KNOWN = {"simulate", "bench", "paper", "montecarlo", "vehicles", "radar", "sitl", "gcs",
          "demo", "replay"}  # fmt: skip


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[Row, object]]:
    """Every row's (argv, status, stderr, out dir), run at once; busy ports held meanwhile."""
    tmp = tmp_path_factory.mktemp("bad_input")
    (tmp / "afile").write_text("not a tlog, not a directory\n")
    (tmp / "adir").mkdir()
    (tmp / "latin1.toml").write_bytes(b'name = "caf\xe9"\n')
    (tmp / "secret.toml").write_text('name = "x"\n')
    (tmp / "secret.toml").chmod(0)
    (tmp / "empty.tlog").write_bytes(b"")
    (tmp / "random.tlog").write_bytes(np.random.default_rng(7).bytes(4096))
    (tmp / "bad.toml").write_text("[wind]\nvn_mps = nan\n")
    (tmp / "scenarios").symlink_to(REPO / "scenarios")
    _one_record_tlog(tmp / "heartbeat.tlog")
    for name, text in SIDECARS.items():
        (tmp / f"{name}.tlog").write_bytes((tmp / "heartbeat.tlog").read_bytes())
        (tmp / f"{name}.tlog.json").write_text(text)
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    closed = socket.socket(socket.AF_INET, socket.SOCK_STREAM)  # bound, never listening
    udp.bind(("127.0.0.1", 0))
    tcp.bind(("127.0.0.1", 0))
    closed.bind(("127.0.0.1", 0))
    tcp.listen(1)
    env = {**os.environ, "MUAV_SITL_BINARY": "", "MUAV_SITL_DEFAULTS": ""}

    def run(i: int, r: Row) -> tuple[list[str], int | None, str, Path]:
        out = tmp / f"out{i}"
        fill = {"file": tmp / "afile", "dir": tmp / "adir", "nonutf8": tmp / "latin1.toml",
                "unreadable": tmp / "secret.toml", "missing": tmp / "missing.toml",
                "udp_busy": udp.getsockname()[1], "tcp_busy": tcp.getsockname()[1],
                "tcp_closed": closed.getsockname()[1], "out": out,
                "empty": tmp / "empty.tlog", "random": tmp / "random.tlog",
                "tlog": tmp / "heartbeat.tlog",
                **{name: tmp / f"{name}.tlog" for name in SIDECARS}}  # fmt: skip
        argv = [a.format(**fill) for a in r.argv]
        try:
            res = subprocess.run([*CMD, *argv], capture_output=True, text=True, cwd=tmp,
                                 timeout=TIMEOUT_S, env=env, stdin=subprocess.DEVNULL)  # fmt: skip
        except subprocess.TimeoutExpired as exc:
            err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
            return argv, None, err, out
        return argv, res.returncode, res.stderr, out

    try:
        with ThreadPoolExecutor(max_workers=4) as pool:
            futures = {r: pool.submit(run, i, r) for i, r in enumerate(ROWS)}
            yield {r: f.result() for r, f in futures.items()}
    finally:
        udp.close()
        tcp.close()
        closed.close()
        (tmp / "secret.toml").chmod(0o600)


@pytest.mark.parametrize("r", ROWS, ids=[" ".join(r.argv) for r in ROWS])
def test_bad_input_fails_in_one_line_before_any_work(r: Row, results: dict[Row, object]) -> None:
    if r.root_skips and IS_ROOT:
        pytest.skip("root reads any file")
    argv, code, err, out = results[r]  # type: ignore[misc]
    assert code is not None, f"muav {' '.join(argv)} hung for {TIMEOUT_S} s: {err[-500:]}"
    assert "Traceback" not in err, err
    lines = err.splitlines()
    cmd = _command(r)
    prefix = f"muav {cmd}: error: " if cmd else "muav: error: "
    assert code == 2 and len(lines) == 1, f"status {code}, stderr {err!r}"
    assert lines[0].startswith(prefix), lines[0]
    assert r.names in lines[0], f"{lines[0]!r} does not name {r.names}"
    assert not Path(out).exists(), f"{out} written though the input was refused"


def test_a_port_in_use_is_named_with_its_url(results: dict[Row, object]) -> None:
    """The message says which URL and that its port is taken (not a later OSError)."""
    busy = [r for r in ROWS if "{udp_busy}" in " ".join(r.argv) or "{tcp_busy}" in " ".join(r.argv)]
    assert len(busy) >= 4
    for r in busy:
        argv, code, err, _ = results[r]  # type: ignore[misc]
        url = next(a for a in argv if a.startswith(("udpin:", "tcpin:")))
        assert url in err and "in use" in err, err
