"""The record of one run: append-only tables on disk, numpy arrays on demand.

The numeric tables are typed columns (:class:`Table`: one ``array.array`` per column, 8
bytes a number) that spill, a block per column every BLOCK_ROWS rows, to the record's one
temporary file (:class:`SpillFile`), so a record holds at most a few thousand rows in
memory however long the session (~31 kB a simulated second went to RAM before: 28 MB for
900 s). ``arrays()`` reads the columns back as read-only numpy arrays;
``arrays(lazy=True)`` leaves every numeric column on disk as a :class:`Column`, read by
the rows a consumer indexes. Reading a row
(``record.telemetry[-1]``, iterating) builds its tuple again, with the same values. Row
layouts (4-vectors are sequences in wheel order 1..4):

- telemetry: (time_us, setpoint_rad[4], estimate_rad[4], pot_counts[4], steer[4],
  drive[4], flags, mode, orientation, reject_count[4], lft, steering)
- truth: (time_us, angle_rad[4], rate_rads[4]), at tick rate (add_truth copies)
- odom: (time_us, x_m, y_m, yaw_rad, vx_mps, vy_mps, wz_rads)
- joy: (time_us, x, y, r), as sent, note convention
- statustext: (time_us, severity, text)
- acks: (time_us, command, result)

``mavlink`` holds every MAVLink frame both ways as (time_us, bytes), the run's
``run.tlog`` (not a table: written as it is). It is a :class:`FrameLog`, kept in a
temporary file as the run goes, not in memory: ~100 frames a simulated second at ~160
bytes of Python objects each were a third of a long session's record.
"""

from __future__ import annotations

import os
import struct
import tempfile
from array import array
from bisect import bisect_right
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.lib.mixins import NDArrayOperatorsMixin

Arrays = dict[str, dict[str, np.ndarray]]

_COLUMNS: dict[str, tuple[tuple[str, int, Any], ...]] = {
    # table: ((column, width (0 = scalar), dtype), ...)
    "telemetry": (("time_us", 0, np.int64), ("setpoint", 4, np.float64),
                  ("estimate", 4, np.float64), ("pot_counts", 4, np.int64),
                  ("steer", 4, np.float64), ("drive", 4, np.float64), ("flags", 0, np.int64),
                  ("mode", 0, np.int64), ("orientation", 0, np.int64),
                  ("reject_count", 4, np.int64), ("lft", 0, np.int64),
                  ("steering", 0, np.int64)),
    "truth": (("time_us", 0, np.int64), ("angle", 4, np.float64), ("rate", 4, np.float64)),
    "odom": (("time_us", 0, np.int64), ("x", 0, np.float64), ("y", 0, np.float64),
             ("yaw", 0, np.float64), ("vx", 0, np.float64), ("vy", 0, np.float64),
             ("wz", 0, np.float64)),
    "joy": (("time_us", 0, np.int64), ("x", 0, np.float64), ("y", 0, np.float64),
            ("r", 0, np.float64)),
    "statustext": (("time_us", 0, np.int64), ("severity", 0, np.int64), ("text", 0, object)),
    "acks": (("time_us", 0, np.int64), ("command", 0, np.int64), ("result", 0, np.int64)),
}


_TYPECODE = {np.int64: "q", np.float64: "d"}
BLOCK_ROWS = 4096  # a spilled table keeps at most this many rows in memory


class SpillFile:
    """Blocks of a record's tables in one anonymous temporary file (made at the first
    block, gone when closed or collected, also when the process is killed): ``append``
    puts bytes at the end and says where; tables read them back by ``fileno``."""

    def __init__(self) -> None:
        self._f: Any = None
        self.end = 0

    def fileno(self) -> int:
        if self._f is None:
            self._f = tempfile.TemporaryFile(prefix="pivotrig-record-")  # noqa: SIM115 - held until close()
        return int(self._f.fileno())

    def append(self, data: Any) -> int:
        fd, at = self.fileno(), self.end
        view = memoryview(data).cast("B")
        try:
            done = 0
            while done < len(view):
                done += os.pwrite(fd, view[done:], at + done)
        finally:
            view.release()
        self.end += done
        return at

    def path(self) -> str:
        """A name another process on this machine opens the file by (the report worker)."""
        return f"/proc/{os.getpid()}/fd/{self.fileno()}"

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
        self.end = 0


