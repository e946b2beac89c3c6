"""MAVLink telemetry logs (``.tlog``) as MAVProxy writes them and pymavlink reads them.

Each frame is an 8-byte big-endian microsecond stamp followed by the raw MAVLink packet
(pymavlink's ``mavlogfile``; ``mavlogdump.py``, MAVProxy and MAVExplorer open it). A run's
``run.tlog`` is stamped in firmware time (0 at the scenario's ``t_s = 0``) so that a
lockstep run's log repeats; ``pivotrig record`` stamps wall-clock time, as MAVProxy does.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable

_STAMP = struct.Struct(">Q")


def tlog_frame(t_us: int, packet: bytes) -> bytes:
    """One tlog entry: the stamp, then the packet."""
    return _STAMP.pack(max(0, int(t_us))) + packet


def write_frames(path: str | os.PathLike[str], frames: Iterable[tuple[int, bytes]]) -> int:
    """Write (t_us, packet) pairs as a tlog; returns how many."""
    n = 0
    with open(path, "wb") as f:
        for t_us, packet in frames:
            f.write(tlog_frame(t_us, packet))
            n += 1
    return n
