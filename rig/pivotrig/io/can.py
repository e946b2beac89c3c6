"""CAN on the SITL/QEMU byte link: python-can interface ``pivot_tcp``.

The firmware (pivot-sitl, or QEMU's UART) is a TCP server on loopback carrying
the compact framing of docs/internals.md (0xA5, u16 header, data, CRC-8). This
bus reads in bulk and parses many frames per syscall, so the lockstep tick
path never reads byte by byte::

    bus = can.Bus(interface="pivot_tcp", channel="127.0.0.1:5761")

It is registered under python-can's ``can.interface`` entry point.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from collections import deque
from collections.abc import Callable
from functools import cache
from typing import TYPE_CHECKING, Any

from pivotrig.errors import RigError

if TYPE_CHECKING:
    import can

# python-can (~0.1 s to import) loads with the first python-can bus (PivotTcpBus, open_can)
# or the first error to raise: the lockstep tick path (PivotTcpLink) needs nothing of it.


def _can() -> Any:
    import can  # start-up: see above

    return can

SYNC = 0xA5
_HDR = struct.Struct("<H")


def _crc8_table() -> bytes:
    table = bytearray(256)
    for i in range(256):
        crc = i
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[i] = crc
    return bytes(table)


CRC8_TABLE = _crc8_table()


def _crc8_py(data: bytes | bytearray | memoryview) -> int:
    crc = 0
    for b in data:
        crc = CRC8_TABLE[crc ^ b]
    return crc


try:  # the same CRC-8 (poly 0x07, init 0: CRC-8/SMBUS) in C, from pymavlink's dependency
    from fastcrc.crc8 import smbus as crc8
except ImportError:  # pragma: no cover - fastcrc comes with pymavlink
    crc8 = _crc8_py


def encode_frame(can_id: int, data: bytes) -> bytes:
    """One frame in the compact framing. ValueError for an id or length CAN 2.0A lacks."""
    if not 0 <= can_id <= 0x7FF:
        raise ValueError(f"CAN id 0x{can_id:X} does not fit 11 bits")
    if len(data) > 8:
        raise ValueError(f"CAN data of {len(data)} bytes: at most 8")
    body = _HDR.pack(can_id | (len(data) << 11)) + bytes(data)
    return bytes((SYNC,)) + body + bytes((crc8(body),))


def frame_encoder(can_id: int, length: int) -> Callable[[bytes], bytes]:
    """encode_frame for one id and data length, its header made once (the tick path);
    data of another length goes through encode_frame."""
    start = bytes((SYNC,))
    head = encode_frame(can_id, bytes(length))[1:3]

    def encode(data: bytes) -> bytes:
        if len(data) != length:
            return encode_frame(can_id, data)
        body = head + data
        return start + body + bytes((crc8(body),))

    return encode


class FrameDecoder:
    """Incremental decoder; bad frames are counted and resynchronised on."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bad_frames = 0

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        buf = self._buf
        buf += data
        out: list[tuple[int, bytes]] = []
        i = 0
        n = len(buf)
        while n - i >= 4:
            if buf[i] != SYNC:
                j = buf.find(SYNC, i + 1)
                self.bad_frames += 1
                if j < 0:
                    i = n
                    break
                i = j
                continue
            hdr = buf[i + 1] | (buf[i + 2] << 8)
            dlc = (hdr >> 11) & 0x0F
            if hdr & 0x8000 or dlc > 8:
                self.bad_frames += 1
                i += 1
                continue
            end = i + 4 + dlc
            if end > n:
                break
            if crc8(buf[i + 1 : end - 1]) != buf[end - 1]:
                self.bad_frames += 1
                i += 1
                continue
            out.append((hdr & 0x7FF, bytes(buf[i + 3 : end - 1])))
            i = end
        del buf[:i]
        return out


