"""The one ``muav`` entry point. Each package registers its own subcommands.

A subcommand module exposes ``register(subparsers)``, adding parsers whose
``func`` default takes the parsed namespace and returns an exit code. Modules
are imported by name so that ``muav_core`` itself never depends on the ground
station or the aircraft; a package that is absent simply adds no commands.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from muav_core.config import ConfigError

COMMAND_MODULES = (
    "muav_core.commands",
    "muav_core.experiments",
    "sim_vehicles.cli",
    "ground_station.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="muav", description="Cooperative bistatic tracking by a team of MUAVs."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        code: int = args.func(args)
    except ConfigError as exc:
        print(f"muav {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
