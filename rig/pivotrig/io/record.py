"""In-memory record of one run: append-only row lists, numpy arrays on demand.

Appends are one tuple per row (no copying beyond the tuple); ``arrays()`` converts
everything at the end. Row layouts (4-vectors are sequences in wheel order 1..4;
pass tuples or fresh lists, a list mutated later would change the record):

- telemetry: (time_us, setpoint_rad[4], estimate_rad[4], pot_counts[4], steer[4],
  drive[4], flags, mode, orientation, reject_count[4], lft, steering)
- truth: (time_us, angle_rad[4], rate_rads[4]), at tick rate (add_truth copies)
- odom: (time_us, x_m, y_m, yaw_rad, vx_mps, vy_mps, wz_rads)
- joy: (time_us, x, y, r), as sent, note convention
- statustext: (time_us, severity, text)
- acks: (time_us, command, result)
"""

from __future__ import annotations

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


# A callback per recorded row, tap(record, table, row): what a live view feeds on.
Tap = Callable[["RunRecord", str, tuple[Any, ...]], None]
_tap: Tap | None = None


@contextmanager
def tapped(tap: Tap) -> Iterator[None]:
    """Every RunRecord created inside calls ``tap`` after each row it appends."""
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
        self.telemetry: list[tuple[Any, ...]] = []
        self.truth: list[tuple[Any, ...]] = []
        self.odom: list[tuple[Any, ...]] = []
        self.joy: list[tuple[Any, ...]] = []
        self.statustext: list[tuple[Any, ...]] = []
        self.acks: list[tuple[Any, ...]] = []
        self.metadata: dict[str, Any] = dict(metadata or {})

    def add_telemetry(self, time_us: int, setpoint: Sequence[float], estimate: Sequence[float],
                      pot_counts: Sequence[int], steer: Sequence[float],
                      drive: Sequence[float], flags: int, mode: int, orientation: int,
                      reject_count: Sequence[int], lft: int = 0, steering: int = 0) -> None:
        """One PIVOT_STATUS. lft = 0 means unknown (the report then follows the scenario)."""
        row = (time_us, setpoint, estimate, pot_counts, steer, drive, flags, mode, orientation,
               reject_count, lft, steering)
        self.telemetry.append(row)
        if self.tap is not None:
            self.tap(self, "telemetry", row)

    def add_truth(self, time_us: int, angle_rad: Sequence[float],
                  rate_rads: Sequence[float]) -> None:
        """Plant state; copies the sequences (the plant updates its lists in place)."""
        row = (time_us, tuple(angle_rad), tuple(rate_rads))
        self.truth.append(row)
        if self.tap is not None:
            self.tap(self, "truth", row)

    def add_odom(self, time_us: int, x: float, y: float, yaw: float, vx: float, vy: float,
                 wz: float) -> None:
        row = (time_us, x, y, yaw, vx, vy, wz)
        self.odom.append(row)
        if self.tap is not None:
            self.tap(self, "odom", row)

    def add_joy(self, time_us: int, x: float, y: float, r: float) -> None:
        row = (time_us, x, y, r)
        self.joy.append(row)
        if self.tap is not None:
            self.tap(self, "joy", row)

    def add_statustext(self, time_us: int, severity: int, text: str) -> None:
        row = (time_us, severity, text)
        self.statustext.append(row)
        if self.tap is not None:
            self.tap(self, "statustext", row)

    def add_ack(self, time_us: int, command: int, result: int) -> None:
        row = (time_us, command, result)
        self.acks.append(row)
        if self.tap is not None:
            self.tap(self, "acks", row)

    def arrays(self) -> Arrays:
        """{table: {column: array}}; 4-vectors are (N, 4); every table also has t_s."""
        out: Arrays = {}
        for table, columns in _COLUMNS.items():
            rows = getattr(self, table)
            cols = list(zip(*rows, strict=True)) if rows else [()] * len(columns)
            arrays: dict[str, np.ndarray] = {}
            for (name, width, dtype), values in zip(columns, cols, strict=True):
                if dtype is object:
                    arr = np.empty(len(values), dtype=object)
                    arr[:] = values
                else:
                    arr = np.array(values, dtype=dtype)
                if width:
                    arr = arr.reshape(len(values), width)
                arrays[name] = arr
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


def json_default(o: Any) -> Any:
    """``json.dumps(default=...)`` for everything the rig writes (report.json, a rig bag's
    run metadata): numpy scalars and arrays as Python values, sets and tuples as lists."""
    if hasattr(o, "tolist"):  # numpy scalar or array
        return o.tolist()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    return str(o)