def _spans(starts: list[int], offsets: list[int], end: int, lo: int, hi: int,
           row_bytes: int) -> Iterator[tuple[int, int]]:
    """(bytes, offset) of rows lo..hi of a column stored as blocks: block b holds rows
    starts[b].. (to the next block's first, the last to end) at offsets[b]."""
    for b in range(max(bisect_right(starts, lo) - 1, 0), len(starts)):
        z = starts[b + 1] if b + 1 < len(starts) else end
        a, z = max(lo, starts[b]), min(hi, z)
        if a >= hi:
            break
        if z > a:
            yield (z - a) * row_bytes, offsets[b] + (a - starts[b]) * row_bytes


def _preadinto(fd: int, buf: memoryview, at: int, what: str) -> None:
    """buf filled from the file at offset at (no bytes object in between)."""
    done = 0
    while done < len(buf):
        got = os.preadv(fd, [buf[done:]], at + done)
        if not got:
            raise OSError(f"{what}: {done} of {len(buf)} bytes at {at}")
        done += got


def _read_spans(fd: int, out: Any, spans: Iterator[tuple[int, int]], what: str) -> None:
    """out (a flat, contiguous ndarray or array.array) filled from the file's spans, one
    after another."""
    with memoryview(out).cast("B") as view:
        pos = 0
        for size, at in spans:
            _preadinto(fd, view[pos:pos + size], at, what)
            pos += size


