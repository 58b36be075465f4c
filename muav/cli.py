"""The one ``muav`` entry point: each command's module registers its own subcommands.

A subcommand module exposes ``register(subparsers)``, adding parsers whose
``func`` default takes the parsed namespace and returns an exit code. This module
sits in the top package, so it imports the three packages below it plainly.

Only the module that owns the invoked command is imported (``COMMAND_OWNERS``),
so ``muav vehicles`` does not pay for the ground station's imports; ``muav``
alone or ``muav --help`` imports them all to list every command.
"""

from __future__ import annotations

import argparse
import difflib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from muav_core.cliargs import ArgError, Parser
from muav_core.config import ConfigError


def _register_core(sub: Any) -> None:
    from muav_core import commands

    commands.register(sub)


def _register_experiments(sub: Any) -> None:
    from muav_core import experiments

    experiments.register(sub)


def _register_vehicles(sub: Any) -> None:
    from sim_vehicles import cli

    cli.register(sub)


def _register_sitl(sub: Any) -> None:
    from muav import sitl

    sitl.register(sub)


def _register_gcs(sub: Any) -> None:
    from ground_station import cli

    cli.register_gcs(sub)


def _register_replay(sub: Any) -> None:
    from ground_station import cli

    cli.register_replay(sub)


def _register_demo(sub: Any) -> None:
    from muav import demo

    demo.register(sub)


# Each registrar imports its module inside the function, so that a command pays only
# for its own module's imports; the order is the order of ``muav --help``.
COMMAND_MODULES: tuple[Callable[[Any], None], ...] = (
    _register_core,
    _register_experiments,
    _register_vehicles,
    _register_sitl,
    _register_gcs,
    _register_demo,
    _register_replay,
)


COMMAND_OWNERS: dict[str, Callable[[Any], None]] = {
    "simulate": _register_core,
    "bench": _register_core,
    "tracks": _register_core,
    "paper": _register_experiments,
    "montecarlo": _register_experiments,
    "vehicles": _register_vehicles,
    "radar": _register_vehicles,
    "sitl": _register_sitl,
    "gcs": _register_gcs,
    "demo": _register_demo,
    "replay": _register_replay,
}
"""Which registrar adds each command; a command not listed here makes every one run."""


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
    for register in (owner,) if owner else COMMAND_MODULES:
        register(sub)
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


def _subparser(parser: argparse.ArgumentParser, command: str | None) -> argparse.ArgumentParser:
    """The parser of ``command`` (its errors carry its name), else ``parser`` itself."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and command in action.choices:
            sub: argparse.ArgumentParser = action.choices[command]
            return sub
    return parser


def unrecognized(parser: argparse.ArgumentParser, extra: Sequence[str]) -> str:
    """``unrecognized arguments: ...``, with the closest option of ``parser`` for each."""
    options = [o for a in parser._actions for o in a.option_strings if o.startswith("--")]
    hints = []
    for word in extra:
        if not word.startswith("-"):
            continue
        close = difflib.get_close_matches(word.split("=", 1)[0], options, n=1, cutoff=0.6)
        if close:
            hints.append(f"{word.split('=', 1)[0]}: did you mean {close[0]}?")
    said = f"unrecognized arguments: {' '.join(extra)}"
    return f"{said} ({'; '.join(hints)})" if hints else said


def interrupted(command: str, out: object, since: float) -> str:
    """What an interrupted in-process command kept: the files it wrote into ``out``.

    Files older than the command's start (``since``, a ``time.time()``) were left by
    an earlier run and are not counted as kept.
    """
    if not isinstance(out, Path) or not out.is_dir():
        return f"muav {command}: interrupted; nothing written"
    kept = sorted(str(p.relative_to(out)) for p in out.rglob("*")
                  if p.is_file() and p.stat().st_mtime >= since)  # fmt: skip
    if not kept:
        return f"muav {command}: interrupted; nothing written to {out}/"
    shown = ", ".join(kept[:8]) + (f" and {len(kept) - 8} more" if len(kept) > 8 else "")
    return f"muav {command}: interrupted; kept in {out}/: {shown}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``muav ARGV``; returns the exit status (README, "Errors and exit codes")."""
    # One BLAS thread unless the user says otherwise: muav's matrices are 4x4 to 2N x 2N, and
    # a BLAS thread pool only contends with the planner, the fleet and the other workers
    # (2-3x slower brute force measured on 2 cores). Effective because numpy loads later.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _stop_signals_interrupt()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv else None)
    args, extra = parser.parse_known_args(argv)
    if extra:
        # Reported by the command's own parser, so that the line names the command.
        sub = _subparser(parser, getattr(args, "command", None))
        sub.error(unrecognized(sub, extra))
    args.argv = argv  # a command that re-runs itself (in a network namespace) needs them
    if not getattr(args, "func", None):
        # No command: the usage and the command list are the answer, on stderr (status 2).
        parser.print_help(sys.stderr)
        return 2
    since = time.time()
    try:
        code: int = args.func(args)
    except (ConfigError, ArgError) as exc:
        print(f"muav {args.command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        sys.stdout.flush()
        print(interrupted(args.command, getattr(args, "out", None), since), file=sys.stderr,
              flush=True)  # fmt: skip
        return 130
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
