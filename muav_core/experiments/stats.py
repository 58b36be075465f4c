"""Failure statistics of the Monte Carlo study: relative excess, classification, Wilson CIs.

All functions are pure. A planner *fails* a run for one cost when its
time-averaged criterion is worse than brute force's by more than a relative
threshold (10%, also 25% and 50%). "Worse" follows the criterion's
sense: higher for the minimised trace and entropy, lower for the maximised
received information.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

FAIL_THRESHOLDS = (0.10, 0.25, 0.50)
"""Relative excesses over brute force that count as a failure."""

Z_95 = 1.959963984540054
"""Two-sided 95% standard-normal quantile."""


def relative_excess(value: ArrayLike, reference: ArrayLike, sense: float) -> NDArray[np.float64]:
    """How much worse ``value`` is than ``reference``, relative to ``|reference|``.

    Parameters
    ----------
    value, reference : array_like
        Time-averaged criteria of the planner under test and of brute force.
    sense : float
        ``+1`` for a minimised criterion, ``-1`` for a maximised one
        (:data:`muav_core.costs.SENSE`).

    Returns
    -------
    ndarray
        ``sense * (value - reference) / |reference|``: positive when worse,
        negative when better than the reference. ``inf`` where the reference is
        zero and the value worse, NaN where either input is NaN.
    """
    v = np.asarray(value, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    diff = sense * (v - r)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = diff / np.abs(r)
    out = np.where((r == 0) & (diff == 0), 0.0, out)
    return np.asarray(out, dtype=np.float64)


def classify(excess: ArrayLike, thresholds: Sequence[float] = FAIL_THRESHOLDS) -> NDArray[np.bool_]:
    """Failure flags, shape ``excess.shape + (len(thresholds),)``.

    A run fails at threshold ``t`` when ``excess > t``; a NaN excess (a planner
    that produced no finite criterion) counts as a failure at every threshold.
    """
    e = np.asarray(excess, dtype=np.float64)[..., None]
    t = np.asarray(thresholds, dtype=np.float64)
    return np.asarray(np.isnan(e) | (e > t), dtype=np.bool_)


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score confidence interval of a binomial proportion.

    Parameters
    ----------
    successes : int
        Number of events (here: failures), ``0 <= successes <= trials``.
    trials : int
        Number of trials, ``> 0``.
    z : float
        Standard-normal quantile (default: 95% two-sided).

    Returns
    -------
    low, high : float
        Bounds in [0, 1]; ``low = 0`` when ``successes = 0`` and ``high = 1``
        when ``successes = trials``.
    """
    if trials <= 0:
        raise ValueError("trials must be positive")
    if not 0 <= successes <= trials:
        raise ValueError("successes must be in [0, trials]")
    n = float(trials)
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n)
    half = z / (1.0 + z2 / n) * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high
