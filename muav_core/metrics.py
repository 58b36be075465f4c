"""Flight-quality figures of a run: heading-command reversals and late tracking error.

Both read what ``steps.csv`` holds (:func:`muav_core.report.read_steps`), so a
run in process, on the emulated fleet or on ArduPilot SITL is judged the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from muav_core.geometry import wrap_pi

REVERSAL_DEG = 150.0
"""A command this far [deg] from the aircraft's previous command reverses it."""


def count_reversals(commanded_heading_rad: ArrayLike, threshold_deg: float = REVERSAL_DEG) -> int:
    """Consecutive heading commands of one aircraft more than ``threshold_deg`` apart.

    Parameters
    ----------
    commanded_heading_rad : array_like, shape (K,)
        One aircraft's commanded headings, in step order [rad]. NaN (a step the
        aircraft was not planned in) breaks the sequence: the commands either
        side of it are not compared.
    threshold_deg : float
        Angular distance (the short way round) above which a change counts [deg].

    Returns
    -------
    int
        Number of steps whose command differs from the previous one by more than
        ``threshold_deg``.
    """
    c = np.asarray(commanded_heading_rad, dtype=np.float64).reshape(-1)
    if c.size < 2:
        return 0
    d = np.abs(wrap_pi(np.diff(c)))
    # NaN compares false: a gap never counts as a reversal.
    return int(np.count_nonzero(d > math.radians(threshold_deg)))


def reversals_per_aircraft(
    rows: Sequence[dict[str, float]], n_vehicles: int, threshold_deg: float = REVERSAL_DEG
) -> dict[int, int]:
    """:func:`count_reversals` of each ``uavI_cmd_heading_rad`` column of steps.csv rows."""
    return {
        i: count_reversals([r[f"uav{i}_cmd_heading_rad"] for r in rows], threshold_deg)
        for i in range(1, n_vehicles + 1)
    }


def position_rmse_after(rows: Sequence[dict[str, float]], skip_steps: int = 100) -> float:
    """Position RMSE of the estimate against the truth over the steps after ``skip_steps`` [m].

    NaN when the truth is unknown (a run without a simulated target) or no step is left.
    """
    late = rows[skip_steps:]
    if not late:
        return math.nan
    e = np.array(
        [[r["est_north_m"] - r["true_north_m"], r["est_east_m"] - r["true_east_m"]] for r in late]
    )
    if not np.isfinite(e).all():
        return math.nan
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
