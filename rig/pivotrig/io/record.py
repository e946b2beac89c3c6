"""In-memory record of one run: append-only row lists, numpy arrays on demand.

The numeric tables are kept as typed columns (:class:`Table`: one ``array.array`` per
column, 8 bytes a number, where a list of row tuples held ~40 with a tuple per row and
per vector and an object per float), so a record's memory is a few tens of bytes a row
and a two-hour session fits; ``arrays()`` lends the columns to numpy as read-only views.
Reading a row (``record.telemetry[-1]``, iterating) builds its tuple again, with the same
values. Row layouts (4-vectors are sequences in wheel order 1..4):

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
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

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


class Table:
    """Rows of one fixed layout ((name, width, dtype), ...) as typed columns: width 0 is a
    scalar, w > 0 a w-vector; int64 and float64 columns are ``array.array`` ('q', 'd'),
    object columns lists. A sequence of row tuples to read (index, slice, iterate, len),
    ``append(row)`` and ``clear()`` to write. A value that does not fit its column's
    type raises TypeError (an int column refuses a float)."""

    def __init__(self, columns: tuple[tuple[str, int, Any], ...]) -> None:
        self.columns = columns
        self._widths = tuple(w for _, w, _ in columns)
        self._cols: list[Any] = []
        self.clear()

    def clear(self) -> None:
        self._cols = [[] if dt is object else array(_TYPECODE[dt]) for _, _, dt in self.columns]
        self._n = 0

    def append(self, row: Sequence[Any]) -> None:
        try:
            self._append(row)
        except BufferError:  # a column is lent to numpy (column()): go on in a copy
            self._unlend()
            self._append(row)

    def _unlend(self) -> None:
        """Every column replaced by a copy of itself, cut back to the rows counted: the
        arrays column() lent out keep the old ones (an array.array lent as a buffer
        cannot grow)."""
        self._cols = [col[:] for col in self._cols]
        self._truncate()

    def _append(self, row: Sequence[Any]) -> None:
        try:
            for col, w, v in zip(self._cols, self._widths, row, strict=True):
                if w:
                    if len(v) != w:
                        raise ValueError(f"expected {w} values, got {len(v)}")
                    col.extend(v)
                else:
                    col.append(v)
        except (TypeError, ValueError, OverflowError, BufferError):
            self._truncate()  # the row goes in whole or not at all
            raise
        self._n += 1

    def _truncate(self) -> None:
        """Every column cut back to the rows counted (what a failed append left)."""
        for col, w in zip(self._cols, self._widths, strict=True):
            del col[self._n * max(w, 1):]

    def __len__(self) -> int:
        return self._n

    def __bool__(self) -> bool:
        return self._n > 0

    def times(self) -> Sequence[int]:
        """The first column (every layout's ``time_us``), as stored: no rows built."""
        return self._cols[0]

    def _row(self, i: int) -> tuple[Any, ...]:
        return tuple(col[i] if not w else tuple(col[i * w:(i + 1) * w])
                     for col, w in zip(self._cols, self._widths, strict=True))

    def __getitem__(self, i: int | slice) -> Any:
        if isinstance(i, slice):
            return [self._row(j) for j in range(*i.indices(self._n))]
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError("table row out of range")
        return self._row(i)

    def __setitem__(self, i: slice, rows: Any) -> None:
        """``table[:] = rows``: every row replaced (a real-time run restamps its telemetry)."""
        if i != slice(None):
            raise TypeError("a Table takes only table[:] = rows")
        rows = list(rows)
        self.clear()
        for row in rows:
            self.append(row)

    def __iter__(self) -> Iterator[tuple[Any, ...]]:
        cols = []
        for col, w in zip(self._cols, self._widths, strict=True):
            if w:
                it = iter(col)
                cols.append(zip(*([it] * w), strict=True))  # w values at a time, as a tuple
            else:
                cols.append(iter(col))
        return zip(*cols, strict=True)

    def raw(self, k: int, lo: int, hi: int) -> Any:
        """Rows lo..hi of column k as its own typed values (an array.array, flat)."""
        w = max(self._widths[k], 1)
        return self._cols[k][lo * w:hi * w]

    def column(self, k: int) -> np.ndarray:
        """Column k as a numpy array, (N,) or (N, width): numeric columns are read-only
        views of the stored values (no copy: a long session's report would otherwise hold
        its record twice), object columns a fresh array. Rows appended later go to a copy
        of the columns (see append); the view keeps the rows it saw."""
        _, w, dtype = self.columns[k]
        col = self._cols[k]
        if dtype is object:
            arr = np.empty(len(col), dtype=object)
            arr[:] = col
        elif len(col):
            arr = np.frombuffer(col, dtype=dtype)
            arr.flags.writeable = False
        else:
            arr = np.zeros(0, dtype)
        return arr.reshape(self._n, w) if w else arr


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
        self.telemetry = Table(_COLUMNS["telemetry"])
        self.truth = Table(_COLUMNS["truth"])
        self.odom = Table(_COLUMNS["odom"])
        self.joy = Table(_COLUMNS["joy"])
        self.statustext: list[tuple[Any, ...]] = []
        self.acks: list[tuple[Any, ...]] = []
        self.mavlink = FrameLog()  # MAVLink frames both ways -> run.tlog
        # add_truth, 200 times a simulated second: the columns' appends bound once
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
        try:
            try:
                add_t(time_us)
                add_angle(angle_rad)
                add_rate(rate_rads)
            except BufferError:  # the columns are lent to numpy (arrays()): go on in a copy
                self.truth._unlend()
                cols = self.truth._cols
                self._truth_add = add_t, add_angle, add_rate = (cols[0].append, cols[1].extend,
                                                                cols[2].extend)
                add_t(time_us)
                add_angle(angle_rad)
                add_rate(rate_rads)
        except (TypeError, OverflowError):
            self.truth._truncate()  # the row goes in whole or not at all, as Table.append
            raise
        self.truth._n += 1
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

    def arrays(self) -> Arrays:
        """{table: {column: array}}; 4-vectors are (N, 4); every table also has t_s."""
        out: Arrays = {}
        for table, columns in _COLUMNS.items():
            t = getattr(self, table)
            if not isinstance(t, Table):  # statustext, acks: lists of row tuples
                rows, t = t, Table(columns)
                for row in rows:
                    t.append(row)
            arrays = {name: t.column(k) for k, (name, _, _) in enumerate(columns)}
            arrays["t_s"] = arrays["time_us"] * 1e-6
            out[table] = arrays
        return out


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
