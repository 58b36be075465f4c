"""``muav paper`` and ``muav montecarlo``: reproducing the paper and sweeping at scale.

Registered with the CLI dispatcher through :func:`register`. The heavy modules
(:mod:`.paper`, :mod:`.montecarlo`) are imported when a command runs, so that
``muav --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    """Add the ``paper`` and ``montecarlo`` subcommands."""
    p = sub.add_parser("paper", help="reproduce the paper's figures 2-6 and its table")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument(
        "--duration", type=float, default=None, help="seconds per run (default: the paper's 900)"
    )
    p.add_argument("--seed", type=int, default=None, help="default: the scenario's seed")
    p.set_defaults(func=_run_paper)

    m = sub.add_parser(
        "montecarlo", help="random scenarios: ML and guarded against brute force, failure rates"
    )
    m.add_argument("--runs", type=int, default=200)
    m.add_argument("--duration", type=float, default=300.0, help="seconds per run")
    m.add_argument("--seed", type=int, default=0, help="master seed: results depend on it only")
    eng = m.add_mutually_exclusive_group()
    eng.add_argument(
        "--workers", type=int, default=None, help="local processes (default: CPU count)"
    )
    eng.add_argument("--dask", metavar="ADDRESS", default=None, help="Dask scheduler address")
    m.add_argument("--out", required=True, type=Path, help="output directory")
    m.add_argument(
        "--brute-grid-deg",
        type=float,
        default=1.0,
        help="grid step of the brute-force reference (default 1; the report states it)",
    )
    m.add_argument(
        "--check-grid-deg",
        type=float,
        default=None,
        metavar="G",
        help="also fly brute force on a G degree grid, judged like ml and guarded: how much "
        "of a failure rate the criterion's own sensitivity makes",
    )
    m.add_argument(
        "--check-offset-deg",
        type=float,
        default=0.0,
        metavar="O",
        help="start the check grid at heading O (default 0): with G = 1 and O = 0.5, brute "
        "force of the reference's own resolution",
    )
    m.add_argument(
        "--filter-iterations",
        type=int,
        default=1,
        metavar="K",
        help="measurement-update linearisations of the tracker: 1 (default) is the paper's "
        "EKF, more the iterated EKF",
    )
    m.add_argument(
        "--regret",
        action="store_true",
        help="also plan brute force at every decision of ml and guarded (and the check) and "
        "report each run's one-step regret: what a planner controls (about 1.7x the time)",
    )
    m.add_argument("--no-progress", action="store_true", help="no progress bar")
    m.add_argument(
        "--diagnose",
        action="store_true",
        help="replay failing runs and report their one-step regret against brute force",
    )
    m.set_defaults(func=_run_montecarlo)


def _run_paper(args: argparse.Namespace) -> int:
    from muav_core.experiments import paper

    return paper.run_paper_cli(args)


def _run_montecarlo(args: argparse.Namespace) -> int:
    from muav_core.experiments import montecarlo

    return montecarlo.run_montecarlo_cli(args)
