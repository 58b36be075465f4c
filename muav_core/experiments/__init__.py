"""``muav paper`` and ``muav montecarlo``: reproducing the paper and sweeping at scale.

Registered with the CLI dispatcher through :func:`register`. The heavy modules
(:mod:`.paper`, :mod:`.montecarlo`) are imported when a command runs, so that
``muav --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from muav_core.cliargs import (
    default_help,
    finite_float,
    float_in,
    int_in,
    non_negative_int,
    output_dir,
    positive_float,
    positive_int,
)
from muav_core.config import COSTS, PLANNERS


def register(sub: Any) -> None:
    """Add the ``paper`` and ``montecarlo`` subcommands."""
    p = sub.add_parser(
        "paper",
        help="reproduce the paper's figures 2-6 and its table",
        description="Fly the paper's section V scenario under every cost and planner "
        f"({len(COSTS) * len(PLANNERS)} runs), then write report.md, the figures fig2-fig6 and "
        "each run's outputs to --out. Progress (one line per run and per figure) goes to "
        "stderr.",
    )
    p.add_argument("--out", required=True, type=output_dir, metavar="DIR",
                   help="output directory, created if missing (required)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="seconds per run, at least one step (default: the paper's 900)")
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="truth and noise seed (default: the scenario's)")
    p.set_defaults(func=_run_paper)

    m = sub.add_parser(
        "montecarlo",
        help="random scenarios: ML and guarded against brute force, failure rates",
        description="Fly --runs random two-aircraft scenarios (mc:SEED:RUN) with every planner "
        "and cost, judge ml and guarded against brute force, and write report.md, runs.csv, "
        "failure_rates.csv and the figures to --out. Progress goes to stderr every few "
        "seconds.",
    )
    m.add_argument("--runs", type=positive_int, default=200,
                   help=default_help("random scenarios"))
    m.add_argument("--duration", type=positive_float, default=300.0, metavar="S",
                   help=default_help("seconds per run, at least one step"))
    m.add_argument("--seed", type=non_negative_int, default=0,
                   help=default_help("master seed: results depend on it only"))
    eng = m.add_mutually_exclusive_group()
    eng.add_argument("--workers", type=positive_int, default=None,
                     help="local processes (default: the CPU count)")
    eng.add_argument("--dask", metavar="ADDRESS", default=None, type=dask_address,
                     help="Dask scheduler address, e.g. tcp://127.0.0.1:8786; it must answer "
                     "within 10 s (default: none, local processes)")
    m.add_argument("--out", required=True, type=output_dir, metavar="DIR",
                   help="output directory, created if missing (required)")
    m.add_argument("--brute-grid-deg", type=float_in(0.0, 90.0), default=1.0, metavar="G",
                   help=default_help("grid step of the brute-force reference in degrees, in "
                                     "(0, 90]; the report states it"))
    m.add_argument(
        "--check-grid-deg",
        type=float_in(0.0, 90.0),
        default=None,
        metavar="G",
        help="also fly brute force on a G degree grid, judged like ml and guarded: how much "
        "of a failure rate the criterion's own sensitivity makes (default: none)",
    )
    m.add_argument(
        "--check-offset-deg",
        type=finite_float,
        default=0.0,
        metavar="O",
        help="start the check grid at heading O: with G = 1 and O = 0.5, brute force of the "
        "reference's own resolution (default: %(default)s)",
    )
    m.add_argument(
        "--filter-iterations",
        type=int_in(1, 50),
        default=1,
        metavar="K",
        help="measurement-update linearisations of the tracker, 1 to 50: 1 is the paper's "
        "EKF, more the iterated EKF (default: %(default)s)",
    )
    m.add_argument(
        "--regret",
        action="store_true",
        help="also plan brute force at every decision of ml and guarded (and the check) and "
        "report each run's one-step regret: what a planner controls (about 1.7x the time)",
    )
    m.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    m.add_argument(
        "--diagnose",
        action="store_true",
        help="replay failing runs and report their one-step regret against brute force",
    )
    m.set_defaults(func=_run_montecarlo)


def dask_address(text: str) -> str:
    """An address Dask's distributed can connect to, e.g. ``tcp://127.0.0.1:8786``.

    Checked with distributed's own parser (imported only when ``--dask`` is given);
    whether a scheduler answers there is checked before the sweep starts.
    """
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
        from distributed.comm.registry import get_backend
    except ImportError:
        raise argparse.ArgumentTypeError(
            "needs the 'dask' extra: pip install 'muav[dask]'") from None  # fmt: skip
    try:
        scheme, where = parse_address(text)
        get_backend(scheme)
        if scheme in ("tcp", "tls"):
            host, port = parse_host_port(where)
            if not host:
                raise ValueError("no host")
            if not 1 <= int(port) <= 65535:
                raise ValueError(f"port {port} is not in [1, 65535]")
    except (ValueError, TypeError) as exc:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a Dask scheduler address ({exc}); e.g. tcp://127.0.0.1:8786"
        ) from None
    return text


def _run_paper(args: argparse.Namespace) -> int:
    from muav_core.cliargs import check_duration
    from muav_core.config import paper_scenario

    check_duration(args.duration, paper_scenario().dt_s)  # before the engine's imports
    from muav_core.experiments import paper

    code = paper.run_paper_cli(args)
    if code != 0:
        return code
    from pathlib import Path

    from muav_core.commands import missing_outputs, track_lost

    out = Path(args.out)
    for run in sorted((out / "runs").glob("*/summary.json")):
        lost = track_lost(json.loads(run.read_text()))
        if lost is not None:
            return _failed("paper", f"run {run.parent.name}: {lost}")
    missing = missing_outputs(out, ("report.md", *paper.FIGURE_FILES))
    return _failed("paper", "not written: " + ", ".join(missing)) if missing else 0


def _run_montecarlo(args: argparse.Namespace) -> int:
    from muav_core.experiments import montecarlo

    code = montecarlo.run_montecarlo_cli(args)
    if code != 0:
        return code
    import csv
    from pathlib import Path

    from muav_core.commands import missing_outputs

    out = Path(args.out)
    missing = missing_outputs(out, ("report.md", "runs.csv", "failure_rates.csv",
                                    "summary.json", "failures.png"))  # fmt: skip
    if missing:
        return _failed("montecarlo", "not written: " + ", ".join(missing))
    with open(out / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    if rows and all(r.get("errors") for r in rows):
        return _failed("montecarlo", f"every run raised a planner error (first: "
                       f"{rows[0]['errors']})")  # fmt: skip
    return 0


def _failed(cmd: str, why: str) -> int:
    """Print a run's failure as the last stderr line; the exit status 1."""
    import sys

    sys.stdout.flush()
    print(f"muav {cmd}: run failed: {why}", file=sys.stderr, flush=True)
    return 1
