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


def _whole_envelope(t, y, runs):
    """The envelope worked out over the whole line at once (session 6's code, plus each
    gap's first NaN)."""
    n = len(y)
    size = -(-n // runs)
    rows = -(-n // size)
    vals = np.asarray(y, dtype=float)
    lo = np.full(rows * size, np.inf)
    hi = np.full(rows * size, -np.inf)
    lo[:n] = np.where(np.isnan(vals), np.inf, vals)
    hi[:n] = np.where(np.isnan(vals), -np.inf, vals)
    base = np.arange(rows) * size
    i_lo = base + np.argmin(lo.reshape(rows, size), axis=1)
    i_hi = base + np.argmax(hi.reshape(rows, size), axis=1)
    gaps = np.zeros(rows * size, dtype=bool)
    gaps[:n] = np.isnan(vals)
    has = gaps.reshape(rows, size).any(axis=1)
    i_gap = (base + np.argmax(gaps.reshape(rows, size), axis=1))[has]
    keep = np.unique(np.concatenate(([0, n - 1], np.minimum(i_lo, n - 1),
                                     np.minimum(i_hi, n - 1), i_gap)))
    return t[keep], y[keep]


def test_envelope_in_blocks_equals_the_whole_line_one():
    """Worked out a block of runs at a time, with the degrees taken per block, the
    envelope keeps exactly the samples the whole-line computation keeps."""
    from pivotrig.report.plot import envelope

    rng = np.random.default_rng(3)
    for n, runs in ((180_001, 2048), (180_001, 20_000), (1_440_017, 2048), (40_001, 7)):
        t = np.arange(n) * 0.005
        y = np.cumsum(rng.normal(0.0, 0.01, n))
        y[n // 3:n // 3 + 4000] = np.nan  # a gap longer than a run
        y[n // 2:n // 2 + 3] = np.nan  # and one shorter
        tt, yy = envelope(t, y, 40_000, f=np.degrees, runs=runs)
        rt, ry = _whole_envelope(t, np.degrees(y), runs)
        assert np.array_equal(tt, rt) and np.array_equal(yy, ry, equal_nan=True)
        assert len(tt) <= 3 * runs + 2  # lowest, highest, first NaN per run


def test_plot_memory_does_not_grow_with_the_run(tmp_path):
    """report.png's data preparation and figure for a 20-minute run take about what a
    5-minute one takes (tracemalloc peak above what the arrays hold): every line is cut to
    a bounded envelope, worked out in blocks."""
    import tracemalloc

    from pivotrig.report.plot import plot

    def arrays(minutes: int) -> dict:
        n_truth, n_tel = minutes * 60 * 200, minutes * 60 * 50
        t = np.arange(n_truth) * 0.005
        ang = np.sin(np.outer(t, [1.0, 1.1, 1.2, 1.3]) * 0.3)
        tt = t[::4]
        tel = {"t_s": tt, "setpoint": ang[::4] + 0.01, "estimate": ang[::4] - 0.01,
               "drive": np.cos(ang[::4]), "pot_counts": np.full((n_tel, 4), 512),
               "steer": np.zeros((n_tel, 4))}
        est = {"t_s": tt, "raw": ang[::4] * 1.01, "raw_valid": np.ones((n_tel, 4), bool),
               "rig": ang[::4] * 0.99, "rig_rejects": np.zeros(4, dtype=np.int64),
               "rig_skipped": np.array(False)}
        odom = {"t_s": tt, "x": np.cos(tt * 0.1), "y": np.sin(tt * 0.1)}
        return {"telemetry": tel, "truth": {"t_s": t, "angle": ang}, "odom": odom,
                "estimator": est}

    peaks = []
    for minutes in (5, 20):
        a = arrays(minutes)
        tracemalloc.start()
        try:
            plot(a, tmp_path / f"{minutes}.png", f"{minutes} min")
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
        del a
    assert peaks[1] <= 1.25 * peaks[0], peaks
