"""rosbag2 output (mcap storage) via rosbags, with a fast hand-written CDR encoder.

Topics and types are the contract of shared/architecture.md. Header stamps are firmware
time (integer microseconds -> sec/nanosec), bag timestamps the same time in ns.

rosbags' dataclass serialisation costs ~20 us per message; ``encode_joy``,
``encode_joint_state`` and ``encode_odometry`` pack a whole message with one
precompiled ``struct.Struct`` per message shape (CDR little endian: encapsulation header
00 01 00 00, then each primitive aligned to its size relative to the payload start;
an empty sequence is not padded to its element alignment, as in rosbags/Fast-CDR).
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import json
import math
import struct
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from pivotrig.errors import BagError
from pivotrig.io.record import RunRecord, json_default
from pivotrig.protocol import FLAGS, MODE_NAMES

if TYPE_CHECKING:
    from rosbags.rosbag2 import Writer
    from typing_extensions import Self

from pivotrig.io.cdr import (
    DIAGNOSTIC_ARRAY,
    DRIVE_NAMES,
    JOINT_STATE,
    JOY,
    ODOMETRY,
    PIVOT_NAMES,
    TYPESTORE,
    encode_diagnostics,
    encode_joint_state,
    encode_joy,
    encode_odometry,
)

TOPICS: dict[str, str] = {
    "/joy": JOY,
    "/pivot/setpoint": JOINT_STATE,
    "/pivot/estimate": JOINT_STATE,
    "/pivot/truth": JOINT_STATE,
    "/drive/command": JOINT_STATE,
    "/robot/odom": ODOMETRY,
    "/diagnostics": DIAGNOSTIC_ARRAY,
}

# The topics a comparison of two runs reads:
# topic: (field, unit, scale to the unit, default tolerance in that unit, labels)
COMPARED: dict[str, tuple[str, str, float, float, tuple[str, ...]]] = {
    "/pivot/setpoint": ("position", "deg", 180.0 / math.pi, 0.5, ("1", "2", "3", "4")),
    "/pivot/truth": ("position", "deg", 180.0 / math.pi, 0.5, ("1", "2", "3", "4")),
    "/pivot/estimate": ("position", "deg", 180.0 / math.pi, 0.5, ("1", "2", "3", "4")),
    "/drive/command": ("velocity", "", 1.0, 0.02, ("1", "2", "3", "4")),
    "/joy": ("axes", "", 1.0, 1e-3, ("x", "y", "r")),
    "/robot/odom": ("pose", "m|deg", 1.0, 0.05, ("x", "y", "yaw")),
}
# custom_data keys of a rig bag (the run metadata contract: io/session.py reads them back)
RUN_KEY = "pivotrig.run"  # JSON of the run's configuration
MODE_KEY = "pivotrig.mode"  # the mode of the first PIVOT_STATUS

# diagnostic_msgs/DiagnosticStatus levels
OK, WARN, ERROR = 0, 1, 2



# --------------------------------------------------------------------------- writer

# An MCAP Message record's head: opcode 0x05, record length, channel id, sequence (0, as
# rosbags writes it), log time, publish time; the CDR bytes follow.
_MSG_HEAD = struct.Struct("<BQHIQQ")
_CHUNK_BYTES = 2**20  # rosbags closes a chunk once it holds more than this


class BagWriter:
    """Context manager writing a rosbag2 bag (mcap) with the rig's topics.

    ``topics`` limits the bag to a subset of TOPICS (default all). On leaving the
    ``with`` block the bag is closed properly even after an exception, so what was
    written before a failure stays readable.
    """

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None) -> None:
        self.path = Path(path)
        self.topics = tuple(TOPICS if topics is None else topics)
        unknown = [t for t in self.topics if t not in TOPICS]
        if unknown:
            raise ValueError(f"unknown topic(s) {', '.join(unknown)}; expected some of "
                             f"{', '.join(TOPICS)}")
        self._writer: Writer | None = None
        self._conns: dict[str, Any] = {}
        self._write: Any = None
        self._mcap: Any = None  # rosbags' McapWriter, when write_many may fill its chunks

    def open(self) -> Self:
        # start-up: rosbags' writer (and its ruamel.yaml) only once a bag is written
        from rosbags.rosbag2 import StoragePlugin, Writer

        try:
            writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            writer.open()
            self._conns = {t: writer.add_connection(t, TOPICS[t], typestore=TYPESTORE)
                           for t in self.topics}
        except Exception as e:  # rosbags WriterError, OSError
            raise BagError(f"{self.path}: cannot create bag: {e}") from e
        self._writer = writer
        self._write = writer.write
        self._mcap = _bulk_storage(writer)
        return self

    def close(self) -> None:
        if self._writer is not None:
            writer, self._writer = self._writer, None
            try:
                writer.close()
            except Exception as e:
                raise BagError(f"{self.path}: cannot finish bag: {e}") from e

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            with contextlib.suppress(BagError):  # the original exception is the one to see
                self.close()

    def set_custom_data(self, key: str, value: str) -> None:
        """A string pair stored in metadata.yaml (custom_data) when the bag closes."""
        if self._writer is None:
            raise BagError(f"{self.path}: bag not open")
        self._writer.set_custom_data(str(key), str(value))

    def write_raw(self, topic: str, t_us: int, data: bytes) -> None:
        """Write an already serialised (CDR) message of the topic's type."""
        try:
            conn = self._conns[topic]
        except KeyError:
            raise BagError(f"{self.path}: topic {topic} not open in this bag "
                           f"(open: {', '.join(self._conns) or 'none'})") from None
        self._write(conn, int(t_us) * 1000, data)

    def write_many(self, messages: Iterable[tuple[int, str, bytes]]) -> None:
        """Write (t_us, topic, cdr) messages in order: the same file as write_raw one by
        one, byte for byte, at a fraction of the cost. rosbags spends ~20 us a message
        on a BytesIO and five small writes per record; here each record is one
        struct.pack and a chunk is one write. Falls back to write_raw where the storage
        is not rosbags' McapWriter as this code knows it."""
        st = self._mcap
        if st is None:
            for t_us, topic, data in messages:
                self.write_raw(topic, t_us, data)
            return
        ids = {topic: conn.id for topic, conn in self._conns.items()}
        counts = dict.fromkeys(ids.values(), 0)
        pack = _MSG_HEAD.pack
        first, last = st.message_start_time, st.message_end_time
        chunk = st.chunk
        pos, msgs = chunk.bio.tell(), chunk.msgs
        c_first, c_last = chunk.message_start_time, chunk.message_end_time
        parts: list[bytes] = []
        for t_us, topic, data in messages:
            cid = ids.get(topic)
            if cid is None:
                raise BagError(f"{self.path}: topic {topic} not open in this bag "
                               f"(open: {', '.join(self._conns) or 'none'})")
            ts = int(t_us) * 1000
            counts[cid] += 1
            msgs[cid].append((ts, pos))
            parts.append(pack(0x05, 22 + len(data), cid, 0, ts, ts))
            parts.append(data)
            pos += 31 + len(data)
            if ts < c_first:
                c_first = ts
            if ts > c_last:
                c_last = ts
            if pos > _CHUNK_BYTES:  # as rosbags: close the chunk after the message
                chunk.bio.write(b"".join(parts))
                parts.clear()
                chunk.message_start_time, chunk.message_end_time = c_first, c_last
                first, last = min(first, c_first), max(last, c_last)
                st.close_chunk()
                chunk = st.chunk
                pos, msgs = chunk.bio.tell(), chunk.msgs
                c_first, c_last = chunk.message_start_time, chunk.message_end_time
        chunk.bio.write(b"".join(parts))
        chunk.message_start_time, chunk.message_end_time = c_first, c_last
        if parts:
            first, last = min(first, c_first), max(last, c_last)
        st.message_start_time, st.message_end_time = first, last
        w = self._writer
        assert w is not None
        if parts:
            w.min_timestamp = min(w.min_timestamp, first)
            w.max_timestamp = max(w.max_timestamp, last)
        for cid, n in counts.items():
            st.channel_stats[cid] += n
            w.counts[cid] += n

    def write_joy(self, t_us: int, axes: Sequence[float]) -> None:
        self.write_raw("/joy", t_us, encode_joy(t_us, axes))

    def write_joint_state(self, topic: str, t_us: int, names: Sequence[str],
                          position: Sequence[float] = (),
                          velocity: Sequence[float] = ()) -> None:
        self.write_raw(topic, t_us, encode_joint_state(t_us, names, position, velocity))

    def write_odom(self, t_us: int, x: float, y: float, yaw: float, vx: float, vy: float,
                   wz: float) -> None:
        self.write_raw("/robot/odom", t_us, encode_odometry(t_us, x, y, yaw, vx, vy, wz))

    def write_diagnostics(self, t_us: int,
                          statuses: Iterable[tuple[int, str, str, Mapping[str, str]]]) -> None:
        self.write_raw("/diagnostics", t_us, encode_diagnostics(t_us, statuses))


