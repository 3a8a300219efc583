"""pendid.plotting.base.envelope: a long trace thinned without losing what a pixel column shows."""

from __future__ import annotations

import numpy as np
import pytest

from pendid.plotting.base import envelope


def _columns_of(x, lo, hi, columns):
    return np.minimum(np.floor((x - lo) / (hi - lo) * columns).astype(int), columns - 1)


def test_each_pixel_column_keeps_its_first_lowest_highest_and_last_sample():
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 10.0, 20_001)
    y = np.cumsum(rng.normal(size=x.size))  # a random walk: every column has its own extremes
    columns = 150
    xe, ye = envelope(x, y, columns)
    assert xe.size <= 4 * columns and np.all(np.diff(xe) > 0)  # thinned, in time order
    kept = np.searchsorted(x, xe)
    np.testing.assert_array_equal(x[kept], xe)
    np.testing.assert_array_equal(y[kept], ye)  # samples of the trace, not new points
    col, col_kept = _columns_of(x, 0.0, 10.0, columns), _columns_of(xe, 0.0, 10.0, columns)
    for c in range(columns):
        full, thin = y[col == c], ye[col_kept == c]
        assert thin.min() == full.min() and thin.max() == full.max()
        assert thin[0] == full[0] and thin[-1] == full[-1]


def test_gaps_stay_gaps_and_a_short_trace_is_left_as_it_is():
    x = np.linspace(0.0, 1.0, 5_000)
    y = np.sin(40 * x)
    y[1000:1200] = np.nan  # a masked stretch
    x[3000] = np.nan  # a split run's gap row
    xe, ye = envelope(x, y, 100)
    gap = ~(np.isfinite(xe) & np.isfinite(ye))
    assert gap.sum() == 2  # one kept sample per stretch of gaps
    finite = ~gap
    assert np.nanmax(ye) == np.nanmax(y) and np.nanmin(ye) == np.nanmin(y)
    assert np.all(np.diff(xe[finite]) > 0)
    # the samples either side of each gap are kept, so the line ends where it ended
    for edge in (999, 1200, 2999, 3001):
        assert x[edge] in xe[finite]
    short = np.arange(400.0)
    xs, ys = envelope(short, short, 100)
    assert xs is not None and xs.size == 400 and np.array_equal(ys, short)


def test_fixed_layout_puts_margins_and_gaps_where_asked_in_inches():
    from pendid.plotting.base import fixed_layout, plt

    fig, axes = plt.subplots(3, 2, figsize=(10.0, 7.0), squeeze=False)
    fixed_layout(fig, left=1.0, right=0.2, bottom=0.6, top=0.7, hspace=0.45, wspace=0.95)
    boxes = [[ax.get_position() for ax in row] for row in axes]  # figure fractions
    assert boxes[0][0].x0 * 10.0 == pytest.approx(1.0) and (1 - boxes[0][1].x1) * 10.0 == pytest.approx(0.2)
    assert boxes[-1][0].y0 * 7.0 == pytest.approx(0.6) and (1 - boxes[0][0].y1) * 7.0 == pytest.approx(0.7)
    assert (boxes[0][0].y0 - boxes[1][0].y1) * 7.0 == pytest.approx(0.45)  # the gap between two rows
    assert (boxes[0][1].x0 - boxes[0][0].x1) * 10.0 == pytest.approx(0.95)  # and between the columns
    plt.close(fig)
