"""The one ``muav`` entry point. Each package registers its own subcommands.

A subcommand module exposes ``register(subparsers)``, adding parsers whose
``func`` default takes the parsed namespace and returns an exit code. Modules
are imported by name so that ``muav_core`` itself never depends on the ground
station or the aircraft; a package that is absent simply adds no commands.

Only the module that owns the invoked command is imported (``COMMAND_OWNERS``),
so ``muav vehicles`` does not pay for the ground station's imports; ``muav``
alone or ``muav --help`` imports them all to list every command.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from collections.abc import Sequence

from muav_core.cliargs import ArgError, Parser
from muav_core.config import ConfigError

COMMAND_MODULES = (
    "muav_core.commands",
    "muav_core.experiments",
    "sim_vehicles.cli",
    "sim_vehicles.sitl",
    "ground_station.cli",
)


COMMAND_OWNERS = {
    "simulate": "muav_core.commands",
    "bench": "muav_core.commands",
    "tracks": "muav_core.commands",
    "paper": "muav_core.experiments",
    "montecarlo": "muav_core.experiments",
    "vehicles": "sim_vehicles.cli",
    "radar": "sim_vehicles.cli",
    "sitl": "sim_vehicles.sitl",
    "gcs": "ground_station.cli",
    "demo": "ground_station.cli",
    "replay": "ground_station.cli",
}
"""Which module registers each command; a command not listed here makes every module load."""


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``muav`` parser; with ``command``, only the module that owns it is imported."""
    parser = Parser(
        prog="muav",
        description="Cooperative bistatic tracking by a team of MUAVs. Run 'muav COMMAND "
        "--help' for a command's options; a bad argument ends the command with one "
        "'muav COMMAND: error: ...' line and status 2 before it does any work.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    owner = COMMAND_OWNERS.get(command) if command else None
    for name in (owner,) if owner else COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def _stop_signals_interrupt() -> None:
    """SIGTERM and SIGHUP end a command exactly as Ctrl-C does (outputs written).

    ``kill``, ``timeout``, ``docker stop`` and a closed terminal send these; Python's
    default for them is to die at once, leaving only what was already flushed.
    Commands with a stop event of their own (the fleet, the payload) replace these.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            signal.signal(sig, signal.default_int_handler)


def main(argv: Sequence[str] | None = None) -> int:
    # One BLAS thread unless the user says otherwise: muav's matrices are 4x4 to 2N x 2N, and
    # a BLAS thread pool only contends with the planner, the fleet and the other workers
    # (2-3x slower brute force measured on 2 cores). Effective because numpy loads later.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _stop_signals_interrupt()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    args.argv = argv  # a command that re-runs itself (in a network namespace) needs them
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        code: int = args.func(args)
    except (ConfigError, ArgError) as exc:
        print(f"muav {args.command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