def _bulk_storage(writer: Any) -> Any:
    """rosbags' McapWriter behind writer, if write_many can fill it directly: messages
    stored as they are (no per-message compression) and the fields write_many keeps up
    to date there (checked, so that another rosbags falls back to its own writes)."""
    # start-up: rosbags' writer modules only once a bag is written
    from rosbags.rosbag2.enums import CompressionMode
    from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk

    st = writer.storage
    if (type(st) is not McapWriter or writer.compression_mode == CompressionMode.MESSAGE
            or not isinstance(getattr(st, "chunk", None), PendingChunk)
            or not hasattr(st, "close_chunk") or not isinstance(st.channel_stats, dict)
            or not isinstance(getattr(writer, "counts", None), dict)
            or not hasattr(writer, "min_timestamp") or not hasattr(writer, "max_timestamp")):
        return None
    return st


def severity_level(severity: int) -> int:
    """MAVLink MAV_SEVERITY (0 emergency .. 7 debug) -> DiagnosticStatus level."""
    return ERROR if severity <= 3 else WARN if severity == 4 else OK


FAULT_FLAGS = ("pot_fault_1", "pot_fault_2", "pot_fault_3", "pot_fault_4", "link_loss",
               "can_loss", "stall_1", "stall_2", "stall_3", "stall_4", "param_fault",
               "gcs_lost")