class PivotTcpLink:
    """The TCP byte stream with the compact framing, as the lockstep runner uses it:
    frames sent in one write (``send_many``), received in bulk (``recv_raw``), without
    python-can's Message objects (and without importing python-can). Errors are
    python-can's (CanInitializationError, CanOperationError).

    channel: ``HOST:PORT`` (loopback only), the firmware being the server.
    connect_timeout: seconds to keep retrying while the server starts.
    """

    def __init__(self, channel: Any = None, connect_timeout: float = 5.0) -> None:
        if not isinstance(channel, str) or ":" not in channel:
            raise ValueError(f"pivot_tcp channel must be 'HOST:PORT', got {channel!r}")
        host, _, port_s = channel.rpartition(":")
        host = host.strip("[]")
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(f"pivot_tcp channel {channel!r}: loopback only (127.0.0.1 or ::1)")
        try:
            port = int(port_s)
        except ValueError:
            raise ValueError(f"pivot_tcp channel {channel!r}: bad port") from None
        deadline = time.monotonic() + connect_timeout
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        while True:
            sock = socket.socket(family, socket.SOCK_STREAM)
            try:
                sock.connect((host, port))
                break
            except OSError as e:
                sock.close()
                if time.monotonic() > deadline:
                    raise _can().CanInitializationError(
                        f"pivot_tcp: cannot connect to {channel}: {e.strerror or e}") from e
                time.sleep(0.01)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self._decoder = FrameDecoder()
        self._rx: deque[tuple[int, bytes]] = deque()
        self._rcvtimeo: float | None = None  # the socket's SO_RCVTIMEO (None: no limit)
        self.channel_info = f"pivot_tcp {channel}"
        self.frames_rx = 0
        self.frames_tx = 0

    @property
    def bad_frames(self) -> int:
        return self._decoder.bad_frames

    def fileno(self) -> int:
        return self._sock.fileno()

    def send_raw(self, can_id: int, data: bytes) -> None:
        """Send without building a Message (the lockstep tick path)."""
        self.send_many(encode_frame(can_id, data))

    def send_many(self, wire: bytes) -> None:
        """Send already-encoded frames in one write."""
        try:
            self._sock.sendall(wire)
        except OSError as e:
            raise _can().CanOperationError(f"pivot_tcp: send failed: {e}") from e
        self.frames_tx += 1

    def recv_raw(self, timeout: float | None, spin_s: float = 0.0) -> tuple[int, bytes] | None:
        """Next (id, data), or None on timeout. Bulk-reads the socket.

        spin_s: poll without sleeping for up to this long first (the lockstep
        tick path, where the answer is tens of microseconds away).
        """
        if self._rx:
            return self._rx.popleft()
        if spin_s > 0.0:
            end = time.perf_counter() + spin_s
            sock = self._sock
            while time.perf_counter() < end:
                try:
                    data = sock.recv(65536, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    continue
                except OSError as e:
                    raise _can().CanOperationError(f"pivot_tcp: receive failed: {e}") from e
                if self._take(data):
                    return self._rx.popleft()
        deadline = None if timeout is None else time.monotonic() + timeout
        remaining = timeout
        while True:
            if remaining is not None and remaining <= 0.0:
                # timeout 0 still looks once (the real-time plant polls with 0)
                r, _, _ = select.select([self._sock], [], [], 0.0)
                if not r:
                    return None
            else:
                # a wait is one blocking recv, the kernel keeping the time (SO_RCVTIMEO),
                # not select and then recv: the lockstep tick waits here twice a tick
                self._recv_timeout(remaining)
            try:
                data = self._sock.recv(65536)
            except BlockingIOError:
                return None  # SO_RCVTIMEO ran out
            except OSError as e:
                raise _can().CanOperationError(f"pivot_tcp: receive failed: {e}") from e
            if self._take(data):
                return self._rx.popleft()
            if deadline is not None:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None

    def _recv_timeout(self, seconds: float | None) -> None:
        """SO_RCVTIMEO of the socket (None: wait for ever), set only when it changes."""
        if seconds == self._rcvtimeo:
            return
        us = 0 if seconds is None else max(1, round(seconds * 1e6))  # 0 means no limit
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                              struct.pack("@ll", us // 1_000_000, us % 1_000_000))
        self._rcvtimeo = seconds

    def _take(self, data: bytes) -> bool:
        """Queue the whole frames in data; False when none is complete yet."""
        if not data:
            raise _can().CanOperationError(
                f"pivot_tcp: {self.channel_info}: connection closed by peer")
        frames = self._decoder.feed(data)
        if not frames:
            return False
        self.frames_rx += len(frames)
        self._rx.extend(frames)
        return True

    def shutdown(self) -> None:
        self._sock.close()


@cache
def _bus_class() -> type:
    """PivotTcpBus, made with python-can's BusABC on first use (python-can loads then)."""
    can = _can()

    class PivotTcpBus(PivotTcpLink, can.BusABC):
        """python-can bus over a TCP byte stream with the compact framing (PivotTcpLink).

        channel: ``HOST:PORT`` (loopback only), the firmware being the server.
        connect_timeout: seconds to keep retrying while the server starts.
        """

        def __init__(self, channel: Any = None, connect_timeout: float = 5.0,
                     **kwargs: Any) -> None:
            PivotTcpLink.__init__(self, channel, connect_timeout)
            can.BusABC.__init__(self, channel=channel, **kwargs)

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
                raise ValueError("pivot_tcp carries CAN 2.0A data frames only")
            self.send_raw(msg.arbitration_id, bytes(msg.data))

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            got = self.recv_raw(timeout)
            if got is None:
                return None, False
            can_id, data = got
            return can.Message(arbitration_id=can_id, data=data, dlc=len(data),
                               is_extended_id=False, timestamp=time.time(),
                               channel=self.channel_info), False

        def shutdown(self) -> None:
            try:
                self._sock.close()
            finally:
                can.BusABC.shutdown(self)

    PivotTcpBus.__module__ = __name__
    PivotTcpBus.__qualname__ = "PivotTcpBus"
    return PivotTcpBus


def can_error() -> type[Exception]:
    """python-can's CanError (loading python-can): for an except clause, which evaluates it
    only when an exception is raised."""
    return _can().CanError


def __getattr__(name: str) -> Any:
    # PivotTcpBus (python-can's entry point `pivot_tcp` names it) and `can`, on first use
    if name == "PivotTcpBus":
        return _bus_class()
    if name == "can":
        return _can()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# PivotTcpBus and can: from __getattr__, on first use
__all__ = ["FrameDecoder", "PivotTcpBus", "PivotTcpLink", "can", "crc8",  # noqa: F822
           "encode_frame"]


def open_can(spec: str) -> can.BusABC:
    """``INTERFACE:CHANNEL[@BITRATE]`` -> a python-can bus, e.g. ``socketcan:can0@500000``,
    ``pcan:PCAN_USBBUS1``, ``slcan:/dev/ttyACM1@500000``, ``pivot_tcp:127.0.0.1:5761``."""
    iface, sep, rest = spec.partition(":")
    if not sep or not rest:
        raise RigError(f"--can {spec!r}: expected INTERFACE:CHANNEL[@BITRATE]")
    channel, _, bitrate_s = rest.partition("@")
    kw: dict[str, Any] = {}
    if bitrate_s:
        try:
            kw["bitrate"] = int(bitrate_s)
        except ValueError:
            raise RigError(f"--can {spec!r}: bad bitrate {bitrate_s!r}") from None
    can = _can()
    try:
        return can.Bus(interface=iface, channel=channel, **kw)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as e:
        raise RigError(f"--can {spec}: cannot open CAN: {e}") from e
