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


def test_a_figure_built_ahead_draws_the_same_png(tmp_path):
    """report_figure() (what the report worker builds while a run goes on: panels, titles,
    tick objects) filled by plot() gives report.png byte for byte as a figure made at once,
    for a run with and without the rig's filter estimate."""
    from pivotrig.report.plot import plot, report_figure

    n = 2400
    t_us = np.arange(n, dtype=np.int64) * 5000
    t_s = t_us * 1e-6
    rng = np.random.default_rng(3)
    ang = np.cumsum(rng.normal(0.0, 0.01, (n, 4)), axis=0)
    tel = {"t_s": t_s, "setpoint": ang + 0.05, "estimate": ang - 0.02,
           "drive": np.clip(np.sin(t_s)[:, None] * np.ones(4), -1, 1)}
    arrays = {"telemetry": tel, "truth": {"t_s": t_s, "angle": ang},
              "odom": {"x": np.cumsum(np.cos(t_s)) * 1e-3, "y": np.cumsum(np.sin(t_s)) * 1e-3}}
    with_filter = {"t_s": t_s, "raw": ang + rng.normal(0, 0.01, (n, 4)), "rig": ang,
                   "rig_skipped": False}
    for est in ({"t_s": np.zeros(0)}, with_filter):
        a = {**arrays, "estimator": est}
        plot(a, tmp_path / "once.png", "a run")
        plot(a, tmp_path / "ahead.png", "a run", report_figure())
        assert (tmp_path / "once.png").read_bytes() == (tmp_path / "ahead.png").read_bytes()
