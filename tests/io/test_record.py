"""RunRecord's typed columns: rows read back as written, arrays as numpy columns."""

from __future__ import annotations

import numpy as np
import pytest

from pivotrig.io.record import _COLUMNS, RunRecord, Table


def _filled() -> RunRecord:
    rec = RunRecord()
    for n in range(5):
        rec.add_telemetry(n * 20_000, (0.1 * n, -0.2, 0.3, 1e-300), (n, 0.5, 0.25, -0.0),
                          (512 + n, 0, 1023, 7), (0.5, -0.5, 0.0, 1.0), (1.0, -1.0, 0.0, 0.1),
                          1 << 17, 2, 3, (0, 1, 65535, 4), -1, 1)
        rec.add_truth(n * 5000, [0.01 * n, 2.0, -3.0, 4.5], (0.0, float("inf"), -1.0, 2.0))
        rec.add_odom(n * 20_000, 1.0 * n, 2.0, 3.0, 4.0, 5.0, 6.0)
        rec.add_joy(n * 20_000, 0.001 * n, -1.0, 1.0)
    return rec


def test_rows_read_back_as_written() -> None:
    rec = _filled()
    assert len(rec.telemetry) == 5 and rec.telemetry
    row = rec.telemetry[-1]
    assert row == (80_000, (0.4, -0.2, 0.3, 1e-300), (4.0, 0.5, 0.25, -0.0), (516, 0, 1023, 7),
                   (0.5, -0.5, 0.0, 1.0), (1.0, -1.0, 0.0, 0.1), 1 << 17, 2, 3, (0, 1, 65535, 4),
                   -1, 1)
    assert type(row[6]) is int and type(row[3][0]) is int  # int columns stay int
    assert rec.telemetry[-1] == rec.telemetry[4] == list(rec.telemetry)[4]
    assert rec.truth[1] == (5000, (0.01, 2.0, -3.0, 4.5), (0.0, float("inf"), -1.0, 2.0))
    assert [r[0] for r in rec.truth[::2]] == [0, 10_000, 20_000]
    assert rec.odom[2] == (40_000, 2.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert list(rec.joy)[3] == (60_000, 0.003, -1.0, 1.0)
    with pytest.raises(IndexError):
        rec.joy[5]
    rec.joy[:] = [(r[0] + 5, *r[1:]) for r in rec.joy if r[0] >= 40_000]  # as realtime restamps
    assert list(rec.joy) == [(40_005, 0.002, -1.0, 1.0), (60_005, 0.003, -1.0, 1.0),
                             (80_005, 0.004, -1.0, 1.0)]
    with pytest.raises(TypeError):
        rec.joy[1:] = []
    rec.telemetry.clear()
    assert len(rec.telemetry) == 0 and not rec.telemetry and list(rec.telemetry) == []


def test_arrays_are_the_columns() -> None:
    a = _filled().arrays()
    assert a["telemetry"]["setpoint"].shape == (5, 4)
    assert a["telemetry"]["setpoint"].dtype == np.float64
    assert a["telemetry"]["pot_counts"].dtype == np.int64
    assert a["telemetry"]["pot_counts"][4].tolist() == [516, 0, 1023, 7]
    assert a["truth"]["rate"][:, 1].tolist() == [float("inf")] * 5
    assert a["joy"]["t_s"].tolist() == [0.0, 0.02, 0.04, 0.06, 0.08]
    assert a["statustext"]["text"].dtype == object and len(a["statustext"]["text"]) == 0
    empty = RunRecord().arrays()
    assert empty["truth"]["angle"].shape == (0, 4) and empty["odom"]["x"].shape == (0,)


def test_a_value_that_does_not_fit_is_refused() -> None:
    t = Table(_COLUMNS["joy"])
    with pytest.raises(TypeError):
        t.append((0.5, 0.0, 0.0, 0.0))  # time_us is an int column
    with pytest.raises(TypeError):
        t.append((5, 0.0, 0.0, "0"))
    t.append((7, 0.5, 0.0, 0.0))  # a refused row left nothing behind
    assert len(t) == 1 and list(t) == [(7, 0.5, 0.0, 0.0)]
    with pytest.raises(ValueError, match="expected 4 angles and 4 rates, got 3 and 4"):
        RunRecord().add_truth(0, (1.0, 2.0, 3.0), (0.0,) * 4)
    rec = RunRecord()
    with pytest.raises(TypeError):
        rec.add_truth(0, (1.0,) * 4, (0.0, 0.0, "0", 0.0))  # a bad rate, after the angles
    rec.add_truth(5, (2.0,) * 4, (1.0,) * 4)  # the refused row left nothing behind
    assert len(rec.truth) == 1 and list(rec.truth) == [(5, (2.0,) * 4, (1.0,) * 4)]
    with pytest.raises(ValueError, match="expected 4 values, got 2"):
        Table(_COLUMNS["truth"]).append((0, (1.0, 2.0), (0.0,) * 4))


def test_arrays_lend_the_columns_and_later_rows_go_to_a_copy() -> None:
    """arrays() hands out the stored columns themselves (read-only, no second copy of a
    long run); a row appended afterwards lands in a copy, and the arrays keep what they
    saw."""
    rec = _filled()
    a = rec.arrays()
    sp, angle = a["telemetry"]["setpoint"], a["truth"]["angle"]
    assert not sp.flags.writeable and not sp.flags.owndata
    with pytest.raises(ValueError):
        sp[0, 0] = 1.0
    rec.add_telemetry(100_000, (9.0,) * 4, (0.0,) * 4, (1,) * 4, (0.0,) * 4, (0.0,) * 4, 0, 1,
                      1, (0,) * 4)
    rec.add_truth(25_000, [7.0] * 4, [0.0] * 4)
    rec.add_truth(30_000, [8.0] * 4, [0.0] * 4)
    assert sp.shape == (5, 4) and angle.shape == (5, 4) and angle[-1].tolist() == [
        0.04, 2.0, -3.0, 4.5]
    assert len(rec.telemetry) == 6 and rec.telemetry[-1][1] == (9.0,) * 4
    assert [r[1][0] for r in rec.truth] == [0.0, 0.01, 0.02, 0.03, 0.04, 7.0, 8.0]
    b = rec.arrays()
    assert b["truth"]["angle"][:5].tolist() == angle.tolist() and len(b["truth"]["t_s"]) == 7


def test_frames_are_kept_in_a_file_and_read_back_in_order() -> None:
    """record.mavlink (run.tlog's frames) holds nothing in memory but its count: frames
    come back as appended, also while more are written, across read blocks."""
    import tracemalloc

    from pivotrig.io import record as record_mod

    rec = RunRecord()
    assert len(rec.mavlink) == 0 and list(rec.mavlink) == []
    frames = [(n * 1000 - 5, bytes([n % 256]) * (n % 300)) for n in range(4000)]
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for f in frames[:3000]:
            rec.mavlink.append(f)
        held = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert held < 20_000  # the frames themselves are ~450 kB
    it = iter(rec.mavlink)
    assert next(it) == frames[0]
    for f in frames[3000:]:
        rec.mavlink.append(f)  # an open reader sees the frames of when it started
    assert [frames[0], *it] == frames[:3000]
    old = record_mod._READ_BYTES
    record_mod._READ_BYTES = 97  # frames cut across reads
    try:
        assert list(rec.mavlink) == frames and len(rec.mavlink) == 4000
    finally:
        record_mod._READ_BYTES = old
    rec.mavlink.close()
