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

import heapq
import math
import struct
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .errors import BagError
from .record import RunRecord
from .scenario import FLAGS

if TYPE_CHECKING:
    from typing_extensions import Self

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)

JOY = "sensor_msgs/msg/Joy"
JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"

TOPICS: dict[str, str] = {
    "/joy": JOY,
    "/pivot/setpoint": JOINT_STATE,
    "/pivot/estimate": JOINT_STATE,
    "/pivot/truth": JOINT_STATE,
    "/drive/command": JOINT_STATE,
    "/robot/odom": ODOMETRY,
    "/diagnostics": DIAGNOSTIC_ARRAY,
}
PIVOT_NAMES = ("pivot_1", "pivot_2", "pivot_3", "pivot_4")
DRIVE_NAMES = ("drive_1", "drive_2", "drive_3", "drive_4")
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
HARDWARE_ID = "pivot_firmware"

# diagnostic_msgs/DiagnosticStatus levels
OK, WARN, ERROR = 0, 1, 2

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR little endian, no options


# --------------------------------------------------------------------------- CDR encoder


class _Layout:
    """Accumulates one struct format for a CDR message of fixed shape.

    ``pos`` is the offset in the payload (after the 4-byte encapsulation header), which
    is what CDR alignment is relative to.
    """

    def __init__(self) -> None:
        self.parts = ["<4s"]
        self.pos = 0

    def align(self, size: int) -> None:
        pad = -self.pos % size
        if pad:
            self.parts.append(f"{pad}x")
            self.pos += pad

    def prim(self, code: str, size: int, count: int = 1) -> None:
        if count:
            self.align(size)
            self.parts.append(f"{count}{code}")
            self.pos += size * count

    def string(self, nbytes: int) -> None:
        """uint32 length (with NUL), then the bytes; the struct 's' field NUL-pads."""
        self.prim("I", 4)
        self.parts.append(f"{nbytes + 1}s")
        self.pos += nbytes + 1

    def sequence(self, code: str, size: int, count: int) -> None:
        self.prim("I", 4)
        self.prim(code, size, count)

    def header(self, frame_id: bytes) -> None:
        self.prim("i", 4)  # stamp.sec
        self.prim("I", 4)  # stamp.nanosec
        self.string(len(frame_id))

    def compile(self) -> struct.Struct:
        return struct.Struct("".join(self.parts))


def _string_args(b: bytes) -> tuple[int, bytes]:
    return (len(b) + 1, b)


def _stamp(t_us: int) -> tuple[int, int]:
    sec, rest = divmod(int(t_us), 1_000_000)
    return sec, rest * 1000


_joy_cache: dict[tuple[str, int, int], tuple[struct.Struct, tuple[Any, ...]]] = {}


def encode_joy(t_us: int, axes: Sequence[float], buttons: Sequence[int] = (),
               frame_id: str = "") -> bytes:
    """sensor_msgs/msg/Joy as CDR bytes."""
    key = (frame_id, len(axes), len(buttons))
    try:
        packer, mid = _joy_cache[key]
    except KeyError:
        fb = frame_id.encode()
        lay = _Layout()
        lay.header(fb)
        lay.sequence("f", 4, len(axes))
        lay.sequence("i", 4, len(buttons))
        packer, mid = _joy_cache[key] = (lay.compile(), (*_string_args(fb), len(axes)))
    sec, nsec = _stamp(t_us)
    return packer.pack(_ENCAPSULATION, sec, nsec, *mid, *axes, len(buttons), *buttons)


_js_cache: dict[tuple[Any, ...], tuple[struct.Struct, tuple[Any, ...]]] = {}


def encode_joint_state(t_us: int, names: Sequence[str], position: Sequence[float] = (),
                       velocity: Sequence[float] = (), effort: Sequence[float] = (),
                       frame_id: str = "") -> bytes:
    """sensor_msgs/msg/JointState as CDR bytes."""
    key = (frame_id, tuple(names), len(position), len(velocity), len(effort))
    try:
        packer, mid = _js_cache[key]
    except KeyError:
        fb = frame_id.encode()
        encoded = [n.encode() for n in names]
        lay = _Layout()
        lay.header(fb)
        lay.prim("I", 4)
        for b in encoded:
            lay.string(len(b))
        lay.sequence("d", 8, len(position))
        lay.sequence("d", 8, len(velocity))
        lay.sequence("d", 8, len(effort))
        mid_args: list[Any] = [*_string_args(fb), len(encoded)]
        for b in encoded:
            mid_args += _string_args(b)
        mid_args.append(len(position))
        packer, mid = _js_cache[key] = (lay.compile(), tuple(mid_args))
    sec, nsec = _stamp(t_us)
    return packer.pack(_ENCAPSULATION, sec, nsec, *mid, *position, len(velocity), *velocity,
                       len(effort), *effort)


_odom_cache: dict[tuple[str, str], tuple[bytes, int, int, int]] = {}
_STAMP = struct.Struct("<iI")
_POSE = struct.Struct("<7d")
_TWIST = struct.Struct("<6d")


