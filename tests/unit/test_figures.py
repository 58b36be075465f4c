"""The figures read at a glance: units, which way is better, axes that show the data.

The axis decisions (:mod:`muav_core.plotting`) are tested as pure functions; the
figures of ``muav simulate``/``demo``/``gcs``, ``muav paper`` and ``muav montecarlo``
are built unsaved from a few 5 s closed loops and inspected (about 5 s in all).
"""

from __future__ import annotations

import math
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from muav_core import plotting  # noqa: E402

# --------------------------------------------------------------------------- axis decisions


def test_a_spike_is_clipped_and_counted() -> None:
    rng = np.random.default_rng(1)
    y = rng.normal(0.0, 1.0, 300)
    y[150] = 1000.0
    r = plotting.axis_range(y)
    assert (r.n_above, r.n_below) == (1, 0)
    assert r.hi < 100.0  # the spike no longer sets the scale
    rest = np.delete(y, 150)
    assert r.lo <= rest.min() and r.hi >= rest.max()  # everything else is shown


def test_a_smooth_series_is_shown_whole() -> None:
    y = np.linspace(-3.0, 40.0, 500)
    r = plotting.axis_range(y)
    assert r.n_clipped == 0 and not r.log
    assert r.lo < -3.0 and r.hi > 40.0


def test_a_sustained_excursion_is_not_a_spike() -> None:
    # 10% of the steps far off the rest: real behaviour, not an outlier to hide.
    y = np.r_[np.zeros(270), np.full(30, -50.0)]
    assert plotting.axis_range(y).n_clipped == 0


def test_data_spanning_decades_get_a_log_axis() -> None:
    decay = 2e4 * np.exp(-np.arange(300) / 20.0) + 12.0  # a covariance trace settling
    assert plotting.spans_decades(decay)
    r = plotting.axis_range(decay)
    assert r.log and r.n_clipped == 0 and r.lo < 12.0 and r.hi > 2e4
    assert not plotting.spans_decades(np.linspace(13.0, 30.0, 50))
    assert not plotting.spans_decades(np.array([-1.0, 10.0, 1e4]))  # not all positive
    assert not plotting.spans_decades([np.array([1.0, 2.0]), np.array([3.0])])


def test_a_log_axis_clips_in_decades() -> None:
    y = np.geomspace(100.0, 10.0, 200)
    y[100] = 1e9
    r = plotting.axis_range(y)
    assert r.log and r.n_above == 1 and r.hi < 1e6 and r.lo < 10.0


def test_range_includes_requested_values_and_counts_infinities() -> None:
    r = plotting.axis_range(np.array([5.0, 6.0, 7.0]), include=(0.0,))
    assert r.lo < 0.0 < r.hi
    y = np.array([1.0, 2.0, np.inf, np.nan, 3.0, -np.inf])
    r = plotting.axis_range(y, reach=math.inf)
    assert (r.n_above, r.n_below) == (1, 1)  # NaN is not drawn, so never clipped
    assert r.lo <= 1.0 and r.hi >= 3.0


def test_several_series_share_one_range() -> None:
    r = plotting.axis_range([np.zeros(100), np.r_[np.zeros(99), 500.0]])
    assert r.n_above == 1
    assert r.counted(np.zeros(100)).n_clipped == 0  # the same limits, another panel's count


def test_a_short_series_still_clips_its_one_spike() -> None:
    y = np.array([0.1, 0.3, 0.2, 400.0, 0.25, 0.15, 0.0, 0.2])
    r = plotting.axis_range(y)
    assert r.n_above == 1 and r.hi < 10.0
    assert plotting.axis_range(np.array([0.1, 0.3, 0.2, 0.5, 0.25])).n_clipped == 0


def test_flat_and_empty_series_get_a_usable_range() -> None:
    for y in (np.full(50, 7.0), np.zeros(50), np.array([np.nan])):
        r = plotting.axis_range(y)
        assert r.hi > r.lo and r.n_clipped == 0


def test_clipped_note() -> None:
    assert plotting.clipped_note(0) == ""
    assert plotting.clipped_note(1).startswith("1 point clipped")
    assert plotting.clipped_note(3, "runs").startswith("3 runs clipped")


def _texts(fig: Any) -> str:
    parts = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        parts += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
        parts += [t.get_text() for t in ax.texts]
        if hasattr(ax, "get_zlabel"):
            parts.append(ax.get_zlabel())
    return "\n".join(parts)


def test_draw_range_marks_the_clipped_point_at_the_edge() -> None:
    t = np.arange(100.0)
    y = np.sin(t / 10.0)
    y[40] = -500.0
    fig, ax = plt.subplots()
    ax.plot(t, y)
    r = plotting.axis_range(y)
    plotting.draw_range(ax, r, [(t, y, "C0")])
    assert ax.get_ylim() == pytest.approx((r.lo, r.hi))
    marks = [ln for ln in ax.lines if ln.get_marker() == "v"]
    assert len(marks) == 1
    assert list(marks[0].get_xdata()) == [40.0] and list(marks[0].get_ydata()) == [r.lo]
    assert "1 point clipped" in _texts(fig)
    plt.close(fig)