_FAULT_BITS = sum(FLAGS[name] for name in FAULT_FLAGS)


def flag_names(flags: int) -> list[str]:
    return [name for name, bit in FLAGS.items() if flags & bit]


Status = tuple[int, str, str, dict[str, str]]  # one DiagnosticStatus: level, name, message, values


def flags_status(flags: int) -> Status:
    """/diagnostics entry for a change of the firmware's flags."""
    level = WARN if flags & _FAULT_BITS else OK
    return (level, "pivot_firmware/flags", " ".join(flag_names(flags)) or "none",
            {"flags": str(flags)})


def statustext_status(severity: int, text: str) -> Status:
    return (severity_level(severity), "pivot_firmware/statustext", text,
            {"severity": str(severity)})


def ack_status(command: int, result: int) -> Status:
    return (OK if result == 0 else WARN, "pivot_firmware/command_ack",
            f"command {command} result {result}", {"command": str(command), "result": str(result)})


def _run_messages(record: RunRecord, truth_stride: int | None
                  ) -> Iterator[tuple[int, str, bytes]]:
    """(t_us, topic, cdr) of a whole record, merged in time order."""
    tel = record.telemetry

    def telemetry() -> Iterator[tuple[int, str, bytes]]:
        for row in tel:
            t = row[0]
            yield t, "/pivot/setpoint", encode_joint_state(t, PIVOT_NAMES, row[1])
            yield t, "/pivot/estimate", encode_joint_state(t, PIVOT_NAMES, row[2])
            yield t, "/drive/command", encode_joint_state(t, DRIVE_NAMES, (), row[5])

    def truth() -> Iterator[tuple[int, str, bytes]]:
        stride = truth_stride or time_stride(tel.times(), record.truth.times())
        for t, angle, _rate in itertools.islice(record.truth, 0, None, stride):  # no copy
            yield t, "/pivot/truth", encode_joint_state(t, PIVOT_NAMES, angle)

    def odom() -> Iterator[tuple[int, str, bytes]]:
        for t, x, y, yaw, vx, vy, wz in record.odom:
            yield t, "/robot/odom", encode_odometry(t, x, y, yaw, vx, vy, wz)

    def joy() -> Iterator[tuple[int, str, bytes]]:
        for t, x, y, r in record.joy:
            yield t, "/joy", encode_joy(t, (x, y, r))

    def diagnostics() -> Iterator[tuple[int, str, bytes]]:
        items: list[tuple[int, Status]] = []
        last = None
        for row in tel:
            if row[6] != last:
                last = row[6]
                items.append((row[0], flags_status(last)))
        for t, severity, text in record.statustext:
            items.append((t, statustext_status(severity, text)))
        for t, command, result in record.acks:
            items.append((t, ack_status(command, result)))
        items.sort(key=lambda item: item[0])
        for t, status in items:
            yield t, "/diagnostics", encode_diagnostics(t, [status])

    streams = (telemetry(), truth(), odom(), joy(), diagnostics())
    return heapq.merge(*streams, key=lambda m: m[0])


