"""Axis decisions for muav's figures: log or linear, and a range one spike cannot flatten.

The decisions are pure functions of the plotted values (:func:`spans_decades`,
:func:`axis_range`); :func:`draw_range` applies one to a matplotlib ``Axes``
and marks what it clipped: a triangle at the edge for every point outside the
range (``^`` above, ``v`` below, at the point's abscissa) and a note
"N points clipped" in the panel's corner. Only :func:`draw_range` imports
matplotlib (its tick formatters); it takes the ``Axes`` the caller made.

The robust range is the central ``1 - 2 q`` quantile band of the finite values
(``q = ROBUST_QUANTILE``, or more in a short series so that the band leaves out
at least the extreme value on each side) widened by ``ROBUST_REACH`` times its
width on each side, cut to the data and widened by ``MARGIN``; on a log axis the same is done
on ``log10`` of the values. A series that never leaves that band is shown
whole; a point beyond it (a spike) is clipped and counted, and so is every
``+-inf`` (and, on a log axis, every value <= 0).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

LOG_MIN_DECADES = 1.0
"""Positive data spanning at least this many decades (max / min >= 10) get a log axis."""
ROBUST_QUANTILE = 0.02
ROBUST_REACH = 3.0
MARGIN = 0.05


@dataclass(frozen=True)
class AxisRange:
    """Limits and scale of one axis, and how many values fall outside them.

    ``lo, hi`` are in data units (not log10) and include the margin.
    """

    lo: float
    hi: float
    log: bool
    n_below: int
    n_above: int

    @property
    def n_clipped(self) -> int:
        return self.n_below + self.n_above

    def below(self, values: ArrayLike) -> NDArray[np.bool_]:
        """Where ``values`` lie under the range (NaN is never clipped: it is not drawn)."""
        v = np.asarray(values, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            out = (v < self.lo) | ((v <= 0.0) if self.log else np.zeros(v.shape, bool))
        return np.asarray(out & ~np.isnan(v))

    def above(self, values: ArrayLike) -> NDArray[np.bool_]:
        """Where ``values`` lie over the range."""
        v = np.asarray(values, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return np.asarray(v > self.hi)

    def counted(self, values: ArrayLike | Iterable[ArrayLike]) -> AxisRange:
        """The same limits, counting ``values`` (e.g. one panel of a shared axis)."""
        v = _pool(values)
        return replace(
            self,
            n_below=int(np.count_nonzero(self.below(v))),
            n_above=int(np.count_nonzero(self.above(v))),
        )


def _pool(values: ArrayLike | Iterable[ArrayLike]) -> F64:
    """All values of one array or of several series, flattened."""
    if isinstance(values, np.ndarray) or not isinstance(values, Iterable):
        return np.asarray(values, dtype=np.float64).ravel()
    parts = [np.asarray(v, dtype=np.float64).ravel() for v in values]
    return np.concatenate(parts) if parts else np.empty(0)


def spans_decades(
    values: ArrayLike | Iterable[ArrayLike], min_decades: float = LOG_MIN_DECADES
) -> bool:
    """True where the finite values are all positive and ``log10(max / min) >= min_decades``.

    Such data read on a log axis: on a linear one everything under a tenth of the
    peak is squeezed into the bottom tenth of the panel.
    """
    v = _pool(values)
    v = v[np.isfinite(v)]
    if v.size == 0 or v.min() <= 0.0:
        return False
    return bool(math.log10(v.max() / v.min()) >= min_decades)


def axis_range(
    values: ArrayLike | Iterable[ArrayLike],
    log: bool | None = None,
    include: Sequence[float] = (),
    quantile: float = ROBUST_QUANTILE,
    reach: float = ROBUST_REACH,
    margin: float = MARGIN,
) -> AxisRange:
    """The axis to show ``values`` on (module docstring).

    Parameters
    ----------
    values : array_like or iterable of array_like
        Every series the axis carries (pooled); NaN is ignored.
    log : bool, optional
        Force the scale; default :func:`spans_decades`.
    include : sequence of float
        Values the range must contain (e.g. 0 for a difference).
    quantile, reach, margin : float
        The robust band (module docstring); ``reach = inf`` clips only infinities.

    Returns
    -------
    AxisRange
    """
    v = _pool(values)
    v = v[~np.isnan(v)]
    use_log = spans_decades(v) if log is None else log
    ok = np.isfinite(v) & ((v > 0.0) if use_log else True)
    inc = np.asarray([x for x in include if math.isfinite(x) and (x > 0 or not use_log)])
    u = v[ok]
    if use_log:
        u, inc = np.log10(u), np.log10(inc)
    if u.size == 0 and inc.size == 0:
        lo, hi = (0.0, 1.0)
    elif u.size == 0:
        lo, hi = float(inc.min()), float(inc.max())
    else:
        # At least the extreme value on each side is left out of the band, so that
        # one spike in a short series cannot set the band it is judged against.
        q = max(quantile, 1.0 / (u.size - 1)) if u.size >= 5 else 0.0
        q_lo, q_hi = (float(x) for x in np.quantile(u, [q, 1.0 - q]))
        width = q_hi - q_lo
        if width <= 0.0:  # a flat series: its scale is its own size
            width = 0.1 * max(abs(q_lo), abs(q_hi)) or 1.0
        reach_w = reach * width if math.isfinite(reach) else math.inf
        lo = max(float(u.min()), q_lo - reach_w)
        hi = min(float(u.max()), q_hi + reach_w)
        if inc.size:
            lo, hi = min(lo, float(inc.min())), max(hi, float(inc.max()))
    pad = margin * (hi - lo) if hi > lo else (0.1 * abs(hi) or 1.0)
    lo, hi = lo - pad, hi + pad
    if use_log:
        lo, hi = 10.0**lo, 10.0**hi
    return AxisRange(lo=lo, hi=hi, log=use_log, n_below=0, n_above=0).counted(v)


def _two_and_five(v: float, _pos: int | None = None) -> str:
    """Minor log tick label: ``v`` where its mantissa is 2 or 5, else ''."""
    if v <= 0.0:
        return ""
    mantissa = v / 10.0 ** math.floor(math.log10(v) + 1e-9)
    return f"{v:g}" if round(mantissa, 6) in (2.0, 5.0) else ""


def clipped_note(n_clipped: int, what: str = "points") -> str:
    """The panel note for ``n_clipped`` values drawn at the edge ('' for none)."""
    if n_clipped == 0:
        return ""
    noun = what[:-1] if n_clipped == 1 and what.endswith("s") else what
    return f"{n_clipped} {noun} clipped (triangles at the edge)"


def draw_range(
    ax: Any,
    rng: AxisRange,
    series: Sequence[tuple[ArrayLike, ArrayLike, Any]],
    axis: str = "y",
    what: str = "points",
) -> None:
    """Apply ``rng`` to ``ax`` and mark each clipped point of ``series``.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    rng : AxisRange
        From :func:`axis_range` over the same series.
    series : sequence of (position, value, color)
        ``position`` is the other coordinate of each value (t for a time series).
    axis : {"y", "x"}
        The axis ``rng`` is for.
    what : str
        Plural noun for the note.
    """
    if axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y', not {axis!r}")
    if rng.log:
        from matplotlib.ticker import FuncFormatter, NullFormatter

        (ax.set_yscale if axis == "y" else ax.set_xscale)("log")
        target = ax.yaxis if axis == "y" else ax.xaxis
        target.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        # With few decades the powers of ten alone are too sparse: label 2 and 5 x 10^k too.
        if math.log10(rng.hi / rng.lo) < 2.5:
            target.set_minor_formatter(FuncFormatter(_two_and_five))
        else:
            target.set_minor_formatter(NullFormatter())
    (ax.set_ylim if axis == "y" else ax.set_xlim)(rng.lo, rng.hi)
    up, down = ("^", "v") if axis == "y" else (">", "<")
    for pos, val, color in series:
        p = np.asarray(pos, dtype=np.float64)
        y = np.asarray(val, dtype=np.float64)
        for mask, edge, marker in ((rng.above(y), rng.hi, up), (rng.below(y), rng.lo, down)):
            if not mask.any():
                continue
            edge_v = np.full(int(mask.sum()), edge)
            xy = (p[mask], edge_v) if axis == "y" else (edge_v, p[mask])
            ax.plot(*xy, linestyle="none", marker=marker, ms=7, color=color, clip_on=False)
    note = clipped_note(rng.n_clipped, what)
    if note:
        ax.text(
            0.99,
            0.97,
            note,
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=8,
            bbox={"boxstyle": "round", "fc": "white", "ec": "0.6", "alpha": 0.9},
        )
