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


def test_arrays_are_copies_and_later_rows_do_not_change_them() -> None:
    """arrays() reads the columns into read-only arrays of their own: rows appended
    afterwards show in the next arrays(), not in those already handed out."""
    rec = _filled()
    a = rec.arrays()
    sp, angle = a["telemetry"]["setpoint"], a["truth"]["angle"]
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


@pytest.fixture
def small_blocks(monkeypatch: pytest.MonkeyPatch) -> int:
    from pivotrig.io import record as record_mod

    monkeypatch.setattr(record_mod, "BLOCK_ROWS", 2)
    monkeypatch.setattr(record_mod.Column, "_GATHER_ROWS", 2)  # reads cut across blocks
    return 2


def test_tables_spill_to_disk_and_read_back_the_same(small_blocks: int) -> None:
    """A record's tables keep at most BLOCK_ROWS rows in memory; the rest are in the
    record's spill file, and every way of reading gives what an unspilled table gives."""
    import os

    rec = _filled()  # 5 rows a table: 4 on disk, 1 in memory
    plain = Table(_COLUMNS["telemetry"])
    for row in rec.telemetry:
        plain.append(row)
    for t in (rec.telemetry, rec.truth, rec.odom, rec.joy):
        assert t._n0 == 4 and all(len(c) <= small_blocks * max(w, 1)
                                  for c, w in zip(t._cols, t._widths, strict=True))
    assert list(rec.telemetry) == list(plain) and rec.telemetry[1:4] == plain[1:4]
    assert rec.telemetry[2] == plain[2] and rec.telemetry[-1] == plain[-1]
    assert rec.telemetry[::2] == plain[::2]
    assert list(rec.telemetry.raw(1, 1, 5)) == list(plain.raw(1, 1, 5))
    assert list(rec.telemetry.times()) == list(plain.times())
    assert rec.truth[1] == (5000, (0.01, 2.0, -3.0, 4.5), (0.0, float("inf"), -1.0, 2.0))
    assert type(rec.telemetry[0][6]) is int and type(rec.telemetry[0][1][0]) is float
    a = rec.arrays()
    assert a["telemetry"]["pot_counts"][4].tolist() == [516, 0, 1023, 7]
    assert a["truth"]["rate"][:, 1].tolist() == [float("inf")] * 5
    fd = rec.spill.fileno()
    assert os.fstat(fd).st_size == rec.spill.end > 0 and os.fstat(fd).st_nlink == 0  # unnamed
    rec.close()
    assert len(rec.truth) == 0 and rec.spill._f is None
    with pytest.raises(OSError):
        os.fstat(fd)


def test_lazy_columns_read_only_the_rows_indexed(small_blocks: int) -> None:
    """arrays(lazy=True): every numeric column is a Column; indexing one gives what the
    array gives, reading just those rows; numpy operations read it whole; pickled (to
    the report worker) it is the table's file."""
    import pickle

    rec = _filled()
    whole, lazy = rec.arrays(), rec.arrays(lazy=True)
    col, arr = lazy["truth"]["angle"], whole["truth"]["angle"]
    assert not isinstance(col, np.ndarray) and col.shape == (5, 4) and len(col) == 5
    reads: list[tuple[int, int]] = []
    table_read = rec.truth.read

    def counted(k: int, lo: int, hi: int) -> np.ndarray:
        reads.append((lo, hi))
        return table_read(k, lo, hi)

    rec.truth.read = counted  # type: ignore[method-assign]
    idx = np.array([4, 0, 2, 2])
    for key in (slice(1, 4), (slice(1, 4), 2), (slice(None), 1), idx, (idx, 3), (3, 1),
                -1, arr[:, 0] > 0.015, slice(0, 5, 2)):
        assert np.array_equal(col[key], arr[key]), key
    # rows 1..4; then one wheel of them, and of all rows, a stretch of rows at a time
    assert reads[:6] == [(1, 4), (1, 3), (3, 4), (0, 2), (2, 4), (4, 5)]
    assert (3, 4) in reads[6:] and (4, 5) in reads[6:]
    assert np.array_equal(np.degrees(col), np.degrees(arr))
    assert np.array_equal(col - col, np.zeros((5, 4))) and col.max() == arr.max()
    assert np.array_equal(lazy["truth"]["t_s"], whole["truth"]["t_s"])
    assert [list(r) for r in col] == arr.tolist()
    with pytest.raises(IndexError):
        col[5]
    rec.add_truth(25_000, [7.0] * 4, [0.0] * 4)  # a column keeps the rows it was made with
    assert col.shape == (5, 4) and np.array_equal(col[:], arr)
    tails = [len(c) for t in (rec.telemetry, rec.truth) for c in t._cols]
    end = rec.spill.end
    back = pickle.loads(pickle.dumps(col))  # as the worker's sending thread does, while
    assert np.array_equal(back, arr)  # this one may be reading the table: it writes nothing
    assert [len(c) for t in (rec.telemetry, rec.truth) for c in t._cols] == tails
    assert rec.spill.end == end and len(rec.truth) == 6 and rec.truth._n0 == 5  # one in memory
    import subprocess
    import sys

    other = subprocess.run([sys.executable, "-c", "import pickle, sys; "
                            "c = pickle.load(sys.stdin.buffer); "
                            "print(type(c).__name__, c[3:5, 0].tolist(), c.tolist())"],
                           input=pickle.dumps(col), capture_output=True, check=True)
    # another process (the report worker) reads the rows it indexes from this one's file
    assert other.stdout.decode().strip() == f"FileColumn {arr[3:5, 0].tolist()} {arr.tolist()}"
    rec.close()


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