def encode_odometry(t_us: int, x: float, y: float, yaw: float, vx: float, vy: float,
                    wz: float, frame_id: str = ODOM_FRAME,
                    child_frame_id: str = BASE_FRAME) -> bytes:
    """nav_msgs/msg/Odometry (planar: z, roll, pitch = 0; covariances 0) as CDR bytes."""
    key = (frame_id, child_frame_id)
    try:
        template, pose_at, twist_at, size = _odom_cache[key]
    except KeyError:
        fb, cb = frame_id.encode(), child_frame_id.encode()
        lay = _Layout()
        lay.header(fb)
        lay.string(len(cb))
        lay.align(8)
        pose_at = lay.pos + 4
        lay.prim("d", 8, 7 + 36)  # pose.pose (position, orientation), pose.covariance
        twist_at = lay.pos + 4
        lay.prim("d", 8, 6 + 36)  # twist.twist (linear, angular), twist.covariance
        zeros = [0.0] * (7 + 36 + 6 + 36)
        template = lay.compile().pack(_ENCAPSULATION, 0, 0, *_string_args(fb),
                                      *_string_args(cb), *zeros)
        size = len(template)
        _odom_cache[key] = (template, pose_at, twist_at, size)
    buf = bytearray(template)
    _STAMP.pack_into(buf, 4, *_stamp(t_us))
    half = 0.5 * yaw
    _POSE.pack_into(buf, pose_at, x, y, 0.0, 0.0, 0.0, math.sin(half), math.cos(half))
    _TWIST.pack_into(buf, twist_at, vx, vy, 0.0, 0.0, 0.0, wz)
    return bytes(buf)


def encode_diagnostics(t_us: int, statuses: Iterable[tuple[int, str, str, Mapping[str, str]]],
                       hardware_id: str = HARDWARE_ID) -> bytes:
    """diagnostic_msgs/msg/DiagnosticArray via rosbags (rare messages, not hot)."""
    t = TYPESTORE.types
    sec, nsec = _stamp(t_us)
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec,
                                      nanosec=nsec), frame_id="")
    kv = t["diagnostic_msgs/msg/KeyValue"]
    status = [t["diagnostic_msgs/msg/DiagnosticStatus"](
        level=int(level), name=name, message=message, hardware_id=hardware_id,
        values=[kv(key=str(k), value=str(v)) for k, v in values.items()])
        for level, name, message, values in statuses]
    msg = t[DIAGNOSTIC_ARRAY](header=header, status=status)
    return bytes(TYPESTORE.serialize_cdr(msg, DIAGNOSTIC_ARRAY))


# --------------------------------------------------------------------------- writer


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

    def open(self) -> Self:
        try:
            writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            writer.open()
            self._conns = {t: writer.add_connection(t, TOPICS[t], typestore=TYPESTORE)
                           for t in self.topics}
        except Exception as e:  # rosbags WriterError, OSError
            raise BagError(f"{self.path}: cannot create bag: {e}") from e
        self._writer = writer
        self._write = writer.write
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
            try:
                self.close()
            except BagError:
                pass  # the original exception is the one to see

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
        stride = truth_stride or _stride(tel, record.truth)
        for t, angle, _rate in record.truth[::stride]:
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


def _stride(telemetry: list[tuple[Any, ...]], truth: list[tuple[Any, ...]]) -> int:
    """Truth rows per telemetry row (truth decimated to the telemetry rate)."""
    if len(telemetry) < 2 or len(truth) < 2:
        return 1
    tel_dt = (telemetry[-1][0] - telemetry[0][0]) / (len(telemetry) - 1)
    truth_dt = (truth[-1][0] - truth[0][0]) / (len(truth) - 1)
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
        write = bag.write_raw
        for t, topic, data in _run_messages(record, truth_stride):
            write(topic, t, data)


# --------------------------------------------------------------------------- reader


def read_bag(path: str | Path, topics: Iterable[str] | None = None
             ) -> dict[str, list[tuple[int, Any]]]:
    """{topic: [(t_ns, message), ...]} of a rosbag2 bag (any storage rosbags reads).

    ``topics``: only these, each required (BagError if absent); default every topic.
    Raises BagError naming the file (and topic) for a missing, unreadable, corrupt or
    truncated bag, a rig topic of the wrong type, or a message that cannot be decoded.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    wanted = None if topics is None else list(topics)
    try:
        reader = AnyReader([path], default_typestore=TYPESTORE)
        reader.open()
    except Exception as e:  # AnyReaderError for bad/truncated files, and whatever else
        raise BagError(f"{path}: cannot open bag: {e}") from e
    try:
        conns = list(reader.connections)
        for c in conns:
            expected = TOPICS.get(c.topic)
            if expected and c.msgtype != expected and (wanted is None or c.topic in wanted):
                raise BagError(f"{path}: topic {c.topic}: expected type {expected}, "
                               f"found {c.msgtype}")
        present = {c.topic for c in conns}
        if wanted is not None:
            missing = [t for t in wanted if t not in present]
            if missing:
                raise BagError(f"{path}: topic {', '.join(missing)} missing (bag has: "
                               f"{', '.join(sorted(present)) or 'no topics'})")
            conns = [c for c in conns if c.topic in wanted]
        out: dict[str, list[tuple[int, Any]]] = {c.topic: [] for c in conns}
        topic = "?"
        try:
            for conn, t_ns, raw in reader.messages(connections=conns):
                topic = conn.topic
                out[topic].append((t_ns, reader.deserialize(raw, conn.msgtype)))
        except Exception as e:
            raise BagError(f"{path}: topic {topic}: cannot decode messages: {e}") from e
        listed: dict[str, int] = {}
        for c in conns:
            listed[c.topic] = listed.get(c.topic, 0) + c.msgcount
        for name, count in listed.items():
            if len(out[name]) < count:
                raise BagError(f"{path}: topic {name}: metadata lists {count} messages, "
                               f"read {len(out[name])} (truncated bag?)")
        return out
    finally:
        reader.close()
