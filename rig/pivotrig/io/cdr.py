"""CDR (little endian) for the rig's ROS 2 messages, both ways, with struct alone.

rosbags' dataclass serialisation costs ~20 us per message; ``encode_joy``,
``encode_joint_state`` and ``encode_odometry`` pack a whole message with one
precompiled ``struct.Struct`` per message shape (CDR little endian: encapsulation header
00 01 00 00, then each primitive aligned to its size relative to the payload start;
an empty sequence is not padded to its element alignment, as in rosbags/Fast-CDR).
The decoders read back what the rig writes (and any little-endian CDR of those types).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)

JOY = "sensor_msgs/msg/Joy"
JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"

PIVOT_NAMES = ("pivot_1", "pivot_2", "pivot_3", "pivot_4")
DRIVE_NAMES = ("drive_1", "drive_2", "drive_3", "drive_4")
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
HARDWARE_ID = "pivot_firmware"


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
    """diagnostic_msgs/msg/DiagnosticArray as CDR bytes, packed piece by piece (its strings
    vary, so no precompiled shape). rosbags' serialiser did it in ~20 us a message, but its
    first call generated the code for five nested types (~22 ms), which a live view paid
    inside the run."""
    sec, nsec = _stamp(t_us)
    out = bytearray(_ENCAPSULATION)
    out += _TIME.pack(sec, nsec)
    _put_string(out, "")  # header.frame_id
    statuses = list(statuses)
    _put_u32(out, len(statuses))
    for level, name, message, values in statuses:
        out.append(int(level))  # byte: no alignment; outside 0..255 is a ValueError
        for text in (name, message, hardware_id):
            _put_string(out, text)
        _put_u32(out, len(values))
        for key, value in values.items():
            _put_string(out, str(key))
            _put_string(out, str(value))
    return bytes(out)


_TIME = struct.Struct("<iI")
_U32 = struct.Struct("<I")


def _put_u32(out: bytearray, v: int) -> None:
    out += bytes(-(len(out) - 4) % 4)  # aligned relative to the payload (after the header)
    out += _U32.pack(v)


def _put_string(out: bytearray, text: str) -> None:
    b = text.encode()
    _put_u32(out, len(b) + 1)
    out += b
    out.append(0)


# --------------------------------------------------------------------------- decoders



def _align(o: int, a: int) -> int:
    return 4 + ((o - 4 + a - 1) // a) * a


_U32 = struct.Struct("<I")


def _skip_header(raw: bytes) -> tuple[int, int]:
    """(t_us of header stamp, offset after the header)."""
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    n = _U32.unpack_from(raw, 12)[0]
    return sec * 1_000_000 + nsec // 1000, 16 + n


def _f64_seq(raw: bytes, o: int) -> tuple[tuple[float, ...], int]:
    o = _align(o, 4)
    n = _U32.unpack_from(raw, o)[0]
    o += 4
    if not n:
        return (), o
    o = _align(o, 8)
    return struct.unpack_from(f"<{n}d", raw, o), o + 8 * n


def _skip_names(raw: bytes, o: int) -> int:
    """Past a CDR string sequence (JointState.name) starting at offset o."""
    o = _align(o, 4)
    count = _U32.unpack_from(raw, o)[0]
    o += 4
    for _ in range(count):
        o = _align(o, 4)
        o += 4 + _U32.unpack_from(raw, o)[0]
    return o


def joint_state_offsets(raw: bytes) -> tuple[tuple[int, int], tuple[int, int]]:
    """((count, offset) of position, (count, offset) of velocity) in a CDR JointState."""
    _t, o = _skip_header(raw)
    o = _skip_names(raw, o)
    out = []
    for _ in range(2):
        o = _align(o, 4)
        n = _U32.unpack_from(raw, o)[0]
        o += 4
        if n:
            o = _align(o, 8)
        out.append((n, o))
        o += 8 * n
    return out[0], out[1]


def decode_joint_state(raw: bytes) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    """(t_us, position, velocity) of a CDR sensor_msgs/msg/JointState."""
    t, o = _skip_header(raw)
    o = _skip_names(raw, o)
    pos, o = _f64_seq(raw, o)
    vel, o = _f64_seq(raw, o)
    return t, pos, vel


def decode_joy(raw: bytes) -> tuple[int, tuple[float, ...]]:
    t, o = _skip_header(raw)
    o = _align(o, 4)
    n = _U32.unpack_from(raw, o)[0]
    return t, struct.unpack_from(f"<{n}f", raw, o + 4)


def decode_twist(raw: bytes) -> tuple[float, float, float, float, float, float]:
    """(linear x, y, z, angular x, y, z) of a little-endian CDR geometry_msgs/msg/Twist
    (two Vector3 of float64, no header); ValueError if it is not one."""
    if len(raw) < 4 + _TWIST.size or raw[:2] != _ENCAPSULATION[:2]:
        raise ValueError("not a little-endian CDR geometry_msgs/msg/Twist")
    return _TWIST.unpack_from(raw, 4)


def decode_odometry(raw: bytes) -> tuple[int, tuple[float, float, float]]:
    t, o = _skip_header(raw)
    o = _align(o, 4)
    o += 4 + _U32.unpack_from(raw, o)[0]  # child_frame_id
    o = _align(o, 8)
    x, y, _z, qx, qy, qz, qw = struct.unpack_from("<7d", raw, o)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return t, (x, y, math.degrees(yaw))


def decode_joy_buttons(raw: bytes) -> tuple[tuple[float, ...], tuple[int, ...]]:
    """(axes, buttons) of a little-endian CDR sensor_msgs/msg/Joy (struct, no typestore)."""
    if raw[1] != 1:
        raise ValueError("not little-endian CDR")
    n = struct.unpack_from("<I", raw, 12)[0]
    o = 16 + n
    o = 4 + ((o - 4 + 3) // 4) * 4
    na = struct.unpack_from("<I", raw, o)[0]
    axes = struct.unpack_from(f"<{na}f", raw, o + 4)
    o += 4 + 4 * na
    nb = struct.unpack_from("<I", raw, o)[0]
    return axes, struct.unpack_from(f"<{nb}i", raw, o + 4)
