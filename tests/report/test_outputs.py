"""write_outputs' memory: what a report needs beyond the record it reads."""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path

import pytest

from pivotrig.io.record import BLOCK_ROWS, RunRecord, RunResult
from pivotrig.io.scenario import parse_scenario
from pivotrig.report import evaluate, plot
from pivotrig.report.outputs import write_outputs

SCENARIO = parse_scenario({"name": "long", "duration_s": 60.0, "expect": {
    "max_abs_angle_deg": 135.0, "settle": {"tol_deg": 2.0, "within_s": 0.5},
    "steady_error_deg": 2.0}}, "long.yaml")


def _record(minutes: float) -> RunRecord:
    """A lockstep run's tables at its rates (truth 200 Hz; telemetry, odometry, joystick
    and two MAVLink frames 50 Hz): every wheel steps by 30° each 2 s, truth follows."""
    rec = RunRecord({"firmware_params": {}})
    truth = [0.0] * 4
    sp = (0.0,) * 4
    for n in range(round(minutes * 60 * 200)):
        t_us = n * 5000
        if n % 4 == 0:
            a = math.radians(30.0 * ((n // 400) % 5 - 2))
            sp = (a, -a, a, -a)
            rec.add_joy(t_us, 0.1, 0.5, 0.0)
            rec.add_telemetry(t_us, sp, tuple(truth), (512,) * 4, (0.1,) * 4, (0.5,) * 4, 0,
                              1, 1, (0,) * 4, 1, 0)
            rec.add_odom(t_us, 1e-3 * n, 0.0, 0.0, 0.1, 0.0, 0.0)
            rec.mavlink.append((t_us, bytes(60)))
            rec.mavlink.append((t_us, bytes(30)))
        rec.add_truth(t_us, truth, (0.0,) * 4)
        truth = [g + (x - g) * 0.9 for x, g in zip(truth, sp, strict=True)]
    return rec


def _outputs_peak(minutes: float, out: Path) -> int:
    """Peak bytes write_outputs allocates (tracemalloc) over a record of that length."""
    rec = _record(minutes)
    tracemalloc.start()
    try:
        rep = write_outputs(out, RunResult(rec), lambda a: evaluate.evaluate(SCENARIO, a),
                            "long")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert rep["passed"], rep["expectations"]
    assert (out / "bag" / "metadata.yaml").exists() and (out / "report.png").exists()
    return peak


def test_report_memory_per_simulated_minute_is_bounded(tmp_path, monkeypatch):
    """Bag, run.tlog, plot and report of a 2-minute record take at most ~1.5 MB more per
    simulated minute than those of a half-minute one: the report reads the record's
    columns from its spill file as it needs them, the bag and the tlog stream, the plot's
    lines are bounded envelopes, the truth is read a wheel at a time; what is left is
    what the report works out at the telemetry rate (setpoints and estimates in degrees,
    flags, the estimator's arrays) and the truth-rate held-sample index: 0.95 MB a
    minute. At 0d1f455 this measured 6.1 MB a minute (a second copy of the record,
    whole-line plots and their temporaries): ~0.7 GB for a 2-hour session on top of its
    record."""
    monkeypatch.setenv("PIVOTRIG_REPORT_WORKER", "0")  # everything in this process
    # every line an envelope at both lengths (as in a session longer than ~15 minutes;
    # shorter lines are drawn from every sample, so their plot grows up to that)
    monkeypatch.setattr(plot, "MAX_LINE_POINTS", 1000)
    _outputs_peak(0.1, tmp_path / "warm")  # lazy imports (matplotlib, rosbags) first
    short, long = (_outputs_peak(m, tmp_path / f"m{m}") for m in (0.5, 2))
    per_minute = (long - short) / 1.5
    print(f"{short / 2**20:.2f} MB, {long / 2**20:.2f} MB: {per_minute / 2**20:.2f} MB/min")
    assert per_minute <= 1.5 * 2**20, f"{per_minute / 2**20:.2f} MB per simulated minute"


@pytest.mark.parametrize("minutes", [0.5, 3])
def test_the_record_holds_one_block_a_table_however_long(minutes):
    """The record's own memory does not grow with the run: each table keeps at most
    BLOCK_ROWS rows in memory (8 bytes a number), the rest in its spill file, and nothing
    per MAVLink frame (run.tlog's frames are in a temporary file). At 76361f5 the whole
    record stayed in memory: 3 minutes took 5.5 MB, over this bound."""
    tracemalloc.start()
    try:
        rec = _record(minutes)
        held = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    widths = {"telemetry": 31, "truth": 9, "odom": 7, "joy": 4}
    in_memory = sum(min(len(getattr(rec, t)), BLOCK_ROWS) * n for t, n in widths.items())
    assert len(rec.mavlink) == 2 * len(rec.telemetry)
    assert held <= 8 * in_memory * 1.15 + 50_000, (held, 8 * in_memory)
    a = rec.arrays()  # and every row is still there
    assert {t: len(a[t]["t_s"]) for t in widths} == {t: len(getattr(rec, t)) for t in widths}
    assert len(rec.truth) == round(minutes * 60 * 200)
    rec.close()
