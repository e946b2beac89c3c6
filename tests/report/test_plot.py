"""report.png's lines: drawn from every sample, or from a bounded envelope when long."""

from __future__ import annotations

import numpy as np


def test_plot_envelope_keeps_short_lines_and_bounds_long_ones():
    """report.png draws a line from every sample up to MAX_LINE_POINTS (the shipped runs'
    plots are unchanged); a longer one from its min/max envelope, bounded in size, with
    every extreme, the ends and the gaps (NaN) kept."""
    from pivotrig.report.plot import envelope

    t = np.arange(1000) * 0.005
    y = np.sin(t)
    tt, yy = envelope(t, y, 1000)
    assert tt is t and yy is y
    n = 180_001
    t = np.arange(n) * 0.005
    y = np.sin(t) + 0.001 * np.cos(37 * t)
    y[5000:5100] = np.nan
    y[123_456] = 9.0
    y[99_999] = -7.0
    tt, yy = envelope(t, y, 40_000)
    assert len(tt) <= 40_002 and np.all(np.diff(tt) > 0)
    assert tt[0] == t[0] and tt[-1] == t[-1]
    assert 9.0 in yy and -7.0 in yy
    assert np.nanmax(yy) == np.nanmax(y) and np.nanmin(yy) == np.nanmin(y)
    assert np.isnan(yy).any()  # the gap stays a gap
