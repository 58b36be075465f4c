"""The muav entry point: which module owns each command; its argument checks, help and progress."""

from __future__ import annotations

import argparse
import contextlib
import math
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from muav import cli
from muav_core import cliargs
from muav_core.progress import Progress, format_duration


def _commands_of(register: Callable[[Any], None]) -> list[str]:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    register(sub)
    return list(sub.choices)


def test_owner_table_matches_registration():
    seen: dict[str, Callable[[Any], None]] = {}
    for register in cli.COMMAND_MODULES:
        for command in _commands_of(register):
            assert command not in seen, f"{command} registered twice"
            seen[command] = register
    assert seen == cli.COMMAND_OWNERS


def test_help_lists_the_commands_in_the_readme_order():
    """The registrars' order is the order of ``muav --help`` and of the README's table."""
    listed = [c for r in cli.COMMAND_MODULES for c in _commands_of(r)]
    assert listed == ["simulate", "bench", "tracks", "paper", "montecarlo", "vehicles", "radar",
                      "sitl", "gcs", "demo", "replay"]  # fmt: skip
    assert listed == [c for c in cli.build_parser()._actions[-1].choices]


@pytest.mark.parametrize("command", sorted(cli.COMMAND_OWNERS))
def test_each_command_parses_help_alone(command, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([command, "--help"])
    assert exc.value.code == 0
    assert command in capsys.readouterr().out


def test_vehicles_does_not_import_the_estimator():
    code = (
        "import sys; from muav import cli; cli.build_parser('vehicles'); "
        "print('filterpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


def test_share_one_cpu_pins_the_process_and_its_children() -> None:
    # In a child interpreter, so the test runner itself stays free.
    import subprocess
    import sys

    code = (
        "import os, subprocess, sys\n"
        "from muav.demo import share_one_cpu\n"
        "before = len(os.sched_getaffinity(0))\n"
        "cpu = share_one_cpu()\n"
        "child = subprocess.run([sys.executable, '-c', "
        "'import os; print(sorted(os.sched_getaffinity(0)))'], capture_output=True, text=True)\n"
        "print(before, cpu, sorted(os.sched_getaffinity(0)), child.stdout.strip())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split(maxsplit=2)  # fmt: skip
    before, cpu, rest = int(out[0]), out[1], out[2]
    if before < 2:
        assert cpu == "None"  # already on one CPU: nothing to do
        return
    mine, child = rest.split("] ")
    assert mine + "]" == f"[{cpu}]" and child.strip() == f"[{cpu}]"


# --- argument checks, help and progress (muav_core/cliargs.py, muav_core/progress.py) ---


def _all_subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_command_and_option_is_described_with_its_default():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in sub._choices_actions}
    for name, p in _all_subparsers().items():
        assert helps.get(name), f"muav {name} has no one-line help"
        assert p.description, f"muav {name} has no description"
        for a in p._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            what = f"muav {name} {'/'.join(a.option_strings) or a.dest}"
            assert a.help, f"{what} has no help"
            if a.option_strings and a.nargs != 0 and not a.required:
                assert "default" in a.help, f"{what}: its help does not give the default"
            if a.required and a.option_strings:  # a positional is required by its nature
                assert "required" in a.help, f"{what}: its help does not say it is required"


def test_mirror_help_gives_the_target_sysid():
    from ground_station import cli as gcli
    from ground_station.runner import TARGET_SYSID

    assert gcli.TARGET_SYSID_HELP == TARGET_SYSID


def test_a_parse_error_is_one_line_naming_the_argument(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["simulate", "--out", "x", "--duration", "nan"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err == ("muav simulate: error: argument --duration: must be a positive finite "
                   "number, got 'nan'\n")  # fmt: skip


def test_a_check_after_parsing_is_the_same_one_line(capsys, tmp_path):
    out = tmp_path / "o"
    assert cli.main(["simulate", "--out", str(out), "--duration", "0.5"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("muav simulate: error: argument --duration: 0.5 s is shorter")
    assert err.count("\n") == 1 and not out.exists()


@pytest.mark.parametrize("text", ["0", "-1", "nan", "inf", "-inf", "x", ""])
def test_positive_float_refuses(text):
    with pytest.raises(argparse.ArgumentTypeError):
        cliargs.positive_float(text)


def test_positive_or_inf_takes_inf_as_no_limit_but_not_nan():
    assert cliargs.positive_or_inf("inf") == math.inf
    assert cliargs.positive_or_inf("2.5") == 2.5
    for bad in ("nan", "0", "-inf"):
        with pytest.raises(argparse.ArgumentTypeError):
            cliargs.positive_or_inf(bad)


def test_int_checks():
    assert cliargs.port("14550") == 14550 and cliargs.non_negative_int("0") == 0
    for check, bad in ((cliargs.port, "0"), (cliargs.port, "65536"), (cliargs.positive_int, "0"),
                       (cliargs.non_negative_int, "-1"), (cliargs.non_negative_int, "1.5")):
        with pytest.raises(argparse.ArgumentTypeError):
            check(bad)


def test_output_paths_follow_one_rule(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    # Missing folders are fine (created when written), for a directory and a file alike.
    deep = tmp_path / "a" / "b"
    assert cliargs.output_dir(str(deep)) == deep and not deep.exists()
    tlog = cliargs.output_file(str(deep / "x.tlog"))
    assert cliargs.make_parent(tlog, "--tlog") == tlog and deep.is_dir()
    # Refused up front: a file as a directory, a directory as a file, a file as a parent.
    for check, bad, says in (
        (cliargs.output_dir, afile, "exists and is not a directory"),
        (cliargs.output_file, tmp_path, "is a directory"),
        (cliargs.output_file, afile / "x.tlog", "is not a directory"),
        (cliargs.output_dir, afile / "sub", "is not a directory"),
    ):
        with pytest.raises(argparse.ArgumentTypeError, match=says):
            check(str(bad))


def test_input_files(tmp_path):
    (tmp_path / "ok.toml").write_text('name = "x"\n')
    (tmp_path / "latin1.toml").write_bytes(b"caf\xe9")
    assert cliargs.scenario_spec(str(tmp_path / "ok.toml")) == str(tmp_path / "ok.toml")
    assert cliargs.scenario_spec("mc:0:3") == "mc:0:3"  # checked when loaded
    for bad, says in ((tmp_path / "no.toml", "no such file"), (tmp_path, "is a directory"),
                      (tmp_path / "latin1.toml", "not UTF-8")):
        with pytest.raises(argparse.ArgumentTypeError, match=says):
            cliargs.scenario_spec(str(bad))


@contextlib.contextmanager
def _udp_port_with_a_free_neighbour() -> Iterator[tuple[socket.socket, int]]:
    """A UDP socket bound on 127.0.0.1, whose port - 1 nobody holds (other jobs bind ports)."""
    for _ in range(50):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind(("127.0.0.1", port - 1))
            except OSError:
                s.close()
                continue
        with s:
            yield s, port
        return
    raise AssertionError("no UDP port with a free neighbour on 127.0.0.1")


def test_link_urls_use_the_link_parser_and_probe_listening_ports():
    from muav_core.mavlink import links

    assert links.parse_url("udp:127.0.0.1:14550") == ("udpin", "127.0.0.1", 14550)
    assert cliargs.link_url("tcp:no-such-host.invalid:5760")  # tcp waits for a name, by design
    for bad, says in (("ftp:x:1", "unknown scheme"), ("udpout:127.0.0.1:70000", "out of range"),
                      ("udpout:127.0.0.1:0", "listening"), ("udpout:h", "HOST:PORT"),
                      ("serial:/dev/ttyUSB0", "DEVICE:BAUD"), ("mem:", "mem:NAME")):
        with pytest.raises(argparse.ArgumentTypeError, match=says):
            cliargs.link_url(bad)
    with _udp_port_with_a_free_neighbour() as (s, port):
        with pytest.raises(argparse.ArgumentTypeError, match="already in use"):
            cliargs.link_url(f"udpin:127.0.0.1:{port}")
        # The fleet's udpin: aircraft s listens on PORT + s - 1.
        with pytest.raises(cliargs.ArgError, match=f"aircraft 2 listens on port {port}"):
            cliargs.check_listen_ports(f"udpin:127.0.0.1:{port - 1}", [1, 2], "--gcs")
    cliargs.link_url(f"udpin:127.0.0.1:{port}")  # released: free again


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_progress_prints_a_line_every_few_seconds_and_the_last(tmp_path):
    import io

    clock, buf = _Clock(), io.StringIO()
    bar = Progress("muav montecarlo", 200, "runs", every_s=5.0, stream=buf, clock=clock)
    for _ in range(200):
        clock.t += 0.35  # 70 s in all
        bar.step()
    lines = buf.getvalue().splitlines()
    assert 10 <= len(lines) <= 16  # about one per 5 s, not one per run
    assert lines[-1] == "muav montecarlo: 200/200 runs, 1m10s elapsed"
    assert lines[1] == "muav montecarlo: 16/200 runs, 6 s elapsed, about 1m04s left"
    assert Progress("x", 1, "runs", stream=None).step() is None  # silent: no stream


def test_format_duration():
    assert [format_duration(s) for s in (4.2, 70, 3725)] == ["4 s", "1m10s", "1h02m"]


def test_montecarlo_progress_goes_to_stderr_not_stdout(capsys):
    from muav_core.experiments import montecarlo as mc

    tasks = [mc.Task(0, i, 2.0, brute_grid_deg=10.0) for i in range(2)]
    assert len(mc.run_all(tasks, workers=1, show_progress=True)) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.splitlines()[-1].startswith("muav montecarlo: 2/2 runs, ")