class Table:
    """Rows of one fixed layout ((name, width, dtype), ...) as typed columns: width 0 is a
    scalar, w > 0 a w-vector; int64 and float64 columns are ``array.array`` ('q', 'd'),
    object columns lists. A sequence of row tuples to read (index, slice, iterate, len),
    ``append(row)`` and ``clear()`` to write. A value that does not fit its column's
    type raises TypeError (an int column refuses a float).

    ``spill`` (a :class:`SpillFile`: a RunRecord's tables share one; numeric columns
    only): every BLOCK_ROWS rows the columns in memory are appended to it as one block
    each, so a table holds at most BLOCK_ROWS rows in memory however long the run.
    Reads (rows, ``raw``, ``column``, :class:`Column`) take the rows on disk with pread
    and the rest from memory; the values are the same either way."""

    def __init__(self, columns: tuple[tuple[str, int, Any], ...],
                 spill: SpillFile | None = None) -> None:
        self.columns = columns
        self._widths = tuple(w for _, w, _ in columns)
        self._steps = tuple(max(w, 1) for w in self._widths)
        self._codes = tuple(None if dt is object else _TYPECODE[dt] for _, _, dt in columns)
        if spill is not None and None in self._codes:
            raise ValueError("only a table of numeric columns can spill to disk")
        self._spill = spill
        # per column, its blocks in the spill file: first rows and their offsets
        self._blocks: list[list[int]] = [[] for _ in columns]
        self._offsets: list[list[int]] = [[] for _ in columns]
        self._cols: list[Any] = []
        self._n = 0  # rows in the table
        self._n0 = 0  # rows of them on disk (the first ones)
        self.clear()

    def clear(self) -> None:
        if self._cols:  # in place: RunRecord.add_truth holds the columns' bound appends
            for col in self._cols:
                del col[:]
        else:
            self._cols = [[] if c is None else array(c) for c in self._codes]
        for lst in (*self._blocks, *self._offsets):
            del lst[:]  # the blocks stay in the spill file, unread (a real-time restamp)
        self._n = self._n0 = 0

    def append(self, row: Sequence[Any]) -> None:
        try:
            for col, w, v in zip(self._cols, self._widths, row, strict=True):
                if w:
                    if len(v) != w:
                        raise ValueError(f"expected {w} values, got {len(v)}")
                    col.extend(v)
                else:
                    col.append(v)
        except (TypeError, ValueError, OverflowError):
            self._truncate()  # the row goes in whole or not at all
            raise
        self._n += 1
        if self._spill and self._n - self._n0 >= BLOCK_ROWS:
            self.sync()

    def _truncate(self) -> None:
        """Every column cut back to the rows counted (what a failed append left)."""
        n = self._n - self._n0
        for col, s in zip(self._cols, self._steps, strict=True):
            del col[n * s:]

    def sync(self) -> None:
        """The rows in memory appended to the column files (a spilled table: the rows
        then read from disk; others: nothing)."""
        if self._spill is None or self._n == self._n0:
            return
        for k, col in enumerate(self._cols):
            self._offsets[k].append(self._spill.append(col))
            self._blocks[k].append(self._n0)
            del col[:]
        self._n0 = self._n

    def close(self) -> None:
        """Empty, and what follows kept in memory (the spill file is its owner's to close)."""
        self._spill = None
        self.clear()

    def __len__(self) -> int:
        return self._n

    def __bool__(self) -> bool:
        return self._n > 0

    def _index(self, i: int) -> int:
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError("table row out of range")
        return i

    def raw(self, k: int, lo: int, hi: int) -> Any:
        """Rows lo..hi of column k as its own typed values (an array.array, flat; object
        columns a list)."""
        s, n0, col = self._steps[k], self._n0, self._cols[k]
        lo, hi = max(lo, 0), min(hi, self._n)
        if lo >= n0 or hi <= lo:
            return col[(lo - n0) * s:(hi - n0) * s] if hi > lo else col[:0]
        out = array(self._codes[k], bytes((min(hi, n0) - lo) * s * 8))
        assert self._spill is not None
        _read_spans(self._spill.fileno(), out, self._segments(k, lo, min(hi, n0)),
                    "a record's spill file")
        if hi > n0:
            out.extend(col[:(hi - n0) * s])
        return out

    def _segments(self, k: int, lo: int, hi: int) -> Iterator[tuple[int, int]]:
        """(bytes, offset) in the spill file of rows lo..hi (all on disk) of column k."""
        return _spans(self._blocks[k], self._offsets[k], self._n0, lo, hi, self._steps[k] * 8)

    def read(self, k: int, lo: int, hi: int) -> np.ndarray:
        """Rows lo..hi of numeric column k as a fresh read-only ndarray, (m,) or (m, w)."""
        lo, hi = max(lo, 0), min(hi, self._n)
        hi = max(hi, lo)
        _, w, dtype = self.columns[k]
        s, n0 = self._steps[k], self._n0
        out = np.empty((hi - lo) * s, dtype=dtype)
        m = max(min(hi, n0) - lo, 0) * s
        if m:
            assert self._spill is not None
            _read_spans(self._spill.fileno(), out[:m], self._segments(k, lo, min(hi, n0)),
                        "a record's spill file")
        if hi > n0:
            a = max(lo, n0) - n0
            out[m:] = np.frombuffer(self._cols[k], dtype=dtype)[a * s:(hi - n0) * s]
        out.flags.writeable = False
        return out.reshape(hi - lo, w) if w else out

    def rows(self, lo: int = 0, hi: int | None = None) -> Iterator[tuple[Any, ...]]:
        """Rows lo..hi as tuples, read a block at a time."""
        hi = self._n if hi is None else min(hi, self._n)
        for a in range(lo, hi, BLOCK_ROWS):
            b = min(a + BLOCK_ROWS, hi)
            cols = []
            for k, w in enumerate(self._widths):
                vals = self.raw(k, a, b)
                if w:
                    it = iter(vals)
                    cols.append(zip(*([it] * w), strict=True))  # w values at a time
                else:
                    cols.append(iter(vals))
            yield from zip(*cols, strict=True)

    def times(self) -> Sequence[int]:
        """The first column (every layout's ``time_us``): no rows built."""
        return self._cols[0] if not self._n0 else Column(self, 0)

    def _row(self, i: int) -> tuple[Any, ...]:
        n0 = self._n0
        if i >= n0:
            j = i - n0
            return tuple(col[j] if not w else tuple(col[j * w:(j + 1) * w])
                         for col, w in zip(self._cols, self._widths, strict=True))
        return next(self.rows(i, i + 1))

    def __getitem__(self, i: int | slice) -> Any:
        if isinstance(i, slice):
            lo, hi, step = i.indices(self._n)
            if step == 1:
                return list(self.rows(lo, hi))
            return [self._row(j) for j in range(lo, hi, step)]
        return self._row(self._index(i))

    def __setitem__(self, i: slice, rows: Any) -> None:
        """``table[:] = rows``: every row replaced (a real-time run restamps its telemetry)."""
        if i != slice(None):
            raise TypeError("a Table takes only table[:] = rows")
        rows = list(rows)
        self.clear()
        for row in rows:
            self.append(row)

    def __iter__(self) -> Iterator[tuple[Any, ...]]:
        return self.rows()

    def column(self, k: int) -> np.ndarray:
        """Column k as a numpy array, (N,) or (N, width): numeric columns a read-only
        copy of the stored values (from disk and memory), object columns a fresh array."""
        _, w, dtype = self.columns[k]
        if dtype is object:
            arr = np.empty(self._n, dtype=object)
            arr[:] = self._cols[k]
            return arr
        return self.read(k, 0, self._n)