def time_stride(tel_t: Sequence[int], truth_t: Sequence[int]) -> int:
    """Truth rows per telemetry row (truth decimated to the telemetry rate), from the two
    tables' time columns (the live feed asks at each of its sends: reading two times costs
    nothing, building rows did)."""
    if len(tel_t) < 2 or len(truth_t) < 2:
        return 1
    tel_dt = (tel_t[-1] - tel_t[0]) / (len(tel_t) - 1)
    truth_dt = (truth_t[-1] - truth_t[0]) / (len(truth_t) - 1)
    return max(1, round(tel_dt / truth_dt)) if truth_dt > 0 else 1


def write_run(path: str | Path, record: RunRecord, truth_stride: int | None = None,
              metadata: Mapping[str, str] | None = None) -> None:
    """Write a whole RunRecord as a bag: telemetry -> setpoint/estimate/drive topics,
    truth decimated to the telemetry rate (or every truth_stride-th row), odom, joy,
    flag changes, STATUSTEXT and command acks -> /diagnostics.

    ``metadata`` strings go to the bag's custom_data (metadata.yaml).
    """
    with BagWriter(path) as bag:
        for key, value in (metadata or {}).items():
            bag.set_custom_data(key, value)
        bag.write_many(_run_messages(record, truth_stride))


# --------------------------------------------------------------------------- run metadata


def run_metadata(record: Any) -> dict[str, str]:
    """custom_data for a rig bag: the run's configuration (RunRecord.metadata as JSON) and
    the mode of the first PIVOT_STATUS."""
    out = {RUN_KEY: json.dumps(record.metadata, default=json_default, sort_keys=True)}
    if record.telemetry:
        out[MODE_KEY] = MODE_NAMES.get(int(record.telemetry[0][7]), str(record.telemetry[0][7]))
    return out


def run_config(firmware_cfg: Any, plant_cfg: Any, drive: Any) -> dict[str, Any]:
    """What RunRecord.metadata keeps of a run so a rig bag replays it exactly."""
    return {"firmware": asdict(firmware_cfg), "plant": asdict(plant_cfg),
            "duration_s": drive.duration_s, "joy_hz": drive.joy_hz,
            "events": [{"t_s": e.t_s, "kind": e.kind, "data": e.data} for e in drive.events]}
