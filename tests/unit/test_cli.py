"""The muav entry point: every command is owned by exactly the module that registers it."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys

import pytest

from muav_core import cli


def _commands_of(module_name: str) -> set[str]:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    importlib.import_module(module_name).register(sub)
    return set(sub.choices)


def test_owner_table_matches_registration():
    seen: dict[str, str] = {}
    for name in cli.COMMAND_MODULES:
        for command in _commands_of(name):
            assert command not in seen, f"{command} registered by {seen.get(command)} and {name}"
            seen[command] = name
    assert seen == cli.COMMAND_OWNERS


@pytest.mark.parametrize("command", sorted(cli.COMMAND_OWNERS))
def test_each_command_parses_help_alone(command, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([command, "--help"])
    assert exc.value.code == 0
    assert command in capsys.readouterr().out


def test_vehicles_does_not_import_the_estimator():
    code = (
        "import sys; from muav_core import cli; cli.build_parser('vehicles'); "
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
        "from ground_station.cli import share_one_cpu\n"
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