class Column(NDArrayOperatorsMixin):
    """One numeric column of a spilled :class:`Table`, read when indexed, never held: what
    ``RunRecord.arrays(lazy=True)`` hands out. Indexing reads only the rows asked for
    and gives an ndarray: ``col[lo:hi]``, ``col[lo:hi, k]``, ``col[:, k]`` (one wheel),
    ``col[idx]`` / ``col[idx, k]`` with an int or bool array, ``col[i, k]``. Anything else
    (a ufunc, an operator, ``np.asarray``, an ndarray method) reads the whole column first.
    It has the rows the table had when it was made. Pickled (to the report worker) it is
    a :class:`FileColumn` on the table's blocks in the spill file; pickling writes
    nothing (the worker's sending thread pickles while the bag is read here)."""

    _GATHER_ROWS = 1 << 16  # rows read at a time by a fancy index

    def __init__(self, table: Table, k: int) -> None:
        _, w, dtype = table.columns[k]
        n = len(table)
        self._init((n, w) if w else (n,), np.dtype(dtype))
        self._table, self._k = table, k

    def _init(self, shape: tuple[int, ...], dtype: np.dtype) -> None:
        self.dtype = dtype
        self.shape = shape
        self.ndim = len(shape)
        self.size = int(np.prod(shape))

    def __len__(self) -> int:
        return self.shape[0]

    def _rows(self, lo: int, hi: int) -> np.ndarray:
        return self._table.read(self._k, lo, hi)

    def __getitem__(self, key: Any) -> Any:
        rows, rest = (key[0], key[1:]) if isinstance(key, tuple) else (key, ())
        n = len(self)
        if isinstance(rows, slice):
            lo, hi, step = rows.indices(n)
            if rest and step == 1 and hi - lo > self._GATHER_ROWS:  # one wheel: a stretch
                return self._stretches(lo, hi, rest)  # of rows at a time, not all wheels
            got = self._rows(lo, hi) if step == 1 else self._rows(0, n)[rows]
        elif isinstance(rows, (int, np.integer)):
            i = int(rows) + n if rows < 0 else int(rows)
            if not 0 <= i < n:
                raise IndexError(f"index {int(rows)} is out of bounds for a column of {n} rows")
            got = self._rows(i, i + 1)[0]
        else:
            idx = np.asarray(rows)
            if idx.dtype == bool:
                if idx.shape != (n,):
                    raise IndexError(f"boolean index of shape {idx.shape} for {n} rows")
                idx = np.flatnonzero(idx)
            got = self._gather(idx.astype(np.int64, copy=False).ravel()).reshape(
                idx.shape + self.shape[1:])
        if not rest:
            return got
        if isinstance(rows, (int, np.integer)):
            return got[rest]  # one row: its values
        return got[(slice(None), *rest)]

    def _stretches(self, lo: int, hi: int, rest: tuple[Any, ...]) -> np.ndarray:
        """Rows lo..hi indexed by rest (e.g. one wheel), read _GATHER_ROWS rows at a time."""
        out = None
        for a in range(lo, hi, self._GATHER_ROWS):
            part = self._rows(a, min(a + self._GATHER_ROWS, hi))[(slice(None), *rest)]
            if out is None:
                out = np.empty((hi - lo, *part.shape[1:]), dtype=part.dtype)
            out[a - lo:a - lo + len(part)] = part
        assert out is not None
        return out

    def _gather(self, idx: np.ndarray) -> np.ndarray:
        """Rows idx (any order) read a stretch of _GATHER_ROWS at a time."""
        n = len(self)
        if len(idx) and (idx.min() < -n or idx.max() >= n):
            raise IndexError(f"index out of bounds for a column of {n} rows")
        idx = np.where(idx < 0, idx + n, idx)
        out = np.empty((len(idx),) + self.shape[1:], dtype=self.dtype)
        if not len(idx):
            return out
        order = np.argsort(idx, kind="stable")
        srt = idx[order]
        a = 0
        while a < len(srt):
            lo = int(srt[a])
            b = int(np.searchsorted(srt, lo + self._GATHER_ROWS, side="left"))
            block = self._rows(lo, int(srt[b - 1]) + 1)
            out[order[a:b]] = block[srt[a:b] - lo]
            a = b
        return out

    def __iter__(self) -> Iterator[Any]:
        return iter(np.asarray(self))

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        a = self._rows(0, len(self))
        return a if dtype is None else a.astype(dtype)

    def __array_ufunc__(self, ufunc: Any, method: str, *inputs: Any, **kwargs: Any) -> Any:
        inputs = tuple(np.asarray(x) if isinstance(x, Column) else x for x in inputs)
        return getattr(ufunc, method)(*inputs, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(np.asarray(self), name)  # an ndarray method: the whole column

    def __reduce__(self) -> Any:
        # pickled in the report worker's sending thread while this one writes the bag:
        # no write here (arrays(lazy=True) put the rows on disk before making columns)
        t = self._table
        if t._spill is None or len(self) > t._n0:  # rows in memory too: the values
            return (np.asarray, (np.asarray(self),))
        return (FileColumn, (t._spill.path(), t._blocks[self._k][:], t._offsets[self._k][:],
                             self.dtype.str, self.shape))


class FileColumn(Column):
    """A pickled :class:`Column` where it is unpickled (the report worker): the same
    reads, from the spill file of the process that pickled it (by its /proc name)."""

    def __init__(self, path: str, starts: list[int], offsets: list[int], dtype: str,
                 shape: tuple[int, ...]) -> None:
        self._init(tuple(shape), np.dtype(dtype))
        self._path, self._starts, self._offsets = path, starts, offsets

    def _rows(self, lo: int, hi: int) -> np.ndarray:
        n, row = len(self), self.dtype.itemsize * int(np.prod(self.shape[1:]))
        lo, hi = max(lo, 0), min(hi, n)
        hi = max(hi, lo)
        out = np.empty((hi - lo, *self.shape[1:]), dtype=self.dtype)
        fd = os.open(self._path, os.O_RDONLY)
        try:
            _read_spans(fd, out.reshape(-1), _spans(self._starts, self._offsets, n, lo, hi, row),
                        self._path)
        finally:
            os.close(fd)
        out.flags.writeable = False
        return out

    def __reduce__(self) -> Any:
        return (FileColumn, (self._path, self._starts, self._offsets, self.dtype.str,
                             self.shape))


_READ_BYTES = 1 << 20


class FrameLog:
    """MAVLink frames (time_us, bytes) in the order appended, kept in an anonymous
    temporary file (opened at the first frame, deleted when closed or collected):
    ``append`` writes, iterating reads them back, ``len`` counts them."""

    _HEAD = struct.Struct("<qI")  # time_us, length of the frame

    def __init__(self) -> None:
        self._file: Any = None
        self._n = 0

    def append(self, frame: tuple[int, bytes]) -> None:
        t_us, data = frame
        if self._file is None:
            self._file = tempfile.TemporaryFile(prefix="pivotrig-frames-")  # noqa: SIM115 - held until close()
        self._file.write(self._HEAD.pack(t_us, len(data)) + data)
        self._n += 1

    def __len__(self) -> int:
        return self._n

    def __iter__(self) -> Iterator[tuple[int, bytes]]:
        """The frames appended so far (os.pread: the writer's position stays)."""
        f = self._file
        if f is None:
            return
        f.flush()
        fd, end, pos = f.fileno(), f.tell(), 0
        unpack, size = self._HEAD.unpack_from, self._HEAD.size
        buf, i = b"", 0
        while True:
            avail = len(buf) - i
            if avail >= size:
                t_us, n = unpack(buf, i)
                if avail >= size + n:
                    yield t_us, buf[i + size:i + size + n]
                    i += size + n
                    continue
            if pos >= end:
                return
            block = os.pread(fd, min(_READ_BYTES, end - pos), pos)
            pos += len(block)
            buf, i = buf[i:] + block, 0

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


# What a live view feeds on: tap(record, time_us) -> the next due time, called by a
# RunRecord when a truth row (once a tick) reaches record.tap_due_us. It reads what is new
# in the record's tables itself, so a tick costs one integer comparison, with or without.
Tap = Callable[["RunRecord", int], int]
_tap: Tap | None = None
NEVER_US = 1 << 62  # tap_due_us of a record without a tap


@contextmanager
def tapped(tap: Tap) -> Iterator[None]:
    """Every RunRecord created inside calls ``tap(record, time_us)`` when a truth row of
    time_us reaches its ``tap_due_us`` (0 at first), and takes the returned time as the
    next one."""
    global _tap
    prev, _tap = _tap, tap
    try:
        yield
    finally:
        _tap = prev


class RunRecord:
    """Everything a run produced, in memory. ``metadata`` is free-form (JSON-able)."""

    def __init__(self, metadata: dict[str, Any] | None = None) -> None:
        self.tap = _tap
        self.tap_due_us = 0 if _tap is not None else NEVER_US
        self.spill = SpillFile()  # the tables' rows beyond their last BLOCK_ROWS
        self.telemetry = Table(_COLUMNS["telemetry"], self.spill)
        self.truth = Table(_COLUMNS["truth"], self.spill)
        self.odom = Table(_COLUMNS["odom"], self.spill)
        self.joy = Table(_COLUMNS["joy"], self.spill)
        self.statustext: list[tuple[Any, ...]] = []
        self.acks: list[tuple[Any, ...]] = []
        self.mavlink = FrameLog()  # MAVLink frames both ways -> run.tlog
        # add_truth, 200 times a simulated second: the columns' appends bound once (the
        # table spills and clears them in place, so they stay its columns)
        cols = self.truth._cols
        self._truth_add = (cols[0].append, cols[1].extend, cols[2].extend)
        self.metadata: dict[str, Any] = dict(metadata or {})

    def add_telemetry(self, time_us: int, setpoint: Sequence[float], estimate: Sequence[float],
                      pot_counts: Sequence[int], steer: Sequence[float],
                      drive: Sequence[float], flags: int, mode: int, orientation: int,
                      reject_count: Sequence[int], lft: int = 0, steering: int = 0) -> None:
        """One PIVOT_STATUS. lft = 0 means unknown (the report then follows the scenario)."""
        row = (time_us, setpoint, estimate, pot_counts, steer, drive, flags, mode, orientation,
               reject_count, lft, steering)
        self.telemetry.append(row)

    def add_truth(self, time_us: int, angle_rad: Sequence[float],
                  rate_rads: Sequence[float]) -> None:
        """Plant state; copies the sequences (the plant updates its lists in place)."""
        if len(angle_rad) != 4 or len(rate_rads) != 4:
            raise ValueError(f"truth: expected 4 angles and 4 rates, got {len(angle_rad)} "
                             f"and {len(rate_rads)}")
        add_t, add_angle, add_rate = self._truth_add
        truth = self.truth
        try:
            add_t(time_us)
            add_angle(angle_rad)
            add_rate(rate_rads)
        except (TypeError, OverflowError):
            truth._truncate()  # the row goes in whole or not at all, as Table.append
            raise
        truth._n += 1
        if truth._n - truth._n0 >= BLOCK_ROWS:
            truth.sync()
        if time_us >= self.tap_due_us:
            self.tap_due_us = self.tap(self, time_us)  # type: ignore[misc]

    def add_odom(self, time_us: int, x: float, y: float, yaw: float, vx: float, vy: float,
                 wz: float) -> None:
        row = (time_us, x, y, yaw, vx, vy, wz)
        self.odom.append(row)

    def add_joy(self, time_us: int, x: float, y: float, r: float) -> None:
        row = (time_us, x, y, r)
        self.joy.append(row)

    def add_statustext(self, time_us: int, severity: int, text: str) -> None:
        row = (time_us, severity, text)
        self.statustext.append(row)

    def add_ack(self, time_us: int, command: int, result: int) -> None:
        row = (time_us, command, result)
        self.acks.append(row)

    def arrays(self, lazy: bool = False) -> Arrays:
        """{table: {column: array}}; 4-vectors are (N, 4); every table also has t_s. Each
        column is read into a fresh read-only array (the tables themselves are on disk).
        lazy: every numeric column of the tables on disk (telemetry, truth, odom, joy) is
        a :class:`Column`, read by the rows a consumer indexes and held by nobody, so a
        report holds only what it works out (t_s is an array)."""
        out: Arrays = {}
        for table, columns in _COLUMNS.items():
            t = getattr(self, table)
            if lazy and isinstance(t, Table):
                t.sync()  # every row on disk: its Columns then pickle as the file's blocks
            if not isinstance(t, Table):  # statustext, acks: lists of row tuples
                rows, t = t, Table(columns)
                for row in rows:
                    t.append(row)
            arrays = {name: (Column(t, k) if lazy and t._spill is not None else t.column(k))
                      for k, (name, _, _) in enumerate(columns)}
            arrays["t_s"] = arrays["time_us"] * 1e-6
            out[table] = arrays  # type: ignore[assignment]
        return out

    def close(self) -> None:
        """The record's files closed now (else when it is collected); it is empty then."""
        self.mavlink.close()
        for t in (self.telemetry, self.truth, self.odom, self.joy):
            t.close()
        self.spill.close()


@dataclass
class RunResult:
    record: RunRecord
    params: dict[str, float] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    link_stats: dict[str, int] = field(default_factory=dict)
    estimate_stream: int | None = None  # the report worker's stream of this run's estimate


def json_default(o: Any) -> Any:
    """``json.dumps(default=...)`` for everything the rig writes (report.json, a rig bag's
    run metadata): numpy scalars and arrays as Python values, sets and tuples as lists."""
    if hasattr(o, "tolist"):  # numpy scalar or array
        return o.tolist()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    return str(o)
