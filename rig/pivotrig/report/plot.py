"""Figures: a run's report.png, a comparison's compare.png and the calibration
history's plot."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from pivotrig.io.calrecord import HistoryRow, OffsetsFileError
from pivotrig.io.record import Arrays
from pivotrig.report.evaluate import estimator_arrays

_PANEL_OF_WHEEL = {3: (0, 0), 4: (0, 1), 2: (1, 0), 1: (1, 1)}  # seen from above, N up
_WHEEL_NAME = {1: "right-rear", 2: "left-rear", 3: "left-front", 4: "right-front"}


# A line of report.png keeps at most this many points: a longer one (a session longer
# than ~200 s at 200 Hz) is drawn from its min/max envelope (envelope()), so the plot's
# memory does not grow with the session. The shipped scenarios and sessions are shorter:
# their plots are drawn from every sample, as before.
MAX_LINE_POINTS = 40_000
REPORT_TICKS = 10  # major ticks made per axis of report_figure() ahead of its data (7-9 drawn)
# An envelope's runs: a time panel of report.png is ~440 pixels wide, so each pixel
# column still gets the lowest and the highest sample of its stretch (~4 runs each).
ENVELOPE_RUNS = 2048
_BLOCK_RUNS = 256  # runs worked out at a time: an envelope's temporaries stay small


def envelope(t: np.ndarray, y: np.ndarray, max_points: int | None = None,
             f: Callable[[np.ndarray], np.ndarray] | None = None,
             runs: int = ENVELOPE_RUNS) -> tuple[np.ndarray, np.ndarray]:
    """(t, f(y)) as they are when short enough (f: an elementwise map, e.g. np.degrees;
    none: y itself), else its min/max envelope: the samples split into ``runs`` runs of
    consecutive ones, each kept as its lowest and its highest sample (in time order),
    plus the first and the last; NaNs count as neither, but a run with a gap (NaN) keeps
    its first NaN too, so that the line still breaks there. The long case reads y a
    block of runs at a time (f applied to that block only), so it needs no copy of the
    whole line. max_points: MAX_LINE_POINTS unless given."""
    n = len(y)
    if n <= (MAX_LINE_POINTS if max_points is None else max_points):
        return t, (y if f is None else f(y))
    size = -(-n // runs)  # samples per run
    keep = [np.array([0, n - 1])]
    for a in range(0, n, size * _BLOCK_RUNS):
        seg = np.asarray(y[a:a + size * _BLOCK_RUNS], dtype=float)
        if f is not None:
            seg = f(seg)
        m = len(seg)
        rows = -(-m // size)
        nan = np.isnan(seg)
        lo = np.full(rows * size, np.inf)
        hi = np.full(rows * size, -np.inf)
        lo[:m] = np.where(nan, np.inf, seg)
        hi[:m] = np.where(nan, -np.inf, seg)
        base = a + np.arange(rows) * size
        keep.append(np.minimum(base + np.argmin(lo.reshape(rows, size), axis=1), n - 1))
        keep.append(np.minimum(base + np.argmax(hi.reshape(rows, size), axis=1), n - 1))
        if nan.any():  # a run with a gap keeps its first NaN: the line breaks there
            gaps = np.zeros(rows * size, dtype=bool)
            gaps[:m] = nan
            gaps2 = gaps.reshape(rows, size)
            has = gaps2.any(axis=1)
            keep.append((base + np.argmax(gaps2, axis=1))[has])
    idx = np.unique(np.concatenate(keep))
    ys = y[idx]
    return t[idx], (ys if f is None else f(ys))


def report_figure() -> Any:
    """report.png's figure before its data: the six panels with their titles, labels and
    grids (the report worker builds it while a run goes on; :func:`plot` fills it)."""
    # matplotlib (~0.9 s to import) loads only to draw
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 10), dpi=80)
    FigureCanvasAgg(fig)
    # fixed margins: tight_layout would cost a second full draw
    grid = fig.add_gridspec(3, 2, left=0.06, right=0.98, bottom=0.05, top=0.93, hspace=0.38,
                            wspace=0.16)
    for wheel, (row, col) in _PANEL_OF_WHEEL.items():
        ax = fig.add_subplot(grid[row, col])
        ax.set_title(f"pivot {wheel} ({_WHEEL_NAME[wheel]})", fontsize=9)
        ax.set_ylabel("angle (deg)")
        ax.set_xlabel("t (s)")
        ax.grid(True, lw=0.3)
    ax = fig.add_subplot(grid[2, 0])
    ax.set_title("path (odom)", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3)
    ax = fig.add_subplot(grid[2, 1])
    ax.set_title("drive commands", fontsize=9)
    ax.set_xlabel("t (s)")
    ax.grid(True, lw=0.3)
    for ax in fig.axes:  # tick objects to draw with (copies of the first): none is made at
        ax.xaxis.get_major_ticks(REPORT_TICKS)  # draw time unless an axis needs more
        ax.yaxis.get_major_ticks(REPORT_TICKS)
    return fig


def plot(arrays: Arrays, path_png: str | os.PathLike[str], title: str,
         fig: Any = None, keep: bool = False) -> None:
    """Setpoint/truth/estimate, raw pot and the rig's filterpy estimate per wheel (laid
    out as on the robot, front up), the path from odometry and the drive commands, written
    as a PNG. arrays["estimator"] (left by evaluate) is used when present. fig: an unused
    :func:`report_figure` (made beforehand), else one is made here."""
    tel, truth, odom = arrays["telemetry"], arrays["truth"], arrays["odom"]
    filt = arrays.get("estimator") or estimator_arrays(None, arrays)
    if fig is None:
        fig = report_figure()
    # the panels' data; each panel's artists are added in the order they are drawn
    axes = fig.axes
    for i, wheel in enumerate(_PANEL_OF_WHEEL):
        ax = axes[i]
        k = wheel - 1
        if len(filt["t_s"]):
            ax.plot(*envelope(filt["t_s"], filt["raw"][:, k], f=np.degrees), lw=0.5,
                    color="0.7", label="raw pot", zorder=1)
        ax.plot(*envelope(truth["t_s"], truth["angle"][:, k], f=np.degrees), lw=1.0,
                label="truth")
        ax.step(*envelope(tel["t_s"], tel["setpoint"][:, k], f=np.degrees), where="post",
                lw=1.0, label="setpoint")
        ax.plot(*envelope(tel["t_s"], tel["estimate"][:, k], f=np.degrees), lw=0.8, ls="--",
                label="estimate")
        if len(filt["t_s"]) and not bool(filt.get("rig_skipped", False)):
            ax.plot(*envelope(filt["t_s"], filt["rig"][:, k], f=np.degrees), lw=0.8, ls=":",
                    label="rig estimate (filterpy)")
        for lim in (-135.0, 135.0):
            ax.axhline(lim, color="red", lw=0.6, ls=":")
        if wheel == 3:
            ax.legend(fontsize=7, loc="upper right")
    ax = axes[4]
    ox, oy = odom["x"], odom["y"]
    if len(ox) > MAX_LINE_POINTS:  # a path: every n-th point (and the last), not an envelope
        step = -(-len(ox) // MAX_LINE_POINTS)
        ox, oy = np.append(ox[::step], ox[-1]), np.append(oy[::step], oy[-1])
    ax.plot(ox, oy, lw=1.0)
    if len(odom["x"]):
        ax.plot(odom["x"][:1], odom["y"][:1], "go", ms=4)
        ax.plot(odom["x"][-1:], odom["y"][-1:], "rs", ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax = axes[5]
    for k in range(4):
        ax.plot(*envelope(tel["t_s"], tel["drive"][:, k]), lw=0.8, label=f"drive {k + 1}")
    ax.set_ylim(-1.1, 1.1)
    ax.legend(fontsize=7, ncol=4, loc="lower right")
    fig.suptitle(title)
    fig.savefig(path_png)
    if not keep:  # keep: the caller releases it (the report worker, after answering)
        release(fig)


def release(fig: Any) -> None:
    """Drop a saved figure's axes and lines now. A figure is a web of reference cycles
    that only the cycle collector frees, and a replay pauses that collector until its
    outputs are written (run/host.gc_paused): its ~30 MB of line data and paths would
    otherwise stay through the bag, the report and the comparison."""
    fig.clear()


def plot_comparison(base: dict[str, Any], new: dict[str, Any], cmp: dict[str, Any],
                    path_png: str | Path) -> bool:
    """Both runs (their compared topics, io/bag_read.read_run_topics) overlaid for each
    wheel that differs (setpoint, truth, drive), around the first divergence; False (no
    file) when nothing differs."""
    wheels: dict[str, float] = {}
    for f in cmp["failures"]:
        if f["channel"] in ("1", "2", "3", "4"):
            wheels.setdefault(f["channel"], f["t_s"])
    other = [f for f in cmp["failures"] if f["channel"] not in ("1", "2", "3", "4")]
    if not wheels and not other:
        return False
    # matplotlib (~0.9 s to import) loads only to draw
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = sorted(wheels) or []
    n_rows = len(rows) + (1 if other or not rows else 0)
    fig = Figure(figsize=(12, 2.8 * n_rows + 0.6), dpi=80)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(n_rows, 2, left=0.06, right=0.98, bottom=0.06, top=0.92,
                            hspace=0.5, wspace=0.15)
    deg = 180.0 / math.pi

    def window(t0: float, tmax: float) -> tuple[float, float]:
        return max(0.0, t0 - 1.0), min(tmax, t0 + 4.0)

    for r, wheel in enumerate(rows):
        k = int(wheel) - 1
        t0 = wheels[wheel]
        tb_end = float(base["/pivot/truth"][0][-1]) if len(base["/pivot/truth"][0]) else t0 + 4
        lo, hi = window(t0, max(tb_end, t0 + 1.0))
        ax = fig.add_subplot(grid[r, 0])
        for topic, style in (("/pivot/truth", "-"), ("/pivot/setpoint", ":")):
            for runs, name, color in ((base, "baseline", "0.45"), (new, "replay", "C3")):
                t, v = runs[topic]
                s = (t >= lo) & (t <= hi)
                ax.plot(t[s], v[s, k] * deg, ls=style, color=color, lw=1.0,
                        label=f"{name} {topic.rsplit('/', 1)[1]}")
        ax.axvline(t0, color="k", lw=0.5, ls="--")
        ax.set_title(f"pivot {wheel}: first divergence t={t0:.3f} s", fontsize=9)
        ax.set_ylabel("angle (deg)")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="best")
        ax = fig.add_subplot(grid[r, 1])
        for runs, name, color in ((base, "baseline", "0.45"), (new, "replay", "C3")):
            t, v = runs["/drive/command"]
            s = (t >= lo) & (t <= hi)
            ax.plot(t[s], v[s, k], color=color, lw=1.0, label=f"{name} drive {wheel}")
        ax.axvline(t0, color="k", lw=0.5, ls="--")
        ax.set_title(f"drive {wheel}", fontsize=9)
        ax.set_ylim(-1.1, 1.1)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="best")
    if other or not rows:
        ax = fig.add_subplot(grid[n_rows - 1, 0])
        for runs, name, color in ((base, "baseline", "0.45"), (new, "replay", "C3")):
            t, v = runs["/robot/odom"]
            ax.plot(v[:, 0], v[:, 1], color=color, lw=1.0, label=name)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title("path (odom)", fontsize=9)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7)
        ax = fig.add_subplot(grid[n_rows - 1, 1])
        for runs, name, color in ((base, "baseline", "0.45"), (new, "replay", "C3")):
            t, v = runs["/joy"]
            for j, axis in enumerate("xyr"):
                ax.plot(t, v[:, j], color=color, lw=0.8, ls=("-", "--", ":")[j],
                        label=f"{name} {axis}")
        ax.set_title("joystick (/joy)", fontsize=9)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"{cmp['verdict']}: replay (red) vs baseline (grey)")
    fig.savefig(path_png)
    release(fig)
    return True


def plot_calibration_history(rows: list[HistoryRow], png: Path) -> int:
    """Each wheel's stored offset over time (its sigma as an error bar) to png; returns
    the number of points drawn."""
    # matplotlib (~0.9 s to import) loads only to draw
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    n = 0
    try:
        for k in (1, 2, 3, 4):
            pts = [(datetime.fromisoformat(r.time), r.m.offset_counts, r.m.sigma_counts)
                   for r in rows if r.m.wheel == k and r.m.stored]
            if pts:
                t, v, s = zip(*pts, strict=True)
                ax.errorbar(t, v, yerr=s, marker="o", capsize=3,
                            label=f"wheel {k} ({_WHEEL_NAME[k]})")
                n += len(pts)
        ax.set_xlabel("calibration time (UTC)")
        ax.set_ylabel("pot offset (counts)")
        robots = sorted({r.robot for r in rows})
        ax.set_title("pot offsets over time" + (f": {', '.join(robots)}" if robots else ""))
        ax.grid(True, alpha=0.3)
        if n:
            ax.legend()
        fig.autofmt_xdate()
        fig.savefig(png)
    except (OSError, ValueError) as e:
        raise OffsetsFileError(f"{png}: cannot plot the calibration history: {e}") from None
    return n
